r"""Start the simulated graph without ``ros2 launch``: plant, encoder, amplifier, controller.

::

    graph [--controller fuzzy|proportional|switched_gain|nonlinear_pi] [--record BAG]
          [--duration S] [--ros-args ...]

The nodes of ``launch/sim.launch.py`` as subprocesses, with ``config/sim.yaml`` and the
``--ros-args`` after it, started and stopped in stages (docs/nodes.md).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import rclpy
from ament_index_python.packages import (
    PackageNotFoundError,
    get_package_prefix,
    get_package_share_directory,
)
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from eha_common.topics import (
    COMMAND_TOPIC,
    LATCHED_QOS,
    READING_TOPIC,
    RELIABLE_QOS,
    SENSOR_DATA_QOS,
    SERIAL_PORT_TOPIC,
    STATUS_TOPIC,
)
from eha_msgs.msg import AmplifierStatus, EncoderReading, MotorCommand

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence
    from types import FrameType

    from rclpy.qos import QoSProfile

CONTROLLERS = ('fuzzy', 'proportional', 'switched_gain', 'nonlinear_pi')
"""Controller executables of eha_controller the graph can run (thesis chapters 4 and 5)."""


_POLL = 0.05
"""Seconds between two checks of the children while waiting."""
START_PRIORITIES = {'plant': 70, 'amplifier': 70, 'recorder': 60}
"""SCHED_FIFO priority each node starts with where permitted (docs/performance.md). The
encoder and the controller set their own (their loop threads 80, the rest 79); the plant
stands in for the hardware, the amplifier's link threads carry the commands, the recorder
must keep up with five 1 kHz topics, all above the host's other work."""


@dataclass(frozen=True)
class GraphNode:
    """A node of the graph: its name (key in ``sim.yaml``) and installed executable."""

    name: str
    package: str
    executable: str


def graph_nodes(controller: str, record: bool = False) -> list[GraphNode]:
    """Return the graph's nodes in start order (``sim.launch.py`` lists the same)."""
    if controller not in CONTROLLERS:
        msg = f'controller: must be one of {", ".join(CONTROLLERS)}, got {controller!r}'
        raise ValueError(msg)
    nodes = [GraphNode('recorder', 'eha_sim', 'recorder')] if record else []
    return [
        *nodes,
        GraphNode('plant', 'eha_sim', 'plant'),
        GraphNode('encoder', 'eha_encoder', 'encoder'),
        GraphNode('amplifier', 'eha_amplifier', 'amplifier'),
        GraphNode('controller', 'eha_controller', controller),
    ]


def executable_path(node: GraphNode) -> Path | None:
    """Return ``<prefix>/lib/<package>/<executable>``, or None when it is not installed."""
    try:
        prefix = Path(get_package_prefix(node.package))
    except PackageNotFoundError:
        return None
    path = prefix / 'lib' / node.package / node.executable
    return path if os.access(path, os.X_OK) else None


def parameters_file() -> Path:
    """Return the installed ``share/eha_sim/config/sim.yaml``."""
    return Path(get_package_share_directory('eha_sim')) / 'config' / 'sim.yaml'


def _yaml_string(text: str) -> str:
    """Quote ``text`` as a YAML string (``-p`` values are parsed as YAML)."""
    return "'" + text.replace("'", "''") + "'"


def _preexec(priority: int) -> Callable[[], None]:
    """Return a child's pre-exec function: SIGTERM when we die (Linux), SCHED_FIFO ``priority``.

    The scheduling is kept across ``exec`` and inherited by every thread the node starts;
    where SCHED_FIFO is not permitted the child keeps SCHED_OTHER (its log says nothing:
    :func:`realtime_permitted` tells before the start).
    """
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (AttributeError, OSError):
        prctl = None
    pr_set_pdeathsig = 1

    def prepare() -> None:
        if prctl is not None:
            prctl(pr_set_pdeathsig, int(signal.SIGTERM))
        if priority:
            with contextlib.suppress(PermissionError):
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))

    return prepare


