"""Draw and evaluate a fuzzy system: ``fis_view [FIS] [--out DIR] [--eval E]``.

Any loaded Sugeno or Mamdani system (``.fis`` or YAML). Without ``--eval`` (or with
``--out``) it writes three PNG files to DIR: the input sets (thesis Fig. 5.10), the output
functions (Fig. 5.11; Mamdani output sets over the output range) and the surface
(Fig. 5.14). Systems
with one input get a curve; with two or more a 3-D surface over the first two inputs, the
others held at the middle of their range. With ``--eval`` it prints each output as
``name=value`` and every rule's firing strength (the rule viewer, Fig. 5.13), and with
``--out`` also draws the rule viewer (for Mamdani systems each rule's implied output set
and the aggregated set with its defuzzified value). The x axes are symmetric-logarithmic
when an input's range exceeds its narrowest set a thousandfold (the EHA system), else
linear.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from .fis import config_path, load_system
from .fuzzy import FuzzySystem, InputVariable, MamdaniSystem, MembershipFunction, _array_norm

LOG_SPAN = 1000.0
"""Range / narrowest-set ratio above which an axis is drawn symmetric-logarithmic."""


def _width(mf: MembershipFunction) -> float:
    """Return the smallest positive width parameter of a membership function."""
    p = mf.params
    if mf.kind == 'gaussmf':
        widths = [abs(p[0])]
    elif mf.kind == 'gauss2mf':
        widths = [abs(p[0]), abs(p[2])]
    elif mf.kind == 'gbellmf':
        widths = [abs(p[0])]
    elif mf.kind == 'sigmf':
        widths = [1.0 / abs(p[0])] if p[0] else []
    elif mf.kind in ('dsigmf', 'psigmf'):
        widths = [1.0 / abs(a) for a in (p[0], p[2]) if a]
    elif mf.kind == 'pimf':
        widths = [b - a for a, b in ((p[0], p[1]), (p[2], p[3])) if b > a]
    else:
        widths = [b - a for a, b in zip(p, p[1:], strict=False) if b > a]
    return min(widths, default=np.inf)


def linear_threshold(var: InputVariable, xscale: str) -> float | None:
    """Return the symlog linear threshold for ``var``, or None for a linear axis."""
    if xscale == 'linear':
        return None
    narrowest = min((_width(mf) for mf in var.mfs), default=np.inf)
    low, high = var.range
    if not np.isfinite(narrowest):
        narrowest = (high - low) / LOG_SPAN
    if xscale == 'symlog' or (low >= 0.0 and high > 0.0 and high / narrowest > LOG_SPAN):
        return narrowest
    return None


def _grid(var: InputVariable, threshold: float | None, points: int = 1000) -> np.ndarray:
    low, high = var.range
    if high <= low:
        low, high = low - 0.5, high + 0.5
    if threshold is None or high <= threshold or low < 0.0:
        return np.linspace(low, high, points)
    start = max(low, 0.0)
    return np.unique(np.concatenate([
        np.linspace(start, threshold, points // 5), np.geomspace(threshold, high, points),
    ]))


def _set_scale(ax: Axes, threshold: float | None) -> None:
    if threshold is not None:
        ax.set_xscale('symlog', linthresh=threshold)


def _rule_text(system: FuzzySystem, number: int) -> str:
    rule = system.rules[number]
    join = f' {rule.connection} '
    premise = join.join(
        f'{system.inputs[t.input].name} is {"not " if t.negated else ""}'
        f'{system.inputs[t.input].mfs[t.mf].name}'
        for t in rule.antecedent
    )
    conclusion = ', '.join(
        f'{out.name} is {out.mfs[i].name}'
        for out, i in zip(system.outputs, rule.consequent, strict=True) if i is not None
    )
    return f'if {premise} then {conclusion}'


def _mid(system: FuzzySystem) -> list[float]:
    return [0.5 * (v.range[0] + v.range[1]) for v in system.inputs]


def draw_inputs(system: FuzzySystem, path: Path, xscale: str) -> None:
    """Draw the membership functions of every input."""
    fig = Figure(figsize=(7, 2.6 * len(system.inputs)), layout='constrained')
    for k, var in enumerate(system.inputs):
        ax = fig.add_subplot(len(system.inputs), 1, k + 1)
        threshold = linear_threshold(var, xscale)
        x = _grid(var, threshold)
        for mf in var.mfs:
            ax.plot(x, mf(x), label=f'{mf.name} ({mf.kind})')
        _set_scale(ax, threshold)
        ax.set(xlabel=var.name, ylabel='membership', ylim=(-0.02, 1.05))
        ax.legend(fontsize='small')
        ax.grid(alpha=0.3)
    fig.suptitle(f'{system.name}: input membership functions')
    fig.savefig(path, dpi=100)


def draw_outputs(system: FuzzySystem, path: Path, xscale: str) -> None:
    """Draw the output functions: singletons for constants, lines along the first input."""
    fig = Figure(figsize=(7, 2.6 * len(system.outputs)), layout='constrained')
    first = system.inputs[0]
    threshold = linear_threshold(first, xscale)
    x = _grid(first, threshold)
    for k, out in enumerate(system.outputs):
        ax = fig.add_subplot(len(system.outputs), 1, k + 1)
        constants = [fn for fn in out.mfs if fn.kind == 'constant']
        if isinstance(system, MamdaniSystem):
            grid = np.linspace(*out.range, 1000)
            for fn in out.mfs:
                ax.plot(grid, fn(grid), label=f'{fn.name} ({fn.kind})')
            ax.set(xlabel=out.name, ylabel='membership', ylim=(-0.02, 1.05))
            ax.legend(fontsize='small')
        elif len(constants) == len(out.mfs):
            for fn in constants:
                ax.vlines(fn.params[0], 0.0, 1.0, linewidth=3)
                ax.annotate(f'{fn.name}\n{fn.params[0]:g}', (fn.params[0], 1.0),
                            ha='center', va='bottom', fontsize='small')
            ax.set(xlabel=out.name, ylabel='singleton', ylim=(0, 1.3), xlim=_padded(out.range))
        else:
            inputs = np.tile(np.array(_mid(system))[:, None], (1, x.size))
            inputs[0] = x
            names = [v.name for v in system.inputs]
            for fn in out.mfs:
                if fn.kind == 'function':
                    f = fn.compiled(names)
                    value = np.array([f(column) for column in inputs.T.tolist()])
                else:
                    value = fn.params[-1] + (np.dot(fn.params[:-1], inputs)
                                             if fn.kind == 'linear' else 0.0)
                ax.plot(x, np.broadcast_to(value, x.shape), label=f'{fn.name} ({fn.kind})')
            _set_scale(ax, threshold)
            ax.set(xlabel=f'{first.name} (other inputs at mid-range)', ylabel=out.name)
            ax.legend(fontsize='small')
        ax.grid(alpha=0.3)
    fig.suptitle(f'{system.name}: output functions')
    fig.savefig(path, dpi=100)


def _padded(span: tuple[float, float]) -> tuple[float, float]:
    margin = 0.1 * (span[1] - span[0]) or 0.5
    return span[0] - margin, span[1] + margin


def draw_surface(system: FuzzySystem, path: Path, xscale: str) -> None:
    """Draw output 1 over input 1 (curve) or inputs 1 and 2 (surface, others mid-range)."""
    out = system.outputs[0]
    first = system.inputs[0]
    threshold = linear_threshold(first, xscale)
    if len(system.inputs) == 1:
        fig = Figure(figsize=(7, 4), layout='constrained')
        ax = fig.add_subplot()
        x = _grid(first, threshold)
        ax.plot(x, system.evaluate_array([x]))
        _set_scale(ax, threshold)
        ax.set(xlabel=first.name, ylabel=out.name)
        ax.grid(alpha=0.3)
    else:
        fig = Figure(figsize=(7, 5.5), layout='constrained')
        ax = fig.add_subplot(projection='3d')
        second = system.inputs[1]
        x1, x2 = np.meshgrid(np.linspace(*first.range, 60), np.linspace(*second.range, 60))
        inputs: list[np.ndarray | float] = [x1, x2, *_mid(system)[2:]]
        ax.plot_surface(x1, x2, system.evaluate_array(inputs), cmap='viridis')
        ax.set(xlabel=first.name, ylabel=second.name, zlabel=out.name)
    fig.suptitle(f'{system.name}: {out.name} surface')
    fig.savefig(path, dpi=100)


def draw_rules(system: FuzzySystem, x: Sequence[float], path: Path, xscale: str) -> None:
    """Draw the rule viewer (Fig. 5.13) at ``x``.

    Per rule, each term's set is shaded up to its degree at ``x`` and the output function is
    drawn up to the rule's firing strength.
    """
    strengths = system.firing_strengths(x)
    outputs = system.evaluate(x)
    n_rules, n_in = len(system.rules), len(system.inputs)
    fig = Figure(figsize=(3 * (n_in + 1), 1.1 * n_rules + 1), layout='constrained')
    axes = fig.subplots(n_rules, n_in + 1, squeeze=False, sharex='col')
    for r, rule in enumerate(system.rules):
        for k, var in enumerate(system.inputs):
            ax = axes[r][k]
            terms = [t for t in rule.antecedent if t.input == k]
            threshold = linear_threshold(var, xscale)
            grid = _grid(var, threshold, 400)
            for term in terms:
                mu = var.mfs[term.mf](np.append(grid, x[k]))
                mu = 1.0 - mu if term.negated else mu
                ax.plot(grid, mu[:-1], color='C0')
                ax.fill_between(grid, np.minimum(mu[:-1], mu[-1]), alpha=0.4, color='C1')
            ax.axvline(x[k], color='C3')
            _set_scale(ax, threshold)
            ax.set(ylim=(0, 1.05), yticks=[])
            if r == n_rules - 1:
                ax.set_xlabel(f'{var.name} = {x[k]:g}')
        ax = axes[r][n_in]
        index = rule.consequent[0]
        out = system.outputs[0]
        if isinstance(system, MamdaniSystem):
            grid = system.output_grid()
            row = system.rule_sets()[r]
            implied = _array_norm(system.imp_method)(row, strengths[r])
            ax.plot(grid, row, color='0.7')
            ax.fill_between(grid, implied, alpha=0.5, color='C1')
        elif index is not None:
            value = out.mfs[index]
            if value.kind == 'function':
                z = value.compiled([v.name for v in system.inputs])(list(x))
            else:
                z = value.params[-1] + (float(np.dot(value.params[:-1], x))
                                        if value.kind == 'linear' else 0.0)
            ax.vlines(z, 0.0, 1.0, color='0.7', linewidth=3)
            ax.vlines(z, 0.0, strengths[r], color='C1', linewidth=3)
        ax.axvline(outputs[0], color='C3')
        if isinstance(system, MamdaniSystem) and r == n_rules - 1:
            ax.plot(system.output_grid(), system.aggregate(x), color='C3', linewidth=1)
        ax.set(xlim=_padded(out.range), ylim=(0, 1.05), yticks=[])
        ax.set_title(f'rule {r + 1}: {strengths[r]:.3g}', fontsize='small')
        if r == n_rules - 1:
            ax.set_xlabel(f'{out.name} = {outputs[0]:g}')
    fig.suptitle(f'{system.name}: rule viewer')
    fig.savefig(path, dpi=100)


def evaluation_report(system: FuzzySystem, x: Sequence[float]) -> str:
    """Return the outputs as ``name=value`` and each rule's firing strength, one per line."""
    lines = [f'{out.name}={value:.9g}'
             for out, value in zip(system.outputs, system.evaluate(x), strict=True)]
    lines += [
        f'rule {r + 1}: {_rule_text(system, r)}: firing={w:.9g}'
        for r, w in enumerate(system.firing_strengths(x))
    ]
    return '\n'.join(lines)


