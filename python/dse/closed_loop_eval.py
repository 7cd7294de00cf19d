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
(vehicle centre = rear axle + wheelbase / 2, ego circle of radius width / 2, front bumper =
centre + length / 2 along the route):

* ``completed``: reached the segment end; ``time_s``: time to do so;
* ``curb_contacts``: times the ego circle starts touching a road boundary (``curb_contact_s``:
  seconds in contact);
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
import json
import math
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dse import _polyline as pl

CLOSED_LOOP_DIR = "closed_loop"
BASELINE = "baseline"
HUMAN = "human"
METRICS = (
    "completed",
    "curb_contacts",
    "curb_contact_s",
    "red_violations",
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
        from dse.buffer import SPLITS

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


@dataclass
class Drive:
    """One drive through a segment, per cycle (n,): time ``t`` (scenario time), rear-axle
    ``x``, ``y``, ``yaw``, speed ``v``, acceleration ``a``, steering ``steer``; ``theta``
    (n, 15) or None; ``reward_status`` (n,) str or None; ``inference_ms`` (n,) or None."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    a: np.ndarray
    steer: np.ndarray
    theta: np.ndarray | None = None
    reward_status: np.ndarray | None = None
    inference_ms: np.ndarray | None = None
    total_ms: np.ndarray | None = None


def human_drives(
    buffer: Any, split: str, drive_id: int, segments: tuple[int, ...] | None = None
) -> dict[int, Drive]:
    """The reference human's cycles per segment of ``split`` (buffer ``ego_state`` and
    ``time_s``, filtered cycles included: the human drove them), keyed by segment id."""
    from dse.buffer import SPLITS

    idx = buffer.index
    mask = (idx["split"] == SPLITS[split]) & (idx["drive_id"] == drive_id)
    if segments is not None:
        mask &= np.isin(idx["segment_id"], list(segments))
    out: dict[int, Drive] = {}
    for seg in np.unique(idx["segment_id"][mask]):
        pos = np.flatnonzero(mask & (idx["segment_id"] == seg))
        block = buffer.read(pos, ["ego_state", "time_s"])
        order = np.argsort(block["time_s"], kind="stable")
        st = block["ego_state"][order].astype(np.float64)
        if len(order) < 2:
            continue
        out[int(seg)] = Drive(
            t=block["time_s"][order].astype(np.float64),
            x=st[:, 0],
            y=st[:, 1],
            yaw=st[:, 2],
            v=st[:, 3],
            a=st[:, 4],
            steer=st[:, 5],
        )
    return out


def segment_scenario(scenario: dict[str, Any], human: Drive) -> dict[str, Any]:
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
    policies: int,
    config: ClosedLoopConfig,
    reward: Path | None = None,
) -> Path:
    """Runs ``dse-plan`` (``--reward`` when given) into ``out``; raises ClosedLoopError with
    its message on failure. Returns ``out``."""
    cmd = [str(exe), str(scenario), "--out", str(out), "--cycles", str(cycles)]
    cmd += ["--policies", str(policies), "--threads", str(config.threads)]
    cmd += ["--seed", str(config.seed)]
    if reward is not None:
        cmd += ["--reward", str(reward), "--inference-threads", str(config.inference_threads)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise ClosedLoopError(
            f"{' '.join(cmd)} failed with status {proc.returncode}: {proc.stderr.strip()[-2000:]}"
        )
    return out


def planner_drive(out: Path, t0: float) -> Drive:
    """A ``dse-plan`` output folder as a :class:`Drive` (times shifted to scenario time). The
    weights come from the trajectory's ``theta_*`` columns, or config.json's fixed theta."""
    from dse import _core
    from dse.demo import read_trajectory

    traj = read_trajectory(out / "trajectory.csv")
    names = [f"theta_{n}" for n in _core.FEATURE_NAMES]
    if all(n in traj for n in names):
        theta = np.column_stack([traj[n] for n in names])
    else:
        fixed = np.asarray(json.loads((out / "config.json").read_text())["theta"], dtype=float)
        theta = np.tile(fixed, (len(traj["t"]), 1))
    return Drive(
        t=traj["t"] + t0,
        x=traj["x"],
        y=traj["y"],
        yaw=traj["yaw"],
        v=traj["v"],
        a=traj["a"],
        steer=traj["steer"],
        theta=theta,
        reward_status=traj.get("reward_status"),
        inference_ms=traj.get("inference_ms"),
        total_ms=traj.get("total_ms"),
    )


# ------------------------------------------------------------------------------------------
# Geometry and metrics
# ------------------------------------------------------------------------------------------


class Course:
    """The scenario geometry the metrics need: the route centreline, road boundary segments,
    the route's stop lines, the vehicle's dimensions."""

    def __init__(self, scenario: dict[str, Any], vehicle: Any):
        from dse.scenarios import route_centerline, route_stop_lines

        self.scenario = scenario
        self.route = route_centerline(scenario)
        self.route_s = pl.arc_length(self.route)
        a: list[np.ndarray] = []
        b: list[np.ndarray] = []
        for bound in scenario.get("boundaries", []):
            p = np.asarray(bound["points"], dtype=np.float64)
            a.append(p[:-1])
            b.append(p[1:])
        self.seg_a = np.concatenate(a) if a else np.zeros((0, 2))
        self.seg_b = np.concatenate(b) if b else np.zeros((0, 2))
        self.stops = route_stop_lines(scenario)
        self.wheelbase = float(vehicle.wheelbase_m)
        self.radius = 0.5 * float(vehicle.width_m)
        self.half_length = 0.5 * float(vehicle.length_m)
        self.segments = {int(s["id"]): s for s in scenario.get("segments", [])}

    def centre(self, d: Drive) -> np.ndarray:
        c = 0.5 * self.wheelbase
        return np.column_stack([d.x + c * np.cos(d.yaw), d.y + c * np.sin(d.yaw)])

    def route_position(self, pts: np.ndarray, s_lo: float, s_hi: float) -> np.ndarray:
        """Route arc length of each point (M, 2), projected onto the route between s_lo and
        s_hi only (the course may pass near itself elsewhere)."""
        lo = max(0, int(np.searchsorted(self.route_s, s_lo)) - 1)
        hi = min(len(self.route), int(np.searchsorted(self.route_s, s_hi)) + 1)
        window = self.route[lo:hi]
        s, _ = pl.project_many(window, pts)
        return s + self.route_s[lo]

    def curb_distance(self, pts: np.ndarray) -> np.ndarray:
        """Distance of each point to the nearest road boundary (M,); inf without boundaries."""
        if len(self.seg_a) == 0 or len(pts) == 0:
            return np.full(len(pts), np.inf)
        lo, hi = pts.min(0) - 20.0, pts.max(0) + 20.0
        near = (np.minimum(self.seg_a, self.seg_b) <= hi).all(1) & (
            np.maximum(self.seg_a, self.seg_b) >= lo
        ).all(1)
        if not near.any():
            return np.full(len(pts), np.inf)
        a, ab = self.seg_a[near], self.seg_b[near] - self.seg_a[near]
        len2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        out = np.empty(len(pts))
        for lo_i in range(0, len(pts), 256):
            q = pts[lo_i : lo_i + 256]
            ap = q[:, None, :] - a[None]
            u = np.clip(np.einsum("mij,ij->mi", ap, ab) / len2, 0.0, 1.0)
            diff = ap - u[..., None] * ab[None]
            out[lo_i : lo_i + 256] = np.sqrt(np.einsum("mij,mij->mi", diff, diff).min(1))
        return out

    def red_violations(self, front_s: np.ndarray, t: np.ndarray) -> int:
        """Crossings of a route stop line by the front bumper (route arc length ``front_s``,
        consecutive samples) while the light is red at scenario time ``t``."""
        from dse.scenarios import light_state

        count = 0
        for s_stop, stop in self.stops:
            crossed = np.flatnonzero((front_s[:-1] < s_stop) & (front_s[1:] >= s_stop)) + 1
            if len(crossed):
                count += int((light_state(stop, t[crossed]) == 2).sum())
        return count


def _dedup(pts: np.ndarray, tol: float = 0.01) -> np.ndarray:
    """Drops points within ``tol`` of the previous kept one (a standing vehicle)."""
    keep = [0]
    for i in range(1, len(pts)):
        if np.hypot(*(pts[i] - pts[keep[-1]])) > tol:
            keep.append(i)
    return pts[keep]


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if len(x) else math.nan


def _derivative(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    dt = np.diff(t)
    ok = dt > 1e-9
    return np.diff(x)[ok] / dt[ok]


def drive_samples(
    course: Course, seg_id: int, d: Drive, human: Drive, is_human: bool = False
) -> dict[str, Any]:
    """Per-sample arrays and per-drive counts of one drive through segment ``seg_id`` (see the
    module docstring); the drive is cut where the vehicle centre passes the segment end."""
    seg = course.segments[seg_id]
    s_start, s_end = float(seg["s_start_m"]), float(seg["s_end_m"])
    centre = course.centre(d)
    s = course.route_position(centre, s_start - 30.0, s_end + 80.0)
    past = np.flatnonzero(s >= s_end)
    completed = bool(is_human or len(past) > 0)
    n_in = len(s) if is_human or not len(past) else max(int(past[0]), 1)
    stop = min(len(s), n_in + 1)  # the first sample past the end only closes crossings
    sl = slice(0, stop)
    t, pts, ss = d.t[sl], centre[sl], s[sl]
    inside = np.arange(stop) < n_in  # the evaluated samples
    contact = course.curb_distance(pts[inside]) < course.radius
    human_c = course.centre(human)
    human_pts = _dedup(human_c)
    if len(human_pts) >= 2:
        _, lat = pl.project_many(human_pts, pts[inside])
        lat_dev = np.abs(lat)
    else:
        lat_dev = np.hypot(*(pts[inside] - human_pts[0]).T)
    hs = course.route_position(human_c, s_start - 30.0, s_end + 80.0)
    hs = np.maximum.accumulate(hs)
    uniq, first = np.unique(hs, return_index=True)
    human_v = human.v[first]
    s_in = ss[inside]
    cover = (s_in >= uniq[0]) & (s_in <= uniq[-1])
    speed_err = d.v[sl][inside][cover] - np.interp(s_in[cover], uniq, human_v)
    v, a, steer = d.v[sl][inside], d.a[sl][inside], d.steer[sl][inside]
    a_lat = v**2 * np.tan(steer) / course.wheelbase
    ti = t[inside]
    out: dict[str, Any] = {
        "completed": completed,
        "time_s": float(t[stop - 1] - t[0]) if completed and len(t) else math.nan,
        "cycles": int(inside.sum()),
        "curb_contacts": int(np.sum(contact[1:] & ~contact[:-1]) + (contact[:1].sum())),
        "curb_contact_s": float(contact.sum() * 0.1),
        "red_violations": course.red_violations(ss + course.half_length, t),
        "progress_m": float(min(ss.max(), s_end) - s_start),
        "lat_dev": lat_dev,
        "speed_err": speed_err,
        "jerk_lon": _derivative(a, ti),
        "jerk_lat": _derivative(a_lat, ti),
        "t": ti,
    }
    if d.theta is not None:
        out["theta"] = d.theta[sl][inside]
    if d.reward_status is not None:
        out["reward_fallbacks"] = int(np.sum(d.reward_status[sl][inside] != "ok"))
    if d.inference_ms is not None:
        out["inference_ms"] = d.inference_ms[sl][inside]
    return out


def aggregate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """Pooled metrics of several drives' samples (one row of the table)."""

    def cat(key: str) -> np.ndarray:
        parts = [s[key] for s in samples if key in s]
        return np.concatenate(parts) if parts else np.zeros(0)

    lat = cat("lat_dev")
    inf_ms = cat("inference_ms")
    out: dict[str, Any] = {
        "segments": len(samples),
        "completed": int(sum(s["completed"] for s in samples)),
        "completion_rate": float(np.mean([s["completed"] for s in samples])) if samples else 0.0,
        "curb_contacts": int(sum(s["curb_contacts"] for s in samples)),
        "curb_contact_s": float(sum(s["curb_contact_s"] for s in samples)),
        "red_violations": int(sum(s["red_violations"] for s in samples)),
        "lat_dev_mean_m": float(lat.mean()) if len(lat) else math.nan,
        "lat_dev_p95_m": float(np.quantile(lat, 0.95)) if len(lat) else math.nan,
        "speed_rmse_mps": _rms(cat("speed_err")),
        "jerk_lon_rms": _rms(cat("jerk_lon")),
        "jerk_lat_rms": _rms(cat("jerk_lat")),
        "cycles": int(sum(s["cycles"] for s in samples)),
    }
    if any("reward_fallbacks" in s for s in samples):
        out["reward_fallbacks"] = int(sum(s.get("reward_fallbacks", 0) for s in samples))
    if len(inf_ms):
        out["inference_ms_median"] = float(np.median(inf_ms))
    theta = cat("theta")
    if len(theta):
        out["log10_theta_mean"] = np.log10(np.maximum(theta, 1e-30)).mean(0).tolist()
    return out


