"""``dse demo``: the main job on the built-in default scenario suite.

Now: generate the default course, drive it closed loop with the C++ executable ``dse-plan`` under
the hand-tuned baseline reward, and write its outputs (trajectory log, per-cycle timing, the
policy set over the feature map at a few cycles, the driven path over the course).
"""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from dse._core import Planner, PlannerParams, PolicyTreeParams, Scenario, VehicleState
from dse.config import load_config, write_config


@dataclass(frozen=True)
class DemoConfig:
    """What ``dse demo`` runs. Loadable from TOML (``--config``), overridable by flags."""

    out: Path = Path("runs/demo")
    seed: int = 0
    cycles: int = 400  # 10 Hz closed-loop cycles of the C++ drive
    policies: int = 16384
    threads: int = 2
    snapshots: int = 3  # policy-set pictures along the drive

    def __post_init__(self) -> None:
        if self.cycles < 1:
            raise ValueError(f"DemoConfig.cycles must be >= 1, got {self.cycles}")
        if self.policies < 16 or self.policies & (self.policies - 1):
            raise ValueError(
                f"DemoConfig.policies must be a power of two >= 16, got {self.policies}"
            )
        if not 1 <= self.threads <= 64:
            raise ValueError(f"DemoConfig.threads must be in [1, 64], got {self.threads}")
        if self.snapshots < 0:
            raise ValueError(f"DemoConfig.snapshots must be >= 0, got {self.snapshots}")

    @classmethod
    def from_args(cls, args: Any) -> DemoConfig:
        return load_config(
            cls,
            getattr(args, "config", None),
            out=getattr(args, "out", None),
            cycles=getattr(args, "cycles", None),
            policies=getattr(args, "policies", None),
        )


def dse_plan_executable() -> Path:
    """The dse-plan installed beside this interpreter (the package's scripts dir), else PATH."""
    local = Path(sys.executable).parent / "dse-plan"
    if local.exists():
        return local
    found = shutil.which("dse-plan")
    if found is None:
        raise FileNotFoundError("dse-plan executable not found: install the package (make install)")
    return Path(found)


def read_trajectory(path: Path) -> dict[str, np.ndarray]:
    """The trajectory.csv of dse-plan as columns (numeric where possible)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{path}: no cycles recorded")
    out: dict[str, np.ndarray] = {}
    for key in rows[0]:
        values = [r[key] for r in rows]
        try:
            out[key] = np.asarray(values, dtype=float)
        except ValueError:
            out[key] = np.asarray(values)
    return out


def run_demo(config: DemoConfig) -> dict[str, Any]:
    from dse.plotting import plot_policy_set, plot_timing
    from dse.scenarios import default_course, plot_course, write_scenario

    out = config.out
    out.mkdir(parents=True, exist_ok=True)
    write_config(config, out)
    print(f"dse demo: writing to {out}", file=sys.stderr)

    course = default_course()
    scenario_path = out / "scenario.json"
    write_scenario(course, scenario_path)

    plan_dir = out / "plan"
    cmd = [
        str(dse_plan_executable()),
        str(scenario_path),
        "--cycles",
        str(config.cycles),
        "--policies",
        str(config.policies),
        "--threads",
        str(config.threads),
        "--seed",
        str(config.seed),
        "--out",
        str(plan_dir),
    ]
    print("dse demo: " + " ".join(cmd), file=sys.stderr)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    summary = json.loads((plan_dir / "summary.json").read_text())
    traj = read_trajectory(plan_dir / "trajectory.csv")

    # The driven path over the course.
    odo = SimpleNamespace(t=traj["t"], x=traj["x"], y=traj["y"])
    plot_course(course, out / "course.png", odometry=odo)
    plot_timing(
        traj["total_ms"],
        out / "timing.png",
        title=f"dse-plan cycle time, P = {config.policies}, {config.threads} threads",
    )

    # Policy sets at a few cycles of the drive, re-planned from the logged states.
    scenario = Scenario.load(str(scenario_path))
    params = PlannerParams()
    params.tree.branching = PolicyTreeParams.branching_for(config.policies)
    params.tree.seed = config.seed
    params.num_threads = config.threads
    planner = Planner(scenario, params)
    theta = np.asarray(json.loads((plan_dir / "config.json").read_text())["theta"])
    n = len(traj["t"])
    pictures = []
    for i in np.linspace(0, n - 1, config.snapshots + 2)[1:-1].astype(int) if n > 2 else []:
        state = VehicleState(*(float(traj[k][i]) for k in ("x", "y", "yaw", "v", "a", "steer")))
        planner.reset()
        ps = planner.plan(state, theta, float(traj["t"][i]))
        pictures.append(
            plot_policy_set(planner, ps, out / f"policy_set_cycle{i:04d}.png", seed=config.seed)
        )
    result = {
        "scenario": str(scenario_path),
        "trajectory": str(plan_dir / "trajectory.csv"),
        "summary": summary,
        "pictures": [str(p) for p in [out / "course.png", out / "timing.png", *pictures]],
    }
    (out / "demo_summary.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    print(f"dse demo: done; pictures: {', '.join(result['pictures'])}", file=sys.stderr)
    return result
