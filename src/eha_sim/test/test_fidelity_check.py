from dataclasses import replace

import pytest

from eha_sim.campaign import fidelity_check
from eha_sim.campaign.fidelity import UNTHRESHOLDED_KEY, load_thesis_results, simulate_runs
from eha_sim.campaign.fidelity_check import main
from eha_sim.campaign.held_out import check, format_check, format_claims
from eha_sim.campaign.measurement import RunMetrics
from eha_sim.campaign.scenarios import load_scenarios
from eha_sim.plant.model import default_parameters

STEP_10UM = {'metrics': {'kind': 'step'}, 'duration': 8.0}


def _run(controller: str, seed: int, error_nm: float, variant: str | None = None
         ) -> RunMetrics:
    return RunMetrics(bag=None, scenario='step_10um', variant=variant or controller,
                      controller=controller, mode='batch', seed=seed, table='6.4',
                      kind='step', definition=STEP_10UM, values={'error_nm': error_nm})


def _campaign(switched_gain_errors: list[float]) -> list[RunMetrics]:
    return [_run('proportional', seed, 1167.0) for seed in range(1, 21)] + [
        _run('switched_gain', seed, error) for seed, error in
        zip(range(1, 21), switched_gain_errors, strict=True)]


def test_the_all_runs_mean_is_judged_and_each_block_of_ten_runs_counted():
    # Table 6.4 SGC: thesis 50 nm, the goal is within 50 nm. Seeds 1-10 end 120 nm off (a
    # 10-run mean that misses), seeds 11-20 40 nm: the 20-run mean, 80 nm, meets it.
    result = check(_campaign([120.0] * 10 + [40.0] * 10), load_thesis_results())
    cells = {(c.cell.controller, c.cell.metric): c for c in result.cells}
    switched = cells['switched', 'error_nm']
    assert switched.cell.ours == pytest.approx(80.0)
    assert switched.cell.meets_goal
    assert switched.blocks_met == 1
    assert switched.standard_error == pytest.approx(41.04 / 20 ** 0.5, rel=1e-3)
    assert cells['proportional', 'error_nm'].blocks_met == 2
    assert (result.blocks, result.blocks_all_cells, result.cells_met_per_block) == (2, 1, [1, 2])
    assert result.orderings_kept == result.orderings == 1
    assert result.passed
    # The cell met in fewer blocks is listed first.
    assert result.cells[0] is switched
    assert '20-run means (seeds 1-20): 2/2 cells meet the goal' in format_check(result)[0]


def test_a_missed_all_runs_mean_fails_the_check_and_comes_first():
    result = check(_campaign([160.0] * 20), load_thesis_results())
    assert not result.passed
    assert not result.cells[0].cell.meets_goal
    assert result.cells[0].blocks_met == 0
    assert 'MISSED' in format_check(result)[3]


def test_runs_are_measured_as_the_report_measures_a_bag():
    short = replace(load_scenarios()['step_1cm'], duration=1.5)
    runs = simulate_runs(default_parameters(), [7], log=None,
                         scenarios={'step_1cm': short})
    assert sorted(r.controller for r in runs) == ['proportional', 'switched_gain']
    assert {(r.seed, r.table, r.bag) for r in runs} == {(7, '6.1', None)}
    # 0.5 s after the step the load is still on its way in (see test_calibrate).
    assert all(r.values['error_nm'] > 1e3 for r in runs)


@pytest.mark.parametrize('argv, message', [
    (['--runs', '0'], 'argument --runs: must be at least 1, got 0'),
    (['--jobs', 'two'], "argument --jobs: must be an integer, got 'two'"),
    (['--first-seed', '-1'], 'argument --first-seed: must be non-negative, got -1'),
])
def test_bad_arguments_are_refused_with_a_message(argv, message, capsys):
    with pytest.raises(SystemExit) as exited:
        main(argv)
    assert exited.value.code == 2
    assert message in capsys.readouterr().err


def test_an_unreadable_plant_config_is_refused_with_a_message(capsys):
    assert main(['--plant-config', '/nonexistent/plant.yaml']) == 2
    assert 'No such file' in capsys.readouterr().err


def _fuzzy_runs(errors_nm: float, unthresholded_nm: float) -> list[RunMetrics]:
    return [_run('fuzzy', seed, errors_nm) for seed in range(1, 21)] + [
        _run('fuzzy', seed, unthresholded_nm, UNTHRESHOLDED_KEY) for seed in range(1, 21)]


def test_the_claims_are_judged_on_the_all_runs_means():
    # Table 6.4: PC 1167 nm, SGC 80 nm; fuzzy 30 nm (best), 500 nm without the threshold.
    runs = _campaign([120.0] * 10 + [40.0] * 10) + _fuzzy_runs(30.0, 500.0)
    lines = format_claims(runs, load_thesis_results())
    assert lines[0] == 'text claims about the fuzzy controller: 2/2 kept (seeds 1-20)'
    assert lines[1].split()[:3] == ['best', '6.4', 'kept']
    assert lines[2].split()[:3] == ['too_slow', '6.4', 'kept']
    # Worse than the SGC, and no slower without the threshold.
    lines = format_claims(_campaign([40.0] * 20) + _fuzzy_runs(60.0, 70.0),
                          load_thesis_results())
    assert lines[0].startswith('text claims about the fuzzy controller: 0/2 kept')
    assert [line.split()[2] for line in lines[1:]] == ['NOT', 'NOT']


def test_claims_print_the_fuzzy_runs_beside_the_cells(monkeypatch, capsys):
    seen = {}

    def table_runs(params, seeds, pool):
        seen['table'] = list(seeds)
        return _campaign([40.0] * len(seeds))

    def claim_runs(params, seeds, pool, log=None):
        seen['claims'] = list(seeds)
        return _fuzzy_runs(30.0, 500.0)[:len(seeds)]

    monkeypatch.setattr(fidelity_check, 'simulate_runs', table_runs)
    monkeypatch.setattr(fidelity_check, 'simulate_claim_runs', claim_runs)
    assert main(['--runs', '20', '--first-seed', '1', '--jobs', '1', '--claims']) == 0
    out = capsys.readouterr().out
    assert seen == {'table': list(range(1, 21)), 'claims': list(range(1, 21))}
    assert '20-run means (seeds 1-20): 2/2 cells meet the goal' in out
    assert 'text claims about the fuzzy controller: 1/1 kept' in out
    assert 'not evaluated: too_slow (6.4): no fuzzy without the 1 rpm threshold runs' in out
    # Without --claims no fuzzy run is made.
    seen.clear()
    assert main(['--runs', '20', '--first-seed', '1', '--jobs', '1']) == 0
    assert 'claims' not in seen
    assert 'text claims' not in capsys.readouterr().out
