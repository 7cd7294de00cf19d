"""``dse demo``: the main job on the built-in default scenario suite.

1. generate the default course and drive it closed loop with the C++ executable ``dse-plan``
   under the hand-tuned baseline reward (trajectory log, per-cycle timing, the policy set over
   the feature map at a few cycles, the driven path over the course);
2. drive it three times with the human driver model (different noise seeds), play the drives
   back into the planning-cycle buffer and print ``dse buffer info``, with a picture of a
   buffered cycle (policy set, human demonstration and its projection);
3. train every inverse-RL method and the direct-search baseline (the best fixed theta on the
   training split), evaluate each beside theta0, uniform, floor and direct search, export the
   PIDIRL encoder (``encoder.pt``), drive the course closed loop with it in C++ (``dse-plan
   --reward``, ``plan_pidirl/``), run the closed-loop evaluation of every method on the test
   segments (``runs/closed_loop/``) and write the report.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from dse._core import Planner, PlannerParams, PolicyTreeParams, Scenario, VehicleState
from dse.apps.closed_loop import demo_closed_loop
from dse.data.buffer import Buffer
from dse.data.scenario import ScenarioDoc, write_scenario
from dse.data.trajectory import read_trajectory
from dse.eval.baselines import DirectSearchCache
from dse.eval.open_loop import EvaluateConfig, evaluate_run
from dse.irl.direct_search import DirectSearchConfig, train_direct_search
from dse.irl.registry import DIRECT_SEARCH, METHODS
from dse.irl.train import TrainConfig, train
from dse.report.synthetic import write_report
from dse.sim.course import default_course
from dse.sim.driver import DriverStyle, drive
from dse.sim.playback import PlaybackConfig, build_buffer
from dse.util.config import load_config, write_config
from dse.util.executables import dse_plan_executable
from dse.viz.buffer_cycle import plot_buffer_cycle
from dse.viz.course import plot_course
from dse.viz.policy_set import plot_policy_set, plot_timing

__all__ = [
    "DemoConfig",
    "run_demo",
]


@dataclass(frozen=True)
class DemoConfig:
    """What ``dse demo`` runs. Loadable from TOML (``--config``), overridable by flags."""

    out: Path = Path("runs/demo")
    seed: int = 0
    cycles: int = 400  # 10 Hz closed-loop cycles of the C++ drive
    policies: int = 16384
    threads: int = 2
    snapshots: int = 3  # policy-set pictures along the drive
    drives: int = 3  # human drives over the course (noise seeds 0, 1, 2, ...)
    style: str = "calm"
    buffer_policies: int = 1024  # policies per buffered cycle
    workers: int = 0  # buffer build processes; 0 = all cores
    train_epochs: int = 5  # per method; 0 skips training, evaluation and the report
    # Share of the train segments held out to select each method's kept epoch (TrainConfig);
    # 0: fit all train segments and keep the last epoch.
    validation: float = 0.2
    # Then retrain each method on every train segment for the selected number of epochs (the
    # held-out segments are 40 % of the demo's train cycles: without the refit PIDIRL's test
    # d(zeta, pi*) was 0.98 m instead of 0.79 m).
    refit: bool = True
    closed_loop: bool = True  # export PIDIRL, drive with it in C++, closed-loop evaluation
    reward_cycles: int = 4000  # cycles of the encoder's drive of the course (stops at its end)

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
        if self.drives < 1:
            raise ValueError(f"DemoConfig.drives must be >= 1, got {self.drives}")
        if self.style not in ("calm", "sporty"):
            raise ValueError(f"DemoConfig.style must be 'calm' or 'sporty', got {self.style!r}")
        if self.buffer_policies < 16 or self.buffer_policies & (self.buffer_policies - 1):
            raise ValueError(
                "DemoConfig.buffer_policies must be a power of two >= 16, "
                f"got {self.buffer_policies}"
            )
        if self.workers < 0:
            raise ValueError(f"DemoConfig.workers must be >= 0, got {self.workers}")
        if self.train_epochs < 0:
            raise ValueError(f"DemoConfig.train_epochs must be >= 0, got {self.train_epochs}")
        if self.reward_cycles < 1:
            raise ValueError(f"DemoConfig.reward_cycles must be >= 1, got {self.reward_cycles}")

    @classmethod
    def from_args(cls, args: Any) -> DemoConfig:
        return load_config(
            cls,
            getattr(args, "config", None),
            out=getattr(args, "out", None),
            cycles=getattr(args, "cycles", None),
            policies=getattr(args, "policies", None),
        )


def run_demo(config: DemoConfig) -> dict[str, Any]:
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
    buffer_info, buffer_pictures = _drives_and_buffer(config, course, scenario_path)
    report = _train_and_report(config) if config.train_epochs else None
    result = {
        "report": str(report) if report else None,
        "scenario": str(scenario_path),
        "trajectory": str(plan_dir / "trajectory.csv"),
        "summary": summary,
        "buffer": buffer_info,
        "pictures": [
            str(p) for p in [out / "course.png", out / "timing.png", *pictures, *buffer_pictures]
        ],
    }
    (out / "demo_summary.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    print(f"dse demo: done; pictures: {', '.join(result['pictures'])}", file=sys.stderr)
    return result


def _drives_and_buffer(
    config: DemoConfig, course: ScenarioDoc, scenario_path: Path
) -> tuple[dict[str, Any], list[Path]]:
    """Human drives, their playback into the buffer, ``dse buffer info``, one cycle's picture."""

    out = config.out
    style = DriverStyle.calm() if config.style == "calm" else DriverStyle.sporty()
    drives = []
    for seed in range(config.drives):
        odo = drive(course, style, seed=seed)
        odo.to_csv(out / f"drive{seed}.csv")
        drives.append(odo)
    plot_course(course, out / "drive0.png", odometry=drives[0])
    playback = PlaybackConfig(policies=config.buffer_policies, seed=config.seed)
    print(f"dse demo: playback of {len(drives)} drives into {out / 'buffer'}", file=sys.stderr)
    build = build_buffer(
        scenario_path, course, drives, out / "buffer", playback, workers=config.workers or None
    )
    buf = Buffer(out / "buffer")
    info = buf.info()
    info["build"] = build
    (out / "buffer_info.json").write_text(json.dumps(info, indent=2) + "\n")
    print("dse buffer info " + str(out / "buffer") + ":\n" + json.dumps(info, indent=2))
    pictures = [out / "drive0.png"]
    test = buf.select("test")
    if len(test):
        pictures.append(plot_buffer_cycle(buf, int(test[len(test) // 2]), out / "buffer_cycle.png"))
    return info, pictures


def _train_and_report(config: DemoConfig) -> Path:
    """Every method, ``train_epochs`` epochs on the demo buffer, and the direct-search
    baseline; evaluation (one direct search for all: its run's); the report."""

    runs = config.out / "runs"
    buffer = config.out / "buffer"
    for method in METHODS:
        print(f"dse demo: training {method}", file=sys.stderr)
        run = runs / method
        train_config = TrainConfig(
            method=method,
            epochs=config.train_epochs,
            seed=config.seed,
            threads=config.threads,
            validation=config.validation,
            refit=config.refit and config.validation > 0,
        )
        train(buffer, train_config, run, resume=(run / "model.pt").exists())
    print(f"dse demo: training {DIRECT_SEARCH}", file=sys.stderr)
    ds_config = DirectSearchConfig(seed=config.seed, threads=config.threads)
    ds_run = runs / DIRECT_SEARCH
    train_direct_search(buffer, ds_config, ds_run, resume=(ds_run / "model.pt").exists())
    eval_config = EvaluateConfig(threads=config.threads)
    cache = DirectSearchCache(eval_config.direct_search_config())
    cache.add_run(ds_run)
    for method in (*METHODS, DIRECT_SEARCH):
        evaluate_run(runs / method, eval_config, cache)
    if config.closed_loop:
        demo_closed_loop(
            config.out,
            runs,
            scenario=config.out / "scenario.json",
            drive_csv=config.out / "drive0.csv",
            policies=config.buffer_policies,
            cycles=config.reward_cycles,
            threads=config.threads,
            seed=config.seed,
        )
    report = write_report(runs)
    print(f"dse demo: report {report}", file=sys.stderr)
    return report
