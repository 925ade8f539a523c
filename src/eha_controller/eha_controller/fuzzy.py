"""Sugeno and Mamdani fuzzy inference with MATLAB Fuzzy Logic Toolbox semantics.

A :class:`SugenoSystem` or :class:`MamdaniSystem` holds input variables with membership
functions (every MATLAB built-in type), output variables and rules. Inference follows
MATLAB's ``evalfis`` (thesis sections 5.5 and 5.6; docs/fuzzy-engine.md):

1. fuzzification: every membership function is evaluated at its crisp input; inputs are not
   clamped to their range;
2. premise: each rule's premise is the AND (``min``/``prod``) or OR (``max``/``probor``) of
   its terms, a negated term contributing ``1 - mu``; times the rule weight it is the rule's
   firing strength;
3. Sugeno: ``wtaver`` is the firing-strength weighted average of the rule outputs
   (Eq. 5.7), ``wtsum`` their weighted sum; Mamdani: implication (``min`` clips, ``prod``
   scales each rule's output set), aggregation (``max``, ``sum``, ``probor``) and
   defuzzification (``centroid``, ``bisector``, ``mom``, ``lom``, ``som``) on the output grid
   ``linspace(lo, hi, 101)``, MATLAB's default ``NumSamplePoints``.

When no rule acting on an output fires, that output is the mean of its range, as in
MATLAB's ``evalfis`` ("No rules fired for Output k. Defuzzified output value set to its mean
range value").

Scalar evaluation is precompiled into plain-Python closures (Mamdani output sets are sampled
once, so a call costs a few small numpy operations); :meth:`FuzzySystem.evaluate_array`
evaluates on grids.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

MF_PARAMETER_COUNTS: dict[str, int] = {
    'gaussmf': 2,
    'gauss2mf': 4,
    'trimf': 3,
    'trapmf': 4,
    'gbellmf': 3,
    'sigmf': 2,
    'dsigmf': 4,
    'psigmf': 4,
    'smf': 2,
    'zmf': 2,
    'pimf': 4,
}
"""Membership function types (MATLAB's built-in list) and their parameter vector lengths."""

FUZZYLITE_MF_PARAMETER_COUNTS: dict[str, int] = {
    'rampmf': 2,
    'cosinemf': 2,
    'spikemf': 2,
    'concavemf': 2,
    'binarymf': 2,
    'rectmf': 2,
    'discretemf': -1,
}
"""Types that fuzzylite's FIS exporter writes beyond MATLAB's (``-1``: an even count >= 2)."""

ALL_MF_KINDS = tuple(MF_PARAMETER_COUNTS) + tuple(FUZZYLITE_MF_PARAMETER_COUNTS)

OUTPUT_KINDS = ('constant', 'linear', 'function')
AND_METHODS = ('min', 'prod')
OR_METHODS = ('max', 'probor')
"""MATLAB's built-in AND/OR methods; :data:`T_NORMS`/:data:`S_NORMS` are all accepted."""
DEFUZZ_METHODS = ('wtaver', 'wtsum')
IMP_METHODS = ('min', 'prod')
AGG_METHODS = ('max', 'sum', 'probor')
"""MATLAB's built-in implication/aggregation; any t-norm / s-norm is accepted."""
MAMDANI_DEFUZZ_METHODS = ('centroid', 'bisector', 'mom', 'lom', 'som')
MAXIMUM_TIE = 1e-12
"""Membership grades this close to the maximum count as the maximum (``mom``, ``som``, ``lom``)."""
CONNECTIONS = ('and', 'or')
NUM_SAMPLE_POINTS = 101
"""Points of the Mamdani output grid ``linspace(lo, hi, 101)`` (MATLAB's default)."""

_EXP_LIMIT = 709.0
"""Largest argument of ``math.exp`` that does not overflow (about 709.78)."""


def _prod(a: float, b: float) -> float:
    return a * b


def _bounded_difference(a: float, b: float) -> float:
    return max(0.0, a + b - 1.0)


def _drastic_product(a: float, b: float) -> float:
    return min(a, b) if max(a, b) == 1.0 else 0.0


def _einstein_product(a: float, b: float) -> float:
    return (a * b) / (2.0 - (a + b - a * b))


def _hamacher_product(a: float, b: float) -> float:
    return 0.0 if a + b == 0.0 else (a * b) / (a + b - a * b)


def _nilpotent_minimum(a: float, b: float) -> float:
    return min(a, b) if a + b > 1.0 else 0.0


def _probor(a: float, b: float) -> float:
    return a + b - a * b


def _bounded_sum(a: float, b: float) -> float:
    return min(1.0, a + b)


def _drastic_sum(a: float, b: float) -> float:
    return max(a, b) if min(a, b) == 0.0 else 1.0


def _einstein_sum(a: float, b: float) -> float:
    return (a + b) / (1.0 + a * b)


def _hamacher_sum(a: float, b: float) -> float:
    return 1.0 if a * b == 1.0 else (a + b - 2.0 * a * b) / (1.0 - a * b)


def _nilpotent_maximum(a: float, b: float) -> float:
    return max(a, b) if a + b < 1.0 else 1.0


def _normalized_sum(a: float, b: float) -> float:
    return (a + b) / max(1.0, a + b)


def _sum(a: float, b: float) -> float:
    return a + b


T_NORMS: dict[str, Callable[[float, float], float]] = {
    'min': min,
    'prod': _prod,
    'algebraic_product': _prod,
    'bounded_difference': _bounded_difference,
    'drastic_product': _drastic_product,
    'einstein_product': _einstein_product,
    'hamacher_product': _hamacher_product,
    'nilpotent_minimum': _nilpotent_minimum,
}
"""Fuzzy AND / implication methods: MATLAB's, Octave's and fuzzylite's t-norms (fuzzylite's
formulas, ``src/norm/t/*.cpp``)."""

S_NORMS: dict[str, Callable[[float, float], float]] = {
    'max': max,
    'probor': _probor,
    'algebraic_sum': _probor,
    'bounded_sum': _bounded_sum,
    'drastic_sum': _drastic_sum,
    'einstein_sum': _einstein_sum,
    'hamacher_sum': _hamacher_sum,
    'nilpotent_maximum': _nilpotent_maximum,
    'normalized_sum': _normalized_sum,
    'sum': _sum,
}
"""Fuzzy OR / aggregation methods: MATLAB's, Octave's and fuzzylite's s-norms (``sum`` is
fuzzylite's UnboundedSum)."""


def _array_norm(method: str) -> Callable[[Any, Any], Any]:
    """Elementwise numpy form of a t-norm or s-norm (same formulas as the scalar ones)."""
    where, mini, maxi = np.where, np.minimum, np.maximum
    table: dict[str, Callable[[Any, Any], Any]] = {
        'min': mini,
        'max': maxi,
        'prod': np.multiply,
        'algebraic_product': np.multiply,
        'probor': lambda a, b: a + b - a * b,
        'algebraic_sum': lambda a, b: a + b - a * b,
        'bounded_difference': lambda a, b: maxi(0.0, a + b - 1.0),
        'drastic_product': lambda a, b: where(maxi(a, b) == 1.0, mini(a, b), 0.0),
        'einstein_product': lambda a, b: (a * b) / (2.0 - (a + b - a * b)),
        'hamacher_product': lambda a, b: where(
            a + b == 0.0, 0.0, (a * b) / where(a + b == 0.0, 1.0, a + b - a * b)),
        'nilpotent_minimum': lambda a, b: where(a + b > 1.0, mini(a, b), 0.0),
        'bounded_sum': lambda a, b: mini(1.0, a + b),
        'drastic_sum': lambda a, b: where(mini(a, b) == 0.0, maxi(a, b), 1.0),
        'einstein_sum': lambda a, b: (a + b) / (1.0 + a * b),
        'hamacher_sum': lambda a, b: where(
            a * b == 1.0, 1.0, (a + b - 2.0 * a * b) / where(a * b == 1.0, 1.0, 1.0 - a * b)),
        'nilpotent_maximum': lambda a, b: where(a + b < 1.0, maxi(a, b), 1.0),
        'normalized_sum': lambda a, b: (a + b) / maxi(1.0, a + b),
        'sum': np.add,
    }
    return table[method]


def _check_finite(owner: str, params: tuple[float, ...]) -> None:
    if not all(math.isfinite(p) for p in params):
        raise ValueError(f'{owner}: parameters must be finite, got {list(params)}')


def _sigmoid(a: float, c: float) -> Callable[[float], float]:
    exp = math.exp

    def sigmf(x: float) -> float:
        t = -a * (x - c)
        return 0.0 if t > _EXP_LIMIT else 1.0 / (1.0 + exp(t))

    return sigmf


def _s_curve(a: float, b: float) -> Callable[[float], float]:
    """MATLAB ``smf``: a step at the midpoint when ``a >= b``."""
    m = 0.5 * (a + b)
    if a >= b:
        return lambda x: 1.0 if x >= m else 0.0
    span = b - a

    def smf(x: float) -> float:
        if x <= a:
            return 0.0
        if x <= m:
            t = (x - a) / span
            return 2.0 * t * t
        if x <= b:
            t = (x - b) / span
            return 1.0 - 2.0 * t * t
        return 1.0

    return smf


def _z_curve(a: float, b: float) -> Callable[[float], float]:
    """MATLAB ``zmf``: a step down at the midpoint when ``a >= b``."""
    m = 0.5 * (a + b)
    if a >= b:
        return lambda x: 1.0 if x <= m else 0.0
    span = b - a

    def zmf(x: float) -> float:
        if x <= a:
            return 1.0
        if x <= m:
            t = (x - a) / span
            return 1.0 - 2.0 * t * t
        if x <= b:
            t = (x - b) / span
            return 2.0 * t * t
        return 0.0

    return zmf


@dataclass(frozen=True)
class MembershipFunction:
    """Membership function with MATLAB's parameter order and formulas.

    ``gaussmf [sigma c]``, ``gauss2mf [sigma1 c1 sigma2 c2]`` (flat top between ``c1`` and
    ``c2``), ``trimf [a b c]``, ``trapmf [a b c d]``, ``gbellmf [a b c]``
    (``1 / (1 + |(x - c) / a|^(2b))``), ``sigmf [a c]`` (``1 / (1 + exp(-a (x - c)))``),
    ``dsigmf [a1 c1 a2 c2]`` (``|sigmf1 - sigmf2|``), ``psigmf [a1 c1 a2 c2]``
    (``sigmf1 * sigmf2``), ``smf [a b]``, ``zmf [a b]`` (quadratic splines; a step at
    ``(a + b) / 2`` when ``a >= b``), ``pimf [a b c d]`` (``smf [a b] * zmf [c d]``).
    Used for inputs and for Mamdani outputs.

    fuzzylite's terms as its FIS exporter writes them, with fuzzylite's formulas
    (``src/term/*.cpp``; comparisons here are exact where fuzzylite allows 1e-6):
    ``rampmf [start end]`` (0 at ``start`` rising linearly to 1 at ``end``; falling when
    ``start > end``), ``cosinemf [center width]`` (``0.5 (1 + cos(2 pi (x - center) /
    width))`` on ``|x - center| <= width / 2``, else 0), ``spikemf [center width]``
    (``exp(-|10 (x - center) / width|)``), ``concavemf [inflection end]``
    (``(end - inflection) / (2 end - inflection - x)`` for ``x < end``, else 1, when
    ``inflection <= end``; mirrored otherwise), ``binarymf [start direction]`` (1 for
    ``x >= start`` when ``direction > start``, for ``x <= start`` when ``direction <
    start``, else 0), ``rectmf [start end]`` (1 on ``[start, end]``) and ``discretemf
    [x1 y1 x2 y2 ...]`` (linear interpolation, ``y1`` left of ``x1`` and ``yn`` right of
    ``xn``).
    """

    name: str
    kind: str
    params: tuple[float, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, 'params', tuple(float(p) for p in self.params))
        owner = f'membership function {self.name!r}'
        if self.kind not in ALL_MF_KINDS:
            raise ValueError(
                f'{owner}: unknown type {self.kind!r}, expected one of {sorted(ALL_MF_KINDS)}'
            )
        count = MF_PARAMETER_COUNTS.get(self.kind) or FUZZYLITE_MF_PARAMETER_COUNTS[self.kind]
        p = self.params
        if count < 0:
            if len(p) < 2 or len(p) % 2:
                raise ValueError(f'{owner}: {self.kind} takes pairs x1 y1 x2 y2 ..., got '
                                 f'{len(p)} numbers')
            if any(b < a for a, b in zip(p[0:-2:2], p[2::2], strict=True)):
                raise ValueError(f'{owner}: {self.kind} needs x1 <= x2 <= ..., got {list(p)}')
        elif len(p) != count:
            raise ValueError(
                f'{owner}: {self.kind} takes {count} parameters, got {len(p)}'
            )
        _check_finite(owner, self.params)
        if self.kind == 'rampmf' and p[0] == p[1]:
            raise ValueError(f'{owner}: rampmf needs start != end, got {list(p)}')
        if self.kind in ('cosinemf', 'spikemf') and p[1] == 0:
            raise ValueError(f'{owner}: {self.kind} needs a non-zero width, got {list(p)}')
        if self.kind == 'gaussmf' and p[0] == 0:
            raise ValueError(f'{owner}: sigma must be non-zero, got {p[0]}')
        if self.kind == 'gauss2mf' and (p[0] == 0 or p[2] == 0):
            raise ValueError(f'{owner}: sigma1 and sigma2 must be non-zero, got {p[0]}, {p[2]}')
        if self.kind == 'trimf' and not p[0] <= p[1] <= p[2]:
            raise ValueError(f'{owner}: trimf needs a <= b <= c, got {list(p)}')
        if self.kind == 'trapmf' and not p[0] <= p[1] <= p[2] <= p[3]:
            raise ValueError(f'{owner}: trapmf needs a <= b <= c <= d, got {list(p)}')
        if self.kind == 'gbellmf' and (p[0] == 0 or p[1] <= 0):
            raise ValueError(f'{owner}: gbellmf needs a != 0 and b > 0, got {list(p)}')

    def scalar(self) -> Callable[[float], float]:
        """Return a plain-Python closure computing the membership of one float."""
        p = self.params
        exp = math.exp
        kind = self.kind
        if kind in FUZZYLITE_MF_PARAMETER_COUNTS:
            return _fuzzylite_scalar(kind, p)
        if kind == 'gaussmf':
            k, c = -0.5 / (p[0] * p[0]), p[1]

            def gaussmf(x: float) -> float:
                d = x - c
                return exp(k * d * d)

            return gaussmf
        if kind == 'gauss2mf':
            k1, c1, k2, c2 = -0.5 / (p[0] * p[0]), p[1], -0.5 / (p[2] * p[2]), p[3]

            def gauss2mf(x: float) -> float:
                y = 1.0
                if x < c1:
                    d = x - c1
                    y = exp(k1 * d * d)
                if x > c2:
                    d = x - c2
                    y *= exp(k2 * d * d)
                return y

            return gauss2mf
        if kind == 'trimf':
            a, b, c = p

            def trimf(x: float) -> float:
                if x == b:
                    return 1.0
                if x <= a or x >= c:
                    return 0.0
                if x < b:
                    return (x - a) / (b - a)
                return (c - x) / (c - b)

            return trimf
        if kind == 'trapmf':
            a, b, c, d = p

            def trapmf(x: float) -> float:
                if x < a or x > d:
                    return 0.0
                y1 = 1.0 if x >= b else (x - a) / (b - a)
                y2 = 1.0 if x <= c else (d - x) / (d - c)
                return y1 if y1 < y2 else y2

            return trapmf
        if kind == 'gbellmf':
            a, b, c = p

            def gbellmf(x: float) -> float:
                t = (x - c) / a
                try:
                    return 1.0 / (1.0 + (t * t) ** b)
                except OverflowError:
                    return 0.0

            return gbellmf
        if kind == 'sigmf':
            return _sigmoid(p[0], p[1])
        if kind in ('dsigmf', 'psigmf'):
            f1, f2 = _sigmoid(p[0], p[1]), _sigmoid(p[2], p[3])
            if kind == 'dsigmf':
                return lambda x: abs(f1(x) - f2(x))
            return lambda x: f1(x) * f2(x)
        if kind == 'smf':
            return _s_curve(p[0], p[1])
        if kind == 'zmf':
            return _z_curve(p[0], p[1])
        s, z = _s_curve(p[0], p[1]), _z_curve(p[2], p[3])
        return lambda x: s(x) * z(x)

    def __call__(self, x: ArrayLike) -> NDArray[np.float64]:
        """Evaluate the membership function on an array (numpy path)."""
        x = np.asarray(x, dtype=float)
        p = self.params
        kind = self.kind
        if kind in FUZZYLITE_MF_PARAMETER_COUNTS:
            return _fuzzylite_array(kind, p, x)
        if kind == 'gaussmf':
            return np.exp(-((x - p[1]) ** 2) / (2.0 * p[0] ** 2))
        if kind == 'gauss2mf':
            left = np.where(x < p[1], np.exp(-((x - p[1]) ** 2) / (2.0 * p[0] ** 2)), 1.0)
            right = np.where(x > p[3], np.exp(-((x - p[3]) ** 2) / (2.0 * p[2] ** 2)), 1.0)
            return left * right
        if kind == 'trimf':
            a, b, c = p
            with np.errstate(divide='ignore', invalid='ignore'):
                rise = np.where((a < x) & (x < b), (x - a) / (b - a), 0.0)
                fall = np.where((b < x) & (x < c), (c - x) / (c - b), 0.0)
            return np.where(x == b, 1.0, rise + fall)
        if kind == 'trapmf':
            a, b, c, d = p
            with np.errstate(divide='ignore', invalid='ignore'):
                y1 = np.where(x >= b, 1.0, np.where(x < a, 0.0, (x - a) / (b - a)))
                y2 = np.where(x <= c, 1.0, np.where(x > d, 0.0, (d - x) / (d - c)))
            return np.minimum(y1, y2)
        if kind == 'gbellmf':
            a, b, c = p
            with np.errstate(over='ignore'):
                return 1.0 / (1.0 + (((x - c) / a) ** 2) ** b)
        if kind == 'sigmf':
            return _sigmoid_array(x, p[0], p[1])
        if kind == 'dsigmf':
            return np.abs(_sigmoid_array(x, p[0], p[1]) - _sigmoid_array(x, p[2], p[3]))
        if kind == 'psigmf':
            return _sigmoid_array(x, p[0], p[1]) * _sigmoid_array(x, p[2], p[3])
        if kind == 'smf':
            return _s_array(x, p[0], p[1])
        if kind == 'zmf':
            return 1.0 - _s_array(x, p[0], p[1], zmf=True)
        return _s_array(x, p[0], p[1]) * (1.0 - _s_array(x, p[2], p[3], zmf=True))


def _fuzzylite_scalar(kind: str, p: tuple[float, ...]) -> Callable[[float], float]:
    """Scalar closures of fuzzylite's terms (see :class:`MembershipFunction`)."""
    if kind == 'rampmf':
        start, end = p
        if start < end:
            span = end - start
            return lambda x: 0.0 if x <= start else 1.0 if x >= end else (x - start) / span
        span = start - end
        return lambda x: 0.0 if x >= start else 1.0 if x <= end else (start - x) / span
    if kind == 'cosinemf':
        center, width = p
        lo, hi, k, cos = center - 0.5 * width, center + 0.5 * width, 2.0 / width * math.pi, \
            math.cos
        return lambda x: 0.0 if x < lo or x > hi else 0.5 * (1.0 + cos(k * (x - center)))
    if kind == 'spikemf':
        center, width = p
        k, exp = 10.0 / width, math.exp
        return lambda x: exp(-abs(k * (x - center)))
    if kind == 'concavemf':
        inflection, end = p
        if inflection <= end:
            return lambda x: (end - inflection) / (2.0 * end - inflection - x) if x < end \
                else 1.0
        return lambda x: (inflection - end) / (inflection - 2.0 * end + x) if x > end else 1.0
    if kind == 'binarymf':
        start, direction = p
        if direction > start:
            return lambda x: 1.0 if x >= start else 0.0
        if direction < start:
            return lambda x: 1.0 if x <= start else 0.0
        return lambda x: 0.0
    if kind == 'rectmf':
        start, end = p
        return lambda x: 1.0 if start <= x <= end else 0.0
    xs, ys = list(p[0::2]), list(p[1::2])
    from bisect import bisect_left

    def discretemf(x: float) -> float:
        if x <= xs[0]:
            return ys[0]
        if x >= xs[-1]:
            return ys[-1]
        i = bisect_left(xs, x)
        if x == xs[i]:
            return ys[i]
        x0, x1, y0, y1 = xs[i - 1], xs[i], ys[i - 1], ys[i]
        return (x - x0) / (x1 - x0) * (y1 - y0) + y0

    return discretemf


def _fuzzylite_array(kind: str, p: tuple[float, ...], x: NDArray[np.float64]
                     ) -> NDArray[np.float64]:
    """Evaluate fuzzylite's terms on arrays (same results as :func:`_fuzzylite_scalar`)."""
    if kind == 'discretemf':
        xs, ys = np.asarray(p[0::2]), np.asarray(p[1::2])
        f = _fuzzylite_scalar(kind, p)
        if np.all(np.diff(xs) > 0):
            return np.interp(x, xs, ys)
        return np.vectorize(f, otypes=[float])(x)
    if kind == 'cosinemf':
        center, width = p
        inside = (x >= center - 0.5 * width) & (x <= center + 0.5 * width)
        return np.where(inside, 0.5 * (1.0 + np.cos(2.0 / width * np.pi * (x - center))), 0.0)
    if kind == 'spikemf':
        return np.exp(-np.abs(10.0 / p[1] * (x - p[0])))
    return np.vectorize(_fuzzylite_scalar(kind, p), otypes=[float])(x)


def _sigmoid_array(x: NDArray[np.float64], a: float, c: float) -> NDArray[np.float64]:
    with np.errstate(over='ignore'):
        return 1.0 / (1.0 + np.exp(-a * (x - c)))


def _s_array(
    x: NDArray[np.float64], a: float, b: float, zmf: bool = False
) -> NDArray[np.float64]:
    """``smf`` on an array; with ``zmf`` the complement ``1 - zmf`` (MATLAB's tie rules)."""
    m = 0.5 * (a + b)
    if a >= b:
        return (x > m if zmf else x >= m).astype(float)
    t1 = (x - a) / (b - a)
    t2 = (x - b) / (b - a)
    rise = 2.0 * t1 * t1
    fall = 1.0 - 2.0 * t2 * t2
    return np.where(x <= a, 0.0, np.where(x <= m, rise, np.where(x <= b, fall, 1.0)))


FORMULA_FUNCTIONS: dict[str, Callable[..., float]] = {
    'abs': abs, 'fabs': abs, 'acos': math.acos, 'asin': math.asin, 'atan': math.atan,
    'atan2': math.atan2, 'ceil': math.ceil, 'cos': math.cos, 'cosh': math.cosh,
    'exp': math.exp, 'floor': math.floor, 'fmod': math.fmod, 'log': math.log,
    'log10': math.log10, 'log1p': math.log1p, 'expm1': math.expm1, 'max': max, 'min': min,
    'pow': math.pow, 'round': round, 'sin': math.sin, 'sinh': math.sinh, 'sqrt': math.sqrt,
    'tan': math.tan, 'tanh': math.tanh, 'acosh': math.acosh, 'asinh': math.asinh,
    'atanh': math.atanh,
}
"""Functions a ``function`` output formula may call (fuzzylite's FunctionFactory math set)."""

_FORMULA_ARITY = {'atan2': 2, 'fmod': 2, 'max': 2, 'min': 2, 'pow': 2}


def _ieee(f: Callable[..., float]) -> Callable[..., float]:
    """``f`` with C-like results: nan on a domain error, inf on overflow."""

    def call(*args: float) -> float:
        try:
            return float(f(*args))
        except (ValueError, ZeroDivisionError):
            return math.nan
        except OverflowError:
            return math.inf

    return call


def _divide(a: float, b: float) -> float:
    if b == 0.0:
        return math.nan if a == 0.0 or math.isnan(a) else math.copysign(math.inf, a) * \
            math.copysign(1.0, b)
    return a / b


def compile_formula(formula: str, names: Sequence[str]) -> Callable[[Sequence[float]], float]:
    """Compile a fuzzylite ``Function`` formula into ``f(inputs) -> float`` without ``eval``.

    The text is parsed with :mod:`ast` (``^`` read as power) and only numbers, the names in
    ``names`` (the system's input variables, in order), ``+ - * / ^``, unary ``-``/``+``,
    parentheses and :data:`FORMULA_FUNCTIONS` are allowed; anything else is a ValueError.
    ``-x^2`` and ``a^b^c`` are refused as ambiguous (fuzzylite and Python read them
    differently): write ``-(x^2)`` or ``(-x)^2``. Division by zero and domain errors give
    inf/nan as in C.
    """
    import ast

    text = formula.strip()
    if '**' in text:
        raise ValueError(f'formula {formula!r}: ** is not an operator, write ^')
    source = text.replace('^', '**')
    try:
        tree = ast.parse(source, mode='eval')
    except SyntaxError:
        raise ValueError(f'formula {formula!r}: cannot parse') from None
    index = {name: i for i, name in enumerate(names)}

    def before(node: ast.AST) -> str:
        return source[:node.col_offset].rstrip()  # type: ignore[attr-defined]

    def is_pow(node: ast.AST) -> bool:
        return isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow)

    def build(node: ast.AST) -> Callable[[Sequence[float]], float]:
        if isinstance(node, ast.Constant) and type(node.value) in (int, float):
            value = float(node.value)
            return lambda x: value
        if isinstance(node, ast.Name):
            if node.id not in index:
                raise ValueError(f'formula {formula!r}: unknown name {node.id!r}, expected an '
                                 f'input variable {list(names)}')
            i = index[node.id]
            return lambda x: x[i]
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            if is_pow(node.operand) and not before(node.operand).endswith('('):
                raise ValueError(f'formula {formula!r}: -a^b is ambiguous, write -(a^b) or '
                                 '(-a)^b')
            operand = build(node.operand)
            if isinstance(node.op, ast.UAdd):
                return operand
            return lambda x: -operand(x)
        if isinstance(node, ast.BinOp) and isinstance(
                node.op, (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow)):
            if is_pow(node) and is_pow(node.right) and not before(node.right).endswith('('):
                raise ValueError(f'formula {formula!r}: a^b^c is ambiguous, add parentheses')
            left, right = build(node.left), build(node.right)
            if isinstance(node.op, ast.Add):
                return lambda x: left(x) + right(x)
            if isinstance(node.op, ast.Sub):
                return lambda x: left(x) - right(x)
            if isinstance(node.op, ast.Mult):
                return lambda x: left(x) * right(x)
            if isinstance(node.op, ast.Div):
                return lambda x: _divide(left(x), right(x))
            power = _ieee(math.pow)
            return lambda x: power(left(x), right(x))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            name = node.func.id
            if name not in FORMULA_FUNCTIONS:
                raise ValueError(f'formula {formula!r}: unknown function {name!r}, expected '
                                 f'one of {sorted(FORMULA_FUNCTIONS)}')
            arity = _FORMULA_ARITY.get(name, 1)
            if len(node.args) != arity:
                raise ValueError(f'formula {formula!r}: {name} takes {arity} argument(s)')
            args = [build(a) for a in node.args]
            f = _ieee(FORMULA_FUNCTIONS[name])
            if arity == 1:
                (a,) = args
                return lambda x: f(a(x))
            a, b = args
            return lambda x: f(a(x), b(x))
        raise ValueError(f'formula {formula!r}: {type(node).__name__} is not allowed (only '
                         'numbers, input names, + - * / ^, parentheses and math functions)')

    return build(tree.body)


