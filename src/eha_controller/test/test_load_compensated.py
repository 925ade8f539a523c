import math

import pytest

from eha_amplifier.protocol import VOLTS_LIMIT
from eha_controller.laws import (
    KP_MAX,
    LoadCompensatedLaw,
    LoadCompensatedParameters,
    SwitchedGainLaw,
    SwitchedGainParameters,
    make_law,
)
from eha_controller.loop import ControllerLoop
from eha_controller.reference import Hold, Sine, Step

DT = 1e-3
# Table 2.1: pump displacement, actuator area, motor gain, cross-port leakage.
DP = 1.6925e-7
AREA = 5.05e-4
KAPPA_V = 40.55
XI = 1.5e-13
LOAD_280N = 280.0 / AREA
"""Chamber pressure difference holding the spring's 280 N (Tables 6.10-6.12) [Pa]."""
LOAD_180N = 180.0 / AREA
"""Chamber pressure difference holding the spring's 180 N at the 2 cm bias (Table 6.14) [Pa]."""
LEAK_DEMAND = XI * LOAD_180N / (DP * KAPPA_V)
"""Demand [V] whose pump flow replaces the cross-port leak at 180 N: 7.8 mV."""
LEAK_SPEED = XI * LOAD_180N / AREA
"""Load speed [m/s] the leak alone gives at 180 N: 106 um/s."""


def law(**params):
    return LoadCompensatedLaw(LoadCompensatedParameters(**params))


def test_without_feed_forwards_or_integrator_it_is_the_switched_gain_law():
    ours = law(ki=0.0, error_deadband=0.0)
    reference = SwitchedGainLaw(SwitchedGainParameters())
    for error in (2e-3, 6e-6, 5e-6, 4.9e-6, 1e-7, 0.0, -3e-6, -8e-6, -0.05):
        a, b = ours.update(error, DT), reference.update(error, DT)
        assert (a.volts, a.gain, a.clamped) == (pytest.approx(b.volts), b.gain, b.clamped)
        assert a.integral == 0.0


def test_velocity_gain_default_is_table_2_1s_pump_over_area():
    assert LoadCompensatedParameters().velocity_gain == pytest.approx(KAPPA_V * DP / AREA,
                                                                      rel=1e-3)


def test_under_load_errors_inside_the_deadband_demand_no_correction():
    controller = law(error_deadband=100e-9, pressure_filter_time=0.0, ki=0.0)
    controller.on_pressure(LOAD_280N)
    leak = XI * LOAD_280N / DP / KAPPA_V
    for error in (100e-9, -100e-9, 50e-9, 0.0):
        assert controller.update(error, DT).volts == pytest.approx(leak, rel=1e-3)
    assert controller.update(150e-9, DT).volts == pytest.approx(leak + 3585.0 * 150e-9,
                                                                rel=1e-3)


def test_without_a_load_it_is_the_switched_gain_law_near_the_target():
    # Friction's pressure after a move (10 N) is no load: no deadband, leak or integrator.
    ours = law(pressure_filter_time=0.0)
    reference = SwitchedGainLaw(SwitchedGainParameters())
    for error in (50e-9, -100e-9, 150e-9, 0.0, 3e-6, -4e-6, 50e-9):
        ours.on_pressure(20e3)
        a, b = ours.update(error, DT), reference.update(error, DT)
        assert (a.volts, a.gain) == (pytest.approx(b.volts, abs=1e-15), b.gain)
    assert ours.integral_volts == 0.0


def test_without_readings_the_deadband_waits_for_the_integrator_to_hold_a_load():
    controller = law(error_deadband=100e-9)
    assert controller.update(50e-9, DT).volts == pytest.approx((3585.0 + 3000.0 * DT) * 50e-9)
    # Integrate up to the leakage demand at load_pressure (100 kPa, 2.2 mV), then hold it.
    held = XI * 100e3 / DP / KAPPA_V
    while controller.integral_volts < held:
        controller.update(10e-6, DT)
    integral = controller.integral_volts
    assert controller.update(50e-9, DT).volts == pytest.approx(integral)
    assert controller.integral_volts == integral


def test_the_leakage_feed_forward_turns_the_pump_at_the_speed_the_leak_needs():
    controller = law(pressure_filter_time=0.0, ki=0.0)
    controller.on_pressure(LOAD_280N)
    volts = controller.update(0.0, DT).volts
    # The pump must deliver xi (p1 - p2): speed xi dp / Dp, i.e. that over kappa_v in volts.
    assert volts == pytest.approx(XI * LOAD_280N / DP / KAPPA_V, rel=1e-3)
    assert volts == pytest.approx(0.0121, abs=2e-4)  # 4.9 rpm (section 6.2's um-scale droop)
    off = law(pressure_filter_time=0.0, ki=0.0, cross_port_leakage=0.0)
    off.on_pressure(LOAD_280N)
    assert off.update(0.0, DT).volts == 0.0


