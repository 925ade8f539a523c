"""The thesis's performance metrics (chapter 6) on time, position and reference arrays (SI).

Settling time, overshoot, steady-state and discrete error, the sine peak error, Table 6.12's
relative error, means over runs and the PC/SGC ordering; docs/campaign.md defines each as
the thesis counts it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

ENCODER_INCREMENT = 50e-9
"""Encoder resolution [m] and the thesis's settling band and discretisation step."""
ORDERING_TIE = 0.05
"""Two values within this fraction of the larger are a tie (consistent with either order)."""
DEFAULT_WINDOW = 1.0
"""Steady-state window [s] of a step scenario without ``metrics.window``."""


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response (SI units; percent for overshoot)."""

    settle_s: float
    overshoot_pct: float
    error: float
    window: float


def _check(t: np.ndarray, x: np.ndarray) -> None:
    if t.shape != x.shape or t.ndim != 1 or t.size < 2:
        msg = f'time and position must be equal 1-D arrays of >= 2 samples: {t.shape}, {x.shape}'
        raise ValueError(msg)


def steady_state_value(t: np.ndarray, x: np.ndarray, window: float = DEFAULT_WINDOW) -> float:
    """Mean of ``x`` over the last ``window`` seconds."""
    _check(t, x)
    if not 0 < window <= t[-1] - t[0]:
        msg = f'window: {window} s must be positive and no longer than the run'
        raise ValueError(msg)
    return float(np.mean(x[t >= t[-1] - window]))


def step_metrics(
    t: np.ndarray,
    x: np.ndarray,
    step_time: float,
    start_position: float,
    amplitude: float,
    window: float = DEFAULT_WINDOW,
    band: float = ENCODER_INCREMENT,
) -> StepMetrics:
    """Settling time, percent overshoot and steady-state error of a step response.

    Args:
        t: Sample times [s].
        x: Measured position [m].
        step_time: When the reference stepped [s].
        start_position: Reference before the step [m].
        amplitude: Step size [m], signed.
        window: Steady-state window at the end of the run [s].
        band: Settling band around the steady-state value [m].

    ``settle_s`` is a time stamp of ``t`` (the run's clock, t = 0 at the record's start):
    the first sample after the last one outside the band; ``step_time`` when none is outside.
    """
    _check(t, x)
    if amplitude == 0:
        msg = 'amplitude: a step of 0 m has no settling time or overshoot'
        raise ValueError(msg)
    final_reference = start_position + amplitude
    steady = steady_state_value(t, x, window)
    after = t >= step_time
    if not np.any(after):
        msg = f'step_time: {step_time} s is after the end of the run'
        raise ValueError(msg)
    ta, xa = t[after], x[after]
    outside = np.nonzero(np.abs(xa - steady) > band)[0]
    if outside.size == 0:
        settle = float(step_time)
    elif outside[-1] + 1 < ta.size:
        settle = float(ta[outside[-1] + 1])
    else:
        settle = math.nan  # never settled within the run
    direction = math.copysign(1.0, amplitude)
    peak = float(np.max(direction * xa)) * direction
    overshoot = (peak - final_reference) / amplitude * 100.0
    return StepMetrics(settle, overshoot, abs(final_reference - steady), window)


def sine_peak_times(frequency: float, start_time: float, end: float,
                    settle_cycles: int = 1) -> np.ndarray:
    """Return the times [s] up to ``end`` of the sine's peaks after ``settle_cycles`` cycles.

    The first is a maximum for a positive amplitude; maxima and minima alternate.
    """
    period = 1.0 / frequency
    first = start_time + settle_cycles * period + period / 4
    return np.arange(first, end + 1e-12, period / 2)


def sine_peak_error(
    t: np.ndarray,
    x: np.ndarray,
    reference: np.ndarray,
    frequency: float,
    start_time: float,
    settle_cycles: int = 1,
) -> float:
    """Mean error at the sine's peaks: reference peak minus the response's peak [m].

    For every peak (maximum and minimum) of ``bias + amplitude * sin(2 pi f (t - start))``
    after the first ``settle_cycles`` cycles, the error is the distance between the
    reference's extreme value and the measured position's extreme value within the same
    half-cycle (a quarter period either side of the reference peak); see docs/campaign.md.
    """
    _check(t, x)
    if frequency <= 0:
        msg = f'frequency: {frequency} Hz must be positive'
        raise ValueError(msg)
    period = 1.0 / frequency
    peaks = sine_peak_times(frequency, start_time, t[-1] - period / 4, settle_cycles)
    if peaks.size == 0:
        msg = 'the run holds no complete sine peak after the settling cycles; make it longer'
        raise ValueError(msg)
    errors = []
    for k, peak in enumerate(peaks):
        window = (t >= peak - period / 4) & (t < peak + period / 4)
        if k % 2 == 0:  # maxima, then minima alternate from the first quarter period on
            errors.append(abs(np.max(reference[window]) - np.max(x[window])))
        else:
            errors.append(abs(np.min(reference[window]) - np.min(x[window])))
    return float(np.mean(errors))


def relative_step_error(
    t: np.ndarray,
    x: np.ndarray,
    step_time: float,
    amplitude: float,
    window: float = DEFAULT_WINDOW,
) -> float:
    """Error of the step itself: ``|(x_after - x_before) - amplitude|`` [m].

    ``x_before`` is the mean over ``window`` seconds before the step, ``x_after`` over the
    last ``window`` seconds of the run. Table 6.12 reports this "mean relative error" for a
    10 um step made while the spring already holds the load ~18 um short of its reference.
    """
    _check(t, x)
    before = (t >= step_time - window) & (t < step_time)
    if not np.any(before):
        msg = f'window: no samples in the {window} s before the step at {step_time} s'
        raise ValueError(msg)
    return abs(steady_state_value(t, x, window) - float(np.mean(x[before])) - amplitude)


def discrete(value: float, increment: float = ENCODER_INCREMENT) -> float:
    """Round ``value`` to the encoder's increment (half-way values round up)."""
    return math.floor(value / increment + 0.5) * increment


