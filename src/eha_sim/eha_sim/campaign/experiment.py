"""Experiment campaigns: scenarios run N times per controller, one bag per run, a report.

Batch runs go to ``<out>/bags/<scenario>/<variant>/runNN`` in parallel processes, live runs
one at a time through the node graph to ``<out>/live/bags``, the report to ``<out>/report``
(:func:`~eha_sim.campaign.report.write_report`). Usage: docs/campaign.md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from eha_sim.batch.runner import simulate, write_bag
from eha_sim.campaign import arguments
from eha_sim.campaign.pool import default_jobs
from eha_sim.campaign.scenarios import THESIS_TABLES, Scenario, load_scenarios, variant_name
from eha_sim.plant.model import PlantParameters

REPRESENTATIVE = ('step_1cm', 'step_10um', 'step_1um', 'sine_100um_0.2hz', 'spring_step_1cm')
"""Scenarios of the README's main job: large, micro and nano steps, a sine and a load."""
REPRESENTATIVE_LIVE = 'step_1um'
"""The main job's scenario that also runs through the live graph (one run, fuzzy)."""


@dataclass(frozen=True)
class RunTask:
    """One run of a campaign."""

    scenario: str
    controller: str
    parameters: tuple[tuple[str, Any], ...]
    index: int
    seed: int
    bag: Path
    live: bool = False

    @property
    def label(self) -> str:
        """Return ``scenario/controller[ params] run k``."""
        params = ' '.join(f'{k}={v:g}' if isinstance(v, float) else f'{k}={v}'
                          for k, v in self.parameters)
        name = f'{self.controller} {params}' if params else self.controller
        return f'{self.scenario}/{name} run {self.index}'


def plan(
    scenarios: dict[str, Scenario],
    names: list[str],
    controllers: list[str] | None,
    runs: int,
    out: Path,
    first_seed: int = 1,
    live: set[str] | frozenset[str] = frozenset(),
) -> list[RunTask]:
    """List the runs of a campaign: every scenario x controller (x sweep) x run index."""
    tasks = []
    for name in names:
        if name not in scenarios:
            msg = f'unknown scenario {name!r} (known: {", ".join(scenarios)})'
            raise ValueError(msg)
        for controller, params in scenarios[name].runs():
            if controller_filter_excludes(controllers, controller):
                continue
            for k in range(runs):
                bag = out / 'bags' / name / variant_name(controller, params) / f'run{k + 1:02d}'
                tasks.append(RunTask(name, controller, tuple(sorted(params.items())), k + 1,
                                     first_seed + k, bag, live=name in live))
    return tasks


def controller_filter_excludes(controllers: list[str] | None, controller: str) -> bool:
    """Tell whether a --controller filter leaves ``controller`` out (open loop always runs)."""
    return controllers is not None and controller != 'open_loop' and controller not in controllers


def _run_batch(task: RunTask, scenarios_path: str | None, plant_yaml: str | None) -> dict:
    scenario = load_scenarios(scenarios_path)[task.scenario]
    params = PlantParameters.from_yaml(plant_yaml) if plant_yaml else None
    record = simulate(scenario, task.controller, task.seed, dict(task.parameters), params)
    write_bag(record, task.bag)
    return {'wall_time': record.wall_time, 'duration': scenario.duration,
            'command_rate_hz': record.link['command_rate_hz']}


def live_command(task: RunTask, scenario: Scenario, plant_yaml: str | None) -> list[str]:
    """Return the ``graph`` command line that runs ``task`` through the live ROS graph.

    Node parameters go after ``--ros-args`` as ``-p <node>:<name>:=<value>`` (graph.py);
    the run's metadata reaches the recorder as a YAML string.
    """
    metadata = {'scenario': task.scenario, 'table': scenario.table, 'title': scenario.title,
                'controller': task.controller, 'controller_parameters': dict(task.parameters),
                'seed': task.seed, 'mode': 'live', 'link': scenario.link,
                'scenario_definition': {
                    'start_position': scenario.start_position,
                    'reference': dict(scenario.reference), 'duration': scenario.duration,
                    'metrics': dict(scenario.metrics), 'load': dict(scenario.load),
                    'disturbances': [dict(d) for d in scenario.disturbances]}}
    params = {'plant:seed': task.seed, 'plant:initial_position': scenario.start_position,
              'plant:link': scenario.link}
    if scenario.load.get('spring'):
        params['plant:spring'] = 'true'
        params['plant:spring_contact_position'] = scenario.load.get(
            'spring_contact_position', scenario.start_position)
    if plant_yaml:
        params['plant:plant_config'] = str(Path(plant_yaml).resolve())
    ref = dict(scenario.reference)
    params['controller:reference'] = ref.pop('kind')
    for key, value in ref.items():
        params[f'controller:reference_{key}'] = value
    for key, value in task.parameters:
        params[f'controller:{key}'] = value
    text = json.dumps(metadata).replace("'", "''")
    params['recorder:metadata_json'] = f"'{text}'"
    cmd = [sys.executable, '-m', 'eha_sim.graph', '--controller', task.controller,
           '--duration', f'{scenario.duration + 0.5:g}', '--record', str(task.bag),
           '--ros-args']
    for key, value in params.items():
        cmd += ['-p', f'{key}:={value}']
    return cmd


