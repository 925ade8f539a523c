"""eha_bag and bag reading on bags in use, renamed or malformed: one line, the right exit.

Each command is run as a user runs it (``main(argv)``); its stderr must be one line with no
traceback. A live recorder is the recorder node in its own process, as ``ros2 launch`` runs it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

import eha_sim
from eha_common.testing import domain_id
from eha_common.topics import METADATA_TOPIC
from eha_msgs.msg import ControllerState
from eha_sim.bags.store import (
    BagInUseError,
    BagRecorder,
    bag_in_use,
    bag_summary,
    read_topic,
    recover_bag,
)
from eha_sim.bags.tool import main as eha_bag
from eha_sim.campaign.measurement import analyse_bag

STATE = '/eha/controller/state'


def one_error_line(capsys: pytest.CaptureFixture) -> str:
    """Return the command's stderr, checked to be one line and no traceback."""
    err = capsys.readouterr().err
    assert 'Traceback' not in err
    assert len(err.strip().splitlines()) == 1, err
    return err.strip()


def killed_bag(path: Path, states: int = 20) -> Path:
    """Write a bag of ``states`` controller states as a killed recorder leaves it at ``path``.

    A copy of the files of a recorder still open: no metadata.yaml, no footer, no lock.
    """
    with BagRecorder(path.with_name(path.name + '.source'), {'scenario': 'crash', 'seed': 3},
                     flush_period=1e-9) as recorder:
        recorder.add_topic(STATE, 'eha_msgs/msg/ControllerState')
        for i in range(states):
            recorder.write(STATE, 1_000_000 * (i + 1), ControllerState(position=i * 50e-9))
        recorder.flush()
        path.mkdir()
        for file in recorder.path.iterdir():
            (path / file.name.replace(recorder.path.name, path.name)).write_bytes(
                file.read_bytes())
    return path


def test_a_bag_being_written_is_not_recovered_and_info_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    path = tmp_path / 'run'
    with BagRecorder(path, {'seed': 1}) as recorder:
        recorder.add_topic(STATE, 'eha_msgs/msg/ControllerState')
        before = sorted(x.name for x in path.iterdir())
        assert bag_in_use(path)
        with pytest.raises(BagInUseError, match='is being written'):
            recover_bag(path)
        assert eha_bag(['recover', str(path)]) == 1
        assert 'stop the recorder first' in one_error_line(capsys)
        assert sorted(x.name for x in path.iterdir()) == before  # nothing moved
        assert eha_bag(['info', str(path)]) == 0
        out = capsys.readouterr().out
        assert 'State:             RECORDING' in out
        assert 'eha_bag recover' not in out  # it would be refused: info does not suggest it
        assert eha_bag(['export', str(path), '--topic', STATE, '--csv',
                        str(tmp_path / 'x.csv')]) == 1
        assert 'still writing it' in one_error_line(capsys)
        assert analyse_bag(path).skipped == 'incomplete: its recorder is still writing it'
        recorder.write(STATE, 5, ControllerState(position=1e-6))
    assert not bag_in_use(path)
    assert [x.position for _, x in read_topic(path, STATE)] == [1e-6]