@dataclass(frozen=True)
class OutputFunction:
    """Sugeno output function: ``constant [c]``, ``linear [a1 ... an c]`` or ``function``.

    ``function`` is fuzzylite's Function term: a ``formula`` of the inputs (see
    :func:`compile_formula`) and no parameters.
    """

    name: str
    kind: str
    params: tuple[float, ...]
    formula: str = ''

    def compiled(self, names: Sequence[str]) -> Callable[[Sequence[float]], float]:
        """Compile the formula of a ``function`` output into ``f(inputs) -> float``."""
        return compile_formula(self.formula, names)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'params', tuple(float(p) for p in self.params))
        owner = f'output function {self.name!r}'
        if self.kind not in OUTPUT_KINDS:
            raise ValueError(f'{owner}: unknown type {self.kind!r}, expected {OUTPUT_KINDS}')
        if self.kind == 'function':
            if self.params or not self.formula.strip():
                raise ValueError(f'{owner}: function takes a formula and no parameters')
            return
        if self.formula:
            raise ValueError(f'{owner}: only a function output has a formula')
        if self.kind == 'constant' and len(self.params) != 1:
            raise ValueError(f'{owner}: constant takes 1 parameter, got {len(self.params)}')
        if self.kind == 'linear' and len(self.params) < 2:
            raise ValueError(f'{owner}: linear takes n_inputs + 1 parameters')
        _check_finite(owner, self.params)


