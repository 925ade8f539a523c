"""Amplifier node over a real pty against the SMT-BD1 emulator (eha_sim).

The expected command sequences are appendix B's files as the thesis prints them
(initiate.txt read columnwise, manual.txt, stop.txt, disconnect.txt) and
mdlTerminate's 0 rpm; the wire bound is 9600 bit/s 8N1.
"""

import itertools
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
import serial
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.time import Time
from std_msgs.msg import String

from eha_amplifier import amplifier_node
from eha_amplifier.amplifier_node import AmplifierNode
from eha_amplifier.emulator import AmplifierMode, PtyServer, SMTBD1Emulator
from eha_amplifier.link import SerialLink
from eha_amplifier.protocol import volts_to_speed_word
from eha_common import testing
from eha_common.topics import LATCHED_QOS
from eha_msgs.msg import AmplifierStatus, MotorCommand

BYTE = 10 / 9600  # 8N1 at 9600 bit/s
FRAME_AND_PROMPT = 8 * BYTE  # 'CVxxxx\r' and ':'
INITIATE = (
    'AD0000 AD ID ME SS NP PM CL AF FC BP KP KI FI KE KV IN IM TL VL RC ZN ZP ZW VE HW SS '
    'MS MA MS1 MS SS VL TL SS IM IN RC SS SS ER SS AR SS'
).split()
MANUAL = ['SS', 'MS', 'DI', 'MA', 'SS']
STOP = ['CV0000', 'SS', 'AR', 'SS']  # mdlTerminate's 0 rpm, then stop.txt
DISCONNECT = ['MS', 'SS', 'MS0']
CONFIG = Path(__file__).resolve().parents[1] / 'config/amplifier.yaml'
# A loaded test machine can hold a prompt back longer than the 0.1 s default; the exact
# command sequences asserted below assume no resend, so tests allow 0.5 s unless they test
# the timeout itself.
PROMPT_TIMEOUT = 0.5


def wire(commands):
    return b''.join(command.encode() + b'\r' for command in commands)


@pytest.fixture
def server():
    pty_server = PtyServer(SMTBD1Emulator())
    yield pty_server
    pty_server.close()


def texts(server):
    with server.lock:
        return [c.text for c in server.emulator.commands]


def received(server):
    with server.lock:
        return bytes(server.emulator.received)


def command(volts):
    return MotorCommand(demand_volts=volts)


class Harness:
    """The node under test and a probe node, spun by one executor in the test's thread."""

    def __init__(self, context, **parameters):
        parameters.setdefault('prompt_timeout', PROMPT_TIMEOUT)
        overrides = [Parameter(name, value=value) for name, value in parameters.items()]
        self.node = AmplifierNode(context=context, parameter_overrides=overrides)
        self.probe = rclpy.create_node('amplifier_probe', context=context)
        self.statuses = []
        self.diagnostics = []
        self.probe.create_subscription(
            AmplifierStatus, '/eha/amplifier/status', self.statuses.append, 10)
        self.probe.create_subscription(
            DiagnosticArray, '/diagnostics', self.diagnostics.append, 10)
        self.commands = self.probe.create_publisher(MotorCommand, '/eha/motor_command', 10)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        self.published = []  # (time.monotonic(), the word of its volts, serial_cstm's way)

    def spin_until(self, predicate, timeout=5.0):
        return testing.spin_until(self.executor, predicate, timeout, step=0.002)

    def spin_for(self, seconds):
        testing.spin_for(self.executor, seconds, step=0.002)

    def publish(self, msg):
        self.commands.publish(msg)
        self.published.append((time.monotonic(), volts_to_speed_word(msg.demand_volts)))

    def publish_at_1khz(self, seconds, volts_of):
        """Publish command(volts_of(k)) every millisecond from a probe timer."""
        count = [0]

        def tick():
            self.publish(command(volts_of(count[0])))
            count[0] += 1

        timer = self.probe.create_timer(0.001, tick)
        self.spin_for(seconds)
        self.probe.destroy_timer(timer)
        return count[0]

    def start(self):
        assert self.spin_until(lambda: self.node.lifecycle_state == 'active', 5.0)
        assert self.spin_until(lambda: self.commands.get_subscription_count() > 0)

    def status_where(self, predicate, timeout=5.0, since=0):
        """Return the first status from index ``since`` on that satisfies ``predicate``."""
        found = []

        def match():
            found.extend(s for s in self.statuses[since:] if predicate(s))
            return bool(found)

        assert self.spin_until(match, timeout), [s.state for s in self.statuses[-3:]]
        return found[0]

    def diagnostic_where(self, predicate, timeout=5.0):
        def matches():
            return [s for a in self.diagnostics for s in a.status if predicate(s)]

        assert self.spin_until(matches, timeout)
        return matches()[0]

    def close(self):
        self.node.finish()
        self.executor.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()