def test_recover_refuses_a_live_recorder_node_then_recovers_after_its_sigkill(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    path = tmp_path / 'run'
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id()), 'PYTHONPATH': os.pathsep.join(
        [str(Path(eha_sim.__file__).parents[1]), os.environ.get('PYTHONPATH', '')])}
    child = subprocess.Popen([
        sys.executable, '-c', 'import sys; from eha_sim.recorder_node import main; '
        'sys.exit(main(sys.argv))', '--ros-args', '-p', f'bag_path:={path}',
        '-p', 'diagnostics_period:=0.05', '-p', 'flush_period:=0.1',
    ], env=env, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 15.0
        while not (path / 'recording.json').exists() and time.monotonic() < deadline:
            assert child.poll() is None, child.stderr.read().decode()
            time.sleep(0.05)
        time.sleep(1.0)  # the recorder records its own /diagnostics, 20 a second
        assert eha_bag(['recover', str(path)]) == 1
        assert 'is being written' in one_error_line(capsys)
        assert child.poll() is None  # the recorder goes on, into its own file
        time.sleep(0.3)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    assert not bag_in_use(path)
    assert eha_bag(['info', str(path)]) == 0
    assert f'fix with: eha_bag recover {path}' in capsys.readouterr().out
    assert eha_bag(['recover', str(path)]) == 0
    counts = {x.name: x.message_count for x in bag_summary(path).topics}
    assert counts['/diagnostics'] >= 10  # what it wrote while recover was refused is kept
    assert counts['/diagnostics'] == len(read_topic(path, '/diagnostics'))  # yaml = file


def test_a_renamed_bag_is_recovered_under_its_new_name(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    killed_bag(tmp_path / 'crash1')
    renamed = tmp_path / 'step_run'
    (tmp_path / 'crash1').rename(renamed)
    assert eha_bag(['info', str(renamed)]) == 0
    assert f'fix with: eha_bag recover {renamed}' in capsys.readouterr().out
    assert eha_bag(['recover', str(renamed)]) == 0
    assert 'recovered' in capsys.readouterr().out
    assert sorted(x.name for x in renamed.iterdir()) == [
        'metadata.yaml', 'recording.json', 'step_run.mcap']
    info = yaml.safe_load((renamed / 'metadata.yaml').read_text())
    assert info['rosbag2_bagfile_information']['relative_file_paths'] == ['step_run.mcap']
    assert [x.position for _, x in read_topic(renamed, STATE)] == [i * 50e-9 for i in range(20)]
    assert bag_summary(renamed).metadata['scenario'] == 'crash'
    assert len(read_topic(renamed, METADATA_TOPIC)) == 1


def test_an_interrupted_recovery_of_a_renamed_bag_starts_over(tmp_path: Path) -> None:
    path = killed_bag(tmp_path / 'crash1')
    (path / 'crash1.mcap').rename(path / 'crash1.mcap.damaged')
    (path / 'half.mcap').write_bytes(b'partial output of the interrupted recovery')
    report = recover_bag(path)
    assert report.message_counts[STATE] == 20
    assert sorted(x.name for x in path.iterdir()) == [
        'crash1.mcap', 'metadata.yaml', 'recording.json']


def test_a_bag_directory_with_two_mcaps_or_none_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    path = killed_bag(tmp_path / 'run')
    (path / 'other.mcap').write_bytes((path / 'run.mcap').read_bytes())
    assert eha_bag(['recover', str(path)]) == 1
    assert 'several MCAP files (other.mcap, run.mcap)' in one_error_line(capsys)
    empty = tmp_path / 'empty'
    empty.mkdir()
    for command in ('recover', 'info'):
        assert eha_bag([command, str(empty)]) == 1
        assert str(empty) in one_error_line(capsys)
    assert eha_bag(['info', str(tmp_path / 'none')]) == 1
    assert 'not a bag directory' in one_error_line(capsys)


MALFORMED = {
    'syntax': ('rosbag2_bagfile_information:\n  version: [9\n', 'not valid YAML (line '),
    'not rosbag2': ('hello: world\n', "no 'rosbag2_bagfile_information'"),
    'field missing': None,  # metadata.yaml of a good bag with its topics list removed
    'wrong type': None,  # ... with a message count that is not a number
}


@pytest.mark.parametrize('case', MALFORMED)
def test_a_malformed_metadata_yaml_is_one_line_everywhere(
    tmp_path: Path, capsys: pytest.CaptureFixture, case: str
) -> None:
    path = killed_bag(tmp_path / 'run')
    recover_bag(path)
    metapath = path / 'metadata.yaml'
    if MALFORMED[case] is None:
        info = yaml.safe_load(metapath.read_text())
        if case == 'field missing':
            del info['rosbag2_bagfile_information']['topics_with_message_count']
            expected = "no 'topics_with_message_count'"
        else:
            info['rosbag2_bagfile_information']['message_count'] = 'many'
            expected = 'not rosbag2 bag metadata'
        metapath.write_text(yaml.safe_dump(info))
    else:
        text, expected = MALFORMED[case]
        metapath.write_text(text)
    for argv in (['info'], ['plot', '--out', str(tmp_path / 'p.png')],
                 ['export', '--topic', STATE, '--csv', str(tmp_path / 'x.csv')], ['recover']):
        code = eha_bag([*argv, str(path)])
        line = one_error_line(capsys)
        if argv == ['recover']:
            assert code == 2 and 'nothing to recover' in line  # complete, malformed or not
        else:
            assert code == 1, argv
            assert str(metapath) in line and expected in line, line
    skipped = analyse_bag(path).skipped
    assert skipped.startswith('unreadable: ') and expected in skipped
