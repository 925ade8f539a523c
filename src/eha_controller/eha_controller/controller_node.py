"""Controller node: the EHA position controller at 1 kHz (thesis chapters 4 to 6).

Wiring only: the parameters of :mod:`~eha_controller.settings`, a
:class:`~eha_controller.supervisor.Supervisor` around the tick loop, the polled encoder
readings, the reference topic, ``~/reset_fault``, the tick thread or timer, and the motor
command (volts), state and ``/diagnostics``. docs/controller.md describes the behaviour.
"""

from __future__ import annotations

import math
import threading
from typing import TYPE_CHECKING, Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from eha_common.intake import PolledSubscription, intake_node
from eha_common.realtime import DeadlineLoop
from eha_common.runtime import (
    EXECUTORS,
    accept_integer_literals,
    declare_parameter,
    descriptor,
    diagnostics_array,
    loop_failure,
    run_node,
    tune_for_loop,
)
from eha_common.topics import (
    COMMAND_TOPIC,
    DIAGNOSTICS_TOPIC,
    LOAD_FRAME_ID,
    NEWEST_READING_QOS,
    PRESSURE_TOPIC,
    READING_TOPIC,
    REFERENCE_TOPIC,
    RELIABLE_QOS,
    STATE_TOPIC,
)
from eha_msgs.msg import ControllerState, EncoderReading, MotorCommand, PressureReading, Reference

from .settings import (
    DEFAULT_CONTROLLER,
    Schedule,
    law_defaults_to_follow,
    parameter_specs,
    same_value,
)
from .supervisor import Supervisor

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rcl_interfaces.msg import ParameterDescriptor

    from .settings import ParameterSpec

DIAGNOSTICS_PERIOD = 1.0
"""Seconds between two ``/diagnostics`` reports (docs/architecture.md: 1 Hz)."""
LATE_FACTOR = 1.5
"""A tick is late when it follows the previous one by more than this many periods."""
STOP_ACK_TIMEOUT = 2.0
"""Longest wait [s] for the subscribers to acknowledge the zero commands at exit."""


class InvalidParametersError(ParameterException):
    """The start-up parameters fail the checks the set-parameters callback makes."""

    def __init__(self, reason: str) -> None:
        Exception.__init__(self, reason)
        self.reason = reason


def parameter_descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """Return the ROS descriptor of a parameter spec (its range by the default's type)."""
    integer = isinstance(spec.default, int) and not isinstance(spec.default, bool)
    return descriptor(spec.description, None if integer else spec.range,
                      spec.range if integer else None, read_only=spec.read_only)


def _text(value: Any) -> str:
    return f'{value:g}' if isinstance(value, float) else str(value)


