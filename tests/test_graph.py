"""The simulated graph: `graph` (eha_sim/graph.py) and launch/sim.launch.py.

`graph` runs as a subprocess of the installed executables while this process watches the
graph's topics; the launch file (ros2 launch is not installed here) is checked, from its
source, to start the same nodes with the same parameters file.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.serialization import deserialize_message

from eha_common.testing import domain_id
from eha_msgs.msg import EncoderReading, MotorCommand, PlantTruth
from eha_sim.graph import (
    CONTROLLERS,
    GraphNode,
    _preexec,
    executable_path,
    graph_nodes,
    realtime_permitted,
)

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / 'src/eha_sim/launch/sim.launch.py'
SIM_YAML = ROOT / 'src/eha_sim/config/sim.yaml'
PLANT_YAML = ROOT / 'src/eha_sim/config/plant.yaml'
DOMAIN_ID = domain_id()



def _call_name(call: ast.Call) -> str:
    return call.func.id if isinstance(call.func, ast.Name) else getattr(call.func, 'attr', '')


def _launch_nodes() -> list[dict[str, object]]:
    """Keyword arguments of every Node/LifecycleNode of the launch file, in order."""
    tree = ast.parse(LAUNCH_FILE.read_text())
    nodes = []
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and _call_name(call) in ('Node', 'LifecycleNode'):
            nodes.append({k.arg: k.value for k in call.keywords})
    return nodes


def _literal_or_configuration(value: ast.expr, names: dict[str, str]) -> str:
    if isinstance(value, ast.Constant):
        return value.value
    assert isinstance(value, ast.Name), ast.dump(value)
    return f'$({names[value.id]})'


def test_launch_file_starts_the_graph_of_the_graph_command() -> None:
    tree = ast.parse(LAUNCH_FILE.read_text())
    configurations = {}  # variable -> launch argument it holds
    for assign in ast.walk(tree):
        if (isinstance(assign, ast.Assign) and isinstance(assign.value, ast.Call)
                and _call_name(assign.value) == 'LaunchConfiguration'):
            configurations[assign.targets[0].id] = assign.value.args[0].value
    arguments = {}
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and _call_name(call) == 'DeclareLaunchArgument':
            keywords = {k.arg: ast.literal_eval(k.value) if k.arg != 'choices' else k.value
                        for k in call.keywords if k.arg in ('default_value', 'choices')}
            arguments[call.args[0].value] = keywords
    assert arguments['controller']['default_value'] == 'fuzzy'
    assert arguments['record']['default_value'] == ''

    launched = [
        GraphNode(
            name=_literal_or_configuration(node['name'], configurations),
            package=_literal_or_configuration(node['package'], configurations),
            executable=_literal_or_configuration(node['executable'], configurations),
        )
        for node in _launch_nodes()
    ]
    expected = [
        node if node.package != 'eha_controller' else
        GraphNode(node.name, node.package, '$(controller)')
        for node in graph_nodes('fuzzy', record=True)
    ]
    assert launched == expected
    for node in _launch_nodes():  # every node reads config/sim.yaml first
        parameters = node['parameters']
        assert isinstance(parameters, ast.List) and parameters.elts[0].id == 'params'
    source = LAUNCH_FILE.read_text()
    assert "PathJoinSubstitution([FindPackageShare('eha_sim'), 'config', 'sim.yaml'])" in source
    assert f'CONTROLLERS = {list(CONTROLLERS)}' in source


def test_sim_yaml_configures_the_graph_nodes() -> None:
    config = yaml.safe_load(SIM_YAML.read_text())
    names = {node.name for node in graph_nodes('fuzzy')}
    assert set(config) <= names
    assert config['encoder']['ros__parameters']['backend'] == 'sim'
    assert config['amplifier']['ros__parameters']['port'] == ''
    plant = config['plant']['ros__parameters']
    stroke = yaml.safe_load(PLANT_YAML.read_text())['stroke']
    assert 0 <= plant['initial_position'] <= stroke
    assert plant['tick'] == 1e-3  # the thesis's 1 kHz


def _installed_or_skip(controller: str) -> Path:
    nodes = [*graph_nodes(controller), GraphNode('graph', 'eha_sim', 'graph')]
    missing = [f'{n.package}/{n.executable}' for n in nodes if executable_path(n) is None]
    if missing:
        pytest.skip(f'not installed yet: {", ".join(missing)} (build with scripts/setup)')
    return executable_path(nodes[-1])


class Watcher:
    """Collects the graph's topics in this process while `graph` runs.

    Raw subscriptions keep this process light (the machine also runs the graph): the
    messages are deserialised after the run.
    """

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=DOMAIN_ID)
        self.node = Node('graph_test', context=self.context)
        self.raw: dict[type, list[bytes]] = {EncoderReading: [], MotorCommand: [],
                                             PlantTruth: []}
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        for msg_type, topic, qos in ((EncoderReading, '/eha/encoder/reading',
                                      qos_profile_sensor_data),
                                     (MotorCommand, '/eha/motor_command', reliable),
                                     (PlantTruth, '/eha/sim/truth', reliable)):
            self.node.create_subscription(msg_type, topic, self.raw[msg_type].append, qos,
                                          raw=True)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self.stopping.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def drain(self, quiet: float = 0.3, timeout: float = 10.0) -> None:
        """Wait until no message has come for ``quiet`` s (at most ``timeout`` s).

        The graph's publishers count a message delivered once it is in this process's
        reader cache (the controller's zero command at exit waits for that), but the
        spinning thread may take it from there much later on a loaded machine.
        """
        deadline = time.monotonic() + timeout
        count, since = -1, time.monotonic()
        while time.monotonic() < deadline:
            now_count = sum(len(v) for v in self.raw.values())
            if now_count != count:
                count, since = now_count, time.monotonic()
            elif time.monotonic() - since >= quiet:
                return
            time.sleep(0.05)

    def close(self) -> None:
        # The spinning thread ends before the executor shuts down, not inside its wait.
        self.stopping.set()
        self.thread.join()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def messages(self, msg_type: type) -> list[object]:
        return [deserialize_message(data, msg_type) for data in self.raw[msg_type]]


def run_graph(graph: Path, *arguments: str, timeout: float = 120.0) -> tuple[int, str]:
    env = {**os.environ, 'ROS_DOMAIN_ID': str(DOMAIN_ID)}
    process = subprocess.Popen([str(graph), *arguments], env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    try:
        output, _ = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.terminate()
        output, _ = process.communicate(timeout=30)
        pytest.fail(f'graph did not finish within {timeout} s:\n{output}')
    return process.returncode, output


def test_graph_fails_when_a_node_fails() -> None:
    graph = _installed_or_skip('proportional')
    code, output = run_graph(graph, '--duration', '1', '--controller', 'proportional',
                             '--ros-args', '-p', 'plant:link:=wireless')
    assert code == 1, output
    assert 'plant exited with 2' in output
    assert 'starting encoder' not in output


def test_graph_runs_the_proportional_loop_and_stops_cleanly() -> None:
    graph = _installed_or_skip('proportional')
    step = 100e-6
    watcher = Watcher()
    try:
        start = time.monotonic()
        # The controller holds where the load starts, then steps by 100 um (its
        # reference parameters, eha_controller/controller_node.py).
        code, output = run_graph(
            graph, '--duration', '4', '--controller', 'proportional', '--ros-args',
            '-p', 'controller:reference:=step', '-p', f'controller:reference_amplitude:={step}',
            '-p', 'controller:reference_delay:=0.5')
        elapsed = time.monotonic() - start
        watcher.drain()
    finally:
        watcher.close()
    assert code == 0, output
    for line in ('plant serves the SMT-BD1 on /dev/', 'amplifier active',
                 'controller proportional commanding the motor', '4 s elapsed',
                 'stopping controller', 'controller exited with 0',
                 'amplifier exited with 0', 'plant exited with 0', 'done'):
        assert line in output, output
    assert output.index('stopping controller') < output.index('stopping amplifier') \
        < output.index('stopping encoder') < output.index('stopping plant')
    assert elapsed >= 4.0

    readings = watcher.messages(EncoderReading)
    commands = watcher.messages(MotorCommand)
    truths = watcher.messages(PlantTruth)
    # Both flow at 1 kHz for over 4 s; this process, on the same machine as the graph,
    # may see only part of them (best-effort readings, a reliable queue of depth 10), and
    # the commands only from when discovery has matched it to the controller, which can be
    # after the step has begun.
    assert len(readings) > 400
    assert len(commands) > 400
    assert any(t.motor_speed_demand_rpm > 0 for t in truths)  # towards the step
    # The controller's zero command at stop (its log says when a subscriber did not
    # acknowledge it).
    assert commands[-1].demand_volts == 0.0, output

    start_position = truths[0].position
    reference = start_position + step
    # Kp = 585 V/m with Dp kappa_v / A (Table 2.1) is a first-order loop of time constant
    # A / (Dp kappa_v Kp) = 0.13 s: within 4 s the load has closed most of the step, without
    # overshoot (section 4.1).
    assert abs(reference - truths[-1].position) < 0.2 * step
    assert max(t.position for t in truths) < reference + 0.2 * step
    assert readings[-1].position == pytest.approx(truths[-1].position, abs=1e-6)


def test_children_start_in_sched_fifo_where_permitted():
    probe = [sys.executable, '-c', 'import os; print(os.sched_getscheduler(0), '
             'os.sched_getparam(0).sched_priority)']
    fifo = subprocess.run(probe, preexec_fn=_preexec(10), capture_output=True, text=True,
                          check=True).stdout.split()
    other = subprocess.run(probe, preexec_fn=_preexec(0), capture_output=True, text=True,
                           check=True).stdout.split()
    assert other == [str(os.SCHED_OTHER), '0']
    if realtime_permitted():
        assert fifo == [str(os.SCHED_FIFO), '10']
    else:
        assert fifo == other
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the check left this process as it was
