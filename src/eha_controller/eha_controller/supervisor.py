"""The controller's run around its tick loop: start-up, reference, parameter plans, reset.

:class:`Supervisor` starts the reference at the first finite encoder reading, takes
reference-topic values, checks a parameter change into a :class:`Plan` applied at the next
tick, and decides whether a latched fault may be reset. It is plain Python, not thread-safe:
the node calls it under one lock.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .laws import parameter_specs
from .loop import (
    ControllerLoop,
    ReadingLimits,
    TickState,
    check_encoder_gap_latch,
    check_encoder_timeout,
)
from .reference import Hold
from .settings import (
    REFERENCE_PARAMETERS,
    STROKE_PARAMETERS,
    ReferenceSpec,
    make_law_from_parameters,
)

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from .laws import ControlLaw
    from .reference import Reference


def _law_keys(law_name: str) -> set[str]:
    """Parameters of law ``law_name``; none for an unknown name."""
    try:
        return {spec.name for spec in parameter_specs(law_name)}
    except ValueError:
        return set()


@dataclass(frozen=True)
class Plan:
    """A checked parameter set, applied by the next tick."""

    law_name: str
    law: ControlLaw | None
    """The new law, or None to keep the running one."""
    encoder_timeout: float
    encoder_gap_latch: float
    limits: ReadingLimits
    reference: ReferenceSpec
    restart_reference: bool
    """Start the reference again (NaN positions at the newest reading, t = 0 now)."""
    generator: Reference | None
    """The running generator checked against a new stroke (no restart), or None."""


class Supervisor:
    """The controller's state between ticks (see the module docstring).

    Args:
        values: The start-up parameters by name (``controller``, the law's, ``reference*``,
            ``stroke_*``, ``max_plausible_speed``, ``encoder_*``).
        on_refusal: Called with the reason of each refused reference.

    Raises:
        ValueError: The parameters are invalid; the text names the parameter.

    Attributes:
        loop: The tick loop (law, watchdog, fault latch).
        law_name: Name of the running law.
        reference: The reference the parameters ask for.
        started: A finite encoder reading has come.
        position: The newest encoder reading [m].
        position_time: When it came [s].
        reference_refusals: References refused: topic values and references that could
            not start.
        last_refusal: The reason of the last refusal.

    """

    def __init__(self, values: Mapping[str, Any],
                 on_refusal: Callable[[str], None] = lambda reason: None) -> None:
        self._on_refusal = on_refusal
        self.started = False
        self.position = math.nan
        self.position_time = -math.inf
        self.reference_refusals = 0
        self.last_refusal = ''
        self._generator: Reference | None = None
        self._origin = 0.0
        self._topic_value = math.nan
        self._reference_error = ''
        self._pending: Plan | None = None
        self._pending_names: set[str] = set()
        plan = self._plan(values, set(values))
        self.loop = ControllerLoop(plan.law, None, plan.encoder_timeout,
                                   plan.encoder_gap_latch, plan.limits)
        self.law_name = plan.law_name
        self.reference = plan.reference

    # --- parameters ----------------------------------------------------------------------

    def stage(self, values: Mapping[str, Any], changed: set[str]) -> None:
        """Check ``values`` (``changed`` differ from the running set) for the next tick.

        Changes staged before and not yet applied count as changed too. Raises ValueError
        naming the parameter; the staged plan is then kept.
        """
        names = self._pending_names | changed
        self._pending = self._plan(values, names)
        self._pending_names = names

    def _plan(self, values: Mapping[str, Any], changed: set[str]) -> Plan:
        law_name = values['controller']
        law = None
        if changed & {'controller', *_law_keys(law_name)}:
            law = make_law_from_parameters(values)
        timeout = check_encoder_timeout(values['encoder_timeout'])
        gap_latch = check_encoder_gap_latch(values['encoder_gap_latch'], timeout)
        spec = ReferenceSpec.from_parameters(values)
        limits = ReadingLimits(spec.stroke, values['stroke_margin'],
                               values['max_plausible_speed'])
        restart = bool(changed & REFERENCE_PARAMETERS)
        generator = None
        if not self.started:
            spec.check()
        elif restart:
            spec.start(self.position)
        elif self._reference_error:
            # A reference that failed to start restarts with any change that lets it start
            # (e.g. of the stroke); other changes do not depend on it.
            try:
                spec.start(self.position)
                restart = True
            except ValueError:
                pass
        elif changed & STROKE_PARAMETERS:
            try:
                if self._generator is not None:
                    generator = dataclasses.replace(self._generator, stroke=spec.stroke)
                else:
                    Hold(self._topic_value, spec.stroke)
            except ValueError as exc:
                raise ValueError(f'reference {spec.mode!r}: {exc}') from None
        return Plan(law_name, law, timeout, gap_latch, limits, spec, restart, generator)

    def _apply(self, plan: Plan, t: float) -> None:
        if plan.law is not None:
            self.loop.law = plan.law
            self.law_name = plan.law_name
        self.loop.encoder_timeout = plan.encoder_timeout
        self.loop.encoder_gap_latch = plan.encoder_gap_latch
        self.loop.limits = plan.limits
        self.reference = plan.reference
        if plan.restart_reference:
            self._topic_value = math.nan
            if self.started:
                self._start_reference(t)
        elif plan.generator is not None:
            self._generator = plan.generator

    # --- inputs --------------------------------------------------------------------------

    def on_reading(self, t: float, position: float, sample_time: float | None = None) -> bool:
        """Take an encoder reading that came at ``t`` [s]; return whether it started the run.

        ``sample_time`` [s, same clock] is when it was sampled (default ``t``). The first
        finite reading starts the reference there; a non-finite one before it latches a
        fault.
        """
        self.position, self.position_time = position, t
        self.loop.on_position(t, position, sample_time)
        if self.started:
            return False
        if math.isfinite(position):
            self.started = True
            self._start_reference(t)
            return True
        self.loop.latch_fault(f'encoder reading is not finite ({position})')
        return False

    def on_reference_value(self, position: float, source: str) -> bool:
        """Take a reference position [m] from ``source``; False when not in ``topic`` mode.

        A position outside the stroke or not finite is refused; the previous one is kept.
        """
        if self.reference.mode != 'topic':
            return False
        try:
            Hold(position, self.reference.stroke)
        except ValueError as exc:
            kept = f'{self._topic_value:.9f} m' if math.isfinite(self._topic_value) else 'none'
            self._refuse(f'{source}: {exc}; keeping {kept}')
            return True
        self._topic_value = position
        self._reference_error = ''
        self.loop.set_reference_value(position)
        return True

    def _start_reference(self, t: float) -> None:
        """Start the reference at time ``t`` from the newest position."""
        self._origin = t
        value = self._topic_value if math.isfinite(self._topic_value) else self.position
        try:
            self._generator = self.reference.start(value)
        except ValueError as exc:
            self._generator = None
            self._reference_error = str(exc)
            self.loop.set_reference_value(math.nan)
            self.loop.latch_fault(self._reference_error)
            self._refuse(self._reference_error)
            return
        self._reference_error = ''
        if self._generator is None:
            self._topic_value = value
            self.loop.set_reference_value(value)

    def _refuse(self, reason: str) -> None:
        self.reference_refusals += 1
        self.last_refusal = reason
        self._on_refusal(reason)

    # --- ticks and faults ----------------------------------------------------------------

    def tick(self, t: float) -> TickState | None:
        """Apply a staged plan and run the loop at ``t`` [s]; None before the first reading."""
        plan = self._pending
        if plan is not None:
            self._pending, self._pending_names = None, set()
            self._apply(plan, t)
        if not self.started:
            return None
        if self._generator is not None:
            self.loop.set_reference_value(self._generator.value(t - self._origin))
        return self.loop.tick(t)

    def reset_fault(self, t: float) -> tuple[bool, str]:
        """Clear a latched fault at ``t`` [s] if the encoder and reference allow.

        Refused while the newest reading is missing, not finite or older than the encoder
        timeout, or while no valid reference exists. Returns (success, text).
        """
        state = self.loop.state
        if not state.fault:
            return True, 'no fault latched'
        age = t - self.position_time
        timeout = self.loop.encoder_timeout
        if not self.started:
            refusal = 'no finite encoder reading yet'
        elif not math.isfinite(self.position):
            refusal = f'the newest encoder reading is not finite ({self.position})'
        elif age > timeout:
            refusal = (f'the newest encoder reading is {age * 1e3:.1f} ms old '
                       f'(timeout {timeout * 1e3:g} ms)')
        elif self._reference_error:
            refusal = f'no valid reference: {self._reference_error}'
        else:
            reason = state.fault_reason
            self.loop.reset_fault()
            return True, f'fault cleared (was: {reason})'
        return False, f'fault kept ({state.fault_reason}): {refusal}'