def crisp_inputs(text: str) -> list[float]:
    """Parse ``--eval``: comma-separated finite numbers (argparse refuses anything else)."""
    try:
        values = [float(v) for v in text.split(',')]
    except ValueError:
        msg = f'not a list of numbers: {text!r}'
        raise argparse.ArgumentTypeError(msg) from None
    if not all(math.isfinite(v) for v in values):
        msg = f'inputs must be finite numbers, got {text!r}'
        raise argparse.ArgumentTypeError(msg)
    return values


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``fis_view`` command line; 0, 1 when the system cannot be read, 2 on bad use."""
    parser = argparse.ArgumentParser(prog='fis_view', description=__doc__.splitlines()[0])
    parser.add_argument('fis', nargs='?', help='.fis or .yaml file (default: shipped EHA FIS)')
    parser.add_argument('--out', type=Path, help='directory for the PNG files (default: .)')
    parser.add_argument('--eval', metavar='E', type=crisp_inputs,
                        help='comma-separated crisp inputs within the inputs\' ranges, '
                             'e.g. 57.4e-6')
    parser.add_argument('--xscale', choices=('auto', 'linear', 'symlog'), default='auto',
                        help='x axis scale of input plots (default: auto)')
    args = parser.parse_args(argv)
    try:
        path = Path(args.fis) if args.fis else config_path()
        system = load_system(path)
    except (OSError, ValueError) as error:
        print(f'fis_view: error: {error}', file=sys.stderr)
        return 1
    x: list[float] | None = args.eval
    if x is not None:
        if len(x) != len(system.inputs):
            parser.error(f'--eval needs {len(system.inputs)} values for {system.name!r}, '
                         f'got {len(x)}')
        for value, variable in zip(x, system.inputs, strict=True):
            low, high = variable.range
            if not low <= value <= high:
                parser.error(f'--eval: {variable.name}={value:g} outside its range '
                             f'[{low:g}, {high:g}]')
        print(evaluation_report(system, x))
    if x is None or args.out is not None:
        out = args.out or Path('.')
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            reason = ('not a directory' if isinstance(error, FileExistsError | NotADirectoryError)
                      else error.strerror)
            print(f'fis_view: error: --out {out}: {reason}', file=sys.stderr)
            return 2
        stem = re.sub(r'[^A-Za-z0-9_.-]', '_', system.name) or 'fis'
        written = [out / f'{stem}_{kind}.png' for kind in ('inputs', 'outputs', 'surface')]
        draw_inputs(system, written[0], args.xscale)
        draw_outputs(system, written[1], args.xscale)
        draw_surface(system, written[2], args.xscale)
        if x is not None:
            written.append(out / f'{stem}_rules.png')
            draw_rules(system, x, written[-1], args.xscale)
        for file in written:
            print(f'wrote {file}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
