"""Replay node: republishes a bag's topics at recorded timing, faster, or as fast as possible.

Normal mode republishes the bag's serialized messages unchanged, with the QoS recorded in
the bag; ``reference_only`` turns the recorded controller reference into
``/eha/reference`` for a live controller with ``reference:=topic``. Timing and modes:
docs/nodes.md.

Usage: ``replay BAG [--rate R] [--loop] [--reference-only] [--topics T ...]`` or the same
as ROS parameters (``--ros-args -p bag_path:=BAG -p rate:=2.0``).
"""

from __future__ import annotations

import argparse
import time
from functools import partial
from typing import TYPE_CHECKING

from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.utilities import remove_ros_args

from eha_common.runtime import descriptor, run_node
from eha_common.topics import (
    LOAD_FRAME_ID,
    REFERENCE_TOPIC,
    RELIABLE_QOS,
    find_topic,
    message_class,
    with_depth,
)
from eha_msgs.msg import Reference
from eha_sim.bags.store import node_qos, open_bag, recorded_references

if TYPE_CHECKING:
    from collections.abc import Iterator, Sequence

    from rclpy.publisher import Publisher
    from rosbags.interfaces import Connection

TICK = 1e-3
"""Period of the replay timer [s]."""
FAST_BATCH = 200
"""Messages published per tick at ``rate`` 0."""
PUBLISHER_DEPTH = 1000
"""History of volatile replay publishers, so a fast replay keeps unacknowledged samples."""


_descriptor = partial(descriptor, read_only=True)
"""Descriptor of a replay parameter: all are read-only."""


