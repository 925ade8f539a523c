"""Polled subscriptions for the 1 kHz topics: taken in batches or at a deadline, not by callback.

A :class:`PolledSubscription` lives on a hidden node no executor spins (:func:`intake_node`)
and is read by its owner when it needs the data; it counts messages lost from the
publisher's sequence numbers. Why and how: docs/nodes.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, TypeVar

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

MessageT = TypeVar('MessageT')


@dataclass(frozen=True)
class MessageInfo:
    """Middleware information of one taken message.

    Attributes:
        source_ns: Publication time at the publisher [ns, system clock].
        received_ns: Reception time in this process's middleware [ns, system clock].
        sequence: The publisher's sequence number of the message.

    """

    source_ns: int
    received_ns: int
    sequence: int


def intake_node(owner: Node) -> Node:
    """Return a hidden node beside ``owner`` for its polled subscriptions (never spun)."""
    return Node(f'_{owner.get_name()}_intake', namespace=owner.get_namespace(),
                context=owner.context, start_parameter_services=False,
                enable_rosout=False)


class PolledSubscription(Generic[MessageT]):
    """A subscription its owner reads with :meth:`take_all`, :meth:`take_newest` or :meth:`wait`.

    Args:
        node: The node to subscribe on; one that no executor spins (:func:`intake_node`).
        msg_type: Message class.
        topic: Topic name.
        qos: QoS; its depth is how much a poll may fall behind before messages are lost.
        raw: Take serialized CDR bytes instead of message objects.

    Attributes:
        taken: Messages taken so far.
        lost: Messages missing from the publisher's sequence while the topic had one
            publisher (see the module doc).

    """

    def __init__(self, node: Node, msg_type: type, topic: str, qos: QoSProfile,
                 raw: bool = False) -> None:
        self._subscription = node.create_subscription(msg_type, topic, _never_called, qos,
                                                      raw=raw)
        self._handle = self._subscription.handle
        self._msg_type = msg_type
        self._raw = raw
        self._last_sequence: int | None = None
        self._wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
        self.taken = 0
        self.lost = 0

    def publisher_count(self) -> int:
        """Return how many publishers the subscription has matched."""
        return self._subscription.get_publisher_count()

    def _account(self, info: dict[str, Any]) -> MessageInfo:
        sequence = info['publication_sequence_number']
        last = self._last_sequence
        # Sequence numbers are per publisher: a gap means loss only while there is one.
        if last is not None and sequence > last + 1 and self.publisher_count() == 1:
            self.lost += sequence - last - 1
        self._last_sequence = sequence
        self.taken += 1
        return MessageInfo(info['source_timestamp'], info['received_timestamp'], sequence)

    def take_all(self) -> list[tuple[MessageT, MessageInfo]]:
        """Take every queued message, oldest first."""
        out = []
        append, take, account = out.append, self._handle.take_message, self._account
        msg_type, raw = self._msg_type, self._raw
        with self._handle:
            while (taken := take(msg_type, raw)) is not None:
                append((taken[0], account(taken[1])))
        return out

    def take_newest(self) -> tuple[MessageT, MessageInfo] | None:
        """Take every queued message and return the newest; None when none was queued."""
        batch = self.take_all()
        return batch[-1] if batch else None

    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s], the GIL released; True if a message is queued."""
        wait_set = self._wait_set
        wait_set.clear_entities()
        wait_set.add_subscription(self._handle)
        wait_set.wait(max(round(timeout * 1e9), 0))
        return bool(wait_set.get_ready_entities('subscription'))


def _never_called(message: object) -> None:  # pragma: no cover - no executor spins the node
    msg = 'a polled subscription was spun by an executor'
    raise RuntimeError(msg)


__all__ = ['MessageInfo', 'PolledSubscription', 'intake_node']