def test_the_pressure_reading_is_low_pass_filtered_with_its_time_constant():
    tau = 0.05
    controller = law(pressure_filter_time=tau, ki=0.0, hold_time=0.0)  # the filter alone
    controller.on_pressure(0.0)
    controller.update(0.0, DT)
    full = XI * LOAD_280N / DP / KAPPA_V
    steps = round(tau / DT)
    for _ in range(steps):
        controller.on_pressure(LOAD_280N)
        volts = controller.update(0.0, DT).volts
    assert volts == pytest.approx(full * (1 - math.exp(-1)), rel=1e-3)


def test_the_first_reading_is_taken_as_is_and_a_bad_one_is_refused():
    controller = law(ki=0.0)
    controller.on_pressure(LOAD_280N)
    assert controller.update(0.0, DT).volts == pytest.approx(XI * LOAD_280N / DP / KAPPA_V,
                                                             rel=1e-3)
    with pytest.raises(ValueError, match='finite'):
        controller.on_pressure(math.nan)


def test_a_sine_reference_is_fed_forward_at_its_own_speed():
    sine = Sine(0.01, 0.2, 0.06, delay=0.0)
    controller = law(ki=0.0)
    kv = controller.params.velocity_gain
    for k in range(200):
        t = k * DT
        controller.on_reference(sine.value(t))
        out = controller.update(0.0, DT if k else 0.0)
    # Its speed over the last tick: the analytic derivative half a tick earlier.
    omega = 2 * math.pi * 0.2
    speed = 0.01 * omega * math.cos(omega * (199 - 0.5) * DT)
    assert out.volts == pytest.approx(speed / kv, rel=1e-4)
    assert out.integral == pytest.approx(out.volts)


@pytest.mark.parametrize('amplitude', [10e-6, 200e-9, 0.01])
def test_a_step_of_the_reference_has_no_speed(amplitude):
    step = Step(amplitude, 0.01, delay=0.005)
    controller = law(ki=0.0, error_deadband=0.0)
    for k in range(12):
        controller.on_reference(step.value(k * DT))
        assert controller.update(0.0, DT if k else 0.0).volts == 0.0


def test_the_integrator_works_near_the_target_under_load_only():
    loaded = law(pressure_filter_time=0.0, cross_port_leakage=0.0)
    loaded.on_pressure(LOAD_280N)
    for _ in range(100):
        out = loaded.update(1e-6, DT)
    assert loaded.integral_volts == pytest.approx(3000.0 * 1e-6 * 0.1)
    assert out.volts == pytest.approx(3585.0 * 1e-6 + loaded.integral_volts)
    unloaded = law(pressure_filter_time=0.0)
    unloaded.on_pressure(20e3)  # 10 N: friction, not a load
    for _ in range(100):
        unloaded.update(1e-6, DT)
    assert unloaded.integral_volts == 0.0
    far = law(pressure_filter_time=0.0)
    far.on_pressure(LOAD_280N)
    far.update(30e-6, DT)
    assert far.integral_volts == 0.0


def test_without_a_pressure_reading_the_integrator_always_works_near_the_target():
    controller = law()
    for _ in range(10):
        controller.update(-2e-6, DT)
    assert controller.integral_volts == pytest.approx(3000.0 * -2e-6 * 0.01)


def test_with_the_sensor_ignored_it_is_the_law_without_readings():
    ignored = law(pressure_sensor='ignored', pressure_filter_time=0.0)
    blind = law(pressure_filter_time=0.0)
    for error in (-2e-6, 1e-6, 0.0, 3e-7, 30e-6):
        ignored.on_pressure(20e3)  # would gate the integrator off and feed a leak forward
        a, b = ignored.update(error, DT), blind.update(error, DT)
        assert (a.volts, a.integral) == (b.volts, b.integral)
    assert ignored.integral_volts == pytest.approx(3000.0 * (-2e-6 + 1e-6 + 3e-7) * DT)
    with pytest.raises(ValueError, match='finite'):
        ignored.on_pressure(math.inf)  # still checked
    with pytest.raises(ValueError, match="pressure_sensor must be one of \\['used', 'ignored'\\]"):
        law(pressure_sensor='maybe')


