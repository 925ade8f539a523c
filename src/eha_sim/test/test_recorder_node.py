"""In-process and subprocess tests of the recorder node."""

from __future__ import annotations

import json
import os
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

import eha_sim
from eha_common.testing import domain_id, graph_mismatches, spin_until
from eha_common.topics import (
    GRAPH_TOPICS,
    METADATA_TOPIC,
    READING_TOPIC,
    RELIABLE_QOS,
    SENSOR_DATA_QOS,
    STATE_TOPIC,
)
from eha_msgs.msg import ControllerState, EncoderReading
from eha_sim.bags.store import BAG_TOPICS, bag_summary, open_bag, read_topic, software_version
from eha_sim.recorder_node import RecorderNode

METADATA = {'scenario': 'recorder_test', 'controller': 'proportional', 'seed': 3,
            'parameters': {'kp': 585.0}}
TOPICS = [READING_TOPIC, STATE_TOPIC, METADATA_TOPIC]


def test_records_published_messages(context: rclpy.Context, tmp_path: Path) -> None:
    path = tmp_path / 'run'
    recorder = RecorderNode(context=context, parameter_overrides=[
        Parameter('bag_path', value=str(path)),
        Parameter('metadata_json', value=json.dumps(METADATA)),
        Parameter('topics', value=TOPICS),
        Parameter('flush_period', value=0.1),
    ])
    source = Node('source', context=context)
    readings = source.create_publisher(EncoderReading, READING_TOPIC, SENSOR_DATA_QOS)
    states = source.create_publisher(ControllerState, STATE_TOPIC, RELIABLE_QOS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(recorder)
    executor.add_node(source)
    assert spin_until(executor, lambda: min(readings.get_subscription_count(),
                                            states.get_subscription_count()), 10.0)
    assert graph_mismatches(recorder) == []
    for i in range(50):
        readings.publish(EncoderReading(position=i * 50e-9, raw_count=i, resolution=50e-9))
        states.publish(ControllerState(controller='proportional', reference=1e-5,
                                       position=i * 50e-9, gain=585.0))
        executor.spin_once(timeout_sec=0.002)
    spin_until(executor, lambda: all(
        recorder.counters[x].received == 50 for x in TOPICS[:2]), 10.0)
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
    assert summary.metadata == {**METADATA, 'software_version': software_version()}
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
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id()), 'PYTHONPATH': os.pathsep.join(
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
    assert {x.name for x in summary.topics} == {x.name for x in GRAPH_TOPICS}
    with open_bag(path) as reader:
        offered = {x.topic: x.ext.offered_qos_profiles for x in reader.connections}
    assert offered == {name: [spec.qos] for name, spec in BAG_TOPICS.items()}


def test_a_full_disk_is_one_error_line_and_the_bag_stays_readable(tmp_path: Path) -> None:
    """RLIMIT_FSIZE as a full disk: one ERROR line, exit 1, the bag closed as flushed."""
    path, limit = tmp_path / 'run', 64 * 1024
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id()), 'PYTHONPATH': os.pathsep.join(
        [str(Path(eha_sim.__file__).parents[1]), os.environ.get('PYTHONPATH', '')])}

    def full_disk() -> None:  # python ignores SIGXFSZ: a write past the limit is EFBIG
        import resource  # noqa: PLC0415 (in the child only)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    # its own 100 Hz diagnostics fill the first second's chunk past the limit
    done = subprocess.run([
        sys.executable, '-c', 'import sys; from eha_sim.recorder_node import main; '
        'sys.exit(main(sys.argv))', '--ros-args', '-p', f'bag_path:={path}',
        '-p', 'diagnostics_period:=0.01', '-p', 'metadata_json:=\'{"seed": 6}\'',
    ], env=env, capture_output=True, text=True, timeout=60, preexec_fn=full_disk, check=False)
    assert done.returncode == 1, done.stderr
    said = [x for x in done.stderr.splitlines() if '[ERROR]' in x or '[FATAL]' in x]
    assert len(said) == 1, done.stderr
    assert f'bag {path} could not be written: [Errno 27] File too large' in said[0]
    assert 'Traceback' not in done.stderr
    assert (path / 'run.mcap').stat().st_size <= limit
    summary = bag_summary(path)
    assert summary.complete
    assert summary.metadata['seed'] == 6
    with open_bag(path) as reader:
        assert reader.message_count == sum(x.message_count for x in summary.topics) >= 1


def test_a_stop_that_finds_the_disk_full_exits_1_with_one_error_line(tmp_path: Path) -> None:
    """SIGINT with the bag's first chunk unwritable: the stop's write fails, exit 1."""
    path, limit = tmp_path / 'run', 32 * 1024
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id()), 'PYTHONPATH': os.pathsep.join(
        [str(Path(eha_sim.__file__).parents[1]), os.environ.get('PYTHONPATH', '')])}

    def full_disk() -> None:
        import resource  # noqa: PLC0415 (in the child only)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    # No flush while running: the 100 Hz diagnostics wait in memory until the stop writes them.
    child = subprocess.Popen([
        sys.executable, '-c', 'import sys; from eha_sim.recorder_node import main; '
        'sys.exit(main(sys.argv))', '--ros-args', '-p', f'bag_path:={path}',
        '-p', 'diagnostics_period:=0.01', '-p', 'flush_period:=60.0',
    ], env=env, stderr=subprocess.PIPE, text=True, preexec_fn=full_disk)
    time.sleep(4.0)
    assert child.poll() is None, child.stderr.read()
    child.send_signal(signal.SIGINT)
    assert child.wait(timeout=30.0) == 1
    stderr = child.stderr.read()
    said = [x for x in stderr.splitlines() if '[ERROR]' in x or '[FATAL]' in x]
    assert len(said) == 1, stderr
    assert f'bag {path} could not be written: [Errno 27] File too large' in said[0]
    assert 'Traceback' not in stderr
