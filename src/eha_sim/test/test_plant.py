"""Tests of the nonlinear plant against the thesis, python-control and physics limits."""

from __future__ import annotations

import math
from dataclasses import astuple, fields, replace

import control as ct
import numpy as np
import pytest
import yaml
from scipy.optimize import brentq

from eha_sim.plant.friction import strengthened_velocity, stribeck_weight
from eha_sim.plant.model import (
    DEFAULT_CONFIG,
    ENCODER_MODULUS,
    RPM_PER_VOLT,
    TRUTH_FIELDS,
    Plant,
    PlantParameters,
    PlantTruth,
)

DEFAULTS = PlantParameters()
MID = DEFAULTS.stroke / 2
TICK = 1e-3
FRICTIONLESS = {'coulomb_friction': 0.0, 'static_friction': 0.0, 'tooth_dip_compliance': 0.0,
                'pump_flow_ripple': 0.0}
NO_SPREAD = {'static_friction_spread_run': 0.0, 'static_friction_spread_event': 0.0}


def make(**changes: object) -> PlantParameters:
    return replace(DEFAULTS, **changes)


def linear_models(p: PlantParameters) -> dict[str, ct.TransferFunction]:
    """Appendix D Eqs. 2, 4 and 6 assembled with python-control from the same parameters."""
    s = ct.tf('s')
    pressure = 1 / (p.volume / (2 * p.bulk_modulus) * s + p.cross_port_leakage + p.leakage / 2)
    load = 1 / (p.mass * s + p.viscous_friction)
    gv = ct.tf([p.gv_numerator_s, p.motor_gain], [p.gv_denominator_s2, p.gv_denominator_s, 1])
    x_per_flow = ct.feedback(pressure * p.area * load, p.area) / s
    x_per_force = ct.feedback(load, p.area * pressure * p.area) / s
    return {'G_V': gv, 'G_H': x_per_flow, 'X/U': p.pump_displacement * gv * x_per_flow,
            'X/F': x_per_force}


def run(plant: Plant, demands_rpm: np.ndarray) -> np.ndarray:
    """Return the true positions after each 1 ms tick."""
    return plant.advance_many(TICK, np.asarray(demands_rpm, dtype=float))[1]


# Parameters and configuration.

def test_config_file_holds_the_defaults_with_sources() -> None:
    assert PlantParameters.from_yaml(DEFAULT_CONFIG) == DEFAULTS
    text = DEFAULT_CONFIG.read_text(encoding='utf-8')
    keys = [line for line in text.splitlines() if line and line[0].isalpha()]
    assert len(keys) == len(DEFAULTS.to_mapping())
    assert all('#' in line for line in keys)


def test_yaml_round_trip(tmp_path) -> None:
    params = make(input_mode='analog', spring_attached=True, pump_tooth_count=9,
                  static_friction=30.0, encoder_preset=123456)
    path = tmp_path / 'plant.yaml'
    path.write_text(params.to_yaml(), encoding='utf-8')
    assert PlantParameters.from_yaml(path) == params


def test_a_malformed_yaml_file_is_refused_by_name(tmp_path) -> None:
    path = tmp_path / 'plant.yaml'
    path.write_text('static_friction: [22\n', encoding='utf-8')
    with pytest.raises(ValueError, match=r'plant\.yaml is not valid YAML'):
        PlantParameters.from_yaml(path)


