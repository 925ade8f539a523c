"""A campaign's runs: planned per scenario, controller variant and seed, then run.

Batch runs go through the batch simulator in parallel (local processes or a Dask cluster),
live runs one at a time through the node graph (``eha_sim.graph``) with the recorder on; each
run leaves one bag.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from eha_sim.batch.runner import simulate, write_bag
from eha_sim.campaign.scenarios import Scenario, load_scenarios, variant_name
from eha_sim.plant.model import PlantParameters, default_parameters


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
    """List the runs of a campaign: every scenario x controller (x sweep) x run index.

    Raises:
        ValueError: An unknown scenario, or a live run of a hammer or open-loop scenario
            (those run in batch only).

    """
    tasks = []
    for name in names:
        if name not in scenarios:
            msg = f'unknown scenario {name!r} (known: {", ".join(scenarios)})'
            raise ValueError(msg)
        for controller, params in scenarios[name].runs():
            if controller_filter_excludes(controllers, controller):
                continue
            if name in live and (scenarios[name].disturbances or controller == 'open_loop'):
                msg = (f'--live {name}: hammer and open-loop scenarios run in batch only '
                       f'({controller})')
                raise ValueError(msg)
            for k in range(runs):
                bag = out / 'bags' / name / variant_name(controller, params) / f'run{k + 1:02d}'
                tasks.append(RunTask(name, controller, tuple(sorted(params.items())), k + 1,
                                     first_seed + k, bag, live=name in live))
    return tasks


def controller_filter_excludes(controllers: list[str] | None, controller: str) -> bool:
    """Tell whether a --controller filter leaves ``controller`` out (open loop always runs)."""
    return controllers is not None and controller != 'open_loop' and controller not in controllers


def _run_batch(task: RunTask, scenario: Scenario, params: PlantParameters
               ) -> tuple[dict, dict[str, bytes]]:
    """Run one batch task; return its figures and its bag's files (name: bytes).

    Everything the run needs comes as data and its bag goes back as bytes, so a worker
    needs no file of this machine (a Dask worker may be on another one).
    """
    record = simulate(scenario, task.controller, task.seed, dict(task.parameters), params)
    with tempfile.TemporaryDirectory(prefix='eha-run-') as tmp:
        bag = write_bag(record, Path(tmp) / task.bag.name)
        files = {p.name: p.read_bytes() for p in sorted(bag.iterdir())}
    return ({'wall_time': record.wall_time, 'duration': scenario.duration,
             'command_rate_hz': record.link['command_rate_hz']}, files)


def _store_bag(bag: Path, files: dict[str, bytes]) -> None:
    bag.parent.mkdir(parents=True, exist_ok=True)
    bag.mkdir()  # a bag is never overwritten (experiment refuses an existing one at the start)
    for name, data in files.items():
        (bag / name).write_bytes(data)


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
    pool: Executor | None = None,
) -> dict[str, dict]:
    """Run every task, print progress; return per-bag figures.

    Batch tasks go to ``pool`` (:func:`~eha_sim.campaign.pool.process_pool`: local processes
    or a Dask cluster), or run in this process without one; live tasks run here, one at a
    time.
    """
    scenarios = load_scenarios(scenarios_path)
    params = PlantParameters.from_yaml(plant_yaml) if plant_yaml else default_parameters()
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
    if batch:
        # The plant's numba kernel compiles once into its cache; do it here, not in every
        # worker at the same time.
        print('preparing the simulator (the first run on a machine compiles the plant)',
              flush=True)
        first = batch[0]
        simulate(replace(scenarios[first.scenario], duration=0.01), 'proportional', 0)
        if pool is None:
            finished = ((t, _run_batch(t, scenarios[t.scenario], params)) for t in batch)
        else:
            futures = {pool.submit(_run_batch, t, scenarios[t.scenario], params): t
                       for t in batch}
            finished = ((futures[f], f.result()) for f in as_completed(futures))
        for task, (info, files) in finished:
            _store_bag(task.bag, files)
            report(task, info)
    for task in live:
        report(task, _run_live(task, scenarios[task.scenario], plant_yaml))
    return done
