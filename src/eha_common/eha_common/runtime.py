"""Node runtime: the ``main`` every EHA node runs, and its parameter declarations.

:func:`run_node` is the life of a node process: rclpy without its signal handlers, the node
built, an executor spun until a signal, ``done`` or a ``failure``, then the node's safe
stop. :func:`declare_parameter` and :func:`accept_integer_literals` let a float parameter
take an integer literal. Exit codes and signal handling: docs/nodes.md.
"""

from __future__ import annotations

import contextlib
import inspect
import os
import signal
import sys
import threading
import traceback
from typing import TYPE_CHECKING, Any, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from .realtime import freeze_gc, set_process_fifo

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator, Sequence
    from types import FrameType

    from rclpy.clock import Clock
    from rclpy.impl.rcutils_logger import RcutilsLogger
    from rclpy.task import Future

    from .realtime import DeadlineLoop

NodeT = TypeVar('NodeT', bound=Node)

SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that stop a node."""
EXECUTORS = ('events', 'single_threaded')
"""Executor kinds: rclpy's EventsExecutor or SingleThreadedExecutor."""
SPIN_TIMEOUT = 0.1
"""Longest wait of one ``spin_once`` [s]: how late ``done`` or a ``failure`` may be seen (a
signal wakes the executor at once)."""
WAKE_DELAY = 5e-4
"""Period of the one-shot timer that ends the executor's wait after a signal [s]."""
SWITCH_INTERVAL = 1e-4
"""Interpreter switch interval of a process with a 1 kHz thread [s] (default 5 ms)."""

StartError = tuple[tuple[type[Exception], ...], int, str]
"""How an error building the node ends ``main``: (exception types, exit code, log prefix)."""
INVALID_PARAMETER: tuple[StartError, ...] = (((ParameterException,), 2, 'invalid parameter'),)
"""The start-up error every node has: a bad parameter exits 2."""


def descriptor(
    description: str,
    floating: tuple[float, float] | None = None,
    integer: tuple[int, int] | None = None,
    *,
    read_only: bool = False,
) -> ParameterDescriptor:
    """Describe a parameter, with an optional floating-point or integer range."""
    result = ParameterDescriptor(description=description, read_only=read_only)
    if floating is not None:
        result.floating_point_range = [
            FloatingPointRange(from_value=floating[0], to_value=floating[1], step=0.0)
        ]
    if integer is not None:
        result.integer_range = [IntegerRange(from_value=integer[0], to_value=integer[1], step=1)]
    return result


def declare_parameter(node: Node, name: str, default: Any,
                      parameter_descriptor: ParameterDescriptor | None = None) -> Parameter:
    """``node.declare_parameter``, with an integer override taken for a float parameter.

    ROS types ``-p kp:=585`` as an integer, which a parameter declared with a float default
    refuses; here such an override becomes the float before the declaration. Run-time
    changes: :func:`accept_integer_literals`.
    """
    if isinstance(default, float):
        overrides = node._parameter_overrides  # noqa: SLF001 (rclpy has no public setter)
        override = overrides.get(name)
        if override is not None and override.type_ is Parameter.Type.INTEGER:
            overrides[name] = Parameter(name, value=float(override.value))
    return node.declare_parameter(name, default, parameter_descriptor)


def accept_integer_literals(
    node: Node,
    then: Callable[[list[Parameter]], list[Parameter]] | None = None,
) -> None:
    """Make set_parameters take an integer for a parameter declared as a float.

    Registers the node's pre-set-parameters callback: rclpy concatenates the lists that
    several such callbacks return, so a node with its own passes it as ``then``, which
    sees the converted parameters.
    """
    def convert(parameters: list[Parameter]) -> list[Parameter]:
        converted = [
            Parameter(p.name, value=float(p.value))
            if p.type_ is Parameter.Type.INTEGER and node.has_parameter(p.name)
            and node.get_parameter(p.name).type_ is Parameter.Type.DOUBLE
            else p
            for p in parameters
        ]
        return converted if then is None else then(converted)

    node.add_pre_set_parameters_callback(convert)


