"""Calibrate the plant on the thesis's proportional and switched-gain results.

Per candidate parameter set: the thesis-table scenarios with PC and SGC over a few seeds,
judged as the report judges them, and appendix E's swept sines (with ``--claims-weight``,
also fuzzy runs judged against the thesis text's claims); the cost (docs/campaign.md) is
minimised over the uncertain plant parameters and the best set written to
``config/plant_calibrated.yaml``. The fuzzy results are never used.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from eha_sim.campaign import arguments
from eha_sim.campaign.calibration import (
    DE_MEMBERS_PER_PARAMETER,
    FREE_PARAMETERS,
    claims_cost,
    free_parameters,
    identification_cost,
    initial_population,
    initial_simplex,
    table_cost,
    with_free_parameters,
    write_best,
)
from eha_sim.campaign.fidelity import (
    judge,
    load_thesis_results,
    simulate_claim_runs,
    simulate_runs,
)
from eha_sim.campaign.pool import SchedulerError, process_pool
from eha_sim.campaign.scenarios import load_scenarios
from eha_sim.plant.model import (
    CALIBRATED_CONFIG,
    DEFAULT_CONFIG,
    SOURCE_CONFIG_DIR,
    PlantParameters,
)

METHODS = ('nelder-mead', 'differential-evolution')
"""Searches of ``--method``."""


def main(argv: list[str] | None = None) -> int:
    """Fit the plant and write config/plant_calibrated.yaml."""
    from scipy.optimize import differential_evolution, minimize

    parser = argparse.ArgumentParser(prog='calibrate', description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=arguments.count, default=3,
                        help='runs per cell (default 3)')
    parser.add_argument('--first-seed', type=arguments.seed, default=1,
                        help='first seed of the runs (default 1; fidelity_check holds out 1001 '
                             'on)')
    parser.add_argument('--evaluations', type=arguments.count, default=60,
                        help='cost evaluations of the search (default 60)')
    parser.add_argument('--start', type=Path, default=None,
                        help='starting parameters YAML (default: the calibrated set if '
                             'present, else config/plant.yaml)')
    parser.add_argument('--out', type=Path, default=(
        SOURCE_CONFIG_DIR if SOURCE_CONFIG_DIR.is_dir() else CALIBRATED_CONFIG.parent)
        / CALIBRATED_CONFIG.name,
        help="output YAML (default: the source tree's config/plant_calibrated.yaml, "
             "else the installed one)")
    parser.add_argument('--jobs', type=arguments.count,
                        help='parallel simulation processes (default 1: in this process)')
    arguments.add_scheduler(parser)
    parser.add_argument('--simplex', type=float, default=0.25,
                        help='start simplex edge (nelder-mead) or spread of the first '
                             'population (differential-evolution) as a fraction of each log '
                             'range (default 0.25; smaller to refine a fitted start)')
    parser.add_argument('--method', choices=METHODS, default=METHODS[0],
                        help='search: nelder-mead (local, from the start; default) or '
                             'differential-evolution (population search, seeded)')
    parser.add_argument('--free', default=None,
                        help='comma-separated parameters to fit, the others fixed (default: '
                             'all but ' + ', '.join(p.name for p in FREE_PARAMETERS
                                                    if p not in free_parameters()) + ')')
    parser.add_argument('--claims-weight', type=float, default=0.0,
                        help='cost per text claim about the fuzzy controller not kept; > 0 '
                             'adds fuzzy runs to every evaluation (default 0: none)')
    args = parser.parse_args(argv)
    arguments.refuse_scheduler_with_jobs(parser, args)
    try:
        free = free_parameters(None if args.free is None else args.free.split(','))
    except ValueError as exc:
        print(f'calibrate: --free: {exc}', file=sys.stderr)
        return 2
    if not (math.isfinite(args.claims_weight) and args.claims_weight >= 0):
        print(f'calibrate: --claims-weight must be a non-negative number, got '
              f'{args.claims_weight}', file=sys.stderr)
        return 2
    if not 0 < args.simplex <= 1:
        print(f'calibrate: --simplex must lie in (0, 1] (a fraction of each log range), got '
              f'{args.simplex}', file=sys.stderr)
        return 2
    start_path = args.start or (CALIBRATED_CONFIG if CALIBRATED_CONFIG.exists()
                                else DEFAULT_CONFIG)
    try:
        base = PlantParameters.from_yaml(start_path)
    except OSError as exc:
        print(f'calibrate: --start {start_path}: {exc.strerror}', file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f'calibrate: --start {exc}', file=sys.stderr)
        return 2
    thesis = load_thesis_results()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    x0 = np.array([math.log(min(max(getattr(base, p.name), p.low), p.high))
                   for p in free])
    bounds = [(math.log(p.low), math.log(p.high)) for p in free]
    print(f'calibrate: the proportional and switched-gain rows of Tables 6.1-6.14, '
          f'{args.seeds} seeds ({seeds[0]}-{seeds[-1]}), start {start_path}', flush=True)
    best: dict = {'cost': math.inf}
    count = 0
    started = time.perf_counter()
    try:
        with process_pool(args.jobs or 1, args.scheduler) as pool:
            scenarios = load_scenarios()

            def objective(x: np.ndarray) -> float:
                nonlocal count
                count += 1
                params = with_free_parameters(base, x, free)
                runs = simulate_runs(params, seeds, pool, None, scenarios)
                _, cells, orderings = judge(runs, thesis)
                tables = table_cost(cells, orderings)
                claims = ''
                if args.claims_weight > 0:
                    broken, checks = claims_cost(
                        runs + simulate_claim_runs(params, seeds, pool, scenarios), thesis)
                    tables += args.claims_weight * broken
                    claims = f'(claims {len(checks) - broken:.0f}/{len(checks)} kept) '
                identified, summaries = identification_cost(params)
                cost = tables + identified
                if cost < best['cost']:
                    best.update(cost=cost, tables=tables, identified=identified, params=params,
                                summaries=summaries)
                    write_best(args.out, best, args.seeds, count, args.claims_weight)
                print(f'[{count:3d}/{args.evaluations}] cost {cost:7.3f} = {tables:.3f} tables '
                      f'({len(cells)} cells) {claims}+ {identified:.3f} appendix E '
                      f'(best {best["cost"]:.3f}) '
                      f'{time.perf_counter() - started:5.0f} s  ' + ' '.join(
                          f'{p.name}={getattr(params, p.name):.3g}' for p in free),
                      flush=True)
                return cost

            if args.method == 'differential-evolution':
                members = DE_MEMBERS_PER_PARAMETER * len(bounds)
                differential_evolution(objective, bounds,
                                       maxiter=max(1, args.evaluations // members - 1),
                                       init=initial_population(x0, bounds, args.simplex, members),
                                       polish=False, tol=0.0, seed=0)
            else:
                minimize(objective, x0, method='Nelder-Mead', bounds=bounds,
                         options={'maxfev': args.evaluations, 'xatol': 0.02, 'fatol': 0.01,
                                  'initial_simplex': initial_simplex(x0, bounds, args.simplex)})
    except SchedulerError as exc:
        print(f'calibrate: {exc}', file=sys.stderr)
        return 2
    params = best['params']
    print(f'cost {best["cost"]:.3f} ({best["tables"]:.3f} tables + {best["identified"]:.3f} '
          'appendix E); appendix E:')
    for rms, summary in best['summaries'].items():
        print(f'  {rms:.2f} V RMS: {summary.low_frequency_gain_db:.1f} dB, bandwidth '
              f'{summary.bandwidth:.1f} Hz, peak {summary.peak_db:+.1f} dB')
    print('fitted parameters:')
    for p in free:
        print(f'  {p.name:28s} {getattr(params, p.name):.4g}  (bounds {p.low:g} .. {p.high:g})')
    print(f'written: {args.out} (after every improvement)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
