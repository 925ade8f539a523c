"""The fidelity goal: our proportional and switched-gain means judged against the thesis's.

Per cell (error, settling time, overshoot) and per PC/SGC ordering, as docs/campaign.md
states the rule; the thesis text's qualitative claims about the fuzzy controller as checks
(:func:`claim_checks`); :func:`simulate_runs` and :func:`judge` run and judge the
thesis-table scenarios in memory for ``fidelity_check`` and ``calibrate``.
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
from eha_sim.campaign.scenarios import THESIS_TABLES, Scenario, load_scenarios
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

Job = tuple[Scenario, str, Mapping[str, Any], int, PlantParameters]
"""One batch run: scenario, controller, its parameters, seed, plant parameters."""

UNTHRESHOLDED_KEY = 'fuzzy_motor_speed_threshold0'
"""results.json key of the fuzzy controller without section 5.8's motor-speed threshold
(``motor_speed_threshold: 0``, the variant's name)."""
TOO_SLOW_TABLES = ('6.1', '6.4')
"""Tables the "too slow" claim is checked on: their scenarios run the unthresholded fuzzy
controller beside the fuzzy one (``controller_variants`` in ``scenarios/thesis.yaml``)."""
TOO_SLOW_FACTOR = 2.0
"""Without the threshold the error is at least this many times the thresholded one..."""
TOO_SLOW_MARGIN_NM = 50.0
"""... and at least this much (one encoder increment) larger: 'markedly slower'."""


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


@dataclass(frozen=True)
class ClaimCheck:
    """One qualitative claim of the thesis's text about the fuzzy controller, checked."""

    claim: str
    table: str
    quote: str
    fuzzy: float
    other: float
    kept: bool
    detail: str


QUOTES = {
    'best': 'the fuzzy controller was superior than the performance of the EHA when using '
            'the switched-gain or proportional controllers for all cases investigated '
            '(chapter 7)',
    'faster': 'It has a faster and more consistent settling time (Table 6.1)',
    'overshoot_6.1': 'The percent overshoot with the FLC is also lower and more consistent '
                     'than with the SGC (Table 6.1)',
    'overshoot_6.2': 'the FLC results in smaller overshoot of the desired position than the '
                     'SGC (Table 6.2)',
    'superior_6.3': 'the settling time and percent overshoot of the FLC is superior to the '
                    'SGC (Table 6.3)',
    'too_slow': 'Motor speeds lower than this resulted in actuator motion too slow to correct '
                'positional errors in an acceptable amount time (section 5.8)',
}
"""The text each claim checks, quoted from the thesis."""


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


def _error_nm(entry: Any) -> float | None:
    for metric, scale in (('error_nm', 1.0), ('error_um', 1e3)):
        value = _mean(entry, metric)
        if value is not None:
            return value * scale
    return None


def _std(entry: Any, metric: str) -> float:
    value = entry.get(metric) if isinstance(entry, Mapping) else None
    if isinstance(value, list | tuple) and len(value) > 1 and value[1] is not None:
        return float(value[1])
    return math.nan


def _unsettled(entry: Any) -> int:
    return int(entry.get('non_finite', {}).get('settle_s', 0)) if isinstance(
        entry, Mapping) else 0


def _below(claim: str, table: str, fuzzy: float | None, other: float | None,
           what: str) -> ClaimCheck | None:
    """Check 'the fuzzy value is below the other' (NaN on either side: not kept)."""
    if fuzzy is None or other is None:
        return None
    kept = math.isfinite(fuzzy) and math.isfinite(other) and fuzzy < other
    return ClaimCheck(claim, table, QUOTES[claim.split(' ')[0]], fuzzy, other, kept,
                      f'{what}: fuzzy {fuzzy:.4g}, other {other:.4g}')


CLAIM_RUNS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    'best': (THESIS_TABLES, ('fuzzy', 'switched', 'proportional')),
    'faster': (('6.1',), ('fuzzy', 'switched', 'proportional')),
    'overshoot_6.1': (('6.1',), ('fuzzy', 'switched')),
    'overshoot_6.2': (('6.2',), ('fuzzy', 'switched')),
    'superior_6.3': (('6.3',), ('fuzzy', 'switched')),
    'too_slow': (TOO_SLOW_TABLES, ('fuzzy', UNTHRESHOLDED_KEY)),
}
"""Per claim (a :data:`QUOTES` key): the tables it is checked on and the results.json
controller keys it needs there."""

