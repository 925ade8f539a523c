"""robustness: scenarios over the simulator's parameter uncertainty (Monte Carlo).

Each draw scales the load's friction (Coulomb and breakaway together), the leakage (the
pump's cross-port and the actuator's), the bulk modulus and the pressure transducer's noise
by independent uniform factors in ``1 +- spread`` (default 30 %); every scenario of the file
(default ``config/scenarios/beyond.yaml``) runs once per draw and controller (and controller
variant) with the draw's seed. Writes ``robustness.json`` (every run and each distribution),
``robustness.md`` (the distribution table) and ``robustness.png`` (histograms of the
errors)::

    robustness --draws 100 --out runs/robustness
    robustness --draws 100 --scenario spring_step_3cm --controller load_compensated
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import as_completed
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from eha_sim.batch.runner import simulate
from eha_sim.campaign import arguments
from eha_sim.campaign.analysis import run_metrics
from eha_sim.campaign.pool import default_jobs, process_pool
from eha_sim.campaign.scenarios import Scenario, config_path, load_scenarios, variant_name
from eha_sim.plant.model import PlantParameters, default_parameters

UNCERTAIN: dict[str, tuple[str, ...]] = {
    'friction': ('coulomb_friction', 'static_friction'),
    'leakage': ('cross_port_leakage', 'leakage'),
    'bulk_modulus': ('bulk_modulus',),
    'transducer_noise': ('pressure_noise',),
}
"""Uncertain quantities and the plant parameters each one scales."""
DEFAULT_SPREAD = 0.3
"""Relative half-width of every factor's uniform distribution (+-30 %)."""
DEFAULT_CONTROLLERS = ('load_compensated', 'switched_gain', 'fuzzy')
"""Controllers run by default: the new law and the thesis's best two under load."""
PERCENTILE = 95.0
"""The upper percentile of the distribution table."""


def default_scenarios_path() -> Path:
    """Return the shipped beyond-the-thesis scenarios, ``config/scenarios/beyond.yaml``."""
    return config_path('scenarios/beyond.yaml')


def draw_factors(seed: int, spread: float = DEFAULT_SPREAD) -> dict[str, float]:
    """Return one draw's factor per uncertain quantity, uniform in ``[1 - spread, 1 + spread]``.

    The draw depends on ``seed`` alone (its own stream, not the plant's).
    """
    if not 0.0 <= spread < 1.0:
        raise ValueError(f'spread must lie in [0, 1), got {spread!r}')
    rng = np.random.default_rng([seed, 0x726f62])
    return {name: float(rng.uniform(1.0 - spread, 1.0 + spread)) for name in UNCERTAIN}


def perturbed(base: PlantParameters, factors: Mapping[str, float]) -> PlantParameters:
    """Return ``base`` with each uncertain quantity's parameters scaled by its factor."""
    unknown = sorted(set(factors) - set(UNCERTAIN))
    if unknown:
        raise ValueError(f'unknown uncertain quantity(ies): {", ".join(unknown)}')
    changes = {field: getattr(base, field) * factor
               for name, factor in factors.items() for field in UNCERTAIN[name]}
    return replace(base, **changes)


@dataclass(frozen=True)
class RobustnessTask:
    """One run: a scenario, a controller with its parameters, and a draw."""

    scenario: str
    controller: str
    draw: int
    seed: int
    parameters: Mapping[str, Any]

    @property
    def variant(self) -> str:
        """The run's name in the tables, as ``experiment`` names its bags: ``variant_name``."""
        return variant_name(self.controller, dict(self.parameters))


def run_task(task: RobustnessTask, scenarios_path: str, spread: float) -> dict[str, Any]:
    """Simulate one task on its draw's plant; return its factors and metrics (SI)."""
    scenario = load_scenarios(scenarios_path)[task.scenario]
    factors = draw_factors(task.seed, spread)
    record = simulate(scenario, task.controller, task.seed, dict(task.parameters),
                      perturbed(default_parameters(), factors))
    metrics = run_metrics(scenario.metrics, scenario.make_reference(), record.time,
                          record.control['position'], record.control['reference'])
    return {'scenario': task.scenario, 'controller': task.variant, 'draw': task.draw,
            'seed': task.seed, 'factors': factors, 'metrics': metrics,
            'wall_time': record.wall_time}


def plan_tasks(scenarios: Mapping[str, Scenario], draws: int, first_seed: int,
               controllers: Sequence[str]) -> list[RobustnessTask]:
    """Return every (scenario, selected controller's run, draw) of the campaign, draw by draw.

    A controller's runs are the scenario's (``Scenario.runs``): its ``controller_variants``
    beside it.
    """
    return [RobustnessTask(name, controller, draw, first_seed + draw, parameters)
            for draw in range(draws) for name, scenario in scenarios.items()
            for controller, parameters in scenario.runs() if controller in controllers]


def distribution(values: Iterable[float]) -> dict[str, float]:
    """Return mean, median, the 95th percentile and the largest of ``values``."""
    data = np.asarray([v for v in values if np.isfinite(v)], dtype=float)
    if data.size == 0:
        return {'n': 0}
    return {'n': int(data.size), 'mean': float(data.mean()), 'median': float(np.median(data)),
            'p95': float(np.percentile(data, PERCENTILE)), 'max': float(data.max())}


def summarise(results: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, dict[str, float]]]:
    """Return the error distribution [nm] per scenario and controller."""
    errors: dict[str, dict[str, list[float]]] = {}
    for result in results:
        errors.setdefault(result['scenario'], {}).setdefault(result['controller'], []).append(
            result['metrics'].get('error', float('nan')) * 1e9)
    return {scenario: {controller: distribution(values)
                       for controller, values in by_controller.items()}
            for scenario, by_controller in errors.items()}


