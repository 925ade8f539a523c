"""In-process tests of the encoder node (rclpy, one Context and ROS domain per test)."""

import errno
import math

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time

from eha_common.testing import graph_mismatches, spin_for, spin_until
from eha_common.topics import COUNT_QOS, COUNT_TOPIC, DIAGNOSTICS_TOPIC, READING_TOPIC
from eha_encoder.encoder_node import EncoderNode, main
from eha_encoder.isc3n import ISC3NStartError, PortAccessError
from eha_msgs.msg import EncoderCount, EncoderReading

RESOLUTION = 50e-9  # thesis section 3.2: 50 nm scale
MODULUS = 2**32  # the ISC3N's 32-bit counter
PUMP_LIMITED_SPEED = 4000 * 2 * math.pi / 60 * 1.6925e-7 / 5.05e-4  # 4000 rpm * D_p / A [m/s]
MS = 1_000_000  # [ns]


class Harness:
    """The encoder node plus a peer that plays simulator and controller."""

    def __init__(self, context, **parameters):
        parameters = {
            'backend': 'sim', 'stale_timeout': 0.5, 'diagnostics_period': 0.1, **parameters
        }
        self.node = EncoderNode(
            context=context,
            parameter_overrides=[Parameter(k, value=v) for k, v in parameters.items()],
        )
        self.peer = rclpy.create_node('encoder_test_peer', context=context)
        self.count_pub = self.peer.create_publisher(EncoderCount, COUNT_TOPIC, COUNT_QOS)
        self.readings = []
        self.diagnostics = []
        reading_qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.peer.create_subscription(
            EncoderReading, READING_TOPIC, self.readings.append, reading_qos
        )
        self.peer.create_subscription(
            DiagnosticArray, DIAGNOSTICS_TOPIC, self.diagnostics.append, 10
        )
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.peer)
        self.spin(5.0, until=self._matched)
        assert self._matched(), 'peer and encoder node did not discover each other'

    def _matched(self):
        needs_counts = self.node.emulator is not None
        return (
            self.count_pub.get_subscription_count() >= needs_counts
            and self.peer.count_publishers(READING_TOPIC) >= 1
            and self.peer.count_publishers(DIAGNOSTICS_TOPIC) >= 1
        )

    def spin(self, seconds, until=None):
        """Spin for ``seconds``, or until ``until()`` is true; return whether it became so."""
        if until is None:
            spin_for(self.executor, seconds)
            return False
        return spin_until(self.executor, until, seconds)

    @staticmethod
    def count_msg(count, stamp_ns):
        msg = EncoderCount()
        msg.header.stamp = Time(nanoseconds=stamp_ns).to_msg()
        msg.count = count % MODULUS
        return msg

    def send(self, count, stamp_ns):
        self.count_pub.publish(self.count_msg(count, stamp_ns))

    def send_and_wait(self, count, stamp_ns, timeout=1.0):
        """Send a count and spin until a reading of it arrives; return whether one did."""
        self.send(count, stamp_ns)
        return self.spin(
            timeout, until=lambda: any(r.raw_count == count % MODULUS for r in self.readings)
        )

    def next_status(self, timeout=1.0):
        """Spin until the node publishes its status and return it."""
        since = self.node.get_clock().now().nanoseconds

        def fresh():
            return [
                a for a in self.diagnostics if Time.from_msg(a.header.stamp).nanoseconds >= since
            ]

        assert self.spin(timeout, until=fresh), 'no status on /diagnostics'
        (status,) = fresh()[0].status
        return status

    def close(self):
        self.executor.shutdown()
        self.peer.destroy_node()
        self.node.destroy_node()


@pytest.fixture
def harness_factory(context):
    made = []

    def make(**parameters):
        made.append(Harness(context, **parameters))
        return made[-1]

    yield make
    for harness in made:
        harness.close()


def values(status):
    return {kv.key: kv.value for kv in status.values}


# Sim backend: positions from the simulator's counts


@pytest.mark.parametrize(
    ('first_position', 'step'),
    [
        (-5_000, 1_000),  # counter crosses 2^32 -> 0 (position crosses 0)
        (2**31 - 3_000, 1_000),  # counter crosses 2^31: the position stays continuous
        (123_456_789, -2_000),  # a preset far from zero, moving backwards
    ],
)
def test_readings_follow_the_counts_across_wrap_around(harness_factory, first_position, step):
    harness = harness_factory()
    # True positions in counts; the simulator sends them as the card's 32-bit counter.
    positions = [first_position + k * step for k in range(8)]
    for k, position in enumerate(positions):
        assert harness.send_and_wait(position, stamp_ns=k * 1_000_000)
    expected = {p % MODULUS: p * RESOLUTION for p in positions}
    assert harness.readings
    for reading in harness.readings:
        assert reading.position == pytest.approx(expected[reading.raw_count], abs=1e-12)
        assert reading.resolution == RESOLUTION
        assert reading.header.frame_id == 'eha_load'
    assert harness.readings[-1].position == pytest.approx(positions[-1] * RESOLUTION, abs=1e-12)
    stamps = [Time.from_msg(r.header.stamp).nanoseconds for r in harness.readings]
    assert stamps == sorted(stamps)
    assert harness.next_status().level == DiagnosticStatus.OK


