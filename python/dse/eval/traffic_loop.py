"""Closed loop among recorded traffic (``dse closed-loop``, and ``dse real``'s closed-loop
stage): every method drives the held-out imported drives on its own, with the other vehicles
replayed from the recording, and is scored as a planning benchmark scores a planner
(:mod:`dse.eval.traffic_metrics`).

**A drive.** Each imported drive (``dse import commonroad``: a scenario JSON with the file's
map, the human's route and the other recorded vehicles, and the human's odometry CSV) starts
``START_PAST_S`` (1 s) into the recording, at the human's state there: position, heading,
speed, and the acceleration and steering estimated from that past second only (Theil-Sen
slopes, :func:`start_controls`; scenario format version 2 carries them).
It runs at 10 Hz for the rest of the human's drive (or until the route's end), the other vehicles
replayed as recorded (non-reactive) and predicted by the planner's predictor (the buffer's:
constant velocity by default, or constant acceleration; ``TrafficLoopConfig.predictor`` drives
every method with another). The drive runs in C++: the bound closed loop
(``_core.drive_closed_loop``) for theta0 and the JSON models, ``dse-plan --reward`` for the
exported encoders (the extension has no libtorch); both are the same ``drive_closed_loop``.
Each worker keeps one ``dse-plan --serve`` (:class:`dse.util.executables.PlanServer`) for every
encoder drive, so libtorch loads once per worker. Python only orchestrates and scores.

**Methods.** The log replay (the human, scored by the same checks), theta0 (``baseline``), and
every run given: the direct-search fixed theta and each learned method through its exported
model. All runs must come from one buffer: its planner parameters (policies, horizon) drive.

**Which drives.** The drives of ``split`` (the importer's split by file) at least
``min_duration_s`` long, sorted by name; with ``max_drives`` set, taken round-robin over the
recordings (files) so that every file contributes. The summary lists them.

**Outputs** in ``OUT`` (``OUT/closed_loop`` under ``dse real``): ``closed_loop.csv`` (one row
per method and drive), ``summary.json`` (per method, per situation x moving / standing, with
counts, and the ratios to theta0), ``config.json``, ``drives/<drive>.json`` (each drive's
result: a killed run resumes from them), ``paths_<situation>.png`` and ``drive_<situation>.gif``
(the drive with the most cycles of each online situation, every method against the human among
the other vehicles), the exported models and the drives' scenarios.
"""

from __future__ import annotations

import atexit
import copy
import hashlib
import json
import math
import os
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from dse import _core
from dse.data.buffer import SPLITS, Buffer
from dse.data.odometry import Odometry, steering_from_odometry
from dse.data.scenario import ScenarioDoc, read_scenario, route_centerline, write_scenario
from dse.data.trajectory import Drive, planner_drive
from dse.eval import closed_loop_metrics, collisions, traffic_metrics
from dse.eval.closed_loop_metrics import Course
from dse.eval.traffic_metrics import score_drive
from dse.eval.traffic_pictures import TrafficPictures, draw_pictures
from dse.eval.traffic_summary import TRAFFIC_COLUMNS, summarise, write_table
from dse.irl.export import MODEL_OF_METHOD, SUFFIX_OF_MODEL, ExportConfig, export_run
from dse.irl.registry import BASELINE, HUMAN, named_runs
from dse.irl.train import load_model
from dse.sim.multi_playback import DriveSource, find_drive_sources
from dse.sim.playback import PlaybackConfig, online_situations
from dse.util import polyline as pl
from dse.util.config import to_jsonable, write_config
from dse.util.executables import PlanServer, dse_plan_executable
from dse.util.fmt import slug
from dse.util.io import atomic_write_json, file_digest, read_json
from dse.util.series import robust_slope
from dse.util.workers import Executor, spawn_pool

__all__ = [
    "TRAFFIC_COLUMNS",
    "TrafficLoopConfig",
    "drive_start_scenario",
    "evaluate_traffic",
    "human_drive",
    "select_drives",
    "start_controls",
    "start_index",
]

