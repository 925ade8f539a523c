"""Time fuzzy inference: this package's engine against pyfuzzylite and scikit-fuzzy.

Two systems: the thesis's one-input EHA system (shipped ``config/eha_fuzzy.fis``, or
``--fis``) and a two-input, nine-rule Mamdani system (:func:`mamdani_benchmark_system`).
Each engine evaluates the same system at the same inputs in the same run, batches
interleaved: on our side the compiled evaluator (:meth:`FuzzySystem.evaluator`); pyfuzzylite
a twin ``fuzzylite.Engine`` built in code (:func:`fuzzylite_engine`); scikit-fuzzy its
membership functions and ``defuzz`` with the inference written in numpy, as a scikit-fuzzy
user would write it (:func:`skfuzzy_evaluator`; scikit-fuzzy has no Sugeno inference). A
sample is the mean time per call over one batch; median and 99th percentile are over the
samples (an engine above ``SLOW_US`` per call gets a tenth of them); ratio is the engine's
median over ours; max_diff the largest output difference over the first batch. The last line
is machine-readable. pyfuzzylite is a test dependency: without it its
columns are skipped.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import skfuzzy

from .fis import config_path, load_system
from .fuzzy import (
    MAXIMUM_TIE,
    NUM_SAMPLE_POINTS,
    FuzzySystem,
    InputVariable,
    MamdaniSystem,
    MembershipFunction,
    OutputFunction,
    OutputVariable,
    Rule,
    SugenoSystem,
    Term,
)

Evaluator = Callable[..., float]


def skfuzzy_mf(mf: MembershipFunction) -> Callable[[np.ndarray], np.ndarray]:
    """Return scikit-fuzzy's membership function for ``mf`` (MATLAB parameter order)."""
    p = mf.params
    kind = mf.kind
    if kind == 'gaussmf':
        return lambda x: skfuzzy.gaussmf(x, p[1], p[0])
    if kind == 'gauss2mf':
        return lambda x: skfuzzy.gauss2mf(x, p[1], p[0], p[3], p[2])
    if kind == 'trimf':
        return lambda x: skfuzzy.trimf(x, list(p))
    if kind == 'trapmf':
        return lambda x: skfuzzy.trapmf(x, list(p))
    if kind == 'gbellmf':
        return lambda x: skfuzzy.gbellmf(x, p[0], p[1], p[2])
    if kind == 'sigmf':
        return lambda x: skfuzzy.sigmf(x, p[1], p[0])
    if kind == 'dsigmf':  # scikit-fuzzy's difference is signed; MATLAB's is its magnitude
        return lambda x: np.abs(skfuzzy.dsigmf(x, p[1], p[0], p[3], p[2]))
    if kind == 'psigmf':
        return lambda x: skfuzzy.psigmf(x, p[1], p[0], p[3], p[2])
    if kind == 'smf':
        return lambda x: skfuzzy.smf(x, p[0], p[1])
    if kind == 'zmf':
        return lambda x: skfuzzy.zmf(x, p[0], p[1])
    return lambda x: skfuzzy.pimf(x, p[0], p[1], p[2], p[3])


def _skfuzzy_one_input(system: SugenoSystem) -> Evaluator | None:
    """Return the evaluator for the thesis shape: one input, constants, one term a rule."""
    if len(system.inputs) != 1 or system.order != 0:
        return None
    rules = [r for r in system.rules if r.consequent[0] is not None]
    if any(len(r.antecedent) != 1 or r.antecedent[0].negated for r in rules):
        return None
    mfs = [skfuzzy_mf(mf) for mf in system.inputs[0].mfs]
    index = [r.antecedent[0].mf for r in rules]
    weights = np.array([r.weight for r in rules])
    values = np.array([system.outputs[0].mfs[r.consequent[0]].params[0] for r in rules])
    default = 0.5 * sum(system.outputs[0].range)
    wtaver = system.defuzz_method == 'wtaver'

    def evaluate(x: float) -> float:
        xs = np.array([x])
        mu = np.array([mf(xs)[0] for mf in mfs])
        w = mu[index] * weights
        total = w.sum()
        if total == 0.0:
            return default
        return float(w @ values / total) if wtaver else float(w @ values)

    return evaluate


