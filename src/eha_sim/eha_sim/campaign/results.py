"""Measured runs grouped per (scenario, variant, mode) and the campaign's results.json.

Runs aggregate as mean and sample standard deviation, the thesis's "mean +- std"; tables are
keyed as ``config/thesis_results.yaml`` keys them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from eha_sim.campaign.analysis import DEFAULT_WINDOW, discrete, mean_std, settle_mean
from eha_sim.campaign.measurement import INCREMENT_NM, RunMetrics
from eha_sim.campaign.traces import RunTrace

TABLE_KEYS = {'proportional': 'proportional', 'switched_gain': 'switched', 'fuzzy': 'fuzzy'}
"""Controller names as thesis_results.yaml keys them."""
SHORT_LABELS = {'proportional': 'PC', 'switched_gain': 'SGC', 'fuzzy': 'FLC',
                'nonlinear_pi': 'nonlinear PI', 'open_loop': 'open loop',
                'load_compensated': 'load-compensated'}
CONTROLLER_ORDER = ('fuzzy', 'switched_gain', 'proportional', 'nonlinear_pi', 'open_loop')
SETTLE_COUNTING_UNSETTLED = 'settle_s_counting_unsettled'
"""results.json key of a group's mean settling time with its never-settled runs counted at
the record's end (:func:`~eha_sim.campaign.analysis.settle_mean`): what the fidelity goal
judges."""


@dataclass
class Group:
    """Runs of one (scenario, variant, mode) and their mean and sample std per metric."""

    scenario: str
    variant: str
    controller: str
    mode: str
    table: str | None
    title: str
    kind: str
    link: str
    definition: dict[str, Any]
    runs: list[RunMetrics]
    stats: dict[str, tuple[float, float]]
    non_finite: dict[str, int]

    @property
    def label(self) -> str:
        """Return a short label: controller (and parameters), '(live)' for live runs."""
        label = SHORT_LABELS.get(self.controller, self.controller)
        params = self.runs[0].parameters
        if params:
            label += ' ' + ', '.join(f'{k}={v:g}' if isinstance(v, float) else f'{k}={v}'
                                     for k, v in sorted(params.items()))
        return label + (' (live)' if self.mode == 'live' else '')

    @property
    def representative(self) -> RunTrace | None:
        """Return the trace of the group's first run (the one the figures show)."""
        return next((r.trace for r in self.runs if r.trace is not None), None)

    @property
    def window(self) -> float:
        """Return the steady-state window [s] of the scenario's step metrics."""
        return float(self.definition['metrics'].get('window', DEFAULT_WINDOW))


def _controller_rank(controller: str) -> int:
    return CONTROLLER_ORDER.index(controller) if controller in CONTROLLER_ORDER else len(
        CONTROLLER_ORDER)


def _parameter_key(parameters: Mapping[str, Any]) -> list[tuple[str, float, str]]:
    """Sort key of controller parameters: numbers by value, others by text."""
    return [(k, float(v) if isinstance(v, int | float) else math.inf, str(v))
            for k, v in sorted(parameters.items())]


def group_runs(runs: Sequence[RunMetrics]) -> list[Group]:
    """Aggregate analysed runs per (scenario, variant, mode): mean and sample std.

    List-valued metrics (one value per hammer blow) pool every blow of every run.
    """
    by_key: dict[tuple[str, str, str], list[RunMetrics]] = {}
    for run in runs:
        if not run.skipped:
            by_key.setdefault(run.group, []).append(run)
    groups = []
    for (scenario, variant, mode), members in by_key.items():
        names = list(dict.fromkeys(k for r in members for k in r.values))
        stats, non_finite = {}, {}
        for name in names:
            pooled = []
            for r in members:
                value = r.values.get(name, math.nan)
                pooled.extend(value if isinstance(value, list) else [value])
            arr = np.asarray(pooled, dtype=float)
            stats[name] = mean_std(arr)
            non_finite[name] = int(np.count_nonzero(~np.isfinite(arr)))
        first = members[0]
        groups.append(Group(scenario, variant, first.controller, mode, first.table,
                            first.title, first.kind, first.link, first.definition, members,
                            stats, non_finite))
    groups.sort(key=lambda g: (g.scenario, _controller_rank(g.controller),
                               _parameter_key(g.runs[0].parameters), g.mode))
    return groups