#: The predictors a planner can drive with among recorded traffic (PlaybackConfig.predictor):
#: both read only the replayed vehicles' present and past.
ONLINE_PREDICTORS = ("constant_velocity", "constant_acceleration")
#: Where a drive stops before the route's end (the C++ ClosedLoopParams default).
STOP_BEFORE_END_M = _core.ClosedLoopParams().stop_before_end_m
#: The modules a stored drive result comes from (their digests key the resume).
_RESULT_MODULES = (sys.modules[__name__], traffic_metrics, collisions, closed_loop_metrics)
_STATE_FIELDS = ("t", "x", "y", "yaw", "v", "a", "steer")
#: A drive starts this far into the recording: the start's acceleration and steering are
#: estimated from the recorded past only (Theil-Sen slopes over it), as a vehicle's own
#: estimator would know them; the recording's first sample has no past.
START_PAST_S = 1.0


@dataclass(frozen=True)
class TrafficLoopConfig:
    """Options of ``dse closed-loop`` (and ``dse real``'s closed-loop stage)."""

    split: str = "test"  #: drive the imported drives of this split
    #: At most this many drives, round-robin over the recordings; 0: every drive of the split.
    max_drives: int = 100
    min_duration_s: float = 4.0  #: shorter recorded drives are skipped
    workers: int = 0  #: processes (one planner thread each); 0: every core
    seed: int = 0  #: the planner's sampling seed
    baseline: bool = True  #: also drive theta0
    animations: bool = True  #: one GIF per situation (the slow part of the pictures)
    plots: bool = True
    progress: bool = True
    dse_plan: Path | None = None  #: default: the dse-plan installed beside this interpreter
    #: Where the drives run: "local" processes or "ray" tasks (dse.util.workers; the same
    #: results); ray_address "": start a local Ray.
    executor: str = "local"
    ray_address: str = ""
    #: How the planner predicts the replayed vehicles: "" the buffer's predictor (what the runs
    #: were trained with), or "constant_velocity" / "constant_acceleration" for every method
    #: (a deployment question: the learned weights then see another prediction than in
    #: training). Never "oracle": the planner cannot read the replayed vehicles' future.
    predictor: str = ""

    def __post_init__(self) -> None:
        if self.predictor and self.predictor not in ONLINE_PREDICTORS:
            raise ValueError(
                f"TrafficLoopConfig.predictor must be '' (the buffer's) or one of "
                f"{list(ONLINE_PREDICTORS)}, got {self.predictor!r}"
            )
        if self.split not in SPLITS:
            raise ValueError(
                f"TrafficLoopConfig.split must be one of {sorted(SPLITS)}, got {self.split!r}"
            )
        if self.max_drives < 0 or self.workers < 0:
            raise ValueError(
                "TrafficLoopConfig.max_drives and workers must be >= 0, got "
                f"{self.max_drives}, {self.workers}"
            )
        if not (math.isfinite(self.min_duration_s) and self.min_duration_s > 0):
            raise ValueError(
                f"TrafficLoopConfig.min_duration_s must be positive, got {self.min_duration_s}"
            )
        if self.dse_plan is not None and not isinstance(self.dse_plan, Path):
            object.__setattr__(self, "dse_plan", Path(self.dse_plan))
        Executor.of(self.executor, self.ray_address, "TrafficLoopConfig")


# ------------------------------------------------------------------------------------------
# Drives
# ------------------------------------------------------------------------------------------


def human_drive(odo: Odometry, vehicle: Any) -> Drive:
    """The human's recorded drive as a :class:`Drive` (steering from the yaw rate)."""
    steer = steering_from_odometry(odo, vehicle.wheelbase_m, vehicle.max_steer_rad)
    return Drive(t=odo.t, x=odo.x, y=odo.y, yaw=odo.yaw, v=odo.v, a=odo.a, steer=steer)


def start_index(t: np.ndarray) -> int:
    """The sample (of recorded times ``t``) a drive starts at: the first with ``START_PAST_S``
    of recorded past (the last sample when the drive is shorter)."""
    t = np.asarray(t)
    return min(int(np.searchsorted(t, t[0] + START_PAST_S - 1e-9)), len(t) - 1)