@dataclass(frozen=True)
class InputVariable:
    """Fuzzy input: name, universe ``range`` (metadata, not a clamp) and membership functions.

    An input may have no membership functions (MATLAB's ``NumMFs=0``); no rule can use it.
    """

    name: str
    range: tuple[float, float]
    mfs: tuple[MembershipFunction, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, 'range', (float(self.range[0]), float(self.range[1])))
        object.__setattr__(self, 'mfs', tuple(self.mfs))
        _check_range(f'input {self.name!r}', self.range)


@dataclass(frozen=True)
class OutputVariable:
    """Fuzzy output: name, ``range`` and its functions.

    Sugeno outputs hold :class:`OutputFunction` (the range is metadata; its mean is the value
    when no rule fires, and ``[0 0]`` is allowed); Mamdani outputs hold
    :class:`MembershipFunction` sampled on ``NUM_SAMPLE_POINTS`` points over the range.
    """

    name: str
    range: tuple[float, float]
    mfs: tuple[OutputFunction | MembershipFunction, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, 'range', (float(self.range[0]), float(self.range[1])))
        object.__setattr__(self, 'mfs', tuple(self.mfs))
        _check_range(f'output {self.name!r}', self.range)


def _check_range(owner: str, span: tuple[float, float]) -> None:
    if not (math.isfinite(span[0]) and math.isfinite(span[1]) and span[0] <= span[1]):
        raise ValueError(f'{owner}: range must be finite with min <= max, got {list(span)}')


