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

OUTPUT_KINDS = ('constant', 'linear')
AND_METHODS = ('min', 'prod')
OR_METHODS = ('max', 'probor')
DEFUZZ_METHODS = ('wtaver', 'wtsum')
IMP_METHODS = ('min', 'prod')
AGG_METHODS = ('max', 'sum', 'probor')
MAMDANI_DEFUZZ_METHODS = ('centroid', 'bisector', 'mom', 'lom', 'som')
CONNECTIONS = ('and', 'or')
NUM_SAMPLE_POINTS = 101
"""Points of the Mamdani output grid ``linspace(lo, hi, 101)`` (MATLAB's default)."""

_EXP_LIMIT = 709.0
"""Largest argument of ``math.exp`` that does not overflow (about 709.78)."""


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
    """

    name: str
    kind: str
    params: tuple[float, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, 'params', tuple(float(p) for p in self.params))
        owner = f'membership function {self.name!r}'
        if self.kind not in MF_PARAMETER_COUNTS:
            raise ValueError(
                f'{owner}: unknown type {self.kind!r}, expected one of '
                f'{sorted(MF_PARAMETER_COUNTS)}'
            )
        count = MF_PARAMETER_COUNTS[self.kind]
        if len(self.params) != count:
            raise ValueError(
                f'{owner}: {self.kind} takes {count} parameters, got {len(self.params)}'
            )
        _check_finite(owner, self.params)
        p = self.params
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


@dataclass(frozen=True)
class OutputFunction:
    """Sugeno output function: ``constant [c]`` or ``linear [a1 ... an c]``."""

    name: str
    kind: str
    params: tuple[float, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, 'params', tuple(float(p) for p in self.params))
        owner = f'output function {self.name!r}'
        if self.kind not in OUTPUT_KINDS:
            raise ValueError(f'{owner}: unknown type {self.kind!r}, expected {OUTPUT_KINDS}')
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
    """Rule premise term ``input is mf`` (0-based indices), or ``input is not mf``."""

    input: int
    mf: int
    negated: bool = False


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

    def __post_init__(self) -> None:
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
    if method == 'min':
        return min
    if method == 'max':
        return max
    if method == 'prod':
        return lambda a, b: a * b
    return lambda a, b: a + b - a * b


def _probor(a: float, b: float) -> float:
    return a + b - a * b


_ARRAY_OPS: dict[str, Callable[[Any, Any], Any]] = {
    'min': np.minimum,
    'max': np.maximum,
    'prod': np.multiply,
    'probor': lambda a, b: a + b - a * b,
}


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
        if self.and_method not in AND_METHODS:
            raise ValueError(f'{owner}: and_method must be one of {AND_METHODS}')
        if self.or_method not in OR_METHODS:
            raise ValueError(f'{owner}: or_method must be one of {OR_METHODS}')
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
        namespace: dict[str, Any] = {'_probor': _probor}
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
            'probor': lambda a, b: f'_probor({a}, {b})',
        }
        expressions = []
        for rule in self.rules:
            join = joins[self.and_method if rule.connection == 'and' else self.or_method]
            expression = ''
            for t in rule.antecedent:
                term = f'(1.0 - m{offsets[t.input] + t.mf})' if t.negated else \
                    f'm{offsets[t.input] + t.mf}'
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
            join = _ARRAY_OPS[self.and_method if rule.connection == 'and' else self.or_method]
            w = None
            for term in rule.antecedent:
                m = mu[term.input][term.mf]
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
                        f'{owner}: output {out.name!r} function {fn.name!r} must be constant '
                        f'or linear in a Sugeno system, got {fn.kind!r}'
                    )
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
        return 1 if 'linear' in kinds else 0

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
        rules = []
        for rule in self.rules:
            terms = [(offsets[t.input] + t.mf, t.negated) for t in rule.antecedent]
            outs = []
            for k, index in enumerate(rule.consequent):
                if index is not None:
                    fn = self.outputs[k].mfs[index]
                    coeffs = tuple(fn.params[:-1]) if fn.kind == 'linear' else None
                    outs.append((k, coeffs, fn.params[-1]))
            join = and_fn if rule.connection == 'and' else or_fn
            rules.append((terms[0], tuple(terms[1:]), join, rule.weight, tuple(outs)))
        compiled = tuple(rules)

        def kernel(x: Sequence[float]) -> tuple[float, ...]:
            mu = [f(x[i]) for i, f in mf_fns]
            num = [0.0] * n_out
            den = [0.0] * n_out
            for (first, negated), rest, join, weight, outs in compiled:
                w = 1.0 - mu[first] if negated else mu[first]
                for index, neg in rest:
                    w = join(w, 1.0 - mu[index] if neg else mu[index])
                w *= weight
                for k, coeffs, const in outs:
                    z = const
                    if coeffs is not None:
                        for a, xi in zip(coeffs, x, strict=True):
                            z += a * xi
                    num[k] += w * z
                    den[k] += w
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
            len(r.antecedent) == 1 and not r.antecedent[0].negated for r in self.rules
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
            fn = self.outputs[output].mfs[index]
            z = fn.params[-1] + sum(a * xi for a, xi in zip(fn.params[:-1], arrays, strict=False))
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
    and largest grid point where ``mu`` equals its maximum. An empty set (zero area) gives the
    middle of the grid.
    """
    total = float(mu.sum())
    if not total > 0.0:
        return 0.5 * (float(x[0]) + float(x[-1]))
    if method == 'centroid':
        return float(mu @ x) / total
    if method == 'bisector':
        return float(x[int(np.searchsorted(np.cumsum(mu), 0.5 * total))])
    peak = x[mu == mu.max()]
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
        for attr, allowed in (('imp_method', IMP_METHODS), ('agg_method', AGG_METHODS),
                              ('defuzz_method', MAMDANI_DEFUZZ_METHODS)):
            if getattr(self, attr) not in allowed:
                raise ValueError(f'{owner}: {attr} must be one of {allowed}, got '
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
        implied = np.minimum(rows, strengths) if self.imp_method == 'min' else rows * strengths
        if self.agg_method == 'max':
            return implied.max(axis=0, initial=0.0)
        if self.agg_method == 'sum':
            return implied.sum(axis=0)
        total = np.zeros(rows.shape[1])
        for row in implied:
            total = total + row - total * row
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
        merge = agg == 'max' or (agg == 'sum' and not imp_min)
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
                if agg == 'max':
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
                    implied = minimum(matrix, col) if imp_min else matrix * col
                    if agg == 'max':
                        mu = maximum(implied)
                    elif agg == 'sum':
                        mu = implied.sum(axis=0)
                    else:
                        mu = implied[0]
                        for row in implied[1:]:
                            mu = mu + row - mu * row
                if centroid:
                    area, moment = (mu @ moments).tolist()
                    result.append(moment / area if area > 0.0 else default)
                else:
                    result.append(defuzzify(grid, mu, method))
            return tuple(result)

        return kernel
