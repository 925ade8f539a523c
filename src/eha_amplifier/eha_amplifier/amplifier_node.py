"""Amplifier node: the SMT-BD1 serial speed link as a ROS 2 lifecycle node.

The ROS side of the thesis's ``serial_cstm`` (section 3.1, appendix A) around
:class:`~eha_amplifier.link.SerialLink`: each MotorCommand's volts become the speed word of
a ``CV`` frame (parameter ``negative_encoding``); the link is reported on the status topic
and ``/diagnostics``. docs/amplifier.md describes lifecycle, faults, watchdog and status.
"""

from __future__ import annotations

import math
import queue
import time
from typing import TYPE_CHECKING

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.lifecycle import LifecycleNode, State, TransitionCallbackReturn
from rclpy.task import Future
from std_msgs.msg import String

from eha_common.runtime import (
    accept_integer_literals,
    declare_parameter,
    descriptor,
    diagnostics_array,
    future_failure,
    run_node,
)
from eha_common.topics import (
    COMMAND_TOPIC,
    DIAGNOSTICS_TOPIC,
    LATCHED_QOS,
    RELIABLE_QOS,
    SERIAL_PORT_TOPIC,
    STATUS_TOPIC,
)
from eha_msgs.msg import AmplifierStatus, MotorCommand

from .link import (
    LinkConfig,
    LinkFault,
    LinkFaultError,
    LinkStats,
    PortError,
    SchedulerConfig,
    SerialLink,
)
from .protocol import (
    ANALOG_SPEED_CONTROL,
    SERIAL_SPEED_CONTROL,
    NegativeEncoding,
    SpeedWordEncoder,
    parse_negative_encoding,
)

SPEED_INPUTS = ('serial', 'analog')
"""Speed demand inputs of the SMT-BD1 (section 3.1): RS232 CV frames or the +-10 V line."""

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rclpy.parameter import Parameter
    from rclpy.subscription import Subscription

DIAGNOSTICS_PERIOD = 1.0
"""Seconds between two ``/diagnostics`` reports (docs/architecture.md: 1 Hz)."""
FAULT_CHECK_PERIOD = 0.01
"""Seconds between two checks of the executor thread for faults the link threads reported."""

_FAULT_TEXT = {
    LinkFault.NO_PROMPT: 'no prompt from the SMT-BD1 within {timeout:g} s after {retries} resends',
    LinkFault.DISCONNECT: 'the serial port failed (disconnected or I/O error)',
    LinkFault.GARBAGE: 'bytes that are neither prompt nor reply text arrived',
}


