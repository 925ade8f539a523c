"""Controller node: the EHA position controller at 1 kHz (thesis chapters 4 to 6).

The node wires a :class:`~eha_controller.loop.ControllerLoop` to the graph. Every ``1/rate``
:meth:`ControllerNode.tick` takes the newest ``/eha/encoder/reading`` (a polled
subscription, :mod:`eha_common.intake`: the tick takes the readings, not the executor),
computes the
reference, runs the control law and publishes ``/eha/motor_command`` and
``/eha/controller/state``. ``tick`` does not depend on how it is scheduled; every callback
that touches the loop takes the same lock.

Scheduling (read-only parameters; docs/performance.md has the measurements behind them).
``scheduler:=realtime`` (default): a thread of its own (eha_common.realtime.DeadlineLoop)
calls ``tick`` at absolute deadlines ``phase`` (0.3 ms) after each multiple of ``1/rate``
of CLOCK_MONOTONIC, the grid on which the encoder samples, so a tick uses the reading taken
``phase`` before it; a tick whose reading has not arrived by then waits for it up to
``sample_wait`` (0.5 ms) and runs when it comes. With ``realtime_priority`` > 0 (80) the
thread runs SCHED_FIFO where the process may, and ``main`` puts the process's other threads
(executor, middleware) one priority lower and shortens the interpreter's switch interval to
0.1 ms. ``scheduler:=timer``: an rclpy timer of the executor calls ``tick``. ``executor``:
``events`` (rclpy's EventsExecutor, default) or ``single_threaded``. ``gc_freeze`` (default
true): ``main`` freezes the start-up objects out of the garbage collector. The state's
``position_stamp`` is the stamp of the reading the tick used, so ``header.stamp -
position_stamp`` is the sample-to-command latency.

Executables: ``controller`` (law from parameter ``controller``, default ``fuzzy``) and
``proportional``, ``switched_gain``, ``fuzzy``, ``nonlinear_pi``, ``load_compensated``, the
same node with that default; ``/eha/pressure`` readings go to a law that uses them. An
explicit ``controller:=...`` wins over the executable's default.

Law parameters (``kp``, ``switched_gain``, ``switched_gain_threshold``,
``motor_speed_threshold``, ``ki``, ``integrator_threshold``, ``fis_path``) carry the ranges of
:func:`~eha_controller.laws.parameter_specs`; all are declared whatever the law, each with
the start-up law's default where that law has it. Defaults follow the law: when
``controller`` changes, a parameter of the new law that still holds the previous law's
default takes the new law's default (only ``motor_speed_threshold`` differs: 1 rpm for
``fuzzy``, 0 otherwise); any other value, given at start-up or set later, is kept. rclpy
checks every law parameter's range; the law's own checks (``kp + switched_gain``, the FIS
file) run for the running law, and for another law's parameters when ``controller`` selects
that law.

Reference (``reference``): ``hold`` (``reference_position``), ``step``
(``reference_start_position`` until ``reference_delay``, then ``+ reference_amplitude``),
``sine`` (``reference_bias + reference_amplitude sin(2 pi reference_frequency (t - delay))``
after ``reference_delay``) or ``topic`` (``/eha/reference``); defaults: hold, amplitude 0,
delay 1 s, frequency 0.2 Hz, stroke 0 to 0.12 m. A NaN position
(``reference_position``, ``reference_start_position``, ``reference_bias``; NaN is their
default) means where the load is when the reference starts: the first encoder reading for
the start-up reference, the newest reading for a reference changed at run time. Time
``t = 0`` of the reference is the first encoder reading, or for a change at run time the
tick that applies it. In ``topic`` mode the reference is that position until the first
message; a message outside the stroke or not finite is refused (error logged, previous
reference kept, counted in ``/diagnostics``); its stamp is not used for scheduling.
Every reference is checked against ``[stroke_min, stroke_max]``: before the first reading,
a NaN position is checked for whether any start position fits.

Parameter changes are checked in a set-parameters callback by building the new law,
reference and loop settings with the core classes; a refusal returns the core's message.
An accepted change is logged (``kp: 585 -> 700``) and takes effect at the next tick. A new
law starts with its own state (the ``nonlinear_pi`` integrator at 0). A change of only the
stroke re-checks the running reference without restarting it. ``rate`` is read-only.

Start-up: until the first finite encoder reading the node publishes 0 V commands and a
fault-free state (position and reference NaN; WARN on ``/diagnostics``); a non-finite
reading before that latches a fault. After it, the loop's watchdog runs: no reading for
more than ``encoder_timeout``, or a NaN/infinite reading, commands 0 V and latches a fault
(ERROR on ``/diagnostics``) until ``~/reset_fault`` (std_srvs/Trigger) clears it. The
service refuses while the newest reading is missing, not finite or older than the timeout,
or while no valid reference exists. A start-up reference that turns out outside the stroke
at the first reading latches a fault as well; it starts at the first accepted parameter
change that makes it valid (e.g. of the reference or the stroke).

``/diagnostics`` (1 Hz): fault and reason, ticks, late ticks (a period longer than 1.5
nominal periods), reference refusals, the tick period's p50/p99/max over the report, the
age of the readings when they arrive (their transport time), the scheduler and, for the
tick thread, its policy and skipped deadlines (overruns).

Exit: SIGINT, SIGTERM and an unexpected exception stop the ticks and publish a zero
MotorCommand (speed word 0) before the node is destroyed. ``main`` returns 2, with the
reason and no traceback, for a bad parameter at start-up.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from eha_amplifier.protocol import NegativeEncoding
from eha_common.intake import PolledSubscription, intake_node
from eha_common.realtime import DeadlineLoop, LoopSettings
from eha_common.runtime import (
    EXECUTORS,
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
    STATE_TOPIC,
)
from eha_msgs.msg import ControllerState, EncoderReading, MotorCommand, PressureReading, Reference

from .laws import LAW_NAMES, ParameterSpec, make_law, parameter_specs
from .loop import DEFAULT_ENCODER_TIMEOUT, ControllerLoop
from .reference import REFERENCE_KINDS, STROKE, Hold, make_reference

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from .laws import ControlLaw
    from .reference import Reference as ReferenceGenerator

DIAGNOSTICS_PERIOD = 1.0
"""Seconds between two ``/diagnostics`` reports (docs/architecture.md: 1 Hz)."""
DEFAULT_CONTROLLER = 'fuzzy'
"""Law of the generic ``controller`` executable."""
LATE_FACTOR = 1.5
"""A tick is late when it follows the previous one by more than this many periods."""
STOP_ACK_TIMEOUT = 2.0
"""Longest wait [s] for the subscribers to acknowledge the zero commands at exit."""
SCHEDULERS = ('realtime', 'timer')
"""Values of parameter ``scheduler``."""
DEFAULT_PHASE = 3e-4
"""Tick deadline after the encoder's sample in the grid of CLOCK_MONOTONIC [s]."""
DEFAULT_SAMPLE_WAIT = 5e-4
"""Longest wait [s] of a tick past its deadline for a reading newer than the last tick's."""
DEFAULT_PRIORITY = 80
"""SCHED_FIFO priority of the tick thread (the encoder's sampler runs at the same)."""