@dataclass(frozen=True)
class Term:
    """Rule premise term ``input is mf`` (0-based indices), or ``input is not mf``.

    ``hedge`` is Octave's hedge exponent (``0``: none): the membership is ``mu ** hedge``,
    then ``1 - that`` when negated (0.5 somewhat, 2 very, 3 extremely, 4 very very).
    """

    input: int
    mf: int
    negated: bool = False
    hedge: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, 'hedge', float(self.hedge))
        if not (math.isfinite(self.hedge) and self.hedge >= 0.0):
            raise ValueError(f'rule term: hedge must be a finite power >= 0, got {self.hedge}')


@dataclass(frozen=True)
class Rule:
    """Rule: premise terms joined by ``connection``; one output function per output.

    ``consequent[k]`` is the 0-based function index of output ``k``, or ``None`` when the
    rule does not act on that output (MATLAB's 0). ``negated_outputs`` lists the outputs
    whose consequent is ``is not`` (MATLAB's negative index; Mamdani only: ``1 - mf``).
    The firing strength is the premise times ``weight``.
    """

    antecedent: tuple[Term, ...]
    consequent: tuple[int | None, ...]
    weight: float = 1.0
    connection: str = 'and'
    negated_outputs: tuple[int, ...] = ()
    output_hedges: tuple[float, ...] = ()
    """Octave's consequent hedge power per output (empty or 0: none). Sugeno only: as
    Octave's ``eval_rules_sugeno``, that output's weight is ``strength ** (1 / hedge)``."""

    def __post_init__(self) -> None:
        object.__setattr__(self, 'output_hedges', tuple(float(h) for h in self.output_hedges))
        if self.output_hedges and (len(self.output_hedges) != len(self.consequent) or not all(
                math.isfinite(h) and h >= 0.0 for h in self.output_hedges)):
            raise ValueError('rule: output_hedges needs one power >= 0 per output')
        if not any(self.output_hedges):
            object.__setattr__(self, 'output_hedges', ())
        object.__setattr__(self, 'antecedent', tuple(self.antecedent))
        object.__setattr__(self, 'consequent', tuple(self.consequent))
        object.__setattr__(self, 'weight', float(self.weight))
        object.__setattr__(self, 'negated_outputs', tuple(sorted(self.negated_outputs)))
        if not self.antecedent:
            raise ValueError('rule: needs at least one premise term')
        if not 0.0 <= self.weight <= 1.0:
            raise ValueError(f'rule: weight must be in [0, 1], got {self.weight}')
        if self.connection not in CONNECTIONS:
            raise ValueError(
                f'rule: connection must be one of {CONNECTIONS}, got {self.connection!r}'
            )
        for k in self.negated_outputs:
            if not 0 <= k < len(self.consequent) or self.consequent[k] is None:
                raise ValueError(f'rule: negated output {k} has no consequent')


