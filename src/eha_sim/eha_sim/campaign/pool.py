"""Where a campaign's runs execute: a local process pool, or this process for one job."""

from __future__ import annotations

import contextlib
import os
from concurrent.futures import ProcessPoolExecutor
from contextlib import AbstractContextManager


def default_jobs() -> int:
    """Return the processes of a campaign without ``--jobs``: 2, or 1 on a single core."""
    return min(2, os.cpu_count() or 1)


def process_pool(jobs: int) -> AbstractContextManager[ProcessPoolExecutor | None]:
    """Return a pool of ``jobs`` processes to work in, or None (work in this one) for 1."""
    return ProcessPoolExecutor(max_workers=jobs) if jobs > 1 else contextlib.nullcontext()
