import math

import pytest

from eha_controller.laws import make_law
from eha_controller.loop import ControllerLoop, ReadingLimits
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
    far = ControllerLoop(make_law('proportional'), Hold(0.01))
    far.on_position(0.002, 0.03)
    s = far.tick(0.002)
    assert (s.volts, s.clamped) == (-10.0, True)  # 11.7 V asked; the +-10 V input range


def test_encoder_timeout_outside_0_to_1_s_is_refused():
    for timeout in (0.0, -1e-3, 1.5, math.nan):
        with pytest.raises(ValueError, match='encoder_timeout: '):
            ControllerLoop(make_law('proportional'), None, timeout)


def test_tick_latches_missing_stale_and_non_finite_inputs_at_zero_volts():
    cases = [
        ([], 'no encoder reading yet'),
        ([(0.001, 0.011)], 'no encoder reading for 6.0 ms (encoder_gap_latch 5 ms)'),
        ([(0.007, math.inf)], 'encoder reading is not finite (inf)'),
    ]
    for readings, reason in cases:
        loop = ControllerLoop(make_law('proportional'), Hold(0.01), 0.005, 0.005)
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


def test_encoder_gap_latch_outside_timeout_to_1_s_is_refused():
    for timeout, gap_latch in ((0.01, 0.005), (0.01, 1.5), (0.01, math.nan)):
        with pytest.raises(ValueError, match='encoder_gap_latch: '):
            ControllerLoop(make_law('proportional'), None, timeout, gap_latch)


def run(loop, readings, ticks):
    """Feed ``readings`` {tick: position} and tick at 1 kHz; return each tick's (gap, fault, V)."""
    out = []
    for k in range(ticks):
        t = k * 1e-3
        if k in readings:
            loop.on_position(t, readings[k])
        s = loop.tick(t)
        out.append((s.gap, s.fault, s.volts))
    return out


def test_a_short_gap_in_the_readings_is_0_v_from_the_timeout_and_resumes():
    # 1 kHz readings 1 mm short of the hold (585 V/m: 0.585 V), none from tick 10 to 59.
    loop = ControllerLoop(make_law('proportional'), Hold(0.01), 0.01, 0.1)
    readings = {k: 0.009 for k in range(100) if not 10 <= k < 60}
    ticks = run(loop, readings, 100)
    # The last reading came at tick 9: its age passes 10 ms at tick 20, 0 V from there.
    assert all(not gap and v == pytest.approx(0.585) for gap, _, v in ticks[:20])
    assert all(gap and v == 0.0 for gap, _, v in ticks[20:60])
    assert not any(fault for _, fault, _ in ticks)
    assert all(not gap and v == pytest.approx(0.585) for gap, _, v in ticks[60:])


def test_a_gap_longer_than_the_gap_latch_latches_a_fault():
    loop = ControllerLoop(make_law('proportional'), Hold(0.01), 0.01, 0.1)
    readings = {k: 0.009 for k in range(300) if not 10 <= k < 150}
    ticks = run(loop, readings, 300)
    assert all(gap and not fault and v == 0.0 for gap, fault, v in ticks[20:110])
    # Age 101 ms at tick 110 (the last reading at tick 9): latched, and held after readings
    # return at tick 150.
    assert all(fault and v == 0.0 for _, fault, v in ticks[110:])
    assert loop.state.fault_reason == 'no encoder reading for 101.0 ms (encoder_gap_latch 100 ms)'
    loop.reset_fault()
    loop.on_position(0.3, 0.009)
    assert loop.tick(0.3).volts == pytest.approx(0.585)


def test_a_reading_outside_the_stroke_latches_a_fault():
    limits = ReadingLimits((0.0, 0.12), margin=0.005)
    for position, bad in ((0.124, False), (0.1251, True), (-0.0049, False), (-0.0051, True),
                          (1.0, True)):
        loop = ControllerLoop(make_law('proportional'), Hold(0.06), limits=limits)
        loop.on_position(0.0, position)
        s = loop.tick(0.0)
        assert (s.fault, s.volts == 0.0) == (bad, bad), position
        if bad:
            assert s.fault_reason == (f'encoder reading {position:.6f} m is outside the stroke '
                                      '[0, 0.12] m (margin 5 mm)')


def test_a_jump_faster_than_the_actuator_latches_a_fault():
    # Top speed 4000 rpm x D_p / A (thesis 3.1 and nomenclature) = 0.140 m/s; the limit is
    # 2 times that, plus one 50 nm count, per second between the samples.
    limit = 2 * 4000 * 2 * math.pi / 60 * 1.6925e-7 / 5.05e-4 * 1e-3 + 50e-9
    for step, bad in ((limit * 0.99, False), (limit * 1.01, True), (-0.01, True)):
        loop = ControllerLoop(make_law('proportional'), Hold(0.06))
        loop.on_position(0.0, 0.06)
        loop.tick(0.0)
        loop.on_position(1e-3, 0.06 + step)
        s = loop.tick(1e-3)
        assert (s.fault, s.volts == 0.0) == (bad, bad), step
    assert s.fault_reason.startswith('encoder reading jumped -10.0000 mm in 1.0 ms')
    # The sample times, not the arrival times, time the jump: two readings 2 ms apart in
    # their samples arriving together are judged over 2 ms.
    loop = ControllerLoop(make_law('proportional'), Hold(0.06))
    loop.on_position(0.0, 0.06, sample_time=0.0)
    loop.on_position(0.0, 0.06 + 1.5 * limit, sample_time=2e-3)
    assert not loop.tick(0.0).fault
    # After a gap the allowance grows with the time between the samples.
    loop.on_position(0.05, 0.06 + 1.5 * limit + 40 * limit, sample_time=0.05)
    assert not loop.tick(0.05).fault
