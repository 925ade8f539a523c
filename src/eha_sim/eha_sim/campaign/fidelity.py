"""The fidelity goal: our proportional and switched-gain means judged against the thesis's.

Per cell (error, settling time, overshoot) and per PC/SGC ordering, as docs/campaign.md
states the rule; :func:`simulate_runs` and :func:`judge` run and judge the thesis-table
scenarios in memory for ``fidelity_check`` and ``calibrate``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from eha_sim.batch.runner import simulate
from eha_sim.campaign.analysis import order, ordering_kept
from eha_sim.campaign.measurement import Log, RunMetrics, analyse_record
from eha_sim.campaign.results import SETTLE_COUNTING_UNSETTLED, results_document, table_sort_key
from eha_sim.campaign.scenarios import Scenario, load_scenarios
from eha_sim.plant.model import PlantParameters, config_path

GOAL_METRICS = ('settle_s', 'overshoot_pct', 'error_nm', 'error_um')
"""Thesis columns the fidelity goal applies to (the discrete columns are not part of it)."""
GOAL_CONTROLLERS = ('switched', 'proportional')
"""Controllers with thesis rows to meet, as thesis_results.yaml keys them."""
TABLE_CONTROLLERS = ('proportional', 'switched_gain')
"""The same controllers by their names in the simulator (the fuzzy rows are withheld)."""
GOAL_FACTOR = 2.0
"""A cell meets the goal when ours is within this factor of the thesis's value..."""
GOAL_ABSOLUTE_NM = 50.0
"""... or, for a length below GOAL_ABSOLUTE_BELOW_NM, within this many nanometres."""
GOAL_ABSOLUTE_BELOW_NM = 100.0

Job = tuple[Scenario, str, int, PlantParameters]
"""One batch run: scenario, controller, seed, plant parameters."""


@dataclass(frozen=True)
class FidelityCell:
    """One thesis cell against our mean: the goal is met or not, and why."""

    table: str
    controller: str
    metric: str
    thesis: float
    ours: float
    ratio: float
    meets_goal: bool
    reason: str


@dataclass(frozen=True)
class OrderingCheck:
    """PC versus SGC order of one table's metric, in the thesis and in ours."""

    table: str
    metric: str
    thesis_proportional: float
    thesis_switched: float
    ours_proportional: float
    ours_switched: float
    thesis_order: str
    ours_order: str
    kept: bool


def load_thesis_results(path: Path | str | None = None) -> dict[str, Any]:
    """Read the thesis's measured PC/SGC results (default: config/thesis_results.yaml)."""
    path = Path(path) if path is not None else config_path('thesis_results.yaml')
    try:
        data = yaml.safe_load(path.read_text(encoding='utf8'))
    except OSError as exc:
        msg = f'path: cannot read thesis results {path}: {exc.strerror}'
        raise ValueError(msg) from exc
    if not isinstance(data, dict) or not isinstance(data.get('tables'), dict):
        msg = f'path: {path} has no "tables" mapping'
        raise ValueError(msg)
    return data


def _mean(entry: Any, metric: str) -> float | None:
    if not isinstance(entry, Mapping) or metric not in entry:
        return None
    value = entry[metric]
    mean = value[0] if isinstance(value, list | tuple) else value
    return math.nan if mean is None else float(mean)


def _goal_value(entry: Any, metric: str) -> tuple[float | None, str]:
    """Return our value of a goal cell and a note: settling counts the unsettled runs."""
    if metric == 'settle_s' and isinstance(entry, Mapping) and \
            SETTLE_COUNTING_UNSETTLED in entry:
        unsettled = entry.get('non_finite', {}).get('settle_s', 0)
        return float(entry[SETTLE_COUNTING_UNSETTLED]), (
            f'; {unsettled} of {entry.get("runs", "?")} runs never settled, counted at the '
            "record's end")
    return _mean(entry, metric), ''


def _judge_cell(metric: str, thesis: float, ours: float) -> tuple[float, bool, str]:
    """Return (ratio, meets goal, reason) of one cell."""
    if not math.isfinite(ours):
        return math.nan, False, 'not measured'
    ratio = ours / thesis if thesis != 0 else math.copysign(math.inf, ours) if ours else 1.0
    if metric == 'overshoot_pct' and ours * thesis < 0:
        return ratio, False, f'sign differs (thesis {thesis:+.3g} %, ours {ours:+.3g} %)'
    magnitude = abs(ratio)
    if 1 / GOAL_FACTOR <= magnitude <= GOAL_FACTOR:
        return ratio, True, f'ratio {magnitude:.3g} within x{GOAL_FACTOR:g}'
    diff_nm = absolute_goal_distance_nm(metric, thesis, ours)
    if diff_nm is not None:
        if diff_nm <= GOAL_ABSOLUTE_NM:
            return ratio, True, (f'{diff_nm:.3g} nm off, within {GOAL_ABSOLUTE_NM:g} nm '
                                 f'(thesis under {GOAL_ABSOLUTE_BELOW_NM:g} nm)')
        return ratio, False, (f'ratio {magnitude:.3g} outside x{GOAL_FACTOR:g} and '
                              f'{diff_nm:.3g} nm off (> {GOAL_ABSOLUTE_NM:g} nm)')
    return ratio, False, f'ratio {magnitude:.3g} outside x{GOAL_FACTOR:g}'


