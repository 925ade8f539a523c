"""Tests of the campaign report: a tiny simulated campaign, the fidelity rules, the formatting."""

from __future__ import annotations

import json
import math
import re
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from eha_sim.batch.runner import simulate, write_bag
from eha_sim.campaign.analysis import step_metrics
from eha_sim.campaign.fidelity import (
    fidelity_cells,
    fidelity_summary,
    load_thesis_results,
    ordering_checks,
)
from eha_sim.campaign.measurement import RunMetrics, analyse_bag, analyse_campaign, analyse_record
from eha_sim.campaign.report import fmt, write_report
from eha_sim.campaign.results import results_document
from eha_sim.campaign.scenarios import load_scenarios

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
    skipped = [r for r in campaign['results']['runs'] if 'skipped' in r]
    assert [r['bag'] for r in skipped] == ['bags/step_1cm/proportional/run03']


def _run(scenario: str, table: str, controller: str, error_nm: float, seed: int) -> RunMetrics:
    return RunMetrics(bag=Path(f'bags/{scenario}/{controller}/run{seed:02d}'),
                      scenario=scenario, variant=controller, controller=controller,
                      mode='batch', seed=seed, table=table, kind='step',
                      definition={'metrics': {'kind': 'step', 'window': 2.0}},
                      values={'error_nm': error_nm})


def test_aggregation_discretises_and_maps_names() -> None:
    thesis = load_thesis_results()
    runs = [_run('step_1cm', '6.1', 'switched_gain', 90.0, 1),
            _run('step_1cm', '6.1', 'switched_gain', 176.0, 2),
            _run('spring_step_1cm', '6.9', 'proportional', 4680.0, 1)]
    tables = results_document(runs, thesis)['tables']
    switched = tables['6.1']['switched']
    assert switched['error_nm'] == pytest.approx([133.0, 86.0 / math.sqrt(2)])
    # Thesis Table 6.1: 133 +- 53.7 nm is discretised to 150 +- 50 nm.
    assert switched['discrete_nm'] == [150.0, 50.0]
    spring = tables['6.9']['proportional']
    assert spring['error_um'] == pytest.approx([4.68, 0.0])
    assert spring['discrete_um'] == pytest.approx([4.7, 0.0])
    assert list(tables) == ['6.1', '6.9']


def _results(cells: dict[str, dict[str, dict[str, list]]]) -> dict:
    return {'tables': cells}


def test_fidelity_cells_hand_computed() -> None:
    thesis = {'tables': {
        '6.1': {'proportional': {'error_nm': [400, 418], 'settle_s': [3.4, 0.969],
                                 'overshoot_pct': [-0.00265, 0.00315]},
                'switched': {'error_nm': [133, 53.7], 'settle_s': [3.26, 0.76],
                             'overshoot_pct': [1.75, 0.361]}},
        '6.3': {'proportional': {'error_nm': [50, 0]}, 'switched': {'error_nm': [83.3, 57.7]}},
        '6.6': {'proportional': {'error_nm': [30, 0]}},
        '6.8': {'units': 'um', 'proportional': {'error_um': [2.3, 0.18]}},
    }}
    ours = _results({
        '6.1': {'proportional': {'runs': 10, 'error_nm': [750, 1], 'settle_s': [None, None],
                                 'non_finite': {'settle_s': 10},
                                 'settle_s_counting_unsettled': 10.0,
                                 'overshoot_pct': [0.003, 0]},
                'switched': {'error_nm': [140, 1], 'settle_s': [1.5, 0],
                             'overshoot_pct': [4.0, 0]},
                'fuzzy': {'error_nm': [10, 1]}},
        '6.3': {'proportional': {'error_nm': [160, 1]}, 'switched': {'error_nm': [140, 1]}},
        '6.6': {'proportional': {'error_nm': [75, 1]}},
        '6.8': {'proportional': {'error_um': [1.2, 0.1]}},
    })
    cells = {(c.table, c.controller, c.metric): c for c in fidelity_cells(ours, thesis)}
    assert len(cells) == 10  # fuzzy is not part of the goal
    pc = cells['6.1', 'proportional', 'error_nm']
    assert (pc.ratio, pc.meets_goal) == (pytest.approx(1.875), True)
    # 83.3 vs 140: 56.7 nm off, but within a factor of 2 (1.68).
    sgc = cells['6.3', 'switched', 'error_nm']
    assert (sgc.ratio, sgc.meets_goal) == (pytest.approx(140 / 83.3), True)
    # 50 vs 160: 110 nm off and a factor of 3.2.
    assert not cells['6.3', 'proportional', 'error_nm'].meets_goal
    # 30 vs 75: a factor of 2.5 but only 45 nm off, and the thesis's value is under 100 nm.
    small = cells['6.6', 'proportional', 'error_nm']
    assert (small.ratio, small.meets_goal) == (pytest.approx(2.5), True)
    assert cells['6.8', 'proportional', 'error_um'].meets_goal  # ratio 0.52
    assert not cells['6.1', 'proportional', 'overshoot_pct'].meets_goal  # sign differs
    assert 'sign' in cells['6.1', 'proportional', 'overshoot_pct'].reason
    assert not cells['6.1', 'switched', 'overshoot_pct'].meets_goal  # 4.0 / 1.75 = 2.29
    assert not cells['6.1', 'switched', 'settle_s'].meets_goal  # 1.5 / 3.26 = 0.46
    unsettled = cells['6.1', 'proportional', 'settle_s']
    assert unsettled.ours == 10.0 and not unsettled.meets_goal  # 10 / 3.4 = 2.9
    assert '10 of 10 runs never settled' in unsettled.reason
    listed = fidelity_cells(ours, thesis)
    first_met = [c.meets_goal for c in listed].index(True)
    assert not any(c.meets_goal for c in listed[:first_met])
    assert all(c.meets_goal for c in listed[first_met:])
    checks = ordering_checks(ours, thesis)
    assert fidelity_summary(ours, thesis) == (
        f'fidelity: 5/10 cells meet the goal, {sum(c.kept for c in checks)}/{len(checks)} '
        'orderings kept')