def start_controls(
    human: Drive, start: int, wheelbase_m: float, max_steer_rad: float
) -> tuple[float, float]:
    """The human's acceleration and steering at sample ``start`` from the samples of the
    ``START_PAST_S`` before it, the start included (nothing after it): Theil-Sen slopes
    (:func:`dse.util.series.robust_slope`) of the speed and of the heading. A one-step yaw
    difference turns NGSIM's heading noise into up to a full steering lock (which the planner
    would then hold) and a short speed dip (3 m/s lost and found in 0.4 s) tilts a least-squares
    line into hard braking; the median of the pairwise slopes reads neither. The steering is
    atan(L * yaw_rate / v) at the window's mean speed, 0 below 0.5 m/s; both are 0 without a
    past."""
    t = np.asarray(human.t)
    lo = int(np.searchsorted(t, t[start] - START_PAST_S - 1e-9))
    if start - lo < 1:
        return 0.0, 0.0
    window = slice(lo, start + 1)
    accel = robust_slope(t[window], np.asarray(human.v[window]))
    rate = robust_slope(t[window], np.unwrap(human.yaw[window]))
    v = float(np.mean(human.v[window]))
    steer = math.atan(wheelbase_m * rate / v) if v >= 0.5 else 0.0
    return accel, float(np.clip(steer, -max_steer_rad, max_steer_rad))


def drive_start_scenario(
    scenario: ScenarioDoc, human: Drive, start: int, vehicle: Any
) -> ScenarioDoc:
    """The imported scenario with the ego at the human's sample ``start``, acceleration and
    steering included (format version 2; :func:`start_controls`). The scenario keeps the
    recording's clock: the drive's first cycle is at ``human.t[start]``."""
    out = copy.deepcopy(scenario)
    out["version"] = 2
    accel, steer = start_controls(human, start, vehicle.wheelbase_m, vehicle.max_steer_rad)
    out["ego"] = {
        "x": float(human.x[start]),
        "y": float(human.y[start]),
        "yaw": float(human.yaw[start]),
        "v": max(0.0, float(human.v[start])),
        "a": accel,
        "steer": steer,
    }
    return out


def _from(d: Drive, start: int) -> Drive:
    """The drive from sample ``start`` on."""
    return Drive(*(np.asarray(getattr(d, k))[start:] for k in _STATE_FIELDS))


def select_drives(
    sources: Sequence[DriveSource], split: str, max_drives: int, min_duration_s: float
) -> list[DriveSource]:
    """The drives of ``split`` lasting at least ``min_duration_s`` whose route leaves at least
    1 m to drive beyond their start (the loop stops ``STOP_BEFORE_END_M`` before the route's
    end), sorted by name, at most ``max_drives`` (0: all) taken round-robin over their
    recordings."""
    groups: dict[str, list[DriveSource]] = {}
    for src in sorted(sources, key=lambda s: s.name):
        doc = read_json(src.scenario)
        if doc.get("split", "train") != split:
            continue
        odo = Odometry.from_csv(src.odometry)
        if odo.duration_s < min_duration_s:
            continue
        try:
            route_m = float(pl.arc_length(route_centerline(doc))[-1])
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(
                f"{src.scenario}: route or lanes unreadable ({type(e).__name__}: {e}); "
                "re-import the recording"
            ) from None
        left = route_m - STOP_BEFORE_END_M - float(odo.s[start_index(odo.t)])
        if left >= 1.0:
            groups.setdefault(src.group, []).append(src)
    chosen: list[DriveSource] = []
    queues = [list(v) for _, v in sorted(groups.items())]
    while any(queues) and (max_drives == 0 or len(chosen) < max_drives):
        for q in queues:
            if q and (max_drives == 0 or len(chosen) < max_drives):
                chosen.append(q.pop(0))
    return sorted(chosen, key=lambda s: s.name)


def _record_drive(rec: dict[str, Any]) -> Drive:
    return Drive.from_states(
        rec["time_s"],
        rec["state"],
        theta=np.asarray(rec["theta"]),
        total_ms=np.asarray(rec["total_ms"]),
        inference_ms=np.asarray(rec["inference_ms"]),
        fallback_brake=np.asarray(rec["fallback_brake"], dtype=bool),
    )


@dataclass(frozen=True)
class _Job:
    """One drive, every method: what a worker process needs."""

    name: str
    scenario: str
    odometry: str
    out: str  # this drive's folder
    models: tuple[tuple[str, str | None], ...]  # (method, model path; None: theta0)
    playback: dict[str, Any]
    seed: int
    exe: str
    #: The planner's map prefetch thread: only where a core is left over by the workers (the
    #: same drives either way; PlaybackConfig.planner_params).
    prefetch: bool