def realtime_permitted() -> bool:
    """Return whether this process may start children in SCHED_FIFO."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except PermissionError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def say(text: str) -> None:
    """Print a progress line."""
    print(f'[graph] {text}', flush=True)


@dataclass
class Child:
    """A started node process."""

    node: GraphNode
    process: subprocess.Popen
    stopped: bool = False
    killed: bool = False


class Graph:
    """Starts, watches and stops the graph's processes (see the module docstring)."""

    def __init__(self, ros_args: Sequence[str], startup_timeout: float,
                 stop_timeout: float, realtime: bool = False) -> None:
        self.ros_args = list(ros_args)
        self.realtime = realtime
        self.startup_timeout = startup_timeout
        self.stop_timeout = stop_timeout
        self.children: list[Child] = []
        self.signal: int | None = None
        self._params = parameters_file()
        self._node: Node | None = None

    def on_signal(self, signum: int, frame: FrameType | None) -> None:
        """Record SIGINT/SIGTERM; the loops then stop the graph."""
        if self.signal is None:
            say(f'{signal.Signals(signum).name} received')
        self.signal = signum

    def open_probe(self) -> None:
        """Create the node that watches the start-up (after ``rclpy.init``)."""
        self._node = Node('graph')

    def close_probe(self) -> None:
        """Destroy the watching node (the running graph is watched through its processes)."""
        if self._node is not None:
            self._node.destroy_node()
            self._node = None

    def wait_for_node(self, name: str) -> bool:
        """Wait until a node ``name`` is discovered; False as :meth:`wait_for`."""
        return self.wait_for(f'{name} to join the graph',
                             lambda: name in self._node.get_node_names())

    def wait_for_message(self, what: str, msg_type: type, topic: str, qos: QoSProfile,
                         accept: Callable[[object], bool] = lambda msg: True) -> object | None:
        """Return the first message on ``topic`` that ``accept`` takes; None as :meth:`wait_for`.

        The subscription exists only while waiting: the 1 kHz topics cost nothing later.
        """
        received: list[object] = []

        def take(msg: object) -> None:
            if not received and accept(msg):
                received.append(msg)

        subscription = self._node.create_subscription(msg_type, topic, take, qos)
        try:
            done = self.wait_for(f'{what} on {topic}', lambda: bool(received))
        finally:
            self._node.destroy_subscription(subscription)
        return received[0] if done else None

    def start(self, node: GraphNode, path: Path, extra: Sequence[str] = ()) -> None:
        """Start one node with ``sim.yaml``, the extra and the user's ROS arguments."""
        command = [str(path), '--ros-args', '-r', f'__node:={node.name}',
                   '--params-file', str(self._params), *extra, *self.ros_args]
        priority = START_PRIORITIES.get(node.name, 0) if self.realtime else 0
        scheduling = f' (SCHED_FIFO {priority})' if priority else ''
        say(f'starting {node.name}: {path}{scheduling}')
        process = subprocess.Popen(command, process_group=0, preexec_fn=_preexec(priority))
        self.children.append(Child(node, process))

    def exited(self) -> Child | None:
        """Return a child that has exited by itself, if any."""
        for child in self.children:
            if not child.stopped and child.process.poll() is not None:
                return child
        return None

    def wait_for(self, what: str, ready: Callable[[], bool]) -> bool:
        """Spin until ``ready()``; False on a signal, an exited child or the start-up timeout."""
        timeout = self.startup_timeout
        deadline = time.monotonic() + timeout
        while not ready():
            if self.signal is not None:
                return False
            if (child := self.exited()) is not None:
                say(f'{child.node.name} exited with {child.process.returncode} while '
                    f'waiting for {what}')
                return False
            if time.monotonic() > deadline:
                say(f'timed out after {timeout:g} s waiting for {what}')
                return False
            rclpy.spin_once(self._node, timeout_sec=_POLL)
        return True

    def run_for(self, duration: float | None) -> bool:
        """Watch the graph for ``duration`` s (None: until a signal); False when a node exits."""
        deadline = None if duration is None else time.monotonic() + duration
        while deadline is None or time.monotonic() < deadline:
            if self.signal is not None:
                return True
            if (child := self.exited()) is not None:
                say(f'{child.node.name} exited with {child.process.returncode}')
                return False
            time.sleep(_POLL)
        say(f'{duration:g} s elapsed')
        return True

    def stop(self) -> None:
        """Stop the children in reverse start order, each before the next; kill stragglers."""
        signum = self.signal if self.signal is not None else signal.SIGINT
        for child in reversed(self.children):
            process = child.process
            if process.poll() is None:
                say(f'stopping {child.node.name} ({signal.Signals(signum).name})')
                process.send_signal(signum)
                try:
                    process.wait(self.stop_timeout)
                except subprocess.TimeoutExpired:
                    say(f'{child.node.name} did not exit within {self.stop_timeout:g} s: '
                        'killing it')
                    process.kill()
                    process.wait()
                    child.killed = True
            child.stopped = True
            say(f'{child.node.name} exited with {process.returncode}')

    def failed(self) -> list[Child]:
        """Return the children that exited non-zero or had to be killed."""
        return [c for c in self.children if c.killed or c.process.returncode != 0]


