"""In-process and subprocess tests of the recorder node."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data

import eha_sim
from eha_common.topics import METADATA_TOPIC
from eha_msgs.msg import ControllerState, EncoderReading
from eha_sim.bags.store import GRAPH_TOPICS, bag_summary, open_bag, read_topic
from eha_sim.recorder_node import RecorderNode

DOMAIN_ID = random.Random(os.getpid()).randrange(120, 200)
METADATA = {'scenario': 'recorder_test', 'controller': 'proportional', 'seed': 3,
            'parameters': {'kp': 585.0}}
TOPICS = ['/eha/encoder/reading', '/eha/controller/state', METADATA_TOPIC]


@pytest.fixture
def context() -> rclpy.Context:
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN_ID)
    yield context
    rclpy.try_shutdown(context=context)


def _spin_until(executor: SingleThreadedExecutor, done: object, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)


def test_records_published_messages(context: rclpy.Context, tmp_path: Path) -> None:
    path = tmp_path / 'run'
    recorder = RecorderNode(context=context, parameter_overrides=[
        Parameter('bag_path', value=str(path)),
        Parameter('metadata_json', value=json.dumps(METADATA)),
        Parameter('topics', value=TOPICS),
        Parameter('flush_period', value=0.1),
    ])
    source = Node('source', context=context)
    readings = source.create_publisher(
        EncoderReading, '/eha/encoder/reading', qos_profile_sensor_data)
    states = source.create_publisher(ControllerState, '/eha/controller/state', 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(recorder)
    executor.add_node(source)
    _spin_until(executor, lambda: min(readings.get_subscription_count(),
                                      states.get_subscription_count()))
    for i in range(50):
        readings.publish(EncoderReading(position=i * 50e-9, raw_count=i, resolution=50e-9))
        states.publish(ControllerState(controller='proportional', reference=1e-5,
                                       position=i * 50e-9, gain=585.0))
        executor.spin_once(timeout_sec=0.002)
    _spin_until(executor, lambda: all(
        recorder.counters[x].received == 50 for x in TOPICS[:2]))
    status = recorder.diagnostic_status()
    assert status.level == DiagnosticStatus.OK
    assert {x.key: x.value for x in status.values}[
        '/eha/controller/state received/written/lost/write_errors'] == '50/50/0/0'
    executor.shutdown()
    recorder.destroy_node()
    source.destroy_node()

    summary = bag_summary(path)
    assert summary.complete
    assert {x.name: x.message_count for x in summary.topics} == {
        METADATA_TOPIC: 1, '/eha/encoder/reading': 50, '/eha/controller/state': 50}
    assert summary.metadata == {**METADATA, 'software_version': eha_sim.bags.store.software_version()}
    assert [x.raw_count for _, x in read_topic(path, '/eha/encoder/reading')] == list(range(50))
    assert [x.position for _, x in read_topic(path, '/eha/controller/state')] == [
        i * 50e-9 for i in range(50)]
    with open_bag(path) as reader:
        qos = reader.topics['/eha/encoder/reading'].connections[0].ext.offered_qos_profiles
    assert qos[0].reliability.name == 'BEST_EFFORT'


@pytest.mark.parametrize(('name', 'value', 'reason'), [
    ('topics', ['/eha/nope'], 'not graph topics'),
    ('metadata_json', '[1, 2]', 'JSON object'),
    ('metadata_json', '{seed: 1}', 'not JSON'),
    ('flush_period', 0.0, 'flush_period'),
])
def test_rejects_bad_parameters(
    context: rclpy.Context, tmp_path: Path, name: str, value: object, reason: str
) -> None:
    overrides = [Parameter('bag_path', value=str(tmp_path / 'run')), Parameter(name, value=value)]
    with pytest.raises(ParameterException, match=reason):
        RecorderNode(context=context, parameter_overrides=overrides)
    assert not (tmp_path / 'run').exists()


def test_sigterm_closes_the_bag(tmp_path: Path) -> None:
    path = tmp_path / 'run'
    env = {**os.environ, 'ROS_DOMAIN_ID': str(DOMAIN_ID), 'PYTHONPATH': os.pathsep.join(
        [str(Path(eha_sim.__file__).parents[1]), os.environ.get('PYTHONPATH', '')])}
    child = subprocess.Popen([
        sys.executable, '-c', 'import sys; from eha_sim.recorder_node import main; '
        'sys.exit(main(sys.argv))', '--ros-args', '-p', f'bag_path:={path}',
        '-p', 'metadata_json:=\'{"seed": 5}\'',  # quoted: a YAML string, not a map
    ], env=env, stderr=subprocess.PIPE)
    def topics_added() -> int:  # recording.json lists each topic as it is added
        sidecar = path / 'recording.json'
        return len(json.loads(sidecar.read_text())['topics']) if sidecar.exists() else 0

    deadline = time.monotonic() + 15.0
    while topics_added() < len(GRAPH_TOPICS) and time.monotonic() < deadline:
        assert child.poll() is None, child.stderr.read().decode()
        time.sleep(0.05)
    time.sleep(0.3)
    child.send_signal(signal.SIGTERM)
    assert child.wait(timeout=10.0) == 0, child.stderr.read().decode()
    summary = bag_summary(path)
    assert summary.complete
    assert summary.metadata['seed'] == 5
    assert {x.name for x in summary.topics} == set(GRAPH_TOPICS)
