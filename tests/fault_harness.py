"""Fault-injection harness: the simulated graph as separate processes, a watcher, the table.

:class:`LiveGraph` starts the installed node executables with ``config/sim.yaml`` as
``ros2 launch`` (and ``graph``) do, each in a process group of its own with its console in
a file, on a DDS domain of its own; :class:`Watcher` records what the faults show, with the
publishers' stamps (the system clock of every process on this host); :func:`measure` turns
an injection into a row of docs/reliability.md.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.client import Client
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from std_srvs.srv import Trigger

from eha_common.intake import PolledSubscription, intake_node
from eha_common.testing import domain_id
from eha_common.topics import (
    DIAGNOSTICS_TOPIC,
    LOAD_FRAME_ID,
    READING_TOPIC,
    RELIABLE_QOS,
    SENSOR_DATA_QOS,
    STATE_TOPIC,
    STATUS_TOPIC,
    TRUTH_TOPIC,
)
from eha_msgs.msg import (
    AmplifierStatus,
    ControllerState,
    EncoderReading,
    PlantTruth,
)
from eha_sim.graph import (
    START_PRIORITIES,
    GraphNode,
    _preexec,
    executable_path,
    parameters_file,
    realtime_permitted,
)

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Sequence

RESOLUTION = 50e-9
"""The ISC3N scale's metres per count (appendix A)."""

NODES = {
    'plant': GraphNode('plant', 'eha_sim', 'plant'),
    'encoder': GraphNode('encoder', 'eha_encoder', 'encoder'),
    'amplifier': GraphNode('amplifier', 'eha_amplifier', 'amplifier'),
    'controller': GraphNode('controller', 'eha_controller', 'switched_gain'),
    'recorder': GraphNode('recorder', 'eha_sim', 'recorder'),
}
"""The graph's nodes by name, as ``eha_sim.graph`` starts them (switched-gain law)."""

SINE = ('-p', 'reference:=sine', '-p', 'reference_amplitude:=0.002',
        '-p', 'reference_frequency:=1.0', '-p', 'reference_delay:=0.0')
"""Controller arguments of the faults: a 2 mm, 1 Hz sine keeps the motor turning."""

LOG_LINE = re.compile(r'\[(DEBUG|INFO|WARN|ERROR|FATAL)\] \[(\d+\.\d+)\] \[([^\]]+)\]: (.*)')
"""A line of the ROS console (``RCUTILS_CONSOLE_OUTPUT_FORMAT`` below)."""

REALTIME = realtime_permitted()
"""Plant, amplifier and recorder start in SCHED_FIFO where permitted, as ``graph`` starts them."""

WATCH_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10_000,
                       reliability=ReliabilityPolicy.RELIABLE)
"""The watcher's 1 kHz subscriptions: reliable, and a queue no burst of the graph fills."""

READING_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10_000,
                         reliability=ReliabilityPolicy.BEST_EFFORT)
"""The watcher's subscription to the encoder's best-effort readings."""

SERVICES = {'/plant/set_parameters': SetParameters, '/controller/reset_fault': Trigger}
"""The graph's services the faults call, by name."""

RESEND_PERIOD = 1.0
"""Time after which an unanswered service request is sent again [s]."""

POLL_PERIOD = 0.005
"""Longest time between two takes of the watcher's 1 kHz topics [s]. It takes them in
batches: a callback per message costs about half a core, which beside the graph's
SCHED_FIFO threads reaches the kernel's real-time limit (``sched_rt_runtime_us``, 95 %),
and every SCHED_FIFO thread is then throttled for tens of ms (docs/performance.md)."""

WATCHER_PRIORITY = 50
"""SCHED_FIFO priority of the watcher's thread where permitted: below every node, above
the host's other work (at normal priority a busy host can starve it for seconds)."""

START_TIMEOUT = 60.0
"""Longest wait for each stage of the graph's start-up [s]."""

STARTUP_FAULTS: list[str] = []
"""Faults the controller latched while a graph of this session started (then reset)."""


def stamp_s(msg: object) -> float:
    """Header stamp of ``msg`` in seconds (system clock)."""
    return Time.from_msg(msg.header.stamp).nanoseconds * 1e-9