def _and_or(method: str) -> Callable[[float, float], float]:
    return T_NORMS[method] if method in T_NORMS else S_NORMS[method]


@dataclass(frozen=True)
class FuzzySystem:
    """Inputs, outputs and rules shared by :class:`SugenoSystem` and :class:`MamdaniSystem`."""

    name: str
    inputs: tuple[InputVariable, ...]
    outputs: tuple[OutputVariable, ...]
    rules: tuple[Rule, ...]
    and_method: str = 'min'
    or_method: str = 'max'

    kind = ''
    """``'sugeno'`` or ``'mamdani'`` (MATLAB's ``Type``)."""

    def __post_init__(self) -> None:
        for attr in ('inputs', 'outputs', 'rules'):
            object.__setattr__(self, attr, tuple(getattr(self, attr)))
        self._validate()
        object.__setattr__(self, '_kernel', self._compile())

    def _validate(self) -> None:
        owner = f'fuzzy system {self.name!r}'
        if self.and_method not in T_NORMS:
            raise ValueError(f'{owner}: and_method must be one of {list(T_NORMS)}')
        if self.or_method not in S_NORMS:
            raise ValueError(f'{owner}: or_method must be one of {list(S_NORMS)}')
        if not self.inputs or not self.outputs:
            raise ValueError(f'{owner}: needs at least one input and one output')
        n_in = len(self.inputs)
        for number, rule in enumerate(self.rules, start=1):
            for term in rule.antecedent:
                if not 0 <= term.input < n_in:
                    raise ValueError(f'{owner}: rule {number} refers to input {term.input}')
                if not 0 <= term.mf < len(self.inputs[term.input].mfs):
                    raise ValueError(
                        f'{owner}: rule {number} refers to membership function {term.mf} '
                        f'of input {self.inputs[term.input].name!r}'
                    )
            if len(rule.consequent) != len(self.outputs):
                raise ValueError(
                    f'{owner}: rule {number} has {len(rule.consequent)} consequents for '
                    f'{len(self.outputs)} outputs'
                )
            for k, index in enumerate(rule.consequent):
                if index is not None and not 0 <= index < len(self.outputs[k].mfs):
                    raise ValueError(
                        f'{owner}: rule {number} refers to output function {index} of '
                        f'output {self.outputs[k].name!r}'
                    )

    def _compile(self) -> Callable[[Sequence[float]], tuple[float, ...]]:
        raise NotImplementedError

    def _strength_kernel(self) -> Callable[[Sequence[float]], list[float]]:
        """Build ``x -> [firing strength of each rule]`` as one generated function.

        The source is made only of indices and float literals: each membership is computed
        once into a local, each rule's strength is one expression of them.
        """
        namespace: dict[str, Any] = {'_and': T_NORMS[self.and_method],
                                     '_or': S_NORMS[self.or_method]}
        lines = ['def strengths(x):']
        lines += [f'    x{i} = x[{i}]' for i in range(len(self.inputs))]
        offsets = np.cumsum([0] + [len(v.mfs) for v in self.inputs]).tolist()
        for i, var in enumerate(self.inputs):
            for j, mf in enumerate(var.mfs):
                namespace[f'f{offsets[i] + j}'] = mf.scalar()
                lines.append(f'    m{offsets[i] + j} = f{offsets[i] + j}(x{i})')
        joins = {
            'min': lambda a, b: f'min({a}, {b})',
            'max': lambda a, b: f'max({a}, {b})',
            'prod': lambda a, b: f'{a} * {b}',
        }
        expressions = []
        for rule in self.rules:
            method = self.and_method if rule.connection == 'and' else self.or_method
            fallback = '_and' if rule.connection == 'and' else '_or'
            join = joins.get(method, lambda a, b, f=fallback: f'{f}({a}, {b})')
            expression = ''
            for t in rule.antecedent:
                term = f'm{offsets[t.input] + t.mf}'
                if t.hedge:
                    term = f'{term} ** {t.hedge!r}'
                if t.negated:
                    term = f'(1.0 - {term})'
                expression = join(expression, term) if expression else term
            if rule.weight != 1.0:
                expression = f'({expression}) * {rule.weight!r}'
            expressions.append(expression)
        lines.append(f'    return [{", ".join(expressions)}]')
        exec(compile('\n'.join(lines), f'<strengths of {self.name!r}>', 'exec'), namespace)  # noqa: S102
        return namespace['strengths']

    def evaluate(self, x: Sequence[float]) -> tuple[float, ...]:
        """Return every output for the crisp inputs ``x`` (one float per input)."""
        if len(x) != len(self.inputs):
            raise ValueError(f'expected {len(self.inputs)} inputs, got {len(x)}')
        return self._kernel(x)  # type: ignore[attr-defined]

    def evaluator(self, output: int = 0) -> Callable[..., float]:
        """Return a fast ``f(x1, ..., xn) -> float`` of one output (no argument checks)."""
        if not 0 <= output < len(self.outputs):
            raise ValueError(f'output index {output} out of range')
        kernel = self._kernel  # type: ignore[attr-defined]
        if len(self.inputs) == 1:
            return lambda x: kernel((x,))[output]
        return lambda *x: kernel(x)[output]

    def firing_strengths(self, x: Sequence[float]) -> tuple[float, ...]:
        """Return each rule's firing strength (premise times weight) at crisp inputs ``x``."""
        w = self._firing_arrays([np.asarray(v, dtype=float) for v in x])
        return tuple(float(v) for v in w)

    def _firing_arrays(self, x: Sequence[NDArray[np.float64]]) -> list[NDArray[np.float64]]:
        if len(x) != len(self.inputs):
            raise ValueError(f'expected {len(self.inputs)} inputs, got {len(x)}')
        mu = [[mf(xi) for mf in var.mfs] for var, xi in zip(self.inputs, x, strict=True)]
        strengths = []
        for rule in self.rules:
            join = _array_norm(self.and_method if rule.connection == 'and' else self.or_method)
            w = None
            for term in rule.antecedent:
                m = mu[term.input][term.mf]
                if term.hedge:
                    m = m ** term.hedge
                m = 1.0 - m if term.negated else m
                w = m if w is None else join(w, m)
            strengths.append(w * rule.weight)
        return strengths

    def evaluate_array(self, x: Sequence[ArrayLike], output: int = 0) -> NDArray[np.float64]:
        """Evaluate one output on broadcast arrays, one array per input."""
        if not 0 <= output < len(self.outputs):
            raise ValueError(f'output index {output} out of range')
        arrays = np.broadcast_arrays(*[np.asarray(v, dtype=float) for v in x])
        if len(arrays) != len(self.inputs):
            raise ValueError(f'expected {len(self.inputs)} inputs, got {len(arrays)}')
        flat = [a.ravel().tolist() for a in arrays]
        kernel = self._kernel  # type: ignore[attr-defined]
        values = [kernel(point)[output] for point in zip(*flat, strict=True)]
        return np.asarray(values, dtype=float).reshape(arrays[0].shape)