class AmplifierNode(LifecycleNode):
    """Lifecycle node wiring a :class:`SerialLink` to ``/eha/motor_command``.

    Attributes:
        startup_failure: Done, with the reason, when the autostart ``configure``
            failed (the port cannot be opened or no port is named); ``main`` then
            exits 1.

    """

    def __init__(self, **kwargs: object) -> None:
        """Declare the parameters, the status topics and, with autostart, start up.

        Args:
            kwargs: Passed to rclpy.node.Node (context, parameter_overrides, ...).

        Raises:
            rclpy.exceptions.ParameterException: A parameter is invalid.

        """
        super().__init__('amplifier', **kwargs)
        accept_integer_literals(self)
        self.add_on_set_parameters_callback(self._check_parameters)
        declare_parameter(self, 'port', '', descriptor(
            f'serial device of the SMT-BD1; empty: the pty path from {SERIAL_PORT_TOPIC}'))
        declare_parameter(self, 'watchdog_time', 0.020, descriptor(
            'age of the newest demand after which 0 rpm (CV0000) is sent [s]',
            floating=(0.002, 10.0)))
        declare_parameter(self, 'prompt_timeout', 0.1, descriptor(
            'wait for the ":" prompt after a frame before resending it [s]',
            floating=(0.02, 10.0)))
        declare_parameter(self, 'max_retries', 2, descriptor(
            'resends of a frame without prompt before the link faults', integer=(0, 10)))
        declare_parameter(self, 'negative_encoding', NegativeEncoding.ONES_COMPLEMENT.value,
            descriptor('encoding of the speed words of negative demands: ones_complement '
                       "(serial_cstm's ~int_val) or twos_complement"))
        declare_parameter(self, 'disconnect_at_cleanup', True, descriptor(
            'send disconnect.txt after stop.txt at cleanup, shutdown and exit'))
        self.speed_input: str = declare_parameter(self, 'speed_input', 'serial', descriptor(
            'speed demand input: serial (initiate + manual, CV frames from the motor command '
            'topic) or analog (initiate + automatic; the +-10 V line carries the demand, '
            'this node only sets the amplifier up and stops it)', read_only=True)).value
        if self.speed_input not in SPEED_INPUTS:
            msg = f'speed_input: {self.speed_input!r} is not one of {", ".join(SPEED_INPUTS)}'
            raise ParameterException(msg, ('speed_input',))
        status_rate = declare_parameter(self, 'status_rate', 10.0, descriptor(
            f'rate of {STATUS_TOPIC} [Hz]', floating=(0.1, 100.0), read_only=True)).value
        self.autostart: bool = declare_parameter(self, 'autostart', True, descriptor(
            'configure and activate at start-up', read_only=True)).value

        self.startup_failure = Future()
        self._link: SerialLink | None = None
        self._link_config: LinkConfig | None = None
        self._stats: LinkStats | None = None
        self._faults: queue.SimpleQueue[tuple[SerialLink, LinkFault]] = queue.SimpleQueue()
        self._active = False
        self._command_sub: Subscription | None = None
        self._sim_port = ''
        self._encoder = SpeedWordEncoder()
        self._demand_word = 0
        self._demand_time = -math.inf
        self._fault_text = ''
        self._last_error = ''
        self._fault_count = 0
        self._watchdog_trips = 0
        self._watchdog_tripped = False
        self._rejected_before = 0
        self._rate_mark = (time.monotonic(), 0)
        self._diagnostics_mark = (0, 0)

        self._status_pub = self.create_publisher(AmplifierStatus, STATUS_TOPIC, RELIABLE_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.create_subscription(
            String, SERIAL_PORT_TOPIC, self._on_serial_port, LATCHED_QOS)
        # A timer, not a guard condition: rclpy's EventsExecutor has no guard conditions.
        self.create_timer(FAULT_CHECK_PERIOD, self._handle_link_faults)
        self.create_timer(1.0 / status_rate, self.publish_status)
        self.create_timer(DIAGNOSTICS_PERIOD, self.publish_diagnostics)
        self._autostart_pending = self.autostart
        self._autostart_timer = self.create_timer(0.0, self._autostart) if self.autostart else None

    # --- parameters and inputs ----------------------------------------------------------

    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Check what the descriptors' ranges cannot express."""
        for parameter in parameters:
            if parameter.name == 'negative_encoding':
                try:
                    parse_negative_encoding(parameter.value)
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    @property
    def port(self) -> str:
        """The serial device the next ``configure`` opens ('' while none is known)."""
        return self.get_parameter('port').value or self._sim_port

    def _on_serial_port(self, msg: String) -> None:
        if msg.data != self._sim_port:
            self._sim_port = msg.data
            if not self.get_parameter('port').value:
                self.get_logger().info(f'simulated SMT-BD1 on {msg.data} ({SERIAL_PORT_TOPIC})')
        if self._autostart_pending:
            self._autostart()

    def _autostart(self) -> None:
        if self._autostart_timer is not None:
            self.destroy_timer(self._autostart_timer)
            self._autostart_timer = None
        if self.lifecycle_state != 'unconfigured':
            self._autostart_pending = False
            return
        if not self.port:
            self.get_logger().info(f'waiting for the pty path on {SERIAL_PORT_TOPIC}')
            return
        self._autostart_pending = False
        result = self.trigger_configure()
        if result == TransitionCallbackReturn.SUCCESS:
            self.trigger_activate()
        elif result == TransitionCallbackReturn.FAILURE:
            self.startup_failure.set_result(self._last_error)

    def _on_motor_command(self, msg: MotorCommand) -> None:
        link = self._link
        if not self._active or link is None or self.speed_input != 'serial':
            return
        safety_stop = msg.safety_stop
        try:
            word = self._encoder.word(msg.demand_volts)
        except ValueError:
            word, safety_stop = 0, True
            self.get_logger().error(
                f'{COMMAND_TOPIC}: demand_volts is not a number; sending 0 rpm',
                throttle_duration_sec=1.0)
        try:
            link.set_demand(word, safety_stop)
        except LinkFaultError:
            return  # _handle_link_faults reports it
        self._demand_word = word
        self._demand_time = time.monotonic()
        if self._watchdog_tripped and link.watchdog_trips == self._watchdog_trips:
            self._watchdog_tripped = False
            self.get_logger().warning(f'{COMMAND_TOPIC} back: following the demands again')
            self.publish_status()

    # --- lifecycle -----------------------------------------------------------------------

    @property
    def lifecycle_state(self) -> str:
        """Label of the lifecycle state: ``unconfigured``, ``inactive``, ``active``, ..."""
        # rclpy has no public accessor; its own trigger_shutdown reads the same.
        return self._state_machine.current_state[1]

    def on_configure(self, state: State) -> TransitionCallbackReturn:
        """Open the port and send ``initiate.txt`` and ``manual.txt`` (``automatic.txt``)."""
        port = self.port
        if not port:
            return self._configure_failed(
                f'no serial port: set parameter port or publish the pty path on '
                f'{SERIAL_PORT_TOPIC}')
        try:
            encoder = SpeedWordEncoder(self.get_parameter('negative_encoding').value)
            config = LinkConfig(
                port,
                scheduler=SchedulerConfig(
                    prompt_timeout=self.get_parameter('prompt_timeout').value,
                    max_retries=self.get_parameter('max_retries').value,
                    watchdog_time=self.get_parameter('watchdog_time').value
                    if self.speed_input == 'serial' else None,
                ),
                init_sequence=SERIAL_SPEED_CONTROL if self.speed_input == 'serial'
                else ANALOG_SPEED_CONTROL,
                disconnect_at_close=self.get_parameter('disconnect_at_cleanup').value,
            )
            link = SerialLink(config, on_fault=lambda fault: self._link_faulted(link, fault))
        except (ValueError, FileNotFoundError) as exc:
            return self._configure_failed(f'invalid link settings: {exc}')
        self._link, self._link_config, self._stats = link, config, None
        self._rate_mark = (time.monotonic(), 0)
        self._diagnostics_mark = (0, 0)
        try:
            link.open()
        except PortError as exc:
            self._link = None
            return self._configure_failed(str(exc))
        except LinkFaultError as exc:
            # open() closed the port after sending what it could of CV0000 and stop.txt.
            self._record_fault(exc.fault)
            self._link = None
            return TransitionCallbackReturn.ERROR
        self._encoder = encoder
        self._watchdog_trips, self._watchdog_tripped = 0, False
        self._demand_word, self._demand_time = 0, -math.inf
        self._fault_text = self._last_error = ''
        self._command_sub = self.create_subscription(
            MotorCommand, COMMAND_TOPIC, self._on_motor_command, RELIABLE_QOS)
        self.get_logger().info(
            f'SMT-BD1 on {port} ready for serial speed commands (initiate.txt, manual.txt)')
        return TransitionCallbackReturn.SUCCESS

    def _configure_failed(self, reason: str) -> TransitionCallbackReturn:
        self._last_error = reason
        self.get_logger().error(f'configure failed: {reason}')
        return TransitionCallbackReturn.FAILURE

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        """Follow ``/eha/motor_command``."""
        if self._link is None or self._link.fault is not None:
            return TransitionCallbackReturn.ERROR
        self._active = True
        self.get_logger().info(f'following {COMMAND_TOPIC}')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        """Stop following the commands and send 0 rpm."""
        self._active = False
        try:
            self._link.set_demand(0)
        except LinkFaultError:
            return TransitionCallbackReturn.ERROR
        self._demand_word, self._demand_time = 0, time.monotonic()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        """Send ``CV0000``, ``stop.txt`` (and ``disconnect.txt``) and close the port."""
        if self._link is None or self._link.fault is not None:
            return TransitionCallbackReturn.ERROR
        self._safe_stop()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        """Safe-stop as in cleanup."""
        self._safe_stop()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: State) -> TransitionCallbackReturn:
        """Safe-stop as in cleanup and go to ``unconfigured``."""
        self._safe_stop()
        if not self._fault_text:
            self._record_error(f'error during the transition from {state.label}')
        return TransitionCallbackReturn.SUCCESS

    def _safe_stop(self) -> None:
        """Stop following the commands; close the link (CV0000, stop.txt, disconnect.txt)."""
        self._active = False
        if self._command_sub is not None:
            self.destroy_subscription(self._command_sub)
            self._command_sub = None
        link, self._link = self._link, None
        if link is None:
            return
        # A faulted link has already sent what it could; close() then only releases the port.
        if not link.close():
            text = (f'the stop frames (CV0000, stop.txt) were not acknowledged by the SMT-BD1 '
                    f'on {link.config.port}: the motor may still be running at its last speed')
            self.get_logger().error(text)
            if not self._fault_text:  # a link fault's reason stays the status's last error
                self._last_error = text
        self._watchdog_tripped = False
        self._stats = link.stats()
        self._rejected_before += self._stats.errors
        self._demand_word, self._demand_time = 0, time.monotonic()

    def finish(self) -> None:
        """Shut down before exit: ``CV0000``, ``stop.txt`` (and ``disconnect.txt``)."""
        if self.lifecycle_state in ('unconfigured', 'inactive', 'active'):
            self.trigger_shutdown()
        self._safe_stop()  # a transition interrupted by a signal may have left the link open

    # --- faults --------------------------------------------------------------------------

    def _link_faulted(self, link: SerialLink, fault: LinkFault) -> None:
        """Take a fault from a link thread: hand it to the executor thread."""
        self._faults.put((link, fault))

    def _handle_link_faults(self) -> None:
        self._check_watchdog()
        while True:
            try:
                link, fault = self._faults.get_nowait()
            except queue.Empty:
                return
            if link is not self._link:
                continue  # that link's configure already failed and reported it
            self._record_fault(fault)
            self.publish_status()  # now: the transitions below wait for the port to close
            state = self.lifecycle_state
            if state == 'active':
                self.trigger_deactivate()  # returns ERROR; on_error closes the port
            elif state == 'inactive':
                self.trigger_cleanup()
            self.publish_status()
            self.publish_diagnostics()

    def _check_watchdog(self) -> None:
        """Report a new watchdog trip of the link: ERROR, status ``fault`` until demands return."""
        link = self._link
        if link is None or not self._active:
            return
        trips = link.watchdog_trips
        if trips == self._watchdog_trips:
            return
        self._watchdog_trips = trips
        watchdog_time = self._link_config.scheduler.watchdog_time
        if time.monotonic() - self._demand_time < watchdog_time:
            return  # demands came again since the trip
        self._watchdog_tripped = True
        self.get_logger().error(
            f'watchdog: no {COMMAND_TOPIC} for {watchdog_time * 1e3:g} ms, CV0000 sent '
            '(0 rpm); status fault until demands return')
        self.publish_status()

    def _record_fault(self, fault: LinkFault) -> None:
        scheduler = self._link_config.scheduler
        text = _FAULT_TEXT[fault].format(
            timeout=scheduler.prompt_timeout, retries=scheduler.max_retries)
        self._fault_count += 1
        self._fault_text = f'link fault {fault} on {self._link_config.port}: {text}'
        self._record_error(
            f'{self._fault_text}; CV0000 and stop.txt sent where the link could, port closed, '
            'configure to retry')

    def _record_error(self, text: str) -> None:
        self._last_error = text
        self.get_logger().error(text)

    # --- reports -------------------------------------------------------------------------

    def _link_stats(self) -> LinkStats | None:
        return self._link.stats() if self._link is not None else self._stats

    def status(self) -> AmplifierStatus:
        """Return the link status now; the rate and latency cover the time since the last call."""
        stats = self._link_stats()
        msg = AmplifierStatus()
        msg.header.stamp = self.get_clock().now().to_msg()
        # The rate's period (steady clock) ends next to the stamp, not after the state and
        # word reads below, which may wait for the link's lock.
        now = time.monotonic()
        msg.port = self.port if self._link_config is None else self._link_config.port
        state = self.lifecycle_state
        faulted = self._fault_text or self._watchdog_tripped
        msg.state = 'fault' if faulted and state != 'finalized' else state
        msg.last_word = self._last_word()
        msg.errors = self._fault_count + self._rejected_before
        msg.last_error = self._last_error
        mark_time, mark_frames = self._rate_mark
        msg.command_to_wire_latency = math.nan
        if stats is not None:
            new_frames = stats.speed_frames - mark_frames
            msg.command_rate = max(new_frames, 0) / max(now - mark_time, 1e-9)
            if new_frames > 0:
                msg.command_to_wire_latency = float(
                    sum(stats.latencies[-new_frames:]) / min(new_frames, len(stats.latencies)))
            msg.frames_sent = stats.speed_frames
            msg.prompt_timeouts = stats.timeouts
            if self._link is not None:
                msg.errors += stats.errors
            self._rate_mark = (now, stats.speed_frames)
        return msg

    def _last_word(self) -> int:
        """Newest word demanded of the link, 0 once its watchdog has replaced it."""
        config = self._link_config
        if config is not None and time.monotonic() - self._demand_time >= (
            config.scheduler.watchdog_time
        ):
            return 0
        return self._demand_word

    def publish_status(self) -> None:
        """Publish :meth:`status` on ``/eha/amplifier/status``."""
        self._status_pub.publish(self.status())

    def diagnostic_status(self) -> DiagnosticStatus:
        """Summarise the link: ERROR on a fault or failed configure, WARN on new timeouts."""
        stats = self._link_stats()
        state = self.lifecycle_state
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: SMT-BD1 link'
        status.hardware_id = self.port if self._link_config is None else self._link_config.port
        if self._last_error:
            status.level, status.message = DiagnosticStatus.ERROR, self._last_error
        elif self._watchdog_tripped:
            status.level = DiagnosticStatus.ERROR
            status.message = f'watchdog tripped: no {COMMAND_TOPIC}, 0 rpm sent'
        elif state == 'unconfigured' and not self.port:
            status.level = DiagnosticStatus.WARN
            status.message = f'waiting for the pty path on {SERIAL_PORT_TOPIC}'
        elif stats is not None and (
            stats.timeouts > self._diagnostics_mark[0] or stats.errors > self._diagnostics_mark[1]
        ):
            status.level = DiagnosticStatus.WARN
            status.message = (
                f'{state}: {stats.timeouts - self._diagnostics_mark[0]} prompt timeouts, '
                f'{stats.errors - self._diagnostics_mark[1]} rejected commands since the last '
                'report')
        else:
            status.level, status.message = DiagnosticStatus.OK, state
        values = {'state': 'fault' if self._fault_text or self._watchdog_tripped else state}
        if stats is not None:
            values.update({
                'command_rate [Hz]': f'{stats.command_rate_hz:.1f}',
                'latency_p50 [ms]': f'{stats.latency_p50 * 1e3:.3f}',
                'latency_p99 [ms]': f'{stats.latency_p99 * 1e3:.3f}',
                'speed_frames': str(stats.speed_frames),
                'command_frames': str(stats.command_frames),
                'superseded': str(stats.superseded),
                'prompt_timeouts': str(stats.timeouts),
                'rejected': str(stats.errors),
                'garbage_bytes': str(stats.garbage_bytes),
                'watchdog_trips': str(stats.watchdog_trips),
            })
        values['last_word'] = f'0x{self._last_word():04X}'
        values['link_faults'] = str(self._fault_count)
        status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
        self._diagnostics_mark = (0, 0) if stats is None else (stats.timeouts, stats.errors)
        return status

    def publish_diagnostics(self) -> None:
        """Publish :meth:`diagnostic_status` on ``/diagnostics``."""
        status = self.diagnostic_status()
        self._diagnostics_pub.publish(diagnostics_array(self.get_clock(), status))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the amplifier node; return 0, 1 on a failed autostart or error, 2 on a bad parameter."""
    # EventsExecutor: about a third of the CPU per 1 kHz command of the
    # SingleThreadedExecutor (docs/performance.md).
    return run_node(
        'amplifier', argv, AmplifierNode, executor='events',
        failure=lambda node: future_failure(node.startup_failure, 'autostart failed, exiting'),
        finish=AmplifierNode.finish)


if __name__ == '__main__':
    raise SystemExit(main())


__all__ = ['AmplifierNode', 'main']
