r"""Recorder node: writes every topic of the graph into one crash-safe rosbag2 bag.

Every ``poll_period`` it takes what is queued on polled, raw subscriptions
(:mod:`eha_common.intake`, each with its topic's reliability and durability from
:data:`eha_common.topics.GRAPH_TOPICS`) and hands the CDR bytes to
:class:`~eha_sim.bags.store.BagRecorder`; ``/diagnostics`` counts what was received,
written and lost. Flushing, signals, metadata: docs/nodes.md.

Example (``metadata_json`` quoted twice: ROS parses ``-p`` values as YAML)::

    recorder --ros-args -p bag_path:=runs/step1 \
        -p metadata_json:="'{\"scenario\": \"step\", \"seed\": 1}'"
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node

from eha_common.intake import PolledSubscription, intake_node
from eha_common.runtime import descriptor, diagnostics_array, run_node
from eha_common.topics import (
    DIAGNOSTICS_TOPIC,
    GRAPH_TOPICS,
    RELIABLE_QOS,
    find_topic,
    message_class,
    with_depth,
)
from eha_sim.bags.store import BagError, BagRecorder, BagWriteError, bag_qos

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rclpy.parameter import Parameter

SUBSCRIPTION_DEPTH = 1000
"""Queue of every recorder subscription [messages]: seconds of the 1 kHz topics."""


@dataclass
class TopicCounters:
    """Messages of one topic since the start.

    Attributes:
        received: Taken from the recorder's polled subscription.
        written: Written to the bag.
        lost: Lost before delivery (gaps in the publisher's sequence numbers).
        write_errors: Received but not written (the storage refused a write).

    """

    received: int = 0
    written: int = 0
    lost: int = 0
    write_errors: int = 0


_descriptor = partial(descriptor, read_only=True)
"""Descriptor of a recorder parameter: all are read-only."""


class RecorderNode(Node):
    """Records the graph's topics into a bag.

    Attributes:
        recorder: The bag being written.
        counters: Counters per topic.
        write_error: Why the bag was closed early (the storage refused a write), None
            while it records: the node stops then.

    """

    def __init__(self, **kwargs: object) -> None:
        """Declare the parameters, create the bag and subscribe.

        Args:
            kwargs: Passed to rclpy.node.Node (context, parameter_overrides, ...).

        Raises:
            rclpy.exceptions.ParameterException: A parameter is invalid.

        """
        super().__init__('recorder', **kwargs)
        self.add_on_set_parameters_callback(self._check_parameters)
        bag_path = self.declare_parameter('bag_path', '', _descriptor(
            'bag directory to create; empty: eha_<date>-<time> in the working directory'
        )).value
        metadata_json = self.declare_parameter('metadata_json', '{}', _descriptor(
            'run metadata as a JSON object (scenario, controller, parameters, seed)'
        )).value
        topics = self.declare_parameter('topics', [x.name for x in GRAPH_TOPICS], _descriptor(
            'topics to record, each one of the graph topics of docs/architecture.md'
        )).value
        flush_period = self.declare_parameter('flush_period', 1.0, _descriptor(
            'longest time between flushes to disk, the most a kill loses [s]',
            floating=(0.01, 60.0),
        )).value
        diagnostics_period = self.declare_parameter('diagnostics_period', 1.0, _descriptor(
            'period of the status on /diagnostics [s]', floating=(0.01, 60.0)
        )).value
        poll_period = self.declare_parameter('poll_period', 0.01, _descriptor(
            'time between two takes of everything queued [s]; at most the queue '
            f'({SUBSCRIPTION_DEPTH} messages) at the fastest topic rate',
            floating=(0.001, 0.5),
        )).value

        path = Path(bag_path or f'eha_{datetime.now():%Y%m%d-%H%M%S}')
        self.recorder = BagRecorder(path, json.loads(metadata_json), flush_period)
        self.counters = {topic: TopicCounters() for topic in topics}
        self._last_error = ''
        self.write_error: str | None = None
        self._received_at_last_report = 0
        self._intake = intake_node(self)
        self._polled: dict[str, PolledSubscription[bytes]] = {}
        try:
            for name in topics:
                topic = find_topic(name)
                self.recorder.add_topic(name, topic.msgtype, bag_qos(topic.qos))
                self._polled[name] = PolledSubscription(
                    self._intake, message_class(topic.msgtype), name,
                    with_depth(topic.qos, SUBSCRIPTION_DEPTH), raw=True)
        except BaseException:
            self.recorder.close()
            self._intake.destroy_node()
            raise
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                                      RELIABLE_QOS)
        self.create_timer(poll_period, self.poll)
        self.create_timer(flush_period / 2, self.flush_if_due)
        self.create_timer(diagnostics_period, self.publish_diagnostics)
        self.get_logger().info(f'recording {len(topics)} topics into {path}')

    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Check what the descriptors' ranges cannot express."""
        for parameter in parameters:
            if parameter.name == 'bag_path' and parameter.value and Path(parameter.value).exists():
                return SetParametersResult(successful=False, reason=(
                    f'bag_path: {parameter.value} exists; a bag is never overwritten'))
            if parameter.name == 'metadata_json':
                try:
                    metadata = json.loads(parameter.value)
                except json.JSONDecodeError as exc:
                    return SetParametersResult(
                        successful=False, reason=f'metadata_json: not JSON ({exc})')
                if not isinstance(metadata, dict):
                    return SetParametersResult(
                        successful=False, reason='metadata_json: must be a JSON object')
            if parameter.name == 'topics':
                unknown = [x for x in parameter.value if find_topic(x) is None]
                if unknown:
                    return SetParametersResult(successful=False, reason=(
                        f'topics: {", ".join(unknown)} not graph topics (known: '
                        f'{", ".join(x.name for x in GRAPH_TOPICS)})'))
                if len(set(parameter.value)) != len(parameter.value):
                    return SetParametersResult(
                        successful=False, reason='topics: a topic is listed twice')
        return SetParametersResult(successful=True)

    def poll(self) -> None:
        """Write everything queued on every topic, stamped with its reception time."""
        for topic, subscription in self._polled.items():
            for data, info in subscription.take_all():
                self.receive(topic, data, info.received_ns)
            self.counters[topic].lost = subscription.lost

    def receive(self, topic: str, data: bytes, received_ns: int) -> None:
        """Write one serialized message received at ``received_ns`` [ns]."""
        counters = self.counters[topic]
        counters.received += 1
        if self.write_error is not None:
            counters.write_errors += 1
            return
        try:
            self.recorder.write(topic, received_ns, data)
        except BagWriteError as exc:
            self._closed_by(exc, topic)
            counters.write_errors += 1
            return
        counters.written += 1

    def flush_if_due(self) -> None:
        """Flush the bag when its flush period has passed (nothing after a write error)."""
        if self.write_error is not None:
            return
        try:
            self.recorder.flush_if_due()
        except BagWriteError as exc:
            self._closed_by(exc, '')

    def _closed_by(self, error: BagWriteError, topic: str) -> None:
        self.write_error = str(error)
        self._last_error = f'{topic}: {error.error}' if topic else str(error.error)

    def diagnostic_status(self) -> DiagnosticStatus:
        """Summarise the recording; lost messages or failed writes make it an error."""
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: bag {self.recorder.path.name}'
        status.hardware_id = str(self.recorder.path)
        totals = TopicCounters(*(sum(getattr(c, f) for c in self.counters.values())
                                 for f in ('received', 'written', 'lost', 'write_errors')))
        dropped = totals.lost + totals.write_errors
        if dropped:
            status.level = DiagnosticStatus.ERROR
            status.message = (f'{dropped} messages dropped ({totals.lost} lost before '
                              f'reception, {totals.write_errors} failed writes)')
            if self._last_error:
                status.message += f'; last error: {self._last_error}'
        else:
            status.level = DiagnosticStatus.OK
            recent = totals.received - self._received_at_last_report
            status.message = f'{totals.written} messages written, {recent} since last report'
        self._received_at_last_report = totals.received
        status.values = [
            KeyValue(key=f'{topic} received/written/lost/write_errors',
                     value=f'{c.received}/{c.written}/{c.lost}/{c.write_errors}')
            for topic, c in self.counters.items()
        ]
        return status

    def publish_diagnostics(self) -> None:
        """Publish the recorder's status on /diagnostics."""
        status = self.diagnostic_status()
        self._diagnostics_pub.publish(diagnostics_array(self.get_clock(), status))

    def destroy_node(self) -> None:
        """Write what is still queued, close the bag (summary, footer, metadata.yaml), destroy."""
        try:
            self.poll()
            self.recorder.close()
        except BagWriteError as exc:  # the last chunk or the summary did not fit: main says it
            self._closed_by(exc, '')
        finally:
            self._intake.destroy_node()
            super().destroy_node()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the recorder; return 0, 1 when the bag cannot be written, 2 on a bad parameter."""
    return run_node(
        'recorder', argv, RecorderNode,
        failure=lambda node: node.write_error,
        start_errors=(((ParameterException, ValueError), 2, 'invalid parameter'),
                      ((OSError, BagError), 1, 'cannot record')))


__all__ = ['RecorderNode', 'TopicCounters', 'main']
