"""Fidelity runs: the thesis-table scenarios run with PC and SGC, judged as the report does."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor
from typing import Any

from eha_sim.batch.runner import simulate
from eha_sim.campaign.report import (
    FidelityCell,
    OrderingCheck,
    RunMetrics,
    analyse_record,
    fidelity_cells,
    ordering_checks,
    results_document,
)
from eha_sim.campaign.scenarios import Scenario, load_scenarios
from eha_sim.plant.model import PlantParameters

TABLE_CONTROLLERS = ('proportional', 'switched_gain')
"""Controllers with thesis rows to meet (the fuzzy rows are withheld)."""

Log = Callable[[str], None]
Job = tuple[Scenario, str, int, PlantParameters]
"""One batch run: scenario, controller, seed, plant parameters."""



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
