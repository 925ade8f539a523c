"""Tests of the node-test support (eha_common.testing): domains, the context, spinning."""

import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String

from eha_common.testing import DOMAIN_IDS, domain_id, graph_mismatches, spin_for, spin_until
from eha_common.topics import (
    LATCHED_QOS,
    READING_TOPIC,
    RELIABLE_QOS,
    SENSOR_DATA_QOS,
    SERIAL_PORT_TOPIC,
)
from eha_msgs.msg import EncoderReading


def test_domains_differ_from_call_to_call():
    drawn = [domain_id() for _ in range(50)]
    assert len(set(drawn)) == 50
    assert set(drawn) <= set(DOMAIN_IDS)


def test_the_context_is_initialised_on_a_test_domain(context):
    assert context.ok()
    assert context.get_domain_id() in DOMAIN_IDS


def test_spin_until_returns_once_a_callback_made_it_true(context):
    node = Node('spun', context=context)
    fired = []
    node.create_timer(0.02, lambda: fired.append(1))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    assert spin_until(executor, lambda: fired, 5.0)
    start = time.monotonic()
    assert not spin_until(executor, lambda: False, 0.05)
    assert time.monotonic() - start >= 0.05
    before = len(fired)
    start = time.monotonic()
    spin_for(executor, 0.1)
    assert time.monotonic() - start >= 0.1
    assert len(fired) > before  # the timer kept firing while spun
    executor.shutdown()
    node.destroy_node()


def test_graph_mismatches_names_what_differs(context):
    node = rclpy.create_node('publisher', context=context)
    node.create_publisher(EncoderReading, READING_TOPIC, SENSOR_DATA_QOS)
    node.create_publisher(String, SERIAL_PORT_TOPIC, LATCHED_QOS)
    assert graph_mismatches(node) == []
    node.create_publisher(EncoderReading, '/eha/unlisted', SENSOR_DATA_QOS)
    node.create_publisher(String, '/eha/motor_command', RELIABLE_QOS)
    other = rclpy.create_node('reliable_reading', context=context)
    other.create_publisher(EncoderReading, READING_TOPIC, RELIABLE_QOS)
    assert graph_mismatches(node) == [
        '/eha/unlisted: not in GRAPH_TOPICS',
        '/eha/motor_command: std_msgs/msg/String, GRAPH_TOPICS says eha_msgs/msg/MotorCommand',
    ]
    assert graph_mismatches(other) == [
        '/eha/encoder/reading: reliability RELIABLE, GRAPH_TOPICS says BEST_EFFORT']
    node.destroy_node()
    other.destroy_node()
