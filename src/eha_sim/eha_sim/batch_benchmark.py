"""Benchmark: how much faster than real time the batch simulator runs.

Runs a 10 s fuzzy-controller 1 cm step (Table 6.1's scenario) several times beside two
baselines on the same machine state, the open-loop run and the proportional controller, and
reports best and median wall times; the last line is ``realtime_factor=<simulated s per
wall s>`` (from the median run).
"""

from __future__ import annotations

import argparse
import statistics
import sys

from eha_sim.batch.runner import simulate
from eha_sim.campaign import arguments
from eha_sim.campaign.scenarios import Scenario, load_scenarios


def _wall_times(scenario: Scenario, controller: str, repeats: int) -> list[float]:
    return [simulate(scenario, controller, seed=k + 1).wall_time for k in range(repeats)]


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(prog='batch_benchmark', description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=arguments.count, default=7,
                        help='runs per case (default 7)')
    parser.add_argument('--scenario', default='step_1cm', help='scenario (default step_1cm)')
    args = parser.parse_args(argv)
    scenarios = load_scenarios()
    if args.scenario not in scenarios:
        print(f'batch_benchmark: unknown scenario {args.scenario!r}', file=sys.stderr)
        return 2
    scenario = scenarios[args.scenario]
    simulate(scenario, 'fuzzy', seed=0)  # load numba's compiled kernel and the .fis once
    print(f'{scenario.name}: {scenario.duration:g} s simulated per run, {args.repeats} runs '
          'per case (1 kHz control, 0.1 ms plant step, SMT-BD1 link at 9600 baud)')
    print(f'{"case":<26}{"best ms":>9}{"median ms":>11}{"x real time":>13}')
    median_rtf = 0.0
    for label, controller in (('open loop (baseline)', 'open_loop'),
                              ('proportional (baseline)', 'proportional'),
                              ('fuzzy', 'fuzzy')):
        times = _wall_times(scenario, controller, args.repeats)
        best, median = min(times), statistics.median(times)
        median_rtf = scenario.duration / median
        print(f'{label:<26}{best * 1e3:9.1f}{median * 1e3:11.1f}{median_rtf:13.0f}')
    print(f'realtime_factor={median_rtf:.0f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
