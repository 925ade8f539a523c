"""Campaign report: the thesis's chapter 6 tables, figures and a fidelity check, from bags.

:func:`write_report` reads every bag of a campaign directory (``bags/`` and ``live/bags/``,
layout ``<scenario>/<variant>/runNN``), measures each run with :mod:`eha_sim.campaign.analysis` by
the scenario's ``metrics.kind`` and writes ``report/report.md``, ``report/results.json`` and
``report/figures/*.png``:

- ``step``: settling time (to within +-50 nm, or one encoder count if coarser, of the
  steady-state value; counted from the run's start as the thesis does, the step 1 s in, see
  ``eha_sim.campaign.analysis``), percent overshoot, steady-state error over the scenario's
  ``metrics.window`` and the discrete error (Tables 6.1-6.6, 6.9-6.12);
- ``sine``: mean peak error (reference peak minus response peak per half-cycle), first
  cycle skipped
  (Tables 6.7, 6.8, 6.13, 6.14);
- ``drift``: peak-to-peak and RMS motion of the measured and the true position, open loop
  (Fig. 6.1);
- ``disturbance``: peak deviation after each hammer blow and the time to recover to within
  ``metrics.band`` (appendix D Fig. 16).

Runs aggregate per (scenario, controller variant, mode) as mean and sample standard
deviation, the thesis's "mean +- std". The fidelity check compares every proportional and
switched-gain cell with the thesis (:func:`fidelity_cells`, :func:`ordering_checks`,
:func:`fidelity_summary`).

Bags are aligned to scenario time by the recorded reference (the step's or the sine's start
is the scenario's ``delay``), so batch bags (simulated time from 0) and live bags (wall-clock
stamps) are measured alike.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rosbags.highlevel import AnyReaderError

from eha_common.topics import READING_TOPIC, STATE_TOPIC, TRUTH_TOPIC
from eha_controller.reference import Sine, Step
from eha_sim.bags.store import IncompleteBagError, bag_summary, topics_arrays
from eha_sim.batch.runner import RunRecord
from eha_sim.campaign.analysis import (
    ENCODER_INCREMENT,
    ORDERING_TIE,
    discrete,
    mean_std,
    order,
    ordering_kept,
    run_metrics,
    settle_mean,
    steady_state_value,
)
from eha_sim.campaign.pool import process_pool
from eha_sim.campaign.scenarios import Scenario, default_scenarios_path, variant_name

THESIS_TABLES = tuple(f'6.{i}' for i in range(1, 15))
"""Chapter 6 tables, in report order."""
TABLE_KEYS = {'proportional': 'proportional', 'switched_gain': 'switched', 'fuzzy': 'fuzzy'}
"""Controller names as thesis_results.yaml keys them."""
ROW_LABELS = {'fuzzy': 'Fuzzy', 'switched': 'Switched', 'proportional': 'Proportional'}
SHORT_LABELS = {'proportional': 'PC', 'switched_gain': 'SGC', 'fuzzy': 'FLC',
                'nonlinear_pi': 'nonlinear PI', 'open_loop': 'open loop'}
CONTROLLER_ORDER = ('fuzzy', 'switched_gain', 'proportional', 'nonlinear_pi', 'open_loop')
GOAL_METRICS = ('settle_s', 'overshoot_pct', 'error_nm', 'error_um')
"""Thesis columns the fidelity goal applies to (the discrete columns are not part of it)."""
GOAL_CONTROLLERS = ('switched', 'proportional')
SETTLE_COUNTING_UNSETTLED = 'settle_s_counting_unsettled'
"""results.json key of a group's mean settling time with its never-settled runs counted at
the record's end (:func:`~eha_sim.campaign.analysis.settle_mean`): what the fidelity goal
    judges."""
GOAL_FACTOR = 2.0
"""A cell meets the goal when ours is within this factor of the thesis's value..."""
GOAL_ABSOLUTE_NM = 50.0
"""... or, for a length below GOAL_ABSOLUTE_BELOW_NM, within this many nanometres."""
GOAL_ABSOLUTE_BELOW_NM = 100.0
DEFAULT_WINDOW = 1.0
"""Steady-state window [s] of a step scenario without ``metrics.window``."""
DEFAULT_BAND = 1e-6
"""Recovery band [m] of a disturbance scenario without ``metrics.band`` (appendix D: 1 um)."""
PROGRESS_EVERY = 10
"""Bags between progress lines."""
FULL_SCALE_FIGURES = {'6.1': '6.2', '6.7': '6.12', '6.8': '6.16', '6.9': '6.21',
                      '6.13': '6.28', '6.14': '6.29'}
