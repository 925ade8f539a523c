"""Calibrate the plant on the thesis's proportional and switched-gain results.

Per candidate parameter set: the thesis-table scenarios with PC and SGC over a few seeds,
judged as the report judges them, and appendix E's swept sines; the cost (docs/campaign.md)
is minimised over the uncertain plant parameters and the best set written to
``config/plant_calibrated.yaml``. The fuzzy results are never used.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from eha_sim.campaign import arguments
from eha_sim.campaign.fidelity import (
    GOAL_ABSOLUTE_NM,
    FidelityCell,
    OrderingCheck,
    absolute_goal_distance_nm,
    judge,
    load_thesis_results,
    simulate_runs,
)
from eha_sim.campaign.identification import BodeSummary, IdentificationSettings, identify_magnitude
from eha_sim.campaign.pool import process_pool
from eha_sim.campaign.scenarios import load_scenarios
from eha_sim.plant.model import (
    CALIBRATED_CONFIG,
    DEFAULT_CONFIG,
    SOURCE_CONFIG_DIR,
    PlantParameters,
)

MISSING_COST = 4.0
"""Cost of a cell with no value (no run measured it), and the most any cell costs: a factor of
e^2 = 7.4 off, so that one cell near zero cannot outweigh the rest of the tables."""


@dataclass(frozen=True)
class FreeParameter:
    """A plant parameter the fit may move, with its bounds (searched in log space)."""

    name: str
    low: float
    high: float


FREE_PARAMETERS = (
    FreeParameter('static_friction', 1.0, 60.0),
    FreeParameter('coulomb_friction', 0.3, 40.0),
    FreeParameter('stribeck_velocity', 1e-5, 1e-2),
    FreeParameter('friction_memory_time', 0.02, 20.0),
    FreeParameter('reversal_contact_state', 0.01, 1.0),
    FreeParameter('initial_contact_state', 0.05, 1.0),
    FreeParameter('presliding_stiffness', 1e7, 1e10),
    FreeParameter('slip_weakening_force', 0.01, 10.0),
    FreeParameter('slip_weakening_distance', 1e-8, 1e-4),
    FreeParameter('cross_port_leakage', 5e-14, 1e-12),
    FreeParameter('motor_deadband', 1e-5, 5e-3),
    FreeParameter('motor_low_speed_voltage', 1e-5, 5e-3),
    FreeParameter('motor_static_friction', 1e-5, 0.3),
    FreeParameter('motor_coulomb_friction', 1e-5, 0.3),
    FreeParameter('motor_pressure_breakaway', 1e-9, 5e-6),
    FreeParameter('static_friction_spread_run', 0.01, 0.5),
    FreeParameter('static_friction_spread_event', 1e-3, 0.3),
    FreeParameter('initial_pressure', 0.5e6, 3e6),
    FreeParameter('tooth_dip_compliance', 2e-16, 2e-14),
)
"""Parameters the fit moves; the motor friction's range reaches appendix E's 0.1 V slowdown.

``initial_pressure`` is the mean chamber pressure a test starts from (a guess in
``plant.yaml``): above the make-up level the unequal chambers' drain leakage decays at
unequal rates, which drifts ``p1 - p2`` by 8-10 kPa/s from 2 MPa at 1-2 cm, half of what one
speed word of pump flow builds, so it bears on where a slow approach stops."""

IDENTIFICATION_TARGETS = ((0.1, -40.0, 8.0), (0.35, -37.0, 55.0), (1.0, -37.0, 55.0))
"""Appendix E sections 6 and 9: (RMS input V, Bode gain dB, bandwidth Hz) of the fit."""
IDENTIFICATION_LAST_FREQUENCY = 200.0
"""Last swept frequency (Hz) of the fit's sweeps: past every bandwidth, 40 % of the time."""
GAIN_TOLERANCE_DB = 3.0
"""Gain error (dB) that costs 1 in the identification term."""
METHODS = ('nelder-mead', 'differential-evolution')
"""Searches of ``--method``."""
DE_MEMBERS_PER_PARAMETER = 4
"""Differential evolution's population per free parameter (the rows of its ``init``)."""