RUN_NAMES = {'fuzzy': 'fuzzy', 'switched': 'switched-gain', 'proportional': 'proportional',
             UNTHRESHOLDED_KEY: 'fuzzy without the 1 rpm threshold'}
"""How a missing controller key is named when a claim cannot be evaluated."""


def _check_claim(claim: str, table: str, entry: Mapping[str, Any]) -> list[ClaimCheck | None]:
    """Check one claim on one table whose entry holds every run it needs."""
    fuzzy = entry['fuzzy']
    if claim == 'best':
        others = [entry[c] for c in ('switched', 'proportional')]
        return [_below('best', table, _error_nm(fuzzy), min(_error_nm(o) for o in others),
                       'mean error nm')]
    if claim == 'faster':
        group = [entry[c] for c in ('fuzzy', 'switched', 'proportional')]
        settle = [_goal_value(e, 'settle_s')[0] for e in group]
        spread = [_std(e, 'settle_s') + 1e9 * _unsettled(e) for e in group]
        return [_below('faster 6.1 mean', table, settle[0], min(settle[1:]),
                       'mean settling s'),
                _below('faster 6.1 spread', table, spread[0], min(spread[1:]),
                       'settling std s (+1e9 per unsettled run)')]
    if claim == 'too_slow':
        on, off = _error_nm(fuzzy), _error_nm(entry[UNTHRESHOLDED_KEY])
        if on is None or off is None:
            return []
        kept = off >= max(TOO_SLOW_FACTOR * on, on + TOO_SLOW_MARGIN_NM)
        return [ClaimCheck('too_slow', table, QUOTES['too_slow'], on, off, kept,
                           f'mean error nm: 1 rpm threshold {on:.4g}, none {off:.4g}')]
    switched = entry['switched']
    mean = [abs(v) if v is not None else None
            for v in (_mean(fuzzy, 'overshoot_pct'), _mean(switched, 'overshoot_pct'))]
    checks = [_below(f'{claim} overshoot', table, *mean, '|mean overshoot| %')]
    if table == '6.1':
        checks.append(_below(f'{claim} spread', table, _std(fuzzy, 'overshoot_pct'),
                             _std(switched, 'overshoot_pct'), 'overshoot std %'))
    if table == '6.3':
        checks.append(_below(f'{claim} settling', table, _goal_value(fuzzy, 'settle_s')[0],
                             _goal_value(switched, 'settle_s')[0], 'mean settling s'))
    return checks


def claim_checks(results: Mapping[str, Any]) -> list[ClaimCheck]:
    """Check the text's claims about the fuzzy controller on a results document.

    Only claims whose runs (:data:`CLAIM_RUNS`) the results hold are listed: lowest mean
    steady-state error in every table (ties go against it); Table 6.1's shorter mean
    settling time (unsettled runs at the record's end) and smaller spread than both other
    controllers, and smaller, more consistent overshoot than the SGC; Table 6.2's and 6.3's
    smaller overshoot and 6.3's shorter settling than the SGC; and "too slow" without the
    threshold: the unthresholded error at least :data:`TOO_SLOW_FACTOR` times and
    :data:`TOO_SLOW_MARGIN_NM` above the thresholded one.
    """
    checks: list[ClaimCheck | None] = []
    tables = results.get('tables', {})
    for table in sorted(tables, key=table_sort_key):
        entry = tables[table]
        for claim, (claim_tables, needs) in CLAIM_RUNS.items():
            if table in claim_tables and all(k in entry for k in needs):
                checks += _check_claim(claim, table, entry)
    return [c for c in checks if c is not None]


