"""Encoder node: publishes the load position read from the Gurley ISC3N card.

The node always runs ISC3NDriver, the port of the thesis's ``isc3n`` S-function.
With ``backend:=isc3n`` the driver accesses the card through ``/dev/port``;
with ``backend:=sim`` it accesses an ISC3NEmulator whose counter follows the
latest ``/eha/sim/encoder_count`` message, so the simulated loop exercises the
same register sequence. The simulator's count is the card's counter including
its preset: the first count overwrites the preset that ``start`` loaded.

Every ``1/sample_rate`` the node reads the counter and publishes an
EncoderReading stamped with the time of the read. A sample is published only
when it is backed by a successful read of fresh data:

- a failed read (ISC3NReadError) is counted and not published;
- a sample that moved farther than ``max_plausible_speed`` allows since the
  previous read is counted as an implausible jump and not published; the next
  sample is judged against it, so a lasting step of the counter costs one
  sample and a single corrupted read costs two;
- with ``backend:=sim``, nothing is published before the first count arrives,
  nor while the newest count is older than ``stale_timeout``.

The controller sees missing samples through its own timeout; ``/diagnostics``
says why they are missing.

Scheduling (read-only parameters). ``scheduler:=realtime`` (default): a thread of its own
(:class:`~eha_common.realtime.DeadlineLoop`) samples at absolute deadlines ``phase``
(default 0) after each multiple of ``1/sample_rate`` of CLOCK_MONOTONIC, the grid the
controller ticks on, ``phase`` later; with ``realtime_priority`` > 0 (80) it runs
SCHED_FIFO where the process may, ``main`` puts the other threads one priority lower and
shortens the interpreter's switch interval to 0.1 ms. ``scheduler:=timer``: an rclpy timer
of the executor samples. ``executor``: ``events`` (rclpy's EventsExecutor, default) or
``single_threaded``. ``gc_freeze`` (default true): ``main`` freezes the start-up objects
out of the garbage collector.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.time import Time

from eha_common.intake import PolledSubscription, intake_node
from eha_common.realtime import DeadlineLoop, LoopSettings
from eha_common.runtime import (
    EXECUTORS,
    INVALID_PARAMETER,
    descriptor,
    diagnostics_array,
    loop_failure,
    run_node,
    tune_for_loop,
)
from eha_common.topics import COUNT_TOPIC, DIAGNOSTICS_TOPIC, LOAD_FRAME_ID, READING_TOPIC
from eha_msgs.msg import EncoderCount, EncoderReading

from .isc3n import (
    CHANNELS,
    COUNTER_MASK,
    DEFAULT_METRES_PER_COUNT,
    MAX_ACTUATOR_SPEED,
    MAX_BASE_ADDRESS,
    MIN_BASE_ADDRESS,
    PLAUSIBLE_SPEED_MARGIN,
    DevPortIO,
    ISC3NDriver,
    ISC3NEmulator,
    ISC3NMode,
    ISC3NReadError,
    ISC3NStartError,
    PortAccessError,
    is_implausible_jump,
)

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rclpy.parameter import Parameter

BACKENDS = ('isc3n', 'sim')
SCHEDULERS = ('realtime', 'timer')

READING_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
"""Sensor-data QoS with depth 10 (docs/architecture.md)."""


@dataclass
class SampleCounters:
    """What happened to the samples of one diagnostics period (or since start).

    Attributes:
        published: Readings published.
        read_failures: Reads that raised ISC3NReadError.
        implausible_jumps: Samples withheld as faster than the actuator moves.
        stale_samples: Samples skipped because the simulator's count was stale.
        last_failure: Message of the latest read failure.
        largest_jump: Largest withheld jump in metres.
        max_interval: Longest time between two published readings in seconds.

    """

    published: int = 0
    read_failures: int = 0
    implausible_jumps: int = 0
    stale_samples: int = 0
    last_failure: str = ''
    largest_jump: float = 0.0
    max_interval: float = 0.0


_descriptor = partial(descriptor, read_only=True)
"""Descriptor of an encoder parameter: all are read-only."""


def _parameter_table() -> list[tuple[str, object, ParameterDescriptor]]:
    """Name, default and descriptor of every parameter (S-function names in brackets)."""
    return [
        ('backend', 'isc3n', _descriptor(
            f'isc3n: the card through port_device; sim: counts from {COUNT_TOPIC}')),
        ('port_device', '/dev/port', _descriptor('I/O port device of backend isc3n')),
        ('base_address', 0x300, _descriptor(
            'I/O base address of the card (BASE_ADDRESS)',
            integer=(MIN_BASE_ADDRESS, MAX_BASE_ADDRESS))),
        ('channel', 0, _descriptor(
            'connector the encoder is attached to (CHANNEL)', integer=(0, CHANNELS - 1))),
        ('mode', int(ISC3NMode.CONTINUOUS_COUNT), _descriptor(
            'mode of operation (MODE): 0 continuous count, 1 reference initialisation',
            integer=(0, len(ISC3NMode) - 1))),
        ('preset_counts', 0, _descriptor(
            'counter value loaded at start [counts] (PRESET); sim: the simulator count wins',
            integer=(-(1 << 31), (1 << 31) - 1))),
        ('metres_per_count', DEFAULT_METRES_PER_COUNT, _descriptor(
            'scale resolution [m/count] (1/CONV_FACTOR)', floating=(1e-10, 1e-3))),
        ('sample_rate', 1000.0, _descriptor(
            'rate of reads and readings [Hz]', floating=(1.0, 10_000.0))),
        ('stale_timeout', 5e-3, _descriptor(
            'age of the newest simulator count beyond which it is stale [s]',
            floating=(1e-4, 10.0))),
        ('max_plausible_speed', PLAUSIBLE_SPEED_MARGIN * MAX_ACTUATOR_SPEED, _descriptor(
            'load speed beyond which a change of position is a fault [m/s]',
            floating=(1e-3, 100.0))),
        ('diagnostics_period', 1.0, _descriptor(
            'period of the status on /diagnostics [s]', floating=(0.01, 60.0))),
        ('scheduler', 'realtime', _descriptor(
            'what samples: realtime (a thread at absolute deadlines, see phase and '
            'realtime_priority) or timer (an rclpy timer of the executor)')),
        ('executor', 'events', _descriptor(
            "executor of the subscriptions and timers: events (rclpy's EventsExecutor) or "
            'single_threaded')),
        ('phase', 0.0, _descriptor(
            'scheduler realtime: sample this long after the multiples of 1/sample_rate of '
            'CLOCK_MONOTONIC [s]', floating=(0.0, 1.0))),
        ('realtime_priority', 80, _descriptor(
            'scheduler realtime: SCHED_FIFO priority of the sampling thread (main gives the '
            'other threads one less); 0: SCHED_OTHER', integer=(0, 99))),
        ('gc_freeze', True, _descriptor(
            'freeze the objects of the start-up out of the garbage collector (gc.freeze)')),
    ]


class EncoderNode(Node):
    """Reads the ISC3N counter at ``sample_rate`` and publishes EncoderReading.

    Attributes:
        driver: The ISC3N driver, started.
        emulator: The register emulator of ``backend:=sim``, None with ``isc3n``.
        period_counters: Counters of the current diagnostics period.
        total_counters: Counters since start.

    """

    def __init__(self, **kwargs: object) -> None:
        """Declare the parameters, open the backend and start the card.

        Args:
            kwargs: Passed to rclpy.node.Node (context, parameter_overrides, ...).

        Raises:
            rclpy.exceptions.ParameterException: A parameter is invalid.
            PortAccessError: ``backend:=isc3n`` and port_device cannot be opened.
            ISC3NStartError: Initialising the card failed.

        """
        super().__init__('encoder', **kwargs)
        self.add_on_set_parameters_callback(self._check_parameters)
        par = {
            name: self.declare_parameter(name, default, descriptor).value
            for name, default, descriptor in _parameter_table()
        }
        self.backend: str = par['backend']
        self.metres_per_count: float = par['metres_per_count']
        self.max_plausible_speed: float = par['max_plausible_speed']
        self._stale_timeout_ns = round(par['stale_timeout'] * 1e9)
        self._sample_rate: float = par['sample_rate']
        self._channel: int = par['channel']
        base_address: int = par['base_address']
        if self.backend == 'isc3n':
            self.emulator: ISC3NEmulator | None = None
            self._port: DevPortIO | None = DevPortIO(par['port_device'])
            self.hardware_id: str = par['port_device']
            io: DevPortIO | ISC3NEmulator = self._port
        else:
            self.emulator = ISC3NEmulator(base_address)
            self._port = None
            self.hardware_id = 'sim'
            io = self.emulator
            if par['preset_counts'] != 0:
                self.get_logger().warning(
                    'preset_counts has no effect with backend sim: the simulator count '
                    'already includes the preset'
                )
        self.driver = ISC3NDriver(
            io,
            base_address,
            self._channel,
            ISC3NMode(par['mode']),
            par['preset_counts'],
            self.metres_per_count,
        )
        try:
            self.driver.start()
        except ISC3NStartError:
            self._close_port()
            raise

        self.period_counters = SampleCounters()
        self.total_counters = SampleCounters()
        self._last_reading: EncoderReading | None = None
        self._last_publish_ns: int | None = None
        self._previous_sample: tuple[int, int] | None = None
        self._count_received_ns: int | None = None
        self._count_stamp_ns = 0
        self._period_start_ns = time.monotonic_ns()
        self._lock = threading.Lock()

        self._reading_pub = self.create_publisher(EncoderReading, READING_TOPIC, READING_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self._intake: Node | None = None
        self._counts: PolledSubscription[EncoderCount] | None = None
        if self.emulator is not None:
            # Taken at each sampling deadline, not by the executor (eha_common.intake).
            self._intake = intake_node(self)
            self._counts = PolledSubscription(self._intake, EncoderCount, COUNT_TOPIC,
                                              qos_profile_sensor_data)
        self.create_timer(par['diagnostics_period'], self.publish_diagnostics)
        self.sample_loop: DeadlineLoop | None = None
        if par['scheduler'] == 'timer':
            self.create_timer(1.0 / self._sample_rate, self.sample)
            scheduling = 'rclpy timer'
        else:
            settings = LoopSettings(1.0 / self._sample_rate, par['phase'],
                                    par['realtime_priority'])
            self.sample_loop = DeadlineLoop(self.sample, settings, 'encoder-sample',
                                            self._on_sample_error)
            self.sample_loop.start()
            scheduling = (f'thread at {settings.phase * 1e3:g} ms in the grid, '
                          f'{self.sample_loop.scheduling}')
        self.get_logger().info(
            f'ISC3N channel {self._channel} at 0x{base_address:04X} via {self.hardware_id}, '
            f'{self._sample_rate:g} Hz ({scheduling}), {self.metres_per_count * 1e9:g} '
            f'nm/count on {self._reading_pub.topic_name}'
        )

    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Check what the descriptors' ranges cannot express."""
        proposed = {parameter.name: parameter.value for parameter in parameters}

        def value(name: str) -> object:
            if name in proposed:
                return proposed[name]
            return self.get_parameter(name).value if self.has_parameter(name) else None

        backend = proposed.get('backend')
        if 'backend' in proposed and backend not in BACKENDS:
            return SetParametersResult(successful=False, reason=(
                f'backend: must be "isc3n" (the card through port_device) or "sim" (counts '
                f'from {COUNT_TOPIC}), got "{backend}"'))
        for name, allowed in (('scheduler', SCHEDULERS), ('executor', EXECUTORS)):
            if name in proposed and proposed[name] not in allowed:
                return SetParametersResult(successful=False, reason=(
                    f'{name}: must be one of {", ".join(allowed)}, got "{proposed[name]}"'))
        phase = value('phase')
        if phase is not None and value('sample_rate') is not None and (
            phase * value('sample_rate') >= 1.0
        ):
            return SetParametersResult(successful=False, reason=(
                f'phase: {phase:g} s is not shorter than one sample period '
                f'(1/sample_rate = {1.0 / value("sample_rate"):g} s)'))
        if 'port_device' in proposed and not proposed['port_device']:
            return SetParametersResult(
                successful=False, reason='port_device: must name the I/O port device')
        stale_timeout, sample_rate = value('stale_timeout'), value('sample_rate')
        if stale_timeout is not None and sample_rate is not None and (
            stale_timeout * sample_rate < 1.0
        ):
            return SetParametersResult(successful=False, reason=(
                f'stale_timeout: {stale_timeout:g} s is shorter than one sample period '
                f'(1/sample_rate = {1.0 / sample_rate:g} s), every sample would be stale'))
        return SetParametersResult(successful=True)

    def receive_count(self, msg: EncoderCount) -> None:
        """Move the emulated counter to the simulator's count (``backend:=sim``)."""
        assert self.emulator is not None
        stamp_ns = Time.from_msg(msg.header.stamp).nanoseconds
        with self._lock:
            self.emulator.set_count(self._channel, msg.count)
            self._count_received_ns = time.monotonic_ns()
            self._count_stamp_ns = stamp_ns

    def sample(self) -> EncoderReading | None:
        """Read the counter and publish the reading; return it, or None if withheld.

        With ``backend:=sim`` the newest simulator count queued since the last sample
        moves the emulated counter first.
        """
        if self._counts is not None and (newest := self._counts.take_newest()) is not None:
            self.receive_count(newest[0])
        with self._lock:
            return self._sample()

    def _on_sample_error(self, exc: BaseException) -> None:
        self.get_logger().fatal(f'sampling thread failed: {type(exc).__name__}: {exc}')

    def _sample(self) -> EncoderReading | None:
        now_ns = time.monotonic_ns()
        if self.emulator is not None:
            if self._count_received_ns is None:
                return None
            if now_ns - self._count_received_ns > self._stale_timeout_ns:
                self._count('stale_samples')
                return None
            sample_time_ns = self._count_stamp_ns
        else:
            sample_time_ns = now_ns
        stamp = self.get_clock().now()
        try:
            position_counts = self.driver.read_position_counts()
        except ISC3NReadError as exc:
            self._count('read_failures')
            self.period_counters.last_failure = self.total_counters.last_failure = str(exc)
            return None
        previous, self._previous_sample = self._previous_sample, (sample_time_ns, position_counts)
        position = position_counts * self.metres_per_count
        if previous is not None and position_counts != previous[1]:
            dt = (sample_time_ns - previous[0]) * 1e-9
            previous_position = previous[1] * self.metres_per_count
            if dt <= 0.0 or is_implausible_jump(
                previous_position, position, dt, self.max_plausible_speed, self.metres_per_count
            ):
                self._count('implausible_jumps')
                jump = abs(position - previous_position)
                for counters in (self.period_counters, self.total_counters):
                    counters.largest_jump = max(counters.largest_jump, jump)
                return None

        reading = EncoderReading()
        reading.header.stamp = stamp.to_msg()
        reading.header.frame_id = LOAD_FRAME_ID
        reading.position = position
        reading.raw_count = position_counts & COUNTER_MASK
        reading.resolution = self.metres_per_count
        self._reading_pub.publish(reading)
        published_ns = time.monotonic_ns()
        if self._last_publish_ns is not None:
            interval = (published_ns - self._last_publish_ns) * 1e-9
            for counters in (self.period_counters, self.total_counters):
                counters.max_interval = max(counters.max_interval, interval)
        self._last_publish_ns = published_ns
        self._last_reading = reading
        self._count('published')
        return reading

    def _count(self, name: str) -> None:
        for counters in (self.period_counters, self.total_counters):
            setattr(counters, name, getattr(counters, name) + 1)

    def diagnostic_status(self) -> DiagnosticStatus:
        """Summarise the current diagnostics period; the worst condition sets the level."""
        period, total = self.period_counters, self.total_counters
        stale_timeout = self._stale_timeout_ns * 1e-9
        problems: list[tuple[bytes, str]] = []
        if self.emulator is not None and self._count_received_ns is None:
            problems.append((DiagnosticStatus.WARN, 'waiting for simulator counts'))
        elif self.emulator is not None:
            age = (time.monotonic_ns() - self._count_received_ns) * 1e-9
            if age > stale_timeout:
                problems.append((DiagnosticStatus.ERROR, (
                    f'simulator counts stale: none for {age * 1e3:.1f} ms '
                    f'(stale_timeout {stale_timeout * 1e3:g} ms), not publishing')))
            elif period.stale_samples:
                problems.append((DiagnosticStatus.WARN, (
                    f'{period.stale_samples} samples skipped on stale simulator counts')))
        if period.read_failures:
            problems.append((DiagnosticStatus.ERROR, (
                f'{period.read_failures} read failures, not published; last: '
                f'{period.last_failure}')))
        if period.implausible_jumps:
            problems.append((DiagnosticStatus.ERROR, (
                f'{period.implausible_jumps} implausible jumps (up to '
                f'{period.largest_jump:.3g} m, faster than {self.max_plausible_speed:.3g} m/s), '
                'not published')))
        if period.max_interval > stale_timeout:
            problems.append((DiagnosticStatus.WARN, (
                f'readings late: up to {period.max_interval * 1e3:.1f} ms apart')))
        elapsed = max((time.monotonic_ns() - self._period_start_ns) * 1e-9, 1e-9)
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: ISC3N channel {self._channel}'
        status.hardware_id = self.hardware_id
        if problems:
            status.level = max(level for level, _ in problems)
            status.message = '; '.join(message for _, message in problems)
        else:
            status.level = DiagnosticStatus.OK
            status.message = f'publishing at {period.published / elapsed:.0f} Hz'
        reading = self._last_reading
        values = {
            'backend': self.backend,
            'sample_rate [Hz]': f'{self._sample_rate:g}',
            'publish_rate [Hz]': f'{period.published / elapsed:.1f}',
            'position [m]': 'none' if reading is None else f'{reading.position:.9f}',
            'raw_count': 'none' if reading is None else str(reading.raw_count),
            'read_failures (period/total)': f'{period.read_failures}/{total.read_failures}',
            'implausible_jumps (period/total)': (
                f'{period.implausible_jumps}/{total.implausible_jumps}'),
            'stale_samples (period/total)': f'{period.stale_samples}/{total.stale_samples}',
            'max_interval [ms]': f'{period.max_interval * 1e3:.3f}',
        }
        status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
        return status

    def publish_diagnostics(self) -> None:
        """Publish the period's status and start a new period."""
        status = self.diagnostic_status()
        self._diagnostics_pub.publish(diagnostics_array(self.get_clock(), status))
        self.period_counters = SampleCounters()
        self._period_start_ns = time.monotonic_ns()

    def _close_port(self) -> None:
        if self._port is not None:
            self._port.close()

    def destroy_node(self) -> None:
        """Stop the sampling thread, close the port device and destroy the node."""
        if self.sample_loop is not None:
            self.sample_loop.stop()
        self._close_port()
        if self._intake is not None:
            self._intake.destroy_node()
        super().destroy_node()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the encoder node; return 0, 1 on a device or unexpected error, 2 on a bad parameter."""
    return run_node(
        'encoder', argv, EncoderNode,
        executor=lambda node: node.get_parameter('executor').value,
        prepare=lambda node, logger: tune_for_loop(
            node.sample_loop, node.get_parameter('gc_freeze').value, logger),
        failure=lambda node: loop_failure(node.sample_loop, 'sampling thread'),
        start_errors=(*INVALID_PARAMETER,
                      ((PortAccessError, ISC3NStartError), 1, 'cannot use the ISC3N card')))


__all__ = ['EncoderNode', 'SampleCounters', 'main']