def skfuzzy_evaluator(system: FuzzySystem, output: int = 0) -> Evaluator:
    """Return ``f(x1, ..., xn)`` evaluating one output with scikit-fuzzy's functions.

    Memberships from ``skfuzzy.membership``, AND/OR as ``np.fmin``/``np.fmax`` (or product
    and probabilistic sum), Mamdani sets on ``linspace(lo, hi, 101)`` and ``skfuzzy.defuzz``
    (which integrates the piecewise-linear set; MATLAB sums the samples).
    """
    if isinstance(system, SugenoSystem):
        special = _skfuzzy_one_input(system)
        if special is not None and output == 0:
            return special
    mfs = [[skfuzzy_mf(mf) for mf in var.mfs] for var in system.inputs]
    ops: dict[str, Callable[[Any, Any], Any]] = {
        'min': np.fmin, 'max': np.fmax, 'prod': np.multiply,
        'probor': lambda a, b: a + b - a * b,
    }
    and_op, or_op = ops[system.and_method], ops[system.or_method]
    out = system.outputs[output]
    default = 0.5 * (out.range[0] + out.range[1])
    rules = [r for r in system.rules if r.consequent[output] is not None]

    def strengths(x: Sequence[float]) -> list[float]:
        mu = [[float(f(np.array([xi]))[0]) for f in fs] for fs, xi in zip(mfs, x, strict=True)]
        w = []
        for rule in rules:
            join = and_op if rule.connection == 'and' else or_op
            value = None
            for t in rule.antecedent:
                m = mu[t.input][t.mf]
                m = 1.0 - m if t.negated else m
                value = m if value is None else join(value, m)
            w.append(float(value) * rule.weight)
        return w

    if isinstance(system, SugenoSystem):
        wtaver = system.defuzz_method == 'wtaver'
        functions = [out.mfs[r.consequent[output]] for r in rules]

        def sugeno(*x: float) -> float:
            w = np.array(strengths(x))
            z = np.array([fn.params[-1] + float(np.dot(fn.params[:-1], x))
                          if fn.kind == 'linear' else fn.params[0] for fn in functions])
            total = w.sum()
            if total == 0.0:
                return default
            return float(w @ z / total) if wtaver else float(w @ z)

        return sugeno
    assert isinstance(system, MamdaniSystem)
    grid = np.linspace(out.range[0], out.range[1], NUM_SAMPLE_POINTS)
    sets = []
    for rule in rules:
        mu = skfuzzy_mf(out.mfs[rule.consequent[output]])(grid)
        sets.append(1.0 - mu if output in rule.negated_outputs else mu)
    imp = np.fmin if system.imp_method == 'min' else np.multiply
    agg = {'max': np.fmax, 'sum': np.add, 'probor': ops['probor']}[system.agg_method]

    def mamdani(*x: float) -> float:
        total = np.zeros_like(grid)
        for w, mu in zip(strengths(x), sets, strict=True):
            total = agg(total, imp(w, mu))
        if not total.sum() > 0.0:
            return default
        if system.defuzz_method in ('mom', 'som', 'lom'):
            # Grades tied in exact arithmetic stay tied (skfuzzy compares with ==).
            total = np.where(total >= total.max() - MAXIMUM_TIE, total.max(), total)
        return float(skfuzzy.defuzz(grid, total, system.defuzz_method))

    return mamdani


