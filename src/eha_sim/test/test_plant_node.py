"""In-process tests of the plant node: real-time counts, truth, the pty, run-time inputs.

References: the ISC3N count definition (floor(x / 50 nm), appendix A), the SMT-BD1 speed
word (two's complement, 4000 rpm per 32767 counts, section 3.1) and 400 rpm per volt,
continuity of an incompressible-in-the-mean oil column (load speed = pump flow / A, Table
2.1's D_p and A) and the oil-column spring k = beta_e A^2 (1/V1 + 1/V2) of Table 2.1, whose
response to a force pulse shorter than half its period peaks below 2 F / k; the pressure
transducer's reading is the truth's ``p1 - p2`` plus Gaussian noise quantised to its
resolution, and a force F held by the oil column shows as ``dp = -F / A``.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import stat
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
import serial
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time
from std_msgs.msg import String
from std_srvs.srv import Trigger

from eha_amplifier.emulator import GARBLED_REPLY
from eha_amplifier.protocol import sequence_frames
from eha_common.runtime import SWITCH_INTERVAL
from eha_common.testing import graph_mismatches
from eha_common.topics import (
    COMMAND_TOPIC,
    COUNT_QOS,
    COUNT_TOPIC,
    LATCHED_QOS,
    LOAD_FRAME_ID,
    PRESSURE_TOPIC,
    RELIABLE_QOS,
    SERIAL_PORT_TOPIC,
    TRUTH_TOPIC,
)
from eha_msgs.msg import EncoderCount, MotorCommand, PlantTruth, PressureReading
from eha_sim import plant_node
from eha_sim.plant.model import PlantParameters
from eha_sim.plant_node import PlantNode

PARAMS = PlantParameters.from_yaml(plant_node.default_plant_config())
RESOLUTION = 50e-9
RPM_PER_COUNT = 4000 / 32767
RAD_PER_S_PER_RPM = 2 * math.pi / 60
OIL_SPRING = PARAMS.bulk_modulus * PARAMS.area**2 * 2 / PARAMS.volume  # at mid-stroke (N/m)


def stamp_s(msg: object) -> float:
    return Time.from_msg(msg.header.stamp).nanoseconds * 1e-9


class Harness:
    """A plant node and a probe node spun by one executor in a background thread."""

    def __init__(self, context: rclpy.Context, **parameters: object) -> None:
        # As plant_node.main runs it: the tick thread gets the interpreter soon after it
        # wakes, not up to 5 ms later behind the executor's 2 kHz of deliveries.
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL)
        self.node = PlantNode(context=context, parameter_overrides=[
            Parameter(name, value=value) for name, value in parameters.items()])
        self.probe = Node('probe', context=context)
        self.counts: list[EncoderCount] = []
        self.truths: list[PlantTruth] = []
        self.probe.create_subscription(
            EncoderCount, COUNT_TOPIC, self.counts.append, COUNT_QOS)
        self.probe.create_subscription(
            PlantTruth, TRUTH_TOPIC, self.truths.append, 10_000)
        self.commands = self.probe.create_publisher(
            MotorCommand, COMMAND_TOPIC, RELIABLE_QOS)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()
        self._closed = False

    def _spin(self) -> None:
        while not self._stopping.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def truth_after(self, t0: float, duration: float) -> list[PlantTruth]:
        """Wait until the truth covers ``[t0, t0 + duration]``; return that part."""
        deadline = time.monotonic() + duration + 5.0
        while not (self.truths and stamp_s(self.truths[-1]) >= t0 + duration):
            assert time.monotonic() < deadline, 'no truth messages'
            time.sleep(0.01)
        return [x for x in list(self.truths) if t0 <= stamp_s(x) <= t0 + duration]

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        # The spinning thread ends before the executor shuts down, not inside its wait.
        self._stopping.set()
        self._thread.join()
        self.executor.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()
        sys.setswitchinterval(self._switch_interval)


@pytest.fixture
def harness(context: rclpy.Context) -> object:
    made: list[Harness] = []

    def make(**parameters: object) -> Harness:
        made.append(Harness(context, **parameters))
        return made[-1]

    yield make
    for h in made:
        h.close()


def open_amplifier(path: str, mode_file: str) -> serial.Serial:
    """Open the pty raw and send initiate.txt and ``mode_file`` frame by frame."""
    port = serial.Serial(path, 9600, timeout=1.0)
    for frame in sequence_frames(('initiate', mode_file)):
        send(port, frame)
    return port


def send(port: serial.Serial, frame: bytes) -> None:
    port.write(frame)
    reply = port.read_until(b':')
    assert reply == b':', (frame, reply)


def velocity(truths: list[PlantTruth]) -> float:
    """Least-squares slope of position over stamp (m/s)."""
    t = np.array([stamp_s(x) for x in truths])
    x = np.array([x.position for x in truths])
    return float(np.polyfit(t - t[0], x, 1)[0])


def test_counts_at_1khz_track_the_truth(harness: object) -> None:
    h = harness()
    # Applied at run time after ``start``: the oil column's compression (within ~5 ms, then
    # a leakage creep) happens inside the window whenever the node began ticking.
    start = h.now()
    assert h.node.set_parameters([Parameter('external_force', value=100.0)])[0].successful
    truths = h.truth_after(start, 0.5)
    stamps = np.array([stamp_s(x) for x in truths])
    assert np.all(np.diff(stamps) > 0)
    # The 1 ms tick, not another period; how closely a loaded machine keeps it is
    # realtime_benchmark's "plant tick" row.
    assert np.median(np.diff(stamps)) == pytest.approx(1e-3, rel=0.5)

    counts = [x for x in list(h.counts) if start <= stamp_s(x) <= stamps[-1]]
    assert len(counts) > 100
    assert all(np.diff([stamp_s(x) for x in counts]) > 0)
    position_at = {x.header.stamp.sec * 10**9 + x.header.stamp.nanosec: x.position
                   for x in h.truths}
    matched = 0
    for count in counts:
        key = count.header.stamp.sec * 10**9 + count.header.stamp.nanosec
        position = position_at[key]  # one truth per count, same stamp
        assert count.count == math.floor(position / RESOLUTION) % 2**32
        matched += 1
    assert matched == len(counts)
    spread = max(x.count for x in counts) - min(x.count for x in counts)
    assert spread > 0.5 * 100.0 / OIL_SPRING / RESOLUTION  # moved along +x
    assert truths[-1].position > PARAMS.initial_position

    overruns_before = h.node.tick_loop.overruns
    status = h.node.diagnostic_status()
    overruns_after = h.node.tick_loop.overruns  # the tick thread goes on meanwhile
    values = {x.key: x.value for x in status.values}
    assert values['serial_port'] == h.node.server.path
    assert int(values['ticks (period/total)'].split('/')[1]) >= len(truths)
    reported = int(values['overruns (period/total)'].split('/')[1])
    assert overruns_before <= reported <= overruns_after
    assert 'period p50/p99/max [ms]' in values


def test_ticks_sit_on_the_grid_at_the_phase(harness: object) -> None:
    h = harness(phase=2.5e-4)
    start = time.monotonic_ns()
    time.sleep(0.1)
    loop = h.node.tick_loop
    assert loop.deadline_ns > start
    assert loop.deadline_ns % 1_000_000 == 250_000
    # The plant's time is the monotonic time its ticks covered: none invented.
    with h.node.plant_lock:
        simulated = h.node.plant.time
    assert 0.0 < simulated <= (time.monotonic_ns() - start) * 1e-9 + 0.1 + 2e-3


def test_publishes_the_graph_topics_with_their_qos(harness: object) -> None:
    assert graph_mismatches(harness().node) == []


def test_a_phase_of_a_tick_or_more_is_refused(context: rclpy.Context) -> None:
    with pytest.raises(ParameterException, match='phase: 0.001 s is not shorter than one tick'):
        PlantNode(context=context, parameter_overrides=[Parameter('phase', value=1e-3)])


def test_serial_port_is_latched(harness: object, context: rclpy.Context) -> None:
    h = harness()
    time.sleep(0.3)
    received: list[String] = []
    late = Node('late_subscriber', context=context)
    late.create_subscription(String, SERIAL_PORT_TOPIC, received.append, LATCHED_QOS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(late)
    deadline = time.monotonic() + 5.0
    while h.node.server.path not in [x.data for x in received] \
            and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    executor.shutdown()
    late.destroy_node()
    assert h.node.server.path in [x.data for x in received]
    assert stat.S_ISCHR(os.stat(h.node.server.path).st_mode)


@pytest.mark.parametrize(('word', 'counts'), [('0052', 82), ('FFAE', -82)])
def test_speed_word_moves_the_load_at_the_pump_flow(
    harness: object, word: str, counts: int
) -> None:
    h = harness()
    with open_amplifier(h.node.server.path, 'manual') as port:
        send(port, f'CV{word}\r'.encode())
        t0 = h.now()
        moving = h.truth_after(t0 + 0.15, 0.3)
        send(port, b'CV0000\r')
    rpm = counts * RPM_PER_COUNT
    expected = PARAMS.pump_displacement * rpm * RAD_PER_S_PER_RPM / PARAMS.area
    assert velocity(moving) == pytest.approx(expected, rel=0.1)
    # Stick-slip at this low speed: the load stops at times but never moves backwards.
    signs = np.sign([x.velocity for x in moving]) * np.sign(counts)
    assert signs.min() >= 0
    assert signs.mean() > 0.5
    assert moving[-1].motor_speed_demand_rpm == pytest.approx(rpm)


def test_analog_link_follows_the_motor_command_volts(harness: object) -> None:
    h = harness(link='analog')
    volts = -0.05
    with open_amplifier(h.node.server.path, 'automatic'):
        deadline = time.monotonic() + 5.0
        while not h.commands.get_subscription_count():
            assert time.monotonic() < deadline
            time.sleep(0.01)
        h.commands.publish(MotorCommand(demand_volts=volts))
        t0 = h.now()
        moving = h.truth_after(t0 + 0.15, 0.3)
    expected = PARAMS.pump_displacement * 400.0 * volts * RAD_PER_S_PER_RPM / PARAMS.area
    # The EMI noise of the analog line (8 mV RMS, 500 Hz) averages out over 0.3 s.
    assert velocity(moving) == pytest.approx(expected, rel=0.15)


def test_hammer_moves_the_load_and_springs_back(harness: object, context: rclpy.Context) -> None:
    h = harness()
    client = h.probe.create_client(Trigger, '/plant/hammer')
    assert client.wait_for_service(timeout_sec=5.0)
    before = h.truth_after(h.now(), 0.05)[-1].position
    t0 = h.now()
    future = client.call_async(Trigger.Request())
    deadline = time.monotonic() + 5.0
    while not future.done():
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert future.result().success, future.result().message
    blow = h.truth_after(t0, 0.3)
    assert max(x.external_force for x in blow) == pytest.approx(40.0)
    peak = max(x.position for x in blow) - before
    assert 0.25 * 40.0 / OIL_SPRING < peak <= 2 * 40.0 / OIL_SPRING
    assert abs(blow[-1].position - before) < 0.5 * peak  # the oil column pushes it back


def test_flow_disturbance_at_run_time_drives_the_load(harness: object) -> None:
    h = harness()
    flow = 2e-7
    result = h.node.set_parameters([Parameter('flow_disturbance', value=flow)])
    assert result[0].successful
    t0 = h.now()
    moving = h.truth_after(t0 + 0.15, 0.3)
    assert moving[-1].flow_disturbance == flow
    assert velocity(moving) == pytest.approx(flow / PARAMS.area, rel=0.1)


def test_a_held_up_tick_keeps_the_stamp_of_the_time_it_stands_for(harness: object) -> None:
    """Stamps differ by the times the ticks covered, also across a tick held up in its step.

    A stamp taken after the step would put the held-up tick next to the one after it while
    their positions are a whole hold apart: a jump at many times the load's speed.
    """
    h = harness()
    assert h.node.set_parameters([Parameter('flow_disturbance', value=2e-7)])[0].successful
    plant = h.node.plant
    advance = plant.advance
    covered: dict[float, float] = {}  # the position after a tick -> the time it covered [s]

    def held_once(dt: float, demand_rpm: float) -> int:
        count = advance(dt, demand_rpm)
        covered[plant.truth().position] = dt
        if len(covered) == 300:
            time.sleep(0.030)
        return count

    with h.node.plant_lock:
        plant.advance = held_once
    truths = h.truth_after(h.now() + 0.1, 0.5)
    steps = [(covered[b.position], stamp_s(b) - stamp_s(a))
             for a, b in itertools.pairwise(truths) if b.position in covered]
    assert len(steps) > 300
    assert max(dt for dt, _ in steps) > 0.025, 'no tick covered the hold'
    for dt, stamp_step in steps:
        assert stamp_step == pytest.approx(dt, abs=5e-3)


def test_bad_run_time_parameters_are_refused(harness: object) -> None:
    h = harness()
    refused = h.node.set_parameters([
        Parameter('external_force', value=1e9),
        Parameter('tick', value=2e-3),
        Parameter('flow_disturbance', value=math.nan),
    ])
    assert [x.successful for x in refused] == [False, False, False]
    assert h.node.get_parameter('tick').value == 1e-3
    assert h.truth_after(h.now(), 0.05)[-1].external_force == 0.0


@pytest.mark.parametrize(('name', 'value', 'reason'), [
    ('link', 'wireless', 'link: must be'),
    ('plant_config', '/nonexistent/plant.yaml', 'plant_config: cannot read'),
    ('initial_position', 0.5, 'initial_position'),
    ('tick', 0.0, 'tick'),
])
def test_bad_start_parameters_are_refused(
    context: rclpy.Context, name: str, value: object, reason: str
) -> None:
    with pytest.raises(ParameterException, match=reason):
        PlantNode(context=context, parameter_overrides=[Parameter(name, value=value)])


def test_main_returns_2_on_a_bad_parameter() -> None:
    assert plant_node.main(['plant', '--ros-args', '-p', 'link:=wireless']) == 2


@pytest.mark.parametrize('fault', ['frozen', 'gone', 'garbage'])
def test_an_injected_device_fault_keeps_the_speed_and_breaks_the_link(
    harness: object, fault: str
) -> None:
    h = harness()
    with open_amplifier(h.node.server.path, 'manual') as port:
        send(port, b'CV0333\r')
        assert h.node.set_parameters([Parameter('device_fault', value=fault)])[0].successful
        if fault == 'gone':
            with pytest.raises(serial.SerialException):
                port.write(b'CV0000\r')
                port.read(1)
        else:
            port.write(b'CV0000\r')
            reply = port.read(8)
            assert b':' not in reply
            assert reply == (b'' if fault == 'frozen' else GARBLED_REPLY)
    # The last word acted and stays (garbage: CV0000 acted too; the line answered badly).
    rpm = 0.0 if fault == 'garbage' else 0x333 * RPM_PER_COUNT
    assert h.truth_after(h.now(), 0.05)[-1].motor_speed_demand_rpm == pytest.approx(rpm)
    again = h.node.set_parameters([Parameter('device_fault', value='frozen')])[0]
    assert not again.successful
    assert 'already' in again.reason
    assert not h.node.set_parameters([Parameter('device_fault', value='melted')])[0].successful


def test_shutdown_closes_the_pty(harness: object) -> None:
    h = harness()
    with serial.Serial(h.node.server.path, 9600, timeout=0.5) as port:
        h.close()
        with pytest.raises(serial.SerialException):
            port.write(b'SS\r')
            port.read(1)


def test_a_failing_tick_ends_the_loop_and_fails_the_node(harness: object) -> None:
    h = harness()

    def broken(dt: float, demand_rpm: float) -> int:
        raise FloatingPointError('plant diverged')

    with h.node.plant_lock:
        h.node.plant.advance = broken
    deadline = time.monotonic() + 5.0
    while not h.node.failure.done():
        assert time.monotonic() < deadline, 'the failure did not reach the node'
        time.sleep(0.01)
    assert h.node.failure.result() == 'FloatingPointError: plant diverged'
    assert h.node.tick_loop.error is not None
    status = h.node.diagnostic_status()
    assert status.level == DiagnosticStatus.ERROR
    assert 'tick loop failed' in status.message


def plant_file(tmp_path: Path, **changes: float) -> str:
    """Write the default plant parameters with ``changes`` to a YAML file; return its path."""
    values = dataclasses.asdict(dataclasses.replace(PARAMS, **changes))
    path = tmp_path / 'plant.yaml'
    path.write_text(yaml.safe_dump(values))
    return str(path)


def pressure_pairs(h: Harness, count: int) -> list[tuple[PlantTruth, PressureReading]]:
    """Wait for ``count`` fresh ``/eha/pressure`` readings; pair each with its tick's truth."""
    readings: list[PressureReading] = []
    h.probe.create_subscription(PressureReading, PRESSURE_TOPIC, readings.append, COUNT_QOS)
    after = h.now()
    deadline = time.monotonic() + 10.0
    while sum(stamp_s(r) > after for r in list(readings)) < count:
        assert time.monotonic() < deadline, 'too few pressure readings'
        time.sleep(0.01)
    fresh = [r for r in list(readings) if stamp_s(r) > after]
    last = max(stamp_s(r) for r in fresh)
    while not (h.truths and stamp_s(h.truths[-1]) >= last):  # the truths of the same ticks
        assert time.monotonic() < deadline + 5.0, 'the truths stopped'
        time.sleep(0.01)
    truth_at = {stamp_s(t): t for t in list(h.truths)}
    return [(truth_at[stamp_s(r)], r) for r in fresh if stamp_s(r) in truth_at]


