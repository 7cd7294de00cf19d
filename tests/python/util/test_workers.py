"""The process pools of the stages that map a function over a few jobs (exports, pictures):
one worker is this process, more are spawned children; either way a job's error is its
future's."""

from __future__ import annotations

import os

import pytest

from dse.util.workers import InProcessPool, spawn_pool


def _fails(k: int) -> int:
    raise ValueError(f"job {k} cannot be done")


@pytest.mark.parametrize(("workers", "jobs"), [(1, 3), (0, 1), (4, 1)])
def test_one_worker_is_this_process(workers: int, jobs: int) -> None:
    with spawn_pool(workers, jobs) as pool:
        assert isinstance(pool, InProcessPool)
        assert [pool.submit(os.getpid).result() for _ in range(jobs)] == [os.getpid()] * jobs


def test_two_workers_are_spawned_children() -> None:
    with spawn_pool(2, 2) as pool:  # (a builtin: the children cannot import this module)
        assert not isinstance(pool, InProcessPool)
        pid = pool.submit(os.getpid).result()
    assert pid != os.getpid()


def test_a_failed_job_raises_from_its_result() -> None:
    with spawn_pool(1, 2) as pool:
        future = pool.submit(_fails, 7)
        with pytest.raises(ValueError, match="job 7 cannot be done"):
            future.result()
        with pytest.raises(ValueError, match="job 0 cannot be done"):
            list(pool.map(_fails, range(2)))