@pytest.fixture
def harness(context):
    made = []

    def make(**parameters):
        made.append(Harness(context, **parameters))
        return made[-1]

    yield make
    for h in made:
        h.close()


def port_is_free(path):
    try:
        serial.Serial(path, exclusive=True).close()
    except serial.SerialException:
        return False
    return True


def test_autostart_waits_for_sim_port_then_sends_init_command_by_command(server, harness):
    h = harness()  # port '' : the sim graph
    h.spin_for(0.2)
    assert h.node.lifecycle_state == 'unconfigured'
    assert received(server) == b''
    assert h.diagnostic_where(lambda s: 'waiting' in s.message).level == DiagnosticStatus.WARN
    h.probe.create_publisher(String, '/eha/sim/serial_port', LATCHED_QOS).publish(
        String(data=server.path))
    h.start()
    assert received(server) == wire(INITIATE + MANUAL)
    assert all(c.accepted for c in server.emulator.commands)
    assert server.emulator.overruns == 0  # each command waited for its prompt
    assert server.emulator.mode is AmplifierMode.MANUAL and server.emulator.enabled
    status = h.status_where(lambda s: s.state == 'active')
    assert status.port == server.path
    assert status.last_error == ''


def test_1khz_commands_reach_the_wire_byte_for_byte_newest_first(server, harness):
    h = harness(port=server.path, watchdog_time=0.5)
    h.start()
    h.status_where(lambda s: s.state == 'active')
    mark, reports = len(received(server)), len(h.statuses)
    start = time.monotonic()
    # A ramp through zero: positive and (ones' complement) negative words.
    sent = h.publish_at_1khz(0.4, lambda k: -1.0 + 0.005 * k)
    elapsed = time.monotonic() - start
    words = [word for _, word in h.published]
    assert len(words) == sent
    assert h.spin_until(lambda: server.emulator.speed_word == words[-1])
    final = h.status_where(lambda s: s.command_rate == 0, since=len(h.statuses))
    wire_bytes = received(server)[mark:]
    frames = re.findall(rb'CV([0-9A-F]{4})\r', wire_bytes)
    assert b''.join(b'CV' + f + b'\r' for f in frames) == wire_bytes  # nothing else was sent
    indices = [words.index(int(f, 16)) for f in frames]
    assert indices == sorted(set(indices))  # never an older demand after a newer one
    assert indices[-1] == len(words) - 1  # the newest demand went out last
    assert any(words[i] & 0x8000 for i in indices)
    assert len(frames) <= elapsed / FRAME_AND_PROMPT + 2  # one frame in flight at 9600 baud
    assert len(frames) < sent / 3  # most demands were superseded, not queued
    assert server.emulator.overruns == 0
    assert final.frames_sent == len(frames)
    assert final.prompt_timeouts == 0
    assert final.last_word == words[-1]
    # command_rate is the frames of the report period over that period: rate times period
    # counts the period's frames. The node times the period on the steady clock, the stamps
    # are ROS (wall-clock) time, which a time daemon may slew against it (this machine:
    # 0.5 %), hence the 2 %.
    window = h.statuses[reports - 1:h.statuses.index(final) + 1]
    stamps = [Time.from_msg(s.header.stamp).nanoseconds * 1e-9 for s in window]
    periods = [t1 - t0 for t0, t1 in itertools.pairwise(stamps)]
    counts = [s.command_rate * period for s, period in zip(window[1:], periods, strict=True)]
    frames_per_report = [b.frames_sent - a.frames_sent for a, b in itertools.pairwise(window)]
    assert sum(frames_per_report) == len(frames)
    assert counts == pytest.approx(frames_per_report, rel=0.02, abs=0.05)
    assert all(c <= p / FRAME_AND_PROMPT + 1 for c, p in zip(counts, periods, strict=True))
    during = [s for s in window if s.command_rate > 0]
    assert all(0.0 <= s.command_to_wire_latency < 0.05 for s in during)
    rates = [s.command_rate for s in during[1:-1]]
    latencies = [s.command_to_wire_latency for s in during]
    print(f'\nstatus command_rate {min(rates):.1f}..{max(rates):.1f} Hz, latency '
          f'{min(latencies) * 1e3:.2f}..{max(latencies) * 1e3:.2f} ms, '
          f'{len(frames)} frames for {sent} demands in {elapsed:.3f} s')


