"""One controller tick, shared by the 1 kHz node and the batch simulator.

Every tick takes the newest encoder position, computes the reference and runs the control
law; its demand is in volts (the amplifier encodes its speed word). The encoder watchdog and
the fault latch live here too, so the simulator exercises them as well.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from eha_common.actuator import MAX_PLAUSIBLE_SPEED, SCALE_RESOLUTION

from .reference import STROKE

if TYPE_CHECKING:
    from eha_controller.laws import ControlLaw
    from eha_controller.reference import Reference

_INF = math.inf

DEFAULT_ENCODER_TIMEOUT = 0.008
"""Age of the newest encoder reading beyond which the output is 0 V [s]: eight 1 kHz
samples, so that readings that stop are seen within 10 ms (the tick and the last sample's
age add up to 2 ms)."""
DEFAULT_ENCODER_GAP_LATCH = 0.1
"""Age of the newest encoder reading beyond which a fault latches [s]; shorter gaps resume."""
DEFAULT_STROKE_MARGIN = 0.005
"""How far outside the stroke a reading may be before it is implausible [m]."""


def check_encoder_timeout(timeout: float) -> float:
    """Return ``timeout`` [s] if it is in (0, 1] s, else raise ValueError naming it."""
    if not 0 < timeout <= 1.0:
        msg = f'encoder_timeout: {timeout} s must be in (0, 1] s'
        raise ValueError(msg)
    return timeout


def check_encoder_gap_latch(gap_latch: float, timeout: float) -> float:
    """Return ``gap_latch`` [s] if it is in [``timeout``, 1] s, else raise ValueError naming it."""
    if not timeout <= gap_latch <= 1.0:
        msg = (f'encoder_gap_latch: {gap_latch} s must be in [encoder_timeout, 1] s '
               f'= [{timeout:g}, 1] s')
        raise ValueError(msg)
    return gap_latch


@dataclass(frozen=True)
class ReadingLimits:
    """What an encoder reading may be: in the stroke, and no faster than the actuator moves.

    A reading outside ``stroke`` widened by ``margin``, or one that moved farther since the
    previous reading than ``max_speed`` times the time between their samples plus
    ``tolerance`` (one count of the scale), is implausible.
    """

    stroke: tuple[float, float] = STROKE
    """(lowest, highest) position of the load [m]."""
    margin: float = DEFAULT_STROKE_MARGIN
    """Allowance beyond each end of the stroke [m]."""
    max_speed: float = MAX_PLAUSIBLE_SPEED
    """Fastest plausible load speed [m/s] (eha_common.actuator, the encoder's rule too)."""
    tolerance: float = SCALE_RESOLUTION
    """Quantisation allowed on top of the speed limit [m]."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.margin <= 1.0:
            raise ValueError(f'stroke_margin: {self.margin} m must be in [0, 1] m')
        low, high = self.stroke
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ValueError(f'stroke_min, stroke_max: {low}, {high} m must be finite, '
                             'stroke_min < stroke_max')

    def implausibility(self, position: float, previous: float, dt: float) -> str:
        """Why ``position`` [m], ``dt`` [s] after ``previous`` (NaN: none), is implausible; ''."""
        low, high = self.stroke
        margin = self.margin
        if not low - margin <= position <= high + margin:
            return (f'encoder reading {position:.6f} m is outside the stroke '
                    f'[{low:g}, {high:g}] m (margin {margin * 1e3:g} mm)')
        step = abs(position - previous)
        limit = self.max_speed * max(dt, 0.0) + self.tolerance
        if step > limit:
            return (f'encoder reading jumped {(position - previous) * 1e3:+.4f} mm in '
                    f'{dt * 1e3:.1f} ms (at most {limit * 1e3:.4f} mm at '
                    f'{self.max_speed:.3f} m/s)')
        return ''


class TickState:
    """What one tick computed (mutable, reused every tick: the loop runs at 1 kHz)."""

    __slots__ = (
        'time', 'reference', 'position', 'error', 'gain', 'integral', 'volts', 'clamped',
        'threshold_raised', 'fault', 'fault_reason', 'gap',
    )

    def __init__(self) -> None:
        self.time = 0.0
        self.reference = 0.0
        self.position = math.nan
        self.error = 0.0
        self.gain = 0.0
        self.integral = 0.0
        self.volts = 0.0
        self.clamped = False
        self.threshold_raised = False
        self.fault = False
        self.fault_reason = ''
        self.gap = False  # no fresh reading (older than the timeout, not latched): 0 V

    @property
    def safety_stop(self) -> bool:
        """The 0 V is a safety stop (a latched fault, missing readings): sent at once."""
        return self.fault or self.gap


class ControllerLoop:
    """The controller's tick: reference, law, encoder watchdog, plausibility and fault latch.

    While the newest reading is older than ``encoder_timeout`` the output is 0 V; a fresh
    reading resumes the law, unless the gap grew beyond ``encoder_gap_latch``, which latches
    a fault. A reading that ``limits`` find implausible latches a fault at once.

    Args:
        law: The control law (``eha_controller.laws``).
        reference: The reference generator, or None to follow :meth:`set_reference_value`.
        encoder_timeout: Age of the newest reading beyond which the output is 0 V [s].
        encoder_gap_latch: Age of the newest reading beyond which a fault latches [s].
        limits: The plausibility rule of the readings.

    """

    def __init__(
        self,
        law: ControlLaw,
        reference: Reference | None,
        encoder_timeout: float = DEFAULT_ENCODER_TIMEOUT,
        encoder_gap_latch: float = DEFAULT_ENCODER_GAP_LATCH,
        limits: ReadingLimits | None = None,
    ) -> None:
        self.law = law
        self.reference = reference
        self.encoder_timeout = check_encoder_timeout(encoder_timeout)
        self.encoder_gap_latch = check_encoder_gap_latch(encoder_gap_latch, encoder_timeout)
        self.limits = limits or ReadingLimits()
        self.state = TickState()
        self._position = math.nan
        self._position_time = -math.inf
        self._sample_time = -math.inf
        self._reference_value = math.nan
        self._last_time: float | None = None

    @property
    def reading_time(self) -> float:
        """When the newest reading came [s] (-inf before the first)."""
        return self._position_time

    def on_position(self, t: float, position: float, sample_time: float | None = None) -> None:
        """Take an encoder reading [m] that came at ``t`` [s], sampled at ``sample_time``.

        ``sample_time`` (default ``t``) times the jump check against the previous reading.
        """
        sampled = t if sample_time is None else sample_time
        if not self.state.fault and -_INF < position < _INF:
            previous = self._position
            reason = self.limits.implausibility(
                position, previous if -_INF < previous < _INF else position,
                sampled - self._sample_time)
            if reason:
                self.latch_fault(reason)
        self._position = position
        self._position_time = t
        self._sample_time = sampled

    def on_pressure(self, t: float, pressure_difference: float) -> None:
        """Take a chamber pressure difference ``p1 - p2`` [Pa] measured at ``t`` [s].

        Laws that feed the leakage forward (``on_pressure``) use it; the others ignore it.
        """
        del t  # the law uses the newest reading
        on_pressure = getattr(self.law, 'on_pressure', None)
        if on_pressure is not None:
            on_pressure(pressure_difference)

    def set_reference_value(self, position: float) -> None:
        """Set the reference [m] when it comes from outside (reference topic, replay)."""
        self._reference_value = position

    def reset_fault(self) -> None:
        """Clear a latched fault and restart the law's state (integrator)."""
        self.state.fault = False
        self.state.fault_reason = ''
        self.law.reset()
        self._last_time = None

    def latch_fault(self, reason: str) -> None:
        """Latch a fault: the output stays at 0 V until :meth:`reset_fault`."""
        if not self.state.fault:
            self.state.fault = True
            self.state.fault_reason = reason

    def tick(self, t: float) -> TickState:
        """Run one tick at time ``t`` [s]; the returned state is reused by the next tick."""
        s = self.state
        s.time = t
        last = self._last_time
        dt = 0.0 if last is None else t - last
        self._last_time = t
        reference = self.reference
        ref = reference.value(t) if reference is not None else self._reference_value
        s.reference = ref
        position = self._position
        s.position = position
        s.gap = False
        if not s.fault and not (-_INF < position < _INF and -_INF < ref < _INF
                                and t - self._position_time <= self.encoder_timeout):
            self._check_inputs(t, position, ref)
        if s.fault or s.gap:
            s.error = ref - position if math.isfinite(position) else 0.0
            s.gain = 0.0
            s.integral = 0.0
            s.volts = 0.0
            s.clamped = False
            s.threshold_raised = False
        else:
            error = s.error = ref - position
            law = self.law
            if hasattr(law, 'on_reference'):  # a law that feeds the reference's speed forward
                law.on_reference(ref)
            s.volts, s.gain, s.clamped, s.threshold_raised, s.integral = law.update(error, dt)
        return s

    def _check_inputs(self, t: float, position: float, ref: float) -> None:
        """Latch the fault of a missing, stale or non-finite reading or reference, if any.

        A reading older than the timeout but not than the gap latch sets ``state.gap``.
        """
        age = t - self._position_time
        if not math.isfinite(position):
            if self._position_time == -math.inf:
                self.latch_fault('no encoder reading yet')
            else:
                self.latch_fault(f'encoder reading is not finite ({position})')
        elif age > self.encoder_gap_latch:
            self.latch_fault(f'no encoder reading for {age * 1e3:.1f} ms '
                             f'(encoder_gap_latch {self.encoder_gap_latch * 1e3:g} ms)')
        elif age > self.encoder_timeout:
            self.state.gap = True
        elif not math.isfinite(ref):
            self.latch_fault('no reference received')