READING_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
"""Sensor data, depth 1: only the newest reading matters."""
RELIABLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE
)
"""Reliable, depth 10 (docs/architecture.md)."""

REFERENCE_MODES = (*REFERENCE_KINDS, 'topic')
"""Values of parameter ``reference``."""
_REFERENCE_FIELDS: dict[str, tuple[str, ...]] = {
    'hold': ('position',),
    'step': ('amplitude', 'start_position', 'delay'),
    'sine': ('amplitude', 'frequency', 'bias', 'delay'),
}
"""Keywords of each generator, given by parameters ``reference_<keyword>``."""
_POSITION_FIELDS = ('position', 'start_position', 'bias')
"""Generator keywords for which NaN means 'where the load is when the reference starts'."""
_REFERENCE_PARAMETERS = frozenset(
    {'reference'} | {f'reference_{k}' for keys in _REFERENCE_FIELDS.values() for k in keys}
)
_STROKE_PARAMETERS = frozenset({'stroke_min', 'stroke_max'})


class InvalidParametersError(ParameterException):
    """The start-up parameters fail the checks the set-parameters callback makes."""

    def __init__(self, reason: str) -> None:
        Exception.__init__(self, reason)
        self.reason = reason


def law_parameter_specs(controller: str) -> dict[str, ParameterSpec]:
    """Return every law's parameters by name, with ``controller``'s defaults where it has them.

    A parameter of other laws only takes the default of the first law in LAW_NAMES with it.
    """
    specs: dict[str, ParameterSpec] = {}
    for name in LAW_NAMES:
        for spec in parameter_specs(name):
            specs.setdefault(spec.name, spec)
    if controller in LAW_NAMES:
        specs.update({spec.name: spec for spec in parameter_specs(controller)})
    return specs


