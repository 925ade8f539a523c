import math

import pytest

from eha_controller.reference import STROKE, Hold, Sine, Step, make_reference


def test_default_stroke_is_12_cm():
    assert STROKE == (0.0, 0.12)


def test_hold():
    ref = Hold(0.03)
    assert [ref.value(t) for t in (0.0, 1.0, 100.0)] == [0.03] * 3


def test_step_is_delayed_one_second_by_default():
    ref = Step(0.01, 0.02)
    assert ref.value(0.0) == 0.02
    assert ref.value(0.999) == 0.02
    assert ref.value(1.0) == pytest.approx(0.03)
    assert ref.value(10.0) == pytest.approx(0.03)
    down = Step(-100e-6, 0.05, delay=0.5)
    assert down.value(0.6) == pytest.approx(0.0499)


def test_sine_0_2_hz_1_cm():
    ref = Sine(0.01, 0.2, 0.06, delay=1.0)
    assert ref.value(0.5) == 0.06
    assert ref.value(1.0) == pytest.approx(0.06)
    assert ref.value(1.0 + 1.25) == pytest.approx(0.07)
    assert ref.value(1.0 + 3.75) == pytest.approx(0.05)
    assert ref.value(1.0 + 5.0 + 1.25) == pytest.approx(0.07)
    assert ref.value(7.0) == pytest.approx(0.06 + 0.01 * math.sin(2 * math.pi * 0.2 * 6.0))


@pytest.mark.parametrize(('build', 'message'), [
    (lambda: Hold(0.121), r'position = 0.121 m is outside the stroke \[0, 0.12\] m'),
    (lambda: Hold(-1e-6), 'position'),
    (lambda: Step(0.02, 0.11), 'start_position \\+ amplitude = 0.13'),
    (lambda: Step(0.01, 0.13), 'start_position = 0.13'),
    (lambda: Step(0.01, 0.02, delay=-1.0), 'delay must be >= 0'),
    (lambda: Sine(0.01, 0.2, 0.005), r'bias - \|amplitude\| = -0.005'),
    (lambda: Sine(-0.01, 0.2, 0.115), r'bias \+ \|amplitude\| = 0.125'),
    (lambda: Sine(0.01, 0.0, 0.06), 'frequency must be > 0'),
    (lambda: Sine(0.01, math.nan, 0.06), 'frequency must be a finite number'),
    (lambda: Hold(0.05, stroke=(0.1, 0.0)), 'min < max'),
    (lambda: Hold(0.15, stroke=(0.0, 0.1)), r'outside the stroke \[0, 0.1\]'),
])
def test_out_of_stroke_references_are_rejected(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_custom_stroke_and_factory():
    ref = make_reference('sine', amplitude=100e-6, frequency=0.2, bias=0.2,
                         stroke=(0.0, 0.3))
    assert isinstance(ref, Sine)
    assert make_reference('hold', position=0.01).value(3.0) == 0.01
    assert make_reference('step', amplitude=1e-6, start_position=0.05).value(2.0) == (
        pytest.approx(0.050001))
    with pytest.raises(ValueError, match="unknown reference 'ramp'"):
        make_reference('ramp')
    with pytest.raises(ValueError, match="reference 'hold'"):
        make_reference('hold', height=0.01)
