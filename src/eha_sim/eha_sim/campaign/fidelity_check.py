"""Held-out fidelity check: the thesis-table cells over many runs on seeds the fit never saw.

Tables 6.1-6.14's scenarios run ``--runs`` times with PC and SGC, measured in memory, and the
all-runs means and every block of 10 runs (one repeat of the thesis's experiment) judged by
the report's rule (docs/campaign.md). Exit status 0 when every cell and ordering of the
all-runs means meets the goal, 1 when one misses, 2 for bad arguments. ``--claims`` also
runs the fuzzy controller on the same seeds and prints the thesis text's claims about it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from eha_sim.campaign import arguments
from eha_sim.campaign.fidelity import load_thesis_results, simulate_claim_runs, simulate_runs
from eha_sim.campaign.held_out import check, format_check, format_claims
from eha_sim.campaign.pool import SchedulerError, default_jobs, process_pool
from eha_sim.plant.model import PlantParameters, default_parameters


def main(argv: list[str] | None = None) -> int:
    """Run the check and print it."""
    parser = argparse.ArgumentParser(prog='fidelity_check', description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=arguments.count, default=100,
                        help='runs per cell (default 100: 10 blocks of the thesis\'s 10)')
    parser.add_argument('--first-seed', type=arguments.seed, default=1001,
                        help='first seed (default 1001: far from the seeds 1-130 that the '
                             'shipped fit and its choices used)')
    parser.add_argument('--plant-config', type=Path,
                        help='plant parameters YAML (default: the shipped calibrated set)')
    parser.add_argument('--jobs', type=arguments.count,
                        help='parallel processes (default: 2, or 1 on a single core)')
    parser.add_argument('--claims', action='store_true',
                        help='also run the fuzzy controller (and, on Tables 6.1 and 6.4, '
                             'without its 1 rpm threshold) on the same seeds and print the '
                             'thesis text\'s claims about it (the exit status stays that of '
                             'the cells)')
    arguments.add_scheduler(parser)
    args = parser.parse_args(argv)
    arguments.refuse_scheduler_with_jobs(parser, args)
    try:
        params = (PlantParameters.from_yaml(args.plant_config) if args.plant_config
                  else default_parameters())
    except OSError as exc:
        print(f'fidelity_check: --plant-config {args.plant_config}: {exc.strerror}',
              file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f'fidelity_check: --plant-config {exc}', file=sys.stderr)
        return 2
    seeds = list(range(args.first_seed, args.first_seed + args.runs))
    fuzzy = ' (and fuzzy, for the text\'s claims)' if args.claims else ''
    print(f'fidelity_check: thesis Tables 6.1-6.14, proportional and switched-gain{fuzzy}, '
          f'{args.runs} runs per cell on seeds {seeds[0]}-{seeds[-1]}, plant '
          f'{args.plant_config or "shipped default"}', flush=True)
    claim_runs = []
    try:
        with process_pool(args.jobs or default_jobs(), args.scheduler) as pool:
            runs = simulate_runs(params, seeds, pool)
            if args.claims:
                claim_runs = simulate_claim_runs(params, seeds, pool, log=print)
    except SchedulerError as exc:
        print(f'fidelity_check: {exc}', file=sys.stderr)
        return 2
    thesis = load_thesis_results()
    result = check(runs, thesis)
    print('\n'.join(format_check(result)))
    if args.claims:
        print('\n'.join(format_claims(runs + claim_runs, thesis)))
    return 0 if result.passed else 1


if __name__ == '__main__':
    sys.exit(main())