@dataclass(frozen=True)
class SugenoSystem(FuzzySystem):
    """Sugeno fuzzy inference system (zero order: constant outputs, first order: linear)."""

    defuzz_method: str = 'wtaver'
    _kernel: Callable[[Sequence[float]], tuple[float, ...]] = field(
        init=False, repr=False, compare=False
    )

    kind = 'sugeno'

    def _validate(self) -> None:
        super()._validate()
        owner = f'fuzzy system {self.name!r}'
        if self.defuzz_method not in DEFUZZ_METHODS:
            raise ValueError(f'{owner}: defuzz_method must be one of {DEFUZZ_METHODS}')
        n_in = len(self.inputs)
        for out in self.outputs:
            for fn in out.mfs:
                if not isinstance(fn, OutputFunction):
                    raise ValueError(
                        f'{owner}: output {out.name!r} function {fn.name!r} must be constant, '
                        f'linear or function in a Sugeno system, got {fn.kind!r}'
                    )
                if fn.kind == 'function':
                    try:
                        fn.compiled([v.name for v in self.inputs])
                    except ValueError as error:
                        raise ValueError(f'{owner}: output function {fn.name!r}: '
                                         f'{error}') from None
                if fn.kind == 'linear' and len(fn.params) != n_in + 1:
                    raise ValueError(
                        f'{owner}: linear output function {fn.name!r} needs {n_in + 1} '
                        f'parameters (one per input and a constant), got {len(fn.params)}'
                    )
        for number, rule in enumerate(self.rules, start=1):
            if rule.negated_outputs:
                raise ValueError(f'{owner}: rule {number}: negated outputs are not defined for '
                                 'Sugeno systems')

    @property
    def order(self) -> int:
        """Sugeno order: 0 if every output function is constant, else 1."""
        kinds = {fn.kind for out in self.outputs for fn in out.mfs}
        return 0 if kinds <= {'constant'} else 1

    def _compile(self) -> Callable[[Sequence[float]], tuple[float, ...]]:
        """Build the scalar kernel: flat membership closures and per-rule tuples."""
        offsets = np.cumsum([0] + [len(v.mfs) for v in self.inputs]).tolist()
        mf_fns = tuple(
            (i, mf.scalar()) for i, var in enumerate(self.inputs) for mf in var.mfs
        )
        and_fn, or_fn = _and_or(self.and_method), _and_or(self.or_method)
        n_out = len(self.outputs)
        defaults = tuple(0.5 * (o.range[0] + o.range[1]) for o in self.outputs)
        wtaver = self.defuzz_method == 'wtaver'
        names = tuple(v.name for v in self.inputs)
        rules = []
        for rule in self.rules:
            terms = [(offsets[t.input] + t.mf, t.negated, t.hedge) for t in rule.antecedent]
            outs = []
            for k, index in enumerate(rule.consequent):
                if index is not None:
                    fn = self.outputs[k].mfs[index]
                    h = rule.output_hedges[k] if rule.output_hedges else 0.0
                    power = 1.0 / h if h else None
                    if fn.kind == 'function':
                        outs.append((k, fn.compiled(names), None, power))
                        continue
                    coeffs = tuple(fn.params[:-1]) if fn.kind == 'linear' else None
                    outs.append((k, coeffs, fn.params[-1], power))
            join = and_fn if rule.connection == 'and' else or_fn
            rules.append((terms[0], tuple(terms[1:]), join, rule.weight, tuple(outs)))
        compiled = tuple(rules)

        def kernel(x: Sequence[float]) -> tuple[float, ...]:
            mu = [f(x[i]) for i, f in mf_fns]
            num = [0.0] * n_out
            den = [0.0] * n_out
            for (first, negated, hedge), rest, join, weight, outs in compiled:
                w = mu[first] ** hedge if hedge else mu[first]
                if negated:
                    w = 1.0 - w
                for index, neg, h in rest:
                    m = mu[index] ** h if h else mu[index]
                    w = join(w, 1.0 - m if neg else m)
                w *= weight
                for k, coeffs, const, power in outs:
                    wk = w if power is None else w ** power
                    if const is None:
                        z = coeffs(x)
                    else:
                        z = const
                        if coeffs is not None:
                            for a, xi in zip(coeffs, x, strict=True):
                                z += a * xi
                    num[k] += wk * z
                    den[k] += wk
            return tuple(
                defaults[k] if den[k] == 0.0 else (num[k] / den[k] if wtaver else num[k])
                for k in range(n_out)
            )

        return kernel

    def scalar(self, output: int = 0) -> Callable[[float], float]:
        """Return a fast evaluator ``f(x) -> float`` of one output of a one-input system.

        Zero-order systems whose rules each have one plain (not negated) term, the shape of
        the EHA controller, are compiled into one straight-line function (the same
        operations in the same order as the general kernel).
        """
        if len(self.inputs) != 1:
            raise ValueError(f'scalar() needs a one-input system, {self.name!r} has '
                             f'{len(self.inputs)}')
        if not 0 <= output < len(self.outputs):
            raise ValueError(f'output index {output} out of range')
        simple = self.order == 0 and all(
            len(r.antecedent) == 1 and not r.antecedent[0].negated
            and not r.antecedent[0].hedge and not r.output_hedges for r in self.rules
        )
        if not simple:
            kernel = self._kernel
            return lambda x: kernel((x,))[output]
        # Straight-line code: one block per rule, Gaussian sets inline, other sets called.
        namespace: dict[str, Any] = {'exp': math.exp}
        lines = ['def evaluate1(x):', '    num = 0.0', '    den = 0.0']
        for r, rule in enumerate(self.rules):
            index = rule.consequent[output]
            if index is None:
                continue
            mf = self.inputs[0].mfs[rule.antecedent[0].mf]
            if mf.kind == 'gaussmf':
                k, c = -0.5 / (mf.params[0] * mf.params[0]), mf.params[1]
                lines += [f'    d = x - {c!r}', f'    w = exp({k!r} * d * d)']
            else:
                namespace[f'f{r}'] = mf.scalar()
                lines.append(f'    w = f{r}(x)')
            if rule.weight != 1.0:
                lines.append(f'    w *= {rule.weight!r}')
            value = self.outputs[output].mfs[index].params[0]
            lines += [f'    num += w * {value!r}', '    den += w']
        default = 0.5 * sum(self.outputs[output].range)
        lines.append(f'    if den == 0.0:\n        return {default!r}')
        wtaver = self.defuzz_method == 'wtaver'
        lines.append('    return num / den' if wtaver else '    return num')
        exec(compile('\n'.join(lines), f'<scalar of {self.name!r}>', 'exec'), namespace)  # noqa: S102
        return namespace['evaluate1']

    def evaluator(self, output: int = 0) -> Callable[..., float]:
        """Return a fast ``f(x1, ..., xn) -> float`` of one output (no argument checks)."""
        if len(self.inputs) == 1:
            return self.scalar(output)
        return super().evaluator(output)

    def evaluate_array(self, x: Sequence[ArrayLike], output: int = 0) -> NDArray[np.float64]:
        """Evaluate one output on broadcast arrays, one array per input (numpy path)."""
        if not 0 <= output < len(self.outputs):
            raise ValueError(f'output index {output} out of range')
        arrays = np.broadcast_arrays(*[np.asarray(v, dtype=float) for v in x])
        strengths = self._firing_arrays(arrays)
        num = np.zeros(arrays[0].shape)
        den = np.zeros(arrays[0].shape)
        for rule, w in zip(self.rules, strengths, strict=True):
            index = rule.consequent[output]
            if index is None:
                continue
            if rule.output_hedges and rule.output_hedges[output]:
                w = w ** (1.0 / rule.output_hedges[output])
            fn = self.outputs[output].mfs[index]
            if fn.kind == 'function':
                f = fn.compiled(tuple(v.name for v in self.inputs))
                z = np.vectorize(lambda *p, f=f: f(p), otypes=[float])(*arrays)
            else:
                z = fn.params[-1] + sum(a * xi for a, xi in
                                        zip(fn.params[:-1], arrays, strict=False))
            num = num + w * z
            den = den + w
        default = 0.5 * sum(self.outputs[output].range)
        with np.errstate(divide='ignore', invalid='ignore'):
            value = num / den if self.defuzz_method == 'wtaver' else num
        return np.where(den == 0.0, default, value)