@pytest.mark.parametrize('backend', ['sim', 'isc3n'])
def test_publishes_the_graph_topics_with_their_qos(harness_factory, tmp_path, backend):
    port = tmp_path / 'port'
    port.write_bytes(bytes(0x400))
    harness = harness_factory(backend=backend, port_device=str(port))
    assert graph_mismatches(harness.node) == []


def test_channel_and_resolution_parameters(harness_factory):
    harness = harness_factory(channel=2, metres_per_count=1e-6, base_address=0x280)
    assert harness.send_and_wait(70_000, stamp_ns=0)
    reading = harness.readings[-1]
    assert reading.position == pytest.approx(0.07)  # 70 000 counts of the earlier 1 um scale
    assert harness.node.emulator.count(2) == 70_000
    assert harness.node.emulator.count(0) == 0


def test_nothing_published_before_the_first_count(harness_factory):
    harness = harness_factory()
    status = harness.next_status()
    harness.spin(0.2)
    assert harness.readings == []
    assert status.level == DiagnosticStatus.WARN
    assert 'waiting for simulator counts' in status.message
    assert status.hardware_id == 'sim'


def test_stale_counts_stop_publication_until_counts_resume(harness_factory):
    harness = harness_factory(stale_timeout=0.02)
    assert harness.send_and_wait(1_000, stamp_ns=0)
    harness.spin(0.1)  # no new count: the source goes stale
    harness.readings.clear()
    status = harness.next_status()
    harness.spin(0.1)
    assert harness.readings == []
    assert status.level == DiagnosticStatus.ERROR
    assert 'stale' in status.message
    stale_period, stale_total = values(status)['stale_samples (period/total)'].split('/')
    assert int(stale_period) > 0
    assert harness.send_and_wait(1_010, stamp_ns=200_000_000)
    assert {r.raw_count for r in harness.readings} == {1_010}


def test_implausible_jump_is_withheld_and_reported(harness_factory):
    # The test calls the sample step itself: no sampling thread, and the timer only fires
    # while the executor spins.
    harness = harness_factory(scheduler='timer')
    node = harness.node
    assert harness.send_and_wait(0, stamp_ns=0)
    # From here the test calls the node's sample step itself, one call per sample.
    # 0.5 m/s for 1 ms: beyond what the pump can drive the load at (about 0.14 m/s).
    assert 0.5 > 3 * PUMP_LIMITED_SPEED
    jump = round(0.5 * 1e-3 / RESOLUTION)
    node.receive_count(harness.count_msg(jump, stamp_ns=1 * MS))
    assert node.sample() is None
    # The counter stays there: the next sample is judged against the withheld one.
    assert node.sample().raw_count == jump
    # 0.1 m/s for 1 ms, within the pump's reach.
    step = round(0.1 * 1e-3 / RESOLUTION)
    node.receive_count(harness.count_msg(jump + step, stamp_ns=2 * MS))
    assert node.sample().position == pytest.approx((jump + step) * RESOLUTION, abs=1e-12)
    # The jump's distance covered in 20 ms (25 mm/s) is plausible.
    node.receive_count(harness.count_msg(2 * jump + step, stamp_ns=22 * MS))
    assert node.sample().raw_count == 2 * jump + step
    # A count older than the previous one cannot have moved the load.
    node.receive_count(harness.count_msg(2 * jump + 2 * step, stamp_ns=21 * MS))
    assert node.sample() is None
    status = harness.next_status()
    assert status.level == DiagnosticStatus.ERROR
    assert '2 implausible jumps' in status.message
    assert values(status)['implausible_jumps (period/total)'] == '2/2'