def fuzzylite_engine(system: FuzzySystem, resolution: int | None = None) -> Any:
    """Return a twin :class:`fuzzylite.Engine` of ``system``, built term by term in code.

    Variables are named ``in1``..., ``out1``..., sets ``m1``...; an output that no rule
    activates gets the middle of its range, as in MATLAB. pyfuzzylite's Mamdani
    defuzzifiers sample ``resolution`` midpoints of the output range; by default (None) a
    Mamdani output's range is widened by half a step each side and sampled at 101 midpoints,
    which are MATLAB's grid ``linspace(lo, hi, 101)``.
    """
    import fuzzylite as fl

    # pyfuzzylite compares floats with a tolerance (1e-5 by default): a rule firing below it
    # is dropped and near-equal maxima tie. MATLAB compares exactly.
    fl.lib.abs_tolerance = 0.0

    def term(mf: MembershipFunction | OutputFunction, name: str, engine: Any) -> Any:
        p = mf.params
        factories = {
            'trimf': lambda: fl.Triangle(name, *p),
            'trapmf': lambda: fl.Trapezoid(name, *p),
            'gaussmf': lambda: fl.Gaussian(name, p[1], p[0]),
            'gauss2mf': lambda: fl.GaussianProduct(name, p[1], p[0], p[3], p[2]),
            'gbellmf': lambda: fl.Bell(name, p[2], p[0], p[1]),
            'sigmf': lambda: fl.Sigmoid(name, p[1], p[0]),
            'dsigmf': lambda: fl.SigmoidDifference(name, p[1], p[0], p[2], p[3]),
            'psigmf': lambda: fl.SigmoidProduct(name, p[1], p[0], p[2], p[3]),
            'smf': lambda: fl.SShape(name, p[0], p[1]),
            'zmf': lambda: fl.ZShape(name, p[0], p[1]),
            'pimf': lambda: fl.PiShape(name, *p),
            'constant': lambda: fl.Constant(name, p[0]),
            'linear': lambda: fl.Linear(name, list(p), engine),
        }
        return factories[mf.kind]()

    if any(rule.negated_outputs for rule in system.rules):
        raise ValueError('pyfuzzylite applies NOT to a consequent\'s activation degree, MATLAB '
                         'to its set (1 - mf): no twin for negated consequents')
    engine = fl.Engine(name='twin')
    mamdani = isinstance(system, MamdaniSystem)
    for i, var in enumerate(system.inputs, start=1):
        engine.input_variables.append(fl.InputVariable(
            f'in{i}', minimum=var.range[0], maximum=var.range[1],
            terms=[term(mf, f'm{j}', engine) for j, mf in enumerate(var.mfs, start=1)]))
    for k, var in enumerate(system.outputs, start=1):
        low, high = var.range
        if mamdani and resolution is None:
            half = 0.5 * (high - low) / (NUM_SAMPLE_POINTS - 1)
            low, high = low - half, high + half
        if mamdani:
            defuzzifier = {
                'centroid': fl.Centroid, 'bisector': fl.Bisector, 'mom': fl.MeanOfMaximum,
                'som': fl.SmallestOfMaximum, 'lom': fl.LargestOfMaximum,
            }[system.defuzz_method](resolution or NUM_SAMPLE_POINTS)
            aggregation = {'max': fl.Maximum, 'sum': fl.UnboundedSum,
                           'probor': fl.AlgebraicSum}[system.agg_method]()
        else:
            defuzzifier = (fl.WeightedAverage() if system.defuzz_method == 'wtaver'
                           else fl.WeightedSum())
            aggregation = None
        engine.output_variables.append(fl.OutputVariable(
            f'out{k}', minimum=low, maximum=high,
            default_value=0.5 * (var.range[0] + var.range[1]), aggregation=aggregation,
            defuzzifier=defuzzifier,
            terms=[term(mf, f'm{j}', engine) for j, mf in enumerate(var.mfs, start=1)]))
    norms = {'min': fl.Minimum, 'prod': fl.AlgebraicProduct, 'max': fl.Maximum,
             'probor': fl.AlgebraicSum}
    block = fl.RuleBlock(
        conjunction=norms[system.and_method](), disjunction=norms[system.or_method](),
        implication=(fl.Minimum() if system.imp_method == 'min' else fl.AlgebraicProduct())
        if mamdani else None,
        activation=fl.General())
    engine.rule_blocks.append(block)
    for rule in system.rules:
        joiner = ' and ' if rule.connection == 'and' else ' or '
        premise = joiner.join(
            f'in{t.input + 1} is {"not " if t.negated else ""}m{t.mf + 1}'
            for t in rule.antecedent)
        conclusion = ' and '.join(
            f'out{k + 1} is m{index + 1}'
            for k, index in enumerate(rule.consequent) if index is not None)
        if not conclusion:
            continue
        block.rules.append(fl.Rule.create(
            f'if {premise} then {conclusion} with {rule.weight!r}', engine))
    return engine


