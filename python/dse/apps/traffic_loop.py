"""``dse closed-loop``: the closed loop among recorded traffic (:mod:`dse.eval.traffic_loop`)
with its pictures (:mod:`dse.viz.traffic_loop`) and a printed table; also ``dse real``'s
closed-loop stage."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dse.data.scenario import ScenarioDoc
from dse.data.trajectory import Drive
from dse.eval.traffic_loop import TrafficLoopConfig, evaluate_traffic
from dse.util.fmt import fmt
from dse.viz.traffic_loop import animate_traffic_drive, plot_traffic_drive

__all__ = [
    "GIF_FRAMES",
    "format_table",
    "run_traffic",
    "traffic_pictures",
]

#: Frames of each closed-loop GIF at most.
GIF_FRAMES = 100


def traffic_pictures(
    scenario: ScenarioDoc,
    human: Drive,
    drives: dict[str, Drive],
    collisions: dict[str, list[float]],
    png: Path,
    gif: Path | None,
    title: str,
) -> list[str]:
    """The picture (and the animation) of one drive; returns the file names written."""
    files = [
        plot_traffic_drive(scenario, human, drives, png, title=title, collisions=collisions).name
    ]
    if gif is not None:
        # At most 100 frames (every 0.2 s of a 20 s drive) keep the four GIFs to ~20 s of the
        # stage; the frame rate follows so that the GIF plays in real time.
        frames = min(len(human.t), GIF_FRAMES)
        duration = max(float(human.t[-1] - human.t[0]), 0.1)
        fps = max(1, round(frames / duration))
        gif_path = animate_traffic_drive(
            scenario, human, drives, gif, title=title, max_frames=GIF_FRAMES, fps=fps
        )
        files.append(gif_path.name)
    return files


def format_table(summary: dict[str, Any]) -> list[str]:
    """The per-method table of a summary, as aligned text lines."""
    head = (
        f"{'method':<18}{'drives':>7}{'done %':>8}{'at-fault %':>11}{'coll.':>6}{'curb %':>7}"
        f"{'red':>5}{'ADE m':>7}{'/θ0':>6}{'FDE m':>7}{'prog.':>6}{'v RMSE':>7}{'jerk':>6}"
        f"{'TTC s':>7}"
    )
    lines = [head]
    for name, m in summary["methods"].items():
        lines.append(
            f"{name:<18}{m['drives']:>7}{fmt(m['completed_pct'], 0):>8}"
            f"{fmt(m['at_fault_collision_drives_pct'], 1):>11}{m['collisions']:>6}"
            f"{fmt(m['curb_contact_drives_pct'], 0):>7}{m['red_violations']:>5}"
            f"{fmt(m['ade_m'], 2):>7}{fmt(m['ade_ratio_to_theta0'], 2):>6}{fmt(m['fde_m'], 2):>7}"
            f"{fmt(m['progress_ratio_median'], 2):>6}{fmt(m['speed_rmse_mps'], 2):>7}"
            f"{fmt(m['jerk_lon_rms'], 2):>6}{fmt(m['min_ttc_s_median'], 2):>7}"
        )
    return lines


def run_traffic(
    imported: Sequence[Path], runs: Sequence[Path], out: Path, config: TrafficLoopConfig
) -> dict[str, Any]:
    """Runs the stage with pictures; prints the table to stderr; returns the summary."""
    summary = evaluate_traffic(imported, runs, out, config, pictures=traffic_pictures)
    for line in format_table(summary):
        print(line, file=sys.stderr)
    t = summary.get("targets") or {}
    if t:
        print(
            f"best learned: {t['best_learned']}: ADE {t['ade_ratio_to_theta0']:.2f} x theta0 "
            f"(target 0.8), at fault in {t['at_fault_collision_drives_pct']:.1f} % of drives "
            f"(theta0 {t['theta0_at_fault_collision_drives_pct']:.1f} %), red "
            f"{t['red_violations']}, completed {t['completed_pct']:.0f} %: "
            f"{'met' if t['met'] else 'not met'}",
            file=sys.stderr,
        )
    return summary