def test_one_pressure_reading_per_tick_carries_the_transducer_noise_and_resolution(
    harness: object,
) -> None:
    pairs = pressure_pairs(harness(), 400)
    assert len(pairs) >= 300  # every reading has the truth of its tick
    stamps = [stamp_s(r) for _, r in pairs]
    assert len(set(stamps)) == len(stamps)  # one reading per tick
    readings = np.array([r.pressure_difference for _, r in pairs])
    true = np.array([t.pressure_difference for t, _ in pairs])
    steps = readings / PARAMS.pressure_resolution
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    deviation = readings - true
    # Gaussian noise plus a uniform quantisation error of resolution / sqrt(12) RMS.
    rms = np.hypot(PARAMS.pressure_noise, PARAMS.pressure_resolution / np.sqrt(12.0))
    assert np.std(deviation) == pytest.approx(rms, rel=0.2)
    assert abs(np.mean(deviation)) < 4.0 * rms / np.sqrt(len(pairs))
    assert all(r.header.frame_id == LOAD_FRAME_ID for _, r in pairs)


def test_a_noiseless_transducer_reads_the_load_force_over_the_area(
    harness: object, tmp_path: Path,
) -> None:
    h = harness(plant_config=plant_file(tmp_path, pressure_noise=0.0, pressure_resolution=0.0),
                external_force=200.0)
    pairs = pressure_pairs(h, 300)
    assert len(pairs) >= 200
    for truth, reading in pairs:
        assert reading.pressure_difference == truth.pressure_difference
    # The oil column holds the force (its spring settles in ms; friction takes a share).
    held = np.median([r.pressure_difference for _, r in pairs[-100:]])
    assert -200.0 / PARAMS.area * 1.1 < held < -200.0 / PARAMS.area * 0.5