def fuzzylite_evaluator(system: FuzzySystem, output: int = 0,
                        resolution: int | None = None) -> Evaluator:
    """Return ``f(x1, ..., xn)`` evaluating one output with a pyfuzzylite twin engine."""
    engine = fuzzylite_engine(system, resolution)
    inputs = engine.input_variables
    target = engine.output_variables[output]

    def evaluate(*x: float) -> float:
        for variable, value in zip(inputs, x, strict=True):
            variable.value = value
        engine.process()
        return float(np.asarray(target.value).reshape(-1)[0])

    return evaluate


def mamdani_benchmark_system() -> MamdaniSystem:
    """Two inputs of three triangles each, nine AND rules, min/max, centroid."""

    def triangles(lo: float, hi: float) -> tuple[MembershipFunction, ...]:
        mid = 0.5 * (lo + hi)
        return (MembershipFunction('low', 'trimf', (lo - (mid - lo), lo, mid)),
                MembershipFunction('mid', 'trimf', (lo, mid, hi)),
                MembershipFunction('high', 'trimf', (mid, hi, hi + (hi - mid))))

    e = InputVariable('error', (-1.0, 1.0), triangles(-1.0, 1.0))
    de = InputVariable('rate', (-1.0, 1.0), triangles(-1.0, 1.0))
    u = OutputVariable('u', (-1.0, 1.0), (
        MembershipFunction('nb', 'trimf', (-1.5, -1.0, -0.5)),
        MembershipFunction('ns', 'trimf', (-1.0, -0.5, 0.0)),
        MembershipFunction('z', 'trimf', (-0.5, 0.0, 0.5)),
        MembershipFunction('ps', 'trimf', (0.0, 0.5, 1.0)),
        MembershipFunction('pb', 'trimf', (0.5, 1.0, 1.5)),
    ))
    rules = tuple(
        Rule((Term(0, i), Term(1, j)), (i + j,)) for i in range(3) for j in range(3)
    )
    return MamdaniSystem('pd_mamdani', (e, de), (u,), rules)


SLOW_US = 200.0
"""Per-call time above which an engine is sampled less (pyfuzzylite's Mamdani: ~10 ms)."""


def _time_batch(f: Evaluator, inputs: Sequence[Sequence[float]]) -> float:
    start = time.perf_counter_ns()
    for x in inputs:
        f(*x)
    return (time.perf_counter_ns() - start) / len(inputs) / 1000.0


def _inputs(system: FuzzySystem, rng: np.random.Generator, shape: tuple[int, int],
            log: bool) -> list[list[tuple[float, ...]]]:
    columns = []
    for var in system.inputs:
        low, high = var.range
        if log and low >= 0.0:
            columns.append(np.exp(rng.uniform(np.log(high * 1e-6), np.log(high), size=shape)))
        else:
            columns.append(rng.uniform(low, high, size=shape))
    stacked = np.stack(columns, axis=-1)
    return [[tuple(float(v) for v in point) for point in batch] for batch in stacked]