def table_sort_key(table: str) -> tuple[int, ...]:
    """Sort key of a thesis table number: '6.2' before '6.10'."""
    return tuple(int(p) if p.isdigit() else 0 for p in table.split('.'))


def table_key(group: Group) -> str:
    """Return the results.json controller key of a group: thesis names, ``_live`` suffix."""
    key = TABLE_KEYS.get(group.variant, group.variant)
    return key + ('_live' if group.mode == 'live' else '')


def _pair(stats: tuple[float, float], scale: float = 1.0) -> list[float | None]:
    return [None if not math.isfinite(v) else v * scale for v in stats]


def _group_document(group: Group, units: str) -> dict[str, Any]:
    """Return a group's metrics, lengths in ``units`` (nm or um), thesis metric names."""
    scale = 1e-3 if units == 'um' else 1.0
    doc: dict[str, Any] = {'runs': len(group.runs)}
    for name, stats in group.stats.items():
        if name == 'discrete_nm':
            continue
        if name.endswith('_nm'):
            doc[name[:-3] + '_' + units] = _pair(stats, scale)
        else:
            doc[name] = _pair(stats)
        if group.non_finite.get(name):
            doc.setdefault('non_finite', {})[name] = group.non_finite[name]
    if group.non_finite.get('settle_s'):
        doc[SETTLE_COUNTING_UNSETTLED] = settle_mean(
            [r.values.get('settle_s', math.nan) for r in group.runs],
            float(group.definition['duration']))
    if 'error_nm' in group.stats:
        mean, std = group.stats['error_nm']
        doc['discrete_' + units] = _pair(
            (discrete(mean, INCREMENT_NM), discrete(std, INCREMENT_NM)), scale)
    return doc


def _run_document(run: RunMetrics, campaign_dir: Path) -> dict[str, Any]:
    doc: dict[str, Any] = {'bag': run.bag_label(campaign_dir), 'scenario': run.scenario,
                           'variant': run.variant, 'controller': run.controller,
                           'seed': run.seed, 'mode': run.mode, 'table': run.table}
    if run.skipped:
        doc['skipped'] = run.skipped
    else:
        doc['values'] = run.values
        if run.notes:
            doc['notes'] = run.notes
    return doc


def strict_json(value: Any) -> Any:
    """Return ``value`` with NaN and infinities replaced by None (strict JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict_json(v) for v in value]
    return value


def results_document(runs: Sequence[RunMetrics], thesis: Mapping[str, Any],
                     campaign_dir: Path | str = '.') -> dict[str, Any]:
    """Build results.json: ``tables`` keyed like thesis_results.yaml, ``scenarios``, ``runs``.

    A table's entry holds one key per controller (``fuzzy``, ``switched``,
    ``proportional``; ``<key>_live`` for live runs; other variants by name) with
    ``[mean, std]`` per metric. When several scenarios claim one table, the first by name
    fills it and the others go to ``scenarios``.
    """
    campaign_dir = Path(campaign_dir)
    thesis_tables = thesis.get('tables', {})
    tables: dict[str, Any] = {}
    scenarios: dict[str, Any] = {}
    owner: dict[str, str] = {}
    for group in group_runs(runs):
        table = group.table
        if table is not None and owner.setdefault(table, group.scenario) == group.scenario:
            spec = thesis_tables.get(table, {})
            units = spec.get('units', 'nm')
            entry = tables.setdefault(table, {
                'test': spec.get('test', group.scenario), 'load': spec.get('load'),
                'scenario': group.scenario, 'title': group.title, 'kind': group.kind,
                'units': units})
            if group.kind == 'step':
                entry['window_s'] = group.window
            entry[table_key(group)] = _group_document(group, units)
        else:
            entry = scenarios.setdefault(group.scenario, {
                'title': group.title, 'kind': group.kind, 'table': table, 'variants': {}})
            if group.kind == 'step':
                entry['window_s'] = group.window
            key = group.variant + ('_live' if group.mode == 'live' else '')
            entry['variants'][key] = _group_document(group, 'nm')
    ordered = {k: tables[k] for k in sorted(tables, key=table_sort_key)}
    return strict_json({'tables': ordered, 'scenarios': scenarios,
                        'runs': [_run_document(r, campaign_dir) for r in runs]})