def markdown(summary: Mapping[str, Mapping[str, Mapping[str, float]]], draws: int,
             spread: float) -> str:
    """Return the distribution table as Markdown."""
    lines = ['# Robustness over the parameter uncertainty', '',
             f'{draws} draws; friction, leakage, bulk modulus and transducer noise each '
             f'scaled by a uniform factor in 1 +- {spread:g}. Errors in nm (a scenario\'s '
             'metric: steady-state error of a step, error at the peaks of a sine).', '',
             '| Scenario | Controller | n | mean | median | 95 % | max |',
             '|---|---|---|---|---|---|---|']
    for scenario, by_controller in summary.items():
        for controller, d in by_controller.items():
            if not d.get('n'):
                lines.append(f'| {scenario} | {controller} | 0 | | | | |')
                continue
            lines.append(f'| {scenario} | {controller} | {d["n"]} | {d["mean"]:.0f} | '
                         f'{d["median"]:.0f} | {d["p95"]:.0f} | {d["max"]:.0f} |')
    return '\n'.join(lines) + '\n'


def histogram(results: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """Plot each scenario's error histogram per controller (log-spaced bins) to ``path``."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(r['scenario'] for r in results))
    fig, axes = plt.subplots(len(scenarios), 1, figsize=(7.0, 2.2 * len(scenarios)),
                             squeeze=False)
    bins = np.logspace(0, 5, 41)  # 1 nm to 100 um
    for ax, scenario in zip(axes[:, 0], scenarios, strict=True):
        controllers = list(dict.fromkeys(r['controller'] for r in results
                                         if r['scenario'] == scenario))
        for controller in controllers:
            errors = [max(r['metrics'].get('error', np.nan) * 1e9, 1.0) for r in results
                      if r['scenario'] == scenario and r['controller'] == controller]
            ax.hist([e for e in errors if np.isfinite(e)], bins=bins, histtype='step',
                    label=controller)
        ax.set_xscale('log')
        ax.set_title(scenario, fontsize=9, loc='left')
        ax.set_ylabel('runs')
        ax.legend(fontsize=7)
    axes[-1, 0].set_xlabel('error [nm]')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """Run the Monte-Carlo campaign and write its files; see the module docstring."""
    parser = argparse.ArgumentParser(prog='robustness', description=__doc__.splitlines()[0])
    parser.add_argument('--scenarios', type=Path, default=None,
                        help='scenarios YAML (default: config/scenarios/beyond.yaml)')
    parser.add_argument('--scenario', action='append', help='scenario to run (repeatable)')
    parser.add_argument('--controller', action='append',
                        help=f'controller (repeatable; default {", ".join(DEFAULT_CONTROLLERS)})')
    parser.add_argument('--draws', type=arguments.count, default=100,
                        help='parameter draws (default 100)')
    parser.add_argument('--seed', type=arguments.seed, default=1,
                        help='seed of the first draw (default 1; draw i uses seed + i)')
    parser.add_argument('--spread', type=float, default=DEFAULT_SPREAD,
                        help='relative half-width of the uniform factors (default 0.3)')
    parser.add_argument('--jobs', type=arguments.count, default=default_jobs(),
                        help='processes (default 2, or 1 on a single core)')
    parser.add_argument('--out', type=Path, default=Path('runs/robustness'),
                        help='output directory (default runs/robustness)')
    args = parser.parse_args(argv)
    if not 0.0 <= args.spread < 1.0:
        parser.error(f'argument --spread: must lie in [0, 1), got {args.spread}')
    path = str(args.scenarios or default_scenarios_path())
    try:
        scenarios = load_scenarios(path)
    except ValueError as exc:
        parser.error(str(exc))
    if args.scenario:
        missing = sorted(set(args.scenario) - set(scenarios))
        if missing:
            parser.error(f'unknown scenario(s) {", ".join(missing)} in {path}')
        scenarios = {name: scenarios[name] for name in args.scenario}
    tasks = plan_tasks(scenarios, args.draws, args.seed,
                       args.controller or DEFAULT_CONTROLLERS)
    if not tasks:
        parser.error('no scenario of the selection runs the selected controllers')
    args.out.mkdir(parents=True, exist_ok=True)
    results: list[dict[str, Any]] = []
    start = time.perf_counter()
    with process_pool(args.jobs) as pool:
        if pool is None:
            finished = (run_task(t, path, args.spread) for t in tasks)
        else:
            futures = [pool.submit(run_task, t, path, args.spread) for t in tasks]
            finished = (f.result() for f in as_completed(futures))
        for result in finished:
            results.append(result)
            elapsed = time.perf_counter() - start
            eta = elapsed / len(results) * (len(tasks) - len(results))
            error = result['metrics'].get('error', float('nan')) * 1e9
            print(f'[{len(results):4d}/{len(tasks)}] draw {result["draw"]:3d} '
                  f'{result["scenario"]:<28} {result["controller"]:<17} {error:10.0f} nm  '
                  f'eta {eta:5.0f} s', flush=True)
    results.sort(key=lambda r: (r['scenario'], r['controller'], r['draw']))
    summary = summarise(results)
    document = {'scenarios_file': path, 'draws': args.draws, 'first_seed': args.seed,
                'spread': args.spread, 'uncertain': {k: list(v) for k, v in UNCERTAIN.items()},
                'summary_nm': summary, 'runs': results}
    (args.out / 'robustness.json').write_text(json.dumps(document, indent=1, default=float))
    (args.out / 'robustness.md').write_text(markdown(summary, args.draws, args.spread))
    histogram(results, args.out / 'robustness.png')
    print(markdown(summary, args.draws, args.spread))
    print(f'wrote {args.out}/robustness.json, robustness.md, robustness.png')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