def benchmark(system: FuzzySystem, batches: int, batch: int, log_inputs: bool = False
              ) -> dict[str, Any]:
    """Time every available engine on ``system``; return medians, p99s and differences."""
    engines: dict[str, Evaluator] = {'eha_controller': system.evaluator()}
    try:
        engines['pyfuzzylite'] = fuzzylite_evaluator(system)
    except ImportError:
        pass
    engines['scikit-fuzzy'] = skfuzzy_evaluator(system)
    rng = np.random.default_rng(0)
    inputs = _inputs(system, rng, (batches, batch), log_inputs)
    ours = engines['eha_controller']
    difference = {name: max(abs(ours(*x) - f(*x)) for x in inputs[0])
                  for name, f in engines.items()}
    for f in engines.values():
        _time_batch(f, inputs[0])
    warm = {name: _time_batch(f, inputs[0]) for name, f in engines.items()}
    # An engine slower than SLOW_US per call gets a tenth of the samples (at least 20).
    limit = {name: batches if warm[name] < SLOW_US else max(20, batches // 10)
             for name in engines}
    samples: dict[str, list[float]] = {name: [] for name in engines}
    for chunk in inputs:
        for name, f in engines.items():
            if len(samples[name]) < limit[name]:
                samples[name].append(_time_batch(f, chunk))
    return {
        'samples': {name: len(s) for name, s in samples.items()},
        'median': {name: float(np.median(s)) for name, s in samples.items()},
        'p99': {name: float(np.percentile(s, 99)) for name, s in samples.items()},
        'difference': difference,
    }


def _report(title: str, result: dict[str, Any]) -> None:
    median, p99 = result['median'], result['p99']
    print(title)
    print(f'{"engine":16s} {"median_us":>10s} {"p99_us":>10s} {"ratio":>8s} {"max_diff":>10s} '
          f'{"samples":>8s}')
    ours = median['eha_controller']
    for name in median:
        print(f'{name:16s} {median[name]:10.3f} {p99[name]:10.3f} {median[name] / ours:8.1f} '
              f'{result["difference"][name]:10.3g} {result["samples"][name]:8d}')


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(prog='fuzzy_benchmark', description=__doc__.splitlines()[0])
    parser.add_argument('--fis', type=Path, help='system file (default: shipped EHA FIS)')
    parser.add_argument('--batches', type=int, default=400, help='samples per engine')
    parser.add_argument('--batch', type=int, default=50, help='calls per sample')
    args = parser.parse_args(argv)
    path = args.fis or config_path()
    system = load_system(path)
    thesis = benchmark(system, args.batches, args.batch, log_inputs=True)
    print(f'{args.batches} samples of {args.batch} calls per engine; ratio = engine median / '
          'eha_controller median; max_diff over the first batch')
    _report(f'system {system.name} from {path} ({system.kind}, {len(system.inputs)} input(s), '
            f'{len(system.rules)} rules; inputs log-uniform over the range)', thesis)
    mamdani_system = mamdani_benchmark_system()
    mamdani = benchmark(mamdani_system, args.batches, args.batch)
    _report(f'system {mamdani_system.name} (mamdani, 2 inputs, 9 rules, min/max, centroid on '
            '101 points; inputs uniform)', mamdani)
    line = [f'fuzzy_eval_median_us={thesis["median"]["eha_controller"]:.3f}',
            f'skfuzzy_median_us={thesis["median"]["scikit-fuzzy"]:.3f}',
            f'mamdani_eval_median_us={mamdani["median"]["eha_controller"]:.3f}',
            f'mamdani_skfuzzy_median_us={mamdani["median"]["scikit-fuzzy"]:.3f}']
    if 'pyfuzzylite' in thesis['median']:
        line[2:2] = [f'fuzzylite_median_us={thesis["median"]["pyfuzzylite"]:.3f}']
        line.append(f'mamdani_fuzzylite_median_us={mamdani["median"]["pyfuzzylite"]:.3f}')
    print(' '.join(line))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
