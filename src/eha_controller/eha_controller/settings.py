"""The controller node's parameters as ROS-free specifications and checked settings.

:func:`parameter_specs` lists every parameter with its default, range and description;
:class:`ReferenceSpec` and :class:`Schedule` check what the parameters ask for, and
:func:`law_defaults_to_follow` is the rule by which law parameters follow ``controller``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from eha_common.actuator import MAX_PLAUSIBLE_SPEED
from eha_common.realtime import LoopSettings

from . import laws
from .loop import DEFAULT_ENCODER_GAP_LATCH, DEFAULT_ENCODER_TIMEOUT, DEFAULT_STROKE_MARGIN
from .reference import REFERENCE_KINDS, STROKE, Hold, make_reference

if TYPE_CHECKING:
    from collections.abc import Mapping

    from .reference import Reference

DEFAULT_CONTROLLER = 'fuzzy'
"""Law of the generic ``controller`` executable."""
SCHEDULERS = ('realtime', 'timer')
"""Values of parameter ``scheduler``."""
DEFAULT_PHASE = 3e-4
"""Tick deadline after the encoder's sample in the grid of CLOCK_MONOTONIC [s]."""
DEFAULT_SAMPLE_WAIT = 5e-4
"""Longest wait [s] of a tick past its deadline for a reading newer than the last tick's."""
DEFAULT_PRIORITY = 80
"""SCHED_FIFO priority of the tick thread (the encoder's sampler runs at the same)."""

REFERENCE_MODES = (*REFERENCE_KINDS, 'topic')
"""Values of parameter ``reference``."""
REFERENCE_FIELDS: dict[str, tuple[str, ...]] = {
    'hold': ('position',),
    'step': ('amplitude', 'start_position', 'delay'),
    'sine': ('amplitude', 'frequency', 'bias', 'delay'),
}
"""Keywords of each generator, given by parameters ``reference_<keyword>``."""
POSITION_FIELDS = ('position', 'start_position', 'bias')
"""Generator keywords for which NaN means 'where the load is when the reference starts'."""
REFERENCE_PARAMETERS = frozenset(
    {'reference'} | {f'reference_{k}' for keys in REFERENCE_FIELDS.values() for k in keys})
"""Parameters whose change restarts the reference."""
STROKE_PARAMETERS = frozenset({'stroke_min', 'stroke_max'})
"""Parameters whose change re-checks the running reference."""



@dataclass(frozen=True)
class ParameterSpec:
    """One node parameter: name, default, description and optional range."""

    name: str
    default: bool | int | float | str
    description: str
    range: tuple[float, float] | None = None
    """Closed range of a number (integers for an int default), or None."""
    read_only: bool = False


def law_parameter_specs(controller: str) -> dict[str, laws.ParameterSpec]:
    """Return every law's parameters by name, with ``controller``'s defaults where it has them.

    A parameter of other laws takes the default of the first law in LAW_NAMES with it.
    """
    specs: dict[str, laws.ParameterSpec] = {}
    for name in laws.LAW_NAMES:
        for spec in laws.parameter_specs(name):
            specs.setdefault(spec.name, spec)
    if controller in laws.LAW_NAMES:
        specs.update({spec.name: spec for spec in laws.parameter_specs(controller)})
    return specs


