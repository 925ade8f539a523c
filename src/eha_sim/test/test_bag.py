"""Tests of eha_sim.bags.store and the eha_bag CLI against rosbags, mcap, rclpy and rosidl."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from mcap.reader import make_reader
from mcap.records import Channel, Message
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from std_msgs.msg import String

import eha_sim
from eha_common.topics import GRAPH_TOPICS, METADATA_TOPIC
from eha_msgs.msg import ControllerState, EncoderReading, MotorCommand, Reference
from eha_sim.bags import store as bagmod
from eha_sim.bags.store import (
    BagRecorder,
    IncompleteBagError,
    bag_qos,
    bag_summary,
    complete_records,
    eha_typestore,
    node_qos,
    open_bag,
    read_topic,
    recover_bag,
    topic_arrays,
)
from eha_sim.bags.tool import main as eha_bag

METADATA = {
    'scenario': 'step_10um',
    'controller': 'switched_gain',
    'parameters': {'kp': 585.0, 'switched_gain': 3000.0, 'switched_gain_threshold': 5e-6},
    'seed': 42,
}


# (reliability, durability, depth) each graph topic's publisher offers (docs/architecture.md)
OFFERED = {
    '/eha/encoder/reading': ('best_effort', 'volatile', 10),
    '/eha/sim/encoder_count': ('best_effort', 'volatile', 5),  # rclpy's sensor-data profile
    '/eha/motor_command': ('reliable', 'volatile', 10),
    '/eha/controller/state': ('reliable', 'volatile', 10),
    '/eha/reference': ('reliable', 'volatile', 10),
    '/eha/sim/truth': ('reliable', 'volatile', 10),
    '/eha/pressure': ('best_effort', 'volatile', 5),  # the pressure transducer, as the counter
    '/eha/sim/serial_port': ('reliable', 'transient_local', 1),
    '/eha/amplifier/status': ('reliable', 'volatile', 10),
    '/diagnostics': ('reliable', 'volatile', 10),
    METADATA_TOPIC: ('reliable', 'transient_local', 1),
}
INFINITE = {'sec': 9223372036, 'nsec': 854775807}  # how rosbag2 writes an unset duration


def _state(i: int) -> ControllerState:
    msg = ControllerState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + i // 1000, (i % 1000) * 1_000_000
    msg.header.frame_id = 'eha_load'
    msg.controller = 'switched_gain'
    msg.reference = 10e-6
    msg.position = i * 50e-9
    msg.error = msg.reference - msg.position
    msg.gain = 585.0 if abs(msg.error) > 5e-6 else 3000.0
    msg.output = msg.gain * msg.error
    msg.fault = i == 3
    msg.fault_reason = 'limit' if msg.fault else ''
    return msg


def _messages_on_disk(mcap_path: Path, topic: str | None = None) -> list[Message]:
    records = list(complete_records(mcap_path))
    ids = {x.id for x in records if isinstance(x, Channel) and topic in (None, x.topic)}
    return [x for x in records if isinstance(x, Message) and x.channel_id in ids]


def test_eha_types_hash_like_rosidl() -> None:
    typestore = eha_typestore()
    share = Path(get_package_share_directory('eha_msgs')) / 'msg'
    names = sorted(x.stem for x in share.glob('*.msg'))
    assert names == ['AmplifierStatus', 'ControllerState', 'EncoderCount', 'EncoderReading',
                     'MotorCommand', 'PlantTruth', 'PressureReading', 'Reference']
    for name in names:
        hashes = json.loads((share / f'{name}.json').read_text())['type_hashes']
        msgtype = f'eha_msgs/msg/{name}'
        expected = next(x['hash_string'] for x in hashes if x['type_name'] == msgtype)
        assert typestore.hash_rihs01(msgtype) == expected


def test_round_trip_with_anyreader_mcap_and_rclpy(tmp_path: Path) -> None:
    path = tmp_path / 'run'
    states = [_state(i) for i in range(20)]
    cdr = [serialize_message(x) for x in states]  # rclpy leaves padding uninitialised: keep it
    command = MotorCommand(demand_volts=-2.5, clamped=False, threshold_raised=True)
    typestore = eha_typestore()
    rosbags_command = typestore.types['eha_msgs/msg/MotorCommand'](
        typestore.types['std_msgs/msg/Header'](
            typestore.types['builtin_interfaces/msg/Time'](0, 0), ''),
        -2.5, False, True, False)
    with BagRecorder(path, METADATA, start_time_ns=1_000) as recorder:
        recorder.add_topic('/eha/controller/state', 'eha_msgs/msg/ControllerState')
        recorder.add_topic('/eha/motor_command', 'eha_msgs/msg/MotorCommand')
        for i, data in enumerate(cdr):
            recorder.write('/eha/controller/state', 2_000 + i * 1_000_000, data)
        recorder.write('/eha/motor_command', 3_000, rosbags_command)

    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['run.mcap']
    assert {k: json.loads(v) for k, v in info['custom_data'].items()} == {
        **METADATA, 'software_version': bagmod.software_version()}

    with AnyReader([path]) as reader:  # only the bag's own schemas, no default typestore
        assert reader.topics['/eha/controller/state'].msgcount == 20
        got = [reader.deserialize(d, c.msgtype)
               for c, _, d in reader.messages() if c.topic == '/eha/controller/state']
        metadata = [reader.deserialize(d, c.msgtype).data
                    for c, _, d in reader.messages() if c.topic == METADATA_TOPIC]
    assert [(x.position, x.error, x.gain, x.fault, x.fault_reason) for x in got] == [
        (x.position, x.error, x.gain, x.fault, x.fault_reason) for x in states]
    assert got[5].header.stamp.nanosec == states[5].header.stamp.nanosec
    assert json.loads(metadata[0])['parameters'] == METADATA['parameters']

    with (path / 'run.mcap').open('rb') as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        schemas = {x.name: x.encoding for x in summary.schemas.values()}
        assert schemas == {'std_msgs/msg/String': 'ros2msg',
                           'eha_msgs/msg/ControllerState': 'ros2msg',
                           'eha_msgs/msg/MotorCommand': 'ros2msg'}
        assert {x.message_encoding for x in summary.channels.values()} == {'cdr'}
        assert summary.statistics.message_count == 22
        data = {}
        for _, channel, message in reader.iter_messages():
            data.setdefault(channel.topic, []).append(message.data)
    assert data['/eha/controller/state'] == cdr
    # rosbags' CDR decodes in rclpy (bytes differ only in rclpy's uninitialised padding)
    assert deserialize_message(data['/eha/motor_command'][0], MotorCommand) == command
    assert deserialize_message(data[METADATA_TOPIC][0], String).data == json.dumps(
        {**METADATA, 'software_version': bagmod.software_version()}, sort_keys=True)


def test_write_columns_decodes_with_rclpy(tmp_path: Path) -> None:
    n = 1000
    times = np.arange(n, dtype=np.int64) * 1_000_000 + 5_000_000_123
    position = np.sin(np.arange(n) * 1e-2) * 1e-5
    raw = np.arange(n, dtype=np.uint32) * 7
    with BagRecorder(tmp_path / 'b', METADATA, start_time_ns=0) as recorder:
        written = recorder.write_columns(
            '/eha/encoder/reading', 'eha_msgs/msg/EncoderReading', times,
            {'header.frame_id': 'eha_load', 'position': position, 'raw_count': raw,
             'resolution': 50e-9})
    assert written == n
    with (tmp_path / 'b' / 'b.mcap').open('rb') as stream:
        messages = make_reader(stream).iter_messages(topics=['/eha/encoder/reading'])
        decoded = [(m.log_time, deserialize_message(m.data, EncoderReading))
                   for _, _, m in messages]
    assert [t for t, _ in decoded] == times.tolist()
    assert [x.position for _, x in decoded] == position.tolist()
    assert [x.raw_count for _, x in decoded] == raw.tolist()
    assert {x.resolution for _, x in decoded} == {50e-9}
    assert {x.header.frame_id for _, x in decoded} == {'eha_load'}
    assert [x.header.stamp.sec * 1_000_000_000 + x.header.stamp.nanosec
            for _, x in decoded] == times.tolist()
    t, columns = topic_arrays(tmp_path / 'b', '/eha/encoder/reading', ['position', 'raw_count'])
    np.testing.assert_array_equal(t, times)
    np.testing.assert_array_equal(columns['position'], position)


@pytest.mark.parametrize(('columns', 'match'), [
    ({'header.frame_id': '', 'position': 0.0, 'raw_count': 1}, 'needs resolution'),
    ({'header.frame_id': '', 'position': 0.0, 'raw_count': 1, 'resolution': 1.0, 'x': 1},
     'no field x'),
    ({'header.frame_id': '', 'position': 0.0, 'raw_count': np.ones(3), 'resolution': 1.0},
     'uint32 field got float64'),
    ({'header.frame_id': '', 'position': np.zeros(2), 'raw_count': 1, 'resolution': 1.0},
     '2 values for 3 timestamps'),
    ({'header.frame_id': '', 'position': 0.0, 'raw_count': -1, 'resolution': 1.0},
     'outside the range of uint32'),
])
def test_write_columns_rejects_bad_columns(tmp_path: Path, columns: dict, match: str) -> None:
    with BagRecorder(tmp_path / 'b', {}) as recorder, pytest.raises(ValueError, match=match):
        recorder.write_columns('/eha/encoder/reading', 'eha_msgs/msg/EncoderReading',
                               np.arange(3), columns)


def test_recorder_rejects_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match='flush_period'):
        BagRecorder(tmp_path / 'a', {}, flush_period=0.0)
    with pytest.raises(ValueError, match='metadata'):
        BagRecorder(tmp_path / 'b', {'seed': object()})
    (tmp_path / 'c').mkdir()
    with pytest.raises(ValueError, match='exists'):
        BagRecorder(tmp_path / 'c', {})
    with BagRecorder(tmp_path / 'd', {}) as recorder:
        with pytest.raises(ValueError, match='not a known type'):
            recorder.add_topic('/x', 'eha_msgs/msg/Nope')
        recorder.add_topic('/eha/reference', 'eha_msgs/msg/Reference')
        with pytest.raises(ValueError, match='recorded as'):
            recorder.add_topic('/eha/reference', 'std_msgs/msg/String')
        with pytest.raises(ValueError, match='add_topic first'):
            recorder.write('/eha/motor_command', 0, b'')


def test_flush_puts_messages_on_disk_through_rosbags_internals(tmp_path: Path) -> None:
    """A rosbags release that moves McapWriter.close_chunk/bio makes this fail loudly."""
    path = tmp_path / 'b'
    recorder = BagRecorder(path, METADATA, flush_period=1.0, start_time_ns=0)
    recorder.add_topic('/eha/controller/state', 'eha_msgs/msg/ControllerState')
    assert len(_messages_on_disk(path / 'b.mcap')) == 1  # the metadata, flushed at start
    # message time 0 .. 3.5 s: flushed at every full second of message time
    for i in range(36):
        recorder.write('/eha/controller/state', i * 100_000_000, serialize_message(_state(i)))
    on_disk = _messages_on_disk(path / 'b.mcap', '/eha/controller/state')
    assert 3_500_000_000 - on_disk[-1].log_time < 1_000_000_000
    assert len(on_disk) < 36  # the last messages are still pending
    recorder.flush()
    assert len(_messages_on_disk(path / 'b.mcap')) == 1 + 36
    recorder.close()
    with open_bag(path) as reader:
        assert reader.message_count == 37

    recorder = BagRecorder(tmp_path / 'c', {})
    recorder.add_topic('/eha/reference', 'eha_msgs/msg/Reference')
    recorder.write('/eha/reference', 1, serialize_message(Reference()))
    storage, recorder._writer.storage = recorder._writer.storage, object()
    with pytest.raises(RuntimeError, match='rosbags internals changed'):
        recorder.flush()
    recorder._writer.storage = storage
    recorder.close()


def _killed_copy(tmp_path: Path, tail: bytes) -> tuple[Path, int]:
    """A bag as a killed recorder leaves it: flushed chunks, a partial record, no footer."""
    path = tmp_path / 'run'
    recorder = BagRecorder(path, METADATA, start_time_ns=0)
    recorder.add_topic('/eha/controller/state', 'eha_msgs/msg/ControllerState')
    recorder.add_topic('/eha/amplifier/status', 'eha_msgs/msg/AmplifierStatus')
    for i in range(10):
        recorder.write('/eha/controller/state', (i + 1) * 1_000_000, serialize_message(_state(i)))
    recorder.flush()
    killed = tmp_path / 'killed' / 'run'
    shutil.copytree(path, killed)
    recorder.close()
    with (killed / 'run.mcap').open('ab') as stream:
        stream.write(tail)
    return killed, len(tail)


def test_recover_keeps_complete_chunks_and_metadata(tmp_path: Path) -> None:
    partial_chunk = b'\x06' + (5000).to_bytes(8, 'little') + b'\x00' * 100
    killed, tail = _killed_copy(tmp_path, partial_chunk)
    with pytest.raises(IncompleteBagError, match='eha_bag recover'):
        open_bag(killed)
    summary = bag_summary(killed)
    assert not summary.complete
    assert summary.message_count == 11
    assert summary.metadata['seed'] == 42

    # an earlier recovery interrupted half-way: damaged file renamed, staging left behind
    (killed / 'run.mcap').rename(killed / 'run.mcap.damaged')
    (killed / 'run').mkdir()
    (killed / 'run' / 'run.mcap').write_bytes(b'half')

    report = recover_bag(killed)
    assert report.message_counts == {METADATA_TOPIC: 1, '/eha/controller/state': 10,
                                     '/eha/amplifier/status': 0}
    assert report.bytes_discarded == tail
    assert report.end_time_ns == 10_000_000
    assert sorted(x.name for x in killed.iterdir()) == ['metadata.yaml', 'recording.json',
                                                       'run.mcap']
    states = read_topic(killed, '/eha/controller/state')
    assert [x.position for _, x in states] == [_state(i).position for i in range(10)]
    with open_bag(killed) as reader:
        assert '/eha/amplifier/status' in reader.topics
        custom = reader.readers[0].storage.metadata.custom
    assert json.loads(custom['parameters']) == METADATA['parameters']
    assert json.loads(custom['eha_recovery'])['bytes_discarded'] == tail
    with pytest.raises(ValueError, match='nothing to recover'):
        recover_bag(killed)


CHILD = textwrap.dedent('''
    import sys, time
    from eha_sim.bags.store import BagRecorder, eha_typestore
    from rclpy.serialization import serialize_message
    from eha_msgs.msg import ControllerState, EncoderReading
    recorder = BagRecorder(sys.argv[1], {'scenario': 'crash', 'seed': 7}, flush_period=1.0)
    recorder.add_topic('/eha/encoder/reading', 'eha_msgs/msg/EncoderReading')
    recorder.add_topic('/eha/controller/state', 'eha_msgs/msg/ControllerState')
    recorder.add_topic('/eha/amplifier/status', 'eha_msgs/msg/AmplifierStatus')
    print('ready', flush=True)
    tick, i = time.monotonic(), 0
    while True:
        t = time.time_ns()
        recorder.write('/eha/encoder/reading', t, serialize_message(EncoderReading(raw_count=i)))
        recorder.write('/eha/controller/state', t,
                       serialize_message(ControllerState(position=i * 50e-9)))
        print(i, t, flush=True)
        i += 1
        tick += 1e-3
        time.sleep(max(0.0, tick - time.monotonic()))
''')


def test_sigkill_loses_at_most_the_last_second(tmp_path: Path) -> None:
    path, log = tmp_path / 'run', tmp_path / 'child.log'
    env = {**os.environ, 'PYTHONPATH': os.pathsep.join(
        [str(Path(eha_sim.__file__).parents[1]), os.environ.get('PYTHONPATH', '')])}
    with log.open('w') as out:
        child = subprocess.Popen([sys.executable, '-c', CHILD, str(path)], stdout=out, env=env)
        deadline = time.monotonic() + 10.0
        while 'ready' not in log.read_text() and time.monotonic() < deadline:
            assert child.poll() is None, 'recorder subprocess died'
            time.sleep(0.02)
        time.sleep(2.5)
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
    text = log.read_text()
    lines = text.splitlines()[1:]
    if not text.endswith('\n'):
        lines.pop()  # the kill cut the child's last line short
    written = [tuple(map(int, line.split())) for line in lines]
    assert len(written) > 1500  # ~2.5 s at 1 kHz
    assert not (path / 'metadata.yaml').exists()

    # the damaged file's complete chunks: a gap-free prefix of what was written (plus, when
    # the kill hit a flush, the one message written but not yet logged by the child)
    on_disk = _messages_on_disk(path / 'run.mcap', '/eha/encoder/reading')
    kept = len(on_disk)
    assert kept <= len(written) + 1
    assert [m.log_time for m in on_disk[:len(written)]] == [t for _, t in written[:kept]]
    assert kept >= 1000  # at least the first second
    if lost := written[kept:]:  # everything lost lies within the last second
        assert lost[-1][1] - lost[0][1] < 1_000_000_000

    report = recover_bag(path)
    assert report.message_counts['/eha/encoder/reading'] == kept
    assert report.message_counts['/eha/controller/state'] in (kept - 1, kept)
    assert report.message_counts['/eha/amplifier/status'] == 0
    readings = read_topic(path, '/eha/encoder/reading')
    assert [x.raw_count for _, x in readings] == list(range(kept))
    with (path / 'run.mcap').open('rb') as stream:
        statistics = make_reader(stream).get_summary().statistics
    assert statistics.message_count == report.message_count
    assert bag_summary(path).metadata['scenario'] == 'crash'
    assert json.loads(read_topic(path, METADATA_TOPIC)[0][1].data)['seed'] == 7


FULL_CHILD = textwrap.dedent('''
    import os, resource, sys
    from pathlib import Path
    from eha_sim.bags.store import BagRecorder, BagWriteError
    from rclpy.serialization import serialize_message
    from eha_msgs.msg import EncoderReading
    path, room = Path(sys.argv[1]), int(sys.argv[2])
    recorder = BagRecorder(path, {'scenario': 'full'}, flush_period=0.5, start_time_ns=0)
    recorder.add_topic('/eha/encoder/reading', 'eha_msgs/msg/EncoderReading')
    recorder.flush()
    recorder.add_topic('/eha/controller/state', 'eha_msgs/msg/ControllerState')  # unflushed
    limit = (path / 'full.mcap').stat().st_size + room
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))  # SIGXFSZ: python ignores it
    written = 0
    try:
        while True:
            message = serialize_message(EncoderReading(raw_count=written))
            recorder.write('/eha/encoder/reading', (written + 1) * 1_000_000, message)
            written += 1
    except BagWriteError as exc:
        print(written, limit, flush=True)
        print(exc, file=sys.stderr)
        sys.exit(3)
''')


@pytest.mark.parametrize('room', [200_000, 16], ids=['room_for_the_summary', 'no_room'])
def test_a_full_file_leaves_the_bag_of_every_flush(tmp_path: Path, room: int) -> None:
    """RLIMIT_FSIZE (EFBIG) as a full disk: the bag keeps the flushes before the refused one."""
    path = tmp_path / 'full'
    env = {**os.environ, 'PYTHONPATH': os.pathsep.join(
        [str(Path(eha_sim.__file__).parents[1]), os.environ.get('PYTHONPATH', '')])}
    done = subprocess.run([sys.executable, '-c', FULL_CHILD, str(path), str(room)],
                          capture_output=True, text=True, env=env, timeout=120, check=False)
    assert done.returncode == 3, done.stderr
    written, limit = map(int, done.stdout.split())
    said = done.stderr.strip()
    assert said.startswith(f'bag {path} could not be written: [Errno 27] File too large')
    assert (path / 'full.mcap').stat().st_size <= limit
    if room == 16:  # the summary does not fit: the file ends at the last flush
        assert 'without its summary (eha_bag recover' in said
        assert not (path / 'metadata.yaml').exists()
        recover_bag(path)
    else:
        assert 'closed with the' in said
    kept = [x.raw_count for _, x in read_topic(path, '/eha/encoder/reading')]
    assert kept == list(range(len(kept)))  # a gap-free prefix: whole flushes, nothing torn
    assert written - 502 <= len(kept) <= written  # at most the refused 0.5 s is lost
    assert (room == 16) == (len(kept) == 0)
    assert f'{1 + len(kept)} messages' in said or room == 16
    with (path / 'full.mcap').open('rb') as stream:
        statistics = make_reader(stream).get_summary().statistics
    assert statistics.message_count == 1 + len(kept)  # the metadata message and the kept
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['message_count'] == 1 + len(kept)
    counts = {x['topic_metadata']['name']: x['message_count']
              for x in info['topics_with_message_count']}
    assert counts == {METADATA_TOPIC: 1, '/eha/encoder/reading': len(kept),
                      '/eha/controller/state': 0}
    assert bag_summary(path).metadata['scenario'] == 'full'


def test_cli_info_export_plot_recover(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    killed, _ = _killed_copy(tmp_path, b'')
    assert eha_bag(['info', str(killed)]) == 0
    assert 'INCOMPLETE' in capsys.readouterr().out
    assert eha_bag(['export', str(killed), '--topic', '/x', '--csv', str(tmp_path / 'x')]) == 1
    assert 'eha_bag recover' in capsys.readouterr().err
    assert eha_bag(['recover', str(killed)]) == 0
    assert '11 messages kept' in capsys.readouterr().out

    assert eha_bag(['info', str(killed)]) == 0
    out = capsys.readouterr().out
    assert 'Topic: /eha/controller/state | Type: eha_msgs/msg/ControllerState | Count: 10' in out
    assert 'controller: switched_gain' in out

    out_csv = tmp_path / 'state.csv'
    assert eha_bag(['export', str(killed), '--topic', '/eha/controller/state',
                    '--csv', str(out_csv)]) == 0
    rows = list(csv.DictReader(out_csv.open()))
    assert [float(r['position']) for r in rows] == [_state(i).position for i in range(10)]
    assert [r['fault_reason'] for r in rows][3] == 'limit'
    assert eha_bag(['export', str(killed), '--topic', '/nope', '--csv', str(out_csv)]) == 2

    png = tmp_path / 'run.png'
    assert eha_bag(['plot', str(killed), '--out', str(png)]) == 0
    assert 'position and reference, error, proportional gain' in capsys.readouterr().out
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_bags_record_the_qos_the_graph_offers(tmp_path: Path) -> None:
    path = tmp_path / 'qos'
    with BagRecorder(path, METADATA, start_time_ns=0) as recorder:
        for topic in GRAPH_TOPICS:
            if topic.name != METADATA_TOPIC:
                recorder.add_topic(topic.name, topic.msgtype)
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    recorded = {x['topic_metadata']['name']: x['topic_metadata']['offered_qos_profiles']
                for x in info['topics_with_message_count']}
    assert set(recorded) == set(OFFERED)
    for name, (reliability, durability, depth) in OFFERED.items():
        assert recorded[name] == [{
            'history': 'keep_last', 'depth': depth, 'reliability': reliability,
            'durability': durability, 'deadline': INFINITE, 'lifespan': INFINITE,
            'liveliness': 'automatic', 'liveliness_lease_duration': INFINITE,
            'avoid_ros_namespace_conventions': False,
        }], name


def test_a_recorded_qos_gives_back_the_publisher_profile() -> None:
    for topic in GRAPH_TOPICS:
        profile = node_qos(bag_qos(topic.qos))
        for policy in ('history', 'depth', 'reliability', 'durability'):
            assert getattr(profile, policy) == getattr(topic.qos, policy), (topic.name, policy)
