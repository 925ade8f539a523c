"""Zero- and first-order Sugeno fuzzy inference with MATLAB Fuzzy Logic Toolbox semantics.

A :class:`SugenoSystem` holds input variables with membership functions, output variables
with constant or linear output functions, and rules. Inference follows MATLAB's ``evalfis``
for Sugeno systems (thesis sections 5.5 and 5.6):

1. fuzzification: every membership function is evaluated at its crisp input; inputs are not
   clamped to their range;
2. aggregation: each rule's premise is the AND (``min``/``prod``) or OR (``max``/``probor``)
   of its terms, a negated term contributing ``1 - mu``; the premise times the rule weight is
   the rule's firing strength;
3. defuzzification: ``wtaver`` is the firing-strength weighted average of the rule outputs
   (Eq. 5.7), ``wtsum`` their weighted sum.

When no rule acting on an output fires (their total firing strength is zero), that output is
the mean of its range, as in MATLAB's ``evalfis`` ("No rules fired for Output k. Defuzzified
output value set to its mean range value").

Scalar evaluation is precompiled into plain-Python closures (no numpy per call);
:meth:`SugenoSystem.evaluate_array` is the vectorised numpy path for grids.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

MF_PARAMETER_COUNTS: dict[str, int] = {
    'gaussmf': 2,
    'gauss2mf': 4,
    'trimf': 3,
    'trapmf': 4,
    'gbellmf': 3,
}
"""Input membership function types and their MATLAB parameter vector lengths."""

OUTPUT_KINDS = ('constant', 'linear')
AND_METHODS = ('min', 'prod')
OR_METHODS = ('max', 'probor')
DEFUZZ_METHODS = ('wtaver', 'wtsum')
CONNECTIONS = ('and', 'or')


def _check_finite(owner: str, params: tuple[float, ...]) -> None:
    if not all(math.isfinite(p) for p in params):
        raise ValueError(f'{owner}: parameters must be finite, got {list(params)}')


@dataclass(frozen=True)
class MembershipFunction:
    """Input membership function with MATLAB parameter order.

    ``gaussmf [sigma c]``, ``gauss2mf [sigma1 c1 sigma2 c2]`` (flat top between ``c1`` and
    ``c2``), ``trimf [a b c]``, ``trapmf [a b c d]``, ``gbellmf [a b c]``.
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
        if self.kind == 'gaussmf' and p[0] <= 0:
            raise ValueError(f'{owner}: sigma must be > 0, got {p[0]}')
        if self.kind == 'gauss2mf' and (p[0] <= 0 or p[2] <= 0):
            raise ValueError(f'{owner}: sigma1 and sigma2 must be > 0, got {p[0]}, {p[2]}')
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
        if self.kind == 'gaussmf':
            k, c = -0.5 / (p[0] * p[0]), p[1]

            def gaussmf(x: float) -> float:
                d = x - c
                return exp(k * d * d)

            return gaussmf
        if self.kind == 'gauss2mf':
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
        if self.kind == 'trimf':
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
        if self.kind == 'trapmf':
            a, b, c, d = p

            def trapmf(x: float) -> float:
                if x < a or x > d:
                    return 0.0
                y1 = 1.0 if x >= b else (x - a) / (b - a)
                y2 = 1.0 if x <= c else (d - x) / (d - c)
                return y1 if y1 < y2 else y2

            return trapmf
        a, b, c = p

        def gbellmf(x: float) -> float:
            t = (x - c) / a
            return 1.0 / (1.0 + (t * t) ** b)

        return gbellmf

    def __call__(self, x: ArrayLike) -> NDArray[np.float64]:
        """Evaluate the membership function on an array (numpy path)."""
        x = np.asarray(x, dtype=float)
        p = self.params
        if self.kind == 'gaussmf':
            return np.exp(-((x - p[1]) ** 2) / (2.0 * p[0] ** 2))
        if self.kind == 'gauss2mf':
            left = np.where(x < p[1], np.exp(-((x - p[1]) ** 2) / (2.0 * p[0] ** 2)), 1.0)
            right = np.where(x > p[3], np.exp(-((x - p[3]) ** 2) / (2.0 * p[2] ** 2)), 1.0)
            return left * right
        if self.kind == 'trimf':
            a, b, c = p
            with np.errstate(divide='ignore', invalid='ignore'):
                rise = np.where((a < x) & (x < b), (x - a) / (b - a), 0.0)
                fall = np.where((b < x) & (x < c), (c - x) / (c - b), 0.0)
            return np.where(x == b, 1.0, rise + fall)
        if self.kind == 'trapmf':
            a, b, c, d = p
            with np.errstate(divide='ignore', invalid='ignore'):
                y1 = np.where(x >= b, 1.0, np.where(x < a, 0.0, (x - a) / (b - a)))
                y2 = np.where(x <= c, 1.0, np.where(x > d, 0.0, (d - x) / (d - c)))
            return np.minimum(y1, y2)
        a, b, c = p
        return 1.0 / (1.0 + (((x - c) / a) ** 2) ** b)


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
    """Fuzzy input: name, universe ``range`` (metadata, not a clamp) and membership functions."""

    name: str
    range: tuple[float, float]
    mfs: tuple[MembershipFunction, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, 'range', (float(self.range[0]), float(self.range[1])))
        object.__setattr__(self, 'mfs', tuple(self.mfs))
        _check_range(f'input {self.name!r}', self.range, len(self.mfs))


@dataclass(frozen=True)
class OutputVariable:
    """Fuzzy output: name, ``range`` (its mean is the no-rule-fired value) and functions."""

    name: str
    range: tuple[float, float]
    mfs: tuple[OutputFunction, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, 'range', (float(self.range[0]), float(self.range[1])))
        object.__setattr__(self, 'mfs', tuple(self.mfs))
        _check_range(f'output {self.name!r}', self.range, len(self.mfs))


