"""Polled subscriptions (eha_common.intake) over a real middleware, one domain per test."""

import threading
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy

from eha_common.intake import PolledSubscription, intake_node
from eha_common.testing import spin_until
from eha_msgs.msg import EncoderCount

RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture
def nodes(context):
    owner = rclpy.create_node('intake_owner', context=context)
    intake = intake_node(owner)
    yield owner, intake
    intake.destroy_node()
    owner.destroy_node()


def _matched(publisher, timeout=5.0):
    deadline = time.monotonic() + timeout
    while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert publisher.get_subscription_count() >= 1, 'no match'


def _send(publisher, counts):
    for count in counts:
        publisher.publish(EncoderCount(count=count))


def _take(subscription, n, timeout=2.0):
    """Take until ``n`` messages came (or the timeout passed); return them."""
    taken = []
    deadline = time.monotonic() + timeout
    while len(taken) < n and time.monotonic() < deadline:
        subscription.wait(0.01)
        taken.extend(subscription.take_all())
    return taken


def test_take_all_returns_the_queue_in_order_with_middleware_info(nodes):
    owner, intake = nodes
    counts = PolledSubscription(intake, EncoderCount, '/counts', RELIABLE)
    pub = owner.create_publisher(EncoderCount, '/counts', RELIABLE)
    _matched(pub)
    before = time.time_ns()
    _send(pub, range(10, 15))
    taken = _take(counts, 5)
    assert [m.count for m, _ in taken] == [10, 11, 12, 13, 14]
    sequences = [info.sequence for _, info in taken]
    assert sequences == list(range(sequences[0], sequences[0] + 5))
    for _, info in taken:
        assert before <= info.source_ns <= info.received_ns <= time.time_ns()
    assert counts.take_all() == []
    assert (counts.taken, counts.lost) == (5, 0)
    assert counts.publisher_count() == 1


def test_take_newest_empties_the_queue(nodes):
    owner, intake = nodes
    counts = PolledSubscription(intake, EncoderCount, '/counts', RELIABLE)
    pub = owner.create_publisher(EncoderCount, '/counts', RELIABLE)
    _matched(pub)
    _send(pub, [1, 2, 3])
    time.sleep(0.2)  # all three delivered (reliable, same host)
    newest, _ = counts.take_newest()
    assert newest.count == 3 and counts.taken == 3
    assert counts.take_newest() is None


def test_messages_a_full_queue_overwrote_are_counted_lost(nodes):
    owner, intake = nodes
    depth_2 = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
    counts = PolledSubscription(intake, EncoderCount, '/counts', depth_2)
    pub = owner.create_publisher(EncoderCount, '/counts', RELIABLE)
    _matched(pub)
    _send(pub, [0])
    assert len(_take(counts, 1)) == 1
    _send(pub, range(1, 7))  # 6 messages into a queue of 2
    time.sleep(0.2)
    assert [m.count for m, _ in counts.take_all()] == [5, 6]
    assert (counts.taken, counts.lost) == (3, 4)


def test_wait_times_out_without_holding_the_interpreter(nodes):
    _, intake = nodes
    counts = PolledSubscription(intake, EncoderCount, '/counts', RELIABLE)
    result = []
    waiter = threading.Thread(target=lambda: result.append(counts.wait(0.3)))
    start = time.monotonic()
    waiter.start()
    spins = 0
    while waiter.is_alive():
        spins += 1
    assert result == [False]
    assert 0.29 <= time.monotonic() - start < 1.0
    assert spins > 10_000  # this thread ran during the wait


def test_wait_returns_when_a_message_arrives(nodes):
    owner, intake = nodes
    counts = PolledSubscription(intake, EncoderCount, '/counts', RELIABLE)
    pub = owner.create_publisher(EncoderCount, '/counts', RELIABLE)
    _matched(pub)
    threading.Timer(0.1, _send, (pub, [7])).start()
    start = time.monotonic()
    assert counts.wait(5.0)
    assert time.monotonic() - start < 2.0
    assert [m.count for m, _ in counts.take_all()] == [7]


def test_the_owners_executor_does_not_take_polled_messages(nodes):
    owner, intake = nodes
    counts = PolledSubscription(intake, EncoderCount, '/counts', RELIABLE)
    callbacks = []
    owner.create_subscription(EncoderCount, '/counts', callbacks.append, RELIABLE)
    pub = owner.create_publisher(EncoderCount, '/counts', RELIABLE)
    deadline = time.monotonic() + 5.0
    while pub.get_subscription_count() < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    executor = SingleThreadedExecutor(context=owner.context)
    executor.add_node(owner)
    _send(pub, [1, 2])
    spin_until(executor, lambda: len(callbacks) >= 2, 2.0)
    executor.shutdown()
    assert [m.count for m in callbacks] == [1, 2]
    assert [m.count for m, _ in counts.take_all()] == [1, 2]


def test_the_intake_node_is_hidden_beside_its_owner(nodes):
    owner, intake = nodes
    assert intake.get_name() == '_intake_owner_intake'
    assert intake.get_namespace() == owner.get_namespace()


def test_interleaved_publishers_are_not_counted_as_loss(nodes):
    owner, intake = nodes
    counts = PolledSubscription(intake, EncoderCount, '/counts', RELIABLE)
    first = owner.create_publisher(EncoderCount, '/counts', RELIABLE)
    second = owner.create_publisher(EncoderCount, '/counts', RELIABLE)
    _matched(first)
    _matched(second)
    _send(first, range(50))  # the first publisher's sequence runs ahead
    assert len(_take(counts, 50)) == 50
    for _ in range(5):
        _send(second, [1])
        _send(first, [2])
    assert len(_take(counts, 10)) == 10
    assert counts.lost == 0
