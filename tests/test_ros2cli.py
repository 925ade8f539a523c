"""The real `ros2` command line on this workspace, end to end (`scripts/setup --ros2cli`).

Runs only when ``EHA_ROS2CLI_FROM`` names a directory of git clones of the repositories
pinned in ``ros2cli-pins.txt`` (``ros2cli``, ``rosidl_runtime_py``, ``launch``,
``launch_ros``, ``rcl_interfaces``, each containing its pinned commit)::

    EHA_ROS2CLI_FROM=/path/to/clones scripts/test      # or: python -m pytest tests/test_ros2cli.py

It runs ``scripts/setup --ros2cli-from $EHA_ROS2CLI_FROM`` itself (about a minute the first
time, a second once installed), then, in a shell of ``scripts/env.sh``:

- ``ros2 run eha_controller fuzzy`` beside the simulated plant and encoder (``ros2 run
  eha_sim plant``, ``ros2 run eha_encoder encoder``) and ``ros2 topic echo --once`` of its
  state, with a measured position;
- ``ros2 launch eha_sim sim.launch.py`` and ``ros2 topic echo --once`` of the controller's
  state, the amplifier's lifecycle state and a parameter of the controller.

Without the variable it is skipped (CI has no clones, and no internet for the git
repositories). Discovery runs in ``ROS_DOMAIN_ID`` of the environment (``scripts/test``: 77)
and without the ros2 daemon (``--no-daemon``), so that no daemon outlives the test. Every
process runs in its own process group, which is stopped with SIGINT (killed after a bounded
wait) at the end.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = os.environ.get('EHA_ROS2CLI_FROM', '')
DOMAIN_ID = os.environ.get('ROS_DOMAIN_ID') or str(120 + os.getpid() % 20)
SIM_YAML = ROOT / 'install/eha_sim/share/eha_sim/config/sim.yaml'
STATE = ['/eha/controller/state', 'eha_msgs/msg/ControllerState']
MEASURED = ['--filter', 'm.position == m.position']  # NaN before the first encoder reading
# Without the daemon a verb that looks a node up waits only --spin-time for discovery
# (default 0.5 s): too short on a loaded machine.
NO_DAEMON = ['--no-daemon', '--spin-time', '3']
VERBS = ('run', 'topic', 'node', 'param', 'service', 'interface', 'lifecycle', 'launch')

pytestmark = pytest.mark.skipif(
    not SOURCES,
    reason='EHA_ROS2CLI_FROM is not set: set it to a directory of git clones of the '
           'repositories in ros2cli-pins.txt to test scripts/setup --ros2cli-from and '
           'ros2 run / topic echo / launch end to end')


@pytest.fixture(scope='module')
def env() -> dict[str, str]:
    """Environment of a shell after `scripts/setup --ros2cli-from` and `source scripts/env.sh`."""
    if not Path(SOURCES).is_dir():
        pytest.fail(f'EHA_ROS2CLI_FROM={SOURCES} is not a directory')
    setup = subprocess.run([str(ROOT / 'scripts/setup'), '--ros2cli-from', SOURCES],
                           capture_output=True, text=True, timeout=1200, check=False)
    assert setup.returncode == 0, (
        f'scripts/setup --ros2cli-from failed:\n{setup.stdout}{setup.stderr}')
    dump = subprocess.run(['bash', '-c', 'source "$1/scripts/env.sh" >/dev/null && env -0', '_',
                           str(ROOT)], capture_output=True, check=True, timeout=60)
    shell = dict(item.split('=', 1) for item in dump.stdout.decode().split('\0') if '=' in item)
    shell['ROS_DOMAIN_ID'] = DOMAIN_ID
    shell['PYTHONUNBUFFERED'] = '1'
    return shell


def ros2(env: dict[str, str], *arguments: str, timeout: float = 60.0) -> str:
    """Run `ros2 ARGUMENTS` to its end; its output (stdout and stderr) if it exited 0."""
    try:
        done = subprocess.run(['ros2', *arguments], env=env, capture_output=True, text=True,
                              timeout=timeout, start_new_session=True, check=False)
    except subprocess.TimeoutExpired as expired:
        pytest.fail(f'ros2 {" ".join(arguments)} did not finish within {timeout} s:\n'
                    f'{expired.stdout}{expired.stderr}')
    output = done.stdout + done.stderr
    assert done.returncode == 0, f'ros2 {" ".join(arguments)} exited {done.returncode}:\n{output}'
    return output


class Background:
    """`ros2 ARGUMENTS` in a process group of its own, output to a log file."""

    def __init__(self, env: dict[str, str], log: Path, *arguments: str) -> None:
        self.arguments = arguments
        self.log = log
        with log.open('w') as out:
            self.process = subprocess.Popen(['ros2', *arguments], env=env, stdout=out,
                                            stderr=subprocess.STDOUT, start_new_session=True)

    def output(self) -> str:
        return self.log.read_text(errors='replace')

    def stop(self, timeout: float = 30.0, *, group: bool = True) -> int:
        """SIGINT, SIGKILL to the group after ``timeout`` s; the exit status.

        ``group``: SIGINT to the whole group, as a terminal's Ctrl-C (``ros2 run`` relies on
        it: it does not pass the signal on); otherwise to ``ros2`` only, as ``kill -INT``
        (``ros2 launch`` sends it on to each node).
        """
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                if group:
                    os.killpg(self.process.pid, signal.SIGINT)
                else:
                    self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(10)
                return -signal.SIGKILL
        with contextlib.suppress(ProcessLookupError):  # what the group left behind
            os.killpg(self.process.pid, signal.SIGKILL)
        return self.process.returncode


@contextlib.contextmanager
def background(env: dict[str, str], tmp_path: Path) -> Iterator[list[Background]]:
    """Processes started into the yielded list; all stopped at the end, the last first."""
    started: list[Background] = []
    try:
        yield started
    finally:
        for process in reversed(started):
            process.stop()


def test_ros2_has_every_verb_and_sees_the_workspace(env: dict[str, str]) -> None:
    usage = ros2(env, '--help')
    missing = [verb for verb in VERBS if f'\n  {verb} ' not in usage]
    assert not missing, f'ros2 lacks {missing}:\n{usage}'
    assert 'eha_controller fuzzy' in ros2(env, 'pkg', 'executables', 'eha_controller')
    assert 'float64 position' in ros2(env, 'interface', 'show', STATE[1])


def test_ros2_run_fuzzy_and_topic_echo(env: dict[str, str], tmp_path: Path) -> None:
    params = ['--ros-args', '--params-file', str(SIM_YAML)]
    with background(env, tmp_path) as started:
        for package, executable, name in (('eha_sim', 'plant', 'plant'),
                                          ('eha_encoder', 'encoder', 'encoder'),
                                          ('eha_controller', 'fuzzy', 'controller')):
            started.append(Background(env, tmp_path / f'{executable}.log', 'run', package,
                                      executable, *params, '-r', f'__node:={name}'))
        state = ros2(env, 'topic', 'echo', '--once', '--no-daemon', *MEASURED, *STATE,
                     timeout=90)
        assert 'controller: fuzzy' in state, state
        nodes = ros2(env, 'node', 'list', *NO_DAEMON).split()
        assert {'/plant', '/encoder', '/controller'} <= set(nodes), nodes
        for process in started:
            assert process.process.poll() is None, (
                f'ros2 {" ".join(process.arguments)} exited:\n{process.output()}')
        controller = started.pop()
        status = controller.stop()
    assert status == 0, f'ros2 run eha_controller fuzzy exited {status}:\n{controller.output()}'


def test_ros2_launch_sim(env: dict[str, str], tmp_path: Path) -> None:
    with background(env, tmp_path) as started:
        launch = Background(env, tmp_path / 'launch.log', 'launch', 'eha_sim', 'sim.launch.py',
                            'controller:=fuzzy')
        started.append(launch)
        state = ros2(env, 'topic', 'echo', '--once', '--no-daemon', *MEASURED, *STATE,
                     timeout=90)
        assert 'controller: fuzzy' in state, state
        assert 'fuzzy' in ros2(env, 'param', 'get', *NO_DAEMON, '/controller', 'controller')
        deadline = time.monotonic() + 30
        while 'active [3]' not in (lifecycle := ros2(env, 'lifecycle', 'get', *NO_DAEMON,
                                                      '/amplifier')):
            assert time.monotonic() < deadline, f'amplifier not active: {lifecycle}'
            time.sleep(1)
        assert launch.process.poll() is None, launch.output()
        started.pop()
        # kill -INT to ros2 launch, which sends SIGINT on to each node. A terminal's Ctrl-C
        # (SIGINT to the group) reaches each node twice, from the terminal and from launch:
        # seen once to end the controller with exit code -2 after its stop.
        status = launch.stop(group=False)
    output = launch.output()
    assert status == 0, f'ros2 launch exited {status}:\n{output}'
    for executable in ('plant', 'encoder', 'amplifier', 'fuzzy'):
        assert f'[INFO] [{executable}-' in output, output
    assert output.count('process has finished cleanly') == 4, output
