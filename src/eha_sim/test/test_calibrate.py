import copy
import math
from dataclasses import replace

import numpy as np
import pytest

from eha_sim.campaign.calibrate import main
from eha_sim.campaign.calibration import (
    DE_MEMBERS_PER_PARAMETER,
    FREE_PARAMETERS,
    OPT_IN_PARAMETERS,
    cell_cost,
    claims_cost,
    free_parameters,
    initial_population,
    initial_simplex,
    table_cost,
    with_free_parameters,
    write_best,
)
from eha_sim.campaign.fidelity import (
    FidelityCell,
    OrderingCheck,
    fidelity_cells,
    judge,
    load_thesis_results,
    ordering_checks,
    simulate_runs,
)
from eha_sim.campaign.scenarios import load_scenarios
from eha_sim.plant.model import PlantParameters, default_parameters


def _thesis_as_results(thesis: dict) -> dict:
    """A results document whose PC and SGC means are the thesis's own."""
    return {'tables': {table: {c: copy.deepcopy(spec[c]) for c in ('switched', 'proportional')}
                       for table, spec in thesis['tables'].items()}}


def test_the_thesis_itself_costs_nothing_over_its_44_pc_and_sgc_cells():
    thesis = load_thesis_results()
    results = _thesis_as_results(thesis)
    cells = fidelity_cells(results, thesis)
    # 14 error cells per controller, settling time and overshoot for Tables 6.1-6.4.
    assert len(cells) == 2 * 14 + 2 * 2 * 4
    assert {c.controller for c in cells} == {'proportional', 'switched'}
    assert table_cost(cells, ordering_checks(results, thesis)) == 0.0
    # Table 6.1's SGC error doubled costs log(2)^2.
    results['tables']['6.1']['switched']['error_nm'] = [266.0, 53.7]
    assert table_cost(fidelity_cells(results, thesis), ordering_checks(results, thesis)) == \
        pytest.approx(math.log(2) ** 2)


def test_cell_cost_factor_of_two_small_values_and_sign():
    assert cell_cost(800.0, 400.0, 'error_nm') == pytest.approx(math.log(2) ** 2)
    assert cell_cost(400.0, 400.0, 'error_nm') == 0.0
    # Under 100 nm, 50 nm off costs 1 even when the ratio is large, in either unit.
    assert cell_cost(10.0, 50.0, 'error_nm') == pytest.approx(min(math.log(5) ** 2, 0.8 ** 2))
    assert cell_cost(0.01, 0.05, 'error_um') == pytest.approx(cell_cost(10.0, 50.0, 'error_nm'))
    assert cell_cost(2.0, 1.0, 'error_um') == pytest.approx(math.log(2) ** 2)
    # An overshoot of the wrong sign costs more than any same-sign factor of 2.
    assert cell_cost(0.5, -11.0, 'overshoot_pct') > cell_cost(-22.0, -11.0, 'overshoot_pct')
    assert cell_cost(math.nan, 3.4, 'settle_s') == 4.0
    # No cell costs more than one without a value: a zero error is a miss, not a disaster.
    assert cell_cost(1e-9, 133.0, 'error_nm') == 4.0
    assert cell_cost(133.0 * math.exp(1.9), 133.0, 'error_nm') == pytest.approx(1.9 ** 2)


def test_each_ordering_the_report_finds_not_kept_costs_one():
    cell = FidelityCell('6.1', 'switched', 'error_nm', 133.0, 266.0, 2.0, True, '')
    kept = OrderingCheck('6.1', 'error_nm', 400.0, 133.0, 800.0, 266.0, '>',
                         '>', True)
    flipped = OrderingCheck('6.2', 'error_nm', 367.0, 216.0, 100.0, 200.0, '>',
                            '<', False)
    assert table_cost([cell], [kept]) == pytest.approx(math.log(2) ** 2)
    assert table_cost([cell], [kept, flipped]) == pytest.approx(math.log(2) ** 2 + 1)


def test_the_shipped_default_is_the_calibrated_plant_within_the_search_bounds():
    calibrated = default_parameters()
    assert calibrated != PlantParameters()
    for p in FREE_PARAMETERS:
        assert p.low <= getattr(calibrated, p.name) <= p.high or getattr(calibrated, p.name) == 0


def test_best_point_is_written_at_full_precision(tmp_path):
    # An interrupted fit keeps its best point exactly, not as printed digits.
    params = replace(default_parameters(), static_friction=13.123456789012345,
                     cross_port_leakage=1.8599999999999996e-13)
    out = tmp_path / 'best.yaml'
    write_best(out, {'cost': 1.5, 'tables': 1.0, 'identified': 0.5, 'params': params}, 3, 7)
    assert PlantParameters.from_yaml(out) == params
    assert 'evaluation 7' in out.read_text()
    assert 'claims' not in out.read_text()
    write_best(out, {'cost': 1.5, 'tables': 1.0, 'identified': 0.5, 'params': params}, 3, 7, 2.0)
    assert PlantParameters.from_yaml(out) == params
    assert "text's claims about the fuzzy controller\n# (2 per claim not kept" in out.read_text()


