"""In-process tests of the replay node."""

from __future__ import annotations

from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

from eha_common.testing import spin_until
from eha_msgs.msg import ControllerState, MotorCommand, Reference
from eha_sim.bags.store import BagRecorder, open_bag
from eha_sim.replay_node import ReplayNode, main

N = 40
REFERENCES = [(i // 10) * 2.5e-6 for i in range(N)]  # a staircase of 2.5 um steps


@pytest.fixture
def bag(tmp_path: Path) -> Path:
    path = tmp_path / 'run'
    with BagRecorder(path, {'scenario': 'replay_test'}, start_time_ns=0) as recorder:
        recorder.add_topic('/eha/controller/state', 'eha_msgs/msg/ControllerState')
        recorder.add_topic('/eha/motor_command', 'eha_msgs/msg/MotorCommand')
        for i, reference in enumerate(REFERENCES):
            t = (i + 1) * 1_000_000
            state = ControllerState(controller='fuzzy', reference=reference, position=i * 1e-7)
            recorder.write('/eha/controller/state', t, serialize_message(state))
            recorder.write('/eha/motor_command', t + 1, serialize_message(
                MotorCommand(demand_volts=i * 0.1)))
    return path


def _recorded(path: Path) -> list[tuple[str, bytes]]:
    with open_bag(path) as reader:
        return [(c.topic, bytes(d)) for c, _, d in reader.messages()
                if c.topic in ('/eha/controller/state', '/eha/motor_command')]


def _run(context: rclpy.Context, replay: ReplayNode, listener: Node, done: object) -> None:
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(listener)
    executor.add_node(replay)
    spin_until(executor, done, 10.0)
    executor.shutdown()


def test_replays_every_message_in_order(context: rclpy.Context, bag: Path) -> None:
    received: list[tuple[str, bytes]] = []
    listener = Node('listener', context=context)
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    for topic, msgtype in (('/eha/controller/state', ControllerState),
                           ('/eha/motor_command', MotorCommand)):
        listener.create_subscription(
            msgtype, topic, lambda data, topic=topic: received.append((topic, data)), qos,
            raw=True)
    replay = ReplayNode(context=context, parameter_overrides=[
        Parameter('bag_path', value=str(bag)), Parameter('rate', value=0.0),
        Parameter('topics', value=['/eha/controller/state', '/eha/motor_command']),
    ])
    _run(context, replay, listener, lambda: len(received) >= 2 * N)
    assert replay.finished
    assert replay.published == 2 * N
    assert received == _recorded(bag)
    replay.destroy_node()
    listener.destroy_node()


def test_reference_only_replays_the_recorded_reference(context: rclpy.Context, bag: Path) -> None:
    references: list[Reference] = []
    listener = Node('listener', context=context)
    listener.create_subscription(Reference, '/eha/reference', references.append,
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    replay = ReplayNode(context=context, parameter_overrides=[
        Parameter('bag_path', value=str(bag)), Parameter('rate', value=1.0),  # recorded timing
        Parameter('reference_only', value=True), Parameter('loop', value=True),
    ])
    _run(context, replay, listener, lambda: len(references) >= 2 * N)
    assert not replay.finished  # looping
    assert [x.position for x in references[:2 * N]] == REFERENCES * 2
    assert {x.header.frame_id for x in references} == {'eha_load'}
    replay.destroy_node()
    listener.destroy_node()


def test_main_rejects_an_incomplete_bag_and_a_missing_topic(tmp_path: Path, bag: Path) -> None:
    killed = tmp_path / 'killed'
    killed.mkdir()
    (killed / 'killed.mcap').write_bytes(b'\x89MCAP0\r\n')
    assert main(['replay', str(killed)]) == 1
    assert main(['replay', str(bag), '--topics', '/eha/sim/truth']) == 2