def _parse(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    args = list(argv[1:])
    ros_args = args[args.index('--ros-args'):] if '--ros-args' in args else []
    own = args[:len(args) - len(ros_args)]
    parser = argparse.ArgumentParser(
        prog=Path(argv[0]).name if argv else 'graph',
        description='Run the simulated EHA graph: plant, encoder, amplifier, controller.',
        epilog='Arguments from --ros-args on go to every node (after config/sim.yaml); '
        '-p <node>:<name>:=<value> targets one node.')
    parser.add_argument('--controller', choices=CONTROLLERS, default='fuzzy',
                        help='controller executable of eha_controller (default: fuzzy)')
    parser.add_argument('--record', metavar='BAG',
                        help='also run the recorder of eha_sim into the bag directory BAG')
    parser.add_argument('--duration', type=_positive, metavar='S',
                        help='stop S seconds after the graph runs (default: until Ctrl-C)')
    parser.add_argument('--startup-timeout', type=_positive, default=60.0, metavar='S',
                        help='longest wait for each start-up stage (default: 60 s)')
    parser.add_argument('--stop-timeout', type=_positive, default=10.0, metavar='S',
                        help='longest wait for each node to exit (default: 10 s)')
    parser.add_argument('--no-realtime', dest='realtime', action='store_false',
                        help='start plant, amplifier and recorder in SCHED_OTHER (default: '
                        'SCHED_FIFO where permitted, see START_PRIORITIES)')
    return parser.parse_args(own), ros_args


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        msg = f'must be a positive number of seconds, got {text}'
        raise argparse.ArgumentTypeError(msg)
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """Run the graph; return 0 when every node ran and exited with 0, else 1 (2: usage)."""
    argv = list(sys.argv if argv is None else argv)
    try:
        options, ros_args = _parse(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    nodes = graph_nodes(options.controller, record=options.record is not None)
    paths: dict[str, Path] = {}
    for node in nodes:
        path = executable_path(node)
        if path is not None:
            paths[node.name] = path
        elif node.name == 'recorder':
            say(f'--record: the recorder of eha_sim is not installed yet; not recording '
                f'{options.record}')
        else:
            say(f'{node.executable} of {node.package} is not installed (no executable in '
                '<prefix>/lib/<package>/); build the workspace first (scripts/setup)')
            return 1
    nodes = [node for node in nodes if node.name in paths]

    realtime = options.realtime and realtime_permitted()
    if options.realtime and not realtime:
        say('SCHED_FIFO not permitted (needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO): '
            'plant, amplifier and recorder run SCHED_OTHER')
    graph = Graph(ros_args, options.startup_timeout, options.stop_timeout, realtime)
    handlers = {signum: signal.signal(signum, graph.on_signal)
                for signum in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=[argv[0], *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    ok = False
    try:
        graph.open_probe()
        ok = _start(graph, nodes, paths, options)
        graph.close_probe()
        if not ok and graph.signal is not None:
            ok = True  # stopped on request during start-up
        elif ok:
            limit = 'Ctrl-C stops' if options.duration is None else f'{options.duration:g} s'
            say(f'running ({limit})')
            ok = graph.run_for(options.duration)
    finally:
        graph.stop()
        graph.close_probe()
        rclpy.try_shutdown()
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
    failed = graph.failed()
    if failed:
        say('failed: ' + ', '.join(f'{c.node.name} ({c.process.returncode})' for c in failed))
        return 1
    if not ok:
        return 1
    say('done')
    return 0


def _start(graph: Graph, nodes: list[GraphNode], paths: dict[str, Path],
           options: argparse.Namespace) -> bool:
    """Start the nodes stage by stage; False when a stage failed or a signal came."""
    for node in nodes:
        extra: list[str] = []
        if node.name == 'recorder':
            metadata = json.dumps({'controller': options.controller, 'launcher': 'graph'})
            extra = ['-p', f'bag_path:={options.record}',
                     '-p', f'metadata_json:={_yaml_string(metadata)}']
        graph.start(node, paths[node.name], extra)
        if node.name == 'recorder':
            if not graph.wait_for_node('recorder'):
                return False
            say(f'recorder writing {options.record}')
        elif node.name == 'plant':
            port = graph.wait_for_message('the pty path', String, SERIAL_PORT_TOPIC, LATCHED_QOS)
            if port is None:
                return False
            say(f'plant serves the SMT-BD1 on {port.data}')
        elif node.name == 'encoder':
            if graph.wait_for_message('a reading', EncoderReading, READING_TOPIC,
                                      SENSOR_DATA_QOS) is None:
                return False
            say('encoder publishing readings')
        elif node.name == 'amplifier':
            status = graph.wait_for_message('state active', AmplifierStatus, STATUS_TOPIC,
                                            RELIABLE_QOS, lambda msg: msg.state == 'active')
            if status is None:
                return False
            say(f'amplifier active on {status.port}')
        elif graph.wait_for_message('a command', MotorCommand, COMMAND_TOPIC,
                                    RELIABLE_QOS) is None:
            return False
        else:
            say(f'controller {options.controller} commanding the motor')
    return True


if __name__ == '__main__':
    raise SystemExit(main())


__all__ = ['CONTROLLERS', 'Graph', 'GraphNode', 'executable_path', 'graph_nodes', 'main',
           'parameters_file']
