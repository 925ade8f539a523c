"""One run measured by its scenario's metrics kind: from its bag or from a batch run in memory.

Kinds ``step``, ``sine``, ``drift`` and ``disturbance``; the definitions are in
docs/campaign.md, the step and sine metrics in :mod:`eha_sim.campaign.analysis`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReaderError

from eha_controller.reference import Sine, Step
from eha_sim.bags.store import BagError, bag_summary
from eha_sim.batch.runner import RunRecord
from eha_sim.campaign.analysis import ENCODER_INCREMENT, discrete, run_metrics
from eha_sim.campaign.pool import process_pool
from eha_sim.campaign.scenarios import Scenario, run_scenario, variant_name
from eha_sim.campaign.traces import RunTrace, find_bags, read_trace

DEFAULT_BAND = 1e-6
"""Recovery band [m] of a disturbance scenario without ``metrics.band`` (appendix D: 1 um)."""
PROGRESS_EVERY = 10
"""Bags between progress lines."""

Log = Callable[[str], None]
"""Where progress lines go (``print``, a list's ``append``)."""


def nm(metres: float) -> float:
    """Return a length in nanometres, rounded to 1e-6 nm (below that it is float noise)."""
    return round(float(metres) * 1e9, 6)


INCREMENT_NM = nm(ENCODER_INCREMENT)
"""The encoder's increment [nm], the step of the discrete error."""


@dataclass
class RunMetrics:
    """What one bag measured (or why it was skipped).

    ``values`` holds the run's metrics with the unit in the name: lengths in nanometres
    (``error_nm``, ``discrete_nm``, ``measured_ptp_nm``, ...), ``settle_s``,
    ``overshoot_pct``; the disturbance metrics ``peak_deviation_nm`` and ``recovery_s`` are
    lists, one value per blow. ``skipped`` is empty for an analysed run, else the reason.
    ``bag`` is None for a run measured in memory (:func:`analyse_record`).
    """

    bag: Path | None
    scenario: str
    variant: str
    controller: str
    mode: str
    seed: int | None = None
    table: str | None = None
    title: str = ''
    kind: str = ''
    link: str = 'digital'
    parameters: dict[str, Any] = field(default_factory=dict)
    definition: dict[str, Any] = field(default_factory=dict)
    values: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    skipped: str = ''
    trace: RunTrace | None = field(default=None, repr=False, compare=False)

    @property
    def group(self) -> tuple[str, str, str]:
        """Return the aggregation key (scenario, variant, mode)."""
        return self.scenario, self.variant, self.mode

    def bag_label(self, campaign_dir: Path) -> str | None:
        """Return the bag's path relative to the campaign (None for an in-memory run)."""
        if self.bag is None:
            return None
        try:
            return str(self.bag.relative_to(campaign_dir))
        except ValueError:
            return str(self.bag)


def settling_band(trace: RunTrace) -> float:
    """Settling band [m]: the thesis's +-50 nm, or one encoder count if the scale is coarser."""
    return max(ENCODER_INCREMENT, trace.resolution)


def _step_values(trace: RunTrace, scenario: Scenario) -> dict[str, Any]:
    reference = scenario.make_reference()
    if not isinstance(reference, Step):
        msg = f'metrics kind step needs a step reference, got {scenario.reference.get("kind")}'
        raise ValueError(msg)
    result = run_metrics(scenario.metrics, reference, trace.time, trace.position,
                         trace.reference, band=settling_band(trace))
    error_nm = nm(result['error'])
    return {'settle_s': result['settle_s'], 'overshoot_pct': result['overshoot_pct'],
            'error_nm': error_nm, 'discrete_nm': discrete(error_nm, INCREMENT_NM)}


def _sine_values(trace: RunTrace, scenario: Scenario) -> dict[str, Any]:
    reference = scenario.make_reference()
    if not isinstance(reference, Sine):
        msg = f'metrics kind sine needs a sine reference, got {scenario.reference.get("kind")}'
        raise ValueError(msg)
    error_nm = nm(run_metrics(scenario.metrics, reference, trace.time, trace.position,
                              trace.reference)['error'])
    return {'error_nm': error_nm, 'discrete_nm': discrete(error_nm, INCREMENT_NM)}


def _motion(x: np.ndarray) -> tuple[float, float]:
    """Peak-to-peak and RMS motion about the first sample [nm]."""
    deviation = x - x[0]
    return nm(np.ptp(x)), nm(np.sqrt(np.mean(deviation ** 2)))


def _drift_values(trace: RunTrace) -> tuple[dict[str, Any], list[str]]:
    values: dict[str, Any] = {}
    notes = []
    values['measured_ptp_nm'], values['measured_rms_nm'] = _motion(trace.position)
    if trace.true_position is not None:
        values['true_ptp_nm'], values['true_rms_nm'] = _motion(trace.true_position)
    else:
        notes.append('no /eha/sim/truth: true-position motion not measured')
    return values, notes


def blow_onsets(trace: RunTrace, scenario: Scenario) -> tuple[list[float], list[str]]:
    """Return the start time [s] of each hammer blow and notes on how it was found.

    From the truth's external force when recorded (the first sample off the pre-blow force
    by half the blow after the previous blow), else the scenario's pulse start times.
    """
    pulses = list(scenario.disturbances)
    if trace.external_force is None:
        return ([float(p['start']) for p in pulses],
                ['no /eha/sim/truth: blow times taken from the scenario (bag start = t 0)'])
    onsets: list[float] = []
    notes: list[str] = []
    t, force = trace.time, trace.external_force
    search_from = t[0]
    for pulse in pulses:
        ahead = t >= search_from
        before = force[ahead][0]
        hit = np.nonzero(ahead & (np.abs(force - before) > abs(pulse['force']) / 2))[0]
        if hit.size == 0:
            notes.append(f'blow at {pulse["start"]:g} s not found in the truth force')
            break
        onsets.append(float(t[hit[0]]))
        search_from = t[hit[0]] + float(pulse['duration'])
    return onsets, notes


def _disturbance_values(trace: RunTrace, scenario: Scenario) -> tuple[dict[str, Any],
                                                                         list[str]]:
    band = float(scenario.metrics.get('band', DEFAULT_BAND))
    onsets, notes = blow_onsets(trace, scenario)
    deviation = trace.position - trace.reference
    peaks, recoveries = [], []
    ends = [*onsets[1:], math.inf]
    for start, end in zip(onsets, ends, strict=True):
        inside = (trace.time >= start) & (trace.time < end)
        t, d = trace.time[inside], deviation[inside]
        if t.size == 0:
            notes.append(f'blow at {start:.3g} s is after the recording')
            continue
        peaks.append(nm(np.max(np.abs(d))))
        outside = np.nonzero(np.abs(d) > band)[0]
        if outside.size == 0:
            recoveries.append(0.0)
        elif outside[-1] + 1 < t.size:
            recoveries.append(float(t[outside[-1] + 1] - start))
        else:
            recoveries.append(math.nan)
    return {'peak_deviation_nm': peaks, 'recovery_s': recoveries}, notes


def _skipped(bag: Path, reason: str, metadata: Mapping[str, Any]) -> RunMetrics:
    controller = str(metadata.get('controller', bag.parent.name))
    return RunMetrics(
        bag=bag, scenario=str(metadata.get('scenario', bag.parent.parent.name)),
        variant=bag.parent.name, controller=controller,
        mode=str(metadata.get('mode', 'live' if 'live' in bag.parts else 'batch')),
        seed=metadata.get('seed'), table=metadata.get('table'), skipped=reason,
    )


def _new_run(bag: Path | None, metadata: Mapping[str, Any]) -> RunMetrics:
    """Return a run's identity from its metadata, not yet measured."""
    parameters = dict(metadata.get('controller_parameters', {}))
    return RunMetrics(
        bag=bag, scenario=metadata['scenario'], controller=metadata['controller'],
        variant=variant_name(metadata['controller'], parameters),
        mode=metadata.get('mode', 'batch'), seed=metadata.get('seed'),
        table=metadata.get('table'), title=metadata.get('title', ''),
        kind=metadata['scenario_definition']['metrics'].get('kind', ''),
        link=metadata.get('link', 'digital'), parameters=parameters,
        definition=dict(metadata['scenario_definition']),
    )


def _measure(run: RunMetrics, metadata: Mapping[str, Any], trace: RunTrace) -> None:
    """Fill ``run.values`` and ``run.notes`` by the scenario's metrics kind."""
    scenario = run_scenario(metadata)
    if run.kind == 'step':
        run.values = _step_values(trace, scenario)
    elif run.kind == 'sine':
        run.values = _sine_values(trace, scenario)
    elif run.kind == 'drift':
        run.values, run.notes = _drift_values(trace)
    else:
        run.values, run.notes = _disturbance_values(trace, scenario)


def analyse_bag(bag: Path | str, keep_trace: bool = False) -> RunMetrics:
    """Measure one bag by its scenario's metrics kind; a bag that cannot be is skipped."""
    bag = Path(bag)
    try:
        summary = bag_summary(bag)
    except (OSError, ValueError, BagError) as exc:
        return _skipped(bag, f'unreadable: {exc}', {})
    metadata = summary.metadata
    if summary.in_use:
        return _skipped(bag, 'incomplete: its recorder is still writing it', metadata)
    if not summary.complete:
        return _skipped(bag, f'incomplete (no metadata.yaml); recover it with: '
                             f'eha_bag recover {bag}', metadata)
    missing = [k for k in ('scenario', 'controller', 'scenario_definition') if k not in metadata]
    if missing:
        return _skipped(bag, f'no run metadata ({", ".join(missing)}): not an experiment bag',
                        metadata)
    run = _new_run(bag, metadata)
    try:
        trace = read_trace(bag, metadata)
        _measure(run, metadata, trace)
    except (ValueError, KeyError, TypeError, AnyReaderError, BagError) as exc:
        run.skipped = f'{type(exc).__name__}: {exc}'
        return run
    if keep_trace:
        run.trace = trace
    return run


def analyse_record(record: RunRecord, keep_trace: bool = False) -> RunMetrics:
    """Measure a batch run in memory, as :func:`analyse_bag` measures its bag.

    For calibration loops that need the metrics but no bag; ``bag`` is None.
    """
    metadata = record.metadata
    run = _new_run(None, metadata)
    trace = RunTrace(
        time=record.time, position=record.control['position'],
        reference=record.control['reference'], gain=record.control['gain'],
        true_position=record.truth['position'], external_force=record.truth['external_force'],
        resolution=float(metadata['plant_parameters']['encoder_resolution']),
    )
    try:
        _measure(run, metadata, trace)
    except (ValueError, KeyError, TypeError) as exc:
        run.skipped = f'{type(exc).__name__}: {exc}'
        return run
    if keep_trace:
        run.trace = trace
    return run


def analyse_campaign(campaign_dir: Path | str, log: Log | None = print,
                     jobs: int = 1) -> list[RunMetrics]:
    """Measure every bag of a campaign (the first run of each group keeps its trace).

    ``jobs`` > 1 reads the bags in that many processes; the runs come back in bag order.
    """
    if jobs < 1:
        msg = f'jobs: {jobs} must be at least 1'
        raise ValueError(msg)
    bags = find_bags(campaign_dir)
    if log is not None:
        log(f'report: {len(bags)} bags under {campaign_dir}')
    runs: list[RunMetrics] = []
    seen: set[tuple[str, str, str]] = set()
    start = time.perf_counter()
    measure = partial(analyse_bag, keep_trace=True)
    with process_pool(jobs if len(bags) > 1 else 1) as pool:
        measured = pool.map(measure, bags, chunksize=4) if pool else map(measure, bags)
        for i, run in enumerate(measured, 1):
            runs.append(_keep_first_trace(run, seen))
            if log is not None and (i % PROGRESS_EVERY == 0 or i == len(bags)):
                skipped = sum(1 for r in runs if r.skipped)
                log(f'report: analysed {i}/{len(bags)} bags ({skipped} skipped) '
                    f'in {time.perf_counter() - start:.1f} s')
    return runs


def _keep_first_trace(run: RunMetrics, seen: set[tuple[str, str, str]]) -> RunMetrics:
    """Drop the trace of a run whose group already has one (the figures need one a group)."""
    if run.trace is not None:
        if run.group in seen:
            run.trace = None
        seen.add(run.group)
    return run