@pytest.mark.parametrize(('changes', 'name'), [
    ({'mass': -1.0}, 'mass'),
    ({'leakage': float('nan')}, 'leakage'),
    ({'static_friction': 1.0}, 'static_friction'),
    ({'input_mode': 'serial'}, 'input_mode'),
    ({'initial_position': 0.2}, 'initial_position'),
    ({'pump_tooth_count': 12.5}, 'pump_tooth_count'),
    ({'spring_attached': 'yes'}, 'spring_attached'),
    ({'time_step': 0.01}, 'time_step'),
    ({'initial_pressure': 1e5}, 'initial_pressure'),
    ({'volume': 1e-5}, 'volume'),
    ({'static_friction_spread_event': 1.5}, 'static_friction_spread_event'),
    ({'turbulent_slip_fraction': 1.5}, 'turbulent_slip_fraction'),
    ({'turbulent_slip_fraction': -0.1}, 'turbulent_slip_fraction'),
    ({'turbulent_slip_transition': 0.0}, 'turbulent_slip_transition'),
    ({'turbulent_slip_reference': -1.0}, 'turbulent_slip_reference'),
])
def test_invalid_parameters_name_the_field(changes: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        make(**changes)


def test_mapping_errors() -> None:
    with pytest.raises(ValueError, match='unknown plant parameter.*bulk_modulos'):
        PlantParameters.from_mapping({'bulk_modulos': 2e8})
    with pytest.raises(ValueError, match='mapping'):
        PlantParameters.from_mapping(yaml.safe_load('[1, 2]'))
    assert PlantParameters.from_mapping({'mass': 25}).mass == 25.0


# Small-signal behaviour against the linear model (appendix D Eqs. 2-7, appendix E Eq. 4).

def _linear_error(params: PlantParameters, drive: str) -> float:
    """Largest deviation from python-control over 0.5 s, relative to the response's peak."""
    models = linear_models(params)
    time = np.arange(0, 501) * TICK
    plant = Plant(params)
    if drive == 'flow':
        flow = params.pump_displacement * 2.0
        plant.set_flow_disturbance(flow)
        sim = run(plant, np.zeros(500)) - MID
        ref = ct.step_response(flow * models['G_H'], time).outputs[1:]
    elif drive == 'demand':
        sim = run(plant, np.full(500, 0.1 * RPM_PER_VOLT)) - MID
        ref = ct.step_response(0.1 * models['X/U'], time).outputs[1:]
    elif drive == 'speed':
        sim = []
        for _ in range(500):
            plant.advance(TICK, 0.1 * RPM_PER_VOLT)
            sim.append(plant.truth().pump_speed)
        ref = ct.step_response(0.1 * models['G_V'], time).outputs[1:]
    else:
        plant.add_force_pulse(0.0, 0.01, 40.0)
        sim = run(plant, np.zeros(500)) - MID
        fine = np.arange(0, 500001) * 1e-6
        ref = ct.forced_response(models['X/F'], fine, np.where(fine < 0.01, 40.0, 0.0))
        ref = ref.outputs[::1000][1:]
    return float(np.max(np.abs(np.asarray(sim) - ref)) / np.max(np.abs(ref)))


@pytest.mark.parametrize(('drive', 'tolerance'), [
    ('flow', 1e-3), ('demand', 1e-3), ('speed', 5e-3), ('force', 1e-2)])
def test_small_signal_response_matches_linear_model(drive: str, tolerance: float) -> None:
    params = make(**FRICTIONLESS)
    error = _linear_error(params, drive)
    assert error < tolerance
    # The remaining difference is the integrator's: it halves with the step.
    halved = _linear_error(replace(params, time_step=params.time_step / 2), drive)
    assert 1.6 < error / halved < 2.4


def test_open_loop_dc_velocity_gain() -> None:
    # Appendix E section 5: 0.0136 m/s/V; the model's is Dp Km / A = 0.013590 m/s/V less the
    # leakage driven by the friction pressure (< 0.1 %). Default friction is on.
    plant = Plant()
    x = run(plant, np.full(1000, 1.0 * RPM_PER_VOLT))
    gain = (x[-1] - x[499]) / 0.5
    p = DEFAULTS
    assert gain == pytest.approx(0.0136, rel=0.01)
    assert gain == pytest.approx(p.pump_displacement * p.motor_gain / p.area, rel=2e-3)


# Friction.

def test_tiny_demand_stays_stuck_until_breakaway() -> None:
    params = make(**NO_SPREAD)
    bit = 4000 / 32767  # rpm per bit of the speed word
    # One bit: the pump's flow would need ~1000 s to raise the friction's 8 N.
    plant = Plant(params)
    assert np.all(run(plant, np.full(3000, bit)) == MID)
    plant = Plant(params)
    breakaway_pressure = None
    for _ in range(3000):
        plant.advance(TICK, 3 * bit)
        truth = plant.truth()
        if truth.position != MID:
            break
        breakaway_pressure = truth.pressure_difference
    else:
        pytest.fail('the load never broke away')
    # Held exactly still while A (p1 - p2) stayed below the breakaway force.
    assert params.area * breakaway_pressure == pytest.approx(params.static_friction, rel=0.02)
    assert plant.time > 0.1


def test_stuck_load_holds_a_force_below_breakaway() -> None:
    plant = Plant(make(**NO_SPREAD))
    plant.set_external_force(0.75 * DEFAULTS.static_friction)
    positions = run(plant, np.zeros(2000))
    assert np.all(positions == MID)
    assert plant.truth().friction_force == pytest.approx(-0.75 * DEFAULTS.static_friction)


def test_breakaway_force_spread_per_run() -> None:
    values = []
    for seed in range(300):
        plant = Plant(seed=seed)
        values.append(plant.get_state()['breakaway_force'])
    values = np.array(values) / DEFAULTS.static_friction
    expected = math.hypot(DEFAULTS.static_friction_spread_run,
                          DEFAULTS.static_friction_spread_event)
    assert np.mean(values) == pytest.approx(1.0, abs=0.03)
    assert np.std(values) == pytest.approx(expected, rel=0.2)


# External loads, leakage and disturbances (section 6.2, appendix D Eqs. 14-15).

@pytest.mark.parametrize(('position', 'force'), [
    (0.01, 87.4), (0.02, 186.2), (0.03, 285.0), (0.0005, 0.0), (0.0, 0.0)])
def test_spring_force(position: float, force: float) -> None:
    plant = Plant(make(spring_attached=True))
    plant.reset(initial_position=position)
    # Section 6.2: Force = 9.88 X_mm - 11.4 N, pushing the load back (towards -x).
    assert plant.truth().external_force == pytest.approx(-force, abs=1e-9)


def test_leakage_sets_the_pump_speed_that_holds_a_load() -> None:
    p = make(**FRICTIONLESS)
    force = -200.0
    dp = -force / p.area
    leak = (2 * p.cross_port_leakage + p.leakage) / 2 * dp
    hold_rpm = leak / p.pump_displacement / p.motor_gain * RPM_PER_VOLT
    drift = {}
    for demand in (0.0, hold_rpm):
        plant = Plant(p)
        plant.set_external_force(force)
        x = run(plant, np.full(3000, demand))
        drift[demand] = (x[-1] - x[999]) / 2.0
    assert drift[0.0] == pytest.approx(-leak / p.area, rel=0.02)
    assert abs(drift[hold_rpm]) < 0.01 * leak / p.area


def _drift_at_pump_speed(params: PlantParameters, force: float, omega: float) -> float:
    """Load speed (m/s) under ``force`` with the motor held at ``omega`` rad/s (no friction)."""
    plant = Plant(params)
    plant.set_external_force(force)
    x = run(plant, np.full(3000, omega / params.motor_gain * RPM_PER_VOLT))
    return (x[-1] - x[999]) / 2.0


@pytest.mark.parametrize('lift_ratio', [0.0, 1.0, 10.0])
def test_low_speed_pump_slip_adds_to_the_leakage_as_the_bearings_lift_fades(
        lift_ratio: float) -> None:
    # Net flow Dp w - (xi + xi_r / (1 + (w / w_l)^2) + L / 2) dp drives the load (A v).
    xi_r, w_l, force = 4e-13, 0.2, -100.0
    p = make(pump_rest_slip=xi_r, pump_lift_speed=w_l, **FRICTIONLESS)
    omega = lift_ratio * w_l
    dp = -force / p.area
    slip = p.cross_port_leakage + xi_r / (1.0 + lift_ratio ** 2) + p.leakage / 2
    expected = (p.pump_displacement * omega - slip * dp) / p.area
    assert _drift_at_pump_speed(p, force, omega) == pytest.approx(expected, rel=0.02)
    # At rest the pump leaks xi + xi_r; ten lift speeds up it is nearly the plain pump.
    plain = _drift_at_pump_speed(make(**FRICTIONLESS), force, omega)
    if lift_ratio == 0.0:
        assert plain == pytest.approx(-(p.cross_port_leakage + p.leakage / 2) * dp / p.area,
                                      rel=0.02)
        assert abs(expected) > 3 * abs(plain)
    if lift_ratio == 10.0:
        assert abs(expected - plain) < 0.02 * abs(plain)


def test_the_lift_speed_does_nothing_without_rest_slip() -> None:
    demands = np.r_[np.full(300, 1.0), np.full(300, -3.0), np.zeros(400)]
    slow, fast = (run(Plant(make(pump_lift_speed=w_l), seed=3), demands)
                  for w_l in (0.01, 5.0))
    assert np.array_equal(slow, fast)
    on = run(Plant(make(pump_rest_slip=4e-13, pump_lift_speed=0.2), seed=3), demands)
    assert not np.array_equal(slow, on)


def _slip_at_rest(params: PlantParameters, dp: float) -> float:
    """Cross-port slip (m^3/s) of the stopped pump holding ``dp``, from the load's drift."""
    drift = _drift_at_pump_speed(params, -dp * params.area, 0.0)
    return -drift * params.area - params.leakage / 2 * dp


TURBULENT = {'turbulent_slip_reference': 5.54e5, 'turbulent_slip_transition': 2e3,
             **FRICTIONLESS}


@pytest.mark.parametrize('fraction', [0.3, 1.0])
def test_turbulent_slip_keeps_the_leak_at_the_reference_pressure(fraction: float) -> None:
    # The fraction splits the slip at p_ref; the total there is the linear leak xi p_ref.
    p = make(turbulent_slip_fraction=fraction, **TURBULENT)
    linear = p.cross_port_leakage * p.turbulent_slip_reference
    assert _slip_at_rest(p, p.turbulent_slip_reference) == pytest.approx(linear, rel=0.02)
    assert _slip_at_rest(make(**FRICTIONLESS), p.turbulent_slip_reference) == pytest.approx(
        linear, rel=0.02)


def test_turbulent_slip_is_laminar_below_the_transition() -> None:
    # Far below p_t the slip is linear in dp, steeper than the laminar leak by the orifice
    # law's slope at small dp: (1 - f) + f sqrt((p_ref + p_t) / p_t).
    p = make(turbulent_slip_fraction=0.5, **TURBULENT)
    low = p.turbulent_slip_transition / 20
    slopes = [_slip_at_rest(p, dp) / dp for dp in (low / 2, low)]
    assert slopes[0] == pytest.approx(slopes[1], rel=0.03)
    steeper = 0.5 + 0.5 * math.sqrt(1 + p.turbulent_slip_reference / p.turbulent_slip_transition)
    assert slopes[1] == pytest.approx(steeper * p.cross_port_leakage, rel=0.05)


def test_turbulent_slip_grows_as_the_square_root_far_above_the_transition() -> None:
    # All turbulent: four times the pressure, twice the slip (the orifice law); laminar: four.
    p = make(turbulent_slip_fraction=1.0, **TURBULENT)
    ref = p.turbulent_slip_reference
    assert _slip_at_rest(p, 4 * ref) / _slip_at_rest(p, ref) == pytest.approx(2.0, rel=0.02)
    plain = make(**FRICTIONLESS)
    assert _slip_at_rest(plain, 4 * ref) / _slip_at_rest(plain, ref) == pytest.approx(
        4.0, rel=0.02)


def test_turbulent_slip_is_odd_in_the_pressure_difference() -> None:
    p = make(turbulent_slip_fraction=0.7, **TURBULENT)
    for dp in (5e3, 1e5):
        assert _slip_at_rest(p, -dp) == pytest.approx(-_slip_at_rest(p, dp), rel=0.01)


def test_the_turbulent_slip_pressures_do_nothing_at_fraction_zero() -> None:
    demands = np.r_[np.full(300, 1.0), np.full(300, -3.0), np.zeros(400)]
    shipped = run(Plant(make(), seed=3), demands)
    for changes in ({'turbulent_slip_transition': 50.0}, {'turbulent_slip_reference': 1e6}):
        assert np.array_equal(run(Plant(make(**changes), seed=3), demands), shipped)
    on = run(Plant(make(turbulent_slip_fraction=0.5), seed=3), demands)
    assert not np.array_equal(on, shipped)


@pytest.mark.parametrize('rpm', [0.5, 1.0, 3.0])
def test_velocity_strengthening_sets_the_slow_sliding_speed(rpm: float) -> None:
    # Steady sliding with the pump held at w: Dp w = A v + (xi + L / 2) dp (flow) and
    # A dp = B v + F_v (1 - exp(-v / v_v)) (force); v solved here by bisection.
    f_v, v_v = 30.0, 5e-7
    p = make(velocity_strengthening_force=f_v, velocity_strengthening_speed=v_v,
             **FRICTIONLESS)
    omega = rpm * 2 * math.pi / 60
    slip = (p.cross_port_leakage + p.leakage / 2) / p.area

    def excess_flow(v: float) -> float:
        force = p.viscous_friction * v + f_v * -math.expm1(-v / v_v)
        return p.pump_displacement * omega - p.area * v - slip * force

    expected = brentq(excess_flow, 0.0, p.pump_displacement * omega / p.area, xtol=1e-15)
    # The pressure builds at the leakage's pace (V0 / (2 beta xi) about 1 s): 8 s of it.
    x = run(Plant(p), np.full(8000, omega / p.motor_gain * RPM_PER_VOLT))
    assert (x[-1] - x[-2001]) / 2.0 == pytest.approx(expected, rel=0.02)
    # Without it the same pump speed moves the frictionless load at nearly Dp w / A.
    plain = _drift_at_pump_speed(make(**FRICTIONLESS), 0.0, omega)
    assert plain == pytest.approx(p.pump_displacement * omega / p.area, rel=0.02)
    assert expected < plain


def test_the_strengthening_speed_does_nothing_without_its_force() -> None:
    demands = np.r_[np.full(300, 1.0), np.full(300, -3.0), np.zeros(400)]
    slow, fast = (run(Plant(make(velocity_strengthening_speed=v_v), seed=3), demands)
                  for v_v in (1e-8, 1e-4))
    assert np.array_equal(slow, fast)
    on = run(Plant(make(velocity_strengthening_force=30.0), seed=3), demands)
    assert not np.array_equal(on, slow)


@pytest.mark.parametrize('velocity', [-1.0, -2e-6, 1e-12, 3e-7, 5e-6, 1e-3])
def test_the_strengthened_velocity_solves_the_implicit_step(velocity: float) -> None:
    # den u + F_v (1 - exp(-u / v_v)) = den |v| (the step's momentum balance), sign kept.
    den, force, scale = 2e5 + 760.0, 30.0, 5e-7
    new = strengthened_velocity(velocity, den, force, scale)
    assert math.copysign(1.0, new) == math.copysign(1.0, velocity)
    u = abs(new)
    assert den * u + force * -math.expm1(-u / scale) == pytest.approx(
        den * abs(velocity), rel=1e-9)
    # Slower than without it, by at most the force F_v over den.
    assert abs(velocity) - force / den <= u * (1 + 1e-12) and u <= abs(velocity)
    assert strengthened_velocity(velocity, den, 0.0, scale) == velocity


def test_halving_the_step_converges_with_velocity_strengthening() -> None:
    # A slow move and stop, the strengthening's slope F_v / v_v 300 times m / h.
    demands = np.r_[np.full(500, 30.0), np.full(500, 1.0), np.zeros(500)]
    finals = []
    for step in (1e-4, 5e-5, 2.5e-5):
        plant = Plant(make(time_step=step, velocity_strengthening_force=30.0,
                           velocity_strengthening_speed=5e-7, **FRICTIONLESS), seed=1)
        finals.append(run(plant, demands)[-1])
    first, second = abs(finals[0] - finals[1]), abs(finals[1] - finals[2])
    assert second < first < 20e-9


def test_proportional_loop_error_under_force_is_appendix_d_eq15() -> None:
    # Eq. 15: 1000 N with Kp = 585 V/m leaves E_ss = 1000 / (22950 * 585) = 74 um.
    p = make(**FRICTIONLESS)
    plant = Plant(p)
    plant.set_external_force(-1000.0)
    for _ in range(3000):
        error = MID - plant.truth().position
        plant.advance(TICK, 585.0 * error * RPM_PER_VOLT)
    eq14 = 1000.0 * (2 * p.cross_port_leakage + p.leakage) / (
        2 * p.area * p.pump_displacement * p.motor_gain * 585.0)
    assert error == pytest.approx(eq14, rel=1e-3)
    assert error == pytest.approx(74e-6, abs=0.5e-6)
    assert plant.truth().p2 > p.accumulator_pressure


def test_tooth_dips_scale_with_pressure() -> None:
    p = make(coulomb_friction=0.0, static_friction=0.0)
    slips = {}
    for force in (90.0, 280.0):
        moved = {}
        for compliance in (0.0, p.tooth_dip_compliance):
            plant = Plant(replace(p, tooth_dip_compliance=compliance))
            plant.set_external_force(-force)
            x = run(plant, np.full(10000, 4.0))
            angle = plant.get_state()['pump_angle']
            moved[compliance] = x[-1]
        openings = math.floor(angle * p.pump_tooth_count / (2 * math.pi))
        slips[force] = (moved[0.0] - moved[p.tooth_dip_compliance]) / openings
        # Chamber 1 loses c dP; the rod gives back half of it, the mean pressure the rest.
        assert slips[force] == pytest.approx(
            p.tooth_dip_compliance * force / (2 * p.area**2), rel=0.05)
    # Section 6.2: roughly 0.5 um per tooth at 90 N, more at 280 N.
    assert slips[90.0] == pytest.approx(0.5e-6, rel=0.1)
    assert slips[280.0] > 2.5 * slips[90.0]


def test_hammer_pulse_is_applied_during_its_window() -> None:
    plant = Plant()
    plant.add_force_pulse(0.1, 0.02, 40.0)
    forces = []
    for _ in range(200):
        plant.advance(TICK, 0.0)
        forces.append(plant.truth().external_force)
    forces = np.array(forces)
    assert np.all(forces[100:119] == 40.0)
    assert np.all(forces[:99] == 0.0) and np.all(forces[121:] == 0.0)
    assert plant.truth().position != MID  # 40 N exceeds the breakaway force
    plant.clear_force_pulses()
    with pytest.raises(ValueError, match='duration'):
        plant.add_force_pulse(0.0, 0.0, 40.0)


def test_end_stops_hold_and_relief_caps_pressure() -> None:
    for start, demand, stop in ((0.005, -1000.0, 0.0), (0.115, 1000.0, DEFAULTS.stroke)):
        plant = Plant()
        plant.reset(initial_position=start)
        x = run(plant, np.full(2000, demand))
        assert np.all((x >= 0.0) & (x <= DEFAULTS.stroke))
        assert x[-1] == stop and plant.truth().velocity == 0.0
        assert abs(plant.truth().pressure_difference) <= DEFAULTS.relief_pressure * (1 + 1e-9)


def test_chambers_never_fall_below_accumulator_pressure() -> None:
    p = make(initial_pressure=DEFAULTS.accumulator_pressure)
    plant = Plant(p)
    lowest = math.inf
    for k in range(1500):
        plant.advance(TICK, 800.0 if k < 500 else -800.0)
        truth = plant.truth()
        lowest = min(lowest, truth.p1, truth.p2)
    assert lowest == pytest.approx(p.accumulator_pressure, rel=1e-12)


# Input noise (section 3.1, Fig. 6.1) and randomness.

def test_digital_zero_input_shows_no_motion() -> None:
    plant = Plant()
    x = run(plant, np.zeros(10000))
    assert np.max(np.abs(x - MID)) < 50e-9


def test_analog_noise_moves_the_load_about_a_micrometre() -> None:
    excursions = []
    for seed in range(5):
        plant = Plant(make(input_mode='analog'), seed=seed)
        excursions.append(np.max(np.abs(run(plant, np.zeros(10000)) - MID)))
    excursions = np.array(excursions)
    assert 0.3e-6 < np.median(excursions) < 3e-6
    assert np.sum(excursions > 50e-9) >= 3
    assert np.max(excursions) < 10e-6


def test_same_seed_reproduces_and_seeds_differ() -> None:
    params = make(input_mode='analog')
    demands = np.full(2000, 2.0)
    runs = []
    for seed in (7, 7, 8):
        plant = Plant(params, seed=seed)
        counts, x = plant.advance_many(TICK, demands)
        runs.append((counts, x, plant.measured_motor_speed()))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert runs[0][2] == runs[1][2]
    assert not np.array_equal(runs[0][1], runs[2][1])


def test_sensor_noise_statistics_and_no_feedback_on_motion() -> None:
    plant = Plant(seed=3)
    reference = Plant(seed=3)
    plant.set_external_force(-6.0)
    reference.set_external_force(-6.0)
    run(plant, np.full(300, 50.0))
    run(reference, np.full(300, 50.0))
    speeds = np.array([plant.measured_motor_speed() for _ in range(4000)])
    truth = plant.truth()
    assert np.mean(speeds) == pytest.approx(truth.pump_speed, abs=0.02)
    assert np.std(speeds) == pytest.approx(DEFAULTS.speed_noise, rel=0.05)
    # Reading sensors draws from its own stream: the motion is unchanged.
    assert np.array_equal(run(plant, np.full(300, -50.0)), run(reference, np.full(300, -50.0)))


# Integration.

def test_halving_the_step_converges() -> None:
    # 1 cm move (400 rpm for 0.736 s), then stop and let friction hold the load.
    demands = np.r_[np.full(736, 400.0), np.zeros(1000)]
    finals = []
    for step in (1e-4, 5e-5, 2.5e-5):
        plant = Plant(make(time_step=step, **NO_SPREAD), seed=1)
        finals.append(run(plant, demands)[-1])
        assert plant.truth().velocity == 0.0
    assert finals[0] - MID == pytest.approx(0.01, abs=2e-5)
    first, second = abs(finals[0] - finals[1]), abs(finals[1] - finals[2])
    assert second < first < 50e-9


def test_halving_the_step_converges_with_frictional_memory() -> None:
    # The 1 cm move and stop of the test above, with the contact state relaxing.
    demands = np.r_[np.full(736, 400.0), np.zeros(1000)]
    finals = []
    for step in (1e-4, 5e-5, 2.5e-5):
        plant = Plant(make(time_step=step, friction_memory_time=0.5, **NO_SPREAD), seed=1)
        finals.append(run(plant, demands)[-1])
    first, second = abs(finals[0] - finals[1]), abs(finals[1] - finals[2])
    assert second < first < 50e-9


def test_frictional_memory_vanishing_is_the_memoryless_plant() -> None:
    # Stick-slip at a small demand: with tau_f -> 0 the contact state follows the speed at
    # once, as the memoryless Stribeck model does.
    demands = np.r_[np.full(1500, 2.0), np.full(1500, -0.5)]
    memoryless = run(Plant(make(static_friction=20.0, **NO_SPREAD)), demands)
    vanishing = run(Plant(make(static_friction=20.0, friction_memory_time=1e-9,
                               **NO_SPREAD)), demands)
    assert np.ptp(memoryless) > 1e-6  # the load moves
    np.testing.assert_allclose(vanishing, memoryless, rtol=0, atol=1e-10)


PRESLIDING = {'presliding_stiffness': 5e7, 'static_friction': 20.0, 'coulomb_friction': 4.0,
              **NO_SPREAD}


def test_presliding_deflection_is_the_friction_over_the_stiffness() -> None:
    # Below breakaway a force moves the held load by the contacts' deflection only; the
    # deflection carries the dry friction, -F_f = k_p (x - a), and leakage relaxes the oil
    # so that the contacts end up holding the whole force.
    params = make(**PRESLIDING)
    plant = Plant(params)
    start = plant.truth().position
    plant.set_external_force(12.0)
    run(plant, np.zeros(3000))
    truth = plant.truth()
    deflection = truth.position - start
    assert plant.get_state()['load_stuck'] == 1.0
    assert 0.0 < deflection < params.static_friction / params.presliding_stiffness
    assert deflection == pytest.approx(-truth.friction_force / params.presliding_stiffness,
                                       rel=1e-3)
    assert deflection == pytest.approx(12.0 / params.presliding_stiffness, rel=0.05)
    # The force removed, the contacts spring the load back as the oil relaxes.
    plant.set_external_force(0.0)
    run(plant, np.zeros(8000))
    assert abs(plant.truth().position - start) < 0.02 * deflection


def test_presliding_gives_way_to_sliding_at_the_breakaway_force() -> None:
    params = make(**PRESLIDING)
    plant = Plant(params)
    start = plant.truth().position
    force, deflections = 0.0, []
    while plant.get_state()['load_stuck'] == 1.0 and force < 40.0:
        deflections.append(plant.truth().position - start)
        force += 0.05
        plant.set_external_force(force)
        plant.advance(TICK, 0.0)
    net = force + params.area * plant.truth().pressure_difference
    assert net == pytest.approx(params.static_friction, abs=0.1)
    assert max(deflections) == pytest.approx(params.static_friction / params.presliding_stiffness,
                                             rel=0.05)
    # Gross sliding: on past the deflection until the oil column takes the force.
    run(plant, np.zeros(200))
    assert plant.truth().position - start > max(deflections) + 100e-9


def test_stiff_contacts_are_the_rigidly_held_plant() -> None:
    # Stick-slip at small demands: as k_p grows the pre-sliding plant tends to the rigid one.
    demands = np.r_[np.full(1500, 2.0), np.full(1500, -0.5), np.zeros(1000)]
    rigid = run(Plant(make(static_friction=20.0, **NO_SPREAD)), demands)
    assert np.ptp(rigid) > 1e-6  # the load moves
    gaps = [np.max(np.abs(run(Plant(make(static_friction=20.0, presliding_stiffness=k,
                                         **NO_SPREAD)), demands) - rigid))
            for k in (1e8, 1e9, 1e10)]
    assert gaps[2] < gaps[1] < gaps[0] < 1e-6
    assert gaps[2] < 20e-9


def test_halving_the_step_converges_with_presliding() -> None:
    # A controller-like approach (the demand decays to rest), a creep demand, rest.
    decay = 400.0 * np.exp(-np.arange(1500) * TICK / 0.15)
    demands = np.r_[decay, np.full(1500, 0.5), np.zeros(1000)]
    finals = []
    for step in (1e-4, 5e-5, 2.5e-5):
        plant = Plant(make(time_step=step, **PRESLIDING), seed=1)
        finals.append(run(plant, demands)[-1])
    first, second = abs(finals[0] - finals[1]), abs(finals[1] - finals[2])
    assert second < first < 50e-9


@pytest.mark.parametrize('ratio', [0.0, 0.7, 5.0, 27.29, 27.3, 27.31, 30.0, 1e3, 1e200])
def test_stribeck_weight_is_the_exponential_bit_for_bit(ratio: float) -> None:
    # The cut-off that skips the call must not change a single value (math.exp underflows
    # to exactly 0.0 past ratio 27.297).
    assert stribeck_weight(ratio) == math.exp(-ratio * ratio)


def _ramp_to_breakaway(plant: Plant) -> tuple[float, float]:
    """Ramp an external force on the held load until it slides.

    Returns the net force (external plus hydraulic) and the contact state of the last tick
    it held.
    """
    force, start = 0.0, plant.truth().position
    while plant.truth().position == start and force < 30.0:
        net = force + plant.params.area * plant.truth().pressure_difference
        lam = plant.get_state()['contact_state']
        force += 0.1
        plant.set_external_force(force)
        plant.advance(TICK, 0.0)
    return net, lam


def test_breakaway_rises_with_dwell_time_after_a_long_move() -> None:
    tau = 0.5
    params = make(friction_memory_time=tau, static_friction=20.0, coulomb_friction=4.0,
                  **NO_SPREAD)
    plant = Plant(params)
    assert plant.get_state()['contact_state'] == 1.0  # aged at reset
    # A 1 cm move at 400 rpm wipes the contact state (slip distance v_s tau = 0.5 mm).
    run(plant, np.r_[np.full(736, 400.0), np.zeros(100)])
    wiped = plant.get_state()['contact_state']
    assert wiped < 0.3
    # At rest it ages towards 1 within tau: backward Euler of lambda' = (1 - lambda) / tau.
    held = run(plant, np.zeros(500))
    assert np.all(held == held[0])
    aged = plant.get_state()['contact_state']
    steps = round(0.5 / params.time_step)
    assert aged == pytest.approx(1 - (1 - wiped) * (1 + params.time_step / tau) ** -steps,
                                 rel=1e-9)
    assert aged == pytest.approx(1 - (1 - wiped) * math.exp(-0.5 / tau), rel=1e-3)
    # The breakaway force is F_c + (F_s - F_c) lambda (ageing goes on meanwhile).
    net, lam = _ramp_to_breakaway(plant)
    breakaway = params.coulomb_friction + (params.static_friction
                                           - params.coulomb_friction) * lam
    assert aged < lam < 1.0
    assert net == pytest.approx(breakaway, abs=0.1)


def _breakaway_from_reset(initial_contact_state: float) -> tuple[float, float]:
    """Net force that frees a just-reset load, and the contact state it broke away at."""
    plant = Plant(make(friction_memory_time=20.0, static_friction=20.0, coulomb_friction=4.0,
                       initial_contact_state=initial_contact_state, **NO_SPREAD))
    assert plant.get_state()['contact_state'] == initial_contact_state
    return _ramp_to_breakaway(plant)


def test_a_run_starts_at_the_initial_contact_state() -> None:
    aged, aged_lam = _breakaway_from_reset(1.0)
    assert aged_lam == 1.0
    assert aged == pytest.approx(20.0, abs=0.1)  # the full F_s
    # Moved into place shortly before: F_c + (F_s - F_c) lambda, the contact ageing slowly
    # (tau_f 20 s) during the ramp.
    recent, lam = _breakaway_from_reset(0.25)
    assert 0.25 < lam < 0.3
    assert recent == pytest.approx(4.0 + 16.0 * lam, abs=0.1)
    # reset() starts every run there again.
    plant = Plant(make(friction_memory_time=20.0, initial_contact_state=0.25))
    plant.set_state(contact_state=0.9)
    plant.reset()
    assert plant.get_state()['contact_state'] == 0.25


DIRECTIONAL = {'friction_memory_time': 5.0, 'static_friction': 20.0, 'coulomb_friction': 4.0,
               **NO_SPREAD}


def _contact_sliding_back(last_direction: float, reversal_contact_state: float) -> float:
    """Contact state at the first tick a worn, held load slides in -x."""
    plant = Plant(make(reversal_contact_state=reversal_contact_state, **DIRECTIONAL))
    plant.set_state(contact_state=0.1, sliding_direction=last_direction)
    for _ in range(2000):
        plant.advance(TICK, -400.0)
        state = plant.get_state()
        if state['load_stuck'] == 0.0 and state['sliding_direction'] == -1.0:
            return state['contact_state']
    raise AssertionError('the load never slid back')


def test_breaking_away_backwards_meets_a_fresh_contact() -> None:
    onwards = _contact_sliding_back(-1.0, 1.0)
    assert 0.1 < onwards < 0.2  # aged a little while the pump built up the force
    assert _contact_sliding_back(1.0, 1.0) > 0.99  # raised to 1, then sliding wears it
    # Not directional (0): the return slides on the worn contact like a move onwards.
    assert _contact_sliding_back(1.0, 0.0) == onwards
    # Partly fresh junctions: raised to lambda_r.
    assert 0.59 < _contact_sliding_back(1.0, 0.6) <= 0.6


def test_presliding_back_and_forth_is_not_a_reversal() -> None:
    plant = Plant(make(reversal_contact_state=1.0, presliding_stiffness=1e7, **DIRECTIONAL))
    plant.set_state(contact_state=0.1, sliding_direction=1.0)
    # A pull below the sliding friction deflects the held load backwards without sliding.
    plant.set_external_force(-3.0)
    positions = run(plant, np.zeros(500))
    assert positions[-1] < positions[0] - 0.2e-6
    state = plant.get_state()
    assert state['load_stuck'] == 1.0
    assert state['sliding_direction'] == 1.0
    assert 0.1 < state['contact_state'] < 0.2  # ageing only


def test_slip_weakening_lowers_the_sliding_friction_and_a_stick_restores_it() -> None:
    # A slide from rest loses dF of the holding friction within D_w (backward Euler of
    # w' = -|v| w / D_w); the breakaway itself is not weakened, and a stick restores w = 1.
    d_f, d_w = 3.0, 0.2e-6
    params = make(friction_memory_time=1e4, static_friction=20.0, coulomb_friction=4.0,
                  slip_weakening_force=d_f, slip_weakening_distance=d_w, viscous_friction=0.0,
                  **NO_SPREAD)
    plant = Plant(params)
    net, lam = _ramp_to_breakaway(plant)
    assert lam > 0.999
    assert net == pytest.approx(20.0, abs=0.1)
    start, samples = plant.truth().position, []
    while plant.get_state()['load_stuck'] == 0.0:
        state = plant.get_state()
        samples.append((abs(plant.truth().position - start), state['slip_weakening'],
                        abs(plant.truth().friction_force), state['contact_state']))
        plant.advance(params.time_step, 0.0)
    slid = [(s, w, f, c) for s, w, f, c in samples if s > 0.0]
    assert len(slid) > 10
    for _slip, weakening, friction, contact in slid[1:]:
        holding = 4.0 + 16.0 * contact
        assert friction == pytest.approx(holding - d_f * (1.0 - weakening), abs=1e-6)
    far = [(s, w, f) for s, w, f, _ in slid if s > 5 * d_w]
    assert far and all(w < 0.05 and f < 20.0 - 0.9 * d_f for _, w, f in far)
    # w follows the slip distance s, one step behind (it wears with the step's old speed):
    # within 0.02 of exp(-s / D_w) at 0.1 ms steps.
    for (before, _, _, _), (_, weakening, _, _) in zip(samples[:-1], samples[1:], strict=True):
        if before < 3 * d_w:
            assert weakening == pytest.approx(math.exp(-before / d_w), abs=0.02)
    assert plant.get_state()['slip_weakening'] == 1.0


def test_advance_many_equals_advance_and_partial_steps() -> None:
    demands = 300.0 * np.sin(np.arange(500) / 40.0)
    one = Plant(seed=5)
    counts_one = [one.advance(TICK, d) for d in demands]
    many = Plant(seed=5)
    counts_many, _ = many.advance_many(TICK, demands)
    assert counts_one == counts_many.tolist()
    assert one.get_state() == many.get_state()
    one.advance(0.00105, 0.0)
    assert one.time == pytest.approx(0.50105, abs=1e-12)
    with pytest.raises(ValueError):
        one.advance(-1e-3, 0.0)
    with pytest.raises(ValueError):
        one.advance(1e-3, float('nan'))


def test_advance_recording_equals_advance_and_truth_per_tick() -> None:
    one = Plant(seed=6)
    one.add_force_pulse(0.02, 0.005, 30.0)
    rows = []
    counts_one = []
    for demand in (250.0, -120.0):
        for _ in range(20):
            counts_one.append(one.advance(TICK, demand))
            rows.append(astuple(one.truth()))
    spans = Plant(seed=6)
    spans.add_force_pulse(0.02, 0.005, 30.0)
    truth = np.zeros((40, len(TRUTH_FIELDS)))
    counts = np.zeros(40, dtype=np.int64)
    for start, stop, demand in ((0, 7, 250.0), (7, 20, 250.0), (20, 21, -120.0),
                                (21, 40, -120.0)):
        spans.advance_recording(TICK, demand, truth, counts, start, stop)
    assert counts.tolist() == counts_one
    assert [tuple(row) for row in truth.tolist()] == rows
    assert [f.name for f in fields(PlantTruth)] == list(TRUTH_FIELDS)


def test_encoder_counter_preset_and_wrap() -> None:
    preset = ENCODER_MODULUS - 5
    plant = Plant(make(encoder_preset=preset))
    for position in (0.06, 7.3e-7, 0.0):
        plant.reset(initial_position=position)
        expected = (preset + math.floor(position / 50e-9)) % ENCODER_MODULUS
        assert plant.encoder_count() == expected
    noisy = Plant(make(encoder_noise=0.5))
    noisy.reset(initial_position=0.06 + 25e-9)
    counts = {noisy.encoder_count() for _ in range(200)}
    assert counts <= {1199999, 1200000, 1200001, 1200002} and len(counts) > 1


def test_motor_friction_makes_small_inputs_slower() -> None:
    # Appendix E Table 1: below 0.35 V RMS the response is slower and its gain lower.
    def gain_and_lag(params: PlantParameters, rms: float) -> tuple[float, float]:
        t = np.arange(1, 2001) * TICK
        demand = rms * math.sqrt(2) * np.sin(2 * math.pi * 10.0 * t)
        v = np.gradient(run(Plant(params), demand * RPM_PER_VOLT), TICK)
        late = t > 1.0
        basis = np.c_[np.sin(2 * math.pi * 10.0 * t[late]), np.cos(2 * math.pi * 10.0 * t[late])]
        a, b = np.linalg.lstsq(basis, v[late], rcond=None)[0]
        return math.hypot(a, b) / (rms * math.sqrt(2)), math.atan2(b, a)

    linear = make(**FRICTIONLESS)
    small, large = gain_and_lag(linear, 0.1), gain_and_lag(linear, 1.0)
    assert small == pytest.approx(large, rel=1e-3, abs=1e-4)
    sticky = make(motor_static_friction=0.05, motor_coulomb_friction=0.03, **FRICTIONLESS)
    small, large = gain_and_lag(sticky, 0.1), gain_and_lag(sticky, 1.0)
    assert small[0] < 0.97 * large[0]
    assert small[1] < large[1] - math.radians(3)


def _pump_start(pressure_difference: float, motor_pressure_breakaway: float,
                demand: float) -> int:
    """Substeps (0.1 ms) until the pump turns after a demand step of ``demand`` V from rest."""
    params = make(motor_static_friction=0.05, motor_coulomb_friction=0.03,
                  motor_pressure_breakaway=motor_pressure_breakaway, **NO_SPREAD)
    plant = Plant(params)
    plant.set_state(p1=plant.get_state()['p2'] + pressure_difference)
    plant.set_external_force(-params.area * pressure_difference)  # the load holds still
    for substep in range(1, 1000):
        plant.advance(params.time_step, demand * RPM_PER_VOLT)
        if plant.get_state()['pump_speed'] != 0.0:
            return substep
    raise AssertionError('the pump never started')


def test_pressure_across_the_pump_raises_its_breakaway() -> None:
    p = DEFAULTS
    # Without pressure the breakaway is the static friction's: a 0.08 V step starts at once.
    assert _pump_start(0.0, 5e-8, 0.08) == _pump_start(0.0, 0.0, 0.08) == 1
    # At 1 MPa, 5e-8 V/Pa raise it to 0.1 V: the PI integrator must wind up the rest,
    # b1 (u_s + c_p dp) = (b1 + h kv) u + (k - 1) h kv u at the k-th substep.
    needed = p.gv_numerator_s * (0.05 + 5e-8 * 1e6)
    first = (p.gv_numerator_s + p.time_step * p.motor_gain) * 0.08
    expected = math.floor((needed - first) / (p.time_step * p.motor_gain * 0.08)) + 2
    assert expected > 10
    assert _pump_start(1e6, 5e-8, 0.08) == expected
    # The pressure's sign does not matter, nor does it slow a pump without the term.
    assert _pump_start(-1e6, 5e-8, 0.08) == expected
    assert _pump_start(1e6, 0.0, 0.08) == 1


def test_state_access() -> None:
    plant = Plant()
    plant.set_state(position=0.05, velocity=0.001, load_stuck=0.0)
    state = plant.get_state()
    assert state['position'] == 0.05 and state['velocity'] == 0.001
    with pytest.raises(ValueError, match='unknown state'):
        plant.set_state(speed=1.0)
    with pytest.raises(ValueError, match='seed'):
        plant.reset(seed=-1)