def test_watchdog_sends_cv0000_20ms_after_the_last_demand(server, harness, capfd):
    h = harness(port=server.path)  # watchdog_time 20 ms
    h.start()
    h.publish_at_1khz(0.15, lambda k: 0.25)  # 100 rpm, CV0333
    last_publish = h.published[-1][0]

    def commands_after():
        with server.lock:
            return [c for c in server.emulator.commands if c.time > last_publish]

    # (A starved publisher may have let the watchdog trip before; only this one counts.)
    assert h.spin_until(lambda: 'CV0000' in [c.text for c in commands_after()])
    later = commands_after()
    assert [c.text for c in later if c.text == 'CV0000'] == ['CV0000']
    zero = next(c for c in later if c.text == 'CV0000')
    # Not before the watchdog time plus the frame's own wire time; then promptly.
    assert zero.time - last_publish >= 0.020 + 7 * BYTE
    assert zero.time - last_publish < 0.020 + 0.1
    print(f'\nwatchdog: CV0000 complete {(zero.time - last_publish) * 1e3:.1f} ms after the '
          'last demand')
    assert h.spin_until(lambda: server.speed_rpm() == 0.0)
    # The trip is a fault of the graph: status fault, said at ERROR, until demands return.
    since = len(h.statuses)
    tripped = h.status_where(lambda s: s.last_word == 0 and s.state == 'fault', since=since)
    assert tripped.errors == 0  # the link itself is fine
    trips = h.diagnostic_where(lambda s: any(v.key == 'watchdog_trips' for v in s.values))
    assert int(next(v.value for v in trips.values if v.key == 'watchdog_trips')) >= 1
    h.publish(command(0.25))
    assert h.status_where(lambda s: s.state == 'active', since=len(h.statuses)).last_word
    err = capfd.readouterr().err
    assert '[ERROR]' in err and 'watchdog: no /eha/motor_command for 20 ms, CV0000 sent' in err
    assert '/eha/motor_command back: following the demands again' in err


@pytest.mark.parametrize(('encoding', 'word'), [
    ('ones_complement', 0xFCCC), ('twos_complement', 0xFCCD)])
def test_the_volts_are_encoded_under_the_nodes_negative_encoding(server, harness, encoding,
                                                                 word):
    # -100 rpm (-0.25 V): serial_cstm's ones' complement 0xFCCC, the two's complement 0xFCCD.
    h = harness(port=server.path, watchdog_time=5.0, negative_encoding=encoding)
    h.start()
    h.publish(command(-0.25))
    assert h.spin_until(lambda: server.emulator.speed_word == word)
    assert h.status_where(lambda s: s.last_word == word).state == 'active'


def test_a_demand_that_is_not_a_number_sends_0_rpm(server, harness, capfd):
    h = harness(port=server.path, watchdog_time=5.0)
    h.start()
    h.publish(command(0.25))
    assert h.spin_until(lambda: server.emulator.speed_word == 0x0333)
    h.commands.publish(command(math.nan))
    assert h.spin_until(lambda: server.emulator.speed_word == 0x0000)
    assert h.status_where(lambda s: s.last_word == 0, since=len(h.statuses)).state == 'active'
    assert 'demand_volts is not a number; sending 0 rpm' in capfd.readouterr().err


def test_deactivate_sends_zero_cleanup_stops_and_disconnects(server, harness):
    h = harness(port=server.path, watchdog_time=5.0)
    h.start()
    h.publish(command(0.25))
    assert h.spin_until(lambda: server.emulator.speed_word == 0x0333)
    assert h.node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
    assert h.spin_until(lambda: texts(server)[-1] == 'CV0000')
    assert h.spin_until(lambda: server.speed_rpm() == 0.0)
    count = len(texts(server))
    h.publish(command(0.5))
    h.spin_for(0.1)
    assert len(texts(server)) == count  # inactive: commands are not followed
    assert h.status_where(lambda s: s.state == 'inactive').last_word == 0
    assert h.node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
    assert texts(server)[count:] == STOP + DISCONNECT
    assert server.emulator.mode is AmplifierMode.DISCONNECTED
    assert port_is_free(server.path)
    # configure again: the init sequence once more
    assert h.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert texts(server)[count + 7:] == INITIATE + MANUAL


def test_busy_port_fails_configure_with_a_clear_error(server, harness):
    holder = serial.Serial(server.path, exclusive=True)
    h = harness(port=server.path, autostart=False)
    assert h.node.trigger_configure() == TransitionCallbackReturn.FAILURE
    assert h.node.lifecycle_state == 'unconfigured'
    status = h.status_where(lambda s: 'in use' in s.last_error)
    assert status.state == 'unconfigured'
    assert h.diagnostic_where(lambda s: 'in use' in s.message).level == DiagnosticStatus.ERROR
    holder.close()
    assert h.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert h.status_where(lambda s: s.state == 'inactive').last_error == ''


