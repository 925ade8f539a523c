"""The campaign report: Markdown with the thesis's chapter 6 tables, figures and fidelity.

:func:`write_report` measures a campaign directory's bags (:mod:`.measurement`), aggregates
(:mod:`.results`) and judges them (:mod:`.fidelity`), and writes ``report/report.md``,
``report/results.json`` and ``report/figures/*.png`` (:mod:`.figures`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from eha_sim.campaign.analysis import DEFAULT_WINDOW, ORDERING_TIE
from eha_sim.campaign.fidelity import (
    GOAL_ABSOLUTE_BELOW_NM,
    GOAL_ABSOLUTE_NM,
    GOAL_CONTROLLERS,
    GOAL_FACTOR,
    ClaimCheck,
    FidelityCell,
    OrderingCheck,
    claim_checks,
    claims_summary,
    fidelity_cells,
    fidelity_summary,
    load_thesis_results,
    ordering_checks,
    unevaluated_claims,
)
from eha_sim.campaign.figures import write_figures
from eha_sim.campaign.measurement import Log, RunMetrics, analyse_campaign
from eha_sim.campaign.results import (
    SETTLE_COUNTING_UNSETTLED,
    group_runs,
    results_document,
    strict_json,
)

ROW_LABELS = {'fuzzy': 'Fuzzy', 'switched': 'Switched', 'proportional': 'Proportional',
              'load_compensated': 'Load-compensated'}


def fmt(value: float | None) -> str:
    """Format a number to 3 significant figures without an exponent ('n/a' for none)."""
    if value is None or not math.isfinite(value):
        return 'n/a'
    if value == 0:
        return '0'
    rounded = float(f'{value:.3g}')
    if abs(rounded) >= 1000:
        return f'{rounded:.0f}'
    return f'{value:#.3g}'.rstrip('.')


def fmt_pair(pair: Sequence[float | None] | float | None) -> str:
    """Format ``[mean, std]`` as 'mean ± std' (a single number as itself, none as '–')."""
    if pair is None:
        return '–'
    if isinstance(pair, int | float):
        return fmt(pair)
    return f'{fmt(pair[0])} ± {fmt(pair[1])}'


COLUMN_TITLES = {
    'settle_s': 'Mean settle time s', 'overshoot_pct': 'Mean overshoot %',
    'error_nm': 'Mean error nm', 'discrete_nm': 'Discrete mean error nm',
    'error_um': 'Mean error µm', 'discrete_um': 'Discrete mean error µm',
    'measured_ptp_nm': 'Measured p-p nm', 'measured_rms_nm': 'Measured RMS nm',
    'true_ptp_nm': 'True p-p nm', 'true_rms_nm': 'True RMS nm',
    'peak_deviation_nm': 'Peak deviation per blow nm', 'recovery_s': 'Recovery time s',
}


def _table_columns(entry: Mapping[str, Any], spec: Mapping[str, Any]) -> list[str]:
    """Return the thesis table's columns (its PC/SGC metric keys, plus the discrete one)."""
    units = entry['units']
    thesis_cols = [k for c in GOAL_CONTROLLERS for k in spec.get(c, {})]
    if not thesis_cols:
        thesis_cols = (['settle_s', 'overshoot_pct'] if entry['kind'] == 'step' else [])
        thesis_cols += [f'error_{units}']
    thesis_cols.append(f'discrete_{units}')
    return list(dict.fromkeys(thesis_cols))


_NON_FINITE = {'settle_s': 'never settled', 'recovery_s': 'never recovered'}


def _cell(entry: Mapping[str, Any], name: str) -> str:
    pair = entry.get(name)
    missing = entry.get('non_finite', {}).get(name)
    if not missing or name not in _NON_FINITE:
        return fmt_pair(pair)
    of = f'{missing} of {entry["runs"]}'
    if pair is None or pair[0] is None:
        return f'{_NON_FINITE[name]} ({of})'
    return f'{fmt_pair(pair)} ({of} {_NON_FINITE[name]})'


def _table_markdown(table: str, entry: Mapping[str, Any], spec: Mapping[str, Any]) -> list[str]:
    columns = _table_columns(entry, spec)
    what = (f'steady-state error over the last {entry["window_s"]:g} s of each run'
            if entry['kind'] == 'step' else
            'error magnitude at the sine peaks, first cycle skipped')
    lines = [f'### Table {table} — {entry["title"]} (`{entry["scenario"]}`)', '',
             f'Error: {what}.', '',
             '| Controller | ' + ' | '.join(COLUMN_TITLES.get(c, c) for c in columns) + ' |',
             '|---' * (len(columns) + 1) + '|']
    keys = ['fuzzy', 'switched', 'proportional']
    keys += sorted(k for k in entry if isinstance(entry[k], dict) and 'runs' in entry[k]
                   and k not in keys)
    for key in keys:
        ours = entry.get(key)
        base = key.removesuffix('_live')
        label = ROW_LABELS.get(base, base) + (' (live graph)' if key.endswith('_live') else '')
        if ours is not None:
            lines.append(f'| {label} — ours (n={ours["runs"]}) | '
                         + ' | '.join(_cell(ours, c) for c in columns) + ' |')
        if key in GOAL_CONTROLLERS and key in spec:
            lines.append(f'| {label} — thesis | '
                         + ' | '.join(fmt_pair(spec[key].get(c)) for c in columns) + ' |')
    return [*lines, '']