def test_differential_evolution_starts_from_a_seeded_scatter_around_the_start():
    bounds = [(math.log(p.low), math.log(p.high)) for p in FREE_PARAMETERS]
    x0 = np.array([(low + high) / 2 for low, high in bounds])
    x0[0] = bounds[0][1]  # on a bound: the scatter is clipped into the box
    members = DE_MEMBERS_PER_PARAMETER * len(bounds)
    population = initial_population(x0, bounds, 0.1, members)
    assert population.shape == (members, len(bounds))
    np.testing.assert_array_equal(population[0], x0)
    low, high = np.array(bounds).T
    assert np.all((population >= low) & (population <= high))
    spread = np.std(population[1:, 1:], axis=0) / (high - low)[1:]
    assert np.all((spread > 0.05) & (spread < 0.2))
    np.testing.assert_array_equal(initial_population(x0, bounds, 0.1, members), population)


def test_a_candidate_stays_in_its_bounds_and_slides_below_its_breakaway():
    names = [p.name for p in FREE_PARAMETERS]
    x = np.array([math.log(p.high) + 1.0 for p in FREE_PARAMETERS])  # past every bound
    x[names.index('static_friction')] = math.log(5.0)
    params = with_free_parameters(PlantParameters(), x, FREE_PARAMETERS)
    # Each at its upper bound, but the 40 N Coulomb friction cannot exceed the 5 N breakaway.
    expected = {p.name: p.high for p in FREE_PARAMETERS} | {'static_friction': 5.0,
                                                            'coulomb_friction': 5.0}
    assert {n: getattr(params, n) for n in names} == pytest.approx(expected)


def test_the_low_speed_slip_is_fitted_only_when_named():
    assert [p.name for p in free_parameters()] == [
        p.name for p in FREE_PARAMETERS if p.name not in OPT_IN_PARAMETERS]
    free = free_parameters(['pump_rest_slip', 'static_friction'])
    base = default_parameters()
    params = with_free_parameters(base, np.log([3e-13, 1.0]), free)
    # The named ones move; the Coulomb friction follows its breakaway down; nothing else moves.
    assert (params.pump_rest_slip, params.static_friction) == pytest.approx((3e-13, 1.0))
    assert params.coulomb_friction == 1.0
    assert replace(params, pump_rest_slip=base.pump_rest_slip,
                   static_friction=base.static_friction,
                   coulomb_friction=base.coulomb_friction) == base
    with pytest.raises(ValueError, match='unknown free parameter.*mass'):
        free_parameters(['mass'])


def test_each_text_claim_not_kept_costs_one():
    thesis = load_thesis_results()
    runs = simulate_runs(default_parameters(), [1], log=None,
                         scenarios={'step_1cm': replace(load_scenarios()['step_1cm'],
                                                        duration=3.0)})
    # Without fuzzy runs there is no claim to keep or break.
    assert claims_cost(runs, thesis) == (0.0, [])


def test_nelder_mead_starts_one_step_along_each_parameter_inside_the_box():
    bounds = [(0.0, 1.0), (0.0, 1.0)]
    simplex = initial_simplex(np.array([0.5, 0.9]), bounds, 0.25)
    # The second parameter cannot step up past its bound: it steps down instead.
    np.testing.assert_allclose(simplex, [[0.5, 0.9], [0.75, 0.9], [0.5, 0.65]])


def test_a_run_that_never_settles_counts_at_its_record_end():
    # 0.5 s after a 1 cm step no controller is within 50 nm yet (the rise alone takes 0.3 s
    # to 95 %): the cell is the record's 1.5 s, not a missing value that the fit would skip.
    short = replace(load_scenarios()['step_1cm'], duration=1.5)
    runs = simulate_runs(default_parameters(), [1], log=None, scenarios={'step_1cm': short})
    _, cells, _ = judge(runs, load_thesis_results())
    ours = {(c.controller, c.metric): c.ours for c in cells}
    assert ours['proportional', 'settle_s'] == 1.5
    assert ours['switched', 'settle_s'] == 1.5
    assert ours['proportional', 'error_nm'] > 1e3  # still on its way in


@pytest.mark.parametrize('argv, message', [
    (['--seeds', '0'], 'argument --seeds: must be at least 1, got 0'),
    (['--evaluations', '0'], 'argument --evaluations: must be at least 1, got 0'),
    (['--jobs', '1.5'], "argument --jobs: must be an integer, got '1.5'"),
    (['--first-seed', '-1'], 'argument --first-seed: must be non-negative, got -1'),
])
def test_bad_counts_and_seeds_are_refused_by_the_parser(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exited:
        main([*argv, '--out', str(tmp_path / 'fit.yaml')])
    assert exited.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / 'fit.yaml').exists()


@pytest.mark.parametrize('argv, message', [
    (['--simplex', '0'], '--simplex must lie in (0, 1]'),
    (['--start', '/nonexistent/plant.yaml'], 'No such file'),
    (['--free', 'static_friction,mass'], '--free: unknown free parameter(s) mass'),
    (['--claims-weight', '-1'], '--claims-weight must be a non-negative number'),
    (['--claims-weight', 'nan'], '--claims-weight must be a non-negative number'),
])
def test_a_bad_simplex_or_start_is_refused_with_a_message(argv, message, tmp_path, capsys):
    assert main([*argv, '--out', str(tmp_path / 'fit.yaml')]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / 'fit.yaml').exists()