def test_on_target_under_load_the_integrator_nulls_the_pressure_drift():
    rate = 20e3  # Pa/s: a pump delivering more than the leak into a stuck load
    controller = law(cross_port_leakage=0.0)
    g = controller.params.pressure_gain * controller.params.hold_time
    integral = []
    for k in range(1000):
        controller.on_pressure(LOAD_280N + rate * k * DT)
        integral.append(controller.update(50e-9, DT).integral)  # within the deadband
    assert controller.pressure_rate == pytest.approx(rate, rel=1e-2)  # the ramp's slope
    # The drift's rate over the pressure gain is the demand in excess; it goes at 1/hold_time.
    slope = (integral[-1] - integral[-101]) / (100 * DT)
    assert slope == pytest.approx(-rate / g, rel=1e-2)
    for other in (law(cross_port_leakage=0.0, hold_time=0.0),  # off
                  law(cross_port_leakage=0.0, pressure_sensor='ignored')):  # no sensor
        for k in range(300):
            other.on_pressure(LOAD_280N + rate * k * DT)
            other.update(50e-9, DT)
        assert other.integral_volts == 0.0
    unloaded = law(cross_port_leakage=0.0)
    for k in range(300):
        unloaded.on_pressure(20e3 + rate * k * DT)  # 10 N: friction, not a load
        unloaded.update(50e-9, DT)
    assert unloaded.integral_volts == 0.0


def test_under_load_the_pump_never_stops_near_the_target():
    # A stopped pump restarts only past its pressure-loaded breakaway: under load the
    # demand keeps pump_floor of the leakage balance (feed-forward plus integrator).
    leak = XI * LOAD_280N / DP / KAPPA_V
    floor = law(pressure_filter_time=0.0, ki=0.0, pump_floor=0.3)
    free = law(pressure_filter_time=0.0, ki=0.0, pump_floor=0.0)
    for controller in (floor, free):
        controller.on_pressure(LOAD_280N)
    assert floor.update(-4e-6, DT).volts == pytest.approx(0.3 * leak, rel=1e-3)
    assert free.update(-4e-6, DT).volts == pytest.approx(leak - 3585.0 * 4e-6, rel=1e-3)
    assert free.update(-4e-6, DT).volts < 0.0
    assert floor.update(1e-6, DT).volts == pytest.approx(leak + 3585.0 * 1e-6, rel=1e-3)
    far = floor.update(-30e-6, DT).volts  # beyond integrator_threshold: the plain law
    assert far == pytest.approx(leak - 585.0 * 30e-6, rel=1e-3)
    unloaded = law(pressure_filter_time=0.0, ki=0.0)
    unloaded.on_pressure(20e3)
    assert unloaded.update(-4e-6, DT).volts == pytest.approx(-3585.0 * 4e-6)


def _hold_slope(controller, errors, pressures):
    """Run ``errors`` against ``pressures`` at a held reference; return the integrator's
    slope [V/s] over the last 100 ticks."""
    integral = []
    for error, pressure in zip(errors, pressures, strict=True):
        controller.on_reference(0.04)
        controller.on_pressure(pressure)
        controller.update(error, DT)
        integral.append(controller.integral_volts)
    return (integral[-1] - integral[-101]) / (100 * DT)


def test_on_target_the_hold_moves_the_pressure_to_the_middle_of_the_friction_band():
    # Stuck 1 um short at 600 kPa, the load breaks away up (three counts), lands on target.
    errors = [1e-6] * 50 + [850e-9] + [0.0] * 400
    g = LoadCompensatedParameters().pressure_gain * LoadCompensatedParameters().hold_time
    centring = law(cross_port_leakage=0.0, pressure_filter_time=0.0)
    # Up known at 600 kPa, down taken friction_band (60 kPa) below: the middle is 570 kPa,
    # 30 kPa below, approached at 30 kPa / 0.6 s = 50 kPa/s, limited to centring_rate.
    slope = _hold_slope(centring, errors, [600e3] * len(errors))
    assert slope == pytest.approx(-20e3 / g, rel=1e-3)
    still = law(cross_port_leakage=0.0, pressure_filter_time=0.0, centring_time=0.0)
    assert _hold_slope(still, errors, [600e3] * len(errors)) == pytest.approx(0.0, abs=1e-9)
    # Both measured (down at 590 kPa after a slide down): the middle is 595 kPa.
    both = law(cross_port_leakage=0.0, pressure_filter_time=0.0)
    errors = [1e-6] * 50 + [850e-9] * 1500 + [1e-6] + [0.0] * 1500
    pressures = [600e3] * 100 + [590e3] * 2951
    slope = _hold_slope(both, errors, pressures)
    assert slope == pytest.approx(5e3 / 0.6 / g, rel=1e-2)


