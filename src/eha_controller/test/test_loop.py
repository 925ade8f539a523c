import math

import pytest

from eha_amplifier.protocol import NegativeEncoding, volts_to_speed_word
from eha_controller.laws import make_law
from eha_controller.loop import ControllerLoop
from eha_controller.reference import Hold, Step


def test_tick_is_the_law_and_the_amplifier_protocol_of_the_newest_reading():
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
        assert s.speed_rpm == out.volts * 400.0
        assert s.speed_word == volts_to_speed_word(out.volts)
        assert not s.fault


def test_speed_word_follows_a_new_negative_encoding_at_the_same_demand():
    loop = ControllerLoop(make_law('proportional'), Hold(0.01))
    loop.on_position(0.001, 0.011)
    ones = loop.tick(0.001).speed_word
    loop.negative_encoding = NegativeEncoding.TWOS_COMPLEMENT
    loop.on_position(0.002, 0.011)
    s = loop.tick(0.002)
    assert s.volts == pytest.approx(-0.585)
    assert ones == volts_to_speed_word(s.volts, NegativeEncoding.ONES_COMPLEMENT)
    assert s.speed_word == volts_to_speed_word(s.volts, NegativeEncoding.TWOS_COMPLEMENT)
    assert s.speed_word == (ones + 1) & 0xFFFF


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
        assert (s.fault, s.fault_reason, s.volts, s.speed_rpm, s.speed_word) == (
            True, reason, 0.0, 0.0, 0)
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
