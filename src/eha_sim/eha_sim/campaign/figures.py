"""The campaign report's figures, in the style of the thesis's chapter 6 and appendix D.

Drawn from each group's representative run (its first): full-scale responses with Kp(t),
micro-scale steady-state and peak-error views, parameter sweeps, the hammer test and the
open-loop drift.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eha_controller.reference import Sine, Step
from eha_sim.campaign.analysis import ENCODER_INCREMENT, sine_peak_times, steady_state_value
from eha_sim.campaign.measurement import DEFAULT_BAND, Log
from eha_sim.campaign.results import Group, table_sort_key
from eha_sim.campaign.scenarios import THESIS_TABLES, Scenario, run_scenario
from eha_sim.campaign.traces import RunTrace

FULL_SCALE_FIGURES = {'6.1': '6.2', '6.7': '6.12', '6.8': '6.16', '6.9': '6.21',
                      '6.13': '6.28', '6.14': '6.29'}
"""Thesis figure of the full-scale FLC response with Kp(t), per table."""
STEADY_FIGURES = {'6.1': '6.3-6.5', '6.2': '6.6-6.8', '6.3': '6.9-6.11', '6.7': '6.13-6.15',
                  '6.8': '6.17-6.19', '6.9': '6.22-6.24', '6.10': '6.25-6.27'}
"""Thesis figures of the micro-scale steady-state views, per table (others: appendix C)."""


def _figure(rows: int = 1, cols: int = 1, width: float = 7.0, height: float = 3.2,
            **kwargs: Any) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height * rows), layout='constrained')
    return fig, fig.subplots(rows, cols, squeeze=False, **kwargs)


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def _full_scale_figure(group: Group, trace: RunTrace, path: Path, figure: str) -> Path:
    fig, axes = _figure(height=3.6)
    ax = axes[0, 0]
    ax.plot(trace.time, trace.position * 1e3, 'k-', lw=1.2, label='displacement')
    ax.plot(trace.time, trace.reference * 1e3, color='0.6', lw=0.8, label='reference')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('position [mm]')
    gain_ax = ax.twinx()
    gain_ax.plot(trace.time, trace.gain, 'k--', lw=1.0, label='Kp')
    gain_ax.set_ylabel('proportional gain Kp [V/m]')
    ax.set_title(f'{group.title}: {group.label} (thesis Fig. {figure} style)')
    lines = ax.get_lines() + gain_ax.get_lines()
    ax.legend(lines, [line.get_label() for line in lines], loc='lower right', fontsize=8)
    return _save(fig, path)


STEADY_VIEW = 2e-6
"""The micro-scale views start where the position first comes within this [m] (or within
the step, if smaller) of its steady-state value."""
SWEEP_VIEW = 10e-6
"""The same for the parameter sweep (appendix D Fig. 11 shows the approach too)."""


def _steady_region(trace: RunTrace, step: Step, window: float, view: float) -> np.ndarray:
    """Return the samples from the first approach to within ``view`` of the steady state."""
    steady = steady_state_value(trace.time, trace.position, window)
    after = trace.time >= step.delay
    near = np.abs(trace.position - steady) <= min(abs(step.amplitude), view)
    hits = np.nonzero(after & near)[0]
    start = hits[0] if hits.size else np.nonzero(after)[0][0]
    return np.arange(start, trace.time.size)


def _step_of(group: Group) -> Step:
    step = _scenario_of(group).make_reference()
    if not isinstance(step, Step):
        msg = f'scenario {group.scenario!r}: a step figure needs a step reference'
        raise ValueError(msg)
    return step


def _steady_figure(scenario_groups: list[Group], path: Path, title: str) -> Path:
    fig, axes = _figure(len(scenario_groups), 1, height=2.4, sharex=True)
    panels = []
    for group in scenario_groups:
        trace, step = group.representative, _step_of(group)
        region = _steady_region(trace, step, group.window, STEADY_VIEW)
        panels.append((group, trace, region, step.start_position + step.amplitude))
    largest = max(np.max(np.abs(trace.position[region] - final))
                  for _, trace, region, final in panels)
    scale, unit = (1e9, 'nm') if largest < 2e-6 else (1e6, 'um')
    for ax, (group, trace, region, final) in zip(axes[:, 0], panels, strict=True):
        ax.axhspan(-ENCODER_INCREMENT * scale, ENCODER_INCREMENT * scale, color='0.9')
        ax.plot(trace.time[region], (trace.position[region] - final) * scale, 'k-', lw=0.9,
                label='measured')
        if trace.true_position is not None:
            ax.plot(trace.time[region], (trace.true_position[region] - final) * scale,
                    color='tab:blue', lw=0.6, alpha=0.7, label='true position')
        ax.axhline(0.0, color='0.5', lw=0.6)
        ax.set_ylabel(f'x - final ref [{unit}]')
        ax.set_title(group.label, fontsize=9, loc='left')
    axes[0, 0].legend(loc='upper right', fontsize=7)
    axes[-1, 0].set_xlabel('time [s]')
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def _peaks_figure(scenario_groups: list[Group], path: Path, title: str) -> Path:
    fig, axes = _figure(len(scenario_groups), 1, height=2.4, sharex=True)
    for ax, group in zip(axes[:, 0], scenario_groups, strict=True):
        trace = group.representative
        sine = _scenario_of(group).make_reference()
        if not isinstance(sine, Sine):
            msg = f'scenario {group.scenario!r}: a peak figure needs a sine reference'
            raise ValueError(msg)
        half = min(0.5, 0.25 / sine.frequency)
        for k, peak in enumerate(sine_peak_times(sine.frequency, sine.delay, trace.time[-1])):
            polarity = 1.0 if k % 2 == 0 else -1.0
            if sine.amplitude < 0:
                polarity = -polarity
            window = np.abs(trace.time - peak) <= half
            error = (trace.reference[window] - trace.position[window]) * polarity
            ax.plot(trace.time[window] - peak, error * 1e6, lw=0.8,
                    color='k' if polarity > 0 else 'tab:red')
        ax.axvline(0.0, color='0.5', lw=0.6)
        ax.set_ylabel('short of the peak [um]')
        ax.set_title(f'{group.label} (black: maxima, red: minima)', fontsize=9, loc='left')
    axes[-1, 0].set_xlabel('time from the reference peak [s]')
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def _drift_figure(groups: list[Group], path: Path) -> Path:
    fig, axes = _figure(height=3.4)
    ax = axes[0, 0]
    for group in groups:
        trace = group.representative
        style = '-' if group.link == 'analog' else '--'
        ax.plot(trace.time, (trace.position - trace.position[0]) * 1e6, 'k' + style, lw=1.0,
                label=f'{group.link}: measured')
        if trace.true_position is not None:
            ax.plot(trace.time, (trace.true_position - trace.true_position[0]) * 1e6,
                    style, color='tab:blue', lw=0.7, alpha=0.8, label=f'{group.link}: true')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('displacement from start [um]')
    ax.set_title('Open loop, zero input: analog (solid) vs digital (dashed), '
                 'thesis Fig. 6.1 style', fontsize=10)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _sweep_figure(scenario_groups: list[Group], path: Path, title: str) -> Path:
    fig, axes = _figure(height=3.6)
    ax = axes[0, 0]
    for group in scenario_groups:
        trace, step = group.representative, _step_of(group)
        final = step.start_position + step.amplitude
        region = _steady_region(trace, step, group.window, SWEEP_VIEW)
        ax.plot(trace.time[region], (trace.position[region] - final) * 1e6, lw=0.9,
                label=group.label)
    ax.axhline(0.0, color='0.5', lw=0.6)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('x - final reference [um]')
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _hammer_figure(scenario_groups: list[Group], path: Path, title: str) -> Path:
    fig, axes = _figure(len(scenario_groups), 1, height=2.2, sharex=True)
    for ax, group in zip(axes[:, 0], scenario_groups, strict=True):
        trace = group.representative
        band = float(group.definition['metrics'].get('band', DEFAULT_BAND))
        ax.axhspan(-band * 1e6, band * 1e6, color='0.9')
        ax.plot(trace.time, (trace.position - trace.reference) * 1e6, 'k-', lw=0.8)
        ax.set_ylabel('x - ref [um]')
        ax.set_title(group.label, fontsize=9, loc='left')
    axes[-1, 0].set_xlabel('time [s]')
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def _scenario_of(group: Group) -> Scenario:
    return run_scenario({'scenario': group.scenario, 'title': group.title,
                         'controller': group.controller, 'table': group.table,
                         'link': group.link, 'scenario_definition': group.definition})


def write_figures(groups: Sequence[Group], figures_dir: Path,
                  log: Log | None = None) -> list[tuple[str, Path]]:
    """Draw the report's figures from each group's representative run; return (caption, path).

    Per scenario: the full-scale FLC response with Kp(t) (tables with a thesis full-scale
    figure), the micro-scale steady-state views (steps) or peak-error views (sines), one
    panel per controller; one overlay per parameter sweep; the hammer test; the open-loop
    drift of the analog and digital links together.
    """
    figures_dir.mkdir(parents=True, exist_ok=True)
    out: list[tuple[str, Path]] = []
    by_scenario: dict[str, list[Group]] = {}
    for group in sorted(groups, key=lambda g: (table_sort_key(g.table or '99'), g.scenario)):
        if group.representative is not None:
            by_scenario.setdefault(group.scenario, []).append(group)
    drift = []
    for name, members in by_scenario.items():
        first = members[0]
        table = f'Table {first.table}' if first.table else 'no thesis table'
        spring = bool(first.definition.get('load', {}).get('spring'))
        if first.kind == 'drift':
            drift.extend(members)
            continue
        fuzzy = next((g for g in members if g.variant == 'fuzzy'), None)
        if fuzzy is not None and first.table in FULL_SCALE_FIGURES:
            figure = FULL_SCALE_FIGURES[first.table]
            caption = (f'{first.title} ({table}): full-scale response with the fuzzy '
                       f'controller and its Kp(t), thesis Fig. {figure} style')
            out.append((caption, _full_scale_figure(fuzzy, fuzzy.representative,
                                                    figures_dir / f'{name}_full.png', figure)))
        steady = STEADY_FIGURES.get(first.table or '')
        style = (f', thesis Figs. {steady} style' if steady else
                 ', thesis appendix C style' if first.table in THESIS_TABLES else '')
        dips = ' (the "dips" of the spring load)' if spring else ''
        kinds = {(g.controller, g.mode) for g in members}
        if first.kind == 'step' and len(kinds) < len(members):
            caption = (f'{first.title} ({table}): micro-scale responses per parameter, '
                       f'position minus final reference')
            out.append((caption, _sweep_figure(members, figures_dir / f'{name}_sweep.png',
                                               f'{name}: position minus final reference')))
        elif first.kind == 'step':
            caption = (f'{first.title} ({table}): micro-scale steady-state response, '
                       f'position minus final reference, +-50 nm shaded{dips}{style}')
            out.append((caption, _steady_figure(members, figures_dir / f'{name}_steady.png',
                                                f'{name}: micro-scale steady state')))
        elif first.kind == 'sine':
            caption = (f'{first.title} ({table}): error around the sine peaks (reference '
                       f'minus position, positive short of the peak){dips}{style}')
            out.append((caption, _peaks_figure(members, figures_dir / f'{name}_peaks.png',
                                               f'{name}: error around the peaks')))
        elif first.kind == 'disturbance':
            caption = (f'{first.title}: deviation from the held position, '
                       f'+-{first.definition["metrics"].get("band", DEFAULT_BAND) * 1e6:g} um '
                       f'shaded (appendix D Fig. 16 style)')
            out.append((caption, _hammer_figure(members, figures_dir / f'{name}_hammer.png',
                                                f'{name}: deviation from the hold')))
        if log is not None:
            log(f'report: figures of {name}')
    if drift:
        caption = 'Open-loop drift with zero input, analog vs digital link (Fig. 6.1 style)'
        out.append((caption, _drift_figure(drift, figures_dir / 'drift.png')))
    return out
