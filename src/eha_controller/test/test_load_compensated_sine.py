"""The moving-reference parts of ``load_compensated`` under load (Tables 6.13, 6.14)."""

import math

import pytest

from eha_controller.laws import LoadCompensatedLaw, LoadCompensatedParameters
from eha_controller.reference import Sine

DT = 1e-3
# Table 2.1: pump displacement, actuator area, motor gain, cross-port leakage.
DP = 1.6925e-7
AREA = 5.05e-4
KAPPA_V = 40.55
XI = 1.5e-13
LOAD_180N = 180.0 / AREA
"""Chamber pressure difference holding the spring's 180 N at the 2 cm bias (Table 6.14) [Pa]."""
LEAK_DEMAND = XI * LOAD_180N / (DP * KAPPA_V)
"""Demand [V] whose pump flow replaces the cross-port leak at 180 N: 7.8 mV."""
LEAK_SPEED = XI * LOAD_180N / AREA
"""Load speed [m/s] the leak alone gives at 180 N: 106 um/s."""


def law(**params):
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
    controller = law()
    outputs = ramp(controller, -60e-6, [-50e-6] * 100)
    for out in outputs[2:]:  # a speed from the second change of the reference on
        assert out.volts == pytest.approx(0.05 * LEAK_DEMAND, rel=1e-3)
    assert controller.integral_volts == 0.0  # held at the floor: no windup


def test_the_floor_takes_the_fraction_and_the_sign_of_the_load():
    for fraction, pressure in ((0.3, LOAD_180N), (0.05, -LOAD_180N)):
        controller = law(tracking_floor=fraction)
        out = ramp(controller, 60e-6 * math.copysign(1.0, -pressure), [-50e-6 * math.copysign(
            1.0, pressure)] * 10, pressure)[-1]
        assert out.volts == pytest.approx(fraction * math.copysign(LEAK_DEMAND, pressure),
                                          rel=1e-3)


def test_the_integrator_works_again_once_the_load_has_caught_up():
    controller = law()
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
    ours = ramp(law(**params), speed, errors, pressure)
    plain = ramp(law(**params, tracking_floor=0.0), speed, errors, pressure)
    assert [o.volts for o in ours] == [o.volts for o in plain]
    assert ours[-1].volts < 0.0


def test_over_table_6_14s_sine_the_floor_acts_throughout_and_over_6_13s_near_the_peaks():
    # The leak's 106 um/s at 180 N carries all of the 100 um sine (126 um/s at most) and
    # of the 1 cm sine (12.6 mm/s) only where |r'| <= 2 x 106 um/s, near its peaks.
    omega = 2 * math.pi * 0.2
    for amplitude, expected in ((100e-6, 1.0),
                                (0.01, 2 / math.pi * math.asin(2 * LEAK_SPEED / (0.01 * omega)))):
        sine = Sine(amplitude, 0.2, 0.03, delay=0.0)
        ours, plain = law(ki=0.0), law(ki=0.0, tracking_floor=0.0)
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
    ours, plain = law(ki=0.0, reversal_travel=15e-6), law(ki=0.0, reversal_travel=0.0)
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
