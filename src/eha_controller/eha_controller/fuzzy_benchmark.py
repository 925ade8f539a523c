"""Time one evaluation of the EHA fuzzy system: this package's engine against scikit-fuzzy.

Both evaluate the same system at the same inputs in the same run, batches interleaved:
:meth:`SugenoSystem.scalar` on one side; on the other, the memberships from
``skfuzzy.membership`` and the Sugeno weighted average (Eq. 5.7) in numpy, as a
scikit-fuzzy user would write it (scikit-fuzzy has no Sugeno inference of its own). A
sample is the mean time per call over one batch; median and 99th percentile are over the
samples. The last line is machine-readable.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import skfuzzy

from .fis import config_path, load_system
from .fuzzy import MembershipFunction, SugenoSystem


def _skfuzzy_mf(mf: MembershipFunction) -> Callable[[np.ndarray], np.ndarray]:
    p = mf.params
    if mf.kind == 'gaussmf':
        return lambda x: skfuzzy.gaussmf(x, p[1], p[0])
    if mf.kind == 'gauss2mf':
        return lambda x: skfuzzy.gauss2mf(x, p[1], p[0], p[3], p[2])
    if mf.kind == 'trimf':
        return lambda x: skfuzzy.trimf(x, list(p))
    if mf.kind == 'trapmf':
        return lambda x: skfuzzy.trapmf(x, list(p))
    return lambda x: skfuzzy.gbellmf(x, p[0], p[1], p[2])


def skfuzzy_evaluator(system: SugenoSystem) -> Callable[[float], float]:
    """Return ``f(x)`` evaluating a one-input zero-order system with scikit-fuzzy."""
    if len(system.inputs) != 1 or system.order != 0:
        raise ValueError('the scikit-fuzzy evaluator handles one-input zero-order systems')
    mfs = [_skfuzzy_mf(mf) for mf in system.inputs[0].mfs]
    rules = [r for r in system.rules if r.consequent[0] is not None]
    if any(len(r.antecedent) != 1 or r.antecedent[0].negated for r in rules):
        raise ValueError('the scikit-fuzzy evaluator handles single plain-term rules')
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


def _time_batch(f: Callable[[float], float], inputs: Sequence[float]) -> float:
    start = time.perf_counter_ns()
    for x in inputs:
        f(x)
    return (time.perf_counter_ns() - start) / len(inputs) / 1000.0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(prog='fuzzy_benchmark', description=__doc__.splitlines()[0])
    parser.add_argument('--fis', type=Path, help='system file (default: shipped EHA FIS)')
    parser.add_argument('--batches', type=int, default=400, help='samples per engine')
    parser.add_argument('--batch', type=int, default=50, help='calls per sample')
    args = parser.parse_args(argv)
    path = args.fis or config_path()
    system = load_system(path)
    engines = {'eha_controller': system.scalar(), 'scikit-fuzzy': skfuzzy_evaluator(system)}
    rng = np.random.default_rng(0)
    high = system.inputs[0].range[1]
    inputs = np.exp(rng.uniform(np.log(high * 1e-6), np.log(high),
                                size=(args.batches, args.batch))).tolist()
    difference = max(abs(engines['eha_controller'](x) - engines['scikit-fuzzy'](x))
                     for x in inputs[0])
    for f in engines.values():
        for x in inputs[0]:
            f(x)
    samples: dict[str, list[float]] = {name: [] for name in engines}
    for batch in inputs:
        for name, f in engines.items():
            samples[name].append(_time_batch(f, batch))
    median = {name: float(np.median(s)) for name, s in samples.items()}
    p99 = {name: float(np.percentile(s, 99)) for name, s in samples.items()}
    print(f'system {system.name} from {path}')
    print(f'{args.batches} samples of {args.batch} calls per engine, inputs log-uniform in '
          f'[{high * 1e-6:g}, {high:g}]; max |difference| {difference:.3g}')
    print(f'{"engine":16s} {"median_us":>10s} {"p99_us":>10s}')
    for name in engines:
        print(f'{name:16s} {median[name]:10.3f} {p99[name]:10.3f}')
    print(f'ratio scikit-fuzzy / eha_controller: median '
          f'{median["scikit-fuzzy"] / median["eha_controller"]:.1f}, '
          f'p99 {p99["scikit-fuzzy"] / p99["eha_controller"]:.1f}')
    print(f'fuzzy_eval_median_us={median["eha_controller"]:.3f} '
          f'skfuzzy_median_us={median["scikit-fuzzy"]:.3f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