"""Thesis figure of the full-scale FLC response with Kp(t), per table."""
STEADY_FIGURES = {'6.1': '6.3-6.5', '6.2': '6.6-6.8', '6.3': '6.9-6.11', '6.7': '6.13-6.15',
                  '6.8': '6.17-6.19', '6.9': '6.22-6.24', '6.10': '6.25-6.27'}
"""Thesis figures of the micro-scale steady-state views, per table (others: appendix C)."""


def _nm(metres: float) -> float:
    """Return a length in nanometres, rounded to 1e-6 nm (below that it is float noise)."""
    return round(float(metres) * 1e9, 6)


_INCREMENT_NM = _nm(ENCODER_INCREMENT)

_REFERENCE_TOLERANCE = 1e-12
"""Reference change [m] that marks a sine's start in the recorded reference."""

Log = Callable[[str], None]


@dataclass(frozen=True)
class RunTrace:
    """One run's signals on the encoder's sample times, in scenario time.

    Attributes:
        time: Sample times [s], 0 = start of the scenario (the reference's ``delay`` before
            the step or sine starts).
        position: Measured position (/eha/encoder/reading) [m].
        reference: Reference in effect at each sample [m] (NaN without a controller).
        gain: Proportional gain Kp in effect [V/m] (NaN without a controller).
        true_position: Plant truth position [m], None without /eha/sim/truth.
        external_force: Plant truth external force [N], None without /eha/sim/truth.
        resolution: Encoder resolution [m].

    """

    time: np.ndarray
    position: np.ndarray
    reference: np.ndarray
    gain: np.ndarray
    true_position: np.ndarray | None
    external_force: np.ndarray | None
    resolution: float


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


# ---------------------------------------------------------------------------------------
# Reading and measuring bags


def find_bags(campaign_dir: Path | str) -> list[Path]:
    """Return every bag directory under ``bags/`` and ``live/bags/``, sorted."""
    campaign_dir = Path(campaign_dir)
    found: set[Path] = set()
    for root in (campaign_dir / 'bags', campaign_dir / 'live' / 'bags'):
        if not root.is_dir():
            continue
        for pattern in ('metadata.yaml', '*.mcap', '*.mcap.damaged', 'recording.json'):
            found.update(p.parent for p in root.rglob(pattern))
    return sorted(found)


def _hold(source_t: np.ndarray, source_v: np.ndarray, target_t: np.ndarray) -> np.ndarray:
    """Sample-and-hold ``source_v`` (at ``source_t``) at ``target_t``."""
    index = np.searchsorted(source_t, target_t, side='right') - 1
    return source_v[np.clip(index, 0, source_t.size - 1)]


def _scenario(metadata: Mapping[str, Any]) -> Scenario:
    """Rebuild the run's scenario from its metadata (checks it as the batch runner does)."""
    definition = metadata['scenario_definition']
    return Scenario(
        name=metadata['scenario'], title=metadata.get('title', ''),
        controllers=(metadata['controller'],), table=metadata.get('table'),
        start_position=definition['start_position'], reference=definition['reference'],
        duration=definition['duration'], metrics=definition['metrics'],
        load=definition.get('load', {}), link=metadata.get('link', 'digital'),
        disturbances=tuple(definition.get('disturbances', ())),
    )


