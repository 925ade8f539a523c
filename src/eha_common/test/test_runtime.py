"""The shared node main (eha_common.runtime): exit codes, signals, safe stop."""

import os
import signal
import subprocess
import sys
import threading
import time

import pytest
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from eha_common import runtime
from eha_common.runtime import (
    EXECUTORS,
    INVALID_PARAMETER,
    accept_integer_literals,
    declare_parameter,
    descriptor,
    diagnostics_array,
    loop_failure,
    run_node,
)
from eha_common.testing import domain_id

ARGV = ['probe']


@pytest.fixture(autouse=True)
def domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id()))


@pytest.fixture(autouse=True)
def pytest_signal_handlers():
    """run_node leaves SIGINT and SIGTERM ignored for good; give pytest its own back."""
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for signum, handler in handlers.items():
        signal.signal(signum, handler)


class Probe(Node):
    """A node whose timer runs ``action``; it records what main does to it."""

    def __init__(self, events, action=None):
        super().__init__('probe')
        self.events = events
        self.ticks = 0
        self.action = action
        self.create_timer(0.001, self._tick)
        events.append('made')

    def _tick(self):
        self.ticks += 1
        if self.action is not None:
            self.action(self)

    def finish(self):
        # A second signal during the safe stop must not cut it short.
        os.kill(os.getpid(), signal.SIGINT)
        self.events.append(('finish', signal.getsignal(signal.SIGINT) is signal.SIG_IGN))

    def destroy_node(self):
        self.events.append('destroyed')
        super().destroy_node()


def run(events, action=None, **kwargs):
    kwargs.setdefault('finish', Probe.finish)
    return run_node('probe', ARGV, lambda: Probe(events, action), **kwargs)


def send(signum):
    def action(node):
        if node.ticks == 3:
            os.kill(os.getpid(), signum)
    return action


def test_descriptor_carries_the_description_ranges_and_read_only():
    d = descriptor('gain [V/m]', (0.0, 2.5), read_only=True)
    assert (d.description, d.read_only) == ('gain [V/m]', True)
    ranges = d.floating_point_range
    assert [(r.from_value, r.to_value, r.step) for r in ranges] == [(0.0, 2.5, 0.0)]
    assert list(d.integer_range) == []
    d = descriptor('priority', integer=(0, 99))
    assert not d.read_only
    assert [(r.from_value, r.to_value, r.step) for r in d.integer_range] == [(0, 99, 1)]
    assert list(d.floating_point_range) == []


@pytest.mark.parametrize('kind', EXECUTORS)
@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_spinning_stops_safely_and_exits_0(kind, signum):
    interval = sys.getswitchinterval()
    events = []
    assert run(events, send(signum), executor=kind, switch_interval=1e-4) == 0
    assert events == ['made', ('finish', True), 'destroyed']
    # Still ignored after main: launch forwards a second SIGINT to a node already stopping.
    assert all(signal.getsignal(s) is signal.SIG_IGN for s in (signal.SIGINT, signal.SIGTERM))
    assert sys.getswitchinterval() == interval


@pytest.mark.parametrize('kind', EXECUTORS)
def test_a_signal_wakes_an_idle_executor_at_once(kind, monkeypatch):
    """A node with nothing to wake its executor still stops on the signal, not the timeout."""
    monkeypatch.setattr(runtime, 'SPIN_TIMEOUT', 60.0)
    sent = []

    def signal_later():
        time.sleep(0.5)
        sent.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=signal_later, daemon=True).start()
    assert run_node('probe', ARGV, lambda: Node('idle_probe'), executor=kind) == 0
    assert time.monotonic() - sent[0] < 10.0  # 60 s, SPIN_TIMEOUT, without the wakeup


