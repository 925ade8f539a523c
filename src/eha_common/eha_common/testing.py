"""Test support for EHA nodes: an rclpy context per test on a domain of its own, spin helpers.

A package's ``test/conftest.py`` imports the fixture (``from eha_common.testing import
context``), so every node test gets a fresh ``rclpy.Context`` that is shut down after it.
"""

from __future__ import annotations

import itertools
import os
import time
from typing import TYPE_CHECKING

import pytest
import rclpy
from rclpy.context import Context

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from rclpy.executors import Executor

DOMAIN_IDS = range(20, 220)
"""DDS domains the tests draw from (Fast DDS takes 0-232; ``ros2 daemon`` sits on 0)."""
_next = itertools.count()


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
