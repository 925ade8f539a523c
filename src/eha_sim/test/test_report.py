"""Tests of the campaign report: a tiny simulated campaign's bags read, measured, reported."""

from __future__ import annotations

import json
import math
import re
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from eha_sim.batch.runner import simulate, write_bag
from eha_sim.campaign.analysis import step_metrics
from eha_sim.campaign.experiment import main as experiment_main
from eha_sim.campaign.fidelity import fidelity_summary, load_thesis_results
from eha_sim.campaign.measurement import RunMetrics, analyse_bag, analyse_campaign, analyse_record
from eha_sim.campaign.report import fmt, write_report
from eha_sim.campaign.scenarios import load_scenarios, run_scenario
from eha_sim.campaign.traces import find_bags

STEP_DURATION = 4.0
BLOW = {'kind': 'force_pulse', 'start': 2.0, 'duration': 0.01, 'force': 40.0}


@pytest.fixture(scope='module')
def campaign(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Five short runs, one of them shifted in time as a live bag, one killed bag; report."""
    out = tmp_path_factory.mktemp('campaign')
    scenarios = load_scenarios()
    step = replace(scenarios['step_1cm'], duration=STEP_DURATION)
    hammer = replace(scenarios['paper_hammer'], duration=3.5, disturbances=(BLOW,))
    drift = replace(scenarios['drift_digital'], duration=0.5)
    records = {}
    for controller, seed in (('proportional', 1), ('proportional', 2), ('switched_gain', 1)):
        record = simulate(step, controller, seed)
        write_bag(record, out / 'bags' / 'step_1cm' / controller / f'run{seed:02d}')
        records[controller, seed] = record
    live = records['proportional', 1]
    live = replace(live, time=live.time + 1234.5678, metadata={**live.metadata, 'mode': 'live'})
    write_bag(live, out / 'live' / 'bags' / 'step_1cm' / 'proportional' / 'run01')
    records['hammer'] = simulate(hammer, 'switched_gain', 3)
    write_bag(records['hammer'], out / 'bags' / 'paper_hammer' / 'switched_gain' / 'run03')
    records['drift'] = simulate(drift, 'open_loop', 4)
    write_bag(records['drift'], out / 'bags' / 'drift_digital' / 'open_loop' / 'run01')
    killed = out / 'bags' / 'step_1cm' / 'proportional' / 'run03'
    shutil.copytree(out / 'bags' / 'step_1cm' / 'proportional' / 'run02', killed)
    (killed / 'metadata.yaml').unlink()
    lines: list[str] = []
    report = write_report(out, log=lines.append)
    results = json.loads((out / 'report' / 'results.json').read_text())
    return {'out': out, 'report': report, 'results': results, 'records': records,
            'killed': killed, 'log': lines}


def test_report_files_and_progress(campaign: dict) -> None:
    out = campaign['out']
    assert campaign['report'] == out / 'report' / 'report.md'
    assert campaign['report'].is_file()
    figures = {p.name for p in (out / 'report' / 'figures').glob('*.png')}
    assert {'step_1cm_steady.png', 'paper_hammer_hammer.png', 'drift.png'} <= figures
    assert any(re.fullmatch(r'report: analysed 7/7 bags \(1 skipped\) in .* s', line)
               for line in campaign['log'])


def test_results_json_is_keyed_like_thesis_results(campaign: dict) -> None:
    results = campaign['results']
    thesis = load_thesis_results()
    table = results['tables']['6.1']
    assert table['test'] == thesis['tables']['6.1']['test'] == 'step_1cm'
    assert table['load'] == 'inertial'
    assert table['window_s'] == 1.0
    for controller in ('switched', 'proportional', 'proportional_live'):
        for metric in ('settle_s', 'overshoot_pct', 'error_nm', 'discrete_nm'):
            assert len(table[controller][metric]) == 2, (controller, metric)
    assert table['proportional']['runs'] == 2
    assert 'fuzzy' not in table
    assert set(results['scenarios']) == {'paper_hammer', 'drift_digital'}
    runs = {(r['bag'], r['mode']): r for r in results['runs']}
    assert runs['bags/step_1cm/proportional/run02', 'batch']['seed'] == 2
    assert runs['live/bags/step_1cm/proportional/run01', 'live']['values']
    assert results['fidelity']['summary'] == fidelity_summary(results, thesis)
    assert results['fidelity']['claims'] == []  # no fuzzy run: no text claim can be decided
    assert results['fidelity']['claims_not_evaluated'] == [
        'best (6.1): no fuzzy runs', 'faster (6.1): no fuzzy runs',
        'overshoot_6.1 (6.1): no fuzzy runs',
        'too_slow (6.1): no fuzzy, fuzzy without the 1 rpm threshold runs']


def test_bags_are_found_and_carry_their_scenario(campaign: dict) -> None:
    out = campaign['out']
    bags = [str(b.relative_to(out)) for b in find_bags(out)]
    assert bags == sorted(bags) and len(bags) == 7
    assert 'live/bags/step_1cm/proportional/run01' in bags
    assert 'bags/step_1cm/proportional/run03' in bags  # the killed one, to be skipped
    record = campaign['records']['hammer']
    scenario = run_scenario(record.metadata)
    assert (scenario.name, scenario.controllers, scenario.disturbances) == (
        'paper_hammer', ('switched_gain',), (BLOW,))
    assert scenario.duration == 3.5
    original = load_scenarios()['paper_hammer']
    assert (scenario.reference, scenario.metrics, scenario.start_position) == (
        original.reference, original.metrics, original.start_position)


def test_two_processes_analyse_a_campaign_as_one_does(campaign: dict) -> None:
    one = analyse_campaign(campaign['out'], log=None)
    two = analyse_campaign(campaign['out'], log=None, jobs=2)
    assert [r.bag for r in two] == [r.bag for r in one]
    def measured(runs: list[RunMetrics]) -> str:  # NaN (never settled) equals itself here
        return json.dumps([(r.values, r.skipped) for r in runs], sort_keys=True)

    assert measured(two) == measured(one)
    assert [r.trace is None for r in two] == [r.trace is None for r in one]
    kept = [(a.trace, b.trace) for a, b in zip(one, two, strict=True) if a.trace is not None]
    assert kept and all(np.array_equal(a.position, b.position) for a, b in kept)
    with pytest.raises(ValueError, match='jobs'):
        analyse_campaign(campaign['out'], log=None, jobs=0)


def test_step_metrics_match_the_simulated_record(campaign: dict) -> None:
    """Bag round trip, alignment and aggregation against the simulator's own arrays."""
    records = campaign['records']
    direct = [step_metrics(records['proportional', s].time,
                           records['proportional', s].control['position'], 1.0, 0.01, 0.01)
              for s in (1, 2)]
    ours = campaign['results']['tables']['6.1']['proportional']
    errors = np.array([m.error for m in direct]) * 1e9
    assert ours['error_nm'] == pytest.approx([errors.mean(), abs(errors[0] - errors[1])
                                              / math.sqrt(2)], abs=1e-6)
    overshoot = np.array([m.overshoot_pct for m in direct])
    assert ours['overshoot_pct'][0] == pytest.approx(overshoot.mean())
    settle = np.array([m.settle_s for m in direct])
    assert ours['settle_s'][0] == pytest.approx(settle.mean())
    # The thesis's discretisation: the mean rounded to the nearest 50 nm.
    assert ours['discrete_nm'][0] == 50 * math.floor(errors.mean() / 50 + 0.5)
    # A 1 cm step reaches its final value within micrometres (the thesis: < 2 um).
    assert 0 <= ours['error_nm'][0] < 2000


def test_live_bag_is_aligned_by_its_reference(campaign: dict) -> None:
    table = campaign['results']['tables']['6.1']
    runs = {r['bag']: r for r in campaign['results']['runs']}
    batch = runs['bags/step_1cm/proportional/run01']['values']
    live = runs['live/bags/step_1cm/proportional/run01']['values']
    for metric in ('settle_s', 'overshoot_pct', 'error_nm'):
        assert live[metric] == pytest.approx(batch[metric], rel=1e-9, abs=1e-6)
    assert table['proportional_live']['runs'] == 1


def test_in_memory_record_measures_as_its_bag(campaign: dict) -> None:
    records, bags = campaign['records'], campaign['out'] / 'bags'
    for key, bag in ((('switched_gain', 1), 'step_1cm/switched_gain/run01'),
                     ('hammer', 'paper_hammer/switched_gain/run03'),
                     ('drift', 'drift_digital/open_loop/run01')):
        in_memory, from_bag = analyse_record(records[key]), analyse_bag(bags / bag)
        assert in_memory.bag is None and not in_memory.skipped
        assert in_memory.group == from_bag.group
        assert in_memory.values.keys() == from_bag.values.keys()
        for name, value in from_bag.values.items():
            assert np.allclose(in_memory.values[name], value, rtol=1e-12, atol=1e-6,
                               equal_nan=True), (key, name)


def test_drift_and_hammer_against_the_record(campaign: dict) -> None:
    records = campaign['records']
    scenarios = campaign['results']['scenarios']
    drift = scenarios['drift_digital']['variants']['open_loop']
    assert drift['measured_ptp_nm'][0] == pytest.approx(
        np.ptp(records['drift'].control['position']) * 1e9, abs=1e-6)
    assert drift['true_ptp_nm'][0] == pytest.approx(
        np.ptp(records['drift'].truth['position']) * 1e9, abs=1e-6)
    hammer = records['hammer']
    after = hammer.time >= BLOW['start']
    deviation = hammer.control['position'] - hammer.control['reference']
    values = scenarios['paper_hammer']['variants']['switched_gain']
    assert values['peak_deviation_nm'][0] == pytest.approx(
        np.max(np.abs(deviation[after])) * 1e9, abs=1e-6)
    # Appendix D Fig. 16 (switched gain): knocked off by more than 1 um, back within 1 um
    # in about a second.
    assert values['peak_deviation_nm'][0] > 1000
    outside = np.nonzero(after & (np.abs(deviation) > 1e-6))[0][-1]
    assert values['recovery_s'][0] == pytest.approx(hammer.time[outside + 1] - BLOW['start'],
                                                    abs=1.5e-3)
    assert 0 < values['recovery_s'][0] < 1.5


def test_markdown_tables_fidelity_and_skipped_bag(campaign: dict) -> None:
    text = campaign['report'].read_text()
    assert '### Table 6.1' in text
    assert 'steady-state error over the last 1 s' in text
    assert ('| Switched — thesis | 3.26 ± 0.760 | 0.0176 ± 0.00652 | 133 ± 53.7 | 150 ± 50.0 |'
            in text)
    assert '| Proportional — ours (n=2) |' in text
    assert re.search(r'fidelity: \d+/\d+ cells meet the goal, \d+/\d+ orderings kept', text)
    assert f'eha_bag recover {campaign["killed"]}' in text
    assert ('Text claims not evaluated, their runs not selected in this campaign '
            '(`experiment --full` runs them all): best (6.1): no fuzzy runs;') in text
    skipped = [r for r in campaign['results']['runs'] if 'skipped' in r]
    assert [r['bag'] for r in skipped] == ['bags/step_1cm/proportional/run03']


def test_fmt_three_significant_figures_as_the_thesis_prints() -> None:
    assert fmt(0.76) == '0.760'  # Table 6.1: 3.26 +- 0.760
    assert fmt(1650.3) == '1650'  # Table 6.3: 1650 +- 436
    assert fmt(133.33) == '133'
    assert fmt(-0.00265) == '-0.00265'
    assert fmt(0.000608) == '0.000608'
    assert fmt(math.nan) == 'n/a'
    assert fmt(None) == 'n/a'


def test_a_user_scenario_whose_runs_never_settle_is_reported(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    # 5 cm in 0.3 s: faster than the actuator can move, so no run settles before its end
    step = {'title': 'too fast a step', 'controllers': ['fuzzy'], 'start_position': 0.01,
            'reference': {'kind': 'step', 'amplitude': 0.05, 'delay': 0.5}, 'duration': 0.8,
            'metrics': {'kind': 'step', 'window': 0.2}}
    scenarios = tmp_path / 'mine.yaml'
    scenarios.write_text(yaml.safe_dump({'scenarios': {'too_fast': step}}))
    out = tmp_path / 'campaign'
    assert experiment_main(['--scenarios', str(scenarios), '--scenario', 'too_fast',
                            '--runs', '2', '--no-live', '--jobs', '1', '--out', str(out)]) == 0
    assert 'Traceback' not in capsys.readouterr().err
    text = (out / 'report' / 'report.md').read_text()
    row = next(line for line in text.splitlines() if line.startswith('| fuzzy (n=2) |'))
    assert '| never settled (2 of 2) |' in row
    results = json.loads((out / 'report' / 'results.json').read_text())
    variant = results['scenarios']['too_fast']['variants']['fuzzy']
    assert variant['settle_s'] == [None, None]
    assert variant['non_finite'] == {'settle_s': 2}