def cell_cost(ours: float, thesis: float, metric: str) -> float:
    """Score one cell (0 when equal, at most :data:`MISSING_COST`; see docs/campaign.md).

    ``metric`` and the units are the report's: ``error_nm``, ``error_um``, ``settle_s``,
    ``overshoot_pct``.
    """
    if not math.isfinite(ours):
        return MISSING_COST  # no run measured it
    return min(_cell_cost(ours, thesis, metric), MISSING_COST)


def _cell_cost(ours: float, thesis: float, metric: str) -> float:
    if metric == 'overshoot_pct':
        if math.copysign(1, ours) != math.copysign(1, thesis):
            return 2.0 + math.log(1 + abs(ours - thesis) / abs(thesis)) ** 2
        ours, thesis = abs(ours), abs(thesis)
    ratio_cost = math.log(max(ours / thesis, 1e-12)) ** 2
    off_nm = absolute_goal_distance_nm(metric, thesis, ours)
    if off_nm is not None:
        return min(ratio_cost, (off_nm / GOAL_ABSOLUTE_NM) ** 2)
    return ratio_cost


def table_cost(cells: Sequence[FidelityCell], orderings: Sequence[OrderingCheck]) -> float:
    """Sum of the cell costs plus one per ordering the report finds not kept."""
    return sum(cell_cost(c.ours, c.thesis, c.metric) for c in cells) + \
        sum(not o.kept for o in orderings)


def identification_cost(params: PlantParameters) -> tuple[float, dict[float, BodeSummary]]:
    """Appendix E term of the cost and the Bode figures per :data:`IDENTIFICATION_TARGETS`."""
    settings = replace(IdentificationSettings(), last_frequency=IDENTIFICATION_LAST_FREQUENCY)
    cost, summaries = 0.0, {}
    for rms, gain_db, bandwidth in IDENTIFICATION_TARGETS:
        summary = identify_magnitude(params, rms, settings).summary
        summaries[rms] = summary
        cost += ((summary.low_frequency_gain_db - gain_db) / GAIN_TOLERANCE_DB) ** 2
        cost += math.log(summary.bandwidth / bandwidth) ** 2 if math.isfinite(
            summary.bandwidth) else 4.0
    return cost, summaries


