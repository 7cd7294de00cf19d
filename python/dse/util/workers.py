"""Worker processes of the package's parallel stages."""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

__all__ = ["spawn_pool"]


def spawn_pool(workers: int, jobs: int) -> ProcessPoolExecutor:
    """At most ``workers`` (0: one per CPU) worker processes, no more than ``jobs``; spawned,
    not forked: the parent may hold torch's threads."""
    n = min(workers or os.cpu_count() or 1, max(1, jobs))
    return ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn"))