def _time_offset_ns(reference: object, state_ns: np.ndarray, state_ref: np.ndarray,
                    bag_start_ns: int) -> int:
    """Return the log time [ns] of scenario time 0, from the recorded reference.

    Step: the first sample past half the step is ``delay``. Sine: the first sample off the
    bias, less its phase, is ``delay``. Hold: the bag's start.
    """
    if isinstance(reference, Step):
        moved = np.nonzero(np.abs(state_ref - reference.start_position)
                           > abs(reference.amplitude) / 2)[0]
        if moved.size == 0:
            msg = 'the recorded reference never steps (recording started late or ended early)'
            raise ValueError(msg)
        return int(state_ns[moved[0]]) - round(reference.delay * 1e9)
    if isinstance(reference, Sine):
        moved = np.nonzero(np.abs(state_ref - reference.bias) > _REFERENCE_TOLERANCE)[0]
        if moved.size == 0:
            msg = 'the recorded reference never leaves the sine bias'
            raise ValueError(msg)
        first = moved[0]
        phase = math.asin(min(1.0, max(-1.0, (state_ref[first] - reference.bias)
                                       / reference.amplitude)))
        since_start = phase / (2 * math.pi * reference.frequency)
        return int(state_ns[first]) - round((since_start + reference.delay) * 1e9)
    return bag_start_ns


def read_trace(bag: Path | str, metadata: Mapping[str, Any] | None = None) -> RunTrace:
    """Read a bag's measured position, reference, Kp and truth, aligned to scenario time.

    Raises:
        IncompleteBagError: No metadata.yaml (recover the bag first).
        ValueError: The encoder reading is missing, or the controller state is missing for
            a closed-loop run, or the reference does not show the scenario's step or sine.

    """
    bag = Path(bag)
    summary = bag_summary(bag)
    if not summary.complete:
        msg = f'{bag} has no metadata.yaml; recover it with: eha_bag recover {bag}'
        raise IncompleteBagError(msg)
    metadata = metadata if metadata is not None else summary.metadata
    scenario = _scenario(metadata)
    topics = {t.name for t in summary.topics if t.message_count}
    wanted = {READING_TOPIC: ['position', 'resolution'],
              STATE_TOPIC: ['reference', 'gain'],
              TRUTH_TOPIC: ['position', 'external_force']}
    arrays = topics_arrays(bag, {t: f for t, f in wanted.items()
                                 if t in topics or t == READING_TOPIC})
    enc_ns, enc = arrays[READING_TOPIC]
    if enc_ns.size < 2:
        msg = '/eha/encoder/reading holds fewer than 2 messages'
        raise ValueError(msg)
    closed_loop = metadata['controller'] != 'open_loop'
    if STATE_TOPIC in arrays:
        state_ns, state = arrays[STATE_TOPIC]
    elif closed_loop:
        msg = '/eha/controller/state missing: no reference or Kp to measure against'
        raise ValueError(msg)
    else:
        state_ns, state = enc_ns, {'reference': np.full(enc_ns.size, np.nan),
                                   'gain': np.full(enc_ns.size, np.nan)}
    offset = _time_offset_ns(scenario.make_reference(), state_ns, state['reference'],
                             summary.start_ns or 0)
    true_position = external_force = None
    if TRUTH_TOPIC in arrays:
        truth_ns, truth = arrays[TRUTH_TOPIC]
        true_position = _hold(truth_ns, truth['position'], enc_ns)
        external_force = _hold(truth_ns, truth['external_force'], enc_ns)
    return RunTrace(
        time=(enc_ns - offset) * 1e-9,
        position=enc['position'].astype(float),
        reference=_hold(state_ns, state['reference'].astype(float), enc_ns),
        gain=_hold(state_ns, state['gain'].astype(float), enc_ns),
        true_position=true_position,
        external_force=external_force,
        resolution=float(enc['resolution'][0]),
    )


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
    error_nm = _nm(result['error'])
    return {'settle_s': result['settle_s'], 'overshoot_pct': result['overshoot_pct'],
            'error_nm': error_nm, 'discrete_nm': discrete(error_nm, _INCREMENT_NM)}


def _sine_values(trace: RunTrace, scenario: Scenario) -> dict[str, Any]:
    reference = scenario.make_reference()
    if not isinstance(reference, Sine):
        msg = f'metrics kind sine needs a sine reference, got {scenario.reference.get("kind")}'
        raise ValueError(msg)
    error_nm = _nm(run_metrics(scenario.metrics, reference, trace.time, trace.position,
                               trace.reference)['error'])
    return {'error_nm': error_nm, 'discrete_nm': discrete(error_nm, _INCREMENT_NM)}


