"""Closed-loop evaluation of trained reward models (``dse evaluate --closed-loop``): every
method's exported model drives the test segments of the course in C++ (``dse-plan --reward``)
without being reset to the human, beside the hand-tuned baseline theta and the human.

**How a segment is driven.** ``dse-plan`` starts a drive at the scenario's ``ego`` state at
scenario time 0. For every test segment the evaluation writes a copy of the scenario whose
``ego`` is the reference human's state at its first buffered cycle of the segment (time t0)
and whose traffic lights run t0 ahead (``offset_s += t0``; recorded road users are shifted by
-t0), so the planner meets the lights exactly as the human did. It drives for
``time_factor`` x the human's time in the segment + ``extra_s``; the evaluated part of a drive
ends where the vehicle centre passes the segment end (the drive then counts as *completed*) or
with the last cycle.

**Metrics** per drive and segment, computed from the trajectories and the scenario geometry
(vehicle centre = rear axle + wheelbase / 2, the ego as its length x width rectangle there,
front bumper = centre + length / 2 along the route):

* ``completed``: reached the segment end; ``time_s``: time to do so;
* ``curb_contacts``: times the ego's rectangle starts touching a road boundary
  (``curb_contact_s``: seconds in contact; ``_core.drive_contacts``);
* ``collisions`` / ``at_fault_collisions``: contacts of the rectangle with a road user's box
  (:mod:`dse.eval.collisions`: at fault as nuPlan classifies them);
* ``red_violations``: the front bumper crossing a route stop line while its light is red;
* ``lat_dev_mean_m`` / ``lat_dev_p95_m``: distance of the vehicle centre to the human's centre
  path (the reference drive, same segment);
* ``speed_rmse_mps``: speed against the human's at equal route arc length of the centre;
* ``jerk_lon_rms`` / ``jerk_lat_rms``: RMS of d a / dt and of d (v^2 tan(steer) / L) / dt;
* the weights theta of every cycle (trajectory.csv ``theta_*``; a fixed theta otherwise).

Per situation, the samples of all its test segments are pooled. Outputs in
``ROOT/closed_loop/``: ``summary.json``, ``closed_loop.csv`` (one row per method and situation,
plus ``all``), ``paths_segment_NN.png`` (driven paths over the map beside the human's),
``theta.png`` (theta over time per method, log scale), ``config.json``, and the per-segment
scenarios, exported models and ``dse-plan`` outputs.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import math
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from dse import _core
from dse.data.buffer import SITUATIONS, SPLITS, Buffer
from dse.data.scenario import ScenarioDoc, read_scenario, write_scenario
from dse.data.trajectory import Drive, planner_drive
from dse.eval.closed_loop_metrics import Course, aggregate, drive_samples
from dse.irl.export import MODEL_OF_METHOD, SUFFIX_OF_MODEL, ExportConfig, export_run
from dse.irl.registry import BASELINE, HUMAN, named_runs
from dse.irl.train import load_model
from dse.sim.playback import PlaybackConfig
from dse.util.config import write_config
from dse.util.executables import PlanServer, dse_plan_executable
from dse.util.fmt import slug
from dse.util.io import atomic_write_json

__all__ = [
    "CLOSED_LOOP_DIR",
    "METRICS",
    "TABLE_COLUMNS",
    "ClosedLoopConfig",
    "ClosedLoopError",
    "Pictures",
    "drive_playback",
    "evaluate_closed_loop",
    "human_drives",
    "run_dse_plan",
    "segment_scenario",
    "table_rows",
]

CLOSED_LOOP_DIR = "closed_loop"
METRICS = (
    "completed",
    "curb_contacts",
    "curb_contact_s",
    "red_violations",
    "collisions",
    "at_fault_collisions",
    "lat_dev_mean_m",
    "lat_dev_p95_m",
    "speed_rmse_mps",
    "jerk_lon_rms",
    "jerk_lat_rms",
)


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Options of ``dse evaluate --closed-loop``."""

    policies: int | None = None  # planner policies per cycle; None: the training buffer's
    split: str = "test"  # drive the course segments of this split
    drive: int = 0  # the human drive (buffer drive id): start states and reference path
    time_factor: float = 1.25  # cycle budget per segment: factor x the human's time + extra_s
    extra_s: float = 4.0
    threads: int = 2  # planner threads
    inference_threads: int = 1  # libtorch threads of the encoder
    seed: int = 0
    baseline: bool = True  # also drive the hand-tuned theta (dse-plan without --reward)
    segments: tuple[int, ...] | None = None  # only these segment ids (default: all of the split)
    scenario: Path | None = None  # default: the training buffer's scenario
    dse_plan: Path | None = None  # default: the dse-plan installed beside this interpreter
    plots: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise ValueError(
                f"ClosedLoopConfig.split must be one of {sorted(SPLITS)}, got {self.split!r}"
            )
        if self.policies is not None and (
            self.policies < 16 or self.policies & (self.policies - 1)
        ):
            raise ValueError(
                f"ClosedLoopConfig.policies must be a power of two >= 16, got {self.policies}"
            )
        for name in ("time_factor", "extra_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"ClosedLoopConfig.{name} must be positive, got {value}")
        for name in ("threads", "inference_threads"):
            if not 1 <= getattr(self, name) <= 64:
                raise ValueError(
                    f"ClosedLoopConfig.{name} must be in [1, 64], got {getattr(self, name)}"
                )
        if self.drive < 0:
            raise ValueError(f"ClosedLoopConfig.drive must be >= 0, got {self.drive}")
        # TOML gives lists and strings: normalise to the declared types.
        if self.segments is not None:
            object.__setattr__(self, "segments", tuple(int(x) for x in self.segments))
        for name in ("scenario", "dse_plan"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, Path):
                object.__setattr__(self, name, Path(value))


class ClosedLoopError(ValueError):
    """A closed-loop drive that could not be run (dse-plan refused the model or failed)."""


# ------------------------------------------------------------------------------------------
# Drives: the human's from the buffer, the planner's from dse-plan
# ------------------------------------------------------------------------------------------


def human_drives(
    buffer: Any, split: str, drive_id: int, segments: tuple[int, ...] | None = None
) -> dict[int, Drive]:
    """The reference human's cycles per segment of ``split`` (buffer ``ego_state`` and
    ``time_s``, filtered cycles included: the human drove them), keyed by segment id."""

    idx = buffer.index
    mask = (idx["split"] == SPLITS[split]) & (idx["drive_id"] == drive_id)
    if segments is not None:
        mask &= np.isin(idx["segment_id"], list(segments))
    out: dict[int, Drive] = {}
    for seg in np.unique(idx["segment_id"][mask]):
        pos = np.flatnonzero(mask & (idx["segment_id"] == seg))
        block = buffer.read(pos, ["ego_state", "time_s"])
        order = np.argsort(block["time_s"], kind="stable")
        if len(order) < 2:
            continue
        out[int(seg)] = Drive.from_states(block["time_s"][order], block["ego_state"][order])
    return out


def segment_scenario(scenario: ScenarioDoc, human: Drive) -> ScenarioDoc:
    """The scenario started at the human's first state of a segment, its time shifted so that
    scenario time 0 is the human's ``t0`` (light offsets + t0, road-user times - t0)."""
    t0 = float(human.t[0])
    out = copy.deepcopy(scenario)
    out["ego"] = {
        "x": float(human.x[0]),
        "y": float(human.y[0]),
        "yaw": float(human.yaw[0]),
        "v": max(0.0, float(human.v[0])),
    }
    for stop in out.get("stop_lines", []):
        light = stop.get("light")
        if light:
            light["offset_s"] = math.fmod(float(light.get("offset_s", 0.0)) + t0, light["cycle_s"])
    for user in out.get("road_users", []):
        user["trajectory"] = [[row[0] - t0, *row[1:]] for row in user["trajectory"]]
    return out


def run_dse_plan(
    exe: Path,
    scenario: Path,
    out: Path,
    cycles: int,
    playback: PlaybackConfig,
    config: ClosedLoopConfig,
    reward: Path | None = None,
    server: PlanServer | None = None,
) -> Path:
    """Runs ``dse-plan`` (``--reward`` when given) into ``out`` with the policy set of
    ``playback`` (a buffer's), in ``server`` when given (the same drive; one process for many
    drives); raises ClosedLoopError with its message on failure. Returns ``out``."""
    args = [str(scenario), "--out", str(out), "--cycles", str(cycles)]
    args += [*playback.dse_plan_flags(), "--threads", str(config.threads)]
    args += ["--seed", str(config.seed)]
    if reward is not None:
        args += ["--reward", str(reward), "--inference-threads", str(config.inference_threads)]
    if server is not None:
        try:
            server.drive(args)
        except RuntimeError as err:
            raise ClosedLoopError(str(err)) from None
        return out
    cmd = [str(exe), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise ClosedLoopError(
            f"{' '.join(cmd)} failed with status {proc.returncode}: {proc.stderr.strip()[-2000:]}"
        )
    return out


#: Draws the pictures of an evaluation: (scenario, drives, samples, humans, out folder) -> the
#: file names written (:func:`dse.viz.closed_loop.plot_closed_loop`).
Pictures = Callable[
    [
        ScenarioDoc,
        dict[str, dict[int, Drive]],
        dict[str, dict[int, dict[str, Any]]],
        dict[int, Drive],
        Path,
    ],
    list[str],
]


@dataclass
class _Setup:
    """What every drive of one evaluation shares."""

    buffer: Buffer
    scenario_path: Path
    scenario: ScenarioDoc
    playback: PlaybackConfig  #: the buffer's policy set (its policy count: config.policies)
    exe: Path
    out: Path
    humans: dict[int, Drive]
    course: Course


def drive_playback(playback: PlaybackConfig, policies: int) -> PlaybackConfig:
    """What the closed-loop drives of a buffer with ``playback`` plan with: its policy set at
    ``policies``, and its predictor, except that a planner driving on its own never reads the
    other road users' recorded future: an oracle buffer's drives predict at constant velocity
    (what dse-plan did for every buffer before it took ``--predictor``)."""
    predictor = "constant_velocity" if playback.predictor == "oracle" else playback.predictor
    return dataclasses.replace(playback, policies=policies, predictor=predictor)


def _setup(root: Path, config: ClosedLoopConfig, by_name: dict[str, Path]) -> _Setup:
    buffers = {str(load_model(r)[1]["buffer"]) for r in by_name.values()}
    if len(buffers) != 1:
        raise ValueError(
            f"evaluate --closed-loop: the runs were trained on different buffers {sorted(buffers)}"
        )
    buffer = Buffer(buffers.pop())
    if buffer.multi_scenario:
        raise ValueError(
            f"evaluate --closed-loop: buffer {buffer.root} spans many scenarios; closed-loop "
            "evaluation drives one course"
        )
    scenario_path = config.scenario or Path(buffer.manifest["scenario"])
    scenario = read_scenario(scenario_path)
    humans = human_drives(buffer, config.split, config.drive, config.segments)
    if not humans:
        raise ValueError(
            f"evaluate --closed-loop: buffer {buffer.root} holds no {config.split} cycles of "
            f"drive {config.drive}"
            + (f" in segments {list(config.segments)}" if config.segments else "")
        )
    out = root / CLOSED_LOOP_DIR
    out.mkdir(parents=True, exist_ok=True)
    return _Setup(
        buffer=buffer,
        scenario_path=Path(scenario_path),
        scenario=scenario,
        playback=drive_playback(
            PlaybackConfig.from_manifest(buffer.manifest), config.policies or buffer.policies
        ),
        exe=config.dse_plan or dse_plan_executable(),
        out=out,
        humans=humans,
        course=Course(scenario, _core.PlannerParams().vehicle),
    )


def _export_models(
    by_name: dict[str, Path], out: Path, config: ClosedLoopConfig
) -> dict[str, Path | None]:
    """Every run exported into ``out/models/`` (None: the baseline, dse-plan's own theta)."""
    models: dict[str, Path | None] = {}
    if config.baseline:
        models[BASELINE] = None
    for name, run in by_name.items():
        method = str(load_model(run)[1]["method"])
        target = out / "models" / (slug(name) + SUFFIX_OF_MODEL[MODEL_OF_METHOD[method]])
        export_run(run, target, ExportConfig())
        models[name] = target
    return models


def _drive_all(
    setup: _Setup, models: dict[str, Path | None], config: ClosedLoopConfig
) -> tuple[dict[str, dict[int, Drive]], dict[str, dict[int, dict[str, Any]]]]:
    """Every model through every segment (the human's own samples first)."""
    humans, course, out = setup.humans, setup.course, setup.out
    seg_scenarios: dict[int, Path] = {}
    for seg, human in humans.items():
        path = out / "scenarios" / f"segment_{seg:02d}.json"
        path.parent.mkdir(exist_ok=True)
        write_scenario(segment_scenario(setup.scenario, human), path)
        seg_scenarios[seg] = path
    samples: dict[str, dict[int, dict[str, Any]]] = {HUMAN: {}}
    drives: dict[str, dict[int, Drive]] = {HUMAN: humans}
    for seg, human in humans.items():
        samples[HUMAN][seg] = drive_samples(course, seg, human, human, is_human=True)
    jobs = [(name, seg) for name in models for seg in humans]
    bar = tqdm(jobs, desc="closed loop", unit="drive", disable=not config.progress)
    server = PlanServer(setup.exe)  # one dse-plan for every drive: libtorch loads once
    try:
        for name, seg in bar:
            bar.set_postfix_str(f"{name} segment {seg}", refresh=False)
            human = humans[seg]
            duration = float(human.t[-1] - human.t[0])
            cycles = math.ceil((config.time_factor * duration + config.extra_s) * 10)
            run_out = out / "drives" / slug(name) / f"segment_{seg:02d}"
            run_dse_plan(
                setup.exe,
                seg_scenarios[seg],
                run_out,
                cycles,
                setup.playback,
                config,
                models[name],
                server,
            )
            d = planner_drive(run_out, float(human.t[0]))
            drives.setdefault(name, {})[seg] = d
            samples.setdefault(name, {})[seg] = drive_samples(course, seg, d, human)
    finally:
        server.close()
        bar.close()
    return drives, samples


def evaluate_closed_loop(
    root: str | Path,
    config: ClosedLoopConfig | None = None,
    runs: list[Path] | None = None,
    pictures: Pictures | None = None,
) -> dict[str, Any]:
    """Drives the ``config.split`` segments with every run in ``root`` (a run folder or a
    folder of runs; or the explicit ``runs``), the baseline and the human; writes
    ``root/closed_loop/`` (with ``pictures``' files when ``config.plots``) and returns the
    summary."""
    config = config or ClosedLoopConfig()
    root = Path(root)
    by_name = named_runs(runs if runs is not None else [root])
    setup = _setup(root, config, by_name)
    models = _export_models(by_name, setup.out, config)
    write_config(
        config,
        setup.out,
        command="evaluate --closed-loop",
        runs={k: str(v) for k, v in by_name.items()},
        buffer=str(setup.buffer.root),
        scenario=str(setup.scenario_path.resolve()),
        policies=setup.playback.policies,
        models={k: (str(v) if v else None) for k, v in models.items()},
    )
    drives, samples = _drive_all(setup, models, config)
    summary = _summary(
        setup.course,
        samples,
        setup.humans,
        config,
        setup.playback.policies,
        setup.buffer,
        setup.scenario_path,
        models,
    )
    _write_table(summary, setup.out / "closed_loop.csv")
    if config.plots and pictures is not None:
        summary["plots"] = pictures(setup.scenario, drives, samples, setup.humans, setup.out)
    atomic_write_json(setup.out / "summary.json", summary)
    return summary


def _summary(
    course: Course,
    samples: dict[str, dict[int, dict[str, Any]]],
    humans: dict[int, Drive],
    config: ClosedLoopConfig,
    policies: int,
    buffer: Any,
    scenario_path: Path,
    models: dict[str, Path | None],
) -> dict[str, Any]:
    situation = {seg: int(course.segments[seg]["situation"]) for seg in humans}
    methods: dict[str, Any] = {}
    for name, per_seg in samples.items():
        entry: dict[str, Any] = {"per_segment": {}, "per_situation": {}}
        for seg, smp in per_seg.items():
            entry["per_segment"][str(seg)] = {
                "situation": situation[seg],
                "time_s": smp["time_s"],
                "progress_m": smp["progress_m"],
                **{k: v for k, v in aggregate([smp]).items() if k != "segments"},
            }
        for sit in sorted(set(situation.values())):
            entry["per_situation"][str(sit)] = aggregate(
                [smp for seg, smp in per_seg.items() if situation[seg] == sit]
            )
        entry["all"] = aggregate(list(per_seg.values()))
        if name in models:
            entry["model"] = str(models[name]) if models[name] else None
        methods[name] = entry
    return {
        "buffer": str(buffer.root),
        "scenario": str(Path(scenario_path).resolve()),
        "split": config.split,
        "policies": policies,
        "reference_drive": config.drive,
        "feature_names": list(_core.FEATURE_NAMES),
        "situations": {str(k): v for k, v in SITUATIONS.items()},
        "segments": {
            str(seg): {
                "situation": situation[seg],
                "s_start_m": float(course.segments[seg]["s_start_m"]),
                "s_end_m": float(course.segments[seg]["s_end_m"]),
                "human_time_s": float(h.t[-1] - h.t[0]),
                "start_time_s": float(h.t[0]),
            }
            for seg, h in humans.items()
        },
        "methods": methods,
    }


TABLE_COLUMNS = (
    "method",
    "situation",
    "segments",
    *METRICS,
    "reward_fallbacks",
    "inference_ms_median",
)


def table_rows(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per method and situation, then per method ``all``."""
    rows = []
    for name, entry in summary["methods"].items():
        groups = [*entry["per_situation"].items(), ("all", entry["all"])]
        for sit, agg in groups:
            rows.append(
                {"method": name, "situation": sit, **{k: agg.get(k, "") for k in TABLE_COLUMNS[2:]}}
            )
    return rows


def _write_table(summary: dict[str, Any], path: Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(TABLE_COLUMNS))
        w.writeheader()
        w.writerows(table_rows(summary))
