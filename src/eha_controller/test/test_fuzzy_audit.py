"""The fuzzy controller against thesis sections 5.6-5.8 and Fig. 5.12 (docs/controller.md).

Each test is one point of the audit; the references are the thesis's numbers: 1 rpm
threshold (5.8), Kp = 585..1250 V/m (5.7), 400 rpm per volt and the speed word
``volts * 400 * 32767 / 4000`` of ``SendComm`` (appendix A), 0.122 rpm per word count
(4000/32767, section 3.1), 50 nm encoder increments (chapter 3).
"""

import math

import pytest

from eha_amplifier.emulator import SMTBD1Config, SMTBD1Emulator
from eha_amplifier.protocol import (
    SERIAL_SPEED_CONTROL,
    NegativeEncoding,
    SpeedWordEncoder,
    sequence_frames,
    speed_frame,
)
from eha_controller.fis import config_path, load_system
from eha_controller.laws import FuzzyLaw, FuzzyParameters

INCREMENT = 50e-9  # m, the encoder's resolution (chapter 3)
ONE_RPM_VOLTS = 1.0 / 400.0  # 5.8's threshold at SendComm's 400 rpm/V (appendix A)
RPM_PER_WORD = 4000.0 / 32767.0  # 0.122 rpm (section 3.1)


def test_the_threshold_raises_every_error_up_to_40_counts_to_one_rpm_with_its_sign():
    # 5.8: "any demanded motor speed below one rpm was set to be exactly one rpm" -- the
    # demand Kp(|e|) e, after the gain. Near zero Kp is 1250 V/m (5.7): 1 rpm = 2.5 mV is
    # Kp e at e = 2.0 um, so errors of 1 to 40 counts all demand 1 rpm, 41 counts their own.
    law = FuzzyLaw()
    for counts in range(1, 41):
        for sign in (1, -1):
            out = law.update(sign * counts * INCREMENT, 1e-3)
            assert out.threshold_raised
            assert out.volts == sign * ONE_RPM_VOLTS
    out = law.update(41 * INCREMENT, 1e-3)
    assert not out.threshold_raised
    assert out.volts == pytest.approx(out.gain * 41 * INCREMENT, rel=1e-15)
    assert out.volts > ONE_RPM_VOLTS
    assert 1249 < out.gain <= 1250


@pytest.mark.parametrize(('start', 'amplitude'), [
    (0.01, 0.05),     # Table 6.2: 5 cm step from 1 cm
    (0.01, 200e-9),   # Table 6.6: 200 nm step
    (0.04, 10e-6),    # Table 6.12: 10 um at a 3 cm spring bias
])
def test_on_target_the_demand_is_zero_not_one_rpm(start, amplitude):
    # 5.8's threshold raises a demand below 1 rpm, not a zero one: the reading of the
    # target's own count is on target. reference - count * 50 nm (as the loop and the batch
    # runner compute it) rounds to a few 1e-18 m for these tables' targets.
    reference = start + amplitude
    position = round(reference / INCREMENT) * INCREMENT
    error = reference - position
    assert 0.0 < abs(error) < 1e-17
    out = FuzzyLaw().update(error, 1e-3)
    assert (out.volts, out.threshold_raised) == (0.0, False)
    assert FuzzyLaw().update(error + INCREMENT, 1e-3).volts == ONE_RPM_VOLTS


def _manual_amplifier() -> tuple[SMTBD1Emulator, float]:
    """An emulated SMT-BD1 in serial speed control (section 3.1), and a time after it."""
    amplifier = SMTBD1Emulator(SMTBD1Config(processing_time=1e-3))
    t = 0.0
    for frame in sequence_frames(SERIAL_SPEED_CONTROL):
        amplifier.receive(frame, t)
        t += 0.1
        amplifier.pending_output(t)
    return amplifier, t


def _runs_at(amplifier: SMTBD1Emulator, t: float, word: int) -> float:
    amplifier.receive(speed_frame(word), t)
    return amplifier.speed_rpm(t + 0.05)


