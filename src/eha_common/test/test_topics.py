"""Tests of the graph's topic list (eha_common.topics) against rclpy and the message types."""

import pytest
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

from eha_common import topics
from eha_common.topics import GRAPH_TOPICS, find_topic, message_class, with_depth

NAMES = [value for name, value in vars(topics).items() if name.endswith('_TOPIC')]


def test_every_topic_name_is_in_the_graph_once():
    listed = [topic.name for topic in GRAPH_TOPICS]
    assert len(listed) == len(set(listed))
    assert sorted(listed) == sorted(NAMES)
    assert all(name.startswith('/') for name in listed)


@pytest.mark.parametrize('topic', GRAPH_TOPICS, ids=lambda topic: topic.name)
def test_each_type_is_a_message_class_of_that_name(topic):
    cls = message_class(topic.msgtype)
    package, _, name = topic.msgtype.split('/')
    assert cls.__name__ == name
    assert cls.__module__.split('.')[0] == package
    assert find_topic(topic.name) is topic


def test_an_unknown_topic_is_not_found():
    assert find_topic('/eha/nope') is None


def test_profiles_as_the_graph_needs_them():
    # The count is rclpy's own sensor-data profile; the reading the same at depth 10.
    assert topics.COUNT_QOS == qos_profile_sensor_data
    assert topics.SENSOR_DATA_QOS == with_depth(qos_profile_sensor_data, 10)
    assert topics.NEWEST_READING_QOS == with_depth(topics.SENSOR_DATA_QOS, 1)
    assert topics.TRUTH_QOS == with_depth(topics.RELIABLE_QOS, 100)
    latched = topics.LATCHED_QOS
    assert (latched.durability, latched.reliability, latched.depth) == (
        DurabilityPolicy.TRANSIENT_LOCAL, ReliabilityPolicy.RELIABLE, 1)


def test_with_depth_changes_the_depth_only():
    deep = with_depth(topics.LATCHED_QOS, 500)
    assert deep.depth == 500
    assert deep.history == HistoryPolicy.KEEP_LAST
    assert (deep.reliability, deep.durability) == (
        topics.LATCHED_QOS.reliability, topics.LATCHED_QOS.durability)
    assert topics.LATCHED_QOS.depth == 1
