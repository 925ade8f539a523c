"""Batch simulator: one scenario run in-process, much faster than real time.

The run uses the live graph's code for everything but the transport: the controller's loop
and laws, the amplifier's speed-word encoder and command scheduler against the SMT-BD1
emulator in virtual time, the ISC3N driver on the card's emulator. Every tick is recorded as
the live graph's topics; docs/controller.md describes the tick.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from eha_amplifier.emulator import SMTBD1Emulator
from eha_amplifier.link import CommandScheduler, SchedulerConfig
from eha_amplifier.protocol import (
    ANALOG_SPEED_CONTROL,
    RPM_PER_VOLT,
    SERIAL_SPEED_CONTROL,
    NegativeEncoding,
    SpeedWordEncoder,
    clamp_volts,
    sequence_frames,
)
from eha_common.topics import (
    COMMAND_TOPIC,
    LOAD_FRAME_ID,
    READING_TOPIC,
    STATE_TOPIC,
    STATUS_TOPIC,
    TRUTH_TOPIC,
)
from eha_controller.laws import LAW_NAMES, make_law
from eha_controller.loop import ControllerLoop
from eha_controller.reference import Reference
from eha_encoder.isc3n import ISC3NDriver, ISC3NEmulator
from eha_sim.plant.model import TRUTH_FIELDS, Plant, PlantParameters, default_parameters
from eha_sim.plant.transducer import PressureTransducer

OPEN_LOOP = 'open_loop'
"""Pseudo-controller of Fig. 6.1: zero input to the amplifier, no position feedback."""
CONTROLLERS = (*LAW_NAMES, OPEN_LOOP)
LINKS = ('digital', 'analog')
TICK = 1e-3
"""Control period [s] (the thesis's 1000 Hz)."""

PRESSURE_COLUMN = TRUTH_FIELDS.index('pressure_difference')
"""Column of the true chamber pressure difference, which the transducer measures."""
CONTROL_FIELDS = ('reference', 'position', 'error', 'gain', 'integral', 'volts', 'clamped',
                  'threshold_raised', 'fault')
"""Controller columns recorded every tick (besides ``time`` and the plant truth)."""


class RunDefinition(Protocol):
    """What a run needs of its scenario (``eha_sim.campaign.scenarios.Scenario``)."""

    name: str
    title: str
    table: str | None
    start_position: float
    reference: Mapping[str, Any]
    duration: float
    metrics: Mapping[str, Any]
    load: Mapping[str, Any]
    link: str
    disturbances: tuple[Mapping[str, Any], ...]

    def make_reference(self) -> Reference:
        """Build the run's reference generator."""

    def plant_parameters(self, base: PlantParameters) -> PlantParameters:
        """Return ``base`` with the scenario's start, load, link and plant overrides."""


@dataclass
class RunRecord:
    """Everything one run produced: per-tick columns and the run's metadata."""

    metadata: dict[str, Any]
    time: np.ndarray
    control: dict[str, np.ndarray]
    truth: dict[str, np.ndarray]
    frames: list[tuple[float, bytes]]
    link: dict[str, float]
    wall_time: float


def simulate(
    scenario: RunDefinition,
    controller: str,
    seed: int,
    controller_parameters: Mapping[str, Any] | None = None,
    plant_parameters: PlantParameters | None = None,
    negative_encoding: NegativeEncoding = NegativeEncoding.ONES_COMPLEMENT,
    progress: Callable[[float], None] | None = None,
) -> RunRecord:
    """Run ``scenario`` once with ``controller`` and ``seed``; return the record."""
    if controller not in CONTROLLERS:
        msg = f'controller: unknown {controller!r} (known: {", ".join(CONTROLLERS)})'
        raise ValueError(msg)
    params = scenario.plant_parameters(plant_parameters or default_parameters())
    controller_parameters = dict(controller_parameters or {})
    wall_start = time.perf_counter()

    plant = Plant(params, seed=seed)
    for pulse in scenario.disturbances:
        plant.add_force_pulse(pulse['start'], pulse['duration'], pulse['force'])

    card = ISC3NEmulator()
    card.set_count(0, plant.encoder_count())
    driver = ISC3NDriver(card, metres_per_count=params.encoder_resolution,
                         preset_counts=params.encoder_preset)
    driver.start()
    card.set_count(0, plant.encoder_count())
    driver.read_position()  # the card's first read through its registers seeds the unwrap

    loop = None
    if controller != OPEN_LOOP:
        law = make_law(controller, **controller_parameters)
        loop = ControllerLoop(law, scenario.make_reference())

    amplifier = SMTBD1Emulator()
    speed_word = SpeedWordEncoder(negative_encoding).word
    scheduler = CommandScheduler(SchedulerConfig())
    digital = scenario.link == 'digital'
    # The amplifier is set up before the experiment starts (section 3.1): the command files
    # go out over the same line in virtual time before t = 0, the plant at rest meanwhile.
    setup_start = -10.0
    scheduler.queue_commands(sequence_frames(
        SERIAL_SPEED_CONTROL if digital else ANALOG_SPEED_CONTROL))
    t_setup = setup_start
    while not scheduler.idle and t_setup < 0:
        frame = scheduler.poll(t_setup)
        if frame:
            amplifier.receive(frame, t_setup)
        scheduler.on_bytes(amplifier.pending_output(t_setup), t_setup)
        # Jump to the next event (reply byte or timeout) on the 1 ms tick grid.
        events = [e for e in (amplifier.next_output_time(), scheduler.next_deadline())
                  if e is not None]
        t_setup += max(TICK, math.ceil((min(events, default=t_setup) - t_setup) / TICK) * TICK)
    if not scheduler.idle:
        msg = 'the amplifier set-up sequence did not complete in 10 s of virtual time'
        raise RuntimeError(msg)

    n = round(scenario.duration / TICK)
    times = np.arange(1, n + 1) * TICK
    truth = np.empty((n, len(TRUTH_FIELDS)))
    counts = np.empty(n, dtype=np.int64)
    rows: list[tuple] = []
    append = rows.append
    frames: list[tuple[float, bytes]] = []
    speed_rpm, speed_fixed_until = amplifier.speed_rpm, amplifier.speed_fixed_until
    advance = plant.advance_recording
    unwrap = driver.unwrap_counts
    resolution = params.encoder_resolution
    if loop is not None:
        on_position, tick = loop.on_position, loop.tick
    # The pressure transducer is read only by a law that feeds the leakage forward.
    uses_pressure = loop is not None and hasattr(loop.law, 'on_pressure')
    transducer = PressureTransducer(params, seed) if uses_pressure else None
    offer, poll, on_bytes = scheduler.offer, scheduler.poll, scheduler.on_bytes
    offer_stop = scheduler.offer_stop
    receive, pending = amplifier.receive, amplifier.pending_output
    next_output = amplifier.next_output_time
    due = next_output()  # the next reply byte; changes only when bytes are sent or taken
    due = math.inf if due is None else due
    nan = math.nan
    report_every = max(1, n // 20)
    for first in range(0, n, report_every):
        last = min(first + report_every, n)
        k = first
        while k < last:
            # The plant runs ahead over the ticks whose demand is already known: until the
            # frame in flight takes effect, or a frame written at this tick's end could.
            rpm = speed_rpm(k * TICK)
            end = k + 1
            fixed_until = speed_fixed_until(end * TICK)
            while end < last and end * TICK < fixed_until:
                end += 1
            advance(TICK, rpm, truth, counts, k, end)
            if transducer is not None:
                pressures = iter(transducer.measure(truth[k:end, PRESSURE_COLUMN]).tolist())
            for count in counts[k:end].tolist():
                k += 1
                t = k * TICK
                position = unwrap(count) * resolution
                if transducer is not None:
                    loop.on_pressure(t, next(pressures))
                if loop is None:
                    volts, stop = 0.0, False
                    append((nan, position, 0.0, 0.0, 0.0, 0.0, 0, 0, 0))
                else:
                    on_position(t, position)
                    s = tick(t)
                    volts, stop = s.volts, s.safety_stop
                    append((s.reference, position, s.error, s.gain, s.integral, volts,
                            s.clamped, s.threshold_raised, s.fault))
                if digital:
                    if stop:  # the safety stop, as the amplifier node sends it
                        offer_stop(t)
                    else:
                        offer(speed_word(volts), t)
                    frame = poll(t)
                    if frame:
                        receive(frame, t)
                        frames.append((t, frame))
                        due = next_output()
                        due = math.inf if due is None else due
                    if due <= t:
                        on_bytes(pending(t), t)
                        due = next_output()
                        due = math.inf if due is None else due
                else:
                    amplifier.set_analog_input(clamp_volts(volts), t)
        if progress is not None and last % report_every == 0:
            progress(last / n)

    control = np.fromiter(itertools.chain.from_iterable(rows), float,
                          n * len(CONTROL_FIELDS)).reshape(n, len(CONTROL_FIELDS))
    stats = scheduler.stats()
    wall = time.perf_counter() - wall_start
    metadata = {
        'scenario': scenario.name,
        'table': scenario.table,
        'title': scenario.title,
        'controller': controller,
        'controller_parameters': controller_parameters,
        'seed': seed,
        'mode': 'batch',
        'link': scenario.link,
        'negative_encoding': str(negative_encoding),
        'plant_parameters': params.to_mapping(),
        'scenario_definition': {
            'start_position': scenario.start_position, 'reference': dict(scenario.reference),
            'duration': scenario.duration, 'metrics': dict(scenario.metrics),
            'load': dict(scenario.load), 'disturbances': [dict(d) for d in scenario.disturbances],
        },
    }
    return RunRecord(
        metadata=metadata,
        time=times,
        control={name: control[:, i] for i, name in enumerate(CONTROL_FIELDS)},
        truth={name: truth[:, i] for i, name in enumerate(TRUTH_FIELDS)},
        frames=frames,
        link={'command_rate_hz': stats.command_rate_hz, 'frames': stats.speed_frames,
              'timeouts': stats.timeouts, 'latency_p50_s': stats.latency_p50,
              'latency_p99_s': stats.latency_p99},
        wall_time=wall,
    )


def write_bag(record: RunRecord, path: str | Path) -> Path:
    """Write a run as a rosbag2 bag with the live graph's topics and message types.

    Topics: the encoder reading, the controller state, the motor command and the plant
    truth at every tick, the amplifier's frames as link status, and the run's metadata.
    Stamps are simulated time from 0.
    """
    from eha_sim.bags.store import BagRecorder

    path = Path(path)
    c, tr = record.control, record.truth
    stamps = np.round(record.time * 1e9).astype(np.int64)
    resolution = record.metadata['plant_parameters']['encoder_resolution']
    with BagRecorder(path, record.metadata, flush_period=math.inf, start_time_ns=0) as bag:
        position = c['position']
        raw = np.round(position / resolution).astype(np.int64) % (1 << 32)
        bag.write_columns(READING_TOPIC, 'eha_msgs/msg/EncoderReading', stamps, {
            'header.frame_id': LOAD_FRAME_ID, 'position': position,
            'raw_count': raw.astype(np.uint32), 'resolution': resolution})
        name = record.metadata['controller']
        fault = c['fault'].astype(bool)
        bag.write_columns(STATE_TOPIC, 'eha_msgs/msg/ControllerState', stamps, {
            'header.frame_id': LOAD_FRAME_ID, 'controller': name,
            'reference': c['reference'], 'position': position, 'error': c['error'],
            'position_stamp.sec': stamps // 1_000_000_000,
            'position_stamp.nanosec': stamps % 1_000_000_000,
            'gain': c['gain'], 'integral': c['integral'], 'output': c['volts'],
            'fault': fault, 'fault_reason': ''})
        bag.write_columns(COMMAND_TOPIC, 'eha_msgs/msg/MotorCommand', stamps, {
            'header.frame_id': '', 'demand_volts': c['volts'],
            'clamped': c['clamped'].astype(bool),
            'threshold_raised': c['threshold_raised'].astype(bool),
            'safety_stop': fault})
        bag.write_columns(TRUTH_TOPIC, 'eha_msgs/msg/PlantTruth', stamps, {
            'header.frame_id': LOAD_FRAME_ID, 'position': tr['position'],
            'velocity': tr['velocity'], 'pressure_1': tr['p1'], 'pressure_2': tr['p2'],
            'pressure_difference': tr['pressure_difference'], 'pump_speed': tr['pump_speed'],
            'motor_speed_demand_rpm': c['volts'] * RPM_PER_VOLT,
            'friction_force': tr['friction_force'],
            'external_force': tr['external_force'],
            'flow_disturbance': tr['flow_disturbance']})
        if record.frames:
            times = np.array([t for t, _ in record.frames])
            words = np.array([int(f[2:6], 16) if f.startswith(b'CV') else 0
                              for _, f in record.frames], dtype=np.uint16)
            n = len(times)
            bag.write_columns(STATUS_TOPIC, 'eha_msgs/msg/AmplifierStatus',
                              np.round(times * 1e9).astype(np.int64), {
                'header.frame_id': '', 'port': 'batch', 'state': 'active',
                'command_rate': record.link['command_rate_hz'], 'last_word': words,
                'command_to_wire_latency': record.link['latency_p50_s'],
                'frames_sent': np.arange(1, n + 1, dtype=np.uint32),
                'prompt_timeouts': np.uint32(record.link['timeouts']), 'errors': np.uint32(0),
                'last_error': ''})
    return path
