"""Encoder node: publishes the load position read from the Gurley ISC3N card.

The node wires an :class:`~eha_encoder.isc3n.ISC3NDriver` (``backend:=isc3n``: the card
through ``/dev/port``; ``backend:=sim``: an ISC3NEmulator following the simulator's counts)
and an :class:`~eha_encoder.sampler.EncoderSampler` to ROS: every ``1/sample_rate`` it
publishes what the sampler accepts and reports on ``/diagnostics`` what it withheld.
Scheduling, signals and parameters: docs/nodes.md.
"""

from __future__ import annotations

import threading
import time
from functools import partial
from typing import TYPE_CHECKING

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.time import Time

from eha_common.actuator import MAX_PLAUSIBLE_SPEED
from eha_common.intake import PolledSubscription, intake_node
from eha_common.realtime import DeadlineLoop, LoopSettings
from eha_common.runtime import (
    EXECUTORS,
    INVALID_PARAMETER,
    declare_parameter,
    descriptor,
    diagnostics_array,
    loop_failure,
    run_node,
    tune_for_loop,
)
from eha_common.topics import (
    COUNT_QOS,
    COUNT_TOPIC,
    DIAGNOSTICS_TOPIC,
    LOAD_FRAME_ID,
    READING_TOPIC,
    RELIABLE_QOS,
    SENSOR_DATA_QOS,
)
from eha_msgs.msg import EncoderCount, EncoderReading

from .isc3n import (
    CHANNELS,
    DEFAULT_METRES_PER_COUNT,
    MAX_BASE_ADDRESS,
    MIN_BASE_ADDRESS,
    DevPortIO,
    ISC3NDriver,
    ISC3NEmulator,
    ISC3NMode,
    ISC3NStartError,
    PortAccessError,
)
from .sampler import EncoderSampler

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rclpy.parameter import Parameter

BACKENDS = ('isc3n', 'sim')
SCHEDULERS = ('realtime', 'timer')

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
        ('max_plausible_speed', MAX_PLAUSIBLE_SPEED, _descriptor(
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
        sampler: The sampling policy: what is published, what withheld and why.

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
            name: declare_parameter(self, name, default, descriptor).value
            for name, default, descriptor in _parameter_table()
        }
        self.backend: str = par['backend']
        self.metres_per_count: float = par['metres_per_count']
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

        self.sampler = EncoderSampler(self.driver, par['max_plausible_speed'],
                                      par['stale_timeout'], simulated=self.emulator is not None)
        self.sampler.start_period(time.monotonic_ns())
        self._last_reading: EncoderReading | None = None
        self._lock = threading.Lock()

        self._reading_pub = self.create_publisher(EncoderReading, READING_TOPIC, SENSOR_DATA_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                                      RELIABLE_QOS)
        self._intake: Node | None = None
        self._counts: PolledSubscription[EncoderCount] | None = None
        if self.emulator is not None:
            # Taken at each sampling deadline, not by the executor (eha_common.intake).
            self._intake = intake_node(self)
            self._counts = PolledSubscription(self._intake, EncoderCount, COUNT_TOPIC,
                                              COUNT_QOS)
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
            self.sampler.count_arrived(stamp_ns, time.monotonic_ns())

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
        now_ns = time.monotonic_ns()  # before the clock call, which may yield the GIL
        stamp = self.get_clock().now()
        sample = self.sampler.sample(now_ns)
        if sample is None:
            return None
        reading = EncoderReading()
        # A simulator count is stamped when the plant sampled it: a count taken late (the
        # encoder held up) keeps that stamp, so its position never looks like a jump.
        reading.header.stamp = (stamp if sample.count_stamp_ns is None
                                else Time(nanoseconds=sample.count_stamp_ns)).to_msg()
        reading.header.frame_id = LOAD_FRAME_ID
        reading.position = sample.position
        reading.raw_count = sample.raw_count
        reading.resolution = self.metres_per_count
        self._reading_pub.publish(reading)
        self._last_reading = reading
        return reading

    def diagnostic_status(self) -> DiagnosticStatus:
        """Summarise the current diagnostics period; the worst problem sets the level."""
        sampler = self.sampler
        period, total = sampler.period_counters, sampler.total_counters
        now_ns = time.monotonic_ns()
        problems = sampler.problems(now_ns)
        rate = sampler.publish_rate(now_ns)
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: ISC3N channel {self._channel}'
        status.hardware_id = self.hardware_id
        if problems:
            status.level = bytes((max(level for level, _ in problems),))
            status.message = '; '.join(message for _, message in problems)
        else:
            status.level = DiagnosticStatus.OK
            status.message = f'publishing at {rate:.0f} Hz'
        reading = self._last_reading
        values = {
            'backend': self.backend,
            'sample_rate [Hz]': f'{self._sample_rate:g}',
            'publish_rate [Hz]': f'{rate:.1f}',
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
        self.sampler.start_period(time.monotonic_ns())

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


__all__ = ['EncoderNode', 'main']
