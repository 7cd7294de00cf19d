"""Cells of the report's tables: distances, reductions and relative differences as text."""

from __future__ import annotations

import math
from typing import Any

from dse.util.fmt import fmt

__all__ = [
    "distance_cell",
    "reduction_cell",
    "relative_pct",
    "situation_mean",
]


def reduction_cell(curve: dict[str, float], split: str) -> str:
    """ "R % (R1 %)": the ED reduction from epoch 0 and from epoch 1."""
    r0 = fmt(curve.get(f"{split}_reduction_pct"), 0)
    r1 = fmt(curve.get(f"{split}_reduction_from_epoch1_pct"), 0)
    return f"{r0} % ({r1} %)"


def distance_cell(group: dict[str, Any] | None) -> str:
    """``mean ± std`` of a per-segment / per-situation group's optimal-policy distance (m)."""
    if group is None:
        return "n/a"
    d = group["optimal_distance"]
    return f"{d['mean']:.3f} ± {d['std']:.3f}"


def relative_pct(a: float | None, b: float | None) -> float | None:
    """Relative difference of a against b in % (a lower: negative)."""
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return None
    return 100.0 * (a - b) / b


def situation_mean(ev: dict[str, Any] | None, sit: int) -> float | None:
    if ev is None:
        return None
    s = ev["per_situation"].get(str(sit))
    return None if s is None else float(s["optimal_distance"]["mean"])