#: This process's ``dse-plan --serve`` per executable: a worker drives every encoder through
#: one (the libtorch runtime loads once per worker, not once per drive and encoder).
_PLAN_SERVERS: dict[str, PlanServer] = {}


def _plan_server(exe: str) -> PlanServer:
    server = _PLAN_SERVERS.get(exe)
    if server is None:
        server = _PLAN_SERVERS[exe] = PlanServer(Path(exe))
        atexit.register(server.close)
    return server


def _drive_method(
    job: _Job, core: Any, scenario_path: Path, model: str | None, cycles: int, t0: float
) -> Drive:
    """One method through one drive, in C++ (bound loop, or dse-plan for an encoder)."""
    playback = PlaybackConfig(**{**job.playback, "seed": job.seed})
    if model is not None and model.endswith((".pt", ".pt2")):
        with tempfile.TemporaryDirectory(dir=job.out) as tmp:
            args = [str(scenario_path), "--out", tmp, "--cycles", str(cycles)]
            args += [*playback.dse_plan_flags(job.prefetch), "--seed", str(job.seed)]
            args += ["--threads", "1", "--reward", model, "--inference-threads", "1"]
            _plan_server(job.exe).drive([*args, "--start-time", repr(t0)])
            return planner_drive(Path(tmp), 0.0)
    planner = _core.Planner(core, playback.planner_params(threads=1, prefetch=job.prefetch))
    loop = _core.ClosedLoopParams()
    loop.cycles = cycles
    loop.start_time_s = t0
    reward = _core.OnlineReward(model) if model is not None else _core.default_theta()
    return _record_drive(_core.drive_closed_loop(planner, core.ego, reward, loop))


def _score_record(score: Any) -> dict[str, Any]:
    return {
        "metrics": score.metrics,
        "collisions": [asdict(c) for c in score.collisions],
        "displacement_m": score.displacement_m.round(4).tolist(),
        "speed_error_mps": score.speed_error_mps.round(4).tolist(),
        "situation": score.situation.tolist(),
        "moving": score.moving.tolist(),
    }


def _drive_record(d: Drive) -> dict[str, list[float]]:
    return {k: np.asarray(getattr(d, k)).round(5).tolist() for k in ("t", "x", "y", "yaw", "v")}


def _run_job(job: _Job) -> dict[str, Any]:
    """Every method through one drive, scored (the caller stores it as ``job.out/result.json``;
    the drive's start scenario is written to ``job.out/scenario.json``)."""
    doc = read_scenario(job.scenario)
    odo = Odometry.from_csv(job.odometry)
    vehicle = _core.PlannerParams().vehicle
    recorded = human_drive(odo, vehicle)
    start = start_index(recorded.t)
    scenario_path = Path(job.out) / "scenario.json"
    write_scenario(drive_start_scenario(doc, recorded, start, vehicle), scenario_path)
    core = _core.Scenario.load(str(scenario_path))
    # The online labels read the past: computed over the whole recording, kept from the start.
    labels = online_situations(core, odo)[start:]
    human = _from(recorded, start)
    course = Course(doc, vehicle)
    cycles = max(1, len(human.t) - 1)
    t0 = float(human.t[0])
    scores = {HUMAN: score_drive(course, human, human, labels, STOP_BEFORE_END_M)}
    drives = {HUMAN: human}
    for method, model in job.models:
        d = _drive_method(job, core, scenario_path, model, cycles, t0)
        drives[method] = d
        scores[method] = score_drive(course, human, d, labels, STOP_BEFORE_END_M)
    return {
        "name": job.name,
        "scenario": job.scenario,
        "labels": labels.tolist(),
        "scores": {m: _score_record(s) for m, s in scores.items()},
        "drives": {m: _drive_record(d) for m, d in drives.items()},
    }


# ------------------------------------------------------------------------------------------
# The stage: runs, models, drives, resume
# ------------------------------------------------------------------------------------------