def test_failed_reads_are_never_published(harness_factory):
    harness = harness_factory()

    def fail(address, value):
        raise OSError(errno.EIO, 'injected I/O error')

    harness.node.emulator.on_access = fail
    harness.send(4_242, stamp_ns=0)
    harness.spin(0.15)
    assert harness.readings == []
    status = harness.next_status()
    assert status.level == DiagnosticStatus.ERROR
    assert 'read failures' in status.message
    assert 'injected I/O error' in status.message

    # Every 13th port access fails: over the samples that hits every step of the nine-access
    # read sequence, and some reads succeed.
    accesses = 0

    def fail_sometimes(address, value):
        nonlocal accesses
        accesses += 1
        if accesses % 13 == 0:
            raise OSError(errno.EIO, 'injected I/O error')

    harness.node.emulator.on_access = fail_sometimes
    sent = [10_000 + 100 * k for k in range(10)]
    for k, count in enumerate(sent):
        harness.send(count, stamp_ns=(k + 1) * 1_000_000)
        harness.spin(0.01)
    assert harness.readings
    # 4242 stays in the counter, fresh, until the first of the new counts arrives.
    assert {r.raw_count for r in harness.readings} <= {4_242, *sent}
    for reading in harness.readings:
        assert reading.position == pytest.approx(reading.raw_count * RESOLUTION, abs=1e-12)
    assert harness.node.sampler.total_counters.read_failures > 0


# isc3n backend: DevPortIO on a file standing in for /dev/port


def test_isc3n_backend_reads_through_the_port_device(harness_factory, tmp_path):
    port = tmp_path / 'port'
    port.write_bytes(bytes(0x400))
    preset = 0x1234_ABCD
    harness = harness_factory(backend='isc3n', port_device=str(port), preset_counts=preset)
    assert harness.spin(1.0, until=lambda: harness.readings)
    # A file keeps the last byte written at each offset: after the preset, base+0 holds
    # bits 7-0 and base+1 bits 15-8, so both words read back as the preset's low word.
    assert harness.readings[-1].raw_count == (preset & 0xFFFF) * 0x1_0001
    status = harness.next_status()
    assert status.hardware_id == str(port)
    assert status.level == DiagnosticStatus.OK


def test_isc3n_start_failure_is_reported(context):
    # /dev/full refuses every write (ENOSPC), so initialising the card fails.
    with pytest.raises(ISC3NStartError, match='initialising ISC3N at 0x0300 failed'):
        EncoderNode(
            context=context,
            parameter_overrides=[
                Parameter('backend', value='isc3n'),
                Parameter('port_device', value='/dev/full'),
            ],
        )


def test_isc3n_backend_with_missing_device_fails_clearly(context, tmp_path, capfd):
    missing = str(tmp_path / 'no-port')
    with pytest.raises(PortAccessError, match='does not exist'):
        EncoderNode(
            context=context,
            parameter_overrides=[
                Parameter('backend', value='isc3n'),
                Parameter('port_device', value=missing),
            ],
        )
    assert main(['encoder', '--ros-args', '-p', 'backend:=isc3n', '-p',
                 f'port_device:={missing}']) == 1
    assert f'{missing} does not exist' in capfd.readouterr().err


# Parameter validation


@pytest.mark.parametrize(
    ('name', 'value', 'error', 'reason'),
    [
        ('backend', 'isc3m', InvalidParameterValueException, 'backend: must be "isc3n"'),
        ('channel', 3, InvalidParameterValueException, 'channel out of range'),
        ('channel', 'one', InvalidParameterTypeException, "'channel'"),
        ('base_address', 0x80, InvalidParameterValueException, 'base_address out of range'),
        ('stale_timeout', 2e-4, InvalidParameterValueException, 'stale_timeout: '),
        ('metres_per_count', 0.0, InvalidParameterValueException, 'metres_per_count out of'),
    ],
)
def test_bad_parameters_are_refused(context, name, value, error, reason):
    with pytest.raises(error, match=reason):
        EncoderNode(
            context=context,
            parameter_overrides=[Parameter('backend', value='sim'), Parameter(name, value=value)],
        )


def test_main_returns_2_on_a_bad_backend(capfd):
    assert main(['encoder', '--ros-args', '-p', 'backend:=isc3m']) == 2
    err = capfd.readouterr().err
    assert 'backend: must be "isc3n"' in err
    assert 'Traceback' not in err


def test_float_parameters_take_integer_literals(context):
    # `-p sample_rate:=1000`: ROS reads it as an integer.
    node = EncoderNode(context=context, parameter_overrides=[
        Parameter('backend', value='sim'), Parameter('sample_rate', value=1000),
        Parameter('scheduler', value='timer')])
    try:
        assert node.get_parameter('sample_rate').value == 1000.0
        assert node.get_parameter('sample_rate').type_ is Parameter.Type.DOUBLE
    finally:
        node.destroy_node()


def test_the_plausible_speed_is_the_actuators_top_speed_with_margin(context):
    # 2 x 4000 rpm x D_p / A (thesis 3.1): the controller's default too.
    node = EncoderNode(context=context, parameter_overrides=[Parameter('backend', value='sim')])
    try:
        assert node.get_parameter('max_plausible_speed').value == pytest.approx(
            2 * PUMP_LIMITED_SPEED)
    finally:
        node.destroy_node()
