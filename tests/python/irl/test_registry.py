"""The method registry: one method list, its order in every table, the run folders."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

from dse.irl.registry import METHODS, find_runs, sort_methods


def test_the_trainer_and_the_tables_use_one_method_list() -> None:
    # TrainConfig (dse.irl.train_config) validates the method against the registry.
    assert importlib.import_module("dse.irl.train_config").METHODS is METHODS
    assert METHODS == ("piirl", "piirl-situation", "pilirl", "pidirl", "pidirl-set")


def test_sort_methods_known_first_in_order_then_others_by_name() -> None:
    names = ["zeta", "pidirl", "pidirl (run2)", "piirl", "pidirl-set", "alpha", "pilirl"]
    assert sort_methods(names) == [
        "piirl",
        "pilirl",
        "pidirl",
        "pidirl-set",
        "alpha",
        "pidirl (run2)",
        "zeta",
    ]


def test_find_runs(tmp_path: Path) -> None:
    for name in ("b", "a"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "model.pt").write_bytes(b"")
    (tmp_path / "not_a_run").mkdir()
    assert find_runs(tmp_path) == [tmp_path / "a", tmp_path / "b"]
    assert find_runs(tmp_path / "a") == [tmp_path / "a"]
    with pytest.raises(ValueError, match="neither a run folder nor a folder of runs"):
        find_runs(tmp_path / "not_a_run")