@dataclass(frozen=True)
class LogLine:
    """One line of a node's console."""

    time: float
    level: str
    logger: str
    text: str

    def __str__(self) -> str:
        return f'[{self.level}] [{self.logger}]: {self.text}'


class Process:
    """A node executable in its own process group, its console in ``log``."""

    def __init__(self, name: str, command: Sequence[str], log: Path, env: dict[str, str],
                 preexec: Callable[[], None] | None = None) -> None:
        self.name = name
        self.log = log
        self._file = log.open('wb')
        self.popen = subprocess.Popen(command, stdout=self._file, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, env=env, process_group=0,
                                      preexec_fn=preexec)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def signal(self, signum: int) -> float:
        """Send ``signum`` to the process; return the system time just before."""
        now = time.time()
        os.kill(self.pid, signum)
        return now

    def wait(self, timeout: float) -> int | None:
        """Return the exit code, or None when still running after ``timeout`` s."""
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def lines(self) -> list[LogLine]:
        """Return the console lines written so far that are ROS log lines."""
        found: list[LogLine] = []
        for raw in self.log.read_text(errors='replace').splitlines():
            match = LOG_LINE.search(raw)
            if match:
                level, t, logger, text = match.groups()
                found.append(LogLine(float(t), level, logger, text))
            elif found and raw.strip():  # a message of several lines: join them
                last = found[-1]
                found[-1] = LogLine(last.time, last.level, last.logger,
                                    f'{last.text} / {raw.strip()}'.removeprefix(' / '))
        return found

    def text(self) -> str:
        return self.log.read_text(errors='replace')

    def kill_group(self) -> None:
        """Kill the process group (whatever the node left behind) and reap the process."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.pid, signal.SIGKILL)
        self.popen.wait()
        self._file.close()


@dataclass
class Watcher:
    """What the test process sees of the graph, with the publishers' stamps.

    Each list holds tuples whose first element is the message's stamp [s].
    """

    context: Context
    node: Node = field(init=False)
    truth: list[tuple[float, float, float]] = field(default_factory=list)
    """(stamp, motor_speed_demand_rpm, position)"""
    state: list[tuple[float, bool, str, float, float]] = field(default_factory=list)
    """(stamp, fault, fault_reason, output volts, position: NaN before the first reading)"""
    status: list[tuple[float, str, int, int, str]] = field(default_factory=list)
    """(stamp, state, last_word, errors, last_error)"""
    diagnostics: list[tuple[float, str, int, str]] = field(default_factory=list)
    """(stamp, status name, level, message)"""
    readings: list[tuple[float, float]] = field(default_factory=list)
    """(stamp, position) of the encoder's readings and the crafted ones"""

    def __post_init__(self) -> None:
        self.node = Node('fault_watcher', context=self.context)
        intake = self._intake = intake_node(self.node)
        self._polled = [
            (PolledSubscription(intake, PlantTruth, TRUTH_TOPIC, WATCH_QOS), self.truth,
             lambda m: (stamp_s(m), m.motor_speed_demand_rpm, m.position)),
            (PolledSubscription(intake, ControllerState, STATE_TOPIC, WATCH_QOS), self.state,
             lambda m: (stamp_s(m), m.fault, m.fault_reason, m.output, m.position)),
            (PolledSubscription(intake, EncoderReading, READING_TOPIC, READING_QOS),
             self.readings, lambda m: (stamp_s(m), m.position)),
        ]
        sub = self.node.create_subscription
        sub(AmplifierStatus, STATUS_TOPIC, lambda m: self.status.append(
            (stamp_s(m), m.state, m.last_word, m.errors, m.last_error)), RELIABLE_QOS)
        sub(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics, RELIABLE_QOS)
        self._reading_pub = self.node.create_publisher(EncoderReading, READING_TOPIC,
                                                       SENSOR_DATA_QOS)
        self._clients: dict[str, Client] = {
            name: self.node.create_client(service_type, name)
            for name, service_type in SERVICES.items()}
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.diagnostics.append((stamp_s(msg), status.name, int.from_bytes(status.level),
                                     status.message))

    def publish_reading(self, position: float) -> None:
        """Publish one encoder reading of ``position`` stamped now (a crafted reading)."""
        msg = EncoderReading()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.header.frame_id = LOAD_FRAME_ID
        msg.position = position
        msg.resolution = RESOLUTION
        if math.isfinite(position) and abs(position) < 100.0:
            msg.raw_count = math.floor(position / RESOLUTION) % 2**32
        self._reading_pub.publish(msg)

    def call(self, name: str, request: object, timeout: float = 5.0) -> object:
        """Call a service of :data:`SERVICES`; return the response (AssertionError on timeout).

        The clients of :data:`SERVICES` exist from the watcher's start, so the graph's
        servers have matched them before the first call: a request from a client made
        just before it can be answered before the server matched its response reader,
        and that answer is lost. An unanswered request is sent again every
        ``RESEND_PERIOD`` (the graph's services here are idempotent).
        """
        assert name in self._clients, f'{name} is not one of the SERVICES'
        client = self._clients[name]
        deadline = time.monotonic() + timeout
        assert client.wait_for_service(timeout), f'no service {name}'
        while time.monotonic() < deadline:
            future = client.call_async(request)
            resend = min(deadline, time.monotonic() + RESEND_PERIOD)
            while not future.done() and time.monotonic() < resend:
                time.sleep(0.01)
            if future.done():
                return future.result()
            client.remove_pending_request(future)
        raise AssertionError(f'{name} did not answer within {timeout:g} s')

    def set_parameter(self, node: str, name: str, value: str) -> None:
        """Set a string parameter of ``node``; AssertionError when refused."""
        request = SetParameters.Request(parameters=[ParameterMsg(
            name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                            string_value=value))])
        result = self.call(f'/{node}/set_parameters', request).results[0]
        assert result.successful, result.reason

    def reset_fault(self, timeout: float = 0.0) -> None:
        """Clear the controller's latched fault (its ``~/reset_fault``).

        A reset refused (the newest reading too old) is asked again for ``timeout`` s.
        """
        deadline = time.monotonic() + timeout
        while not (response := self.call('/controller/reset_fault',
                                          Trigger.Request())).success:
            assert time.monotonic() < deadline, response.message
            time.sleep(0.1)

    def wait(self, ready: Callable[[], object], what: str,
             timeout: float = START_TIMEOUT) -> None:
        """Wait until ``ready()``; AssertionError naming ``what`` after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not ready():
            assert time.monotonic() < deadline, f'timed out after {timeout:g} s: {what}'
            time.sleep(0.02)

    def commands(self) -> list[tuple[float, float]]:
        """(stamp, volts) of the controller's commands (its state's output)."""
        return [(s[0], s[3]) for s in list(self.state)]

    def caught_up(self, stamp: float, timeout: float = 10.0) -> None:
        """Wait until truth and controller state (while they flow) have reached ``stamp``."""
        deadline = time.monotonic() + timeout
        streams = (self.truth, self.state)
        while time.monotonic() < deadline:
            lengths = [len(x) for x in streams]
            time.sleep(0.05)
            grown = zip(streams, lengths, strict=True)
            if all(len(x) == n or x[-1][0] >= stamp for x, n in grown):
                return

    def _spin(self) -> None:
        if REALTIME:  # this thread only: below every node, above the host's other work
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(WATCHER_PRIORITY))
        while not self._stopping.is_set():
            self.executor.spin_once(timeout_sec=POLL_PERIOD)
            for subscription, into, row in self._polled:
                into.extend(row(m) for m, _ in subscription.take_all())

    def close(self) -> None:
        self._stopping.set()
        self._thread.join()
        self.executor.shutdown()
        self._intake.destroy_node()
        self.node.destroy_node()


class LiveGraph:
    """The simulated graph as processes on a domain of its own, and a :class:`Watcher`."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.domain = domain_id()
        self.env = {**os.environ, 'ROS_DOMAIN_ID': str(self.domain), 'PYTHONUNBUFFERED': '1',
                    'RCUTILS_LOGGING_BUFFERED_STREAM': '0', 'RCUTILS_COLORIZED_OUTPUT': '0',
                    'RCUTILS_CONSOLE_OUTPUT_FORMAT': '[{severity}] [{time}] [{name}]: {message}'}
        self.processes: dict[str, Process] = {}
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain)
        self.watcher = Watcher(self.context)

    def start(self, name: str, *arguments: str, log_name: str | None = None,
              preexec: Callable[[], None] | None = None) -> Process:
        """Start node ``name`` (a key of ``NODES``) with ``sim.yaml`` and ``arguments``.

        The process gets the scheduling ``graph`` gives it, then runs ``preexec`` (a limit).
        """
        path = executable_path(NODES[name])
        assert path is not None, f'{name} is not installed: run scripts/setup'
        command = [str(path), '--ros-args', '-r', f'__node:={name}',
                   '--params-file', str(parameters_file()), *arguments]
        log = self.directory / f'{log_name or name}.log'
        scheduling = _preexec(START_PRIORITIES.get(name, 0) if REALTIME else 0)

        def prepare() -> None:
            scheduling()
            if preexec is not None:
                preexec()

        process = Process(name, command, log, self.env, prepare)
        self.processes[log_name or name] = process
        return process

    def start_loop(self) -> None:
        """Start plant, encoder, amplifier, then the controller (``SINE``); wait until it runs.

        Each stage waits for the state the next one needs (readings flowing, the amplifier
        active), as ``graph`` does. Running: of the last 0.3 s, the controller commanded
        0.2 s without a fault and the motor turned 0.2 s. A fault the controller latched
        while starting (a start-up stall of a process) is kept in :data:`STARTUP_FAULTS`
        and reset.
        """
        for name in ('plant', 'encoder', 'amplifier'):
            self.start(name)
        w = self.watcher
        w.wait(lambda: len(w.readings) > 100, 'the encoder to publish readings')
        w.wait(lambda: any(s[1] == 'active' for s in list(w.status)),
               'the amplifier to be active')
        self.start('controller', *SINE)
        w.wait(lambda: any(math.isfinite(s[4]) for s in list(w.state)),
               'the controller to take a reading')
        since = w.state[0][0]
        deadline = time.monotonic() + START_TIMEOUT
        while not (sum(1 for s in list(w.state)[-300:] if not s[1] and s[3]) > 200
                   and sum(1 for t in list(w.truth)[-300:] if t[1]) > 200):
            assert time.monotonic() < deadline, (
                f'timed out after {START_TIMEOUT:g} s: the controller to command 0.2 s '
                'and the motor to turn')
            faulted = [s for s in list(w.state) if s[1] and s[0] >= since]
            if faulted:
                STARTUP_FAULTS.append(faulted[0][2])
                w.reset_fault(timeout=10.0)
                since = time.time()
            time.sleep(0.02)

    def __getitem__(self, name: str) -> Process:
        return self.processes[name]

    def console(self, names: Iterable[str] | None = None, after: float = 0.0,
                levels: tuple[str, ...] = ('ERROR', 'FATAL')) -> list[LogLine]:
        """Return the lines of ``names`` (None: all) at ``levels`` logged at ``after`` or later."""
        lines = []
        for key, process in self.processes.items():
            if names is None or key in names:
                lines += [x for x in process.lines() if x.level in levels and x.time >= after]
        return sorted(lines, key=lambda x: x.time)

    def stop(self, timeout: float = 5.0) -> None:
        """SIGINT every node in reverse start order, then kill each process group."""
        for process in reversed(self.processes.values()):
            if process.popen.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(process.pid, signal.SIGCONT)
                    os.kill(process.pid, signal.SIGINT)
                process.wait(timeout)
            process.kill_group()
        self.watcher.close()
        rclpy.try_shutdown(context=self.context)