def test_the_amplifier_runs_one_rpm_as_8_or_9_word_counts():
    # 1 rpm is 8.19 counts of 0.122 rpm: SendComm rounds +1 rpm to 8 counts, 0.977 rpm, and
    # complements the bits of -1 rpm's 8 (ones' complement, appendix A), which the SMT-BD1
    # reads as -9 counts, -1.099 rpm; the exact negative (two's complement) is -8.
    assert ONE_RPM_VOLTS * 400 / RPM_PER_WORD == pytest.approx(8.19175)
    amplifier, t = _manual_amplifier()
    law = FuzzyLaw()
    sendcomm = SpeedWordEncoder(NegativeEncoding.ONES_COMPLEMENT)
    twos = SpeedWordEncoder(NegativeEncoding.TWOS_COMPLEMENT)
    cases = [(INCREMENT, sendcomm, 0x0008, 8), (-INCREMENT, sendcomm, 0xFFF7, -9),
             (-INCREMENT, twos, 0xFFF8, -8), (0.0, sendcomm, 0x0000, 0)]
    for error, encoder, word, counts in cases:
        assert encoder.word(law.update(error, 1e-3).volts) == word
        t += 0.1
        assert _runs_at(amplifier, t, word) == pytest.approx(counts * RPM_PER_WORD)
    assert 8 * RPM_PER_WORD == pytest.approx(0.9766, abs=1e-4)
    assert -9 * RPM_PER_WORD == pytest.approx(-1.0987, abs=1e-4)


def test_without_the_threshold_a_one_count_error_is_no_motion_or_a_creep():
    # Why 5.8 needed the threshold: Kp e at one count is 62.5 uV, 0.025 rpm, a fifth of a
    # word count. SendComm rounds it to 0 (the motor stands) for a positive error and to
    # ~0 = -1 count (-0.122 rpm) for a negative one; below half a count (0.061 rpm, errors
    # of 2 counts at 1250 V/m) a positive error moves nothing.
    law = FuzzyLaw(FuzzyParameters(motor_speed_threshold=0.0))
    sendcomm = SpeedWordEncoder()
    for counts, word in ((1, 0x0000), (2, 0x0000), (3, 0x0001), (-1, 0xFFFF), (-2, 0xFFFF)):
        volts = law.update(counts * INCREMENT, 1e-3).volts
        assert volts == pytest.approx(law.gain(counts * INCREMENT) * counts * INCREMENT)
        assert sendcomm.word(volts) == word


def test_kp_is_eq_5_7s_weighted_average_of_the_four_singletons_at_fig_5_13s_error():
    # 5.6-5.7: one input (|e|), four Gaussian sets, rules large->low 585, medium->average
    # 750, small->high 1000, verysmall->veryhigh 1250; u = sum(c_i x_i) / sum(c_i) (Eq. 5.7)
    # with c_i the set memberships (min/prod of one term and a singleton: the membership
    # itself). Fig. 5.13: 57.4 um gives Kp = 1060. Memberships by hand from the .fis file.
    system = load_system(config_path())
    e = 57.4e-6
    large, medium, small, verysmall = (mf.params for mf in system.inputs[0].mfs)
    sigma1, c1 = large[0], large[1]
    c = [math.exp(-((e - c1) / sigma1) ** 2 / 2) if e < c1 else 1.0,
         math.exp(-((e - medium[1]) / medium[0]) ** 2 / 2),
         math.exp(-((e - small[1]) / small[0]) ** 2 / 2),
         math.exp(-((e - verysmall[1]) / verysmall[0]) ** 2 / 2)]
    kp = sum(ci * xi for ci, xi in zip(c, (585, 750, 1000, 1250), strict=True)) / sum(c)
    law = FuzzyLaw()
    assert law.gain(e) == pytest.approx(kp, rel=1e-12)
    assert law.gain(-e) == law.gain(e)
    assert abs(kp - 1060) <= 1
    assert law.update(-e, 1e-3).volts == pytest.approx(-kp * e, rel=1e-12)


def test_the_error_is_the_only_input_and_the_law_has_no_memory():
    # 5.7: "the positional error alone would be sufficient input"; 5.8: the controllers'
    # input is the positional error, their output Kp, multiplied by the error. No error rate,
    # no filter: the demand at an error is the same whatever came before it.
    system = load_system(config_path())
    assert [v.name for v in system.inputs] == ['error']
    assert system.inputs[0].range[0] == 0.0  # |e|
    history = FuzzyLaw()
    for e in (1e-3, -3e-4, 2e-6, 0.0, 5e-5):
        history.update(e, 1e-3)
    for e in (57.4e-6, -1e-6, 3e-3):
        assert history.update(e, 1e-3) == FuzzyLaw().update(e, 0.0)
