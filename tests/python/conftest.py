"""Shared fixtures. The tests import the installed package `dse` (never python/ on sys.path)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import dse

DATA = Path(__file__).resolve().parents[1] / "data"

# The longest files first (the real pipeline imports, trains, evaluates and drives twice; the
# buffer's resume tests kill builds; the Ray tests start a cluster): `make pytest` runs whole
# files on one pytest-xdist worker per core (--dist loadfile), and these then start at once
# instead of ending the run alone. The wheel round trip is not among them: `make test` builds
# its wheel in the background, and the test waits for that build.
FIRST = (
    "apps/test_real.py",
    "irl/test_export.py",
    "data/test_buffer.py",
    "irl/test_irl_pipeline.py",
    "sim/test_executor.py",
    "sim/test_expert.py",
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    def rank(item: pytest.Item) -> int:
        path = item.path.as_posix()
        return next((i for i, name in enumerate(FIRST) if path.endswith(name)), len(FIRST))

    items.sort(key=rank)  # stable: the order within a file and among the rest is kept


@pytest.fixture
def data_dir() -> Path:
    return DATA


@pytest.fixture
def straight() -> dse.Scenario:
    return dse.Scenario.load(str(DATA / "straight.json"))


@pytest.fixture
def curve() -> dse.Scenario:
    return dse.Scenario.load(str(DATA / "curve.json"))


@pytest.fixture
def small_params() -> dse.PlannerParams:
    params = dse.PlannerParams()
    params.tree.branching = dse.PolicyTreeParams.branching_for(1024)
    return params


@pytest.fixture
def theta() -> np.ndarray:
    return np.asarray(dse.default_theta())


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


@pytest.fixture
def one_torch_thread():
    """torch on one thread for the test (deterministic timings and reductions), restored after;
    modules use it with ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
