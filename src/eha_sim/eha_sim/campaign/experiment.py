"""Experiment campaigns: scenarios run N times per controller, one bag per run, a report.

Batch runs go to ``<out>/bags/<scenario>/<variant>/runNN`` in parallel processes or on a
Dask cluster, live runs one at a time through the node graph to ``<out>/live/bags``, the
report to ``<out>/report`` (:func:`~eha_sim.campaign.report.write_report`). Usage:
docs/campaign.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from eha_sim.batch.runner import CONTROLLERS
from eha_sim.campaign import arguments
from eha_sim.campaign.pool import SchedulerError, default_jobs, process_pool
from eha_sim.campaign.runs import plan, run_campaign
from eha_sim.campaign.scenarios import THESIS_TABLES, load_scenarios
from eha_sim.campaign.traces import find_bags
from eha_sim.plant.model import PlantParameters

REPRESENTATIVE = ('step_1cm', 'step_10um', 'step_1um', 'sine_100um_0.2hz', 'spring_step_1cm')
"""Scenarios of the README's main job: large, micro and nano steps, a sine and a load."""
REPRESENTATIVE_LIVE = 'step_1um'
"""The main job's scenario that also runs through the live graph (one run, fuzzy)."""


class _InputError(Exception):
    """A bad input of the command line, said in one line before anything is written."""


def _plant_base(plant_config: str | None) -> PlantParameters:
    """Read --plant-config (the shipped default without it)."""
    if plant_config is None:
        return PlantParameters()
    try:
        return PlantParameters.from_yaml(plant_config)
    except OSError as exc:
        msg = f'--plant-config {plant_config}: {exc.strerror}'
        raise _InputError(msg) from None
    except ValueError as exc:
        msg = f'--plant-config {exc}'
        raise _InputError(msg) from None


def _check_report_dir(path: Path) -> None:
    if not path.is_dir():
        msg = f'--report-only {path}: no such campaign directory'
        raise _InputError(msg)
    if not find_bags(path):
        msg = f'--report-only {path}: no bags under {path}/bags or {path}/live/bags'
        raise _InputError(msg)


def main(argv: list[str] | None = None) -> int:
    """Run a campaign and write its report; 0, 1 when a run fails, 2 on a bad input."""
    parser = argparse.ArgumentParser(prog='experiment', description=__doc__.splitlines()[0])
    parser.add_argument('--scenarios', help='scenarios YAML (default: the thesis matrix); '
                        'without --scenario, every scenario of the file runs')
    parser.add_argument('--scenario', action='append',
                        help='scenario to run (repeatable; with --full, of the thesis tables)')
    parser.add_argument('--controller', action='append', help='controller filter (repeatable)')
    parser.add_argument('--runs', type=arguments.count, default=3,
                        help='runs per scenario and controller')
    parser.add_argument('--full', action='store_true',
                        help='every scenario of the thesis tables (of the --scenarios file; '
                             'or those --scenario names), 10 runs each')
    parser.add_argument('--live', action='append', default=[],
                        help='also run this scenario once through the live ROS graph '
                             '(repeatable; the representative campaign does step_1um)')
    parser.add_argument('--no-live', action='store_true', help='batch runs only')
    parser.add_argument('--plant-config', help='plant parameters YAML (default: shipped)')
    parser.add_argument('--out', type=Path, help='output directory (default runs/<time>)')
    parser.add_argument('--jobs', type=arguments.count,
                        help='parallel processes for the batch runs and the report (default: '
                             '2, or 1 on a single core)')
    arguments.add_scheduler(parser)
    parser.add_argument('--report-only', type=Path, metavar='DIR',
                        help='only (re)write the report of an earlier campaign')
    args = parser.parse_args(argv)
    arguments.refuse_scheduler_with_jobs(parser, args)
    try:
        return _run(args)
    except (_InputError, SchedulerError) as exc:
        print(f'experiment: {exc}', file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f'experiment: {str(exc).splitlines()[0]}', file=sys.stderr)
        return 1


def _run(args: argparse.Namespace) -> int:
    jobs = args.jobs or default_jobs()

    from eha_sim.campaign.report import write_report

    if args.report_only:
        if args.scheduler:
            msg = '--scheduler: --report-only reads the bags here, in --jobs processes'
            raise _InputError(msg)
        _check_report_dir(args.report_only)
        path = write_report(args.report_only, jobs=jobs)
        print(f'report: {path}')
        return 0
    if unknown := [c for c in args.controller or () if c not in CONTROLLERS]:
        msg = (f'--controller: unknown {", ".join(map(repr, unknown))} '
               f'(known: {", ".join(CONTROLLERS)})')
        raise _InputError(msg)
    try:
        scenarios = load_scenarios(args.scenarios)
    except ValueError as exc:
        raise _InputError(str(exc)) from None
    base = _plant_base(args.plant_config)
    if args.full:
        names = args.scenario or ([n for n, s in scenarios.items() if s.table in THESIS_TABLES]
                                  if args.scenarios is None else list(scenarios))
        runs = 10
    elif args.scenario:
        names, runs = args.scenario, args.runs
    elif args.scenarios:
        names, runs = list(scenarios), args.runs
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
        for task in tasks + live_tasks:
            scenarios[task.scenario].plant_parameters(base)
    except ValueError as exc:
        raise _InputError(str(exc)) from None
    if not tasks and not live_tasks:
        msg = (f'no run selected: no scenario of {", ".join(names)} runs controller '
               f'{", ".join(args.controller or ())}')
        raise _InputError(msg)
    tasks += live_tasks
    if existing := next((t.bag for t in tasks if t.bag.exists()), None):
        msg = f'--out {out}: {existing} exists (a bag is never overwritten)'
        raise _InputError(msg)
    # Connected before anything is written: a scheduler that does not answer is an input error.
    with process_pool(jobs, args.scheduler) as pool:
        out.mkdir(parents=True, exist_ok=True)
        (out / 'campaign.json').write_text(json.dumps({
            'scenarios_file': args.scenarios, 'plant_config': args.plant_config,
            'scenarios': names, 'runs': runs, 'live': args.live,
            'started': stamp}, indent=2))
        where = f' (batch runs on the Dask cluster at {args.scheduler})' if args.scheduler else ''
        print(f'campaign: {len(tasks)} runs ({len(live_tasks)} live) of {len(names)} scenarios '
              f'-> {out}{where}', flush=True)
        started = time.perf_counter()
        run_campaign(tasks, args.scenarios, args.plant_config, pool)
    campaign = json.loads((out / 'campaign.json').read_text())
    campaign['wall_time_s'] = round(time.perf_counter() - started, 1)
    (out / 'campaign.json').write_text(json.dumps(campaign, indent=2))
    path = write_report(out, jobs=jobs)
    print(f'report: {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
