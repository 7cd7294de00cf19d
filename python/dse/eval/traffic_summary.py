"""The summary of a closed loop among recorded traffic (:mod:`dse.eval.traffic_loop`): per
method over its drives, per online situation x moving / standing with sample counts, the
ratios to theta0 and the issue's targets; and the per-drive table ``closed_loop.csv``."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from dse.data.buffer import SITUATIONS
from dse.eval.traffic_metrics import SHORTFALLS
from dse.irl.registry import BASELINE, DIRECT_SEARCH, HUMAN
from dse.util.config import to_jsonable

__all__ = [
    "TRAFFIC_COLUMNS",
    "summarise",
    "write_table",
]

#: Per-drive columns of closed_loop.csv (after method and drive).
TRAFFIC_COLUMNS = (
    "samples",
    "duration_s",
    "completed",
    "progress_ratio",
    "collisions",
    "at_fault_collisions",
    "initial_overlaps",
    "curb_contacts",
    "curb_contact_s",
    "object_contacts",
    "red_violations",
    "off_route_s",
    "ade_m",
    "fde_m",
    "speed_rmse_mps",
    "jerk_lon_rms",
    "comfort_exceedance",
    "min_ttc_s",
    "brake_fallbacks",
    "stopped_s",
    "shortfall",
)


def _mean(values: list[float]) -> float:
    arr = np.asarray(values, dtype=float)
    return float(np.nanmean(arr)) if np.isfinite(arr).any() else math.nan


def _median(values: list[float]) -> float:
    arr = np.asarray(values, dtype=float)
    return float(np.nanmedian(arr)) if np.isfinite(arr).any() else math.nan


def _method_summary(scores: list[dict[str, Any]]) -> dict[str, Any]:
    """One method's numbers over its drives, and per situation x moving / standing."""
    ms = [s["metrics"] for s in scores]

    def share(key: str) -> float:
        """Percent of drives where ``key`` is non-zero."""
        return 100.0 * float(np.mean([bool(m[key]) for m in ms]))

    kinds: dict[str, int] = {}
    for s in scores:
        for c in s["collisions"]:
            k = c["kind"] + (" (at fault)" if c["at_fault"] else "")
            kinds[k] = kinds.get(k, 0) + 1
    out: dict[str, Any] = {
        "drives": len(ms),
        "completed_pct": share("completed"),
        "at_fault_collision_drives_pct": share("at_fault_collisions"),
        "collision_drives_pct": share("collisions"),
        "at_fault_collisions": int(sum(m["at_fault_collisions"] for m in ms)),
        "collisions": int(sum(m["collisions"] for m in ms)),
        "collision_kinds": kinds,
        "curb_contact_drives_pct": share("curb_contacts"),
        "red_violations": int(sum(m["red_violations"] for m in ms)),
        "off_route_drives_pct": share("off_route_s"),
        "ade_m": _mean([m["ade_m"] for m in ms]),
        "fde_m": _mean([m["fde_m"] for m in ms]),
        "progress_ratio_median": _median([m["progress_ratio"] for m in ms]),
        "speed_rmse_mps": _mean([m["speed_rmse_mps"] for m in ms]),
        "jerk_lon_rms": _mean([m["jerk_lon_rms"] for m in ms]),
        "comfort_exceedance_pct": 100.0 * _mean([m["comfort_exceedance"] for m in ms]),
        "min_ttc_s_median": _median([m["min_ttc_s"] for m in ms]),
        "ttc_below_1s_drives_pct": 100.0
        * float(
            np.mean([m["min_ttc_s"] < 1.0 for m in ms if not math.isnan(m["min_ttc_s"])] or [0])
        ),
    }
    disp = np.concatenate([np.asarray(s["displacement_m"], float) for s in scores])
    err = np.concatenate([np.asarray(s["speed_error_mps"], float) for s in scores])
    sit = np.concatenate([np.asarray(s["situation"], int) for s in scores])
    moving = np.concatenate([np.asarray(s["moving"], bool) for s in scores])
    table: dict[str, Any] = {}
    for label in sorted(set(sit.tolist())):
        for motion, mask in (("moving", moving), ("standing", ~moving)):
            sel = (sit == label) & mask
            if sel.any():
                table[f"{label}/{motion}"] = {
                    "situation": SITUATIONS.get(label, str(label)),
                    "samples": int(sel.sum()),
                    "displacement_m": float(disp[sel].mean()),
                    "speed_rmse_mps": float(np.sqrt(np.mean(err[sel] ** 2))),
                }
    out["not_completed"] = {k: sum(m["shortfall"] == k for m in ms) for k in SHORTFALLS}
    out["per_situation"] = table
    return out


def summarise(results: list[dict[str, Any]], methods: list[str], config: Any) -> dict[str, Any]:
    """The summary of the drives' ``results`` for ``methods`` (the human first)."""
    per = {m: _method_summary([r["scores"][m] for r in results]) for m in [HUMAN, *methods]}
    base = per.get(BASELINE, {}).get("ade_m", math.nan)
    for entry in per.values():
        entry["ade_ratio_to_theta0"] = entry["ade_m"] / base if base and base > 0 else math.nan
    learned = [m for m in methods if m not in (BASELINE, DIRECT_SEARCH)]
    best = min(learned, key=lambda m: per[m]["ade_m"]) if learned else None
    targets: dict[str, Any] = {}
    if best is not None and BASELINE in per:
        b = per[best]
        targets = {
            "best_learned": best,
            "ade_ratio_to_theta0": b["ade_ratio_to_theta0"],
            "ade_ratio_target": 0.8,
            "at_fault_collision_drives_pct": b["at_fault_collision_drives_pct"],
            "theta0_at_fault_collision_drives_pct": per[BASELINE]["at_fault_collision_drives_pct"],
            "red_violations": b["red_violations"],
            "completed_pct": b["completed_pct"],
        }
        targets["met"] = bool(
            b["ade_ratio_to_theta0"] <= 0.8
            and b["at_fault_collision_drives_pct"] <= 2.0
            and b["at_fault_collision_drives_pct"] <= per[BASELINE]["at_fault_collision_drives_pct"]
            and b["red_violations"] == 0
            and b["completed_pct"] >= 95.0
        )
    return {
        "config": to_jsonable(config),
        "drives": [r["name"] for r in results],
        "situations": {str(k): v for k, v in SITUATIONS.items()},
        "methods": per,
        "targets": targets,
    }


def write_table(results: list[dict[str, Any]], methods: list[str], path: Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["method", "drive", *TRAFFIC_COLUMNS])
        for m in [HUMAN, *methods]:
            for r in results:
                metrics = r["scores"][m]["metrics"]
                w.writerow([m, r["name"], *(metrics[k] for k in TRAFFIC_COLUMNS)])
