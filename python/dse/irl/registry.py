"""The methods and the runs: the one list of inverse-RL methods (in the order every table shows
them), the baselines every evaluation scores beside them, the names of the two references
closed-loop driving uses, and where trained runs are found."""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

__all__ = [
    "BASELINE",
    "BASELINES",
    "DIRECT_SEARCH",
    "HUMAN",
    "METHODS",
    "TRAINABLE",
    "find_runs",
    "method_order",
    "named_runs",
    "sort_methods",
]

#: Every inverse-RL method, in the order tables, reports and ``dse demo`` use.
METHODS = ("piirl", "piirl-situation", "pilirl", "pidirl", "pidirl-set")
#: The best single fixed theta found by a derivative-free search on the training split's mean
#: d(zeta, pi*) (:mod:`dse.irl.direct_search`): a baseline that is trained like a method (``dse
#: train --method direct-search``), so it is listed *after* the learned methods.
DIRECT_SEARCH = "direct-search"
#: What ``dse train --method`` accepts: the learned methods, then the direct-search baseline.
TRAINABLE = (*METHODS, DIRECT_SEARCH)
#: The hand-tuned planner weights theta0, driven or scored beside the learned methods.
BASELINE = "baseline"
#: The keys of an evaluation's ``baselines`` block (:mod:`dse.eval.baselines`), in the order the
#: report's tables show them, *before* the learned methods: the buffer's hand-tuned theta0, a
#: uniform choice (theta = 0), the demonstration floor (the closest valid policy) and the
#: direct-search theta.
BASELINES = ("theta0", "uniform", "floor", "direct_search")
#: The recorded human drive itself (the reference of closed-loop scores).
HUMAN = "human"


def method_order(name: str) -> tuple[int, str]:
    """Sort key: the known methods in :data:`TRAINABLE` order (the learned methods, then the
    direct-search baseline), then any other name alphabetically (e.g. ``"pidirl (run2)"`` for a
    second run of a method)."""
    return ((*TRAINABLE, name).index(name), name)


def named_runs(roots: Iterable[Path]) -> dict[str, Path]:
    """Every run below ``roots`` by its method's name (``method (run folder)`` for a second run
    of one method), sorted as the reports sort them."""
    found: dict[str, Path] = {}
    for root in roots:
        for run in find_runs(root):
            method = str(json.loads((run / "config.json").read_text())["config"]["method"])
            found[method if method not in found else f"{method} ({run.name})"] = run
    return {name: found[name] for name in sort_methods(found)}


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