def _motion(x: np.ndarray) -> tuple[float, float]:
    """Peak-to-peak and RMS motion about the first sample [nm]."""
    deviation = x - x[0]
    return _nm(np.ptp(x)), _nm(np.sqrt(np.mean(deviation ** 2)))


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
        peaks.append(_nm(np.max(np.abs(d))))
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
    scenario = _scenario(metadata)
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
    except (FileNotFoundError, ValueError) as exc:
        return _skipped(bag, f'unreadable: {exc}', {})
    metadata = summary.metadata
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
    except (ValueError, KeyError, TypeError, AnyReaderError, IncompleteBagError) as exc:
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


# ---------------------------------------------------------------------------------------
# Aggregation and results.json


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


def _table_sort_key(table: str) -> tuple[int, ...]:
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
            (discrete(mean, _INCREMENT_NM), discrete(std, _INCREMENT_NM)), scale)
    return doc


def load_thesis_results(path: Path | str | None = None) -> dict[str, Any]:
    """Read the thesis's measured PC/SGC results (default: config/thesis_results.yaml)."""
    path = Path(path) if path is not None else (
        default_scenarios_path().parent.parent / 'thesis_results.yaml')
    try:
        data = yaml.safe_load(path.read_text(encoding='utf8'))
    except OSError as exc:
        msg = f'path: cannot read thesis results {path}: {exc.strerror}'
        raise ValueError(msg) from exc
    if not isinstance(data, dict) or not isinstance(data.get('tables'), dict):
        msg = f'path: {path} has no "tables" mapping'
        raise ValueError(msg)
    return data


def _bag_label(run: RunMetrics, campaign_dir: Path) -> str | None:
    """Return the run's bag path relative to the campaign (None for an in-memory run)."""
    if run.bag is None:
        return None
    try:
        return str(run.bag.relative_to(campaign_dir))
    except ValueError:
        return str(run.bag)


def _run_document(run: RunMetrics, campaign_dir: Path) -> dict[str, Any]:
    doc: dict[str, Any] = {'bag': _bag_label(run, campaign_dir), 'scenario': run.scenario,
                           'variant': run.variant, 'controller': run.controller,
                           'seed': run.seed, 'mode': run.mode, 'table': run.table}
    if run.skipped:
        doc['skipped'] = run.skipped
    else:
        doc['values'] = run.values
        if run.notes:
            doc['notes'] = run.notes
    return doc


