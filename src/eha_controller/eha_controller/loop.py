"""One controller tick, shared by the 1 kHz node and the batch simulator.

Every tick takes the newest encoder position, computes the reference and runs the control
law; its demand is in volts (the amplifier encodes its speed word). The encoder watchdog and
the fault latch live here too, so the simulator exercises them as well.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from eha_controller.laws import ControlLaw
    from eha_controller.reference import Reference

_INF = math.inf

DEFAULT_ENCODER_TIMEOUT = 0.005
"""Longest accepted age of the newest encoder reading [s]."""


def check_encoder_timeout(timeout: float) -> float:
    """Return ``timeout`` [s] if it is in (0, 1] s, else raise ValueError naming it."""
    if not 0 < timeout <= 1.0:
        msg = f'encoder_timeout: {timeout} s must be in (0, 1] s'
        raise ValueError(msg)
    return timeout


class TickState:
    """What one tick computed (mutable, reused every tick: the loop runs at 1 kHz)."""

    __slots__ = (
        'time', 'reference', 'position', 'error', 'gain', 'integral', 'volts', 'clamped',
        'threshold_raised', 'fault', 'fault_reason',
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


class ControllerLoop:
    """The controller's tick: reference, law, encoder watchdog and fault latch.

    Args:
        law: The control law (``eha_controller.laws``).
        reference: The reference generator, or None to follow :meth:`set_reference_value`.
        encoder_timeout: Longest accepted age of the newest reading [s].

    """

    def __init__(
        self,
        law: ControlLaw,
        reference: Reference | None,
        encoder_timeout: float = DEFAULT_ENCODER_TIMEOUT,
    ) -> None:
        self.law = law
        self.reference = reference
        self.encoder_timeout = check_encoder_timeout(encoder_timeout)
        self.state = TickState()
        self._position = math.nan
        self._position_time = -math.inf
        self._reference_value = math.nan
        self._last_time: float | None = None

    def on_position(self, t: float, position: float) -> None:
        """Take an encoder reading [m] made at time ``t`` [s]."""
        self._position = position
        self._position_time = t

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
        if not s.fault and not (-_INF < position < _INF and -_INF < ref < _INF
                                and t - self._position_time <= self.encoder_timeout):
            self._check_inputs(t, position, ref)
        if s.fault:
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
        """Latch the fault of a missing, stale or non-finite reading or reference, if any."""
        if not math.isfinite(position):
            if self._position_time == -math.inf:
                self.latch_fault('no encoder reading yet')
            else:
                self.latch_fault(f'encoder reading is not finite ({position})')
        elif t - self._position_time > self.encoder_timeout:
            age = (t - self._position_time) * 1e3
            self.latch_fault(f'no encoder reading for {age:.1f} ms '
                             f'(timeout {self.encoder_timeout * 1e3:g} ms)')
        elif not math.isfinite(ref):
            self.latch_fault('no reference received')
