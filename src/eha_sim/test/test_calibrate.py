import math
from dataclasses import replace

import numpy as np
import pytest

from eha_sim.batch import load_scenarios
from eha_sim.calibrate import (
    DE_MEMBERS_PER_PARAMETER,
    FREE_PARAMETERS,
    _population,
    cell_cost,
    ordering_flips,
    simulate_cells,
    thesis_cells,
    total_cost,
    write_best,
)
from eha_sim.plant import PlantParameters, default_parameters


def test_thesis_cells_are_the_pc_and_sgc_rows_in_si_units_without_fuzzy():
    cells = thesis_cells()
    assert cells[('6.1', 'switched_gain', 'error')] == pytest.approx(133e-9)
    assert cells[('6.10', 'proportional', 'error')] == pytest.approx(18.1e-6)
    assert cells[('6.4', 'proportional', 'overshoot_pct')] == pytest.approx(-11.0)
    assert {key[1] for key in cells} == {'proportional', 'switched_gain'}
    # 14 error cells per controller, settling time and overshoot for Tables 6.1-6.4.
    assert len(cells) == 2 * 14 + 2 * 2 * 4


def test_cell_cost_factor_of_two_small_values_and_sign():
    assert cell_cost(800e-9, 400e-9, 'error') == pytest.approx(math.log(2) ** 2)
    assert cell_cost(400e-9, 400e-9, 'error') == 0.0
    # Under 100 nm, 50 nm off costs 1 even when the ratio is large.
    assert cell_cost(10e-9, 50e-9, 'error') == pytest.approx(min(math.log(5) ** 2, 0.8 ** 2))
    # An overshoot of the wrong sign costs more than any same-sign factor of 2.
    assert cell_cost(0.5, -11.0, 'overshoot_pct') > cell_cost(-22.0, -11.0, 'overshoot_pct')
    assert cell_cost(math.nan, 3.4, 'settle_s') == 4.0
    # No cell costs more than one without a value: a zero error is a miss, not a disaster.
    assert cell_cost(1e-18, 133e-9, 'error') == 4.0
    assert cell_cost(133e-9 * math.exp(1.9), 133e-9, 'error') == pytest.approx(1.9 ** 2)


def test_ordering_flip_is_counted_and_ties_are_not():
    thesis = {('6.1', 'proportional', 'error'): 400e-9,
              ('6.1', 'switched_gain', 'error'): 133e-9,
              ('6.10', 'proportional', 'error'): 18.1e-6,
              ('6.10', 'switched_gain', 'error'): 18.23e-6}
    kept = {('6.1', 'proportional', 'error'): 900e-9, ('6.1', 'switched_gain', 'error'): 90e-9,
            ('6.10', 'proportional', 'error'): 20e-6, ('6.10', 'switched_gain', 'error'): 19e-6}
    flipped = dict(kept)
    flipped[('6.1', 'switched_gain', 'error')] = 1e-6
    assert ordering_flips(kept, thesis) == 0
    assert ordering_flips(flipped, thesis) == 1
    assert total_cost(flipped, thesis) > total_cost(kept, thesis) + 1
    # A tie on our side is kept too, as the report's ordering check has it (Table 6.12:
    # both controllers act alike 18 um off the reference; thesis 5.58 and 3.98 um).
    thesis[('6.12', 'proportional', 'error')] = 5.58e-6
    thesis[('6.12', 'switched_gain', 'error')] = 3.98e-6
    tied = kept | {('6.12', 'proportional', 'error'): 2.389e-6,
                   ('6.12', 'switched_gain', 'error'): 2.393e-6}
    assert ordering_flips(tied, thesis) == 0
    tied[('6.12', 'switched_gain', 'error')] = 2.6e-6
    assert ordering_flips(tied, thesis) == 1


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


def test_differential_evolution_starts_from_a_seeded_scatter_around_the_start():
    bounds = [(math.log(p.low), math.log(p.high)) for p in FREE_PARAMETERS]
    x0 = np.array([(low + high) / 2 for low, high in bounds])
    x0[0] = bounds[0][1]  # on a bound: the scatter is clipped into the box
    members = DE_MEMBERS_PER_PARAMETER * len(bounds)
    population = _population(x0, bounds, 0.1, members)
    assert population.shape == (members, len(bounds))
    np.testing.assert_array_equal(population[0], x0)
    low, high = np.array(bounds).T
    assert np.all((population >= low) & (population <= high))
    spread = np.std(population[1:, 1:], axis=0) / (high - low)[1:]
    assert np.all((spread > 0.05) & (spread < 0.2))
    np.testing.assert_array_equal(_population(x0, bounds, 0.1, members), population)


def test_a_run_that_never_settles_counts_at_its_record_end():
    # 0.5 s after a 1 cm step no controller is within 50 nm yet (the rise alone takes 0.3 s
    # to 95 %): the cell is the record's 1.5 s, not a missing value that the fit would skip.
    short = replace(load_scenarios()['step_1cm'], duration=1.5)
    ours = simulate_cells(default_parameters(), [1], scenarios={'step_1cm': short})
    assert ours['6.1', 'proportional', 'settle_s'] == 1.5
    assert ours['6.1', 'switched_gain', 'settle_s'] == 1.5
    assert ours['6.1', 'proportional', 'error'] > 1e-6  # still on its way in