def parameter_specs(controller: str = DEFAULT_CONTROLLER) -> tuple[ParameterSpec, ...]:
    """Return the node's parameters, the law parameters at ``controller``'s defaults."""
    specs = [ParameterSpec('controller', controller,
                           f'control law: one of {", ".join(laws.LAW_NAMES)}')]
    for spec in law_parameter_specs(controller).values():
        users = [n for n in laws.LAW_NAMES
                 if spec.name in {s.name for s in laws.parameter_specs(n)}]
        text = f'{spec.description} [{spec.unit}]' if spec.unit else spec.description
        value_range = None if spec.minimum is None else (spec.minimum, spec.maximum)
        specs.append(ParameterSpec(spec.name, spec.default,
                                   f'{text}; used by {", ".join(users)}', value_range))
    nan_means = 'NaN: where the load is when the reference starts'
    specs += [
        ParameterSpec('reference', 'hold', f'reference: one of {", ".join(REFERENCE_MODES)} '
                      '(topic: the reference topic)'),
        ParameterSpec('reference_position', math.nan, f'hold position [m]; {nan_means}'),
        ParameterSpec('reference_amplitude', 0.0, 'step or sine amplitude [m]'),
        ParameterSpec('reference_start_position', math.nan,
                      f'position before the step [m]; {nan_means}'),
        ParameterSpec('reference_delay', 1.0, 'time from the start of the reference to the '
                      'step or the start of the sine [s]', (0.0, 3600.0)),
        ParameterSpec('reference_frequency', 0.2, 'sine frequency [Hz]', (0.0, 500.0)),
        ParameterSpec('reference_bias', math.nan, f'sine centre [m]; {nan_means}'),
        ParameterSpec('stroke_min', STROKE[0], 'lowest reference allowed [m]'),
        ParameterSpec('stroke_max', STROKE[1], 'highest reference allowed [m]'),
        ParameterSpec('stroke_margin', DEFAULT_STROKE_MARGIN,
                      'an encoder reading farther than this outside [stroke_min, stroke_max] '
                      'latches a fault [m]', (0.0, 1.0)),
        ParameterSpec('max_plausible_speed', MAX_PLAUSIBLE_SPEED,
                      'an encoder reading that moved faster than this since the previous one '
                      '(plus one count) latches a fault [m/s]; default 2 x the rod speed at '
                      "4000 rpm (the encoder's rule too)", (1e-3, 100.0)),
        ParameterSpec('encoder_timeout', DEFAULT_ENCODER_TIMEOUT,
                      'age of the newest encoder reading beyond which the output is 0 V until '
                      'a fresh reading comes [s]', (0.0, 1.0)),
        ParameterSpec('encoder_gap_latch', DEFAULT_ENCODER_GAP_LATCH,
                      'age of the newest encoder reading beyond which a fault latches (0 V '
                      'until ~/reset_fault); from encoder_timeout to 1 s [s]', (0.0, 1.0)),
        ParameterSpec('rate', 1000.0, 'tick rate [Hz]', (1.0, 10000.0), read_only=True),
        ParameterSpec('scheduler', 'realtime',
                      'what calls the tick: realtime (a thread at absolute deadlines, see '
                      'phase and realtime_priority) or timer (an rclpy timer of the executor)',
                      read_only=True),
        ParameterSpec('executor', 'events',
                      "executor of the subscriptions, services and timers: events (rclpy's "
                      'EventsExecutor) or single_threaded', read_only=True),
        ParameterSpec('phase', DEFAULT_PHASE,
                      'scheduler realtime: tick deadlines this long after the multiples of '
                      '1/rate of CLOCK_MONOTONIC, where the encoder samples [s]', (0.0, 1.0),
                      read_only=True),
        ParameterSpec('realtime_priority', DEFAULT_PRIORITY,
                      'scheduler realtime: SCHED_FIFO priority of the tick thread (main gives '
                      'the other threads one less); 0: SCHED_OTHER', (0, 99), read_only=True),
        ParameterSpec('sample_wait', DEFAULT_SAMPLE_WAIT,
                      'scheduler realtime: longest wait of a tick past its deadline for a '
                      "reading newer than the previous tick's [s]; phase + sample_wait < "
                      '1/rate', (0.0, 1.0), read_only=True),
        ParameterSpec('gc_freeze', True, 'freeze the objects of the start-up out of the '
                      'garbage collector (gc.freeze)', read_only=True),
    ]
    return tuple(specs)


def same_value(a: Any, b: Any) -> bool:
    """Return whether two parameter values are equal, NaN equal to NaN."""
    return a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)


def law_defaults_to_follow(old: str, new: str, values: Mapping[str, Any],
                           given: set[str]) -> dict[str, Any]:
    """Return the parameters that take law ``new``'s default when ``controller`` leaves ``old``.

    Those of ``new`` that still hold ``old``'s (different) default in ``values`` and are not
    among the ``given`` ones; nothing when either name is not a law.
    """
    if old not in laws.LAW_NAMES or new not in laws.LAW_NAMES or old == new:
        return {}
    old_defaults = {s.name: s.default for s in laws.parameter_specs(old)}
    return {spec.name: spec.default for spec in laws.parameter_specs(new)
            if spec.name not in given and spec.name in old_defaults
            and old_defaults[spec.name] != spec.default
            and same_value(values[spec.name], old_defaults[spec.name])}