def defuzzify(x: NDArray[np.float64], mu: NDArray[np.float64], method: str) -> float:
    """Defuzzify the sampled set ``mu`` over the grid ``x`` as MATLAB's ``defuzz`` does.

    ``centroid`` ``sum(mu x) / sum(mu)``; ``bisector`` the first grid point at which the
    running sum of ``mu`` reaches half the total; ``mom``, ``som``, ``lom`` the mean, smallest
    and largest grid point where ``mu`` equals its maximum, to :data:`MAXIMUM_TIE` (so that
    points tied in exact arithmetic stay tied: ``a + b - a b`` at ``a = 1`` rounds either way
    of 1). An empty set (zero area) gives the middle of the grid.
    """
    total = float(mu.sum())
    if not total > 0.0:
        return 0.5 * (float(x[0]) + float(x[-1]))
    if method == 'centroid':
        return float(mu @ x) / total
    if method == 'bisector':
        return float(x[int(np.searchsorted(np.cumsum(mu), 0.5 * total))])
    peak = x[mu >= mu.max() - MAXIMUM_TIE]
    if method == 'mom':
        return float(peak.mean())
    if method == 'som':
        return float(peak[0])
    return float(peak[-1])


@dataclass(frozen=True)
class MamdaniSystem(FuzzySystem):
    """Mamdani fuzzy inference system, evaluated as MATLAB's ``evalfis``.

    Each rule's output set is clipped (``imp_method='min'``) or scaled (``'prod'``) by its
    firing strength; the rules' sets are aggregated (``'max'``, ``'sum'``, ``'probor'``) on
    the output grid ``linspace(lo, hi, 101)`` (MATLAB's default ``NumSamplePoints``) and
    defuzzified (``centroid``, ``bisector``, ``mom``, ``lom``, ``som``, see
    :func:`defuzzify`). An output whose aggregated set is empty (no rule fired) takes the
    middle of its range, as in MATLAB.
    """

    imp_method: str = 'min'
    agg_method: str = 'max'
    defuzz_method: str = 'centroid'
    _kernel: Callable[[Sequence[float]], tuple[float, ...]] = field(
        init=False, repr=False, compare=False
    )

    kind = 'mamdani'

    def _validate(self) -> None:
        super()._validate()
        owner = f'fuzzy system {self.name!r}'
        for number, rule in enumerate(self.rules, start=1):
            if rule.output_hedges:
                raise ValueError(f'{owner}: rule {number}: consequent hedges are only read for '
                                 'Sugeno systems')
        for attr, allowed in (('imp_method', tuple(T_NORMS)), ('agg_method', tuple(S_NORMS)),
                              ('defuzz_method', MAMDANI_DEFUZZ_METHODS)):
            if getattr(self, attr) not in allowed:
                raise ValueError(f'{owner}: {attr} must be one of {list(allowed)}, got '
                                 f'{getattr(self, attr)!r}')
        for out in self.outputs:
            if not out.range[0] < out.range[1]:
                raise ValueError(f'{owner}: output {out.name!r} range must have min < max, '
                                 f'got {list(out.range)}')
            for fn in out.mfs:
                if not isinstance(fn, MembershipFunction):
                    raise ValueError(
                        f'{owner}: output {out.name!r} function {fn.name!r} must be a '
                        f'membership function in a Mamdani system, got {fn.kind!r}'
                    )

    def output_grid(self, output: int = 0) -> NDArray[np.float64]:
        """Return the output's sample points ``linspace(lo, hi, NUM_SAMPLE_POINTS)``."""
        return np.linspace(*self.outputs[output].range, NUM_SAMPLE_POINTS)

    def rule_sets(self, output: int = 0) -> NDArray[np.float64]:
        """Return each rule's consequent set sampled on the output grid (rows; 0 if none)."""
        grid = self.output_grid(output)
        rows = np.zeros((len(self.rules), grid.size))
        for r, rule in enumerate(self.rules):
            index = rule.consequent[output]
            if index is not None:
                mu = self.outputs[output].mfs[index](grid)
                rows[r] = 1.0 - mu if output in rule.negated_outputs else mu
        return rows

    def aggregate(self, x: Sequence[float], output: int = 0) -> NDArray[np.float64]:
        """Return the aggregated output set on the output grid at crisp inputs ``x``."""
        strengths = np.asarray(self.firing_strengths(x))[:, None]
        rows = self.rule_sets(output)
        acting = np.array([r.consequent[output] is not None for r in self.rules], dtype=bool)
        rows, strengths = rows[acting], strengths[acting]
        implied = _array_norm(self.imp_method)(rows, strengths)
        if self.agg_method == 'max':
            return implied.max(axis=0, initial=0.0)
        if self.agg_method == 'sum':
            return implied.sum(axis=0)
        join = _array_norm(self.agg_method)
        total = np.zeros(rows.shape[1])
        for row in implied:
            total = join(total, row)
        return total

    def _compile(self) -> Callable[[Sequence[float]], tuple[float, ...]]:
        """Build the kernel: compiled firing strengths, output sets sampled once.

        With ``max`` aggregation (or ``sum`` of ``prod``-scaled sets) rules sharing a
        consequent are merged first: ``max_r min(w_r, mu) = min(max_r w_r, mu)`` and
        ``max_r w_r mu = (max_r w_r) mu`` hold exactly for ``mu >= 0``.
        """
        strengths = self._strength_kernel()
        imp_min = self.imp_method == 'min'
        agg = self.agg_method
        builtin = self.imp_method in ('min', 'prod')
        merge = builtin and (agg == 'max' or (agg == 'sum' and not imp_min))
        imp_fn = _array_norm(self.imp_method)
        agg_fn = _array_norm(agg)
        plans = []
        for k, out in enumerate(self.outputs):
            grid = self.output_grid(k)
            groups: dict[tuple[int, bool], list[int]] = {}
            for r, rule in enumerate(self.rules):
                index = rule.consequent[k]
                if index is None:
                    continue
                key = (index, k in rule.negated_outputs) if merge else (r, False)
                groups.setdefault(key, []).append(r)
            rows = []
            for r_list in groups.values():
                rule = self.rules[r_list[0]]
                mu = out.mfs[rule.consequent[k]](grid)
                rows.append(1.0 - mu if k in rule.negated_outputs else mu)
            matrix = np.array(rows) if rows else np.zeros((0, grid.size))
            members = tuple(tuple(r_list) for r_list in groups.values())
            moments = np.stack([np.ones_like(grid), grid], axis=1)
            plans.append((grid, matrix, members, 0.5 * (out.range[0] + out.range[1]),
                          len(members), moments))
        method = self.defuzz_method
        centroid = method == 'centroid'
        maximum = np.maximum.reduce
        minimum = np.minimum
        array = np.array

        def kernel(x: Sequence[float]) -> tuple[float, ...]:
            w = strengths(x)
            result = []
            for grid, matrix, members, default, n_rows, moments in plans:
                if merge and agg == 'max':
                    s = [max([w[r] for r in g]) if len(g) > 1 else w[g[0]] for g in members]
                elif merge:
                    s = [sum([w[r] for r in g]) for g in members]
                else:
                    s = [w[g[0]] for g in members]
                if not n_rows:
                    result.append(default)
                    continue
                col = array(s)
                if merge and agg == 'sum':
                    mu = col @ matrix
                else:
                    col.shape = (n_rows, 1)
                    if not builtin:
                        implied = imp_fn(matrix, col)
                    else:
                        implied = minimum(matrix, col) if imp_min else matrix * col
                    if agg == 'max':
                        mu = maximum(implied)
                    elif agg == 'sum':
                        mu = implied.sum(axis=0)
                    elif agg == 'probor':
                        mu = implied[0]
                        for row in implied[1:]:
                            mu = mu + row - mu * row
                    else:
                        mu = implied[0]
                        for row in implied[1:]:
                            mu = agg_fn(mu, row)
                if centroid:
                    area, moment = (mu @ moments).tolist()
                    result.append(moment / area if area > 0.0 else default)
                else:
                    result.append(defuzzify(grid, mu, method))
            return tuple(result)

        return kernel