# ------------------------------------------------------------------------------------------
# The evaluation
# ------------------------------------------------------------------------------------------


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")


def _runs(roots: list[Path]) -> dict[str, Path]:
    from dse.report import ORDER, find_runs

    runs: dict[str, Path] = {}
    for root in roots:
        for run in find_runs(root):
            method = str(json.loads((run / "config.json").read_text())["config"]["method"])
            name = method if method not in runs else f"{method} ({run.name})"
            runs[name] = run
    return dict(sorted(runs.items(), key=lambda kv: ((*ORDER, kv[0]).index(kv[0]), kv[0])))


def evaluate_closed_loop(
    root: str | Path, config: ClosedLoopConfig | None = None, runs: list[Path] | None = None
) -> dict[str, Any]:
    """Drives the ``config.split`` segments with every run in ``root`` (a run folder or a
    folder of runs; or the explicit ``runs``), the baseline and the human; writes
    ``root/closed_loop/`` and returns the summary."""
    from tqdm import tqdm

    from dse import _core
    from dse.buffer import Buffer
    from dse.config import write_config
    from dse.demo import dse_plan_executable
    from dse.export import MODEL_OF_METHOD, SUFFIX_OF_MODEL, ExportConfig, export_run
    from dse.irl.train import load_model
    from dse.scenarios import read_scenario, write_scenario

    config = config or ClosedLoopConfig()
    root = Path(root)
    by_name = _runs(runs if runs is not None else [root])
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
    policies = config.policies or buffer.policies
    exe = config.dse_plan or dse_plan_executable()
    out = root / CLOSED_LOOP_DIR
    out.mkdir(parents=True, exist_ok=True)
    humans = human_drives(buffer, config.split, config.drive, config.segments)
    if not humans:
        raise ValueError(
            f"evaluate --closed-loop: buffer {buffer.root} holds no {config.split} cycles of "
            f"drive {config.drive}"
            + (f" in segments {list(config.segments)}" if config.segments else "")
        )
    params = _core.PlannerParams()
    course = Course(scenario, params.vehicle)
    models: dict[str, Path | None] = {}
    if config.baseline:
        models[BASELINE] = None
    for name, run in by_name.items():
        method = str(load_model(run)[1]["method"])
        target = out / "models" / (_slug(name) + SUFFIX_OF_MODEL[MODEL_OF_METHOD[method]])
        export_run(run, target, ExportConfig())
        models[name] = target
    write_config(
        config,
        out,
        command="evaluate --closed-loop",
        runs={k: str(v) for k, v in by_name.items()},
        buffer=str(buffer.root),
        scenario=str(Path(scenario_path).resolve()),
        policies=policies,
        models={k: (str(v) if v else None) for k, v in models.items()},
    )
    seg_scenarios: dict[int, Path] = {}
    for seg, human in humans.items():
        path = out / "scenarios" / f"segment_{seg:02d}.json"
        path.parent.mkdir(exist_ok=True)
        write_scenario(segment_scenario(scenario, human), path)
        seg_scenarios[seg] = path
    samples: dict[str, dict[int, dict[str, Any]]] = {HUMAN: {}}
    drives: dict[str, dict[int, Drive]] = {HUMAN: humans}
    for seg, human in humans.items():
        samples[HUMAN][seg] = drive_samples(course, seg, human, human, is_human=True)
    jobs = [(name, seg) for name in models for seg in humans]
    bar = tqdm(jobs, desc="closed loop", unit="drive", disable=not config.progress)
    for name, seg in bar:
        bar.set_postfix_str(f"{name} segment {seg}", refresh=False)
        human = humans[seg]
        duration = float(human.t[-1] - human.t[0])
        cycles = math.ceil((config.time_factor * duration + config.extra_s) * 10)
        run_out = out / "drives" / _slug(name) / f"segment_{seg:02d}"
        run_dse_plan(exe, seg_scenarios[seg], run_out, cycles, policies, config, models[name])
        d = planner_drive(run_out, float(human.t[0]))
        drives.setdefault(name, {})[seg] = d
        samples.setdefault(name, {})[seg] = drive_samples(course, seg, d, human)
    bar.close()
    summary = _summary(course, samples, humans, config, policies, buffer, scenario_path, models)
    _write_table(summary, out / "closed_loop.csv")
    if config.plots:
        summary["plots"] = _plots(course, drives, samples, humans, out)
    tmp = out / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2) + "\n")
    os.replace(tmp, out / "summary.json")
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
    from dse import _core
    from dse.buffer import SITUATIONS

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


