import math

import pytest

from eha_controller.laws import make_law
from eha_controller.loop import ControllerLoop
from eha_controller.reference import Hold, Step


def test_tick_is_the_law_of_the_newest_reading():
    loop = ControllerLoop(make_law('fuzzy'), Step(1e-4, 0.01, delay=0.002))
    law = make_law('fuzzy')
    positions = [0.01, 0.01, 0.01, 0.01002, 0.01002, 0.0101, 0.0101, 0.0102, 0.0102]
    for k, position in enumerate(positions, start=1):
        t = k * 1e-3
        loop.on_position(t, position)
        s = loop.tick(t)
        error = (0.0101 if t >= 0.002 else 0.01) - position
        out = law.update(error, 1e-3)
        assert (s.error, s.volts, s.gain, s.clamped, s.threshold_raised, s.integral) == (
            error, out.volts, out.gain, out.clamped, out.threshold_raised, out.integral)
        assert not s.fault


def test_the_demand_is_kp_times_the_error_in_volts_within_10_v():
    loop = ControllerLoop(make_law('proportional'), Hold(0.01))
    loop.on_position(0.001, 0.011)
    assert loop.tick(0.001).volts == pytest.approx(-585 * 1e-3)  # thesis 4.1, Kp 585 V/m
    loop.on_position(0.002, 0.03)
    s = loop.tick(0.002)
    assert (s.volts, s.clamped) == (-10.0, True)  # 11.7 V asked; the +-10 V input range


def test_encoder_timeout_outside_0_to_1_s_is_refused():
    for timeout in (0.0, -1e-3, 1.5, math.nan):
        with pytest.raises(ValueError, match='encoder_timeout: '):
            ControllerLoop(make_law('proportional'), None, timeout)


def test_tick_latches_missing_stale_and_non_finite_inputs_at_zero_volts():
    cases = [
        ([], 'no encoder reading yet'),
        ([(0.001, 0.011)], 'no encoder reading for 6.0 ms (timeout 5 ms)'),
        ([(0.007, math.inf)], 'encoder reading is not finite (inf)'),
    ]
    for readings, reason in cases:
        loop = ControllerLoop(make_law('proportional'), Hold(0.01))
        for t, position in readings:
            loop.on_position(t, position)
        s = loop.tick(0.007)
        assert (s.fault, s.fault_reason, s.volts) == (True, reason, 0.0)
        loop.on_position(0.008, 0.011)
        assert loop.tick(0.008).fault  # latched until reset
        loop.reset_fault()
        s = loop.tick(0.008)
        assert not s.fault
        assert s.volts == pytest.approx(-0.585)
    unset = ControllerLoop(make_law('proportional'), None)
    unset.on_position(0.001, 0.011)
    assert unset.tick(0.001).fault_reason == 'no reference received'
    unset.reset_fault()
    unset.set_reference_value(0.01)
    assert unset.tick(0.002).volts == pytest.approx(-0.585)
