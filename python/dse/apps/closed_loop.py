"""The closed-loop stage of the commands: ``dse evaluate --closed-loop`` (drive, score, draw,
write the summary) and the end of ``dse demo`` (drive the course with the exported encoder).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from dse.data.odometry import Odometry
from dse.data.scenario import read_scenario
from dse.data.trajectory import read_trajectory
from dse.eval.closed_loop import (
    CLOSED_LOOP_DIR,
    ClosedLoopConfig,
    evaluate_closed_loop,
    run_dse_plan,
)
from dse.irl.export import ExportConfig, export_run
from dse.sim.playback import PlaybackConfig
from dse.util.executables import dse_plan_executable
from dse.viz.closed_loop import XY, plot_closed_loop
from dse.viz.course import plot_course
from dse.viz.style import METHOD_COLORS

__all__ = [
    "demo_closed_loop",
    "main_closed_loop",
]


def main_closed_loop(roots: list[Path], config: ClosedLoopConfig) -> int:
    """``dse evaluate --closed-loop ROOT...``: one evaluation per root; prints the table."""
    for root in roots:
        summary = evaluate_closed_loop(root, config, pictures=plot_closed_loop)
        for name, entry in summary["methods"].items():
            a = entry["all"]
            print(
                f"{root}: {name}: completed {a['completed']}/{a['segments']}, curb contacts "
                f"{a['curb_contacts']}, red {a['red_violations']}, lateral deviation "
                f"{a['lat_dev_mean_m']:.2f} m (p95 {a['lat_dev_p95_m']:.2f}), speed RMSE "
                f"{a['speed_rmse_mps']:.2f} m/s",
                file=sys.stdout,
            )
        print(f"wrote {Path(root) / CLOSED_LOOP_DIR / 'summary.json'}")
    return 0


def demo_closed_loop(
    out: Path,
    runs: Path,
    scenario: Path,
    drive_csv: Path | None,
    policies: int,
    cycles: int,
    threads: int = 2,
    seed: int = 0,
) -> dict[str, Any]:
    """The end of ``dse demo``: export the trained PIDIRL encoder to ``out/encoder.pt``, drive
    the course closed loop with it (``dse-plan --reward``, ``out/plan_pidirl/``, picture
    ``out/course_pidirl.png`` beside the human's drive ``drive_csv``), then the closed-loop
    evaluation of every run in ``runs`` (``runs/closed_loop/``). Returns a summary."""

    encoder = Path(export_run(runs / "pidirl", out / "encoder.pt", ExportConfig())["path"])
    plan = out / "plan_pidirl"
    config = ClosedLoopConfig(policies=policies, threads=threads, seed=seed)
    print(f"dse demo: driving {scenario} closed loop with {encoder}", file=sys.stderr)
    # The demo's buffer samples the planner's default set at `policies`.
    playback = PlaybackConfig(policies=policies)
    run_dse_plan(dse_plan_executable(), scenario, plan, cycles, playback, config, encoder)
    traj = read_trajectory(plan / "trajectory.csv")
    human = None
    if drive_csv is not None and drive_csv.exists():
        human = Odometry.from_csv(drive_csv)
    plot_course(
        read_scenario(scenario),
        out / "course_pidirl.png",
        odometry=human,
        paths={"pidirl (dse-plan --reward)": (XY(traj["x"], traj["y"]), METHOD_COLORS["pidirl"])},
        title=f"the course driven closed loop with the PIDIRL encoder ({len(traj['t'])} cycles)",
    )
    print("dse demo: closed-loop evaluation of every method on the test segments", file=sys.stderr)
    evaluation = evaluate_closed_loop(runs, config, pictures=plot_closed_loop)
    return {
        "encoder": str(encoder),
        "plan": json.loads((plan / "summary.json").read_text()),
        "picture": str(out / "course_pidirl.png"),
        "closed_loop": str(runs / CLOSED_LOOP_DIR / "summary.json"),
        "table": {name: entry["all"] for name, entry in evaluation["methods"].items()},
    }
