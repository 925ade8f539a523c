"""Plant node: the nonlinear EHA plant in real time behind an emulated SMT-BD1 on a pty.

It plays the hardware of thesis chapter 2 and section 3.1 for the rest of the graph: a
:class:`~eha_common.realtime.DeadlineLoop` advances :class:`~eha_sim.plant.model.Plant`
every ``tick`` and publishes the ISC3N count and the truth; a
:class:`~eha_amplifier.emulator.PtyServer` serves the SMT-BD1 emulator on a pty whose path
is latched on ``/eha/sim/serial_port``. Ticks, links, run-time inputs: docs/nodes.md.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
import traceback
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.task import Future
from rclpy.time import Time
from std_msgs.msg import String
from std_srvs.srv import Trigger

from eha_amplifier.emulator import PtyServer, SMTBD1Emulator
from eha_common.realtime import DeadlineLoop, LoopSettings
from eha_common.runtime import (
    SWITCH_INTERVAL,
    descriptor,
    diagnostics_array,
    future_failure,
    run_node,
)
from eha_common.topics import (
    COMMAND_TOPIC,
    COUNT_QOS,
    COUNT_TOPIC,
    DIAGNOSTICS_TOPIC,
    LATCHED_QOS,
    LOAD_FRAME_ID,
    PRESSURE_TOPIC,
    RELIABLE_QOS,
    SERIAL_PORT_TOPIC,
    TRUTH_QOS,
    TRUTH_TOPIC,
)
from eha_msgs.msg import EncoderCount, MotorCommand, PlantTruth, PressureReading
from eha_sim.plant.model import (
    CALIBRATED_CONFIG,
    DEFAULT_CONFIG,
    INPUT_MODES,
    MAX_FORCE_PULSES,
    Plant,
    PlantParameters,
)
from eha_sim.plant.transducer import PressureTransducer

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rclpy.parameter import Parameter


LATE_FRACTION = 0.5
"""A tick that wakes more than this fraction of ``tick`` after its deadline is late."""

MAX_FORCE = 1e4
"""Largest external or hammer force accepted (N): twice the relief valve's 5 kN."""

MAX_FLOW_DISTURBANCE = 1e-4
"""Largest flow disturbance accepted (m^3/s): above the pump's 7.1e-5 m^3/s at 4000 rpm."""

DEVICE_FAULTS = ('none', 'frozen', 'gone', 'garbage')
"""Faults ``device_fault`` injects into the emulated SMT-BD1 (fault tests): it stops
answering, its pty closes, or it answers garbage; each keeps the speed it was running at."""


def default_plant_config() -> Path:
    """Return the simulator's default plant file: the calibrated set, else plant.yaml."""
    return CALIBRATED_CONFIG if CALIBRATED_CONFIG.exists() else DEFAULT_CONFIG


_descriptor = partial(descriptor, read_only=True)
"""Descriptor of a plant parameter: read-only unless said otherwise."""


def _load_config(path: str) -> PlantParameters:
    """Return the plant parameters of a YAML file; ``ValueError`` names what is wrong."""
    try:
        return PlantParameters.from_yaml(path)
    except OSError as exc:
        raise ValueError(f'cannot read {path}: {exc.strerror or exc}') from None
    except Exception as exc:  # noqa: BLE001 - YAML errors and bad values, reported by name
        raise ValueError(f'{path}: {exc}') from None


@dataclass
class TickStatistics:
    """What the tick loop did over one diagnostics period (or since start).

    Attributes:
        ticks: Ticks run (each advanced the plant and published).
        late: Ticks that woke more than ``LATE_FRACTION`` of a tick after their deadline.
        max_lateness: Largest delay of a wake-up after its deadline [s].

    Deadlines that passed without a tick of their own (the following tick integrates the
    whole interval) are the loop's ``overruns``.
    """

    ticks: int = 0
    late: int = 0
    max_lateness: float = 0.0