SECOND_SIGNAL_CHILD = """
import os, signal, sys, time
from rclpy.node import Node
from eha_common.runtime import run_node

class Probe(Node):
    def __init__(self):
        super().__init__('probe')
        self.create_timer(0.01, lambda: os.kill(os.getpid(), signal.SIGINT))

code = run_node('probe', ['probe'], Probe)
os.kill(os.getpid(), signal.SIGINT)  # the second SIGINT, after main has returned
time.sleep(0.2)
sys.exit(code)
"""


def test_a_second_sigint_after_the_stop_does_not_kill_the_process():
    # A restored Python handler would make the second SIGINT raise KeyboardInterrupt at exit
    # KeyboardInterrupt at exit (a traceback; status -2 under launch).
    done = subprocess.run([sys.executable, '-c', SECOND_SIGNAL_CHILD], capture_output=True,
                          text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    assert 'Traceback' not in done.stderr
    assert 'KeyboardInterrupt' not in done.stderr


def test_float_parameters_take_integer_literals_at_start_and_at_run_time():
    rclpy.init(args=['probe', '--ros-args', '-p', 'gain:=585', '-p', 'count:=3'])
    try:
        node = Node('probe')
        seen = []
        accept_integer_literals(node, lambda parameters: seen.append(parameters) or parameters)
        gain = declare_parameter(node, 'gain', 1.0, descriptor('gain', (0.0, 1000.0)))
        count = declare_parameter(node, 'count', 1, descriptor('count', integer=(0, 9)))
        assert (gain.value, gain.type_) == (585.0, Parameter.Type.DOUBLE)
        assert (count.value, count.type_) == (3, Parameter.Type.INTEGER)
        (result,) = node.set_parameters([Parameter('gain', value=600)])
        assert result.successful, result.reason
        assert node.get_parameter('gain').value == 600.0
        assert seen[-1][0].type_ is Parameter.Type.DOUBLE  # ``then`` sees the float
        # An integer parameter is not turned into a float, and ranges still apply.
        (result,) = node.set_parameters([Parameter('count', value=4)])
        assert result.successful and node.get_parameter('count').value == 4
        (result,) = node.set_parameters([Parameter('gain', value=2000)])
        assert not result.successful
        assert node.get_parameter('gain').value == 600.0
        node.destroy_node()
    finally:
        rclpy.shutdown()


def test_a_signal_while_the_node_is_made_exits_0_without_a_node():
    events = []

    def make():
        os.kill(os.getpid(), signal.SIGTERM)
        return Probe(events)

    assert run_node('probe', ARGV, make) == 0
    assert events == []


def test_an_exception_after_a_signal_is_the_requested_stop(capfd):
    # The signal's KeyboardInterrupt may surface inside rclpy's native code as another error.
    def make():
        try:
            os.kill(os.getpid(), signal.SIGINT)
        except KeyboardInterrupt as exc:
            raise RuntimeError('interrupted in native code') from exc

    errors = (*INVALID_PARAMETER, ((RuntimeError,), 1, 'cannot start'))
    assert run_node('probe', ARGV, make, start_errors=errors) == 0
    assert 'cannot start' not in capfd.readouterr().err


def test_a_bad_parameter_exits_2_with_the_reason_and_no_traceback(capfd):
    def make():
        raise ParameterException('gain must be positive', 'gain')

    assert run_node('probe', ARGV, make) == 2
    err = capfd.readouterr().err
    assert 'invalid parameter: ' in err
    assert 'must be positive' in err
    assert 'Traceback' not in err


def test_start_errors_map_in_order_and_others_are_unexpected(capfd):
    errors = (((FileNotFoundError,), 3, 'no device'), ((OSError,), 1, 'cannot open'))

    def raising(exc):
        def make():
            raise exc
        return make

    assert run_node('probe', ARGV, raising(FileNotFoundError('/dev/port')),
                    start_errors=errors) == 3
    assert 'no device: /dev/port' in capfd.readouterr().err
    assert run_node('probe', ARGV, raising(PermissionError('/dev/port')),
                    start_errors=errors) == 1
    assert 'cannot open: /dev/port' in capfd.readouterr().err
    assert run_node('probe', ARGV, raising(ParameterException('bad gain', 'gain')),
                    start_errors=errors) == 1  # not mapped: unexpected
    err = capfd.readouterr().err
    assert 'unexpected error' in err
    assert 'Traceback' in err


def test_done_exits_0_and_failure_exits_1_with_the_reason(capfd):
    events = []
    assert run(events, done=lambda node: node.ticks >= 5) == 0
    assert events == ['made', ('finish', True), 'destroyed']
    events = []
    assert run(events, failure=lambda node: 'thread failed: boom' if node.ticks >= 5 else None,
               executor='events') == 1
    assert events == ['made', ('finish', True), 'destroyed']
    assert 'thread failed: boom' in capfd.readouterr().err


def test_a_failure_of_the_stop_itself_exits_1_after_a_signal(capfd):
    """A signal ends the run; a failure the node's stop meets (the last write) still counts."""
    events = []
    assert run(events, send(signal.SIGINT),
               failure=lambda node: 'bag write failed' if 'destroyed' in events else None) == 1
    assert events == ['made', ('finish', True), 'destroyed']
    assert capfd.readouterr().err.count('bag write failed') == 1


@pytest.mark.parametrize('kind', EXECUTORS)
def test_an_exception_in_a_callback_still_stops_safely_and_exits_1(kind, capfd):
    def broken(node):
        if node.ticks == 3:
            raise RuntimeError('status failed')

    events = []
    assert run(events, broken, executor=kind) == 1
    assert events == ['made', ('finish', True), 'destroyed']
    err = capfd.readouterr().err
    assert 'unexpected error' in err
    assert 'RuntimeError: status failed' in err


def test_prepare_sees_the_node_and_its_failure_still_stops_with_signals_ignored():
    events = []
    seen = []

    def prepare(node, logger):
        seen.append(node.get_name())
        raise RuntimeError('cannot prepare')

    assert run(events, prepare=prepare,
               executor=lambda node: 'events' if isinstance(node, Probe) else 'none') == 1
    assert seen == ['probe']
    assert events == ['made', ('finish', True), 'destroyed']


def test_loop_failure_reports_the_threads_error():
    class Loop:
        error = None

    loop = Loop()
    assert loop_failure(None, 'tick thread') is None
    assert loop_failure(loop, 'tick thread') is None
    loop.error = OSError(5, 'I/O error')
    assert loop_failure(loop, 'tick thread') == "tick thread failed: OSError(5, 'I/O error')"


def test_diagnostics_array_holds_the_status_stamped_now():
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.clock import Clock, ClockType
    from rclpy.time import Time

    clock = Clock(clock_type=ClockType.SYSTEM_TIME)
    status = DiagnosticStatus(name='probe', message='ok')
    before = clock.now().nanoseconds
    array = diagnostics_array(clock, status)
    stamp = Time.from_msg(array.header.stamp, clock_type=ClockType.SYSTEM_TIME).nanoseconds
    assert before <= stamp <= clock.now().nanoseconds
    assert list(array.status) == [status]


WARM_CHILD = """
import inspect, sys
import numpy, rclpy.node  # a node's imports
from eha_common.runtime import warm_caller_lookup
warm_caller_lookup()
print(sum(1 for name, module in list(sys.modules.items())
          if inspect.ismodule(module) and getattr(module, '__file__', None)
          and inspect._filesbymodname.get(name) != module.__file__))
"""


def test_warm_caller_lookup_resolves_every_loaded_module_for_rclpys_logger():
    # rclpy's logger calls inspect.getframeinfo, whose first call in a process resolves the
    # file of every loaded module (0.1-0.3 s): after the warm-up none is left for a node's
    # first log call. A fresh process: this one's cache is pytest's.
    done = subprocess.run([sys.executable, '-c', WARM_CHILD], capture_output=True, text=True,
                          timeout=60, check=True)
    assert done.stdout.split() == ['0']