def unevaluated_claims(results: Mapping[str, Any]) -> list[str]:
    """Name the claims on the results' tables that could not be checked, and the runs missing.

    A claim is listed for every table of the results it applies to whose runs
    (:data:`CLAIM_RUNS`) were not all selected, e.g. ``too_slow (6.4): no fuzzy without the
    1 rpm threshold runs``.
    """
    missing = []
    tables = results.get('tables', {})
    for table in sorted(tables, key=table_sort_key):
        for claim, (claim_tables, needs) in CLAIM_RUNS.items():
            absent = [RUN_NAMES[k] for k in needs if k not in tables[table]]
            if table in claim_tables and absent:
                missing.append(f'{claim} ({table}): no {", ".join(absent)} runs')
    return missing


def claims_summary(checks: Sequence[ClaimCheck]) -> str:
    """Return 'text claims: K/N kept'."""
    return f'text claims about the fuzzy controller: {sum(c.kept for c in checks)}/' \
        f'{len(checks)} kept'


def fidelity_summary(results: Mapping[str, Any], thesis: Mapping[str, Any]) -> str:
    """Return 'fidelity: N/M cells meet the goal, K/L orderings kept'."""
    cells = fidelity_cells(results, thesis)
    checks = ordering_checks(results, thesis)
    return (f'fidelity: {sum(c.meets_goal for c in cells)}/{len(cells)} cells meet the goal, '
            f'{sum(c.kept for c in checks)}/{len(checks)} orderings kept')


def table_jobs(params: PlantParameters, seeds: Sequence[int],
               scenarios: Mapping[str, Scenario]) -> list[Job]:
    """One job per thesis-table scenario, PC/SGC and seed."""
    return [(s, c, {}, seed, params) for s in scenarios.values() if s.table
            for c in TABLE_CONTROLLERS for seed in seeds]


def claim_jobs(params: PlantParameters, seeds: Sequence[int],
               scenarios: Mapping[str, Scenario]) -> list[Job]:
    """Return the claims' fuzzy runs: every fuzzy variant of every thesis-table scenario."""
    return [(s, c, p, seed, params) for s in scenarios.values() if s.table
            for c, p in s.runs() if c == 'fuzzy' for seed in seeds]


def _measure(job: Job) -> RunMetrics:
    scenario, controller, controller_parameters, seed, params = job
    return analyse_record(simulate(scenario, controller, seed, dict(controller_parameters),
                                   plant_parameters=params))


def _measure_jobs(work: Sequence[Job], pool: Executor | None, log: Log | None
                  ) -> list[RunMetrics]:
    """Measure ``work`` in ``pool``'s processes when given, else here (progress to log)."""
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


def simulate_runs(params: PlantParameters, seeds: Sequence[int], pool: Executor | None = None,
                  log: Log | None = print,
                  scenarios: Mapping[str, Scenario] | None = None) -> list[RunMetrics]:
    """Measure every thesis-table scenario with PC and SGC once per seed (progress to log).

    The runs go to ``pool`` when given (its processes), else run in this process.
    """
    return _measure_jobs(table_jobs(params, seeds, scenarios or load_scenarios()), pool, log)


def simulate_claim_runs(params: PlantParameters, seeds: Sequence[int],
                        pool: Executor | None = None,
                        scenarios: Mapping[str, Scenario] | None = None,
                        log: Log | None = None) -> list[RunMetrics]:
    """Measure :func:`claim_jobs` (in ``pool``'s processes when given; progress to log)."""
    return _measure_jobs(claim_jobs(params, seeds, scenarios or load_scenarios()), pool, log)


def judge(runs: Sequence[RunMetrics], thesis: Mapping[str, Any]
          ) -> tuple[dict[str, Any], list[FidelityCell], list[OrderingCheck]]:
    """Return the runs' results document, goal cells and orderings, as the report has them."""
    results = results_document(runs, thesis)
    return results, fidelity_cells(results, thesis), ordering_checks(results, thesis)