def _weights_digest(run: Path) -> str:
    """A digest of a run's model: its method and weights (not the file's bytes, which change
    when a finished run is resumed and saved again)."""
    model, saved = load_model(run)
    h = hashlib.sha256(str(saved["method"]).encode())
    for key, value in sorted(model.state_dict().items()):
        h.update(key.encode())
        h.update(value.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def _export_one(job: tuple[str, str, str]) -> None:
    """Exports run ``job[0]`` to ``job[1]`` and stamps it with its source digest ``job[2]``."""
    run, target, source = job
    export_run(Path(run), Path(target), ExportConfig())
    Path(target + ".source").write_text(source)


def _export(
    by_name: dict[str, Path], out: Path, config: TrafficLoopConfig
) -> tuple[dict[str, Path | None], dict[str, str | None]]:
    """Every run's model in ``out/models`` (reused while the run's weights are unchanged), the
    missing ones exported in worker processes. Returns the model paths (None: theta0) and the
    weights' digests, by method."""
    models: dict[str, Path | None] = {BASELINE: None} if config.baseline else {}
    digests: dict[str, str | None] = {BASELINE: None} if config.baseline else {}
    todo: list[tuple[str, str, str]] = []
    for name, run in by_name.items():
        method = str(load_model(run)[1]["method"])
        target = out / "models" / (slug(name) + SUFFIX_OF_MODEL[MODEL_OF_METHOD[method]])
        stamp = target.with_suffix(target.suffix + ".source")
        source = _weights_digest(run)
        if not (target.exists() and stamp.exists() and stamp.read_text() == source):
            todo.append((str(run), str(target), source))
        models[name] = target
        digests[name] = source
    if todo:
        with spawn_pool(config.workers, len(todo)) as pool:
            list(pool.map(_export_one, todo))
    return models, digests


def _playback(by_name: dict[str, Path], predictor: str = "") -> tuple[Path, PlaybackConfig]:
    """The runs' buffer and the playback its models drive with (``predictor``: "" the
    buffer's, else this one; see TrafficLoopConfig.predictor)."""
    buffers = {str(load_model(r)[1]["buffer"]) for r in by_name.values()}
    if len(buffers) != 1:
        raise ValueError(
            f"closed loop: the runs were trained on different buffers {sorted(buffers)}; "
            "drive runs of one buffer together"
        )
    buffer = Buffer(buffers.pop())
    playback = PlaybackConfig.from_manifest(buffer.manifest)
    if predictor:
        playback = replace(playback, predictor=predictor)
    elif playback.predictor not in ONLINE_PREDICTORS:
        raise ValueError(
            f"closed loop: buffer {buffer.root} was built with the {playback.predictor!r} "
            f"predictor; among recorded traffic the planner predicts with one of "
            f"{list(ONLINE_PREDICTORS)} (it cannot read the replayed vehicles' future): "
            "choose one with TrafficLoopConfig.predictor"
        )
    return Path(buffer.root), playback


def _jobs(
    chosen: list[DriveSource],
    out: Path,
    models: dict[str, Path | None],
    playback: PlaybackConfig,
    config: TrafficLoopConfig,
) -> list[_Job]:
    exe = str(config.dse_plan or dse_plan_executable())
    cores = os.cpu_count() or 1
    prefetch = config.executor == "local" and _workers(config, len(chosen)) < cores
    jobs = []
    for src in chosen:
        folder = out / "drives" / slug(src.name)
        folder.mkdir(parents=True, exist_ok=True)
        jobs.append(
            _Job(
                name=src.name,
                scenario=src.scenario,
                odometry=src.odometry,
                out=str(folder),
                models=tuple((m, str(p) if p else None) for m, p in models.items()),
                playback=asdict(playback),
                seed=config.seed,
                exe=exe,
                prefetch=prefetch,
            )
        )
    return jobs


def _workers(config: TrafficLoopConfig, drives: int) -> int:
    """The processes that drive ``drives`` drives (one planner thread each)."""
    return min(config.workers or os.cpu_count() or 1, max(1, drives))


def _run_indexed(item: tuple[int, _Job]) -> tuple[int, dict[str, Any]]:
    return item[0], _run_job(item[1])


def _drive_all(jobs: list[_Job], config: TrafficLoopConfig) -> list[dict[str, Any]]:
    """Runs the jobs whose result is not on disk yet (resume), on the configured executor (a
    result is written as its drive finishes)."""
    todo = [j for j in jobs if not (Path(j.out) / "result.json").exists()]
    # Longest first (the recording's size: its road users times its length), so that the last
    # drives to finish are short ones and no worker idles long at the end.
    todo.sort(key=lambda j: -Path(j.scenario).stat().st_size)
    bar = tqdm(
        total=len(jobs),
        initial=len(jobs) - len(todo),
        desc="closed loop",
        unit="drive",
        disable=not config.progress,
    )
    executor = Executor.of(config.executor, config.ray_address, "TrafficLoopConfig")
    names = [j.name for j in todo]
    workers = _workers(config, len(todo))
    indexed = list(enumerate(todo))
    for k, result in executor.imap_unordered(_run_indexed, indexed, workers, names, "closed loop"):
        atomic_write_json(Path(todo[k].out) / "result.json", to_jsonable(result))
        bar.update()
    bar.close()
    return [json.loads((Path(j.out) / "result.json").read_text()) for j in jobs]


def _fingerprint(
    config: TrafficLoopConfig, digests: dict[str, str | None], playback: PlaybackConfig
) -> str:
    """What a drive's stored result depends on: a resume with another one starts over."""
    key = {
        "seed": config.seed,
        "playback": asdict(playback),
        "models": digests,
        # The planner's code: the extension and dse-plan themselves.
        "core": file_digest(Path(_core.__file__)),
        "dse_plan": file_digest(Path(config.dse_plan or dse_plan_executable())),
        # The Python that starts and scores a drive.
        "python": {m.__name__: file_digest(Path(str(m.__file__))) for m in _RESULT_MODULES},
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def _reset_if_changed(out: Path, fingerprint: str) -> None:
    stamp = out / "drives" / "fingerprint.txt"
    if stamp.exists() and stamp.read_text() == fingerprint:
        return
    for old in (out / "drives").glob("*/result.json"):
        old.unlink()
    stamp.parent.mkdir(parents=True, exist_ok=True)
    stamp.write_text(fingerprint)


# ------------------------------------------------------------------------------------------
# Aggregation and outputs
# ------------------------------------------------------------------------------------------


def evaluate_traffic(
    imported: Sequence[str | Path],
    runs: Sequence[str | Path],
    out: str | Path,
    config: TrafficLoopConfig | None = None,
    pictures: TrafficPictures | None = None,
) -> dict[str, Any]:
    """Drives the ``config.split`` drives of the import folders ``imported`` with theta0 and
    every run below ``runs`` (see the module docstring); writes ``out`` and returns the
    summary. Raises ValueError for runs of different buffers, an oracle-predictor buffer, or
    no drive to run."""
    config = config or TrafficLoopConfig()
    out = Path(out)
    by_name = named_runs([Path(r) for r in runs])
    if not by_name:
        raise ValueError(f"closed loop: no training run below {[str(r) for r in runs]}")
    buffer, playback = _playback(by_name, config.predictor)
    chosen = select_drives(
        find_drive_sources(imported), config.split, config.max_drives, config.min_duration_s
    )
    if not chosen:
        raise ValueError(
            f"closed loop: {[str(p) for p in imported]} hold no {config.split} drive of "
            f">= {config.min_duration_s} s"
        )
    out.mkdir(parents=True, exist_ok=True)
    models, digests = _export(by_name, out, config)
    _reset_if_changed(out, _fingerprint(config, digests, playback))
    write_config(
        config,
        out,
        command="closed-loop",
        imported=[str(Path(p).resolve()) for p in imported],
        runs={k: str(v) for k, v in by_name.items()},
        buffer=str(buffer),
        playback=playback,
        models={k: (str(v) if v else None) for k, v in models.items()},
        drives=[s.name for s in chosen],
    )
    results = _drive_all(_jobs(chosen, out, models, playback, config), config)
    methods = list(models)
    summary = summarise(results, methods, config)
    summary["buffer"] = str(buffer)
    write_table(results, methods, out / "closed_loop.csv")
    if config.plots and pictures is not None:
        summary["plots"] = draw_pictures(results, out, config.animations, config.workers, pictures)
    atomic_write_json(out / "summary.json", to_jsonable(summary))
    return summary