def _clean(value: Any) -> Any:
    """Replace NaN and infinities by None (strict JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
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
                entry['window_s'] = _window(group)
            entry[table_key(group)] = _group_document(group, units)
        else:
            entry = scenarios.setdefault(group.scenario, {
                'title': group.title, 'kind': group.kind, 'table': table, 'variants': {}})
            if group.kind == 'step':
                entry['window_s'] = _window(group)
            key = group.variant + ('_live' if group.mode == 'live' else '')
            entry['variants'][key] = _group_document(group, 'nm')
    ordered = {k: tables[k] for k in sorted(tables, key=_table_sort_key)}
    return _clean({'tables': ordered, 'scenarios': scenarios,
                   'runs': [_run_document(r, campaign_dir) for r in runs]})


# ---------------------------------------------------------------------------------------
# Fidelity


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


def _judge(metric: str, thesis: float, ours: float) -> tuple[float, bool, str]:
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

    The goal per cell: our mean within a factor of 2 of the thesis's, or within 50 nm where
    the thesis's value is under 100 nm (error columns); for overshoot the factor applies to
    the magnitude and the sign must match. Only cells of controllers the campaign ran are
    listed; the misses come first, then table order.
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
                ratio, meets, reason = _judge(metric, thesis_value, ours)
                cells.append(FidelityCell(table, controller, metric, thesis_value, ours,
                                          ratio, meets, reason + note))
    cells.sort(key=lambda c: (c.meets_goal, _table_sort_key(c.table),
                              GOAL_CONTROLLERS.index(c.controller),
                              GOAL_METRICS.index(c.metric)))
    return cells


def ordering_checks(results: Mapping[str, Any],
                    thesis: Mapping[str, Any]) -> list[OrderingCheck]:
    """Check, per table and goal metric, that ours ranks PC against SGC as the thesis does.

    Values compare signed (an undershoot is below an overshoot); a tie within 5 % on either
    side counts as kept; a metric we could not measure (NaN) is not kept.
    """
    checks = []
    for table in sorted(thesis.get('tables', {}), key=_table_sort_key):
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


# ---------------------------------------------------------------------------------------
# Figures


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
        region = _steady_region(trace, step, _window(group), STEADY_VIEW)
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


def _sine_peak_times(sine: Sine, t_end: float, settle_cycles: int = 1) -> np.ndarray:
    """Peak times of the sine after ``settle_cycles`` cycles (as sine_peak_error reads them)."""
    period = 1.0 / sine.frequency
    first = sine.delay + settle_cycles * period + period / 4
    return np.arange(first, t_end + 1e-12, period / 2)


def _peaks_figure(scenario_groups: list[Group], path: Path, title: str) -> Path:
    fig, axes = _figure(len(scenario_groups), 1, height=2.4, sharex=True)
    for ax, group in zip(axes[:, 0], scenario_groups, strict=True):
        trace = group.representative
        sine = _scenario_of(group).make_reference()
        if not isinstance(sine, Sine):
            msg = f'scenario {group.scenario!r}: a peak figure needs a sine reference'
            raise ValueError(msg)
        half = min(0.5, 0.25 / sine.frequency)
        for k, peak in enumerate(_sine_peak_times(sine, trace.time[-1])):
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
        region = _steady_region(trace, step, _window(group), SWEEP_VIEW)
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


def _window(group: Group) -> float:
    return float(group.definition['metrics'].get('window', DEFAULT_WINDOW))


def _scenario_of(group: Group) -> Scenario:
    return _scenario({'scenario': group.scenario, 'title': group.title,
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
    for group in sorted(groups, key=lambda g: (_table_sort_key(g.table or '99'), g.scenario)):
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


# ---------------------------------------------------------------------------------------
# Markdown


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


def fmt_pair(pair: Sequence[float | None] | None) -> str:
    """Format ``[mean, std]`` as 'mean ± std'."""
    if pair is None:
        return '–'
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
    text = fmt_pair(entry.get(name))
    missing = entry.get('non_finite', {}).get(name)
    if missing and name in _NON_FINITE:
        text += f' ({missing} {_NON_FINITE[name]})'
    return text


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
                                 if k not in ('runs', 'non_finite')))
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


def _fidelity_markdown(results: Mapping[str, Any], thesis: Mapping[str, Any]) -> list[str]:
    cells = fidelity_cells(results, thesis)
    checks = ordering_checks(results, thesis)
    lines = ['## Fidelity', '', f'**{fidelity_summary(results, thesis)}**', '',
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
    return lines


def _skipped_markdown(runs: Sequence[RunMetrics], campaign_dir: Path) -> list[str]:
    skipped = [r for r in runs if r.skipped]
    if not skipped:
        return []
    lines = ['## Skipped runs', '']
    for run in skipped:
        label = _bag_label(run, campaign_dir) or f'{run.scenario}/{run.variant} seed {run.seed}'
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
    results['fidelity'] = _clean({
        'summary': fidelity_summary(results, thesis),
        'cells': [vars(c) for c in cells], 'orderings': [vars(c) for c in checks]})
    (report_dir / 'results.json').write_text(json.dumps(results, indent=1) + '\n',
                                             encoding='utf8')
    figures = write_figures(group_runs(runs), report_dir / 'figures', log=log)

    lines = [f'# EHA experiment report: {campaign_dir.name}', '',
             f'{results["fidelity"]["summary"]}', '']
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
    lines += _fidelity_markdown(results, thesis)
    lines += _skipped_markdown(runs, campaign_dir)
    path = report_dir / 'report.md'
    path.write_text('\n'.join(lines), encoding='utf8')
    if log is not None:
        log(f'report: {results["fidelity"]["summary"]}')
    return path


__all__ = [
    'FidelityCell',
    'Group',
    'OrderingCheck',
    'RunMetrics',
    'RunTrace',
    'analyse_bag',
    'analyse_campaign',
    'analyse_record',
    'blow_onsets',
    'find_bags',
    'fidelity_cells',
    'fidelity_summary',
    'fmt',
    'fmt_pair',
    'group_runs',
    'load_thesis_results',
    'ordering_checks',
    'read_trace',
    'results_document',
    'settling_band',
    'table_key',
    'write_figures',
    'write_report',
]
