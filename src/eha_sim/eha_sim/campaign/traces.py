"""A campaign's bags and one run's signals read from its bag, aligned on scenario time.

Batch bags (simulated time from 0) and live bags (wall-clock stamps) are aligned alike: by the
recorded reference, whose step or sine starts at the scenario's ``delay``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from eha_common.topics import READING_TOPIC, STATE_TOPIC, TRUTH_TOPIC
from eha_controller.reference import Sine, Step
from eha_sim.bags.store import IncompleteBagError, bag_summary, topics_arrays
from eha_sim.campaign.scenarios import run_scenario

REFERENCE_TOLERANCE = 1e-12
"""Reference change [m] that marks a sine's start in the recorded reference."""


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
        moved = np.nonzero(np.abs(state_ref - reference.bias) > REFERENCE_TOLERANCE)[0]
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
    scenario = run_scenario(metadata)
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
