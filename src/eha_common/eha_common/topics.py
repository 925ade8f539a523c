"""Every topic of the EHA graph: its name, message type and QoS, and the load's frame id.

Nodes, the recorder, the replay and the bag writer take names and profiles from here;
:data:`GRAPH_TOPICS` lists the graph with the QoS its publishers offer.
"""

from __future__ import annotations

import importlib
from typing import NamedTuple

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

READING_TOPIC = '/eha/encoder/reading'
"""Load position from the encoder card (``eha_msgs/EncoderReading``, 1 kHz)."""
COUNT_TOPIC = '/eha/sim/encoder_count'
"""The simulated card's raw counter (``eha_msgs/EncoderCount``), for the encoder's sim backend."""
COMMAND_TOPIC = '/eha/motor_command'
"""Motor demand from the controller to the amplifier (``eha_msgs/MotorCommand``)."""
STATE_TOPIC = '/eha/controller/state'
"""The controller's state at every tick (``eha_msgs/ControllerState``)."""
REFERENCE_TOPIC = '/eha/reference'
"""External position reference (``eha_msgs/Reference``, controller ``reference:=topic``)."""
TRUTH_TOPIC = '/eha/sim/truth'
"""The simulated plant's ground truth (``eha_msgs/PlantTruth``)."""
PRESSURE_TOPIC = '/eha/pressure'
"""Chamber pressure difference from the transducer (``eha_msgs/PressureReading``, 1 kHz)."""
SERIAL_PORT_TOPIC = '/eha/sim/serial_port'
"""Path of the simulator's pty that stands for the amplifier's RS232 port (latched)."""
STATUS_TOPIC = '/eha/amplifier/status'
"""Status of the amplifier's serial link (``eha_msgs/AmplifierStatus``)."""
DIAGNOSTICS_TOPIC = '/diagnostics'
"""Every node's ``diagnostic_msgs/DiagnosticArray``, 1 Hz."""
METADATA_TOPIC = '/eha/experiment/metadata'
"""A recorded run's metadata as JSON (``std_msgs/String``, latched), in bags only."""

LOAD_FRAME_ID = 'eha_load'
"""Frame of load positions (REP 103: metres along the actuator's axis)."""

SENSOR_DATA_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
"""Sensor data, depth 10: the encoder reading's publisher."""
NEWEST_READING_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
"""Sensor data, depth 1: a consumer to whom only the newest reading matters."""
COUNT_QOS = qos_profile_sensor_data
"""rclpy's sensor-data profile (depth 5): the simulated counter."""
RELIABLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
"""Reliable, volatile, depth 10 (also the ROS default profile)."""
TRUTH_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
"""Reliable, depth 100: a tick's truth is not lost to a slow subscriber."""
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Reliable, transient local, depth 1: published once, delivered to late subscribers."""


class Topic(NamedTuple):
    """A graph topic: name, message type (``pkg/msg/Name``) and the QoS its publisher offers."""

    name: str
    msgtype: str
    qos: QoSProfile


GRAPH_TOPICS: tuple[Topic, ...] = (
    Topic(READING_TOPIC, 'eha_msgs/msg/EncoderReading', SENSOR_DATA_QOS),
    Topic(COUNT_TOPIC, 'eha_msgs/msg/EncoderCount', COUNT_QOS),
    Topic(COMMAND_TOPIC, 'eha_msgs/msg/MotorCommand', RELIABLE_QOS),
    Topic(STATE_TOPIC, 'eha_msgs/msg/ControllerState', RELIABLE_QOS),
    Topic(REFERENCE_TOPIC, 'eha_msgs/msg/Reference', RELIABLE_QOS),
    Topic(TRUTH_TOPIC, 'eha_msgs/msg/PlantTruth', RELIABLE_QOS),
    Topic(PRESSURE_TOPIC, 'eha_msgs/msg/PressureReading', COUNT_QOS),
    Topic(SERIAL_PORT_TOPIC, 'std_msgs/msg/String', LATCHED_QOS),
    Topic(STATUS_TOPIC, 'eha_msgs/msg/AmplifierStatus', RELIABLE_QOS),
    Topic(DIAGNOSTICS_TOPIC, 'diagnostic_msgs/msg/DiagnosticArray', RELIABLE_QOS),
    Topic(METADATA_TOPIC, 'std_msgs/msg/String', LATCHED_QOS),
)
"""Every topic of the graph and of its bags (docs/architecture.md).

The QoS is what a subscriber matches and a bag records; the plant's truth publisher keeps
a deeper history (:data:`TRUTH_QOS`) with the same reliability and durability.
"""


def find_topic(name: str) -> Topic | None:
    """Return the graph topic called ``name``, None when it is not one."""
    return next((topic for topic in GRAPH_TOPICS if topic.name == name), None)


def with_depth(qos: QoSProfile, depth: int) -> QoSProfile:
    """Return ``qos``'s history, reliability and durability with a history of ``depth``."""
    return QoSProfile(history=qos.history, depth=depth, reliability=qos.reliability,
                      durability=qos.durability)


def message_class(msgtype: str) -> type:
    """Return the rclpy message class of a ``pkg/msg/Name`` type."""
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


__all__ = [
    'COMMAND_TOPIC', 'COUNT_QOS', 'COUNT_TOPIC', 'DIAGNOSTICS_TOPIC', 'GRAPH_TOPICS',
    'LATCHED_QOS', 'LOAD_FRAME_ID', 'METADATA_TOPIC', 'NEWEST_READING_QOS', 'READING_TOPIC',
    'REFERENCE_TOPIC', 'RELIABLE_QOS', 'SENSOR_DATA_QOS', 'SERIAL_PORT_TOPIC', 'STATE_TOPIC',
    'STATUS_TOPIC', 'TRUTH_QOS', 'TRUTH_TOPIC', 'Topic', 'find_topic', 'message_class',
    'with_depth',
]