def test_a_load_flickering_by_one_count_has_not_broken_away():
    # A resting load's count may flip by one (the contacts' nanometres): no breakaway, so no
    # friction band, and the hold only nulls the drift; two counts are a breakaway (down).
    g = LoadCompensatedParameters().pressure_gain * LoadCompensatedParameters().hold_time
    flicker = [0.0] * 50 + [50e-9, 0.0] * 200
    moved = [0.0] * 50 + [100e-9] * 400
    for errors, slope in ((flicker, 0.0), (moved, 20e3 / g)):
        controller = law(cross_port_leakage=0.0, pressure_filter_time=0.0)
        assert _hold_slope(controller, errors, [600e3] * len(errors)) == pytest.approx(
            slope, rel=1e-3, abs=1e-9)


def test_a_reversal_of_the_reference_feeds_the_reversal_travel_forward():
    sine = Sine(100e-6, 0.2, 0.03, delay=0.0)  # peak at t = 1.25 s
    travel, time = 15e-6, 0.1
    ours = law(ki=0.0, reversal_travel=travel, reversal_time=time)
    plain = law(ki=0.0, reversal_travel=0.0)
    kv = ours.params.velocity_gain
    extra = []
    for k in range(1600):
        for controller in (ours, plain):
            controller.on_reference(sine.value(k * DT))
        a, b = ours.update(0.0, DT if k else 0.0), plain.update(0.0, DT if k else 0.0)
        extra.append((k * DT, (a.volts - b.volts) * kv * DT))
    assert sum(x for _, x in extra) == pytest.approx(-travel)  # toward the new direction
    fed = [t for t, x in extra if x != 0.0]
    assert 1.25 <= fed[0] <= 1.25 + 2 * DT and fed[-1] <= fed[0] + time


def test_the_integrator_works_at_any_error_while_the_reference_moves():
    sine = Sine(0.01, 0.2, 0.06, delay=0.0)
    controller = law()
    for k in range(3):
        controller.on_reference(sine.value(k * DT))
        controller.update(500e-6, DT if k else 0.0)
    # the first tick has no speed yet, the next two integrate.
    assert controller.integral_volts == pytest.approx(3000.0 * 500e-6 * DT)


def test_the_integrator_does_not_wind_up_past_the_demand_limit():
    controller = law(ki=5000.0)
    for _ in range(100_000):  # 5000 V/(m s) x 4 um x 1000 s = 20 V unclamped
        out = controller.update(4e-6, 10 * DT)
    assert out.volts == pytest.approx(VOLTS_LIMIT)
    assert controller.integral_volts == pytest.approx(VOLTS_LIMIT - 3585.0 * 4e-6)
    controller.reset()
    assert controller.integral_volts == 0.0


def test_parameters_are_checked():
    with pytest.raises(ValueError, match='exceeds'):
        law(kp=3000.0, switched_gain=KP_MAX - 2000.0)
    with pytest.raises(ValueError, match='load_pressure'):
        law(load_pressure=-1.0)
    assert isinstance(make_law('load_compensated', ki=0.0), LoadCompensatedLaw)


def test_the_loop_passes_the_pressure_and_the_reference_to_the_law():
    loop = ControllerLoop(law(pressure_filter_time=0.0, ki=0.0), Hold(0.04))
    loop.on_pressure(0.0, LOAD_280N)
    loop.on_position(0.001, 0.04)
    s = loop.tick(0.001)
    assert s.volts == pytest.approx(XI * LOAD_280N / DP / KAPPA_V, rel=1e-3)
    assert s.integral == s.volts
    other = ControllerLoop(make_law('switched_gain'), Hold(0.04))
    other.on_pressure(0.0, LOAD_280N)  # a law without a pressure input ignores it
    other.on_position(0.001, 0.04)
    assert other.tick(0.001).volts == 0.0


# The moving reference under load (Tables 6.13, 6.14): the tracking floor.

def unfiltered_law(**params):
    """The law with the pressure reading taken as it comes (no low-pass filter)."""
    return LoadCompensatedLaw(LoadCompensatedParameters(pressure_filter_time=0.0, **params))


def ramp(controller, speed, errors, pressure=LOAD_180N):
    """Feed a reference moving at ``speed`` [m/s] with the given errors; return the outputs."""
    outputs = []
    for k, error in enumerate(errors):
        controller.on_pressure(pressure)
        controller.on_reference(0.03 + speed * k * DT)
        outputs.append(controller.update(error, DT if k else 0.0))
    return outputs


