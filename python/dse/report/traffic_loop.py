"""The report's "Closed loop among recorded traffic" section, from the ``summary.json`` that
:func:`dse.eval.traffic_loop.evaluate_traffic` wrote."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from dse.eval.traffic_metrics import STOPPED_SHORTFALL_S
from dse.util.fmt import cell

__all__ = [
    "traffic_section",
]

_COLUMNS = (
    ("drives", "drives", 0),
    ("completed_pct", "completed %", 0),
    ("at_fault_collision_drives_pct", "at-fault collision drives %", 1),
    ("collisions", "collisions (all)", 0),
    ("curb_contact_drives_pct", "curb-contact drives %", 0),
    ("red_violations", "red-light violations", 0),
    ("off_route_drives_pct", "off-route drives %", 0),
    ("ade_m", "ADE m", 2),
    ("ade_ratio_to_theta0", "ADE / θ0", 2),
    ("fde_m", "FDE m", 2),
    ("progress_ratio_median", "progress ratio (median)", 2),
    ("speed_rmse_mps", "speed RMSE m/s", 2),
    ("jerk_lon_rms", "RMS jerk m/s³", 2),
    ("comfort_exceedance_pct", "comfort exceedance %", 1),
    ("min_ttc_s_median", "min TTC s (median)", 2),
)


def _situation_lines(methods: dict[str, Any]) -> list[str]:
    keys = sorted({k for m in methods.values() for k in m["per_situation"]})
    L = [
        "Mean displacement from the human (m) per online situation of the human's cycle, moving "
        "(≥ 0.5 m/s) and standing apart, with the number of 0.1 s samples:\n",
        "| situation | samples | " + " | ".join(methods) + " |",
        "|" + "---|" * (2 + len(methods)),
    ]
    for key in keys:
        first = next(m["per_situation"][key] for m in methods.values() if key in m["per_situation"])
        cells = [
            cell(m["per_situation"].get(key, {}).get("displacement_m"), 2) for m in methods.values()
        ]
        label = f"{key.split('/')[0]} {first['situation']}, {key.split('/')[1]}"
        L.append(f"| {label} | {first['samples']} | " + " | ".join(cells) + " |")
    return L


def traffic_section(closed_dir: Path, md_dir: Path, level: int = 2) -> list[str]:
    """The section's Markdown lines (pictures linked relative to ``md_dir``); empty when
    ``closed_dir`` holds no summary."""
    path = Path(closed_dir) / "summary.json"
    if not path.exists():
        return []
    s = json.loads(path.read_text())
    methods: dict[str, Any] = s["methods"]
    h = "#" * level
    rel = os.path.relpath(closed_dir, md_dir)
    L = [f"\n{h} Closed loop among recorded traffic\n"]
    L.append(
        f"Every method drove {len(s['drives'])} held-out imported drives on its own from the "
        "human's state 1 s into the recording (position, heading, speed; acceleration and "
        "steering estimated from that past second only) for the rest of the human's drive, "
        "among the other vehicles replayed from the recording (non-reactive, "
        "predicted by the planner at constant velocity); the human row is the log replay scored "
        "by the same checks. Collisions: the ego's rectangle against every road user's box at "
        "each 0.1 s; at fault as nuPlan classifies them (front, the other standing, or a lateral "
        "one the ego moved into; being hit from behind by a replayed vehicle is not). "
        "Definitions: `dse.eval.traffic_metrics`.\n"
    )
    L.append("| | " + " | ".join(methods) + " |")
    L.append("|" + "---|" * (1 + len(methods)))
    for key, name, digits in _COLUMNS:
        L.append(
            f"| {name} | " + " | ".join(cell(m.get(key), digits) for m in methods.values()) + " |"
        )
    if all("not_completed" in m for m in methods.values()):
        reasons = next(iter(methods.values()))["not_completed"]
        L.append(
            f"| not completed: {' / '.join(reasons)} | "
            + " | ".join(
                " / ".join(str(m["not_completed"][k]) for k in reasons) for m in methods.values()
            )
            + " |"
        )
        L.append(
            "\nWhy a drive is not completed (the first that applies): the planner found no valid "
            f"policy in some cycle and braked; it stood ≥ {STOPPED_SHORTFALL_S:g} s while the "
            "human drove; or it drove and fell behind the human.\n"
        )
    t = s.get("targets") or {}
    if t:
        L.append(
            f"\nBest learned method by ADE: **{t['best_learned']}**, ADE "
            f"{t['ade_ratio_to_theta0']:.2f} × θ0's (target ≤ 0.8), at fault in "
            f"{t['at_fault_collision_drives_pct']:.1f} % of drives (θ0 "
            f"{t['theta0_at_fault_collision_drives_pct']:.1f} %; target ≤ 2 % and no more than "
            f"θ0), {t['red_violations']} red-light violations, {t['completed_pct']:.0f} % "
            f"completed (target ≥ 95 %): targets **{'met' if t['met'] else 'not met'}**.\n"
        )
    L += _situation_lines(methods)
    for name in s.get("plots", []):
        L.append(f"\n![{name}]({rel}/{name})")
    return L