COLORS = {
    HUMAN: "magenta",
    BASELINE: "0.4",
    "piirl": "tab:blue",
    "piirl-situation": "tab:cyan",
    "pilirl": "tab:green",
    "pidirl": "tab:red",
    "pidirl-set": "tab:orange",
}


def _plots(
    course: Course,
    drives: dict[str, dict[int, Drive]],
    samples: dict[str, dict[int, dict[str, Any]]],
    humans: dict[int, Drive],
    out: Path,
) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dse import _core
    from dse.scenarios import plot_course

    files: list[str] = []
    palette = plt.get_cmap("tab10")
    for seg, human in humans.items():
        lo = np.array([human.x.min(), human.y.min()]) - 15.0
        hi = np.array([human.x.max(), human.y.max()]) + 15.0
        paths = {}
        for i, (name, per_seg) in enumerate(drives.items()):
            if name == HUMAN or seg not in per_seg:
                continue
            d = per_seg[seg]
            keep = samples[name][seg]["cycles"]
            paths[name] = (
                _XY(d.x[: keep + 1], d.y[: keep + 1]),
                COLORS.get(name, palette(i % 10)),
            )
        info = course.segments[seg]
        path = out / f"paths_segment_{seg:02d}.png"
        plot_course(
            course.scenario,
            path,
            odometry=human,
            extent=(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])),
            paths=paths,
            title=f"segment {seg} (situation {info['situation']}): driven paths, human in magenta",
        )
        files.append(path.name)
    names = [n for n in drives if n != HUMAN]
    fig, axes = plt.subplots(
        len(names), 1, figsize=(10, 2.2 * len(names) + 0.8), squeeze=False, sharex=True
    )
    feature_colors = plt.get_cmap("tab20")
    for ax, name in zip(axes[:, 0], names, strict=True):
        offset = 0.0
        for seg in humans:
            smp = samples[name].get(seg)
            if smp is None or "theta" not in smp or not len(smp["t"]):
                continue
            x = offset + smp["t"] - smp["t"][0]
            th = np.maximum(smp["theta"], 1e-30)
            for j in range(th.shape[1]):
                ax.plot(x, th[:, j], color=feature_colors(j), lw=0.8)
            ax.axvline(offset, color="0.7", lw=0.5)
            ax.text(
                offset, 1.0, f" {seg}", transform=ax.get_xaxis_transform(), fontsize=6, va="top"
            )
            offset = float(x[-1]) + 1.0
        ax.set_yscale("log")
        ax.set_ylabel(name, fontsize=8)
    axes[-1, 0].set_xlabel("time (s), test segments one after another (segment id at the line)")
    handles = [
        plt.Line2D([], [], color=feature_colors(j), label=n)
        for j, n in enumerate(_core.FEATURE_NAMES)
    ]
    fig.suptitle("closed-loop θ per cycle (raw features, log scale)", fontsize=9)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=6)
    fig.savefig(out / "theta.png", dpi=110)
    plt.close(fig)
    files.append("theta.png")
    return files


