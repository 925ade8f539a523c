"""Where a campaign's runs execute: local processes, this process, or a Dask cluster.

Usage and what a cluster's workers must share: docs/campaign.md ("Running on a cluster").
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from distributed import Client

CONNECT_TIMEOUT_S = 10.0
"""How long a ``--scheduler`` may take to answer before the command gives up [s]."""


class SchedulerError(Exception):
    """A Dask scheduler that cannot be used, said in one line."""


def default_jobs() -> int:
    """Return the processes of a campaign without ``--jobs``: 2, or 1 on a single core."""
    return min(2, os.cpu_count() or 1)


@contextlib.contextmanager
def process_pool(jobs: int, scheduler: str | None = None) -> Iterator[Executor | None]:
    """Yield where to submit a campaign's jobs; None means work in this process.

    Without ``scheduler``: a pool of ``jobs`` local processes, or None for 1. With it (a
    ``tcp://host:port`` address): the executor of a Dask client connected to that
    scheduler, the cluster's workers in place of the local processes (``jobs`` unused); its
    ``map`` keeps the order of its inputs and takes (and ignores) ``chunksize``.

    Raises:
        SchedulerError: dask.distributed missing, or no scheduler answering at the address.

    """
    if scheduler is None:
        if jobs > 1:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                yield pool
        else:
            yield None
        return
    client = _connect(scheduler)
    try:
        # Not pure: every job is a run of its own, even two with equal arguments.
        yield client.get_executor(pure=False)
    finally:
        client.close()


def _connect(scheduler: str) -> Client:
    try:
        from distributed import Client
    except ImportError:
        msg = ('--scheduler needs dask.distributed, which is not installed in this Python '
               '(scripts/setup installs the pinned version)')
        raise SchedulerError(msg) from None
    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        msg = (f'--scheduler {scheduler}: no Dask scheduler answered within '
               f'{CONNECT_TIMEOUT_S:g} s ({type(exc).__name__})')
        raise SchedulerError(msg) from None
