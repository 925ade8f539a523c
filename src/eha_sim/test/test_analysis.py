import math

import numpy as np
import pytest

from eha_controller.reference import Sine, Step
from eha_sim.campaign.analysis import (
    discrete,
    mean_std,
    relative_step_error,
    run_metrics,
    settle_mean,
    sine_peak_error,
    sine_peak_times,
    step_metrics,
)


def first_order_step(tau=0.126, amplitude=0.01, delay=1.0, duration=10.0, short=0.0):
    t = np.arange(1, int(duration * 1000) + 1) * 1e-3
    x = np.where(t < delay, 0.0,
                 (amplitude - short) * (1 - np.exp(-(t - delay) / tau)))
    return t, x


def test_step_metrics_of_an_exponential_match_the_closed_form():
    tau = 0.126  # 1 / (Kp * 0.0136 m/s/V) at Kp 585
    t, x = first_order_step(tau)
    m = step_metrics(t, x, step_time=1.0, start_position=0.0, amplitude=0.01)
    # Settles within 50 nm of its final value when 0.01 * exp(-T / tau) = 50 nm, T after
    # the step at 1 s on the run's clock.
    assert m.settle_s == pytest.approx(1.0 + tau * math.log(0.01 / 50e-9), abs=2e-3)
    assert m.overshoot_pct == pytest.approx(0.0, abs=1e-6)
    assert m.error == pytest.approx(0.0, abs=1e-9)


def test_settling_counts_until_the_last_entry_into_the_band_hand_computed():
    # Half-second samples, step of 1 um at 1 s: inside the 50 nm band around the 1 um
    # steady state at 2.0 s (-20 nm), out again at 2.5 s (+80 nm), back in at 3.0 s for
    # good. Settled at 3.0 s on the run's clock, as the thesis counts (the first entry
    # would say 2.0 s, from the step 2.0 s); the peak 1.08 um is an 8 % overshoot; the last
    # 1 s (6.5, 7.0, 7.5 s) averages to 1 um.
    t = np.arange(16) * 0.5
    x = np.r_[0.0, 0.0, 0.0, 0.5, 0.98, 1.08, 1.03, np.full(9, 1.0)] * 1e-6
    m = step_metrics(t, x, step_time=1.0, start_position=0.0, amplitude=1e-6)
    assert m.settle_s == 3.0
    assert m.overshoot_pct == pytest.approx(8.0, abs=1e-9)
    assert m.error == pytest.approx(0.0, abs=1e-15)


def test_undershoot_is_a_negative_overshoot_as_in_the_thesis_proportional_rows():
    # Table 6.3 PC: -1.48 % of a 100 um step = stopped 1.48 um short.
    t, x = first_order_step(amplitude=100e-6, short=1.48e-6)
    m = step_metrics(t, x, 1.0, 0.0, 100e-6)
    assert m.overshoot_pct == pytest.approx(-1.48, abs=1e-3)
    assert m.error == pytest.approx(1.48e-6, rel=1e-6)


def test_never_settling_run_gives_nan():
    t = np.arange(1, 5001) * 1e-3
    x = np.where(t < 1.0, 0.0, 1e-6 + 1e-6 * np.sign(np.sin(2 * np.pi * 2 * t)))
    assert math.isnan(step_metrics(t, x, 1.0, 0.0, 1e-6).settle_s)


def test_sine_peak_error_of_a_lagged_sine_is_the_amplitude_loss():
    # A first-order lag: x = A cos(phi) sin(wt - phi); the response's peak is A cos(phi).
    f, amplitude, tau = 0.2, 0.01, 0.126
    w = 2 * math.pi * f
    phi = math.atan(w * tau)
    t = np.arange(1, 16001) * 1e-3
    reference = amplitude * np.sin(w * (t - 1.0))
    x = amplitude * math.cos(phi) * np.sin(w * (t - 1.0) - phi)
    error = sine_peak_error(t, x, reference, f, 1.0)
    assert error == pytest.approx(amplitude * (1 - math.cos(phi)), rel=1e-3)
    # ~123 um: the linear loop's share of the thesis's 97 um (Table 6.7).
    assert 110e-6 < error < 130e-6


def test_sine_peak_times_skip_the_first_cycle_and_alternate_every_half_period():
    # 0.2 Hz from 1 s: the first cycle ends at 6 s, its next maximum is a quarter period
    # (1.25 s) later, then a minimum or maximum every 2.5 s up to the end.
    peaks = sine_peak_times(0.2, 1.0, 14.75)
    assert peaks == pytest.approx([7.25, 9.75, 12.25, 14.75])
    sine = np.sin(2 * np.pi * 0.2 * (peaks - 1.0))
    assert sine == pytest.approx([1.0, -1.0, 1.0, -1.0])
    assert sine_peak_times(0.2, 1.0, 7.0).size == 0


def test_relative_step_error_ignores_the_offset_already_there():
    t = np.arange(1, 10001) * 1e-3
    held_short = 18e-6
    x = 0.04 - held_short + np.where(t < 1.0, 0.0, 10e-6 - 4e-6)
    assert relative_step_error(t, x, 1.0, 10e-6) == pytest.approx(4e-6, rel=1e-9)


def test_run_metrics_dispatches_on_the_scenario_kind():
    t, x = first_order_step()
    step = Step(amplitude=0.01, start_position=0.0)
    out = run_metrics({'kind': 'step', 'window': 1.0}, step, t, x, np.zeros_like(t))
    assert set(out) == {'settle_s', 'overshoot_pct', 'error'}
    sine = Sine(amplitude=0.01, frequency=0.2, bias=0.06, delay=1.0)
    ref = np.array([sine.value(v) for v in t])
    assert run_metrics({'kind': 'sine'}, sine, t, ref, ref) == {'error': 0.0}
    assert run_metrics({'kind': 'drift'}, None, t, x, x) == {}


def test_discrete_rounds_to_the_encoder_increment_half_up():
    # Section 6.1 / Table 6.1: 133 +- 53.7 nm -> 150 +- 50 nm; 83.3 -> 100; 25 -> 50.
    assert discrete(133e-9) == pytest.approx(150e-9)
    assert discrete(53.7e-9) == pytest.approx(50e-9)
    assert discrete(83.3e-9) == pytest.approx(100e-9)
    assert discrete(25e-9) == pytest.approx(50e-9)
    assert discrete(24e-9) == pytest.approx(0.0)


def test_mean_std_is_the_sample_std_and_skips_nan():
    mean, std = mean_std([1.0, 2.0, 3.0, math.nan])
    assert (mean, std) == (2.0, 1.0)
    assert math.isnan(mean_std([math.nan])[0])


def test_settle_mean_counts_a_run_that_never_settled_at_the_record_end():
    assert settle_mean([2.0, 4.0], 10.0) == 3.0  # all settled: the plain mean
    assert settle_mean([2.0, math.nan, 3.0], 10.0) == pytest.approx(5.0)  # (2 + 10 + 3) / 3
    assert settle_mean([math.nan], 16.0) == 16.0
    assert math.isnan(settle_mean([], 10.0))
    with pytest.raises(ValueError, match='record_end'):
        settle_mean([1.0], 0.0)
