"""The methods and the runs: the one list of inverse-RL methods (in the order every table shows
them), the names of the two references every evaluation drives beside them, and where trained
runs are found."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

__all__ = ["BASELINE", "HUMAN", "METHODS", "find_runs", "method_order", "sort_methods"]

#: Every inverse-RL method, in the order tables, reports and ``dse demo`` use.
METHODS = ("piirl", "piirl-situation", "pilirl", "pidirl", "pidirl-set")
#: The hand-tuned planner weights theta0, driven or scored beside the learned methods.
BASELINE = "baseline"
#: The recorded human drive itself (the reference of closed-loop scores).
HUMAN = "human"


def method_order(name: str) -> tuple[int, str]:
    """Sort key: the known methods in :data:`METHODS` order, then any other name alphabetically
    (e.g. ``"pidirl (run2)"`` for a second run of a method)."""
    return ((*METHODS, name).index(name), name)


def sort_methods(names: Iterable[str]) -> list[str]:
    """``names`` in :func:`method_order`."""
    return sorted(names, key=method_order)


def find_runs(root: Path) -> list[Path]:
    """``root`` itself when it is a run folder (holds model.pt), else its sub-folders that are."""
    if (root / "model.pt").exists():
        return [root]
    runs = sorted(p for p in root.iterdir() if (p / "model.pt").exists()) if root.is_dir() else []
    if not runs:
        raise ValueError(
            f"report: {root} is neither a run folder nor a folder of runs (no model.pt found); "
            "train with `dse train BUFFER --method M --out DIR/M` first"
        )
    return runs
