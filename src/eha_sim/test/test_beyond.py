import dataclasses

import numpy as np
import pytest

from eha_sim.batch.runner import simulate
from eha_sim.campaign.analysis import run_metrics
from eha_sim.campaign.robustness import default_scenarios_path
from eha_sim.campaign.scenarios import load_scenarios
from eha_sim.plant.model import PlantParameters
from eha_sim.plant.transducer import PressureTransducer

BEYOND = load_scenarios(default_scenarios_path())
THESIS = load_scenarios()


def test_beyond_holds_the_thesis_spring_tests_and_a_60_s_hold():
    spring = {name: s for name, s in THESIS.items() if s.load.get('spring')}
    assert sorted(s.table for s in spring.values()) == sorted(f'6.{i}' for i in range(9, 15))
    for name, scenario in spring.items():
        ours = BEYOND[name]
        assert dataclasses.replace(ours, controllers=scenario.controllers,
                                   controller_variants=scenario.controller_variants) == scenario
        assert ours.controllers == (*scenario.controllers, 'load_compensated')
    hold = BEYOND['spring_hold_280n_60s']
    assert hold.duration >= 60.0
    params = hold.plant_parameters(PlantParameters())
    force = params.spring_rate * (hold.start_position - params.spring_contact_position) \
        + params.spring_offset
    assert force == pytest.approx(285.0, abs=10.0)  # section 6.2: 280 N at 3 cm


def test_the_transducer_adds_its_noise_and_steps_in_its_resolution():
    params = PlantParameters(pressure_noise=2000.0, pressure_resolution=534.0)
    true = np.full(20000, 554e3)
    readings = PressureTransducer(params, seed=4).measure(true)
    assert np.allclose(readings / 534.0, np.round(readings / 534.0))
    # quantisation adds q^2 / 12 to the noise's variance
    assert readings.std() == pytest.approx(np.hypot(2000.0, 534.0 / np.sqrt(12)), rel=0.03)
    assert readings.mean() == pytest.approx(554e3, abs=50.0)
    again = PressureTransducer(params, seed=4)
    assert np.array_equal(np.concatenate([again.measure(true[:7]), again.measure(true[7:])]),
                          readings)
    one = PressureTransducer(params, seed=4)
    assert [one.measure_one(554e3) for _ in range(5)] == list(readings[:5])
    exact = PressureTransducer(dataclasses.replace(params, pressure_noise=0.0,
                                                   pressure_resolution=0.0), seed=4)
    assert np.array_equal(exact.measure(true), true)


def test_the_transducer_does_not_change_the_thesis_controllers_runs():
    scenario = dataclasses.replace(THESIS['spring_step_100um_bias_3cm'], duration=1.5)
    runs = [simulate(scenario, 'switched_gain', 3, plant_parameters=PlantParameters(
        pressure_noise=noise)).control['position'] for noise in (0.0, 5000.0)]
    assert np.array_equal(*runs)


def _error(name, controller, seed=1):
    scenario = BEYOND[name]
    record = simulate(scenario, controller, seed)
    return run_metrics(scenario.metrics, scenario.make_reference(), record.time,
                       record.control['position'], record.control['reference'])['error']


def test_load_compensated_holds_280_n_to_well_under_a_micron():
    # Table 6.11's 280 N: the thesis's switched-gain controller stays 18 um short; the
    # leakage xi (p1 - p2) alone needs 0.012 V, 3.4 um of error at 3585 V/m.
    switched = _error('spring_step_100um_bias_3cm', 'switched_gain')
    ours = _error('spring_step_100um_bias_3cm', 'load_compensated')
    assert switched > 10e-6
    assert ours < 0.5e-6


def test_load_compensated_tracks_the_loaded_sine_closer_than_the_fuzzy_controller():
    fuzzy = _error('spring_sine_1cm_bias_2cm', 'fuzzy')
    ours = _error('spring_sine_1cm_bias_2cm', 'load_compensated')
    assert ours < fuzzy / 2