def test_results_count_runs_that_never_settled_at_the_record_end() -> None:
    # 0.5 s after a 1 cm step the load is still microns out: neither run settles.
    short = replace(load_scenarios()['step_1cm'], duration=1.5)
    runs = [analyse_record(simulate(short, 'proportional', seed)) for seed in (1, 2)]
    entry = results_document(runs, load_thesis_results())['tables']['6.1']['proportional']
    assert entry['settle_s'] == [None, None]
    assert entry['non_finite'] == {'settle_s': 2}
    assert entry['settle_s_counting_unsettled'] == 1.5


def test_fidelity_counts_runs_that_never_settled_at_the_record_end() -> None:
    thesis = {'tables': {'6.3': {'proportional': {'settle_s': [2.06, 0.169]},
                                 'switched': {'settle_s': [2.68, 0.301]}}}}
    # Half the SGC runs settled at 2.5 s, half never within the 10 s record: 6.25 s at least.
    ours = _results({'6.3': {
        'proportional': {'runs': 10, 'settle_s': [2.1, 0.1]},
        'switched': {'runs': 10, 'settle_s': [2.5, 0.1], 'non_finite': {'settle_s': 5},
                     'settle_s_counting_unsettled': 6.25}}})
    cells = {(c.table, c.controller, c.metric): c for c in fidelity_cells(ours, thesis)}
    sgc = cells['6.3', 'switched', 'settle_s']
    assert (sgc.ours, sgc.meets_goal) == (6.25, False)  # the settled runs alone: 0.93
    assert '5 of 10 runs never settled' in sgc.reason
    assert cells['6.3', 'proportional', 'settle_s'].meets_goal
    (check,) = ordering_checks(ours, thesis)
    assert (check.ours_switched, check.kept) == (6.25, True)  # PC < SGC as in the thesis


def test_ordering_checks_ties_and_signs() -> None:
    thesis = {'tables': {
        '6.1': {'proportional': {'error_nm': [400, 1], 'overshoot_pct': [-0.00265, 1]},
                'switched': {'error_nm': [133, 1], 'overshoot_pct': [0.0176, 1]}},
        '6.3': {'proportional': {'error_nm': [1650, 1]}, 'switched': {'error_nm': [83.3, 1]}},
        '6.10': {'proportional': {'error_um': [18.1, 1]}, 'switched': {'error_um': [18.23, 1]}},
        '6.12': {'proportional': {'error_um': [5.58, 1]}, 'switched': {'error_um': [3.98, 1]}},
    }}
    ours = _results({
        '6.1': {'proportional': {'error_nm': [750, 1], 'overshoot_pct': [-0.01, 1]},
                'switched': {'error_nm': [140, 1], 'overshoot_pct': [0.02, 1]}},
        '6.3': {'proportional': {'error_nm': [100, 1]}, 'switched': {'error_nm': [140, 1]}},
        '6.10': {'proportional': {'error_um': [5.0, 1]}, 'switched': {'error_um': [30.0, 1]}},
        '6.12': {'proportional': {'error_um': [4.0, 1]}, 'switched': {'error_um': [4.1, 1]}},
    })
    checks = {(c.table, c.metric): c for c in ordering_checks(ours, thesis)}
    assert checks['6.1', 'error_nm'].kept
    assert checks['6.1', 'overshoot_pct'].kept  # signed: undershoot below overshoot
    assert not checks['6.3', 'error_nm'].kept  # thesis PC > SGC, ours PC < SGC
    assert checks['6.10', 'error_um'].thesis_order == '~'  # 18.1 vs 18.23: within 5 %
    assert checks['6.10', 'error_um'].kept
    assert checks['6.12', 'error_um'].ours_order == '~'  # 4.0 vs 4.1
    assert checks['6.12', 'error_um'].kept
    assert [c.table for c in ordering_checks(ours, thesis)][:2] == ['6.1', '6.1']
    assert [c.table for c in ordering_checks(ours, thesis)][-1] == '6.12'


def test_fmt_three_significant_figures_as_the_thesis_prints() -> None:
    assert fmt(0.76) == '0.760'  # Table 6.1: 3.26 +- 0.760
    assert fmt(1650.3) == '1650'  # Table 6.3: 1650 +- 436
    assert fmt(133.33) == '133'
    assert fmt(-0.00265) == '-0.00265'
    assert fmt(0.000608) == '0.000608'
    assert fmt(math.nan) == 'n/a'
    assert fmt(None) == 'n/a'
