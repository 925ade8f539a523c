"""Test support for EHA nodes: an rclpy context per test on a domain of its own, spin helpers.

A package's ``test/conftest.py`` imports the fixture (``from eha_common.testing import
context``), so every node test gets a fresh ``rclpy.Context`` that is shut down after it.
:func:`graph_mismatches` checks a node's publishers against the graph's topic list.
"""

from __future__ import annotations

import itertools
import os
import time
from typing import TYPE_CHECKING

import pytest
import rclpy
from rclpy.context import Context

from .topics import find_topic

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from rclpy.executors import Executor
    from rclpy.node import Node

DOMAIN_IDS = range(20, 220)
"""DDS domains the tests draw from (Fast DDS takes 0-232; ``ros2 daemon`` sits on 0)."""
_next = itertools.count()

INFRASTRUCTURE_TOPICS = ('/rosout', '/parameter_events')
"""Topics every rclpy node publishes on for ROS itself, not part of the graph."""


def domain_id() -> int:
    """Return a domain for one test: different per process and per call, so runs cannot meet."""
    span = len(DOMAIN_IDS)
    return DOMAIN_IDS[(os.getpid() * 7 + next(_next)) % span]


@pytest.fixture
def context() -> Iterator[Context]:
    """Yield an initialised ``rclpy.Context`` on a domain of its own; shut it down after."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id())
    yield ctx
    rclpy.try_shutdown(context=ctx)


def spin_until(executor: Executor, predicate: Callable[[], object], timeout: float,
               step: float = 0.001) -> bool:
    """Spin ``executor`` until ``predicate()`` is true (True) or ``timeout`` [s] passes (False)."""
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        if time.monotonic() >= deadline:
            return False
        executor.spin_once(timeout_sec=step)


def spin_for(executor: Executor, seconds: float, step: float = 0.001) -> None:
    """Spin ``executor`` for ``seconds``."""
    spin_until(executor, lambda: False, seconds, step)


def graph_mismatches(node: Node) -> list[str]:
    """Return how ``node``'s publishers differ from GRAPH_TOPICS; empty when they all match.

    Each publisher's topic must be a graph topic, of its message type, offering its
    reliability and durability.
    """
    mismatches = []
    for publisher in node.publishers:
        name = publisher.topic_name
        if name in INFRASTRUCTURE_TOPICS:
            continue
        topic = find_topic(name)
        if topic is None:
            mismatches.append(f'{name}: not in GRAPH_TOPICS')
            continue
        msg_type = publisher.msg_type
        msgtype = f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'
        if msgtype != topic.msgtype:
            mismatches.append(f'{name}: {msgtype}, GRAPH_TOPICS says {topic.msgtype}')
        offered = publisher.qos_profile
        for policy in ('reliability', 'durability'):
            if getattr(offered, policy) != getattr(topic.qos, policy):
                mismatches.append(f'{name}: {policy} {getattr(offered, policy).name}, '
                                  f'GRAPH_TOPICS says {getattr(topic.qos, policy).name}')
    return mismatches


__all__ = ['DOMAIN_IDS', 'INFRASTRUCTURE_TOPICS', 'context', 'domain_id', 'graph_mismatches',
           'spin_for', 'spin_until']