def diagnostics_array(clock: Clock, status: DiagnosticStatus) -> DiagnosticArray:
    """Return the ``/diagnostics`` message of a node: ``status`` alone, stamped now."""
    array = DiagnosticArray()
    array.header.stamp = clock.now().to_msg()
    array.status = [status]
    return array


def make_executor(kind: str) -> Executor:
    """Return a new executor of ``kind`` (one of EXECUTORS)."""
    return EventsExecutor() if kind == 'events' else SingleThreadedExecutor()


def tune_for_loop(loop: DeadlineLoop | None, gc_freeze: bool, logger: RcutilsLogger) -> None:
    """Prepare the process of a 1 kHz ``loop``: switch interval, thread priorities, gc.freeze.

    With a loop, the interpreter's switch interval becomes SWITCH_INTERVAL and, under a
    real-time priority, the process's other threads (executor, middleware: they feed the
    loop) run SCHED_FIFO one priority lower. ``gc_freeze`` moves the start-up objects out
    of the garbage collector.
    """
    if loop is not None:
        sys.setswitchinterval(SWITCH_INTERVAL)
        priority = loop.settings.priority
        if priority:
            others = set_process_fifo(max(priority - 1, 1), (loop.native_id,))
            logger.info(f'other threads: {others}')
    if gc_freeze:
        logger.info(f'gc.freeze: {freeze_gc()} objects of the start-up frozen')


def future_failure(future: Future, text: str) -> str | None:
    """Return ``text: result`` once ``future`` is done, else None."""
    return f'{text}: {future.result()}' if future.done() else None


def loop_failure(loop: DeadlineLoop | None, what: str) -> str | None:
    """Return ``what failed: error`` once ``loop``'s thread has failed, else None."""
    if loop is None or loop.error is None:
        return None
    return f'{what} failed: {loop.error!r}'


def warm_caller_lookup() -> None:
    """Fill the module cache that every rclpy log call walks; the first walk is the slow one.

    rclpy's logger finds its caller with ``inspect.getframeinfo``, whose ``getmodule``
    resolves the path of every module in ``sys.modules`` once: 0.1 to 0.3 s in a node
    process, holding the interpreter lock. Done by the first log call of a node, after its
    1 kHz thread had started, it stalled that thread (the controller's start-up log, seen
    with py-spy); done here, before the node is made, later log calls cost about 1-2 ms.
    """
    inspect.getframeinfo(inspect.currentframe())


def _ignore_signals() -> None:
    for signum in SIGNALS:
        signal.signal(signum, signal.SIG_IGN)


@contextlib.contextmanager
def _woken_by_signals(node: Node) -> Iterator[None]:
    """End the executor's wait the moment a signal arrives, for the time of the ``with`` block.

    A Python signal handler runs, and ``spin_once`` returns, only when the executor's wait
    ends: up to ``SPIN_TIMEOUT`` after the signal. The interpreter's C handler writes to
    the wakeup fd at once; a thread blocked on it starts a stopped one-shot timer of
    ``node``, whose callback ends the wait (``Executor.wake`` does not, and the
    EventsExecutor has no guard conditions).
    """
    wake = node.create_timer(WAKE_DELAY, lambda: wake.cancel())
    wake.cancel()
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    previous = signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)

    def relay() -> None:
        while os.read(read_fd, 64):  # b'' once the write end is closed
            wake.reset()

    thread = threading.Thread(target=relay, name='signal-wake', daemon=True)
    thread.start()
    try:
        yield
    finally:
        signal.set_wakeup_fd(previous)
        os.close(write_fd)
        thread.join()
        os.close(read_fd)
        node.destroy_timer(wake)


def _never_done(node: Node) -> bool:
    return False