def _same(a: Any, b: Any) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)


def _text(value: Any) -> str:
    return f'{value:g}' if isinstance(value, float) else str(value)


@dataclass(frozen=True)
class ReferenceSpec:
    """A reference as the parameters give it, before its NaN positions are resolved."""

    mode: str
    """One of REFERENCE_MODES."""
    values: Mapping[str, float]
    """Keywords of the generator (none for ``topic``); NaN positions are unresolved."""
    stroke: tuple[float, float]
    """(stroke_min, stroke_max) [m]."""

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> ReferenceSpec:
        """Read ``reference``, its ``reference_*`` keywords and the stroke."""
        mode = values['reference']
        if mode not in REFERENCE_MODES:
            raise ValueError(
                f'reference: unknown reference {mode!r}, expected one of {list(REFERENCE_MODES)}'
            )
        keys = _REFERENCE_FIELDS.get(mode, ())
        return cls(mode, {k: values[f'reference_{k}'] for k in keys},
                   (values['stroke_min'], values['stroke_max']))

    def _unset(self) -> list[str]:
        return [k for k in _POSITION_FIELDS if k in self.values and math.isnan(self.values[k])]

    def start(self, position: float) -> ReferenceGenerator | None:
        """Build the generator with NaN positions at ``position``; None for ``topic``.

        In ``topic`` mode ``position`` is the reference until the first message and is
        checked against the stroke. Raises ValueError (prefixed ``reference '<mode>':``).
        """
        try:
            if self.mode == 'topic':
                Hold(position, self.stroke)
                return None
            values = {**self.values, **dict.fromkeys(self._unset(), position)}
            return make_reference(self.mode, stroke=self.stroke, **values)
        except ValueError as exc:
            raise ValueError(f'reference {self.mode!r}: {exc}') from None

    def check(self) -> None:
        """Check the reference before the start position is known.

        A NaN position is replaced by the position in the stroke that fits best, so this
        fails only when no start position in the stroke gives a valid reference.
        """
        low, high = self.stroke
        amplitude = self.values.get('amplitude', 0.0)
        guess = {'position': low, 'start_position': low if amplitude >= 0 else high,
                 'bias': low + abs(amplitude)}
        unset = self._unset()
        try:
            if self.mode == 'topic':
                Hold(low, self.stroke)
                return
            values = {**self.values, **{k: guess[k] for k in unset}}
            make_reference(self.mode, stroke=self.stroke, **values)
        except ValueError as exc:
            note = ''
            if unset:
                names = ', '.join(f'reference_{k}' for k in unset)
                note = f' (with {names} NaN, no start position in the stroke fits)'
            raise ValueError(f'reference {self.mode!r}: {exc}{note}') from None