def _run_live(task: RunTask, scenario: Scenario, plant_yaml: str | None) -> dict:
    """Run one task through the live graph (graph.py) with the recorder on."""
    if scenario.disturbances or task.controller == 'open_loop':
        msg = f'live run {task.label}: hammer and open-loop scenarios run in batch only'
        raise ValueError(msg)
    task.bag.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    result = subprocess.run(live_command(task, scenario, plant_yaml), capture_output=True,
                            text=True, check=False)
    if result.returncode != 0:
        msg = (f'live run {task.label} failed (exit {result.returncode}):\n'
               f'{result.stdout[-2000:]}\n{result.stderr[-2000:]}')
        raise RuntimeError(msg)
    return {'wall_time': time.perf_counter() - start, 'duration': scenario.duration}


def run_campaign(
    tasks: list[RunTask],
    scenarios_path: str | None,
    plant_yaml: str | None = None,
    jobs: int | None = None,
) -> dict[str, dict]:
    """Run every task (batch ones in parallel), print progress; return per-bag figures."""
    scenarios = load_scenarios(scenarios_path)
    done: dict[str, dict] = {}
    total = len(tasks)
    start = time.perf_counter()

    def report(task: RunTask, info: dict) -> None:
        done[str(task.bag)] = info
        elapsed = time.perf_counter() - start
        rate = info['duration'] / info['wall_time'] if info['wall_time'] > 0 else float('inf')
        eta = elapsed / len(done) * (total - len(done))
        mode = 'live' if task.live else 'batch'
        print(f'[{len(done):3d}/{total}] {task.label:<46} {mode} {info["wall_time"]:5.2f} s '
              f'({rate:5.0f}x real time)  eta {eta:4.0f} s', flush=True)

    batch = [t for t in tasks if not t.live]
    live = [t for t in tasks if t.live]
    workers = jobs or default_jobs()
    if batch:
        # The plant's numba kernel compiles once into its cache; do it here, not in every
        # worker at the same time.
        print('preparing the simulator (the first run on a machine compiles the plant)',
              flush=True)
        first = batch[0]
        simulate(replace(scenarios[first.scenario], duration=0.01), 'proportional', 0)
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(_run_batch, t, scenarios_path, plant_yaml): t for t in batch}
            for future in as_completed(futures):
                report(futures[future], future.result())
    for task in live:
        report(task, _run_live(task, scenarios[task.scenario], plant_yaml))
    return done


def main(argv: list[str] | None = None) -> int:
    """Run a campaign and write its report."""
    parser = argparse.ArgumentParser(prog='experiment', description=__doc__.splitlines()[0])
    parser.add_argument('--scenarios', help='scenarios YAML (default: the thesis matrix)')
    parser.add_argument('--scenario', action='append', help='scenario to run (repeatable)')
    parser.add_argument('--controller', action='append', help='controller filter (repeatable)')
    parser.add_argument('--runs', type=arguments.count, default=3,
                        help='runs per scenario and controller')
    parser.add_argument('--full', action='store_true',
                        help='every scenario of the thesis tables, 10 runs each')
    parser.add_argument('--live', action='append', default=[],
                        help='also run this scenario once through the live ROS graph '
                             '(repeatable; the representative campaign does step_1um)')
    parser.add_argument('--no-live', action='store_true', help='batch runs only')
    parser.add_argument('--plant-config', help='plant parameters YAML (default: shipped)')
    parser.add_argument('--out', type=Path, help='output directory (default runs/<time>)')
    parser.add_argument('--jobs', type=arguments.count,
                        help='parallel processes for the batch runs and the report (default: '
                             '2, or 1 on a single core)')
    parser.add_argument('--report-only', type=Path, metavar='DIR',
                        help='only (re)write the report of an earlier campaign')
    args = parser.parse_args(argv)
    jobs = args.jobs or default_jobs()

    from eha_sim.campaign.report import write_report

    if args.report_only:
        path = write_report(args.report_only, jobs=jobs)
        print(f'report: {path}')
        return 0
    try:
        scenarios = load_scenarios(args.scenarios)
    except ValueError as exc:
        print(f'experiment: {exc}', file=sys.stderr)
        return 2
    if args.full:
        names = [n for n, s in scenarios.items() if s.table in THESIS_TABLES]
        runs = 10
    elif args.scenario:
        names, runs = args.scenario, args.runs
    else:
        names, runs = list(REPRESENTATIVE), args.runs
        if not args.live:
            args.live = [REPRESENTATIVE_LIVE]
    if args.no_live:
        args.live = []
    stamp = datetime.now(UTC).strftime('%Y-%m-%dT%H-%M-%S')
    out = args.out or Path('runs') / stamp
    try:
        tasks = plan(scenarios, names, args.controller, runs, out)
        live_tasks = [t for name in args.live
                      for t in plan(scenarios, [name], ['fuzzy'] if args.controller is None
                                    else args.controller, 1, out / 'live', live={name})]
    except ValueError as exc:
        print(f'experiment: {exc}', file=sys.stderr)
        return 2
    tasks += live_tasks
    out.mkdir(parents=True, exist_ok=True)
    (out / 'campaign.json').write_text(json.dumps({
        'scenarios_file': args.scenarios, 'plant_config': args.plant_config,
        'scenarios': names, 'runs': runs, 'live': args.live,
        'started': stamp}, indent=2))
    print(f'campaign: {len(tasks)} runs ({len(live_tasks)} live) of {len(names)} scenarios '
          f'-> {out}', flush=True)
    started = time.perf_counter()
    run_campaign(tasks, args.scenarios, args.plant_config, jobs)
    campaign = json.loads((out / 'campaign.json').read_text())
    campaign['wall_time_s'] = round(time.perf_counter() - started, 1)
    (out / 'campaign.json').write_text(json.dumps(campaign, indent=2))
    path = write_report(out, jobs=jobs)
    print(f'report: {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