def _scenario_markdown(name: str, entry: Mapping[str, Any]) -> list[str]:
    columns = list(dict.fromkeys(k for v in entry['variants'].values() for k in v
                                 if k not in ('runs', 'non_finite', SETTLE_COUNTING_UNSETTLED)))
    window = entry.get('window_s', DEFAULT_WINDOW)
    note = {'step': f'steady-state error over the last {window:g} s',
            'sine': 'error at the sine peaks, first cycle skipped',
            'drift': 'motion about the first sample, open loop',
            'disturbance': 'pooled over every blow of every run; recovery to within the band'}
    lines = [f'### {entry["title"]} (`{name}`)', '', f'Metrics: {note.get(entry["kind"], "")}.',
             '', '| Variant | ' + ' | '.join(COLUMN_TITLES.get(c, c) for c in columns) + ' |',
             '|---' * (len(columns) + 1) + '|']
    for variant, values in entry['variants'].items():
        lines.append(f'| {variant} (n={values["runs"]}) | '
                     + ' | '.join(_cell(values, c) for c in columns) + ' |')
    return [*lines, '']


def _campaign_markdown(campaign_dir: Path, runs: Sequence[RunMetrics]) -> list[str]:
    analysed = [r for r in runs if not r.skipped]
    modes: dict[str, int] = {}
    for run in analysed:
        modes[run.mode] = modes.get(run.mode, 0) + 1
    scenarios = sorted({r.scenario for r in analysed})
    simulated = sum(float(r.definition.get('duration', 0.0)) for r in analysed)
    lines = ['## Campaign', '',
             f'- directory: `{campaign_dir}`',
             f'- runs analysed: {len(analysed)} '
             f'({", ".join(f"{n} {m}" for m, n in sorted(modes.items())) or "none"}), '
             f'skipped: {len(runs) - len(analysed)}',
             f'- scenarios: {", ".join(scenarios) or "none"}',
             f'- experiment time recorded: {simulated:g} s']
    info_path = campaign_dir / 'campaign.json'
    if info_path.exists():
        info = json.loads(info_path.read_text(encoding='utf8'))
        if 'started' in info:
            lines.append(f'- started: {info["started"]}')
        if 'wall_time_s' in info:
            lines.append(f'- wall time: {float(info["wall_time_s"]):.1f} s')
    return [*lines, '']


METHOD_NOTES = [
    '## Method', '',
    '- Values are the mean ± sample standard deviation over the runs, as the thesis '
    'reports its 10 runs; n is the number of runs.',
    '- Settling time: the time on the run\'s clock (t = 0 at the record\'s start, the step '
    '1 s later, as the thesis\'s numbers read) from which the measured position stays '
    'within ±50 nm of its steady-state value (one encoder count when the scale is coarser); '
    'runs that never settle are counted apart. Overshoot: (peak − final reference) / step '
    '× 100, negative for an undershoot.',
    '- Steady-state error: |final reference − mean measured position| over the last W s '
    'of the run; W is the scenario\'s metrics.window, stated with each table.',
    '- Sine error: at each peak of the sine after the first cycle, the reference\'s peak '
    'minus the response\'s peak in that half-cycle, averaged (the thesis\'s "errors evaluated '
    'at the sinusoidal peaks").',
    '- Table 6.12\'s "mean relative error": the step\'s own error, |(final - before the step) '
    '- step|, since the spring already holds the load ~18 um short before it.',
    '- Discrete mean error: the mean and the std each rounded to the encoder\'s 50 nm '
    'increment (half-way values up, section 6.1). The thesis\'s own discrete std column is '
    'not consistently derivable from its mean error and std (e.g. Table 6.4 SGC 50 ± 0 → '
    '50 ± 25, Table 6.11 SGC 1.725 µm), so it is shown but not compared.',
    '- Thesis rows: the measured PC/SGC values of thesis_results.yaml; the thesis\'s fuzzy '
    'rows are withheld (held-out validation), so the fuzzy rows are ours alone.', '',
]


