r"""Real-time benchmark of the live graph: does the controller run as a 1 kHz loop.

::

    realtime_benchmark [--duration S] [--controller fuzzy] [--baseline during|before]
                       [--settle S] [--domain-id N] [--output DIR] [--ros-args ...]

Runs the graph with the recorder beside a bare 1 kHz rclpy timer and reads the 1 kHz
streams from the bag afterwards; what it measures and how: docs/performance.md. The last
line is machine-readable.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from eha_common.intake import PolledSubscription, intake_node
from eha_common.realtime import set_process_fifo, sleep_until
from eha_common.topics import (
    COUNT_TOPIC,
    DIAGNOSTICS_TOPIC,
    READING_TOPIC,
    SENSOR_DATA_QOS,
    STATE_TOPIC,
    STATUS_TOPIC,
    TRUTH_TOPIC,
)
from eha_msgs.msg import AmplifierStatus, EncoderReading
from eha_sim.bags.store import topic_arrays

if TYPE_CHECKING:
    from collections.abc import Iterable, Sequence

PERIOD_NS = 1_000_000
"""Nominal tick period of the controller and the baseline (1 kHz) [ns]."""
LATE_NS = 1_500_000
"""A period longer than this is counted (1.5 nominal periods) [ns]."""
LIMIT_NS = 2_000_000
"""Goal: no period longer than this [ns]."""
JITTER_GOAL_US = 50.0
LATENCY_GOAL_US = 300.0


KEEP_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
"""Reliable, keep all: every amplifier status of the run."""
MAX_DOMAIN_ID = 232
"""Largest ROS domain id whose DDS ports are valid on Linux."""
DOMAIN_CANDIDATES = range(1, 20)
"""Domains tried for the run (the workspace's tests use 20 and above, manual runs 0)."""
DISCOVERY_WAIT = 1.5
"""Time to listen for other participants in a candidate domain [s]."""

_CLOCK_TICKS = os.sysconf('SC_CLK_TCK')
_POLICIES = {0: 'OTHER', 1: 'FIFO', 2: 'RR', 3: 'BATCH', 5: 'IDLE', 6: 'DEADLINE'}


def _ns(stamp: object) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


# --- statistics ------------------------------------------------------------------------


@dataclass(frozen=True)
class PeriodStatistics:
    """Statistics of a periodic loop's periods (all in microseconds but the counts)."""

    count: int
    p50: float
    p99: float
    p999: float
    max: float
    jitter_p99: float
    """99th percentile of ``|period - nominal|``."""
    over_1500us: int
    over_2000us: int

    @classmethod
    def of(cls, periods_ns: np.ndarray, nominal_ns: int = PERIOD_NS) -> PeriodStatistics:
        """Summarise periods [ns]; NaN figures when there are none."""
        periods = np.asarray(periods_ns, dtype=float)
        if periods.size == 0:
            return cls(0, *(5 * [float('nan')]), 0, 0)
        p50, p99, p999 = np.percentile(periods, [50, 99, 99.9]) * 1e-3
        jitter = float(np.percentile(np.abs(periods - nominal_ns), 99)) * 1e-3
        return cls(periods.size, float(p50), float(p99), float(p999), float(periods.max()) * 1e-3,
                   jitter, int(np.sum(periods > LATE_NS)), int(np.sum(periods > LIMIT_NS)))


def first_use_latencies(tick_ns: np.ndarray, used_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the distinct sample stamps the ticks used and, per sample, first tick - sample [ns].

    ``tick_ns`` are the ticks' stamps in tick order, ``used_ns`` the stamp of the sample each
    used; samples stamped 0 (none yet) are left out.
    """
    tick_ns, used_ns = np.asarray(tick_ns, dtype=np.int64), np.asarray(used_ns, dtype=np.int64)
    samples, first = np.unique(used_ns, return_index=True)
    keep = samples != 0
    return samples[keep], tick_ns[first[keep]] - samples[keep]


def missed_samples(published_ns: Iterable[int], used_ns: Iterable[int]) -> int:
    """Return how many samples of ``published_ns`` (stamps) no tick used (``used_ns``)."""
    return len(set(published_ns) - set(used_ns))


@dataclass
class ProcessCpu:
    """CPU time of one process over the measurement window."""

    name: str
    pid: int
    start: float = 0.0
    end: float = 0.0
    scheduling: str = ''

    def percent(self, seconds: float) -> float:
        """CPU used in % of one CPU over ``seconds``."""
        return 100.0 * (self.end - self.start) / seconds


def cpu_seconds(pid: int) -> float:
    """Return ``utime + stime`` of a process (all its threads) [s]; NaN once it is gone."""
    try:
        text = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return float('nan')
    fields = text[text.rindex(')') + 2:].split()
    return (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS


def all_cpu_seconds() -> dict[int, float]:
    """Return ``utime + stime`` [s] of every process of the host by pid."""
    times = {}
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit() and not math.isnan(seconds := cpu_seconds(int(entry.name))):
            times[int(entry.name)] = seconds
    return times


def others_cpu_seconds(start: dict[int, float], end: dict[int, float],
                       ours: Iterable[int]) -> float:
    """Return the CPU time [s] processes other than ``ours`` used between two snapshots.

    A lower bound: processes that started and ended between the snapshots are not seen.
    """
    skip = set(ours)
    return sum(seconds - start.get(pid, 0.0) for pid, seconds in end.items()
               if pid not in skip)


def scheduling_of(pid: int) -> str:
    """Return the policy and priority of the process's highest-priority thread."""
    best = (-1, 'OTHER')
    try:
        tasks = list(Path(f'/proc/{pid}/task').iterdir())
    except OSError:
        return '?'
    for task in tasks:
        try:
            text = (task / 'stat').read_text()
        except OSError:
            continue
        fields = text[text.rindex(')') + 2:].split()
        priority, policy = int(fields[37]), int(fields[38])
        best = max(best, (priority, _POLICIES.get(policy, str(policy))))
    priority, policy = best
    return policy if policy == 'OTHER' else f'{policy} {priority}'


def child_processes(pid: int) -> dict[str, int]:
    """Return the graph's node processes (children of ``pid``) by node name (``__node:=``)."""
    children: dict[str, int] = {}
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            pids = (task / 'children').read_text().split()
        except OSError:
            continue
        for child in map(int, pids):
            try:
                argv = Path(f'/proc/{child}/cmdline').read_bytes().decode().split('\0')
            except OSError:
                continue
            names = [a.split(':=', 1)[1] for a in argv if a.startswith('__node:=')]
            children[names[0] if names else Path(argv[0]).name] = child
    return children


# --- the baseline ----------------------------------------------------------------------


def run_baseline(duration: float) -> None:
    """Run a bare rclpy node with a 1 kHz timer for ``duration`` s; print its periods as JSON.

    The benchmark runs this in a subprocess: ``python -c`` importing this module.
    """
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node('realtime_benchmark_baseline')
    stamps: list[int] = []
    node.create_timer(PERIOD_NS * 1e-9, lambda: stamps.append(time.monotonic_ns()))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    start = time.monotonic()
    while time.monotonic() - start < duration:
        executor.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()
    statistics = PeriodStatistics.of(np.diff(np.asarray(stamps, dtype=np.int64)))
    print(json.dumps(statistics.__dict__), flush=True)


def _start_baseline(duration: float) -> subprocess.Popen:
    code = ('import sys; from eha_sim.realtime_benchmark import run_baseline; '
            'run_baseline(float(sys.argv[1]))')
    # Discovery off: a participant joining the graph's domain would stall its publishers
    # (Fast DDS opens a shared-memory port to it, see docs/performance.md).
    env = {**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'OFF'}
    return subprocess.Popen([sys.executable, '-c', code, str(duration)],
                            stdout=subprocess.PIPE, text=True, env=env)


def _baseline_result(process: subprocess.Popen) -> PeriodStatistics:
    output, _ = process.communicate()
    if process.returncode != 0 or not output.strip():
        say(f'baseline failed with exit status {process.returncode}')
        return PeriodStatistics.of(np.array([]))
    return PeriodStatistics(**json.loads(output.strip().splitlines()[-1]))


TRANSPORT_TOPIC = '/realtime_benchmark/transport'
TRANSPORT_PRIORITY = 80
"""SCHED_FIFO priority of the transport pair (that of the controller's and encoder's loops)."""


@dataclass(frozen=True)
class TransportFloor:
    """Latency of a bare rclpy publisher -> subscriber pair at 1 kHz [us]."""

    to_thread_p50: float
    to_thread_p99: float
    to_thread_max: float
    """From the publisher's stamp to the subscriber's thread having the message."""
    reception_p50: float
    reception_p99: float
    """From the publisher's stamp to the middleware's reception stamp in the subscriber."""
    count: int


def run_transport_pair(role: str, duration: float) -> None:
    """One side of the transport floor: ``publisher`` or ``subscriber`` for ``duration`` s.

    Both run in SCHED_FIFO :data:`TRANSPORT_PRIORITY` where permitted, as the encoder and the
    controller do; the publisher sends an EncoderReading stamped at 1 kHz deadlines, the
    subscriber waits for each on a wait set (eha_common.intake, as the controller's tick
    does) and prints a :class:`TransportFloor` as JSON. The benchmark runs both in
    subprocesses (``python -c`` importing this module).
    """
    set_process_fifo(TRANSPORT_PRIORITY)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node(f'realtime_benchmark_transport_{role}')
    clock = node.get_clock()
    end = time.monotonic() + duration
    if role == 'publisher':
        publisher = node.create_publisher(EncoderReading, TRANSPORT_TOPIC, SENSOR_DATA_QOS)
        msg = EncoderReading()
        deadline = time.monotonic_ns()
        while time.monotonic() < end:
            deadline += PERIOD_NS
            sleep_until(deadline)
            msg.header.stamp = clock.now().to_msg()
            publisher.publish(msg)
    else:
        intake = intake_node(node)
        readings = PolledSubscription(intake, EncoderReading, TRANSPORT_TOPIC,
                                      SENSOR_DATA_QOS)
        to_thread, reception = [], []
        while time.monotonic() < end:
            if readings.wait(0.01):
                for reading, info in readings.take_all():
                    stamp = _ns(reading.header.stamp)
                    to_thread.append(clock.now().nanoseconds - stamp)
                    reception.append(info.received_ns - stamp)
        intake.destroy_node()
        a, b = np.asarray(to_thread) * 1e-3, np.asarray(reception) * 1e-3
        floor = TransportFloor(*np.percentile(a, [50, 99, 100]), *np.percentile(b, [50, 99]),
                               int(a.size)) if a.size else TransportFloor(*5 * [math.nan], 0)
        print(json.dumps({k: float(v) for k, v in floor.__dict__.items()}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def measure_transport_floor(duration: float) -> TransportFloor | None:
    """Run the publisher and subscriber of the transport floor; None if the pair failed."""
    def start(role: str, seconds: float) -> subprocess.Popen:
        code = ('import sys; from eha_sim.realtime_benchmark import run_transport_pair; '
                'run_transport_pair(sys.argv[1], float(sys.argv[2]))')
        return subprocess.Popen([sys.executable, '-c', code, role, str(seconds)],
                                stdout=subprocess.PIPE, text=True)

    # The subscriber listens a little longer than the publisher sends, discovery included.
    subscriber = start('subscriber', duration + 3.0)
    publisher = start('publisher', duration + 2.0)
    publisher.communicate()
    output, _ = subscriber.communicate()
    if subscriber.returncode != 0 or publisher.returncode != 0 or not output.strip():
        say(f'transport floor failed (exit status {subscriber.returncode}, '
            f'{publisher.returncode})')
        return None
    values = json.loads(output.strip().splitlines()[-1])
    values['count'] = int(values['count'])
    return TransportFloor(**values)


# --- capture ---------------------------------------------------------------------------


@dataclass
class Capture:
    """What the benchmark's subscriptions received (the 1 kHz topics come from the bag)."""

    statuses: list[AmplifierStatus] = field(default_factory=list)
    recorder: dict[str, list[int]] = field(default_factory=dict)
    """Recorder's latest per-topic received/written/lost/write_errors."""


class CaptureNode(Node):
    """Subscribes to the amplifier's status and the recorder's diagnostics."""

    def __init__(self) -> None:
        """Create the subscriptions."""
        super().__init__('realtime_benchmark')
        self.capture = Capture()
        self.create_subscription(AmplifierStatus, STATUS_TOPIC, self.capture.statuses.append,
                                 KEEP_ALL)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics,
                                 QoSProfile(depth=100))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if not status.name.startswith('recorder'):
                continue
            suffix = ' received/written/lost/write_errors'
            self.capture.recorder = {
                kv.key.removesuffix(suffix): [int(x) for x in kv.value.split('/')]
                for kv in status.values if kv.key.endswith(suffix)
            }


# --- the run ---------------------------------------------------------------------------


def foreign_nodes(node: Node, ours: set[str]) -> list[str]:
    """Return the nodes in ``node``'s domain that are neither ``ours`` nor the graph's."""
    known = {'recorder', 'plant', 'encoder', 'amplifier', 'controller', 'graph'} | ours
    return sorted(name for name in set(node.get_node_names())
                  if name not in known  # nor one's hidden intake node (eha_common.intake):
                  and name.removeprefix('_').removesuffix('_intake') not in known)


def free_domain(candidates: Iterable[int]) -> int | None:
    """Return the first domain of ``candidates`` where no node is discovered, None if none."""
    for domain in candidates:
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            probe = Node('realtime_benchmark_probe', context=context)
            time.sleep(DISCOVERY_WAIT)
            others = foreign_nodes(probe, {probe.get_name()})
            probe.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
        if not others:
            return domain
        say(f'domain {domain} in use ({", ".join(others)}), trying the next')
    return None


def say(text: str) -> None:
    """Print a progress line on stderr."""
    print(f'[realtime_benchmark] {text}', file=sys.stderr, flush=True)


class _Stop:
    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum: int, frame: object) -> None:
        self.requested = True


def _wait_until_running(graph: subprocess.Popen, log: Path, timeout: float,
                        stop: _Stop) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not stop.requested:
        if '[graph] running' in log.read_text(errors='replace'):
            return True
        if graph.poll() is not None:
            return False
        time.sleep(0.1)
    return False


def _stop_graph(graph: subprocess.Popen) -> int:
    if graph.poll() is None:
        graph.send_signal(signal.SIGINT)
    try:
        return graph.wait(120)
    except subprocess.TimeoutExpired:
        graph.kill()
        return graph.wait()


def _stamp_arrays(bag: Path, topic: str, *fields: str) -> list[np.ndarray]:
    """Return, per stamp field of ``topic``'s messages in the bag, the stamps [ns]."""
    names = [f'{f}.{part}' for f in fields for part in ('sec', 'nanosec')]
    try:
        _, values = topic_arrays(bag, topic, names)
    except ValueError:  # the topic is not in the bag
        return [np.array([], dtype=np.int64) for _ in fields]
    return [values[f'{f}.sec'].astype(np.int64) * 1_000_000_000
            + values[f'{f}.nanosec'].astype(np.int64) for f in fields]


@dataclass
class Streams:
    """The 1 kHz streams as the bag holds them (stamps [ns])."""

    tick_ns: np.ndarray
    """Controller state stamps, sorted, each once."""
    used_ns: np.ndarray
    """Stamp of the reading each of those ticks used (0: none yet)."""
    reading_ns: np.ndarray
    """Encoder reading stamps, sorted, each once."""
    plant_tick_ns: np.ndarray
    """The plant node's tick stamps, sorted, each once: those of its truth and encoder count
    messages, which it stamps alike (a tick the recorder dropped one of still counts)."""
    drops: dict[str, int]
    """Per topic, messages the recorder dropped."""


def bag_streams(capture: Capture, bag: Path) -> Streams:
    """Read the 1 kHz streams from the bag; count what the recorder dropped.

    Drops per topic: the recorder's own count (sequence gaps and failed writes, from its
    last ``/diagnostics``) or, for plant truth and encoder count, which the plant stamps
    alike, the stamps of one missing from the other, whichever is larger.
    """
    bag_ticks, bag_used = _stamp_arrays(bag, STATE_TOPIC, 'header.stamp', 'position_stamp')
    (bag_readings,) = _stamp_arrays(bag, READING_TOPIC, 'header.stamp')
    (truth,) = _stamp_arrays(bag, TRUTH_TOPIC, 'header.stamp')
    (counts,) = _stamp_arrays(bag, COUNT_TOPIC, 'header.stamp')
    tick_ns, first = np.unique(bag_ticks, return_index=True)
    drops = {TRUTH_TOPIC: len(set(counts.tolist()) - set(truth.tolist())),
             COUNT_TOPIC: len(set(truth.tolist()) - set(counts.tolist()))}
    for topic, (_, _, lost, write_errors) in capture.recorder.items():
        drops[topic] = max(drops.get(topic, 0), lost + write_errors)
    return Streams(tick_ns, bag_used[first], np.unique(bag_readings),
                   np.union1d(truth, counts), drops)


@dataclass
class Results:
    """Every figure of one benchmark run."""

    duration: float
    controller: str
    load: tuple[tuple[float, float, float], tuple[float, float, float]]
    others_cpu: float
    """CPU time of the host's other processes over the window, a lower bound [s]."""
    intruders: list[str]
    """Nodes of other processes seen in the domain during the window."""
    ticks: PeriodStatistics
    baseline: PeriodStatistics
    floor: TransportFloor | None
    """The bare publisher -> subscriber pair measured before the graph, if it was."""
    readings: PeriodStatistics
    plant_ticks: PeriodStatistics
    latency_us: np.ndarray
    missed: int
    published: int
    wire_latency_ms: tuple[float, float]
    command_rate: float
    drops: dict[str, int]
    cpu: list[ProcessCpu]


def analyse(capture: Capture, window: tuple[int, int], bag: Path) -> dict[str, object]:
    """Compute the tick, latency, miss, amplifier and drop figures of the window [ns]."""
    start, end = window
    streams = bag_streams(capture, bag)
    inside = (streams.tick_ns >= start) & (streams.tick_ns <= end)
    tick_ns, used_ns = streams.tick_ns[inside], streams.used_ns[inside]
    readings = streams.reading_ns[(streams.reading_ns >= start) & (streams.reading_ns <= end)]
    plant_ticks = streams.plant_tick_ns[(streams.plant_tick_ns >= start)
                                        & (streams.plant_tick_ns <= end)]
    # A reading taken just before the window's end is used by a tick after it.
    published = readings[readings <= end - 2 * PERIOD_NS]
    samples, latencies = first_use_latencies(tick_ns, used_ns)
    latencies = latencies[samples >= start]
    statuses = [s for s in capture.statuses if start <= _ns(s.header.stamp) <= end
                and s.command_rate > 0 and np.isfinite(s.command_to_wire_latency)]
    if statuses:
        weights = np.array([s.command_rate for s in statuses])
        means = np.array([s.command_to_wire_latency for s in statuses])
        wire = (float(np.average(means, weights=weights)) * 1e3, float(means.max()) * 1e3)
        rate = float(weights.mean())
    else:
        wire, rate = (float('nan'), float('nan')), float('nan')
    return {
        'ticks': PeriodStatistics.of(np.diff(tick_ns)),
        'readings': PeriodStatistics.of(np.diff(readings)),
        'plant_ticks': PeriodStatistics.of(np.diff(plant_ticks)),
        'latency_us': latencies * 1e-3,
        'missed': missed_samples(published.tolist(), streams.used_ns.tolist()),
        'published': int(published.size),
        'wire_latency_ms': wire,
        'command_rate': rate,
        'drops': streams.drops,
    }


def _parse(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    args = list(argv[1:])
    ros_args = args[args.index('--ros-args'):] if '--ros-args' in args else []
    own = args[:len(args) - len(ros_args)]
    parser = argparse.ArgumentParser(
        prog='realtime_benchmark',
        description='Benchmark the live graph: controller tick period, sample-to-command '
        'latency, missed samples, recorder drops, CPU; against a bare rclpy 1 kHz timer.',
        epilog='Arguments from --ros-args on go to the graph (e.g. '
        '-p controller:scheduler:=timer).')
    parser.add_argument('--duration', type=float, default=60.0, metavar='S',
                        help='measurement time (default: 60 s)')
    parser.add_argument('--controller', default='fuzzy',
                        help='controller executable of the graph (default: fuzzy)')
    parser.add_argument('--baseline', choices=('during', 'before'), default='during',
                        help='run the bare-timer baseline during the measurement (default) '
                        'or alone before it')
    parser.add_argument('--output', type=Path, metavar='DIR',
                        help='keep the bag, graph.log and the measurement window (window.json) '
                        'in DIR (default: a temporary directory, removed)')
    parser.add_argument('--transport-floor', type=float, default=5.0, metavar='S',
                        help='before the graph, measure a bare rclpy publisher -> subscriber '
                        'pair at 1 kHz for S seconds (and 2 s of discovery), the floor of '
                        'the sample -> command latency (default: 5 s; 0: skip)')
    parser.add_argument('--settle', type=float, default=2.0, metavar='S',
                        help='start measuring this long after the graph runs (default: 2 s)')
    parser.add_argument('--startup-timeout', type=float, default=120.0, metavar='S',
                        help='longest wait for the graph to run (default: 120 s)')
    parser.add_argument('--domain-id', type=int, metavar='N',
                        help='ROS_DOMAIN_ID of the benchmark and its graph (default: the first '
                        f'of {DOMAIN_CANDIDATES.start} to {DOMAIN_CANDIDATES.stop - 1} where no '
                        'node is found)')
    options = parser.parse_args(own)
    if not options.duration > 0:
        parser.error(f'--duration: must be positive, got {options.duration}')
    if not options.transport_floor >= 0:
        parser.error(f'--transport-floor: must not be negative, got {options.transport_floor}')
    if not options.settle >= 0:
        parser.error(f'--settle: must not be negative, got {options.settle}')
    if options.domain_id is not None and not 0 <= options.domain_id <= MAX_DOMAIN_ID:
        parser.error(f'--domain-id: must be 0 to {MAX_DOMAIN_ID}, got {options.domain_id}')
    return options, ros_args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark; print the table and the machine-readable line; 0, or 1 on failure."""
    argv = list(sys.argv if argv is None else argv)
    options, ros_args = _parse(argv)
    if options.output is not None:
        if options.output.exists():
            say(f'--output: {options.output} exists; choose a new directory')
            return 2
        options.output.mkdir(parents=True)
        workdir = options.output
    else:
        workdir = Path(tempfile.mkdtemp(prefix='eha_realtime_benchmark_'))
    try:
        return _run(options, ros_args, workdir)
    finally:
        if options.output is None:
            shutil.rmtree(workdir, ignore_errors=True)


def _run(options: argparse.Namespace, ros_args: list[str], workdir: Path) -> int:
    duration = options.duration
    # The graph and this node in a domain of their own: a participant that joins the domain
    # (another graph on the host, a ros2 command) stalls the publishers (docs/performance.md).
    domain = options.domain_id
    if domain is None:
        domain = free_domain(DOMAIN_CANDIDATES)
        if domain is None:
            say(f'no free domain among {list(DOMAIN_CANDIDATES)}; give one with --domain-id')
            return 1
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    say(f'ROS_DOMAIN_ID {domain}')
    floor = None
    if options.transport_floor > 0:
        say(f'transport floor: bare rclpy publisher -> subscriber, {options.transport_floor:g} s')
        floor = measure_transport_floor(options.transport_floor)
    baseline = None
    if options.baseline == 'before':
        say(f'baseline: bare rclpy 1 kHz timer alone for {duration:g} s')
        baseline = _baseline_result(_start_baseline(duration))
    stop = _Stop()
    handlers = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = CaptureNode()
    executor = EventsExecutor()
    executor.add_node(node)
    spinning = threading.Event()
    spinning.set()

    def spin() -> None:
        # EventsExecutor.spin() never returns control to Python: spin_once in a loop.
        while spinning.is_set():
            executor.spin_once(timeout_sec=0.1)

    spinner = threading.Thread(target=spin, name='capture', daemon=True)
    spinner.start()
    bag, log = workdir / 'bag', workdir / 'graph.log'
    command = [sys.executable, '-m', 'eha_sim.graph', '--controller', options.controller,
               '--record', str(bag), *ros_args]
    say(f'starting the graph: {" ".join(command[1:])} (log: {log})')
    with log.open('w') as log_file:
        graph = subprocess.Popen(command, stdout=log_file, stderr=subprocess.STDOUT)
    baseline_process = None
    try:
        if not _wait_until_running(graph, log, options.startup_timeout, stop):
            say('the graph did not start; its log ends with:')
            print(''.join(log.read_text(errors='replace').splitlines(True)[-30:]),
                  file=sys.stderr)
            return 1
        time.sleep(options.settle)
        cpu = [ProcessCpu(name, pid) for name, pid in child_processes(graph.pid).items()]
        cpu += [ProcessCpu('graph', graph.pid), ProcessCpu('benchmark', os.getpid())]
        if baseline is None:
            baseline_process = _start_baseline(duration)
            cpu.append(ProcessCpu('baseline', baseline_process.pid))
        load_start = os.getloadavg()
        host_start = all_cpu_seconds()
        start_ns = node.get_clock().now().nanoseconds
        wall = time.monotonic()
        for process in cpu:
            process.start = cpu_seconds(process.pid)
            process.scheduling = scheduling_of(process.pid)
        say(f'measuring for {duration:g} s')
        intruders: set[str] = set()
        checked = wall
        while time.monotonic() - wall < duration and not stop.requested:
            if graph.poll() is not None:
                say(f'the graph exited with {graph.returncode} during the measurement')
                return 1
            if time.monotonic() - checked > 1.0:
                checked = time.monotonic()
                intruders.update(foreign_nodes(node, {node.get_name()}))
            time.sleep(0.1)
        for process in cpu:
            process.end = cpu_seconds(process.pid)
        elapsed = time.monotonic() - wall
        end_ns = node.get_clock().now().nanoseconds
        load_end = os.getloadavg()
        ours = {p.pid for p in cpu} | set(child_processes(os.getpid()).values())
        others_cpu = others_cpu_seconds(host_start, all_cpu_seconds(), ours)
        # Let the controller's last states reach us before the controller stops.
        time.sleep(0.5)
        say('stopping the graph')
        status = _stop_graph(graph)
        if status != 0:
            say(f'the graph exited with {status} (log: {log})')
        if baseline_process is not None:
            baseline = _baseline_result(baseline_process)
            baseline_process = None
    finally:
        if graph.poll() is None:
            _stop_graph(graph)
        if baseline_process is not None:
            baseline_process.kill()
            baseline_process.wait()
        spinning.clear()
        spinner.join()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
    if options.output is not None:
        (workdir / 'window.json').write_text(json.dumps({'start_ns': start_ns,
                                                         'end_ns': end_ns}))
    say(f'reading the bag {bag}')
    figures = analyse(node.capture, (start_ns, end_ns), bag)
    results = Results(elapsed, options.controller, (load_start, load_end), others_cpu,
                      sorted(intruders), baseline=baseline, floor=floor, cpu=cpu,
                      **figures)
    print(report(results))
    return 0


def report(r: Results) -> str:
    """Return the table and, last, the machine-readable line."""
    t, b, e = r.ticks, r.baseline, r.readings
    lat = r.latency_us
    lat_p50, lat_p99, lat_max = (np.percentile(lat, [50, 99, 100]) if lat.size
                                 else 3 * [float('nan')])
    ratio = t.jitter_p99 / b.jitter_p99 if b.jitter_p99 > 0 else float('nan')
    dropped = sum(r.drops.values())
    (l1, l5, _), (e1, e5, _) = r.load

    def periods(name: str, s: PeriodStatistics) -> str:
        return (f'{name:<26}{s.p50:9.1f}{s.p99:9.1f}{s.p999:9.1f}{s.max:9.1f}'
                f'{s.jitter_p99:10.1f}{s.over_1500us:8d}{s.over_2000us:7d}{s.count:8d}')

    lines = [
        f'realtime benchmark: {r.controller} controller, {r.duration:.1f} s, '
        f'{os.cpu_count()} CPUs, load average (1/5 min) {l1:.2f}/{l5:.2f} at start, '
        f'{e1:.2f}/{e5:.2f} at end',
        '',
        f'{"period [us]":<26}{"p50":>9}{"p99":>9}{"p99.9":>9}{"max":>9}'
        f'{"|dev|p99":>10}{">1.5ms":>8}{">2ms":>7}{"count":>8}',
        periods('controller tick', t),
        periods('baseline rclpy timer', b),
        periods('encoder readings', e),
        periods('plant tick', r.plant_ticks),
        f'jitter ratio controller/baseline (|dev| p99): {ratio:.2f}',
        '',
        f'sample -> command latency [us]: p50 {lat_p50:.1f}, p99 {lat_p99:.1f}, '
        f'max {lat_max:.1f} ({lat.size} samples)',
        'transport floor (bare rclpy publisher -> subscriber, 1 kHz, before the graph) '
        '[us]: ' + (f'to the thread p50 {r.floor.to_thread_p50:.1f}, p99 '
                    f'{r.floor.to_thread_p99:.1f}, max {r.floor.to_thread_max:.1f}; '
                    f'middleware reception p50 {r.floor.reception_p50:.1f}, p99 '
                    f'{r.floor.reception_p99:.1f} ({r.floor.count} messages)'
                    if r.floor is not None else 'not measured'),
        f'samples missed by the controller: {r.missed} of {r.published} readings',
        f'amplifier command -> wire [ms]: mean {r.wire_latency_ms[0]:.2f}, worst report '
        f'{r.wire_latency_ms[1]:.2f} ({r.command_rate:.1f} frames/s)',
        f'recorder dropped: {dropped} ('
        + ', '.join(f'{topic} {n}' for topic, n in sorted(r.drops.items())) + ')',
        'CPU [% of one CPU] and scheduling: ' + ', '.join(
            f'{p.name} {p.percent(r.duration):.0f}% ({p.scheduling})' for p in r.cpu),
        f'other processes of the host: at least {100 * r.others_cpu / r.duration:.0f}% of '
        f'one CPU; these: {sum(p.percent(r.duration) for p in r.cpu):.0f}%',
        'other nodes in the domain during the run: ' + (
            ', '.join(r.intruders) + ' (each joining participant stalls the publishers)'
            if r.intruders else 'none'),
        '',
        'goals: jitter p99 <= 50 us: {}; no period > 2 ms: {}; latency p99 <= 300 us: {}; '
        'no sample missed: {}; recorder keeps every message: {}'.format(*(
            'yes' if ok else 'NO' for ok in (
                t.jitter_p99 <= JITTER_GOAL_US, t.over_2000us == 0,
                lat_p99 <= LATENCY_GOAL_US, r.missed == 0, dropped == 0))),
        f'period_p99_us={t.jitter_p99:.1f} period_max_us={t.max:.1f} '
        f'over_1500us={t.over_1500us} latency_p99_us={lat_p99:.1f} missed={r.missed} '
        f'dropped={dropped} baseline_p99_us={b.jitter_p99:.1f}',
    ]
    return '\n'.join(lines)


if __name__ == '__main__':
    raise SystemExit(main())


__all__ = ['Capture', 'CaptureNode', 'PeriodStatistics', 'ProcessCpu', 'Results', 'Streams',
           'TransportFloor', 'all_cpu_seconds', 'analyse', 'bag_streams', 'child_processes',
           'cpu_seconds', 'first_use_latencies', 'main', 'measure_transport_floor',
           'missed_samples', 'others_cpu_seconds', 'report', 'run_baseline',
           'run_transport_pair', 'scheduling_of']
