"""Where the package's parallel stages run their units of work (a shard of a buffer build, a
drive of the closed loop): worker processes on this machine, or the tasks of a Ray cluster.

:class:`Executor` maps a module-level function over jobs and yields each result as it
finishes, whichever engine runs them; the results are the same (each unit writes its own files
and returns its counts). With Ray (``pip install 'driving-style-encoder[ray]'``) a failed task
is retried ``retries`` times (a crashed worker and an exception alike) and then reported by the
name of its unit, never dropped; a unit already finished by a killed run is skipped by the stage
itself (its sealed files), as with the local executor.
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor as FuturesExecutor
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

__all__ = ["EXECUTORS", "Executor", "InProcessPool", "TaskFailedError", "spawn_pool"]

#: The engines an :class:`Executor` can use.
EXECUTORS = ("local", "ray")


class InProcessPool(FuturesExecutor):
    """A pool of one worker that is this process: each job runs when it is submitted (its
    exception is the future's, as from a worker). What ``workers == 1`` means for the process
    pools, as for :meth:`Executor.imap_unordered`: no child to spawn and import the package
    (seconds per stage)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        future: Future[Any] = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as err:  # the future carries it, as a worker's would
            future.set_exception(err)
        return future


def spawn_pool(workers: int, jobs: int) -> FuturesExecutor:
    """At most ``workers`` (0: one per CPU) worker processes, no more than ``jobs``; spawned,
    not forked: the parent may hold torch's threads. One worker is this process
    (:class:`InProcessPool`)."""
    n = min(workers or os.cpu_count() or 1, max(1, jobs))
    if n == 1:
        return InProcessPool()
    return ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn"))


class TaskFailedError(RuntimeError):
    """A unit of work failed on every try (its name, the tries and the last error)."""


@dataclass(frozen=True)
class Executor:
    """``kind`` "local" (worker processes of this machine) or "ray"; ``address``: the Ray
    cluster to join (None: start a local Ray with ``workers`` CPUs, or join the one this
    process already started); ``retries``: further tries of a failed Ray task."""

    kind: str = "local"
    address: str | None = None
    retries: int = 2

    def __post_init__(self) -> None:
        if self.kind not in EXECUTORS:
            raise ValueError(f"Executor.kind must be one of {list(EXECUTORS)}, got {self.kind!r}")
        if self.address is not None and self.kind != "ray":
            raise ValueError("Executor.address (--ray-address) needs kind 'ray' (--executor ray)")
        if self.retries < 0:
            raise ValueError(f"Executor.retries must be >= 0, got {self.retries}")

    @classmethod
    def of(cls, kind: str, address: str, where: str) -> Executor:
        """The executor of a configuration's ``executor`` / ``ray_address`` fields (address "":
        none); a bad value is a ValueError beginning ``where``."""
        try:
            return cls(kind, address or None)
        except ValueError as err:
            raise ValueError(f"{where}: {err}") from None

    def describe(self) -> dict[str, Any]:
        """What a run's resolved configuration records about its executor."""
        return {"executor": self.kind, "ray_address": self.address}

    def imap_unordered(
        self,
        fn: Callable[[Any], Any],
        jobs: Sequence[Any],
        workers: int,
        names: Sequence[str],
        what: str,
    ) -> Iterator[Any]:
        """``fn(job)`` of every job (``fn`` a module-level function), each result as its job
        finishes, on at most ``workers`` processes (local; 0: one per CPU, 1: in this process)
        or tasks in flight (Ray; 0: as many as the cluster runs). ``names[k]`` names job k and
        ``what`` the stage in a :class:`TaskFailedError`."""
        if len(names) != len(jobs):
            raise ValueError(f"{what}: {len(jobs)} jobs but {len(names)} names")
        if not jobs:
            return  # nothing to start (a resume with every unit done)
        if self.kind == "local":
            if workers == 1:
                yield from (fn(j) for j in jobs)
                return
            with multiprocessing.get_context("spawn").Pool(workers or None) as pool:
                yield from pool.imap_unordered(fn, jobs)
            return
        import ray  # the ray extra (ModuleNotFoundError: the CLI names it)

        if not ray.is_initialized():
            # No usage statistics sent to Ray's servers unless the user asked for them.
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            cpus = None if self.address else (workers or os.cpu_count() or 1)
            ray.init(
                address=self.address,
                num_cpus=cpus,
                include_dashboard=False,
                log_to_driver=False,
                configure_logging=False,
            )
        task = ray.remote(num_cpus=1, max_retries=self.retries, retry_exceptions=True)(fn)
        # At most ``workers`` tasks in flight (0: all), as with the local processes: a unit may
        # run several planner threads sized for that many workers.
        limit = workers or len(jobs)
        queue = iter(enumerate(jobs))
        pending: dict[Any, int] = {}
        for k, j in itertools.islice(queue, limit):
            pending[task.remote(j)] = k
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            k = pending.pop(done[0])
            for k_next, j in itertools.islice(queue, 1):
                pending[task.remote(j)] = k_next
            try:
                result = ray.get(done[0])
            except ray.exceptions.RayError as err:
                for ref in pending:
                    ray.cancel(ref)
                raise TaskFailedError(
                    f"{what}: {names[k]} failed on all {self.retries + 1} tries: {_last_line(err)}"
                ) from err
            yield result


def _last_line(err: BaseException) -> str:
    """The last non-empty line of an error (a Ray task error carries the remote traceback)."""
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    return lines[-1] if lines else type(err).__name__