def _fidelity_markdown(summary: str, cells: Sequence[FidelityCell],
                       checks: Sequence[OrderingCheck],
                       claims: Sequence[ClaimCheck], unevaluated: Sequence[str]) -> list[str]:
    lines = ['## Fidelity', '', f'**{summary}**', '',
             f'Goal per proportional and switched-gain cell (error, settling time, '
             f'overshoot): our mean within a factor of {GOAL_FACTOR:g} of the thesis\'s, or '
             f'within {GOAL_ABSOLUTE_NM:g} nm where the thesis\'s value is under '
             f'{GOAL_ABSOLUTE_BELOW_NM:g} nm; overshoot by magnitude with the sign required '
             f'to match; discrete columns are not part of the goal. Misses first. A mean of '
             f'a few runs scatters with the seeds: `ros2 run eha_sim fidelity_check` judges '
             f'the simulator on 100 runs per cell on seeds the fit never saw.', '']
    if cells:
        lines += ['| Table | Controller | Metric | Thesis | Ours | Ratio | Goal | Reason |',
                  '|---|---|---|---|---|---|---|---|']
        lines += [f'| {c.table} | {c.controller} | {c.metric} | {fmt(c.thesis)} | '
                  f'{fmt(c.ours)} | {fmt(c.ratio)} | {"met" if c.meets_goal else "MISSED"} | '
                  f'{c.reason} |' for c in cells]
        lines.append('')
    if checks:
        lines += ['Orderings (PC against SGC, signed values; ~ is a tie within '
                  f'{ORDERING_TIE:.0%}, which counts as kept):', '',
                  '| Table | Metric | Thesis PC | Thesis SGC | Thesis | Ours PC | Ours SGC | '
                  'Ours | Kept |', '|---|---|---|---|---|---|---|---|---|']
        lines += [f'| {c.table} | {c.metric} | {fmt(c.thesis_proportional)} | '
                  f'{fmt(c.thesis_switched)} | PC {c.thesis_order} SGC | '
                  f'{fmt(c.ours_proportional)} | {fmt(c.ours_switched)} | '
                  f'PC {c.ours_order} SGC | {"yes" if c.kept else "NO"} |' for c in checks]
        lines.append('')
    if not cells:
        lines += ['No proportional or switched-gain runs of a thesis table: nothing to '
                  'compare.', '']
    if claims:
        lines += [f'**{claims_summary(claims)}** (the thesis text, not its withheld fuzzy '
                  'rows: the simulator\'s prediction for a controller it was not fitted on)',
                  '', '| Claim | Table | Kept | Measure | Thesis text |', '|---|---|---|---|---|']
        lines += [f'| {c.claim} | {c.table} | {"yes" if c.kept else "NO"} | {c.detail} | '
                  f'"{c.quote}" |' for c in claims]
        lines.append('')
    if unevaluated:
        lines += ['Text claims not evaluated, their runs not selected in this campaign '
                  '(`experiment --full` runs them all): ' + '; '.join(unevaluated) + '.', '']
    return lines


def _skipped_markdown(runs: Sequence[RunMetrics], campaign_dir: Path) -> list[str]:
    skipped = [r for r in runs if r.skipped]
    if not skipped:
        return []
    lines = ['## Skipped runs', '']
    for run in skipped:
        label = run.bag_label(campaign_dir) or f'{run.scenario}/{run.variant} seed {run.seed}'
        lines.append(f'- `{label}`: {run.skipped}')
    return [*lines, '']


def write_report(campaign_dir: Path | str, thesis: Mapping[str, Any] | None = None,
                 log: Log | None = print, jobs: int = 1) -> Path:
    """Analyse a campaign and write report/report.md, results.json and figures; return the .md.

    ``thesis`` defaults to :func:`load_thesis_results`; ``jobs`` processes read the bags.
    """
    campaign_dir = Path(campaign_dir)
    thesis = thesis if thesis is not None else load_thesis_results()
    runs = analyse_campaign(campaign_dir, log=log, jobs=jobs)
    report_dir = campaign_dir / 'report'
    report_dir.mkdir(parents=True, exist_ok=True)
    results = results_document(runs, thesis, campaign_dir)
    cells = fidelity_cells(results, thesis)
    checks = ordering_checks(results, thesis)
    claims = claim_checks(results)
    unevaluated = unevaluated_claims(results)
    summary = fidelity_summary(results, thesis)
    results['fidelity'] = strict_json({
        'summary': summary, 'cells': [vars(c) for c in cells],
        'orderings': [vars(c) for c in checks], 'claims': [vars(c) for c in claims],
        'claims_not_evaluated': unevaluated})
    (report_dir / 'results.json').write_text(json.dumps(results, indent=1) + '\n',
                                             encoding='utf8')
    figures = write_figures(group_runs(runs), report_dir / 'figures', log=log)

    lines = [f'# EHA experiment report: {campaign_dir.name}', '',
             f'{summary}', '']
    lines += _campaign_markdown(campaign_dir, runs)
    lines += METHOD_NOTES
    if results['tables']:
        lines += ['## Thesis tables', '']
        for table, entry in results['tables'].items():
            lines += _table_markdown(table, entry, thesis.get('tables', {}).get(table, {}))
    if results['scenarios']:
        lines += ['## Other scenarios', '']
        for name, entry in results['scenarios'].items():
            lines += _scenario_markdown(name, entry)
    if figures:
        lines += ['## Figures', '']
        for caption, path in figures:
            lines += [f'![{caption}](figures/{path.name})', '', f'*{caption}*', '']
    lines += _fidelity_markdown(summary, cells, checks, claims, unevaluated)
    lines += _skipped_markdown(runs, campaign_dir)
    path = report_dir / 'report.md'
    path.write_text('\n'.join(lines), encoding='utf8')
    if log is not None:
        log(f'report: {summary}' + (f'; {claims_summary(claims)}' if claims else ''))
    return path
