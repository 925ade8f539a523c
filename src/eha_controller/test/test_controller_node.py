"""In-process tests of the controller node (rclpy, one Context and ROS domain per test).

References: thesis 4.1 (Kp = 585 V/m), 4.2 (3585 V/m inside 5 um), 5.8 and Fig. 5.13 (fuzzy
Kp(57.4 um) = 1060, 1 rpm motor-speed threshold), 3.1 (400 rpm per volt, +-10 V), 7.1
(12 cm stroke).
"""

import math
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_srvs.srv import Trigger

from eha_common.testing import spin_for, spin_until
from eha_controller.controller_node import ControllerNode, main
from eha_controller.fis import config_path
from eha_msgs.msg import ControllerState, EncoderReading, MotorCommand, PressureReading, Reference

KP = 585.0  # thesis 4.1
SWITCHED_KP = 585.0 + 3000.0  # thesis 4.2, inside 5 um
VOLTS_PER_RPM = 1 / 400.0  # thesis 3.1: 4000 rpm at 10 V
STROKE_MAX = 0.12  # thesis 7.1
CAPTURE_QOS = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)


def stamp_ns(msg):
    stamp = msg.header.stamp
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Peer:
    """Plays encoder, reference source and recorder: readings in, commands and states out."""

    def __init__(self, context):
        self.node = rclpy.create_node('controller_test_peer', context=context)
        self.reading_pub = self.node.create_publisher(
            EncoderReading, '/eha/encoder/reading', qos_profile_sensor_data)
        self.reference_pub = self.node.create_publisher(Reference, '/eha/reference', 10)
        self.commands, self.states, self.diagnostics = [], [], []
        self.node.create_subscription(
            MotorCommand, '/eha/motor_command', self.commands.append, CAPTURE_QOS)
        self.node.create_subscription(
            ControllerState, '/eha/controller/state', self.states.append, CAPTURE_QOS)
        self.node.create_subscription(
            DiagnosticArray, '/diagnostics', self.diagnostics.append, 10)
        self.reset_client = self.node.create_client(Trigger, '/controller/reset_fault')
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def spin(self, seconds, until=None):
        """Spin for ``seconds``, or until ``until()``; return whether it came true."""
        if until is None:
            spin_for(self.executor, seconds)
            return False
        return spin_until(self.executor, until, seconds)

    def now_ns(self):
        return self.node.get_clock().now().nanoseconds

    def send(self, position, stamp=None):
        """Publish a reading stamped ``stamp`` (default now); return the stamp."""
        msg = EncoderReading(position=position, resolution=50e-9)
        msg.header.stamp = self.node.get_clock().now().to_msg() if stamp is None else stamp
        msg.header.frame_id = 'eha_load'
        self.reading_pub.publish(msg)
        return msg.header.stamp

    def states_after(self, since_ns):
        return [s for s in self.states if stamp_ns(s) > since_ns]

    def next_state(self, since_ns=None, timeout=2.0):
        """Spin until a state stamped after ``since_ns`` (default: now) arrives; return it."""
        since_ns = self.now_ns() if since_ns is None else since_ns
        assert self.spin(timeout, until=lambda: self.states_after(since_ns)), 'no state'
        return self.states_after(since_ns)[0]

    def command_of(self, state, timeout=2.0):
        """Return the command published by the same tick as ``state``."""
        def found():
            return [c for c in self.commands if stamp_ns(c) == stamp_ns(state)]

        assert self.spin(timeout, until=found), 'no command of that tick'
        return found()[0]

    def feed(self, position, timeout=2.0):
        """Send a reading; return the first (state, command) that used it."""
        since = self.now_ns()
        self.send(position)

        def used():
            return [s for s in self.states_after(since) if s.position == position
                    or (math.isnan(position) and math.isnan(s.position))]

        assert self.spin(timeout, until=used), f'no tick used the reading {position}'
        state = used()[0]
        return state, self.command_of(state)

    def reset(self, feeding=None, timeout=2.0):
        """Call ~/reset_fault; keep sending reading ``feeding`` meanwhile, if given."""
        assert self.reset_client.wait_for_service(timeout_sec=timeout)
        future = self.reset_client.call_async(Trigger.Request())
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            if feeding is not None:
                self.send(feeding)
            self.spin(0.0005)
        assert future.done()
        return future.result()

    def keep_sending(self, position, seconds, until=None):
        """Send ``position`` about every 0.5 ms for ``seconds`` or until ``until()``."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.send(position)
            spin_for(self.executor, 0.0005)
            if until is not None and until():
                return True
        return False

    def next_diagnostics(self, timeout=2.0):
        since = self.now_ns()

        def fresh():
            return [a for a in self.diagnostics if stamp_ns(a) >= since]

        assert self.spin(timeout, until=fresh), 'no /diagnostics'
        (status,) = fresh()[0].status
        return status


class Harness(Peer):
    """The node under test and the peer, one executor.

    Unless given: encoder_timeout and encoder_gap_latch 1 s, max_plausible_speed 100 m/s
    (the tests feed positions at will).
    """

    def __init__(self, context, controller='proportional', **parameters):
        super().__init__(context)
        parameters = {'encoder_timeout': 1.0, 'encoder_gap_latch': 1.0,
                      'max_plausible_speed': 100.0, **parameters}
        self.controller = ControllerNode(
            controller, context=context,
            parameter_overrides=[Parameter(k, value=v) for k, v in parameters.items()])
        self.executor.add_node(self.controller)
        assert self.spin(5.0, until=self._matched), 'peer and controller did not match'

    def _matched(self):
        return (self.reading_pub.get_subscription_count() >= 1
                and self.reference_pub.get_subscription_count() >= 1
                and self.node.count_publishers('/eha/motor_command') >= 1
                and self.node.count_publishers('/eha/controller/state') >= 1
                and self.reset_client.service_is_ready())

    def close(self):
        self.executor.shutdown()
        self.controller.destroy_node()
        self.node.destroy_node()


@pytest.fixture
def harness_factory(context):
    made = []

    def make(controller='proportional', **parameters):
        made.append(Harness(context, controller, **parameters))
        return made[-1]

    yield make
    for harness in made:
        harness.close()


def values(status):
    return {kv.key: kv.value for kv in status.values}


def assert_zero(command, safety_stop=True):
    """0 V; ``safety_stop``: a fault's or a stop's, which the amplifier sends at once."""
    assert (command.demand_volts, command.clamped, command.threshold_raised,
            command.safety_stop) == (0.0, False, False, safety_stop)


# Start-up and the laws


def test_zero_commands_and_no_fault_until_the_first_reading(harness_factory):
    h = harness_factory(reference_position=0.06)
    h.spin(0.1)
    assert len(h.commands) > 10
    for command in h.commands:
        assert_zero(command, safety_stop=False)
    for state in h.states:
        assert not state.fault
        assert math.isnan(state.position)
    status = h.controller.diagnostic_status()
    assert status.level == DiagnosticStatus.WARN
    assert 'waiting for the first encoder reading' in status.message
    state, command = h.feed(0.059)
    assert not state.fault
    assert state.controller == 'proportional'
    assert state.reference == 0.06
    assert state.output == pytest.approx(KP * 1e-3)
    assert h.controller.diagnostic_status().level == DiagnosticStatus.OK


def test_hold_defaults_to_the_first_position(harness_factory):
    h = harness_factory()
    state, command = h.feed(0.0423)
    assert (state.reference, state.error, state.output) == (0.0423, 0.0, 0.0)
    state, command = h.feed(0.0423 + 2e-4)
    assert state.reference == 0.0423
    assert state.output == pytest.approx(-KP * 2e-4)


def test_proportional_output_is_585_times_the_error(harness_factory):
    h = harness_factory(reference_position=0.06)
    for error in (1e-3, -2e-3, 1e-5, -3.3e-6):
        state, command = h.feed(0.06 - error)
        assert state.error == pytest.approx(error, abs=1e-15)
        assert state.gain == KP
        assert state.output == pytest.approx(KP * error)
        assert command.demand_volts == state.output
        assert not command.clamped and not command.threshold_raised
    # 20 mm of error asks for 11.7 V: the demand is limited to 10 V (thesis 3.1).
    state, command = h.feed(0.04)
    assert (command.demand_volts, command.clamped, state.output) == (10.0, True, 10.0)


def test_switched_gain_inside_and_outside_5_um(harness_factory):
    h = harness_factory('switched_gain', reference_position=0.06)
    state, _ = h.feed(0.06 - 4e-6)
    assert (state.gain, state.output) == (SWITCHED_KP, pytest.approx(SWITCHED_KP * 4e-6))
    state, _ = h.feed(0.06 + 6e-6)
    assert (state.gain, state.output) == (KP, pytest.approx(-KP * 6e-6))


def test_fuzzy_gain_and_motor_speed_threshold(harness_factory):
    h = harness_factory('fuzzy', reference_position=0.06)
    assert h.controller.get_parameter('motor_speed_threshold').value == 1.0
    state, _ = h.feed(0.06 - 57.4e-6)
    assert state.controller == 'fuzzy'
    assert state.gain == pytest.approx(1060.0, abs=10.0)  # Fig. 5.13
    assert state.output == pytest.approx(state.gain * 57.4e-6)
    # 1 um at about 1250 V/m asks for 0.5 rpm: raised to the 1 rpm threshold (section 5.8).
    for error in (1e-6, -1e-6):
        state, command = h.feed(0.06 - error)
        assert abs(state.gain * error) < VOLTS_PER_RPM
        assert state.output == pytest.approx(math.copysign(VOLTS_PER_RPM, error))
        assert command.threshold_raised
        assert command.demand_volts == pytest.approx(math.copysign(1.0, error) * VOLTS_PER_RPM)


def test_nonlinear_pi_integrates_near_the_target(harness_factory):
    h = harness_factory('nonlinear_pi', reference_position=0.06, ki=1000.0)
    state, _ = h.feed(0.06 - 2e-6)  # inside the 5 um integrator threshold
    h.spin(0.2)
    last = h.states[-1]
    assert last.integral > 0
    # u_i = ki * e * elapsed time, to within the tick timing (forward Euler, 1 kHz).
    elapsed = (stamp_ns(last) - stamp_ns(state)) * 1e-9
    assert last.integral == pytest.approx(1000.0 * 2e-6 * elapsed, rel=0.05, abs=1e-6)
    assert last.output == pytest.approx(KP * 2e-6 + last.integral)


def test_step_reference_after_the_delay(harness_factory):
    h = harness_factory(reference='step', reference_amplitude=1e-3, reference_delay=0.3)
    sent = h.now_ns()
    state, _ = h.feed(0.05)
    step_no_earlier = sent + 300_000_000
    step_no_later = stamp_ns(state) + 300_000_000
    assert h.spin(10.0, until=lambda: stamp_ns(h.states[-1]) > step_no_later + 50_000_000)
    states = h.states_after(stamp_ns(state) - 1)
    before = [s for s in states if stamp_ns(s) < step_no_earlier]
    after = [s for s in states if stamp_ns(s) >= step_no_later]
    assert before and after
    assert {s.reference for s in before} == {0.05}
    assert {s.reference for s in after} == {0.05 + 1e-3}
    assert after[-1].output == pytest.approx(KP * 1e-3)


def test_sine_reference_about_its_bias(harness_factory):
    h = harness_factory(reference='sine', reference_amplitude=1e-3, reference_frequency=2.0,
                        reference_bias=0.06, reference_delay=0.0)
    sent = h.now_ns()
    state, _ = h.feed(0.06)
    first = stamp_ns(state)
    assert h.spin(10.0, until=lambda: stamp_ns(h.states[-1]) > first + 300_000_000)
    omega = 2 * math.pi * 2.0
    for s in h.states_after(first - 1):
        # t = 0 is the reading's receipt, some time in [sent, first]: the reference lies
        # within the values the sine takes over that range of phases.
        phases = np.linspace(omega * (stamp_ns(s) - first), omega * (stamp_ns(s) - sent), 200)
        values_ = 0.06 + 1e-3 * np.sin(phases * 1e-9)
        assert values_.min() - 1e-12 <= s.reference <= values_.max() + 1e-12
    peak = max(s.reference for s in h.states_after(first - 1))
    assert peak == pytest.approx(0.06 + 1e-3, abs=5e-6)  # a tick within 20 ms of the peak


# Parameters


def test_parameter_change_applies_at_the_next_tick_and_is_logged(harness_factory, capfd):
    h = harness_factory(reference_position=0.06)
    state_before, _ = h.feed(0.059)
    assert state_before.output == pytest.approx(0.585)
    set_at = h.now_ns()
    (result,) = h.controller.set_parameters([Parameter('kp', value=700.0)])
    assert result.successful
    state = h.next_state(since_ns=set_at)
    assert (state.gain, state.output) == (700.0, pytest.approx(0.7))
    running = h.states_after(stamp_ns(state_before) - 1)
    assert all(s.gain == KP for s in running if stamp_ns(s) < set_at)
    assert 'kp: 585 -> 700' in capfd.readouterr().err


def test_bad_parameter_values_are_refused_with_the_reason(harness_factory):
    h = harness_factory('switched_gain', reference_position=0.06)
    client = AsyncParameterClient(h.node, 'controller')
    assert client.wait_for_services(timeout_sec=5.0)
    # Through the parameter service, as `ros2 param set` does.
    future = client.set_parameters([Parameter('kp', value=2500.0)])
    assert h.spin(5.0, until=future.done)
    (result,) = future.result().results
    assert not result.successful
    assert 'kp + switched_gain = 5500 V/m exceeds 5000 V/m' in result.reason
    refused = {
        'kp': (6000.0, 'out of range'),  # rclpy enforces the descriptor's range
        'controller': ('banana', "controller: unknown control law 'banana'"),
        'reference': ('ramp', "reference: unknown reference 'ramp'"),
        'encoder_timeout': (0.0, 'encoder_timeout: '),
    }
    for name, (value, reason) in refused.items():
        before = h.controller.get_parameter(name).value
        (result,) = h.controller.set_parameters([Parameter(name, value=value)])
        assert not result.successful, name
        assert reason in result.reason, (name, result.reason)
        assert h.controller.get_parameter(name).value == before
    (result,) = h.controller.set_parameters([Parameter('rate', value=500.0)])
    assert not result.successful  # read-only
    # Parameters of another law are checked when controller selects it.
    result = h.controller.set_parameters_atomically(
        [Parameter('controller', value='fuzzy'), Parameter('fis_file', value='/no/such.fis')])
    assert not result.successful
    assert result.reason.startswith('fis_file: ')
    result = h.controller.set_parameters_atomically([
        Parameter('reference', value='sine'), Parameter('reference_amplitude', value=1e-3),
        Parameter('reference_frequency', value=0.0)])
    assert not result.successful
    assert "reference 'sine': frequency must be > 0 Hz" in result.reason
    state, _ = h.feed(0.06 - 4e-6)
    assert (state.controller, state.gain) == ('switched_gain', SWITCHED_KP)


def test_law_defaults_follow_the_controller(harness_factory):
    h = harness_factory('fuzzy')
    node = h.controller

    def threshold():
        return node.get_parameter('motor_speed_threshold').value

    assert threshold() == 1.0
    assert node.set_parameters([Parameter('controller', value='proportional')])[0].successful
    assert threshold() == 0.0
    state = h.next_state()
    assert state.controller == 'proportional'
    assert node.set_parameters([Parameter('motor_speed_threshold', value=2.0)])[0].successful
    assert node.set_parameters([Parameter('controller', value='fuzzy')])[0].successful
    assert threshold() == 2.0  # set explicitly: kept
    # With the reading 0.5 um off, fuzzy asks for 0.25 rpm: raised to the 2 rpm threshold.
    h.feed(0.06)
    state, command = h.feed(0.06 - 0.5e-6)
    assert state.controller == 'fuzzy'
    assert command.demand_volts == pytest.approx(2.0 * VOLTS_PER_RPM)


def test_reference_outside_the_stroke_is_refused(harness_factory):
    h = harness_factory(reference_position=0.06)
    h.feed(0.06)
    for params, reason in [
        ([Parameter('reference_position', value=0.13)],
         "reference 'hold': position = 0.13 m is outside the stroke [0, 0.12] m"),
        ([Parameter('stroke_max', value=0.05)],
         "reference 'hold': position = 0.06 m is outside the stroke [0, 0.05] m"),
        ([Parameter('reference', value='step'), Parameter('reference_amplitude', value=0.07)],
         'start_position + amplitude = 0.13 m is outside the stroke'),
    ]:
        result = h.controller.set_parameters_atomically(params)
        assert not result.successful
        assert reason in result.reason
    state, _ = h.feed(0.06 - 1e-4)
    assert state.reference == 0.06
    assert not state.fault
    assert h.controller.get_parameter('stroke_max').value == STROKE_MAX


def test_a_start_up_reference_outside_the_stroke_at_the_first_reading_latches(
    harness_factory
):
    h = harness_factory(reference='step', reference_amplitude=0.05)
    state, command = h.feed(0.1)  # 0.1 + 0.05 is beyond the 0.12 m stroke
    assert state.fault
    assert 'start_position + amplitude = 0.15 m is outside the stroke' in state.fault_reason
    assert_zero(command)
    assert h.controller.reference_refusals == 1
    assert not h.reset().success  # no valid reference yet
    # A change the reference does not depend on is accepted; the reference stays invalid.
    assert h.controller.set_parameters([Parameter('kp', value=600.0)])[0].successful
    h.feed(0.1)
    assert not h.reset().success
    # A larger stroke lets it start: 0.15 m is within [0, 0.2] m.
    assert h.controller.set_parameters([Parameter('stroke_max', value=0.2)])[0].successful
    h.feed(0.1)
    assert h.reset().success
    state, command = h.feed(0.1)
    assert not state.fault
    assert state.reference == 0.1  # restarted: the step comes 1 s after the change
    assert h.controller.reference_refusals == 1


# Safety


def test_encoder_silence_latches_a_fault_until_reset(context):
    h = Harness(context, reference_position=0.06, encoder_timeout=0.005,
                encoder_gap_latch=0.005)
    try:
        h.feed(0.06)
        h.keep_sending(0.06 - 1e-3, 0.05)
        # A loaded machine may stall this process for more than 5 ms (a true fault, which is
        # not what this test is about): start the silence from a fresh reading.
        assert any(h.reset(feeding=0.06 - 1e-3).success for _ in range(5))
        silent_from = h.now_ns()

        def faulted():
            return [s for s in h.states_after(silent_from) if s.fault]

        assert h.spin(1.0, until=faulted)
        state = faulted()[0]
        age = float(re.search(r'no encoder reading for ([0-9.]+) ms \(encoder_gap_latch 5 ms\)',
                              state.fault_reason).group(1))
        assert 5.0 <= age < 5.0 + 50.0  # the first tick past the timeout (age to 0.1 ms), slack
        assert_zero(h.command_of(state))
        status = h.next_diagnostics(timeout=2.0)
        assert status.level == DiagnosticStatus.ERROR
        assert 'no encoder reading for' in status.message
        assert values(status)['fault'] == 'true'
        response = h.reset()
        assert not response.success
        assert 'old' in response.message
        assert all(c.demand_volts == 0.0 for c in h.commands if stamp_ns(c) >= stamp_ns(state))
        # The rest does not depend on this process keeping readings within 5 ms.
        assert h.controller.set_parameters_atomically([
            Parameter('encoder_timeout', value=1.0),
            Parameter('encoder_gap_latch', value=1.0)]).successful
        # Readings resume; the fault holds until the reset.
        resumed = h.now_ns()
        assert h.keep_sending(0.06 - 1e-3, 5.0, until=lambda: len(h.states_after(resumed)) > 5)
        assert all(s.fault for s in h.states_after(resumed))
        assert all(c.demand_volts == 0.0 for c in h.commands if stamp_ns(c) > resumed)
        assert h.reset().success
        cleared = h.now_ns()
        state = h.next_state(since_ns=cleared)
        assert not state.fault
        assert h.command_of(state).demand_volts == pytest.approx(KP * 1e-3)
    finally:
        h.close()


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_a_non_finite_reading_latches_a_fault(harness_factory, bad):
    h = harness_factory(reference_position=0.06)
    h.feed(0.059)
    state, command = h.feed(bad)
    assert state.fault
    assert 'encoder reading is not finite' in state.fault_reason
    assert_zero(command)
    response = h.reset()
    assert not response.success and 'not finite' in response.message
    h.feed(0.059)
    assert h.reset().success
    state, command = h.feed(0.059)
    assert not state.fault
    assert command.demand_volts == pytest.approx(0.585)


def test_a_non_finite_first_reading_latches_a_fault(harness_factory):
    h = harness_factory(reference_position=0.06)
    h.spin(0.05)
    assert not any(s.fault for s in h.states)  # waiting: position NaN, no fault
    sent = h.now_ns()
    h.send(math.nan)
    assert h.spin(2.0, until=lambda: any(s.fault for s in h.states_after(sent)))
    state = next(s for s in h.states_after(sent) if s.fault)
    assert 'encoder reading is not finite (nan)' in state.fault_reason
    assert_zero(h.command_of(state))
    assert h.controller.diagnostic_status().level == DiagnosticStatus.ERROR


# Reference topic


def test_reference_topic_mode(harness_factory):
    h = harness_factory(reference='topic')
    state, _ = h.feed(0.06)
    assert (state.reference, state.output) == (0.06, 0.0)  # holds until the first message
    h.reference_pub.publish(Reference(position=0.061))
    assert h.spin(2.0, until=lambda: h.states[-1].reference == 0.061)
    state, command = h.feed(0.06)
    assert state.output == pytest.approx(KP * 1e-3)
    for refused in (0.5, -0.01, math.nan):
        h.reference_pub.publish(Reference(position=refused))
    assert h.spin(2.0, until=lambda: h.controller.reference_refusals == 3)
    state, _ = h.feed(0.06)
    assert state.reference == 0.061
    assert not state.fault
    status = h.controller.diagnostic_status()
    assert status.level == DiagnosticStatus.WARN
    assert values(status)['reference_refusals'] == '3'
    assert '3 references refused' in status.message


# main and the process


@pytest.mark.parametrize(('argument', 'reason'), [
    ('controller:=banana', "controller: unknown control law 'banana'"),
    ('reference_position:=0.2', 'position = 0.2 m is outside the stroke [0, 0.12] m'),
    ('kp:=9000.0', 'Parameter kp out of range'),
])
def test_main_returns_2_on_a_bad_parameter(capfd, argument, reason):
    assert main(['controller', '--ros-args', '-p', argument]) == 2
    err = capfd.readouterr().err
    assert reason in err
    assert 'Traceback' not in err


def test_sigterm_publishes_a_zero_command_last_and_exits_0(context):
    domain = context.get_domain_id()
    peer = Peer(context)
    command = [sys.executable, '-m', 'eha_controller.controller_node', '--ros-args',
               '--params-file', str(config_path('controller.yaml')),
               '-p', 'controller:=proportional', '-p', 'reference_position:=0.061',
               '-p', 'encoder_timeout:=1.0', '-p', 'encoder_gap_latch:=1.0']
    process = subprocess.Popen(command, env={**os.environ, 'ROS_DOMAIN_ID': str(domain)},
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert peer.spin(15.0, until=lambda: peer.reading_pub.get_subscription_count() > 0)
        assert peer.keep_sending(
            0.06, 10.0, until=lambda: any(c.demand_volts > 0 for c in peer.commands))
        peer.keep_sending(0.06, 0.1)
        assert peer.commands[-1].demand_volts == pytest.approx(0.585)
        process.send_signal(signal.SIGTERM)
        assert peer.keep_sending(0.06, 10.0, until=lambda: process.poll() is not None)
        peer.spin(0.2)
        assert process.wait() == 0, process.stdout.read()
        output = process.stdout.read()
        # As many zero commands as the publisher's history holds (depth 10), acknowledged
        # at once.
        for command in peer.commands[-10:]:
            assert_zero(command)
        assert peer.commands[-11].demand_volts == pytest.approx(0.585)
        assert 'not acknowledged' not in output, output
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        peer.executor.shutdown()
        peer.node.destroy_node()


def test_an_unacknowledged_zero_command_at_stop_is_reported(harness_factory, capfd):
    # A subscriber that never takes the zero command (a wedged amplifier node, a lost
    # link): the stop still ends, and says which safeguard is left.
    h = harness_factory(reference_position=0.06)
    h.feed(0.059)
    waited = []

    def never_acked(timeout):
        waited.append(timeout.nanoseconds)
        return False

    h.controller._command_pub.wait_for_all_acked = never_acked
    h.controller.safe_stop()
    assert waited == [2_000_000_000]
    err = capfd.readouterr().err
    assert 'the zero motor command was not acknowledged within 2 s' in err
    assert "watchdog (watchdog_time)" in err


def test_load_compensated_feeds_the_measured_pressure_forward(harness_factory):
    h = harness_factory('load_compensated', reference_position=0.06,
                        pressure_filter_time=0.0)
    pressure_pub = h.node.create_publisher(PressureReading, '/eha/pressure',
                                           qos_profile_sensor_data)
    assert h.spin(5.0, until=lambda: pressure_pub.get_subscription_count() >= 1)
    dp = 280.0 / 5.05e-4  # the spring's 280 N on Table 2.1's area
    # Table 2.1: the pump makes up the cross-port leakage xi dp at xi dp / (Dp kappa_v) volts.
    expected = 1.5e-13 * dp / (1.6925e-7 * 40.55)
    state = None
    for _ in range(200):
        pressure_pub.publish(PressureReading(pressure_difference=dp))
        h.spin(0.002)
        state, _ = h.feed(0.06)
        if state.output == pytest.approx(expected, rel=1e-3):
            break
    assert state.error == 0.0
    assert state.output == pytest.approx(expected, rel=1e-3)
    assert state.integral == pytest.approx(state.output)


# Plausibility, gaps, loud faults, integer literals


def test_a_jump_faster_than_the_actuator_latches_once_at_error(harness_factory, capfd):
    # The default speed limit: 2 x 4000 rpm x D_p / A = 0.28 m/s (thesis 3.1); -10 mm
    # within a few ms of the previous reading is far beyond it.
    h = harness_factory(reference_position=0.06, max_plausible_speed=0.2808)
    state, _ = h.feed(0.06)
    # Sampled 1 ms after that reading (its stamp), whenever this loaded process sends it.
    stamp = state.position_stamp
    nanosec = stamp.nanosec + 1_000_000
    stamp.sec, stamp.nanosec = stamp.sec + nanosec // 1_000_000_000, nanosec % 1_000_000_000
    since = h.now_ns()
    h.send(0.05, stamp)
    assert h.spin(2.0, until=lambda: any(s.fault for s in h.states_after(since)))
    state = next(s for s in h.states_after(since) if s.fault)
    assert state.fault_reason.startswith('encoder reading jumped -10.0000 mm in 1.0 ms')
    assert_zero(h.command_of(state))
    h.keep_sending(0.05, 0.05)
    err = capfd.readouterr().err
    assert err.count('fault latched: encoder reading jumped') == 1, err
    assert '[ERROR]' in err


def test_a_reading_outside_the_stroke_latches(harness_factory):
    h = harness_factory(reference_position=0.06)
    h.feed(0.06)
    state, command = h.feed(1.0)  # a 1.0 m reading, beyond the 0.12 m stroke
    assert state.fault
    assert state.fault_reason == ('encoder reading 1.000000 m is outside the stroke '
                                  '[0, 0.12] m (margin 5 mm)')
    assert_zero(command)


def test_a_short_gap_holds_0_v_and_resumes_with_the_console_told(harness_factory, capfd):
    h = harness_factory(reference_position=0.06, encoder_timeout=0.01)
    h.feed(0.059)
    h.keep_sending(0.059, 0.05)
    silent_from = h.now_ns()
    h.spin(0.1)  # 100 ms without readings, under the 1 s gap latch
    silent = h.states_after(silent_from)
    assert not any(s.fault for s in silent)
    # Every tick well past the 10 ms timeout (50 ms after the reading's stamp: its delivery
    # delays the timeout's start) commanded 0 V.
    late = [s for s in silent if stamp_ns(s) - (
        s.position_stamp.sec * 1_000_000_000 + s.position_stamp.nanosec) > 50_000_000]
    assert late
    assert all(s.output == 0.0 and h.command_of(s).demand_volts == 0.0 for s in late)
    stamp = h.send(0.059)  # fresh: the law again

    def using():
        return [s for s in h.states if s.position_stamp == stamp]

    assert h.spin(2.0, until=using)
    state = using()[0]
    assert not state.fault
    assert h.command_of(state).demand_volts == pytest.approx(KP * 1e-3)
    # Each gap (this loaded test process may make more than the one above) is said at WARN,
    # and none latched.
    err = capfd.readouterr().err
    assert err.count('no encoder reading for over 10 ms: 0 V') >= 1, err
    assert 'fault latched' not in err, err


def test_integer_literals_are_taken_for_float_parameters(context):
    # `-p kp:=585`: ROS reads the thesis's gain as an integer.
    node = ControllerNode('proportional', context=context,
                          parameter_overrides=[Parameter('kp', value=585),
                                               Parameter('encoder_gap_latch', value=1)])
    try:
        assert node.get_parameter('kp').value == 585.0
        assert node.get_parameter('kp').type_ is Parameter.Type.DOUBLE
        assert node.get_parameter('encoder_gap_latch').value == 1.0
        (result,) = node.set_parameters([Parameter('kp', value=600)])
        assert result.successful, result.reason
        assert node.get_parameter('kp').value == 600.0
        # An integer parameter stays one.
        assert node.get_parameter('realtime_priority').type_ is Parameter.Type.INTEGER
    finally:
        node.destroy_node()