def _with(params: PlantParameters, x: np.ndarray) -> PlantParameters:
    values = {}
    for p, v in zip(FREE_PARAMETERS, x, strict=True):
        values[p.name] = float(np.clip(math.exp(v), p.low, p.high))
    for sliding, breakaway in (('coulomb_friction', 'static_friction'),
                               ('motor_coulomb_friction', 'motor_static_friction')):
        values[sliding] = min(values[sliding], values[breakaway])
    return replace(params, **values)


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
    parser.add_argument('--jobs', type=arguments.count, default=1,
                        help='parallel simulation processes (default 1: in this process)')
    parser.add_argument('--simplex', type=float, default=0.25,
                        help='start simplex edge (nelder-mead) or spread of the first '
                             'population (differential-evolution) as a fraction of each log '
                             'range (default 0.25; smaller to refine a fitted start)')
    parser.add_argument('--method', choices=METHODS, default=METHODS[0],
                        help='search: nelder-mead (local, from the start; default) or '
                             'differential-evolution (population search, seeded)')
    args = parser.parse_args(argv)
    if not 0 < args.simplex <= 1:
        print(f'calibrate: --simplex must lie in (0, 1] (a fraction of each log range), got '
              f'{args.simplex}', file=sys.stderr)
        return 2
    start_path = args.start or (CALIBRATED_CONFIG if CALIBRATED_CONFIG.exists()
                                else DEFAULT_CONFIG)
    try:
        base = PlantParameters.from_yaml(start_path)
    except (OSError, ValueError) as exc:
        print(f'calibrate: --start {start_path}: {exc}', file=sys.stderr)
        return 2
    thesis = load_thesis_results()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    x0 = np.array([math.log(min(max(getattr(base, p.name), p.low), p.high))
                   for p in FREE_PARAMETERS])
    bounds = [(math.log(p.low), math.log(p.high)) for p in FREE_PARAMETERS]
    print(f'calibrate: the proportional and switched-gain rows of Tables 6.1-6.14, '
          f'{args.seeds} seeds ({seeds[0]}-{seeds[-1]}), start {start_path}', flush=True)
    best: dict = {'cost': math.inf}
    count = 0
    started = time.perf_counter()
    with process_pool(args.jobs) as pool:
        scenarios = load_scenarios()

        def objective(x: np.ndarray) -> float:
            nonlocal count
            count += 1
            params = _with(base, x)
            _, cells, orderings = judge(simulate_runs(params, seeds, pool, None, scenarios),
                                        thesis)
            tables = table_cost(cells, orderings)
            identified, summaries = identification_cost(params)
            cost = tables + identified
            if cost < best['cost']:
                best.update(cost=cost, tables=tables, identified=identified, params=params,
                            summaries=summaries)
                write_best(args.out, best, args.seeds, count)
            print(f'[{count:3d}/{args.evaluations}] cost {cost:7.3f} = {tables:.3f} tables '
                  f'({len(cells)} cells) + {identified:.3f} appendix E (best {best["cost"]:.3f}) '
                  f'{time.perf_counter() - started:5.0f} s  ' + ' '.join(
                      f'{p.name}={getattr(params, p.name):.3g}' for p in FREE_PARAMETERS),
                  flush=True)
            return cost

        if args.method == 'differential-evolution':
            members = DE_MEMBERS_PER_PARAMETER * len(bounds)
            differential_evolution(objective, bounds,
                                   maxiter=max(1, args.evaluations // members - 1),
                                   init=_population(x0, bounds, args.simplex, members),
                                   polish=False, tol=0.0, seed=0)
        else:
            minimize(objective, x0, method='Nelder-Mead', bounds=bounds,
                     options={'maxfev': args.evaluations, 'xatol': 0.02, 'fatol': 0.01,
                              'initial_simplex': _simplex(x0, bounds, args.simplex)})
    params = best['params']
    print(f'cost {best["cost"]:.3f} ({best["tables"]:.3f} tables + {best["identified"]:.3f} '
          'appendix E); appendix E:')
    for rms, summary in best['summaries'].items():
        print(f'  {rms:.2f} V RMS: {summary.low_frequency_gain_db:.1f} dB, bandwidth '
              f'{summary.bandwidth:.1f} Hz, peak {summary.peak_db:+.1f} dB')
    print('fitted parameters:')
    for p in FREE_PARAMETERS:
        print(f'  {p.name:28s} {getattr(params, p.name):.4g}  (bounds {p.low:g} .. {p.high:g})')
    print(f'written: {args.out} (after every improvement)')
    return 0


def write_best(out: Path, best: dict, seeds: int, evaluation: int) -> None:
    """Write the best point so far (full precision) with its cost, so a stopped run keeps it."""
    header = (f'# Plant parameters fitted by `calibrate` ({seeds} seeds, best at evaluation '
              f'{evaluation}) on the\n# proportional and switched-gain rows of '
              f'thesis Tables 6.1-6.14 and appendix E\'s swept sines; cost '
              f'{best["cost"]:.3f}\n# ({best["tables"]:.3f} tables + {best["identified"]:.3f} '
              'appendix E). See config/README.md for the\n# fitted parameters. The fuzzy '
              'results were not used. Regenerate: ros2 run eha_sim calibrate\n')
    out.write_text(header + best['params'].to_yaml())


def _population(x0: np.ndarray, bounds: list[tuple[float, float]], fraction: float,
                members: int) -> np.ndarray:
    """Differential evolution's start: x0 and normal scatter of ``fraction`` of each range."""
    low, high = np.array(bounds).T
    rng = np.random.default_rng(0)
    scatter = x0 + fraction * (high - low) * rng.standard_normal((members - 1, len(x0)))
    return np.clip(np.vstack([x0, scatter]), low, high)


def _simplex(x0: np.ndarray, bounds: list[tuple[float, float]], fraction: float) -> np.ndarray:
    """Nelder-Mead start: x0 and one vertex per parameter ``fraction`` of its range away."""
    simplex = [x0]
    for i, (low, high) in enumerate(bounds):
        vertex = x0.copy()
        step = fraction * (high - low)
        vertex[i] = x0[i] + step if x0[i] + step <= high else x0[i] - step
        simplex.append(vertex)
    return np.array(simplex)


if __name__ == '__main__':
    sys.exit(main())
