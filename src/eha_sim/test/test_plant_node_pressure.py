"""In-process tests of the plant node's pressure transducer on ``/eha/pressure``.

References: one reading per plant tick, stamped as that tick's truth; the reading is the
truth's ``p1 - p2`` plus the transducer's Gaussian noise (``pressure_noise`` RMS) quantised
to ``pressure_resolution``; a force F held by the oil column shows as ``dp = -F / A``
(Table 2.1's A), the sign of ``PressureReading``'s "positive pushes the rod out".
"""

from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time

from eha_common.testing import graph_mismatches
from eha_common.topics import COUNT_QOS, LOAD_FRAME_ID, PRESSURE_TOPIC, TRUTH_TOPIC
from eha_msgs.msg import PlantTruth, PressureReading
from eha_sim import plant_node
from eha_sim.plant.model import PlantParameters
from eha_sim.plant_node import PlantNode

PARAMS = PlantParameters.from_yaml(plant_node.default_plant_config())


def stamp_ns(msg: object) -> int:
    return Time.from_msg(msg.header.stamp).nanoseconds


class Probe:
    """A plant node and a subscriber of its truth and pressure, spun in a thread."""

    def __init__(self, context: rclpy.Context, **parameters: object) -> None:
        self.node = PlantNode(context=context, parameter_overrides=[
            Parameter(name, value=value) for name, value in parameters.items()])
        self.probe = Node('pressure_probe', context=context)
        self.truths: list[PlantTruth] = []
        self.readings: list[PressureReading] = []
        self.probe.create_subscription(PlantTruth, TRUTH_TOPIC, self.truths.append, 10_000)
        self.probe.create_subscription(PressureReading, PRESSURE_TOPIC, self.readings.append,
                                       COUNT_QOS)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stopping.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def pairs(self, after_ns: int, count: int) -> list[tuple[PlantTruth, PressureReading]]:
        """Wait for ``count`` readings stamped after ``after_ns``; pair each with its truth."""
        deadline = time.monotonic() + 10.0
        while sum(stamp_ns(r) > after_ns for r in list(self.readings)) < count:
            assert time.monotonic() < deadline, 'too few pressure readings'
            time.sleep(0.01)
        time.sleep(0.05)  # the truths of the same ticks
        truth_at = {stamp_ns(t): t for t in list(self.truths)}
        readings = [r for r in list(self.readings) if stamp_ns(r) > after_ns]
        return [(truth_at[stamp_ns(r)], r) for r in readings if stamp_ns(r) in truth_at]

    def close(self) -> None:
        self._stopping.set()
        self._thread.join()
        self.executor.shutdown()
        self.node.destroy_node()
        self.probe.destroy_node()


@pytest.fixture
def probe(context: rclpy.Context) -> object:
    made: list[Probe] = []

    def make(**parameters: object) -> Probe:
        made.append(Probe(context, **parameters))
        return made[-1]

    yield make
    for p in made:
        p.close()


def plant_file(tmp_path: Path, **changes: float) -> str:
    """Write the default plant parameters with ``changes`` to a YAML file; return its path."""
    values = dataclasses.asdict(dataclasses.replace(PARAMS, **changes))
    path = tmp_path / 'plant.yaml'
    path.write_text(yaml.safe_dump(values))
    return str(path)


def test_pressure_is_advertised_with_its_qos(probe: object) -> None:
    assert graph_mismatches(probe().node) == []


def test_one_reading_per_tick_carries_the_transducer_noise_and_resolution(
    probe: object,
) -> None:
    p = probe()
    pairs = p.pairs(p.node.get_clock().now().nanoseconds, 400)
    assert len(pairs) >= 300  # every reading has the truth of its tick
    stamps = [stamp_ns(r) for _, r in pairs]
    assert len(set(stamps)) == len(stamps)  # one reading per tick
    readings = np.array([r.pressure_difference for _, r in pairs])
    true = np.array([t.pressure_difference for t, _ in pairs])
    steps = readings / PARAMS.pressure_resolution
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    deviation = readings - true
    # Gaussian noise plus a uniform quantisation error of resolution / sqrt(12) RMS.
    rms = np.hypot(PARAMS.pressure_noise, PARAMS.pressure_resolution / np.sqrt(12.0))
    assert np.std(deviation) == pytest.approx(rms, rel=0.2)
    assert abs(np.mean(deviation)) < 4.0 * rms / np.sqrt(len(pairs))
    assert all(r.header.frame_id == LOAD_FRAME_ID for _, r in pairs)


def test_a_noiseless_transducer_reads_the_load_force_over_the_area(
    probe: object, tmp_path: Path,
) -> None:
    p = probe(plant_config=plant_file(tmp_path, pressure_noise=0.0, pressure_resolution=0.0),
              external_force=200.0)
    pairs = p.pairs(p.node.get_clock().now().nanoseconds, 300)
    assert len(pairs) >= 200
    for truth, reading in pairs:
        assert reading.pressure_difference == truth.pressure_difference
    # The oil column holds the force (its spring settles in ms; friction takes a share).
    held = np.median([r.pressure_difference for _, r in pairs[-100:]])
    assert -200.0 / PARAMS.area * 1.1 < held < -200.0 / PARAMS.area * 0.5