def _check_range(owner: str, span: tuple[float, float], n_mfs: int) -> None:
    if not (math.isfinite(span[0]) and math.isfinite(span[1]) and span[0] < span[1]):
        raise ValueError(f'{owner}: range must be finite with min < max, got {list(span)}')
    if n_mfs == 0:
        raise ValueError(f'{owner}: needs at least one membership function')


@dataclass(frozen=True)
class Term:
    """Rule premise term ``input is mf`` (0-based indices), or ``input is not mf``."""

    input: int
    mf: int
    negated: bool = False


@dataclass(frozen=True)
class Rule:
    """Sugeno rule: premise terms joined by ``connection``; one output function per output.

    ``consequent[k]`` is the 0-based output function index of output ``k``, or ``None`` when
    the rule does not act on that output (MATLAB's 0).
    """

    antecedent: tuple[Term, ...]
    consequent: tuple[int | None, ...]
    weight: float = 1.0
    connection: str = 'and'

    def __post_init__(self) -> None:
        object.__setattr__(self, 'antecedent', tuple(self.antecedent))
        object.__setattr__(self, 'consequent', tuple(self.consequent))
        object.__setattr__(self, 'weight', float(self.weight))
        if not self.antecedent:
            raise ValueError('rule: needs at least one premise term')
        if not 0.0 <= self.weight <= 1.0:
            raise ValueError(f'rule: weight must be in [0, 1], got {self.weight}')
        if self.connection not in CONNECTIONS:
            raise ValueError(
                f'rule: connection must be one of {CONNECTIONS}, got {self.connection!r}'
            )


def _and_or(method: str) -> Callable[[float, float], float]:
    if method == 'min':
        return min
    if method == 'max':
        return max
    if method == 'prod':
        return lambda a, b: a * b
    return lambda a, b: a + b - a * b


@dataclass(frozen=True)
class SugenoSystem:
    """Sugeno fuzzy inference system (zero order: constant outputs, first order: linear)."""

    name: str
    inputs: tuple[InputVariable, ...]
    outputs: tuple[OutputVariable, ...]
    rules: tuple[Rule, ...]
    and_method: str = 'min'
    or_method: str = 'max'
    defuzz_method: str = 'wtaver'
    _kernel: Callable[[Sequence[float]], tuple[float, ...]] = field(
        init=False, repr=False, compare=False
    )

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
        if self.defuzz_method not in DEFUZZ_METHODS:
            raise ValueError(f'{owner}: defuzz_method must be one of {DEFUZZ_METHODS}')
        if not self.inputs or not self.outputs or not self.rules:
            raise ValueError(f'{owner}: needs at least one input, one output and one rule')
        n_in = len(self.inputs)
        for out in self.outputs:
            for fn in out.mfs:
                if fn.kind == 'linear' and len(fn.params) != n_in + 1:
                    raise ValueError(
                        f'{owner}: linear output function {fn.name!r} needs {n_in + 1} '
                        f'parameters (one per input and a constant), got {len(fn.params)}'
                    )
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

    def evaluate(self, x: Sequence[float]) -> tuple[float, ...]:
        """Return every output for the crisp inputs ``x`` (one float per input)."""
        if len(x) != len(self.inputs):
            raise ValueError(f'expected {len(self.inputs)} inputs, got {len(x)}')
        return self._kernel(x)

    def scalar(self, output: int = 0) -> Callable[[float], float]:
        """Return a fast evaluator ``f(x) -> float`` of one output of a one-input system.

        Zero-order systems whose rules each have one plain (not negated) term, the shape of
        the EHA controller, are compiled into a specialised closure.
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
        mfs = self.inputs[0].mfs
        fns: list[Callable[[float], float]] = []
        weights: list[float] = []
        values: list[float] = []
        for rule in self.rules:
            index = rule.consequent[output]
            if index is None:
                continue
            fns.append(mfs[rule.antecedent[0].mf].scalar())
            weights.append(rule.weight)
            values.append(self.outputs[output].mfs[index].params[0])
        terms = tuple(zip(fns, weights, values, strict=True))
        default = 0.5 * sum(self.outputs[output].range)
        wtaver = self.defuzz_method == 'wtaver'

        def evaluate1(x: float) -> float:
            num = 0.0
            den = 0.0
            for f, weight, value in terms:
                w = f(x) * weight
                num += w * value
                den += w
            if den == 0.0:
                return default
            return num / den if wtaver else num

        return evaluate1

    def firing_strengths(self, x: Sequence[float]) -> tuple[float, ...]:
        """Return each rule's firing strength (premise times weight) at crisp inputs ``x``."""
        w = self._firing_arrays([np.asarray(v, dtype=float) for v in x])
        return tuple(float(v) for v in w)

    def _firing_arrays(self, x: Sequence[NDArray[np.float64]]) -> list[NDArray[np.float64]]:
        if len(x) != len(self.inputs):
            raise ValueError(f'expected {len(self.inputs)} inputs, got {len(x)}')
        mu = [[mf(xi) for mf in var.mfs] for var, xi in zip(self.inputs, x, strict=True)]
        array_ops = {
            'min': np.minimum,
            'max': np.maximum,
            'prod': np.multiply,
            'probor': lambda a, b: a + b - a * b,
        }
        strengths = []
        for rule in self.rules:
            join = array_ops[self.and_method if rule.connection == 'and' else self.or_method]
            w = None
            for term in rule.antecedent:
                m = mu[term.input][term.mf]
                m = 1.0 - m if term.negated else m
                w = m if w is None else join(w, m)
            strengths.append(w * rule.weight)
        return strengths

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