def test_a_lagging_load_under_load_does_not_reverse_the_pump():
    # Descending at 60 um/s (slower than the leak's 106) 50 um behind: the proportional
    # term asks -29 mV, which would reverse the pump; the floor keeps 5 % of the leak's.
    controller = unfiltered_law()
    outputs = ramp(controller, -60e-6, [-50e-6] * 100)
    for out in outputs[2:]:  # a speed from the second change of the reference on
        assert out.volts == pytest.approx(0.05 * LEAK_DEMAND, rel=1e-3)
    assert controller.integral_volts == 0.0  # held at the floor: no windup


def test_the_floor_takes_the_fraction_and_the_sign_of_the_load():
    for fraction, pressure in ((0.3, LOAD_180N), (0.05, -LOAD_180N)):
        controller = unfiltered_law(tracking_floor=fraction)
        out = ramp(controller, 60e-6 * math.copysign(1.0, -pressure), [-50e-6 * math.copysign(
            1.0, pressure)] * 10, pressure)[-1]
        assert out.volts == pytest.approx(fraction * math.copysign(LEAK_DEMAND, pressure),
                                          rel=1e-3)


def test_the_integrator_works_again_once_the_load_has_caught_up():
    controller = unfiltered_law()
    ramp(controller, -60e-6, [-50e-6] * 50)
    assert controller.integral_volts == 0.0
    controller.on_pressure(LOAD_180N)
    controller.on_reference(0.03 - 60e-6 * 50 * DT)
    controller.update(10e-6, DT)
    assert controller.integral_volts == pytest.approx(3000.0 * 10e-6 * DT)


@pytest.mark.parametrize('case', ['fast', 'unloaded', 'ignored', 'held'])
def test_the_floor_acts_only_tracking_under_a_measured_load_within_its_speed(case):
    speed, pressure, params = -60e-6, LOAD_180N, {}
    if case == 'fast':  # faster than twice the leak: the pump has to reverse
        speed = -2.5 * LEAK_SPEED
    elif case == 'unloaded':
        pressure = 20e3
    elif case == 'ignored':
        params = {'pressure_sensor': 'ignored'}
    else:
        speed = 0.0
    errors = [-50e-6] * 20
    ours = ramp(unfiltered_law(**params), speed, errors, pressure)
    plain = ramp(unfiltered_law(**params, tracking_floor=0.0), speed, errors, pressure)
    assert [o.volts for o in ours] == [o.volts for o in plain]
    assert ours[-1].volts < 0.0


def test_over_table_6_14s_sine_the_floor_acts_throughout_and_over_6_13s_near_the_peaks():
    # The leak's 106 um/s at 180 N carries all of the 100 um sine (126 um/s at most) and
    # of the 1 cm sine (12.6 mm/s) only where |r'| <= 2 x 106 um/s, near its peaks.
    omega = 2 * math.pi * 0.2
    for amplitude, expected in ((100e-6, 1.0),
                                (0.01, 2 / math.pi * math.asin(2 * LEAK_SPEED / (0.01 * omega)))):
        sine = Sine(amplitude, 0.2, 0.03, delay=0.0)
        ours, plain = unfiltered_law(ki=0.0), unfiltered_law(ki=0.0, tracking_floor=0.0)
        floored = 0
        ticks = 5000
        for k in range(ticks):
            for controller in (ours, plain):
                controller.on_pressure(LOAD_180N)
                controller.on_reference(sine.value(k * DT))
            # a lag that asks the pump to reverse everywhere
            a, b = ours.update(-100e-6, DT if k else 0.0), plain.update(-100e-6, DT if k else 0.0)
            floored += a.volts != b.volts
        assert floored / ticks == pytest.approx(expected, abs=2e-3)


def test_under_a_measured_load_a_reversal_feeds_no_travel():
    sine = Sine(100e-6, 0.2, 0.03, delay=0.0)  # peak at t = 1.25 s
    ours = unfiltered_law(ki=0.0, reversal_travel=15e-6)
    plain = unfiltered_law(ki=0.0, reversal_travel=0.0)
    for k in range(1600):
        for controller in (ours, plain):
            controller.on_pressure(LOAD_180N)
            controller.on_reference(sine.value(k * DT))
        assert ours.update(0.0, DT if k else 0.0).volts == plain.update(0.0, DT if k else 0.0
                                                                        ).volts


@pytest.mark.parametrize('name', ['tracking_floor', 'tracking_floor_speed'])
def test_the_tracking_floor_parameters_are_checked(name):
    with pytest.raises(ValueError, match=name):
        LoadCompensatedParameters(**{name: -0.1})