class ControllerNode(Node):
    """Position controller node around a :class:`Supervisor` (see docs/controller.md).

    Attributes:
        ticks: Ticks run so far.
        late_ticks: Ticks that followed the previous one by more than LATE_FACTOR periods.
        scheduler: ``realtime`` or ``timer``.
        tick_loop: The tick thread (scheduler ``realtime``), else None.

    """

    def __init__(self, controller: str = DEFAULT_CONTROLLER, **kwargs: Any) -> None:
        """Declare and check the parameters, then create the topics, service and timers.

        Args:
            controller: Default of parameter ``controller``.
            kwargs: Passed to rclpy.node.Node (context, parameter_overrides, ...).

        Raises:
            rclpy.exceptions.ParameterException: A parameter is invalid (a type or range
                error from rclpy, or InvalidParametersError with the core's reason).

        """
        super().__init__('controller', **kwargs)
        self._lock = threading.Lock()
        self._clock = self.get_clock()
        self._origin_ns = self._clock.now().nanoseconds
        self._stopped = False
        self._position_stamp = ControllerState().position_stamp
        self.ticks = 0
        self.late_ticks = 0
        self._reported_refusals = 0
        self._last_tick_ns: int | None = None
        self._periods: list[int] = []
        self._reading_ages: list[int] = []
        self._logged_fault = ''
        self._gap_since: float | None = None

        self._names = tuple(
            declare_parameter(self, spec.name, spec.default, parameter_descriptor(spec)).name
            for spec in parameter_specs(controller))
        values = self._values()
        try:
            self._supervisor = Supervisor(values, self._log_refusal)
            schedule = Schedule.from_parameters(values)
        except ValueError as exc:
            raise InvalidParametersError(str(exc)) from None
        if values['executor'] not in EXECUTORS:
            raise InvalidParametersError(
                f'executor: must be one of {list(EXECUTORS)}, got {values["executor"]!r}')
        self.scheduler = schedule.scheduler
        self._late_ns = LATE_FACTOR * 1e9 / schedule.rate
        self._sample_wait = schedule.sample_wait

        self._command_msg = MotorCommand()
        self._state_msg = ControllerState()
        self._state_msg.header.frame_id = LOAD_FRAME_ID
        # A deeper history than 10 ms of ticks made a lagging recorder lose more, not less
        # (retransmissions on a saturated host; docs/performance.md): depth 10 it stays.
        self._command_pub = self.create_publisher(MotorCommand, COMMAND_TOPIC, RELIABLE_QOS)
        self._state_pub = self.create_publisher(ControllerState, STATE_TOPIC, RELIABLE_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        # The readings are taken by the tick itself (eha_common.intake), not by the executor.
        self._intake = intake_node(self)
        self._readings: PolledSubscription[EncoderReading] = PolledSubscription(
            self._intake, EncoderReading, READING_TOPIC, NEWEST_READING_QOS)
        self.create_subscription(Reference, REFERENCE_TOPIC, self._on_reference, RELIABLE_QOS)
        self.create_subscription(PressureReading, PRESSURE_TOPIC, self._on_pressure,
                                 NEWEST_READING_QOS)
        self.create_service(Trigger, '~/reset_fault', self._on_reset_fault)
        accept_integer_literals(self, self._follow_law_defaults)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.create_timer(DIAGNOSTICS_PERIOD, self.publish_diagnostics)
        self._timer = None
        self.tick_loop: DeadlineLoop | None = None
        if self.scheduler == 'timer':
            self._timer = self.create_timer(1.0 / schedule.rate, self.tick)
            scheduling = 'rclpy timer'
        else:
            loop = schedule.loop
            self.tick_loop = DeadlineLoop(self._tick_on_reading, loop, 'controller-tick',
                                          self._on_tick_error)
            self.tick_loop.start()
            scheduling = (f'tick thread at {loop.phase * 1e3:g} ms in the '
                          f'{loop.period * 1e3:g} ms grid, waiting up to '
                          f'{self._sample_wait * 1e3:g} ms for the reading, '
                          f'{self.tick_loop.scheduling}')
        self.get_logger().info(
            f'{self._supervisor.law_name} controller at {schedule.rate:g} Hz ({scheduling}), '
            f'reference {self._supervisor.reference.mode}; waiting for the first reading on '
            f'{READING_TOPIC}')

    @property
    def reference_refusals(self) -> int:
        """References refused: topic messages and references that could not start."""
        return self._supervisor.reference_refusals

    # --- parameters ----------------------------------------------------------------------

    def _values(self) -> dict[str, Any]:
        return {name: self.get_parameter(name).value for name in self._names}

    def _follow_law_defaults(self, parameters: list[Parameter]) -> list[Parameter]:
        """On a ``controller`` change, move parameters still at the old law's default."""
        given = {p.name for p in parameters}
        values = self._values()
        for parameter in list(parameters):
            if parameter.name == 'controller':
                follow = law_defaults_to_follow(values['controller'], parameter.value, values,
                                                given)
                parameters += [Parameter(name, value=value) for name, value in follow.items()]
        return parameters

    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Check a change with the core classes; stage it for the next tick."""
        values = self._values()
        changes = [(p.name, values[p.name], p.value) for p in parameters
                   if p.name in values and not same_value(values[p.name], p.value)]
        if not changes:
            return SetParametersResult(successful=True)
        values.update({name: new for name, _, new in changes})
        with self._lock:
            try:
                self._supervisor.stage(values, {name for name, _, _ in changes})
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        for name, old, new in changes:
            self.get_logger().info(f'{name}: {_text(old)} -> {_text(new)}')
        return SetParametersResult(successful=True)

    # --- inputs --------------------------------------------------------------------------

    def _now(self) -> float:
        return (self._clock.now().nanoseconds - self._origin_ns) * 1e-9

    def _log_refusal(self, reason: str) -> None:
        self.get_logger().error(f'reference refused: {reason}')

    def _take_readings(self) -> None:
        """Take the readings that arrived since the last tick, the newest last."""
        for msg, info in self._readings.take_all():
            self._on_reading(msg, info.received_ns)

    def _on_reading(self, msg: EncoderReading, received_ns: int) -> None:
        stamp = msg.header.stamp
        with self._lock:
            self._position_stamp = stamp
            self._reading_ages.append(received_ns - stamp.sec * 1_000_000_000 - stamp.nanosec)
            started = self._supervisor.on_reading(
                (received_ns - self._origin_ns) * 1e-9, msg.position,
                (stamp.sec * 1_000_000_000 + stamp.nanosec - self._origin_ns) * 1e-9)
        if started:
            self.get_logger().info(f'first encoder reading {msg.position:.9f} m: running')

    def _on_pressure(self, msg: PressureReading) -> None:
        with self._lock:
            self._supervisor.loop.on_pressure(self._now(), msg.pressure_difference)

    def _on_reference(self, msg: Reference) -> None:
        with self._lock:
            taken = self._supervisor.on_reference_value(msg.position, REFERENCE_TOPIC)
            mode = self._supervisor.reference.mode
        if not taken:
            self.get_logger().warning(
                f'{REFERENCE_TOPIC} ignored: parameter reference is {mode!r}, not topic',
                throttle_duration_sec=10.0)

    def reset_fault(self) -> tuple[bool, str]:
        """Clear a latched fault if the encoder and reference allow; return (success, text)."""
        with self._lock:
            latched = self._supervisor.loop.state.fault
            success, text = self._supervisor.reset_fault(self._now())
        if success and latched:
            self._logged_fault = ''
            self.get_logger().info(text)
        return success, text

    def _on_reset_fault(self, request: Trigger.Request,
                        response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.reset_fault()
        return response

    # --- the tick ------------------------------------------------------------------------

    def _tick_on_reading(self) -> None:
        """At a tick deadline: wait up to ``sample_wait`` for a new reading, then tick."""
        self._readings.wait(self._sample_wait)
        self.tick()

    def tick(self) -> None:
        """Run one control period: newest position, reference, law; publish command and state.

        Independent of its scheduling; after :meth:`safe_stop` it publishes nothing.
        """
        self._take_readings()
        now = self._clock.now()
        ns = now.nanoseconds
        with self._lock:
            if self._stopped:
                return
            last, self._last_tick_ns = self._last_tick_ns, ns
            self.ticks += 1
            if last is not None:
                self._periods.append(ns - last)
                if ns - last > self._late_ns:
                    self.late_ticks += 1
            supervisor = self._supervisor
            command, state = self._command_msg, self._state_msg
            s = supervisor.tick((ns - self._origin_ns) * 1e-9)
            state.controller = supervisor.law_name
            if s is not None:
                command.demand_volts = s.volts
                command.clamped = s.clamped
                command.threshold_raised = s.threshold_raised
                command.safety_stop = s.safety_stop
                state.reference = s.reference
                state.position = s.position
                state.error = s.error
                state.gain = s.gain
                state.integral = s.integral
                state.output = s.volts
                state.fault = s.fault
                state.fault_reason = s.fault_reason
            else:
                command.demand_volts = 0.0
                command.clamped = command.threshold_raised = False
                command.safety_stop = supervisor.loop.state.fault
                state.reference = state.error = math.nan
                state.position = supervisor.position
                state.gain = state.integral = state.output = 0.0
                loop_state = supervisor.loop.state
                state.fault = loop_state.fault
                state.fault_reason = loop_state.fault_reason
            stamp = now.to_msg()
            command.header.stamp = stamp
            state.header.stamp = stamp
            state.position_stamp = self._position_stamp
            self._command_pub.publish(command)
            self._state_pub.publish(state)
            fault, reason = state.fault, state.fault_reason
            gap = s is not None and s.gap
            reading_time = supervisor.loop.reading_time
        self._log_changes(fault, reason, gap, reading_time)

    def _log_changes(self, fault: bool, reason: str, gap: bool, reading_time: float) -> None:
        """Log a latched fault once at ERROR, a gap in the readings at WARN, and the ends."""
        logger = self.get_logger()
        if fault and reason != self._logged_fault:
            self._logged_fault = reason
            self._gap_since = None
            logger.error(f'fault latched: {reason}; 0 V until ~/reset_fault')
        elif not fault:
            self._logged_fault = ''
        if gap and self._gap_since is None:
            self._gap_since = reading_time
            loop = self._supervisor.loop
            logger.warning(
                f'no encoder reading for over {loop.encoder_timeout * 1e3:g} ms: 0 V until a '
                f'fresh one (a fault latches after {loop.encoder_gap_latch * 1e3:g} ms)')
        elif not gap and not fault and self._gap_since is not None:
            logger.info(f'encoder readings back after a gap of '
                        f'{(reading_time - self._gap_since) * 1e3:.1f} ms: control resumed')
            self._gap_since = None

    # --- reports and exit ----------------------------------------------------------------

    def diagnostic_status(self) -> DiagnosticStatus:
        """Summarise the controller; the tick periods cover the time since the last call."""
        with self._lock:
            periods, self._periods = self._periods, []
            ages, self._reading_ages = self._reading_ages, []
            supervisor = self._supervisor
            state = supervisor.loop.state
            fault, reason = state.fault, state.fault_reason
            refusals = supervisor.reference_refusals - self._reported_refusals
            self._reported_refusals = supervisor.reference_refusals
            values = {
                'controller': supervisor.law_name,
                'reference': supervisor.reference.mode,
                'fault': str(fault).lower(),
                'fault_reason': reason,
                'ticks': str(self.ticks),
                'late_ticks': str(self.late_ticks),
                'reference_refusals': str(supervisor.reference_refusals),
                'encoder_timeout [ms]': f'{supervisor.loop.encoder_timeout * 1e3:g}',
                'scheduler': self.scheduler,
            }
            if self.tick_loop is not None:
                values['tick_thread'] = self.tick_loop.scheduling
                values['overruns'] = str(self.tick_loop.overruns)
            started, last_refusal = supervisor.started, supervisor.last_refusal
        if periods:
            p50, p99, high = np.percentile(np.array(periods) * 1e-6, [50, 99, 100])
            values.update({'tick_period_p50 [ms]': f'{p50:.3f}',
                           'tick_period_p99 [ms]': f'{p99:.3f}',
                           'tick_period_max [ms]': f'{high:.3f}'})
        if ages:
            p50, p99, high = np.percentile(np.array(ages) * 1e-6, [50, 99, 100])
            values['reading_age_at_arrival p50/p99/max [ms]'] = f'{p50:.3f}/{p99:.3f}/{high:.3f}'
        status = DiagnosticStatus(name=f'{self.get_name()}: position controller',
                                  hardware_id='')
        if fault:
            status.level, status.message = DiagnosticStatus.ERROR, f'fault: {reason}'
        elif not started:
            status.level = DiagnosticStatus.WARN
            status.message = f'waiting for the first encoder reading on {READING_TOPIC}'
        elif refusals:
            status.level = DiagnosticStatus.WARN
            status.message = f'{refusals} references refused, the last: {last_refusal}'
        else:
            status.level, status.message = DiagnosticStatus.OK, 'running'
        status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
        return status

    def publish_diagnostics(self) -> None:
        """Publish :meth:`diagnostic_status` on ``/diagnostics``."""
        self._diagnostics_pub.publish(diagnostics_array(self._clock, self.diagnostic_status()))

    def _on_tick_error(self, exc: BaseException) -> None:
        self.get_logger().fatal(f'tick thread failed: {type(exc).__name__}: {exc}')

    def _stop_ticks(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
        if self.tick_loop is not None:
            self.tick_loop.stop()

    def safe_stop(self) -> None:
        """Stop the ticks and publish zero MotorCommands (0 V), waiting for the acks.

        As many as the publisher's history holds (``RELIABLE_QOS.depth``): docs/controller.md
        says why.
        """
        self._stop_ticks()
        with self._lock:
            self._stopped = True
        for _ in range(RELIABLE_QOS.depth):
            command = MotorCommand(safety_stop=True)
            command.header.stamp = self._clock.now().to_msg()
            self._command_pub.publish(command)
        if not self._command_pub.wait_for_all_acked(Duration(seconds=STOP_ACK_TIMEOUT)):
            self.get_logger().warning(
                f'the zero motor command was not acknowledged within {STOP_ACK_TIMEOUT:g} s '
                "by every subscriber; the amplifier node's watchdog (watchdog_time) sends "
                '0 rpm once the last demand is that old')

    def destroy_node(self) -> None:
        """Stop the ticks (the tick thread first: it publishes) and destroy the node."""
        self._stop_ticks()
        self._intake.destroy_node()
        super().destroy_node()


def main(argv: Sequence[str] | None = None, controller: str = DEFAULT_CONTROLLER) -> int:
    """Run the controller node; return 0, 1 on an unexpected error, 2 on a bad parameter."""
    return run_node(
        'controller', argv, lambda: ControllerNode(controller),
        executor=lambda node: node.get_parameter('executor').value,
        prepare=lambda node, logger: tune_for_loop(
            node.tick_loop, node.get_parameter('gc_freeze').value, logger),
        failure=lambda node: loop_failure(node.tick_loop, 'tick thread'),
        finish=ControllerNode.safe_stop)


def main_proportional(argv: Sequence[str] | None = None) -> int:
    """Run the node with ``controller`` defaulting to ``proportional``."""
    return main(argv, 'proportional')


def main_switched_gain(argv: Sequence[str] | None = None) -> int:
    """Run the node with ``controller`` defaulting to ``switched_gain``."""
    return main(argv, 'switched_gain')


def main_fuzzy(argv: Sequence[str] | None = None) -> int:
    """Run the node with ``controller`` defaulting to ``fuzzy``."""
    return main(argv, 'fuzzy')


def main_nonlinear_pi(argv: Sequence[str] | None = None) -> int:
    """Run the node with ``controller`` defaulting to ``nonlinear_pi``."""
    return main(argv, 'nonlinear_pi')


def main_load_compensated(argv: Sequence[str] | None = None) -> int:
    """Run the node with ``controller`` defaulting to ``load_compensated``."""
    return main(argv, 'load_compensated')


if __name__ == '__main__':
    raise SystemExit(main())


__all__ = [
    'ControllerNode', 'InvalidParametersError', 'main', 'main_fuzzy', 'main_load_compensated',
    'main_nonlinear_pi', 'main_proportional', 'main_switched_gain',
]