class PlantNode(Node):
    """Runs the plant in real time and serves the emulated SMT-BD1 on a pty.

    Attributes:
        plant: The simulated plant (use under :attr:`plant_lock`).
        plant_lock: Serialises the tick loop and run-time changes.
        server: The pty server of the SMT-BD1 emulator; ``server.path`` is the port.
        link: ``digital`` or ``analog`` (docs/nodes.md).
        tick: Nominal tick [s].
        tick_loop: The loop that runs the ticks.
        failure: Done, with the reason, when the tick loop failed.

    """

    def __init__(self, **kwargs: object) -> None:
        """Declare the parameters, build the plant, open the pty and start the tick loop.

        Args:
            kwargs: Passed to rclpy.node.Node (context, parameter_overrides, ...).

        Raises:
            rclpy.exceptions.ParameterException: A parameter is invalid.

        """
        super().__init__('plant', **kwargs)
        self.add_on_set_parameters_callback(self._check_parameters)
        config_path = self.declare_parameter(
            'plant_config', str(default_plant_config()), _descriptor(
                'plant parameter YAML (eha_sim.plant.model.PlantParameters fields); the '
                'parameters below override its values')).value
        config = _load_config(config_path)  # checked by _check_parameters: cannot fail
        seed = self.declare_parameter('seed', 0, _descriptor(
            'seed of the plant random streams (analog noise, friction, sensors)',
            integer=(0, 2**31 - 1))).value
        initial_position = self.declare_parameter(
            'initial_position', config.initial_position, _descriptor(
                'load position at start [m]', floating=(0.0, config.stroke))).value
        spring = self.declare_parameter('spring', config.spring_attached, _descriptor(
            'the section 6.2 coil spring acts on the load')).value
        spring_contact_position = self.declare_parameter(
            'spring_contact_position', config.spring_contact_position, _descriptor(
                'position where the spring starts to be compressed [m]; it pushes towards '
                '-x above', floating=(0.0, config.stroke))).value
        self.link: str = self.declare_parameter('link', config.input_mode, _descriptor(
            f'amplifier speed input: digital (RS232 speed word) or analog (+-10 V line with '
            f'EMI noise, volts from {COMMAND_TOPIC})')).value
        self.tick: float = self.declare_parameter('tick', 1e-3, _descriptor(
            'real-time tick [s]: the plant advances and publishes once a tick',
            floating=(1e-4, 1e-2))).value
        phase = self.declare_parameter('phase', 5e-4, _descriptor(
            'tick this long after the multiples of tick of CLOCK_MONOTONIC [s], shorter than '
            'tick; the encoder samples at 0', floating=(0.0, 1e-2))).value
        external_force = self.declare_parameter('external_force', 0.0, _descriptor(
            'constant user force on the load [N], positive along +x (settable at run time)',
            floating=(-MAX_FORCE, MAX_FORCE), read_only=False)).value
        flow_disturbance = self.declare_parameter('flow_disturbance', 0.0, _descriptor(
            'flow disturbance Q_dis added to the pump flow [m^3/s] (settable at run time)',
            floating=(-MAX_FLOW_DISTURBANCE, MAX_FLOW_DISTURBANCE), read_only=False)).value
        self.declare_parameter('hammer_force', 40.0, _descriptor(
            'force of a ~/hammer blow [N], positive along +x',
            floating=(-MAX_FORCE, MAX_FORCE), read_only=False))
        self.declare_parameter('hammer_duration', 0.01, _descriptor(
            'duration of a ~/hammer blow [s]', floating=(1e-4, 1.0), read_only=False))
        self.declare_parameter('device_fault', 'none', _descriptor(
            f'fault injected into the emulated SMT-BD1 at run time: {", ".join(DEVICE_FAULTS)} '
            '(frozen: stops answering, gone: its pty closes, garbage: answers garbage); '
            'once injected it stays', read_only=False))
        diagnostics_period = self.declare_parameter('diagnostics_period', 1.0, _descriptor(
            f'period of the status on {DIAGNOSTICS_TOPIC} [s]', floating=(0.01, 60.0))).value
        self.add_post_set_parameters_callback(self._apply_parameters)

        params = dataclasses.replace(
            config, initial_position=initial_position, spring_attached=spring,
            spring_contact_position=spring_contact_position, input_mode=self.link)
        self.plant = Plant(params, seed)
        self.plant.set_external_force(external_force)
        self.plant.set_flow_disturbance(flow_disturbance)
        self.plant.advance(0.0, 0.0)  # compiles (or loads) the kernel before the first tick
        self.plant_lock = threading.Lock()
        self._pulses: list[tuple[float, float, float]] = []
        self._tick_ns = round(self.tick * 1e9)

        self.period_statistics = TickStatistics()
        self.total_statistics = TickStatistics()
        self._periods_ns: list[int] = []
        self._overruns_before_period = 0
        self._demand_rpm = 0.0
        self._analog_rejected = 0
        self._last_stamp_ns = 0
        self._last_tick_ns: int | None = None
        self.failure = Future()
        self._loop_error = ''

        self._count_pub = self.create_publisher(EncoderCount, COUNT_TOPIC, COUNT_QOS)
        self._truth_pub = self.create_publisher(PlantTruth, TRUTH_TOPIC, TRUTH_QOS)
        self._transducer = PressureTransducer(params, seed)
        self._pressure_pub = self.create_publisher(PressureReading, PRESSURE_TOPIC, COUNT_QOS)
        self._port_pub = self.create_publisher(String, SERIAL_PORT_TOPIC, LATCHED_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                                      RELIABLE_QOS)
        self._failure_guard = self.create_guard_condition(self._on_loop_failure)
        self.create_service(Trigger, '~/hammer', self._hammer)
        self.create_timer(diagnostics_period, self.publish_diagnostics)

        self.server = PtyServer(SMTBD1Emulator())
        if self.link == 'analog':
            self.create_subscription(MotorCommand, COMMAND_TOPIC, self._on_command, RELIABLE_QOS)
        self._port_pub.publish(String(data=self.server.path))
        self.get_logger().info(
            f'SMT-BD1 emulator on {self.server.path} (published on {SERIAL_PORT_TOPIC}); '
            f'{self.link} link, tick {self.tick * 1e3:g} ms, load at '
            f'{initial_position * 1e3:g} mm')

        self._count_msg = EncoderCount()
        self._count_msg.header.frame_id = LOAD_FRAME_ID
        self._truth_msg = PlantTruth()
        self._truth_msg.header.frame_id = LOAD_FRAME_ID
        self._pressure_msg = PressureReading()
        self._pressure_msg.header.frame_id = LOAD_FRAME_ID
        self._demand = self.server.speed_rpm()
        self.tick_loop = DeadlineLoop(self._tick, LoopSettings(self.tick, phase), 'plant-tick',
                                      self._on_loop_error)
        self.tick_loop.start()

    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Check what the descriptors' ranges cannot express."""
        for parameter in parameters:
            if parameter.name == 'plant_config':
                try:
                    _load_config(parameter.value)
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=f'plant_config: {exc}')
            elif parameter.name == 'device_fault' and parameter.value not in DEVICE_FAULTS:
                return SetParametersResult(successful=False, reason=(
                    f'device_fault: must be one of {", ".join(DEVICE_FAULTS)}, '
                    f'got "{parameter.value}"'))
            elif (parameter.name == 'device_fault' and self.has_parameter('device_fault')
                  and self.get_parameter('device_fault').value != 'none'):
                return SetParametersResult(successful=False, reason=(
                    'device_fault: a fault is already injected'))
            elif parameter.name == 'link' and parameter.value not in INPUT_MODES:
                return SetParametersResult(successful=False, reason=(
                    f'link: must be "digital" (RS232 speed word) or "analog" (+-10 V line), '
                    f'got "{parameter.value}"'))
        proposed = {parameter.name: parameter.value for parameter in parameters}
        phase, tick = proposed.get('phase'), proposed.get('tick')
        if phase is None and self.has_parameter('phase'):
            phase = self.get_parameter('phase').value
        if tick is None and self.has_parameter('tick'):
            tick = self.get_parameter('tick').value
        if phase is not None and tick is not None and phase >= tick:
            return SetParametersResult(successful=False, reason=(
                f'phase: {phase:g} s is not shorter than one tick ({tick:g} s)'))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        """Apply accepted run-time changes to the plant from the next tick on."""
        with self.plant_lock:
            for parameter in parameters:
                if parameter.name == 'external_force':
                    self.plant.set_external_force(parameter.value)
                elif parameter.name == 'flow_disturbance':
                    self.plant.set_flow_disturbance(parameter.value)
        for parameter in parameters:
            if parameter.name == 'device_fault' and parameter.value != 'none':
                self._inject_device_fault(parameter.value)

    def _inject_device_fault(self, fault: str) -> None:
        """Freeze, close or garble the emulated SMT-BD1 (``DEVICE_FAULTS``)."""
        if fault == 'gone':
            self.server.close()
        else:
            with self.server.lock:
                if fault == 'frozen':
                    self.server.emulator.silent = True
                else:
                    self.server.emulator.garbled = True
        self.get_logger().warning(f'device_fault: the SMT-BD1 is {fault} (injected)')

    def hammer(self, force: float, duration: float) -> float:
        """Strike the load with ``force`` [N] for ``duration`` [s] from now; return the start.

        Blows that have ended are forgotten, so any number of them can be struck one
        after another (the plant holds at most ``MAX_FORCE_PULSES`` at once).
        """
        with self.plant_lock:
            now = self.plant.time
            active = [pulse for pulse in self._pulses if pulse[0] + pulse[1] > now]
            if len(active) >= MAX_FORCE_PULSES:
                msg = f'hammer: {MAX_FORCE_PULSES} blows are already acting'
                raise ValueError(msg)
            if len(active) < len(self._pulses):
                self.plant.clear_force_pulses()
                for pulse in active:
                    self.plant.add_force_pulse(*pulse)
            self.plant.add_force_pulse(now, duration, force)
            self._pulses = [*active, (now, duration, force)]
        return now

    def _hammer(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        force = self.get_parameter('hammer_force').value
        duration = self.get_parameter('hammer_duration').value
        try:
            start = self.hammer(force, duration)
        except ValueError as exc:
            response.success = False
            response.message = str(exc)
            return response
        response.success = True
        response.message = f'{force:g} N for {duration * 1e3:g} ms from t = {start:.4f} s'
        self.get_logger().info(f'hammer: {response.message}')
        return response

    def _on_command(self, msg: MotorCommand) -> None:
        """Play the DAQ card's analog output: the demand volts onto the amplifier input."""
        if not math.isfinite(msg.demand_volts):
            self._analog_rejected += 1
            return
        self.server.set_analog_input(msg.demand_volts)

    def _tick(self) -> None:
        """Advance the plant by the time since the previous tick; record the tick's timing."""
        now = time.monotonic_ns()
        wall = time.time_ns()  # the stamp of the state at ``now``: read with it, no GIL yield
        deadline = self.tick_loop.deadline_ns
        last = self._last_tick_ns if self._last_tick_ns is not None else deadline - self._tick_ns
        self._sample(now - last, self._demand, wall)
        self._demand = self.server.speed_rpm()
        self._periods_ns.append(now - last)
        lateness = now - deadline
        late = lateness > LATE_FRACTION * self._tick_ns
        for stats in (self.period_statistics, self.total_statistics):
            stats.ticks += 1
            stats.late += late
            stats.max_lateness = max(stats.max_lateness, lateness * 1e-9)
        self._last_tick_ns = now

    def _sample(self, elapsed_ns: int, demand_rpm: float, wall_ns: int) -> None:
        """Advance the plant by ``elapsed_ns`` with ``demand_rpm`` held; publish the sample.

        The sample is stamped ``wall_ns`` [system clock], the time it stands for: a stamp
        taken after the step (and the lock, the GIL) would put a tick held up there closer
        to the next one than their positions are, a jump to the encoder and the controller.
        """
        with self.plant_lock:
            count = self.plant.advance(elapsed_ns * 1e-9, demand_rpm)
            truth = self.plant.truth()
        stamp_ns = max(wall_ns, self._last_stamp_ns + 1)
        self._last_stamp_ns = stamp_ns
        stamp = Time(nanoseconds=stamp_ns).to_msg()
        self._demand_rpm = demand_rpm
        count_msg = self._count_msg
        count_msg.header.stamp = stamp
        count_msg.count = count
        self._count_pub.publish(count_msg)
        msg = self._truth_msg
        msg.header.stamp = stamp
        msg.position = truth.position
        msg.velocity = truth.velocity
        msg.pressure_1 = truth.p1
        msg.pressure_2 = truth.p2
        msg.pressure_difference = truth.pressure_difference
        msg.pump_speed = truth.pump_speed
        msg.motor_speed_demand_rpm = demand_rpm
        msg.friction_force = truth.friction_force
        msg.external_force = truth.external_force
        msg.flow_disturbance = truth.flow_disturbance
        self._truth_pub.publish(msg)
        pressure = self._pressure_msg
        pressure.header.stamp = stamp
        pressure.pressure_difference = self._transducer.measure_one(truth.pressure_difference)
        self._pressure_pub.publish(pressure)

    def _on_loop_error(self, exc: BaseException) -> None:
        """Hand the tick loop's exception to the executor (called in the loop's thread)."""
        self._loop_error = ''.join(traceback.format_exception(exc))
        self._failure_guard.trigger()

    def _on_loop_failure(self) -> None:
        self.get_logger().fatal(f'tick loop failed:\n{self._loop_error}')
        if not self.failure.done():
            self.failure.set_result(self._loop_error.strip().splitlines()[-1])

    def diagnostic_status(self) -> DiagnosticStatus:
        """Summarise the current diagnostics period; late ticks and overruns warn."""
        period, total = self.period_statistics, self.total_statistics
        periods = np.asarray(self._periods_ns, dtype=float) * 1e-6
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: EHA plant and SMT-BD1 emulator'
        status.hardware_id = 'sim'
        problems = []
        total_overruns = self.tick_loop.overruns
        period_overruns = total_overruns - self._overruns_before_period
        if self._loop_error:
            problems.append((DiagnosticStatus.ERROR, 'tick loop failed, not running'))
        if period_overruns:
            problems.append((DiagnosticStatus.WARN, f'{period_overruns} deadlines missed'))
        if period.late:
            problems.append((DiagnosticStatus.WARN, (
                f'{period.late} late ticks (up to {period.max_lateness * 1e3:.2f} ms)')))
        if problems:
            status.level = max(level for level, _ in problems)
            status.message = '; '.join(message for _, message in problems)
        else:
            status.level = DiagnosticStatus.OK
            status.message = f'{period.ticks} ticks on time, SMT-BD1 on {self.server.path}'
        with self.server.lock:
            mode = self.server.emulator.mode.value
        with self.plant_lock:
            sim_time, position = self.plant.time, self.plant.truth().position
        values = {
            'serial_port': self.server.path,
            'link': self.link,
            'amplifier_mode': mode,
            'motor_speed_demand [rpm]': f'{self._demand_rpm:.3f}',
            'simulated_time [s]': f'{sim_time:.3f}',
            'position [m]': f'{position:.9f}',
            'tick [ms]': f'{self.tick * 1e3:g}',
            'ticks (period/total)': f'{period.ticks}/{total.ticks}',
            'late_ticks (period/total)': f'{period.late}/{total.late}',
            'overruns (period/total)': f'{period_overruns}/{total_overruns}',
            'max_lateness [ms]': f'{period.max_lateness * 1e3:.3f}',
        }
        if periods.size:
            p50, p99 = np.percentile(periods, [50, 99])
            values['period p50/p99/max [ms]'] = f'{p50:.3f}/{p99:.3f}/{periods.max():.3f}'
        if self.link == 'analog':
            values['non-finite analog demands ignored'] = str(self._analog_rejected)
        status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
        return status

    def publish_diagnostics(self) -> None:
        """Publish the period's status and start a new period."""
        status = self.diagnostic_status()
        self._diagnostics_pub.publish(diagnostics_array(self.get_clock(), status))
        self.period_statistics = TickStatistics()
        self._periods_ns = []
        self._overruns_before_period = self.tick_loop.overruns

    def stop(self) -> None:
        """Stop the tick loop and close the pty (the amplifier sees a disconnect)."""
        self.tick_loop.stop()
        self.server.close()

    def destroy_node(self) -> None:
        """Stop the tick loop, close the pty and destroy the node."""
        self.stop()
        super().destroy_node()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the plant node; return 0, 1 when the tick loop fails, 2 on a bad parameter."""
    return run_node(
        'plant', argv, PlantNode, switch_interval=SWITCH_INTERVAL,
        failure=lambda node: future_failure(node.failure, 'stopping'))


if __name__ == '__main__':
    raise SystemExit(main())


__all__ = ['PlantNode', 'TickStatistics', 'default_plant_config', 'main']
