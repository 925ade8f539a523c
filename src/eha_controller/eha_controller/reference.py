"""Position reference generators (thesis chapter 6 test inputs).

``Hold`` keeps one position, ``Step`` jumps by ``amplitude`` after ``delay`` (the thesis
delays its steps by 1 s), ``Sine`` oscillates about ``bias`` (0.2 Hz, 1 cm and 100 um in
the thesis). Each checks on construction that every value it can produce lies within the
actuator stroke, 0 to 0.12 m unless given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

STROKE = (0.0, 0.12)
"""Default stroke of the EHA [m] (12 cm, thesis section 7.1)."""


def _finite(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(
        value
    ):
        raise ValueError(f'{name} must be a finite number, got {value!r}')
    return float(value)


def _check_stroke(stroke: tuple[float, float]) -> tuple[float, float]:
    low, high = (_finite('stroke', v) for v in stroke)
    if not low < high:
        raise ValueError(f'stroke must be (min, max) with min < max, got {stroke}')
    return low, high


def _check_within(what: str, value: float, stroke: tuple[float, float]) -> None:
    if not stroke[0] <= value <= stroke[1]:
        raise ValueError(
            f'{what} = {value:g} m is outside the stroke [{stroke[0]:g}, {stroke[1]:g}] m'
        )


@dataclass(frozen=True)
class Hold:
    """Constant reference ``position`` [m]."""

    position: float
    stroke: tuple[float, float] = STROKE

    def __post_init__(self) -> None:
        object.__setattr__(self, 'stroke', _check_stroke(self.stroke))
        object.__setattr__(self, 'position', _finite('position', self.position))
        _check_within('position', self.position, self.stroke)

    def value(self, t: float) -> float:
        """Return the reference [m] at time ``t`` [s]."""
        return self.position


@dataclass(frozen=True)
class Step:
    """``start_position`` until ``delay`` [s], then ``start_position + amplitude`` [m]."""

    amplitude: float
    start_position: float
    delay: float = 1.0
    stroke: tuple[float, float] = STROKE

    def __post_init__(self) -> None:
        object.__setattr__(self, 'stroke', _check_stroke(self.stroke))
        for name in ('amplitude', 'start_position', 'delay'):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        if self.delay < 0.0:
            raise ValueError(f'delay must be >= 0 s, got {self.delay:g}')
        _check_within('start_position', self.start_position, self.stroke)
        _check_within('start_position + amplitude', self.start_position + self.amplitude,
                      self.stroke)

    def value(self, t: float) -> float:
        """Return the reference [m] at time ``t`` [s]."""
        return self.start_position + (self.amplitude if t >= self.delay else 0.0)


@dataclass(frozen=True)
class Sine:
    """``bias`` until ``delay``, then ``bias + amplitude * sin(2 pi f (t - delay))`` [m]."""

    amplitude: float
    frequency: float
    bias: float
    delay: float = 0.0
    stroke: tuple[float, float] = STROKE

    def __post_init__(self) -> None:
        object.__setattr__(self, 'stroke', _check_stroke(self.stroke))
        for name in ('amplitude', 'frequency', 'bias', 'delay'):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        if self.frequency <= 0.0:
            raise ValueError(f'frequency must be > 0 Hz, got {self.frequency:g}')
        if self.delay < 0.0:
            raise ValueError(f'delay must be >= 0 s, got {self.delay:g}')
        _check_within('bias - |amplitude|', self.bias - abs(self.amplitude), self.stroke)
        _check_within('bias + |amplitude|', self.bias + abs(self.amplitude), self.stroke)

    def value(self, t: float) -> float:
        """Return the reference [m] at time ``t`` [s]."""
        if t < self.delay:
            return self.bias
        return self.bias + self.amplitude * math.sin(2.0 * math.pi * self.frequency
                                                     * (t - self.delay))


Reference = Hold | Step | Sine

REFERENCE_KINDS: dict[str, type[Hold] | type[Step] | type[Sine]] = {
    'hold': Hold,
    'step': Step,
    'sine': Sine,
}
"""Reference generator classes by name."""


def make_reference(kind: str, **params: Any) -> Reference:
    """Build the reference generator ``kind`` ('hold', 'step', 'sine') from keywords."""
    if kind not in REFERENCE_KINDS:
        raise ValueError(f'unknown reference {kind!r}, expected one of {list(REFERENCE_KINDS)}')
    try:
        return REFERENCE_KINDS[kind](**params)
    except TypeError as error:
        raise ValueError(f'reference {kind!r}: {error}') from None