@dataclass(frozen=True)
class _Plan:
    """A checked parameter set, applied by the next tick."""

    law_name: str
    law: ControlLaw | None
    """The new law, or None to keep the running one."""
    settings: ControllerLoop
    """Holds the checked encoder_timeout and negative_encoding."""
    reference: ReferenceSpec
    restart_reference: bool
    """Start the reference again (NaN positions at the newest reading, t = 0 now)."""
    generator: ReferenceGenerator | None
    """The running generator checked against a new stroke (no restart), or None."""


class ControllerNode(Node):
    """Position controller node around a :class:`ControllerLoop` (see the module docstring).

    Attributes:
        ticks: Ticks run so far.
        late_ticks: Ticks that followed the previous one by more than LATE_FACTOR periods.
        reference_refusals: References refused: topic messages and start-up references
            outside the stroke.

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
        self._started = False
        self._stopped = False
        self._position = math.nan
        self._position_time = -math.inf
        self._position_stamp = ControllerState().position_stamp
        self._generator: ReferenceGenerator | None = None
        self._reference_origin = 0.0
        self._topic_value = math.nan
        self._reference_error = ''
        self._pending: _Plan | None = None
        self._pending_names: set[str] = set()
        self.ticks = 0
        self.late_ticks = 0
        self.reference_refusals = 0
        self._last_refusal = ''
        self._reported_refusals = 0
        self._last_tick_ns: int | None = None
        self._periods: list[int] = []

        self._names = self._declare_parameters(controller)
        values = self._values()
        try:
            plan = self._plan(values, set(values))
        except ValueError as exc:
            raise InvalidParametersError(str(exc)) from None
        self._loop = plan.settings
        self._law_name = plan.law_name
        self._reference = plan.reference
        rate = values['rate']
        self._late_ns = LATE_FACTOR * 1e9 / rate
        self.scheduler = values['scheduler']
        if self.scheduler not in SCHEDULERS:
            raise InvalidParametersError(
                f'scheduler: must be one of {list(SCHEDULERS)}, got {self.scheduler!r}')
        if values['executor'] not in EXECUTORS:
            raise InvalidParametersError(
                f'executor: must be one of {list(EXECUTORS)}, got {values["executor"]!r}')
        try:
            self._loop_settings = LoopSettings(1.0 / rate, values['phase'],
                                               values['realtime_priority'])
        except ValueError as exc:
            raise InvalidParametersError(str(exc)) from None
        self._sample_wait = values['sample_wait']
        if values['phase'] + self._sample_wait >= 1.0 / rate:
            raise InvalidParametersError(
                f'sample_wait: phase + sample_wait = {values["phase"] + self._sample_wait:g} s '
                f'must be shorter than a period (1/rate = {1.0 / rate:g} s)')
        self._reading_ages: list[int] = []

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
            self._intake, EncoderReading, READING_TOPIC, READING_QOS)
        self.create_subscription(Reference, REFERENCE_TOPIC, self._on_reference, RELIABLE_QOS)
        self.create_subscription(PressureReading, PRESSURE_TOPIC, self._on_pressure,
                                 NEWEST_READING_QOS)
        self.create_service(Trigger, '~/reset_fault', self._on_reset_fault)
        self.add_pre_set_parameters_callback(self._follow_law_defaults)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.create_timer(DIAGNOSTICS_PERIOD, self.publish_diagnostics)
        self._timer = None
        self.tick_loop: DeadlineLoop | None = None
        if self.scheduler == 'timer':
            self._timer = self.create_timer(1.0 / rate, self.tick)
            scheduling = 'rclpy timer'
        else:
            self.tick_loop = DeadlineLoop(self._tick_on_reading, self._loop_settings,
                                          'controller-tick', self._on_tick_error)
            self.tick_loop.start()
            scheduling = (f'tick thread at {self._loop_settings.phase * 1e3:g} ms in the '
                          f'{1e3 / rate:g} ms grid, waiting up to {self._sample_wait * 1e3:g} ms '
                          f'for the reading, {self.tick_loop.scheduling}')
        self.get_logger().info(
            f'{self._law_name} controller at {rate:g} Hz ({scheduling}), reference '
            f'{self._reference.mode}; waiting for the first reading on {READING_TOPIC}')

    # --- parameters ----------------------------------------------------------------------

    def _declare_parameters(self, controller: str) -> tuple[str, ...]:
        """Declare every parameter; return their names."""
        names: list[str] = []

        def declare(name: str, value: Any, descriptor: ParameterDescriptor) -> Any:
            names.append(name)
            return self.declare_parameter(name, value, descriptor).value

        law = declare('controller', controller, descriptor(
            f'control law: one of {", ".join(LAW_NAMES)}'))
        for spec in law_parameter_specs(law).values():
            laws = [n for n in LAW_NAMES if spec.name in {s.name for s in parameter_specs(n)}]
            text = f'{spec.description} [{spec.unit}]' if spec.unit else spec.description
            value_range = None if spec.minimum is None else (spec.minimum, spec.maximum)
            declare(spec.name, spec.default, descriptor(
                f'{text}; used by {", ".join(laws)}', value_range))
        declare('reference', 'hold', descriptor(
            f'reference: one of {", ".join(REFERENCE_MODES)} (topic: {REFERENCE_TOPIC})'))
        nan_means = 'NaN: where the load is when the reference starts'
        declare('reference_position', math.nan, descriptor(f'hold position [m]; {nan_means}'))
        declare('reference_amplitude', 0.0, descriptor('step or sine amplitude [m]'))
        declare('reference_start_position', math.nan, descriptor(
            f'position before the step [m]; {nan_means}'))
        declare('reference_delay', 1.0, descriptor(
            'time from the start of the reference to the step or the start of the sine [s]',
            (0.0, 3600.0)))
        declare('reference_frequency', 0.2, descriptor('sine frequency [Hz]', (0.0, 500.0)))
        declare('reference_bias', math.nan, descriptor(f'sine centre [m]; {nan_means}'))
        declare('stroke_min', STROKE[0], descriptor('lowest reference allowed [m]'))
        declare('stroke_max', STROKE[1], descriptor('highest reference allowed [m]'))
        declare('encoder_timeout', DEFAULT_ENCODER_TIMEOUT, descriptor(
            'age of the newest encoder reading beyond which the output is 0 V and a fault '
            'latches [s]', (0.0, 1.0)))
        declare('rate', 1000.0, descriptor('tick rate [Hz]', (1.0, 10000.0), read_only=True))
        declare('negative_encoding', NegativeEncoding.ONES_COMPLEMENT.value, descriptor(
            'encoding of negative speed words: ones_complement (serial_cstm) or '
            'twos_complement'))
        declare('scheduler', 'realtime', descriptor(
            'what calls the tick: realtime (a thread at absolute deadlines, see phase and '
            'realtime_priority) or timer (an rclpy timer of the executor)', read_only=True))
        declare('executor', 'events', descriptor(
            'executor of the subscriptions, services and timers: events (rclpy\'s '
            'EventsExecutor) or single_threaded', read_only=True))
        declare('phase', DEFAULT_PHASE, descriptor(
            'scheduler realtime: tick deadlines this long after the multiples of 1/rate of '
            'CLOCK_MONOTONIC, where the encoder samples [s]', (0.0, 1.0), read_only=True))
        declare('realtime_priority', DEFAULT_PRIORITY, descriptor(
            'scheduler realtime: SCHED_FIFO priority of the tick thread (main gives the '
            'other threads one less); 0: SCHED_OTHER', read_only=True, integer=(0, 99)))
        declare('sample_wait', DEFAULT_SAMPLE_WAIT, descriptor(
            'scheduler realtime: longest wait of a tick past its deadline for a reading newer '
            'than the previous tick\'s [s]; phase + sample_wait < 1/rate', (0.0, 1.0),
            read_only=True))
        declare('gc_freeze', True, descriptor(
            'freeze the objects of the start-up out of the garbage collector (gc.freeze)',
            read_only=True))
        return tuple(names)

    def _values(self) -> dict[str, Any]:
        return {name: self.get_parameter(name).value for name in self._names}

    def _follow_law_defaults(self, parameters: list[Parameter]) -> list[Parameter]:
        """On a ``controller`` change, move parameters still at the old law's default."""
        given = {p.name for p in parameters}
        for parameter in list(parameters):
            if parameter.name != 'controller' or parameter.value not in LAW_NAMES:
                continue
            old = self.get_parameter('controller').value
            if old not in LAW_NAMES or old == parameter.value:
                continue
            old_defaults = {s.name: s.default for s in parameter_specs(old)}
            for spec in parameter_specs(parameter.value):
                if (spec.name not in given and spec.name in old_defaults
                        and old_defaults[spec.name] != spec.default
                        and _same(self.get_parameter(spec.name).value, old_defaults[spec.name])):
                    parameters.append(Parameter(spec.name, value=spec.default))
        return parameters

    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Check a change by building it with the core classes; stage it for the next tick."""
        values = self._values()
        changes = [(p.name, values[p.name], p.value) for p in parameters
                   if p.name in values and not _same(values[p.name], p.value)]
        if not changes:
            return SetParametersResult(successful=True)
        values.update({name: new for name, _, new in changes})
        with self._lock:
            names = self._pending_names | {name for name, _, _ in changes}
            try:
                plan = self._plan(values, names)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self._pending, self._pending_names = plan, names
        for name, old, new in changes:
            self.get_logger().info(f'{name}: {_text(old)} -> {_text(new)}')
        return SetParametersResult(successful=True)

    def _plan(self, values: Mapping[str, Any], changed: set[str]) -> _Plan:
        """Build what ``values`` ask for; ``changed`` names what differs from the running set.

        Raises ValueError with the reason, naming the parameter.
        """
        law_name = values['controller']
        try:
            specs = parameter_specs(law_name)
        except ValueError as exc:
            raise ValueError(f'controller: {exc}') from None
        law_keys = tuple(spec.name for spec in specs)
        law = None
        if changed & {'controller', *law_keys}:
            try:
                law = make_law(law_name, **{key: values[key] for key in law_keys})
            except (ValueError, OSError) as exc:
                text = str(exc)
                # Every parameter check names its parameter; what does not is the FIS file.
                raise ValueError(text if text.startswith(law_keys) else f'fis_path: {text}') \
                    from None
        encoding = values['negative_encoding']
        encodings = [member.value for member in NegativeEncoding]
        if encoding not in encodings:
            raise ValueError(f'negative_encoding: must be one of {encodings}, got {encoding!r}')
        settings = ControllerLoop(law if law is not None else self._loop.law, None,
                                  values['encoder_timeout'], NegativeEncoding(encoding))
        spec = ReferenceSpec.from_parameters(values)
        restart = bool(changed & _REFERENCE_PARAMETERS)
        generator = None
        if not self._started:
            spec.check()
        elif restart:
            spec.start(self._position)
        elif self._reference_error:
            # A reference that failed to start restarts with any change that lets it start
            # (e.g. of the stroke); other changes do not depend on it.
            try:
                spec.start(self._position)
                restart = True
            except ValueError:
                pass
        elif changed & _STROKE_PARAMETERS:
            try:
                if self._generator is not None:
                    generator = dataclasses.replace(self._generator, stroke=spec.stroke)
                else:
                    Hold(self._topic_value, spec.stroke)
            except ValueError as exc:
                raise ValueError(f'reference {spec.mode!r}: {exc}') from None
        return _Plan(law_name, law, settings, spec, restart, generator)

    def _apply(self, plan: _Plan, t: float) -> None:
        loop = self._loop
        if plan.law is not None:
            loop.law = plan.law
            self._law_name = plan.law_name
        loop.encoder_timeout = plan.settings.encoder_timeout
        loop.negative_encoding = plan.settings.negative_encoding
        self._reference = plan.reference
        if plan.restart_reference:
            self._topic_value = math.nan
            if self._started:
                self._start_reference(t)
        elif plan.generator is not None:
            self._generator = plan.generator

    def _start_reference(self, t: float) -> None:
        """Start the reference at time ``t`` from the newest position (lock held)."""
        spec = self._reference
        self._reference_origin = t
        value = self._topic_value if math.isfinite(self._topic_value) else self._position
        try:
            self._generator = spec.start(value)
        except ValueError as exc:
            self._generator = None
            self._reference_error = str(exc)
            self._loop.set_reference_value(math.nan)
            self._loop.latch_fault(self._reference_error)
            self._refuse_reference(self._reference_error)
            return
        self._reference_error = ''
        if self._generator is None:
            self._topic_value = value
            self._loop.set_reference_value(value)

    def _refuse_reference(self, reason: str) -> None:
        self.reference_refusals += 1
        self._last_refusal = reason
        self.get_logger().error(f'reference refused: {reason}')

    # --- inputs --------------------------------------------------------------------------

    def _now(self) -> float:
        return (self._clock.now().nanoseconds - self._origin_ns) * 1e-9

    def _take_readings(self) -> None:
        """Take the readings that arrived since the last tick, the newest last."""
        for msg, info in self._readings.take_all():
            self._on_reading(msg, info.received_ns)

    def _on_reading(self, msg: EncoderReading, received_ns: int) -> None:
        t = (received_ns - self._origin_ns) * 1e-9
        position = msg.position
        stamp = msg.header.stamp
        with self._lock:
            self._position, self._position_time = position, t
            self._position_stamp = stamp
            self._reading_ages.append(received_ns - stamp.sec * 1_000_000_000 - stamp.nanosec)
            self._loop.on_position(t, position)
            if self._started:
                return
            if math.isfinite(position):
                self._started = True
                self._start_reference(t)
                self.get_logger().info(f'first encoder reading {position:.9f} m: running')
            else:
                self._loop.latch_fault(f'encoder reading is not finite ({position})')

    def _on_pressure(self, msg: PressureReading) -> None:
        with self._lock:
            self._loop.on_pressure(self._now(), msg.pressure_difference)

    def _on_reference(self, msg: Reference) -> None:
        with self._lock:
            mode = self._reference.mode
            if mode != 'topic':
                self.get_logger().warning(
                    f'{REFERENCE_TOPIC} ignored: parameter reference is {mode!r}, not topic',
                    throttle_duration_sec=10.0)
                return
            try:
                Hold(msg.position, self._reference.stroke)
            except ValueError as exc:
                kept = f'{self._topic_value:.9f} m' if math.isfinite(self._topic_value) else 'none'
                self._refuse_reference(f'{REFERENCE_TOPIC}: {exc}; keeping {kept}')
                return
            self._topic_value = msg.position
            self._reference_error = ''
            self._loop.set_reference_value(msg.position)

    def reset_fault(self) -> tuple[bool, str]:
        """Clear a latched fault if the encoder and reference allow; return (success, text)."""
        with self._lock:
            state = self._loop.state
            if not state.fault:
                return True, 'no fault latched'
            age = self._now() - self._position_time
            timeout = self._loop.encoder_timeout
            if not self._started:
                refusal = 'no finite encoder reading yet'
            elif not math.isfinite(self._position):
                refusal = f'the newest encoder reading is not finite ({self._position})'
            elif age > timeout:
                refusal = (f'the newest encoder reading is {age * 1e3:.1f} ms old '
                           f'(timeout {timeout * 1e3:g} ms)')
            elif self._reference_error:
                refusal = f'no valid reference: {self._reference_error}'
            else:
                reason = state.fault_reason
                self._loop.reset_fault()
                self.get_logger().info(f'fault reset (was: {reason})')
                return True, f'fault cleared (was: {reason})'
        return False, f'fault kept ({state.fault_reason}): {refusal}'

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
            t = (ns - self._origin_ns) * 1e-9
            plan = self._pending
            if plan is not None:
                self._pending, self._pending_names = None, set()
                self._apply(plan, t)
            command, state = self._command_msg, self._state_msg
            state.controller = self._law_name
            loop = self._loop
            if self._started:
                if self._generator is not None:
                    loop.set_reference_value(self._generator.value(t - self._reference_origin))
                s = loop.tick(t)
                command.demand_volts = s.volts
                command.speed_rpm = s.speed_rpm
                command.speed_word = s.speed_word
                command.clamped = s.clamped
                command.threshold_raised = s.threshold_raised
                state.reference = s.reference
                state.position = s.position
                state.error = s.error
                state.gain = s.gain
                state.integral = s.integral
                state.output = s.volts
                state.fault = s.fault
                state.fault_reason = s.fault_reason
            else:
                command.demand_volts = command.speed_rpm = 0.0
                command.speed_word = 0
                command.clamped = command.threshold_raised = False
                state.reference = state.error = math.nan
                state.position = self._position
                state.gain = state.integral = state.output = 0.0
                state.fault = loop.state.fault
                state.fault_reason = loop.state.fault_reason
            stamp = now.to_msg()
            command.header.stamp = stamp
            state.header.stamp = stamp
            state.position_stamp = self._position_stamp
            self._command_pub.publish(command)
            self._state_pub.publish(state)

    # --- reports and exit ----------------------------------------------------------------

    def diagnostic_status(self) -> DiagnosticStatus:
        """Summarise the controller; the tick periods cover the time since the last call."""
        with self._lock:
            periods, self._periods = self._periods, []
            ages, self._reading_ages = self._reading_ages, []
            state = self._loop.state
            fault, reason = state.fault, state.fault_reason
            refusals = self.reference_refusals - self._reported_refusals
            self._reported_refusals = self.reference_refusals
            values = {
                'controller': self._law_name,
                'reference': self._reference.mode,
                'fault': str(fault).lower(),
                'fault_reason': reason,
                'ticks': str(self.ticks),
                'late_ticks': str(self.late_ticks),
                'reference_refusals': str(self.reference_refusals),
                'encoder_timeout [ms]': f'{self._loop.encoder_timeout * 1e3:g}',
                'scheduler': self.scheduler,
            }
            if self.tick_loop is not None:
                values['tick_thread'] = self.tick_loop.scheduling
                values['overruns'] = str(self.tick_loop.overruns)
            started, last_refusal = self._started, self._last_refusal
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
        """Stop the ticks and publish zero MotorCommands (speed word 0), waiting for the acks.

        As many zero commands as the publisher's history holds (``RELIABLE_QOS.depth``),
        so that a reader that lost samples (a starved process's full shared-memory queue)
        is repaired from a history of zeros only, and so that Fast DDS, which sends its
        heartbeat with a sample only when the history is full, asks the readers for their
        acknowledgement at once. With one zero command the acknowledgement waited for the
        periodic heartbeat (3 s by default), beyond :data:`STOP_ACK_TIMEOUT`.
        """
        self._stop_ticks()
        with self._lock:
            self._stopped = True
        for _ in range(RELIABLE_QOS.depth):
            command = MotorCommand()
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
    'ControllerNode', 'InvalidParametersError', 'ReferenceSpec', 'law_parameter_specs', 'main',
    'main_fuzzy', 'main_load_compensated', 'main_nonlinear_pi', 'main_proportional',
    'main_switched_gain',
]