def diagnostics_errors(watcher: Watcher, after: float) -> list[tuple[float, str, int, str]]:
    """Diagnostic statuses at ERROR stamped at ``after`` or later."""
    return [d for d in list(watcher.diagnostics)
            if d[2] >= int.from_bytes(DiagnosticStatus.ERROR) and d[0] >= after]


def zero_runs(samples: Sequence[tuple[float, float]],
              after: float) -> list[tuple[float, float]]:
    """Each run of zeros of ``samples`` at ``after`` or later: (its first stamp, the stamp of
    the next non-zero value, inf when it lasts to the end)."""
    runs: list[tuple[float, float]] = []
    start = None
    for stamp, value in samples:
        if stamp < after:
            continue
        if value == 0.0:
            start = stamp if start is None else start
        elif start is not None:
            runs.append((start, stamp))
            start = None
    if start is not None:
        runs.append((start, math.inf))
    return runs


def first_zero(samples: Sequence[tuple[float, float]], after: float) -> float | None:
    """Stamp from which the value is 0 to the end of ``samples``, at ``after`` or later."""
    runs = zero_runs(samples, after)
    return runs[-1][0] if runs and runs[-1][1] == math.inf else None


CONSOLE_WIDTH = 300
"""Characters of a console line the table shows (a traceback is cut)."""