class ReplayNode(Node):
    """Publishes a bag's messages on schedule.

    Attributes:
        published: Messages published so far (all loops).
        finished: The last message was published and ``loop`` is off.

    """

    def __init__(self, **kwargs: object) -> None:
        """Declare the parameters, open the bag and create the publishers.

        Args:
            kwargs: Passed to rclpy.node.Node (context, parameter_overrides, ...).

        Raises:
            rclpy.exceptions.ParameterException: A parameter is invalid.
            ValueError: The bag lacks the topics asked for.
            IncompleteBagError: The bag needs ``eha_bag recover`` first.

        """
        super().__init__('replay', **kwargs)
        self.add_on_set_parameters_callback(self._check_parameters)
        bag_path = self.declare_parameter(
            'bag_path', '', _descriptor('bag directory to replay')).value
        self.rate = self.declare_parameter('rate', 1.0, _descriptor(
            'replay speed: 1 recorded timing, 2 twice as fast, 0 as fast as possible',
            floating=(0.0, 1000.0))).value
        self.loop = self.declare_parameter(
            'loop', False, _descriptor('start again after the last message')).value
        self.reference_only = self.declare_parameter('reference_only', False, _descriptor(
            f'publish only the recorded reference, as {REFERENCE_TOPIC} (eha_msgs/Reference)'
        )).value
        start_delay = self.declare_parameter('start_delay', 0.5, _descriptor(
            'wait before the first message, for subscribers to match [s]',
            floating=(0.0, 60.0))).value

        self._reader = open_bag(bag_path)
        self._reader.open()
        try:
            bag_topics = sorted(self._reader.topics)
            self.topics = self.declare_parameter('topics', bag_topics, _descriptor(
                'topics to republish (default every topic of the bag; ignored with '
                'reference_only)')).value
            self._replay_publishers: dict[str, Publisher] = {}
            if self.reference_only:
                self._replay_publishers[REFERENCE_TOPIC] = self.create_publisher(
                    Reference, REFERENCE_TOPIC, with_depth(RELIABLE_QOS, PUBLISHER_DEPTH))
                self._connections = []
            else:
                if missing := sorted(set(self.topics) - set(bag_topics)):
                    msg = f'topics: {", ".join(missing)} not in the bag ({", ".join(bag_topics)})'
                    raise ValueError(msg)
                self._connections = [x for x in self._reader.connections if x.topic in self.topics]
                for connection in self._connections:
                    if connection.topic not in self._replay_publishers:
                        self._replay_publishers[connection.topic] = self._create_replay_publisher(
                            connection)
        except BaseException:
            self._reader.close()
            raise
        self.published = 0
        self.finished = False
        self._source = self._messages()
        self._next = next(self._source, None)
        self._t0_ns = 0 if self._next is None else self._next[0]
        self._start_ns = time.monotonic_ns() + round(start_delay * 1e9)
        self._timer = self.create_timer(TICK, self.tick)
        topics = len(self._replay_publishers)
        mode = 'reference only' if self.reference_only else f'{topics} topics'
        self.get_logger().info(f'replaying {bag_path} ({mode}) at rate {self.rate:g}')

    def _create_replay_publisher(self, connection: Connection) -> Publisher:
        """Create a publisher with the recorded QoS (else the graph's), deep unless latched."""
        if offered := connection.ext.offered_qos_profiles:
            qos = node_qos(offered[0])
        elif topic := find_topic(connection.topic):
            qos = topic.qos
        else:
            qos = RELIABLE_QOS
        if qos.durability != DurabilityPolicy.TRANSIENT_LOCAL:
            qos = with_depth(qos, PUBLISHER_DEPTH)
        return self.create_publisher(message_class(connection.msgtype), connection.topic, qos)

    def _check_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == 'bag_path' and not parameter.value:
                return SetParametersResult(
                    successful=False, reason='bag_path: name the bag directory to replay')
        return SetParametersResult(successful=True)

    def _messages(self) -> Iterator[tuple[int, str, bytes | float]]:
        """Yield (log time [ns], topic, CDR bytes or recorded reference [m]) in time order."""
        if self.reference_only:
            for timestamp, reference in recorded_references(self._reader):
                yield timestamp, REFERENCE_TOPIC, reference
        else:
            for connection, timestamp, data in self._reader.messages(self._connections):
                yield timestamp, connection.topic, data

    def _publish(self, topic: str, payload: bytes | float) -> None:
        if isinstance(payload, bytes):
            self._replay_publishers[topic].publish(payload)
        else:
            reference = Reference()
            reference.header.stamp = self.get_clock().now().to_msg()
            reference.header.frame_id = LOAD_FRAME_ID
            reference.position = payload
            self._replay_publishers[topic].publish(reference)
        self.published += 1

    def tick(self) -> None:
        """Publish every message that is due."""
        elapsed_ns = time.monotonic_ns() - self._start_ns
        if elapsed_ns < 0:
            return
        budget = FAST_BATCH
        while self._next is not None:
            timestamp, topic, payload = self._next
            if self.rate == 0.0:
                if budget == 0:
                    return
                budget -= 1
            elif (timestamp - self._t0_ns) / self.rate > elapsed_ns:
                return
            self._publish(topic, payload)
            self._next = next(self._source, None)
            if self._next is None and self.loop:
                self._source = self._messages()
                self._next = next(self._source, None)
                self._start_ns = time.monotonic_ns()
                elapsed_ns = 0
        self.finished = True
        self._timer.cancel()
        self.get_logger().info(f'replay finished: {self.published} messages')

    def destroy_node(self) -> None:
        """Close the bag and destroy the node."""
        self._reader.close()
        super().destroy_node()


def _overrides(argv: Sequence[str]) -> list[Parameter]:
    """Parameters given as ``replay BAG --rate R --loop --reference-only --topics ...``."""
    parser = argparse.ArgumentParser(prog='replay', description=__doc__.split('\n')[0])
    parser.add_argument('bag', nargs='?', help='bag directory (parameter bag_path)')
    parser.add_argument('--rate', type=float, help='1 recorded timing, 0 as fast as possible')
    parser.add_argument('--loop', action='store_true', default=None, help='replay forever')
    parser.add_argument('--reference-only', action='store_true', default=None,
                        help='publish the recorded reference as /eha/reference')
    parser.add_argument('--topics', nargs='+', help='topics to republish')
    parser.add_argument('--start-delay', type=float, help='wait before the first message [s]')
    args = parser.parse_args(argv)
    given = {
        'bag_path': args.bag, 'rate': args.rate, 'loop': args.loop,
        'reference_only': args.reference_only, 'topics': args.topics,
        'start_delay': args.start_delay,
    }
    return [Parameter(name, value=value) for name, value in given.items() if value is not None]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the replay; return 0 when done, 1 on an unusable bag or error, 2 on bad parameters."""
    return run_node(
        'replay', argv,
        lambda: ReplayNode(parameter_overrides=_overrides(remove_ros_args(args=argv)[1:])),
        done=lambda node: node.finished,
        start_errors=(((ParameterException, ValueError), 2, 'invalid parameter'),
                      ((Exception,), 1, 'cannot replay')))


__all__ = ['ReplayNode', 'main']