def run_node(*arguments, timeout=20.0):
    env = dict(os.environ, ROS_DOMAIN_ID=str(testing.domain_id()))
    return subprocess.run(
        [sys.executable, '-m', 'eha_amplifier.amplifier_node', '--ros-args', *arguments],
        env=env, capture_output=True, text=True, timeout=timeout, check=False)


def test_missing_port_exits_nonzero_with_a_clear_message(tmp_path):
    result = run_node('-p', f'port:={tmp_path / "ttyS99"}')
    assert result.returncode == 1
    assert f'serial port {tmp_path / "ttyS99"} does not exist' in result.stderr
    assert 'Traceback' not in result.stderr


def assert_fault_reported(h, server, fault):
    status = h.status_where(lambda s: s.state == 'fault')
    assert f'link fault {fault}' in status.last_error
    assert status.errors >= 1
    diagnostic = h.diagnostic_where(lambda s: s.level == DiagnosticStatus.ERROR)
    assert f'link fault {fault}' in diagnostic.message
    assert h.node.lifecycle_state == 'unconfigured'
    # No reopen loop, no crash: the node keeps reporting and sends nothing more.
    before, reports = received(server), len(h.statuses)
    h.spin_for(0.3)
    assert received(server) == before
    assert len(h.statuses) > reports
    assert h.statuses[-1].state == 'fault'
    assert h.node.lifecycle_state == 'unconfigured'


def test_no_prompt_fault_stops_motor_and_reports(server, harness):
    h = harness(port=server.path, prompt_timeout=0.1, max_retries=1, watchdog_time=5.0)
    h.start()
    h.publish(command(0.25))
    assert h.spin_until(lambda: server.emulator.speed_word == 0x0333)
    h.spin_for(0.05)  # the prompt of CV0333 is out
    mark = len(received(server))
    with server.lock:
        server.emulator.silent = True
    h.publish(command(0.025))  # 10 rpm, CV0052
    assert_fault_reported(h, server, 'no_prompt')
    # the frame, one resend, then CV0000 and stop.txt, each once
    assert received(server)[mark:] == wire(['CV0052'] * 2 + STOP)
    assert port_is_free(server.path)


def test_no_prompt_during_init_is_a_fault_not_an_exit(server, harness):
    with server.lock:
        server.emulator.silent = True
    h = harness(port=server.path, prompt_timeout=0.02, max_retries=0)
    assert_fault_reported(h, server, 'no_prompt')
    assert received(server) == wire(['AD0000'] + STOP)
    assert not h.node.startup_failure.done()


def test_disconnect_mid_run_is_a_fault(harness):
    pty_server = PtyServer(SMTBD1Emulator())
    try:
        h = harness(port=pty_server.path, watchdog_time=5.0)
        h.start()
        h.publish(command(0.25))
        assert h.spin_until(lambda: pty_server.emulator.speed_word == 0x0333)
    finally:
        pty_server.close()
    status = h.status_where(lambda s: s.state == 'fault')
    assert 'link fault disconnect' in status.last_error
    reports = len(h.statuses)
    h.spin_for(0.3)
    assert len(h.statuses) > reports and h.statuses[-1].state == 'fault'
    assert h.node.lifecycle_state == 'unconfigured'


@pytest.mark.parametrize('deactivate', [False, True], ids=['active', 'inactive'])
def test_garbage_fault_stops_motor_and_reports(server, harness, deactivate):
    h = harness(port=server.path, watchdog_time=5.0)
    h.start()
    h.publish(command(0.25))
    assert h.spin_until(lambda: server.emulator.speed_word == 0x0333)
    if deactivate:
        assert h.node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        assert h.spin_until(lambda: texts(server)[-1] == 'CV0000')
    count = len(texts(server))
    server.inject_output(b'\x00\xff')
    assert_fault_reported(h, server, 'garbage')
    assert texts(server)[count:] == STOP
    assert h.spin_until(lambda: server.speed_rpm() == 0.0)
    assert not server.emulator.enabled


def test_the_fault_status_goes_out_before_the_port_is_closed(server, harness, monkeypatch):
    # The fault status goes out before the stop frames, not after them.
    h = harness(port=server.path, watchdog_time=5.0)
    h.start()
    events = []
    node = h.node
    publish = node.publish_status
    monkeypatch.setattr(node, 'publish_status', lambda: (
        events.append(('status', node.status().state)), publish()))
    close = SerialLink.close
    monkeypatch.setattr(SerialLink, 'close', lambda link: (events.append('close'), close(link))[1])
    server.inject_output(b'\x00\xff')
    assert_fault_reported(h, server, 'garbage')
    assert events.index(('status', 'fault')) < events.index('close')