def _no_failure(node: Node) -> str | None:
    return None


def run_node(
    name: str,
    argv: Sequence[str] | None,
    make: Callable[[], NodeT],
    *,
    executor: str | Callable[[NodeT], str] = 'single_threaded',
    prepare: Callable[[NodeT, RcutilsLogger], None] | None = None,
    done: Callable[[NodeT], bool] = _never_done,
    failure: Callable[[NodeT], str | None] = _no_failure,
    finish: Callable[[NodeT], None] | None = None,
    start_errors: Sequence[StartError] = INVALID_PARAMETER,
    switch_interval: float | None = None,
) -> int:
    """Run a node process until a signal, ``done`` or a ``failure``; return the exit code.

    Args:
        name: Logger name of ``main``.
        argv: Command line (None: ``sys.argv``), ROS arguments included.
        make: Builds the node (after ``rclpy.init``).
        executor: Kind of executor (EXECUTORS), or a function of the node returning it.
        prepare: Called with the node and logger once its executor holds it.
        done: True when the node has finished its work (exit 0).
        failure: Why the node cannot go on (logged, exit 1), None while it can; asked
            again after the node's stop, so a failure of the stop, or one a signal came
            before, still exits 1.
        finish: The node's safe stop, before ``destroy_node`` (signals ignored from then
            until the process ends: launch may forward a second SIGINT).
        start_errors: How an error of ``make`` ends, the first match wins (after a
            signal every error is the requested stop).
        switch_interval: Interpreter switch interval [s] for the whole run, None: unchanged.

    """
    stop: list[int] = []

    def interrupt(signum: int, frame: FrameType | None) -> None:
        _ignore_signals()
        stop.append(signum)
        raise KeyboardInterrupt

    def request_stop(signum: int, frame: FrameType | None) -> None:
        _ignore_signals()
        stop.append(signum)

    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    for signum in SIGNALS:
        signal.signal(signum, interrupt)
    previous_switch_interval = sys.getswitchinterval()
    if switch_interval is not None:
        sys.setswitchinterval(switch_interval)
    logger = rclpy.logging.get_logger(name)
    warm_caller_lookup()
    node = None
    code = 0
    try:
        try:
            node = make()
        except Exception as exc:
            for types, code, prefix in () if stop else start_errors:
                if isinstance(exc, types):
                    logger.error(f'{prefix}: {exc}')
                    return code
            raise
        spinner = make_executor(executor if isinstance(executor, str) else executor(node))
        spinner.add_node(node)
        if prepare is not None:
            prepare(node, logger)
        for signum in SIGNALS:
            signal.signal(signum, request_stop)
        with _woken_by_signals(node):
            while not stop and not done(node) and (reason := failure(node)) is None:
                spinner.spin_once(timeout_sec=SPIN_TIMEOUT)
        if reason is not None:
            logger.error(reason)
            code = 1
    except KeyboardInterrupt:
        pass
    except Exception:  # reported; the finally block still stops the node safely
        if not stop:
            logger.fatal(f'unexpected error:\n{traceback.format_exc()}')
            code = 1
    finally:
        _ignore_signals()
        if node is not None:
            if finish is not None:
                finish(node)
            node.destroy_node()
        rclpy.try_shutdown()
        sys.setswitchinterval(previous_switch_interval)
    # A failure of the stop itself (the bag's last write), or one a signal came before.
    if code == 0 and node is not None and (reason := failure(node)) is not None:
        logger.error(reason)
        code = 1
    return code


__all__ = [
    'EXECUTORS', 'INVALID_PARAMETER', 'SIGNALS', 'SPIN_TIMEOUT', 'SWITCH_INTERVAL', 'StartError',
    'accept_integer_literals', 'declare_parameter', 'descriptor', 'diagnostics_array',
    'future_failure', 'loop_failure', 'make_executor', 'run_node', 'tune_for_loop',
    'warm_caller_lookup',
]