@dataclass
class _XY:
    x: np.ndarray
    y: np.ndarray


# ------------------------------------------------------------------------------------------
# The report section
# ------------------------------------------------------------------------------------------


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
        "curb contacts: the ego circle (radius width/2 at the vehicle centre) starting to touch "
        "a road boundary; red: the front bumper crossing a stop line at red; lateral deviation "
        "from the human's path (mean / 95th percentile); speed RMSE against the human at equal "
        "route arc length; RMS longitudinal / lateral jerk. Table: "
        f"[closed_loop.csv]({rel}/closed_loop.csv).\n"
    )
    L.append(
        "| method | situation | segments | completed | curb contacts | red | lat. dev. mean / "
        "p95 (m) | speed RMSE (m/s) | jerk lon / lat RMS (m/s³) | θ fallbacks |"
    )
    L.append("|---|---|---|---|---|---|---|---|---|---|")
    names = summary["situations"]
    for row in table_rows(summary):
        sit = row["situation"]
        label = "all" if sit == "all" else f"{sit} {names.get(str(sit), '')}"
        L.append(
            f"| {row['method']} | {label} | {row['segments']} | {row['completed']} | "
            f"{row['curb_contacts']} | {row['red_violations']} | "
            f"{_cell(row['lat_dev_mean_m'])} / {_cell(row['lat_dev_p95_m'])} | "
            f"{_cell(row['speed_rmse_mps'])} | {_cell(row['jerk_lon_rms'])} / "
            f"{_cell(row['jerk_lat_rms'])} | {_cell(row['reward_fallbacks'])} |"
        )
    L.append("")
    for name in summary.get("plots", []):
        L.append(f"![{name}]({rel}/{name})\n")
    return L