def test_float_parameters_take_integer_literals(context):
    node = AmplifierNode(context=context, parameter_overrides=[
        Parameter('watchdog_time', value=1), Parameter('autostart', value=False)])
    try:
        assert node.get_parameter('watchdog_time').value == 1.0
        (result,) = node.set_parameters([Parameter('prompt_timeout', value=2)])
        assert result.successful, result.reason
        assert node.get_parameter('prompt_timeout').value == 2.0
    finally:
        node.destroy_node()


def start_active_amplifier(server, prompt_timeout):
    """Start the amplifier node as a process on ``server``; return it once it is active."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(testing.domain_id()))
    process = subprocess.Popen(
        [sys.executable, '-m', 'eha_amplifier.amplifier_node', '--ros-args',
         '-p', f'port:={server.path}', '-p', f'prompt_timeout:={prompt_timeout}'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 15.0
    while texts(server) != INITIATE + MANUAL and time.monotonic() < end:
        time.sleep(0.01)
    if texts(server) != INITIATE + MANUAL:
        process.kill()
        pytest.fail(f'the amplifier did not configure: {texts(server)}')
    time.sleep(0.2)  # let it activate
    return process


@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGINT])
def test_signal_sends_cv0000_and_stop_before_exit(server, signum):
    process = start_active_amplifier(server, PROMPT_TIMEOUT)
    try:
        process.send_signal(signum)
        _, stderr = process.communicate(timeout=10.0)
    finally:
        process.kill()
    assert process.returncode == 0, stderr
    assert texts(server)[len(INITIATE + MANUAL):] == STOP + DISCONNECT
    assert not server.emulator.enabled


def test_sigint_with_the_device_frozen_stops_within_a_prompt_timeout_and_says_so(server):
    # One stop frame per prompt_timeout would take about 7 of them (4.2 s at the sim's 0.5 s).
    timeout = 0.5
    process = start_active_amplifier(server, timeout)
    try:
        with server.lock:
            server.emulator.silent = True
            mark = len(server.emulator.received)
        signalled = time.monotonic()
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=10.0)
        stopped = time.monotonic() - signalled
    finally:
        process.kill()
    print(f'\nSIGINT with the SMT-BD1 frozen: exit {stopped:.2f} s after the signal '
          f'(prompt_timeout {timeout:g} s)')
    assert process.returncode == 0, stderr
    # Every stop frame still went out, once each, unpaced after the first got no prompt.
    assert received(server)[mark:] == wire(STOP + DISCONNECT)
    assert 'stop frames (CV0000, stop.txt) were not acknowledged' in stderr
    assert 'the motor may still be running' in stderr
    assert 'Traceback' not in stderr
    # One prompt timeout for the first frame, and the process's own exit: far from 7 x 0.5 s.
    assert stopped < 3 * timeout


def test_exception_sends_cv0000_and_stop_and_returns_1(server, monkeypatch):
    def broken(self):
        raise RuntimeError('status failed')

    monkeypatch.setenv('ROS_DOMAIN_ID', str(testing.domain_id()))
    monkeypatch.setattr(AmplifierNode, 'publish_status', broken)
    argv = ['amplifier', '--ros-args', '-p', f'port:={server.path}',
            '-p', f'prompt_timeout:={PROMPT_TIMEOUT}']
    assert amplifier_node.main(argv) == 1
    assert texts(server) == INITIATE + MANUAL + STOP + DISCONNECT


@pytest.mark.parametrize('argument', ['negative_encoding:=nines', 'watchdog_time:=0.0'])
def test_bad_parameter_returns_2(argument, monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(testing.domain_id()))
    assert amplifier_node.main(['amplifier', '--ros-args', '-p', argument]) == 2


def parameters_of(args):
    ctx = Context()
    rclpy.init(context=ctx, domain_id=testing.domain_id(), args=args)
    try:
        node = AmplifierNode(context=ctx)
        values = {name: p.value for name, p in node.get_parameters_by_prefix('').items()}
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    for builtin in ('use_sim_time', 'start_type_description_service'):  # rclpy's own
        del values[builtin]
    return values


def test_params_file_holds_the_node_defaults():
    values = yaml.safe_load(CONFIG.read_text())['amplifier']['ros__parameters']
    assert parameters_of(['--ros-args', '--params-file', str(CONFIG)]) == values
    assert parameters_of([]) == values