def mean_std(values: list[float] | np.ndarray) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1, as over the thesis's 10 runs)."""
    arr = np.asarray(values, dtype=float)
    arr = arr[np.isfinite(arr)]
    if arr.size == 0:
        return math.nan, math.nan
    std = float(np.std(arr, ddof=1)) if arr.size > 1 else 0.0
    return float(np.mean(arr)), std


def settle_mean(values: list[float] | np.ndarray, record_end: float) -> float:
    """Mean settling time [s] with each run that never settled counted at ``record_end``.

    A run that has not entered the band for good when its record ends settles at
    ``record_end`` at the earliest, so the result is a lower bound whenever a run never
    settled; it is the plain mean when all did. The thesis's runs all settled: leaving the
    others out would score a controller that settles in half its runs on those alone.
    NaN when there are no runs.
    """
    if not record_end > 0:
        msg = f'record_end: {record_end} s must be positive'
        raise ValueError(msg)
    arr = np.asarray(values, dtype=float)
    if arr.size == 0:
        return math.nan
    return float(np.mean(np.where(np.isfinite(arr), arr, record_end)))


def run_metrics(
    metrics: Mapping[str, Any],
    reference: Any,
    t: np.ndarray,
    position: np.ndarray,
    reference_values: np.ndarray,
    band: float = ENCODER_INCREMENT,
) -> dict[str, float]:
    """Metrics of one run by its scenario's ``metrics`` entry (kinds ``step``, ``sine``).

    ``reference`` is the run's generator (``eha_controller.reference.Step`` or ``Sine``:
    their amplitude, start position, frequency and delay define the metrics). Returns SI
    values: ``settle_s``, ``overshoot_pct`` and ``error`` [m] for a step (``error`` is the
    step's own error when ``metrics['relative']``); ``error`` [m] at the peaks for a sine;
    {} for other kinds.
    """
    kind = metrics['kind']
    if kind == 'step':
        window = float(metrics.get('window', DEFAULT_WINDOW))
        m = step_metrics(t, position, reference.delay, reference.start_position,
                         reference.amplitude, window=window, band=band)
        out = {'settle_s': m.settle_s, 'overshoot_pct': m.overshoot_pct, 'error': m.error}
        if metrics.get('relative', False):
            out['error'] = relative_step_error(t, position, reference.delay,
                                               reference.amplitude, window)
        return out
    if kind == 'sine':
        return {'error': sine_peak_error(t, position, reference_values, reference.frequency,
                                         reference.delay)}
    return {}


def order(proportional: float, switched: float) -> str:
    """Return ``'<'``, ``'>'`` or ``'~'`` (a tie within :data:`ORDERING_TIE`) of PC to SGC.

    Values compare signed: an undershoot ranks below an overshoot.
    """
    if abs(proportional - switched) <= ORDERING_TIE * max(abs(proportional), abs(switched)):
        return '~'
    return '<' if proportional < switched else '>'


def ordering_kept(thesis_order: str, ours_order: str) -> bool:
    """Whether our order of two values agrees with the thesis's (a tie on either side does)."""
    return '~' in (thesis_order, ours_order) or thesis_order == ours_order