def main_closed_loop(roots: list[Path], config: ClosedLoopConfig) -> int:
    """``dse evaluate --closed-loop ROOT...``: one evaluation per root; prints the table."""
    for root in roots:
        summary = evaluate_closed_loop(root, config)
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
    from dse.demo import dse_plan_executable, read_trajectory
    from dse.export import ExportConfig, export_run
    from dse.scenarios import plot_course, read_scenario

    encoder = Path(export_run(runs / "pidirl", out / "encoder.pt", ExportConfig())["path"])
    plan = out / "plan_pidirl"
    config = ClosedLoopConfig(policies=policies, threads=threads, seed=seed)
    print(f"dse demo: driving {scenario} closed loop with {encoder}", file=sys.stderr)
    run_dse_plan(dse_plan_executable(), scenario, plan, cycles, policies, config, encoder)
    traj = read_trajectory(plan / "trajectory.csv")
    human = None
    if drive_csv is not None and drive_csv.exists():
        from dse.driver import Odometry

        human = Odometry.from_csv(drive_csv)
    plot_course(
        read_scenario(scenario),
        out / "course_pidirl.png",
        odometry=human,
        paths={"pidirl (dse-plan --reward)": (_XY(traj["x"], traj["y"]), COLORS["pidirl"])},
        title=f"the course driven closed loop with the PIDIRL encoder ({len(traj['t'])} cycles)",
    )
    print("dse demo: closed-loop evaluation of every method on the test segments", file=sys.stderr)
    evaluation = evaluate_closed_loop(runs, config)
    return {
        "encoder": str(encoder),
        "plan": json.loads((plan / "summary.json").read_text()),
        "picture": str(out / "course_pidirl.png"),
        "closed_loop": str(runs / CLOSED_LOOP_DIR / "summary.json"),
        "table": {name: entry["all"] for name, entry in evaluation["methods"].items()},
    }
