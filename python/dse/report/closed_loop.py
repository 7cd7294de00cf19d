"""The report's "Closed loop" section, from the ``closed_loop/summary.json`` an evaluation wrote."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from dse.eval.closed_loop import CLOSED_LOOP_DIR, table_rows

__all__ = [
    "report_section",
]


def _cell(x: Any, digits: int = 2) -> str:
    if x is None or x == "" or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}f}" if isinstance(x, float) else str(x)


def report_section(root: Path, md_dir: Path) -> list[str]:
    """The report's "Closed loop" section (Markdown lines) from ``root/closed_loop/``; empty
    when there is no closed-loop evaluation there."""
    out = root / CLOSED_LOOP_DIR
    path = out / "summary.json"
    if not path.exists():
        return []
    summary = json.loads(path.read_text())
    rel = Path(os.path.relpath(out, md_dir))
    segs = summary["segments"]
    L = ["\n## Closed loop\n"]
    L.append(
        f"Every method's exported model drives the {len(segs)} {summary['split']} segments "
        f"in C++ (`dse-plan --reward`, {summary['policies']} policies, 10 Hz) from the human's "
        f"state at the segment start (drive {summary['reference_drive']}, lights in the same "
        "phase), never reset to the human; `baseline` is the hand-tuned θ, `human` the "
        "reference drive itself. Completed: reached the segment end within the time budget; "
        "curb contacts: the ego's rectangle starting to touch a road boundary; collisions: the "
        "rectangle against a road user's box (at fault as nuPlan classifies them); red: the "
        "front bumper crossing a stop line at red; lateral deviation "
        "from the human's path (mean / 95th percentile); speed RMSE against the human at equal "
        "route arc length; RMS longitudinal / lateral jerk. Table: "
        f"[closed_loop.csv]({rel}/closed_loop.csv).\n"
    )
    L.append(
        "| method | situation | segments | completed | curb contacts | collisions (at fault) | "
        "red | lat. dev. mean / p95 (m) | speed RMSE (m/s) | jerk lon / lat RMS (m/s³) | "
        "θ fallbacks |"
    )
    L.append("|---|---|---|---|---|---|---|---|---|---|---|")
    names = summary["situations"]
    for row in table_rows(summary):
        sit = row["situation"]
        label = "all" if sit == "all" else f"{sit} {names.get(str(sit), '')}"
        L.append(
            f"| {row['method']} | {label} | {row['segments']} | {row['completed']} | "
            f"{row['curb_contacts']} | {row['collisions']} ({row['at_fault_collisions']}) | "
            f"{row['red_violations']} | "
            f"{_cell(row['lat_dev_mean_m'])} / {_cell(row['lat_dev_p95_m'])} | "
            f"{_cell(row['speed_rmse_mps'])} | {_cell(row['jerk_lon_rms'])} / "
            f"{_cell(row['jerk_lat_rms'])} | {_cell(row['reward_fallbacks'])} |"
        )
    L.append("")
    for name in summary.get("plots", []):
        L.append(f"![{name}]({rel}/{name})\n")
    return L