def make_law_from_parameters(values: Mapping[str, Any]) -> laws.ControlLaw:
    """Build the law ``values['controller']`` from its parameters in ``values``.

    Raises ValueError naming the parameter (``fis_file`` for a file that cannot be read).
    """
    name = values['controller']
    try:
        specs = laws.parameter_specs(name)
    except ValueError as exc:
        raise ValueError(f'controller: {exc}') from None
    keys = tuple(spec.name for spec in specs)
    try:
        return laws.make_law(name, **{key: values[key] for key in keys})
    except (ValueError, OSError) as exc:
        text = str(exc)
        if text.startswith(keys):
            raise ValueError(text) from None
        # Every parameter check names its parameter; what does not is the law's file.
        raise ValueError(f'fis_file: {text}') from None


@dataclass(frozen=True)
class ReferenceSpec:
    """A reference as the parameters give it, before its NaN positions are resolved."""

    mode: str
    """One of REFERENCE_MODES."""
    values: Mapping[str, float]
    """Keywords of the generator (none for ``topic``); NaN positions are unresolved."""
    stroke: tuple[float, float]
    """(stroke_min, stroke_max) [m]."""

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> ReferenceSpec:
        """Read ``reference``, its ``reference_*`` keywords and the stroke."""
        mode = values['reference']
        if mode not in REFERENCE_MODES:
            raise ValueError(
                f'reference: unknown reference {mode!r}, expected one of {list(REFERENCE_MODES)}'
            )
        keys = REFERENCE_FIELDS.get(mode, ())
        return cls(mode, {k: values[f'reference_{k}'] for k in keys},
                   (values['stroke_min'], values['stroke_max']))

    def _unset(self) -> list[str]:
        return [k for k in POSITION_FIELDS if k in self.values and math.isnan(self.values[k])]

    def start(self, position: float) -> Reference | None:
        """Build the generator with NaN positions at ``position``; None for ``topic``.

        In ``topic`` mode ``position`` is the reference until the first message and is
        checked against the stroke. Raises ValueError (prefixed ``reference '<mode>':``).
        """
        try:
            if self.mode == 'topic':
                Hold(position, self.stroke)
                return None
            values = {**self.values, **dict.fromkeys(self._unset(), position)}
            return make_reference(self.mode, stroke=self.stroke, **values)
        except ValueError as exc:
            raise ValueError(f'reference {self.mode!r}: {exc}') from None

    def check(self) -> None:
        """Check the reference before the start position is known.

        A NaN position is replaced by the position in the stroke that fits best, so this
        fails only when no start position in the stroke gives a valid reference.
        """
        low, high = self.stroke
        amplitude = self.values.get('amplitude', 0.0)
        guess = {'position': low, 'start_position': low if amplitude >= 0 else high,
                 'bias': low + abs(amplitude)}
        unset = self._unset()
        try:
            if self.mode == 'topic':
                Hold(low, self.stroke)
                return
            values = {**self.values, **{k: guess[k] for k in unset}}
            make_reference(self.mode, stroke=self.stroke, **values)
        except ValueError as exc:
            note = ''
            if unset:
                names = ', '.join(f'reference_{k}' for k in unset)
                note = f' (with {names} NaN, no start position in the stroke fits)'
            raise ValueError(f'reference {self.mode!r}: {exc}{note}') from None


@dataclass(frozen=True)
class Schedule:
    """How the ticks are called: the checked ``scheduler``, ``rate`` and tick-thread timing."""

    scheduler: str
    rate: float
    """Ticks per second [Hz]."""
    loop: LoopSettings
    """Period, phase and SCHED_FIFO priority of the tick thread."""
    sample_wait: float
    """Longest wait of a tick past its deadline for a new reading [s]."""

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> Schedule:
        """Read and check the scheduling parameters; ValueError names the bad one."""
        scheduler, rate = values['scheduler'], values['rate']
        if scheduler not in SCHEDULERS:
            raise ValueError(f'scheduler: must be one of {list(SCHEDULERS)}, got {scheduler!r}')
        loop = LoopSettings(1.0 / rate, values['phase'], values['realtime_priority'])
        wait = values['sample_wait']
        if loop.phase + wait >= loop.period:
            raise ValueError(
                f'sample_wait: phase + sample_wait = {loop.phase + wait:g} s must be shorter '
                f'than a period (1/rate = {loop.period:g} s)')
        return cls(scheduler, rate, loop, wait)