@dataclass
class Row:
    """One row of docs/reliability.md, times in seconds after the injection."""

    fault: str
    detection: float | None = None
    detected_by: str = ''
    zero: float | None = None
    zero_note: str = ''
    data_lost: str = 'none'
    console: str = ''

    def markdown(self) -> str:
        detection = ('not detected' if self.detection is None
                     else f'{self.detection * 1e3:.1f} ms ({self.detected_by})')
        zero = 'never' if self.zero is None else f'{self.zero * 1e3:.1f} ms'
        if self.zero is not None and self.detection is not None:
            zero += f' ({(self.zero - self.detection) * 1e3:.1f} ms after detection)'
        if self.zero_note:
            zero += f'; {self.zero_note}'
        console = self.console if len(self.console) <= CONSOLE_WIDTH else (
            self.console[:CONSOLE_WIDTH] + ' ...')
        console = console.replace('|', '\\|') or 'nothing at ERROR'
        return f'| {self.fault} | {detection} | {zero} | {self.data_lost} | {console} |'


ROWS: list[Row] = []
"""The rows measured in this session, in test order."""


def measure(graph: LiveGraph, fault: str, injected: float, observe: float = 0.6,
            zero_from: str = 'truth') -> Row:
    """Watch ``observe`` s after a fault injected at ``injected``; record and return its row.

    Detection is the earliest of: a faulted controller state, an amplifier status ``fault``,
    an ERROR diagnostic, an ERROR or FATAL console line, the controller's WARN that readings
    stopped (it commands 0 V from then on). To 0 V is the stamp from which the
    plant's demand in effect (``zero_from='truth'``) or the controller's command
    (``'command'``) stays 0 to the end of the observation.
    """
    time.sleep(observe)
    w = graph.watcher
    w.caught_up(injected + observe)
    candidates = []
    faulted = [s[0] for s in list(w.state) if s[1] and s[0] >= injected]
    if faulted:
        candidates.append((faulted[0], 'controller latch'))
    tripped = [s[0] for s in list(w.status) if s[1] == 'fault' and s[0] >= injected]
    if tripped:
        candidates.append((tripped[0], 'amplifier status fault'))
    errors = diagnostics_errors(w, injected)
    if errors:
        candidates.append((errors[0][0], f'diagnostics: {errors[0][1]}'))
    lines = graph.console(after=injected)
    if lines:
        candidates.append((lines[0].time, f'{lines[0].logger} log'))
    gaps = [x for x in graph.console(['controller'], after=injected, levels=('WARN',))
            if x.text.startswith('no encoder reading for over')]
    if gaps:  # lost readings: 0 V at once, the latch only after encoder_gap_latch
        candidates.append((gaps[0].time, 'controller gap (0 V)'))
    row = Row(fault, console=str(lines[0]) if lines else '')
    if candidates:
        stamp, row.detected_by = min(candidates)
        row.detection = stamp - injected
    samples = ([(t, rpm) for t, rpm, _ in list(w.truth)] if zero_from == 'truth'
               else w.commands())
    zero = first_zero(samples, injected)
    row.zero = None if zero is None else zero - injected
    ROWS.append(row)
    return row


def load_average() -> str:
    """The host's 1-minute load average and its cores, for the table's header."""
    return f'load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores'


def write_table(path: Path, rows: Sequence[Row], header: str) -> None:
    """Write docs/reliability.md: ``header``, then the table of ``rows``."""
    table = ['| fault | detection | to 0 V | data lost | console said |',
             '|---|---|---|---|---|', *(row.markdown() for row in rows)]
    path.write_text(header.rstrip() + '\n\n' + '\n'.join(table) + '\n')