def absolute_goal_distance_nm(metric: str, thesis: float, ours: float) -> float | None:
    """Return ``|ours - thesis|`` in nm where the goal's absolute rule applies, else None.

    It applies to an error column (``error_nm``, ``error_um``) whose thesis value is under
    :data:`GOAL_ABSOLUTE_BELOW_NM`.
    """
    if not metric.startswith('error_'):
        return None
    scale = 1e3 if metric == 'error_um' else 1.0
    if abs(thesis) * scale >= GOAL_ABSOLUTE_BELOW_NM:
        return None
    return abs(ours - thesis) * scale


def fidelity_cells(results: Mapping[str, Any], thesis: Mapping[str, Any]) -> list[FidelityCell]:
    """Compare every PC and SGC cell (error, settling time, overshoot) with the thesis.

    Only cells of controllers the campaign ran are listed; the misses come first, then
    table order.
    """
    cells = []
    for table, spec in thesis.get('tables', {}).items():
        ours_table = results.get('tables', {}).get(table)
        if ours_table is None:
            continue
        for controller in GOAL_CONTROLLERS:
            if controller not in spec or controller not in ours_table:
                continue
            for metric in GOAL_METRICS:
                thesis_value = _mean(spec[controller], metric)
                ours, note = _goal_value(ours_table[controller], metric)
                if thesis_value is None or ours is None:
                    continue
                ratio, meets, reason = _judge_cell(metric, thesis_value, ours)
                cells.append(FidelityCell(table, controller, metric, thesis_value, ours,
                                          ratio, meets, reason + note))
    cells.sort(key=lambda c: (c.meets_goal, table_sort_key(c.table),
                              GOAL_CONTROLLERS.index(c.controller),
                              GOAL_METRICS.index(c.metric)))
    return cells


def ordering_checks(results: Mapping[str, Any],
                    thesis: Mapping[str, Any]) -> list[OrderingCheck]:
    """Check, per table and goal metric, that ours ranks PC against SGC as the thesis does.

    Values compare signed (an undershoot is below an overshoot); a tie on either side counts
    as kept; a metric we could not measure (NaN) is not kept.
    """
    checks = []
    for table in sorted(thesis.get('tables', {}), key=table_sort_key):
        spec = thesis['tables'][table]
        ours_table = results.get('tables', {}).get(table)
        if ours_table is None or not all(c in spec and c in ours_table
                                         for c in GOAL_CONTROLLERS):
            continue
        for metric in GOAL_METRICS:
            values = [_mean(spec[c], metric) for c in ('proportional', 'switched')] + [
                _goal_value(ours_table[c], metric)[0] for c in ('proportional', 'switched')]
            if any(v is None for v in values):
                continue
            tp, ts, op, os_ = values
            thesis_order = order(tp, ts)
            if not (math.isfinite(op) and math.isfinite(os_)):
                checks.append(OrderingCheck(table, metric, tp, ts, op, os_, thesis_order,
                                            'n/a', False))
                continue
            ours_order = order(op, os_)
            checks.append(OrderingCheck(table, metric, tp, ts, op, os_, thesis_order,
                                        ours_order, ordering_kept(thesis_order, ours_order)))
    return checks


def fidelity_summary(results: Mapping[str, Any], thesis: Mapping[str, Any]) -> str:
    """Return 'fidelity: N/M cells meet the goal, K/L orderings kept'."""
    cells = fidelity_cells(results, thesis)
    checks = ordering_checks(results, thesis)
    return (f'fidelity: {sum(c.meets_goal for c in cells)}/{len(cells)} cells meet the goal, '
            f'{sum(c.kept for c in checks)}/{len(checks)} orderings kept')


def table_jobs(params: PlantParameters, seeds: Sequence[int],
               scenarios: Mapping[str, Scenario]) -> list[Job]:
    """One (scenario, controller, seed, params) per thesis-table scenario, PC/SGC and seed."""
    return [(s, c, seed, params) for s in scenarios.values() if s.table
            for c in TABLE_CONTROLLERS for seed in seeds]


def _measure(job: Job) -> RunMetrics:
    scenario, controller, seed, params = job
    return analyse_record(simulate(scenario, controller, seed, plant_parameters=params))


def simulate_runs(params: PlantParameters, seeds: Sequence[int], pool: Executor | None = None,
                  log: Log | None = print,
                  scenarios: Mapping[str, Scenario] | None = None) -> list[RunMetrics]:
    """Measure every thesis-table scenario with PC and SGC once per seed (progress to log).

    The runs go to ``pool`` when given (its processes), else run in this process.
    """
    work = table_jobs(params, seeds, scenarios or load_scenarios())
    runs: list[RunMetrics] = []
    started = time.perf_counter()
    step = max(1, len(work) // 10)
    for run in pool.map(_measure, work, chunksize=4) if pool else map(_measure, work):
        runs.append(run)
        if log and (len(runs) % step == 0 or len(runs) == len(work)):
            elapsed = time.perf_counter() - started
            log(f'[{len(runs):5d}/{len(work)}] runs measured, {elapsed:5.0f} s, eta '
                f'{elapsed / len(runs) * (len(work) - len(runs)):4.0f} s')
    return runs


def judge(runs: Sequence[RunMetrics], thesis: Mapping[str, Any]
          ) -> tuple[dict[str, Any], list[FidelityCell], list[OrderingCheck]]:
    """Return the runs' results document, goal cells and orderings, as the report has them."""
    results = results_document(runs, thesis)
    return results, fidelity_cells(results, thesis), ordering_checks(results, thesis)
