"""The held-out fidelity check: every goal cell over many runs and per block of 10 runs.

The all-runs mean of a cell, with its standard error, is what the simulator predicts; the
blocks of 10 consecutive seeds are independent repeats of the thesis's experiment, each
judged by the report's rule (docs/campaign.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from eha_sim.campaign.fidelity import (
    FidelityCell,
    claim_checks,
    claims_summary,
    judge,
    unevaluated_claims,
)
from eha_sim.campaign.measurement import RunMetrics
from eha_sim.campaign.report import fmt
from eha_sim.campaign.results import results_document

THESIS_REPEATS = 10
"""Runs per cell in the thesis (thesis_results.yaml: "mean and standard deviation over 10
repeated runs"): the size of one block."""


@dataclass(frozen=True)
class CellCheck:
    """One goal cell: the all-runs verdict, its standard error, and the blocks that met it."""

    cell: FidelityCell
    standard_error: float
    """Standard error of our mean (sample std over the square root of the runs)."""
    blocks_met: int
    """Blocks of :data:`THESIS_REPEATS` runs whose mean meets the goal."""


@dataclass(frozen=True)
class FidelityCheck:
    """The check's outcome over all runs and per block of :data:`THESIS_REPEATS` runs."""

    seeds: list[int]
    """The seeds judged, sorted: one run per cell each."""
    cells: list[CellCheck]
    orderings_kept: int
    orderings: int
    blocks: int
    blocks_all_cells: int
    """Blocks in which every cell meets the goal and every ordering is kept."""
    cells_met_per_block: list[int]

    @property
    def runs(self) -> int:
        """Runs per cell."""
        return len(self.seeds)

    @property
    def passed(self) -> bool:
        """Whether every cell and ordering of the all-runs means meets the goal."""
        return all(c.cell.meets_goal for c in self.cells) and \
            self.orderings_kept == self.orderings


def check(runs: Sequence[RunMetrics], thesis: Mapping[str, Any]) -> FidelityCheck:
    """Judge the all-runs means and each block of consecutive seeds by the report's rule."""
    results, cells, orderings = judge(runs, thesis)
    seeds = sorted({r.seed for r in runs})
    blocks = [set(seeds[i:i + THESIS_REPEATS])
              for i in range(0, len(seeds) - THESIS_REPEATS + 1, THESIS_REPEATS)]
    met = {_key(c): 0 for c in cells}
    all_cells = 0
    per_block = []
    for block in blocks:
        _, block_cells, block_orderings = judge([r for r in runs if r.seed in block], thesis)
        for c in block_cells:
            met[_key(c)] += c.meets_goal
        per_block.append(sum(c.meets_goal for c in block_cells))
        all_cells += per_block[-1] == len(block_cells) and all(o.kept for o in block_orderings)
    checked = [CellCheck(c, _standard_error(results, c), met[_key(c)]) for c in cells]
    checked.sort(key=lambda c: (c.cell.meets_goal, c.blocks_met))
    return FidelityCheck(seeds, checked, sum(o.kept for o in orderings), len(orderings),
                         len(blocks), all_cells, per_block)


def _key(cell: FidelityCell) -> tuple[str, str, str]:
    return cell.table, cell.controller, cell.metric


def _standard_error(results: Mapping[str, Any], cell: FidelityCell) -> float:
    entry = results['tables'][cell.table][cell.controller]
    std = entry[cell.metric][1]
    return math.nan if std is None else std / math.sqrt(entry['runs'])


def format_check(result: FidelityCheck) -> list[str]:
    """Return the check's printout: the verdict, the blocks, then one line per cell."""
    met = sum(c.cell.meets_goal for c in result.cells)
    first, last = result.seeds[0], result.seeds[-1]
    lines = [f'{result.runs}-run means (seeds {first}-{last}): {met}/{len(result.cells)} '
             f'cells meet the goal, {result.orderings_kept}/{result.orderings} orderings kept']
    if result.blocks:
        lines.append(
            f'{result.blocks} blocks of {THESIS_REPEATS} runs (the thesis\'s repeats): all '
            f'cells and orderings met in {result.blocks_all_cells}; cells met per block '
            f'{min(result.cells_met_per_block)}-{max(result.cells_met_per_block)} of '
            f'{len(result.cells)}')
    lines.append(f'{"table":6s} {"controller":12s} {"metric":13s} {"thesis":>9s} '
                 f'{"ours":>9s} {"SE":>8s} {"ratio":>6s} goal   blocks  reason')
    for c in result.cells:
        cell = c.cell
        blocks = f'{c.blocks_met}/{result.blocks}' if result.blocks else '-'
        lines.append(f'{cell.table:6s} {cell.controller:12s} {cell.metric:13s} '
                     f'{fmt(cell.thesis):>9s} {fmt(cell.ours):>9s} '
                     f'{fmt(c.standard_error):>8s} {fmt(cell.ratio):>6s} '
                     f'{"met   " if cell.meets_goal else "MISSED"} {blocks:>6s}  {cell.reason}')
    return lines


def format_claims(runs: Sequence[RunMetrics], thesis: Mapping[str, Any]) -> list[str]:
    """Return the text's claims about the fuzzy controller checked on the all-runs means.

    ``runs`` hold the PC/SGC table runs and the claims' fuzzy runs
    (:func:`~eha_sim.campaign.fidelity.claim_jobs`): a count, one line per claim, then the
    claims whose runs are missing.
    """
    results = results_document(runs, thesis)
    checks = claim_checks(results)
    seeds = sorted({r.seed for r in runs if r.controller == 'fuzzy'})
    where = f' (seeds {seeds[0]}-{seeds[-1]})' if seeds else ''
    lines = [claims_summary(checks) + where]
    lines += [f'{c.claim:26s} {c.table:5s} {"kept    " if c.kept else "NOT KEPT"}  {c.detail}'
              for c in checks]
    lines += [f'not evaluated: {line}' for line in unevaluated_claims(results)]
    return lines
