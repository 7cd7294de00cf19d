"""Playback simulation of recorded drives (the paper's Sections V-A and VI-A): every planning
cycle resets the ego to the recorded state, plans the policy set, projects the human's next
horizon into it, and records the cycle in the buffer.

The unit of work is one drive segment (a contiguous run of odometry samples inside one scenario
segment), written as its own shard: units run in parallel processes and a killed build resumes
where each shard's last committed chunk ended.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from dse import _core
from dse.data.buffer import ShardWriter, create_or_check_manifest, seal
from dse.data.odometry import Odometry, steering_from_odometry
from dse.data.scenario import ScenarioDoc
from dse.sim.expert import hidden_theta, theta_for, theta_star_from_manifest, theta_star_to_json
from dse.sim.playback_checks import (
    check_unit_labels,
    filter_check,
    no_units_message,
)
from dse.sim.playback_config import (
    DEMONSTRATIONS,
    PLAYBACK_ADDED_FIELDS,
    PREDICTORS,
    PlaybackConfig,
)
from dse.util.workers import Executor

__all__ = [
    "DEMONSTRATIONS",
    "PLAYBACK_ADDED_FIELDS",
    "PREDICTORS",
    "SEGMENT_ID_STRIDE",
    "SPLIT_TEST_EVERY",
    "PlaybackConfig",
    "Unit",
    "build_buffer",
    "code_version",
    "drive_digest",
    "expert_demonstration",
    "feature_definition",
    "online_situations",
    "plan_units",
    "playback_manifest",
    "run_jobs",
    "run_unit",
    "scenario_digest",
    "segment_splits",
]


SPLIT_TEST_EVERY = 3  # per situation, every third course segment is a test segment
#: Segment ids of a multi-scenario buffer: drive_id * SEGMENT_ID_STRIDE + the scenario's own id.
SEGMENT_ID_STRIDE = 1000


def code_version() -> str:
    """The package version plus the git commit of the source tree when there is one."""
    version = _core.__version__
    try:
        here = Path(__file__).resolve().parent
        commit = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        )
        if commit.returncode == 0:
            version += "+" + commit.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return version


def feature_definition(features: Any) -> dict[str, Any]:
    """What a buffer's features were computed with: the C++ definitions' version
    (``_core.FEATURE_DEFINITION_VERSION``) and every ``FeatureParams`` constant."""
    names = sorted(n for n in dir(_core.FeatureParams) if not n.startswith("_") and n != "validate")
    return {
        "definition_version": int(_core.FEATURE_DEFINITION_VERSION),
        "params": {n: float(getattr(features, n)) for n in names},
    }


def segment_splits(scenario: ScenarioDoc) -> dict[int, str]:
    """Train / test split by course segment, never by cycles of one segment: a segment's own
    ``"split"`` field wins (imported recordings split by file); otherwise, per situation, every
    third segment (in route order) is a test segment, so each situation is in both splits."""
    out: dict[int, str] = {}
    count: dict[int, int] = {}
    for seg in sorted(scenario.get("segments", []), key=lambda s: s["s_start_m"]):
        if seg.get("split") in ("train", "test"):
            out[int(seg["id"])] = seg["split"]
            continue
        k = count.get(seg["situation"], 0)
        count[seg["situation"]] = k + 1
        out[int(seg["id"])] = "test" if k % SPLIT_TEST_EVERY == SPLIT_TEST_EVERY - 1 else "train"
    return out


@dataclass(frozen=True)
class Unit:
    """One drive segment: the odometry sample indices planned from."""

    drive_id: int
    segment_id: int
    situation: int
    split: str
    samples: tuple[int, ...]

    @property
    def name(self) -> str:
        """How a failure names the unit (its shard's drive and segment)."""
        return f"drive {self.drive_id} segment {self.segment_id}"


def plan_units(
    scenario: ScenarioDoc,
    drives: Sequence[Odometry],
    config: PlaybackConfig,
    names: Sequence[str] | None = None,
) -> list[Unit]:
    """Cuts every drive into units: contiguous runs of one segment, every ``cycle_stride``-th
    sample, keeping only samples with at least ``min_future_s`` of recorded future. ValueError
    (naming ``names[k]``, default ``drive k``, the column and the sample) for a buffered sample
    whose segment id the scenario lacks or whose situation is not in 1..4."""
    splits = segment_splits(scenario)
    known = {int(seg["id"]) for seg in scenario.get("segments", [])}
    units = []
    for drive_id, odo in enumerate(drives):
        where = names[drive_id] if names is not None else f"drive {drive_id}"
        t_end = float(odo.t[-1])
        ok = np.flatnonzero(odo.t + config.min_future_s <= t_end + 1e-9)
        ok = ok[:: config.cycle_stride]
        seg = np.asarray(odo.segment_id)[ok]
        if len(ok) == 0:
            continue
        breaks = np.flatnonzero(np.diff(seg) != 0) + 1
        for run in np.split(np.arange(len(ok)), breaks):
            segment_id = int(seg[run[0]])
            if segment_id < 0:
                continue  # outside every labelled segment
            check_unit_labels(odo, ok[run], segment_id, known, where)
            units.append(
                Unit(
                    drive_id=drive_id,
                    segment_id=segment_id,
                    situation=int(np.asarray(odo.situation)[ok[run[0]]]),
                    split=splits.get(segment_id, "train"),
                    samples=tuple(int(i) for i in ok[run]),
                )
            )
    return units


def _open_shard(
    buffer_dir: str, unit: Unit, config: PlaybackConfig, attrs: dict[str, Any] | None
) -> ShardWriter:
    """The writer of ``unit``'s shard (resuming a partial one), with the unit's labels and
    ``attrs`` as shard attributes."""
    return ShardWriter(
        Path(buffer_dir),
        unit.drive_id,
        unit.segment_id,
        config.policies,
        round(config.horizon_s / config.dt_s),
        attrs={
            "drive_id": unit.drive_id,
            "segment_id": unit.segment_id,
            "situation": unit.situation,
            "split": unit.split,
            "planned_cycles": len(unit.samples),
            **(attrs or {}),
        },
    )


@dataclass(frozen=True)
class _PlannedCycle:
    """One cycle's policy set and demonstration: features (P, 15), actions (P, 8), valid (P,),
    distance (P,) d(zeta, pi) in m, the demonstration's index (-1: none) and distance (m), the
    planner status and optimal index."""

    features: np.ndarray
    actions: np.ndarray
    valid: np.ndarray
    distance: np.ndarray
    demo_index: int
    demo_distance: float
    status: int
    optimal: int


def _plan_cycle(
    planner: Any,
    demo: Any,
    state: list[float],
    theta0: np.ndarray,
    t_i: float,
    zeta: np.ndarray,
    unit: Unit,
    i: int,
    config: PlaybackConfig,
    theta_star: dict[int, np.ndarray] | None,
) -> _PlannedCycle:
    """Plans sample ``i`` (time ``t_i`` s, ``state`` [x, y, yaw, v, a, steer]) under ``theta0``
    and projects the recorded future ``zeta`` (M, 5) into the set; an expert buffer takes the
    expert's own choice as the demonstration. A state off the map gives an empty, OFF_MAP cycle."""
    try:
        ps = planner.plan(state, theta0, t_i)
        res = demo.project(planner, zeta)
        distance = res.distance
        demo_index, demo_distance = res.index, res.min_distance
        features, actions, valid = ps.features, ps.actions, ps.valid
        status, optimal = int(ps.status), ps.optimal_index
        if theta_star is not None and config.demonstrations != "projected":
            # The expert's own choice from this very set; d(zeta, pi) stays the distance to
            # its recorded drive (ED and the match rate measure against what it drove).
            seed = (config.demonstration_seed, unit.drive_id, unit.segment_id, i)
            demo_index = expert_demonstration(
                features,
                valid,
                theta_for(theta_star, unit.situation),
                config.demonstrations,
                config.demonstration_beta,
                np.random.default_rng(seed),
            )
            demo_distance = float(distance[demo_index]) if demo_index >= 0 else math.inf
    except ValueError:
        # The recorded state is off the map: keep the cycle, flagged, so counts stay honest.
        features = np.zeros((config.policies, 15), np.float32)
        actions = np.zeros((config.policies, 8), np.float32)
        valid = np.zeros(config.policies, bool)
        distance = np.full(config.policies, np.inf, np.float32)
        demo_index, demo_distance = -1, math.inf
        status, optimal = int(_core.PlanStatus.OFF_MAP), -1
    return _PlannedCycle(
        features, actions, valid, distance, demo_index, demo_distance, status, optimal
    )


def online_situations(scenario: Any, odo: Odometry) -> np.ndarray:
    """The online situation label (N,) int64 of every sample of a drive on ``scenario`` (a
    ``_core.Scenario``): ``_core.SituationRule`` on its route with the default parameters, sample
    i reading samples 0..i and the other road users' last state at t[i] only."""
    rule = _core.SituationRule(scenario.route())
    labels = _core.label_drive(rule, odo.t, odo.s, odo.v, scenario.road_users)
    return np.asarray(labels, dtype=np.int64)


def _human_path(t_i: float, zeta: np.ndarray, dt_s: float, steps: int) -> np.ndarray:
    """The recorded future ``zeta`` (M, 5: t, x, y, ...) at the planner's ``steps + 1`` time
    steps from ``t_i`` (s), (steps + 1, 2) float32 x, y in m; NaN past its end."""
    t_steps = t_i + dt_s * np.arange(steps + 1)
    inside = t_steps <= zeta[-1, 0] + 1e-9
    human = np.full((steps + 1, 2), np.nan, np.float32)
    human[inside, 0] = np.interp(t_steps[inside], zeta[:, 0], zeta[:, 1])
    human[inside, 1] = np.interp(t_steps[inside], zeta[:, 0], zeta[:, 2])
    return human


def run_unit(
    scenario_path: str,
    odo: Odometry,
    unit: Unit,
    buffer_dir: str,
    config: PlaybackConfig,
    threads: int = 1,
    attrs: dict[str, Any] | None = None,
    theta_star: dict[int, np.ndarray] | None = None,
    prefetch: bool = True,
) -> dict[str, Any]:
    """Plays back one unit into its shard (resuming a partial shard). Returns counts.
    ``attrs``: extra shard attributes (a multi-scenario buffer records the scenario here).
    ``theta_star``: the expert's hidden weights per situation, needed (only) by
    ``config.demonstrations`` "optimal" and "boltzmann" (see :func:`expert_demonstration`).
    ``prefetch``: the planner's map prefetch thread (:func:`worker_threads`; the same cycles)."""
    if config.demonstrations != "projected" and theta_star is None:
        raise ValueError(
            f"run_unit(): demonstrations={config.demonstrations!r} needs the expert's theta_star"
        )
    writer = _open_shard(buffer_dir, unit, config, attrs)
    if writer.complete:
        return {"cycles": 0, "skipped": len(unit.samples), "filtered": 0}
    scenario = _core.Scenario.load(scenario_path)
    params = config.planner_params(threads, prefetch=prefetch)
    planner = _core.Planner(scenario, params)
    demo = _core.Demonstration(config.demonstration_params())
    theta0 = np.asarray(_core.default_theta())
    # The cycle's label: the online rule over the drive's samples up to the cycle (its past).
    online = online_situations(scenario, odo)
    steer = steering_from_odometry(odo, params.vehicle.wheelbase_m, params.vehicle.max_steer_rad)
    zeta_all = np.column_stack([odo.t, odo.x, odo.y, odo.yaw, odo.v])
    t = np.asarray(odo.t)
    steps = round(config.horizon_s / config.dt_s)
    filtered_count = 0
    written = 0
    split_id = 0 if unit.split == "train" else 1
    for i in unit.samples[writer.committed :]:
        state = [odo.x[i], odo.y[i], odo.yaw[i], odo.v[i], odo.a[i], steer[i]]
        hi = int(np.searchsorted(t, t[i] + config.horizon_s + 1e-9, side="right"))
        zeta = zeta_all[i : max(hi, i + 2)]
        c = _plan_cycle(
            planner, demo, state, theta0, float(t[i]), zeta, unit, i, config, theta_star
        )
        if config.demonstrations == "projected":
            filtered = c.demo_index < 0 or not c.demo_distance <= config.filter_distance_m
        else:  # an exact choice from the set: only a cycle without a valid policy lacks one
            filtered = c.demo_index < 0
        human = _human_path(t[i], zeta, config.dt_s, steps)
        filtered_count += int(filtered)
        writer.append(
            {
                "features": c.features,
                "actions": c.actions,
                "valid": c.valid,
                "distance": c.distance,
                "demo_index": c.demo_index,
                "demo_distance": c.demo_distance,
                "filtered": filtered,
                "situation": online[i],
                "situation_hindsight": unit.situation,
                "segment_id": unit.segment_id,
                "drive_id": unit.drive_id,
                "split": split_id,
                "ego_state": state,
                "time_s": t[i],
                "route_s": odo.s[i],
                "status": c.status,
                "optimal_index": c.optimal,
                "human_path": human,
            }
        )
        written += 1
    writer.finish()
    return {"cycles": written, "skipped": len(unit.samples) - written, "filtered": filtered_count}


def expert_demonstration(
    features: np.ndarray,
    valid: np.ndarray,
    theta: np.ndarray,
    mode: str,
    beta: float = 1.0,
    rng: np.random.Generator | None = None,
) -> int:
    """The expert's demonstration index in one policy set: ``features`` (P, 15) raw, ``valid``
    (P,) bool, ``theta`` (15,) its hidden weights. ``mode`` "optimal": the argmax of
    ``-theta . f`` over the valid policies (the planner's own rule, Eq. 1 at zero temperature;
    ties to the lowest index); "boltzmann": a draw from ``softmax(beta * -theta . f)`` over them
    (Eq. 1, the max-ent model's assumption) with ``rng``. -1 when no policy is valid."""
    ok = np.flatnonzero(np.asarray(valid, dtype=bool))
    if len(ok) == 0:
        return -1
    value = -(np.asarray(features, dtype=np.float64)[ok] @ np.asarray(theta, dtype=np.float64))
    if mode == "optimal":
        return int(ok[int(np.argmax(value))])
    if mode != "boltzmann":
        raise ValueError(
            f"expert_demonstration(): mode must be 'optimal' or 'boltzmann', got {mode!r}"
        )
    logits = beta * value
    p = np.exp(logits - logits.max())
    return int((rng or np.random.default_rng()).choice(ok, p=p / p.sum()))


def worker_threads(workers: int) -> tuple[int, bool]:
    """Planner threads per worker when ``workers`` processes share this machine's cores, and
    whether a map prefetch thread has a core to itself (False when the planners' threads fill
    every core: its guesses would take CPU from the other workers, PlaybackConfig.planner_params).
    """
    cores = os.cpu_count() or 1
    threads = max(1, cores // workers)
    return threads, workers * threads < cores


def _run_unit_star(args: tuple[Any, ...]) -> tuple[int, dict[str, Any]]:
    index, *rest = args
    return index, run_unit(*rest)


def drive_digest(odo: Odometry) -> str:
    """SHA-256 of a drive's samples (every field's float64 / int64 bytes, in field order): what a
    resumed build compares, so that other drives are never appended to a buffer."""
    h = hashlib.sha256()
    for name in ("t", "x", "y", "yaw", "v", "a", "s", "segment_id", "situation"):
        h.update(np.ascontiguousarray(getattr(odo, name)).tobytes())
    return h.hexdigest()


def scenario_digest(scenario: ScenarioDoc) -> str:
    """SHA-256 of the scenario document (canonical JSON: sorted keys, no spaces)."""
    text = json.dumps(scenario, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def playback_manifest(config: PlaybackConfig, **extra: Any) -> dict[str, Any]:
    params = config.planner_params()
    return {
        "policies": config.policies,
        "steps": params.tree.num_steps,
        "planner": repr(params),
        "demonstration": repr(config.demonstration_params()),
        "playback": dataclasses.asdict(config),
        "theta0": list(_core.default_theta()),
        "feature_names": list(_core.FEATURE_NAMES),
        # What the features compute (a resume, a model's export must see the same).
        "features": feature_definition(params.features),
        # The online rule every cycle's `situation` comes from (a resume must label alike).
        "situation_rule": repr(_core.SituationParams()),
        **extra,
        "code_version": code_version(),
    }


def run_jobs(
    jobs: Sequence[tuple[Any, ...]],
    sizes: Sequence[int],
    workers: int,
    progress: bool,
    executor: Executor | None = None,
    names: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Runs ``run_unit`` jobs ``(k, *args)`` on ``workers`` processes of ``executor`` (default:
    local); ``sizes[k]``: the cycles of job k (for the progress bar), ``names[k]`` its name in
    a failure. Returns the summed counts and the throughput."""

    executor = executor or Executor()
    names = names or [f"unit {k}" for k in range(len(jobs))]
    totals = {"cycles": 0, "skipped": 0, "filtered": 0}
    start = time.perf_counter()
    bar = tqdm(total=sum(sizes), unit="cycle", desc="buffer build", disable=not progress)
    results = executor.imap_unordered(_run_unit_star, jobs, workers, names, "buffer build")
    for k, r in results:
        for key in totals:
            totals[key] += r[key]
        bar.update(sizes[k])
    bar.close()
    elapsed = time.perf_counter() - start
    return {
        **totals,
        "units": len(jobs),
        "seconds": elapsed,
        "cycles_per_s": totals["cycles"] / elapsed if elapsed > 0 else 0.0,
        "workers": workers,
        **executor.describe(),
    }


def build_buffer(
    scenario_path: str | Path,
    scenario: ScenarioDoc,
    drives: Sequence[Odometry],
    out: str | Path,
    config: PlaybackConfig,
    workers: int | None = None,
    progress: bool = True,
    theta_star: dict[int, np.ndarray] | None = None,
    drive_names: Sequence[str] | None = None,
    executor: Executor | None = None,
) -> dict[str, Any]:
    """Plays back all drives into the buffer at ``out`` with ``workers`` processes (default: all
    cores) of ``executor`` (default: local; the same buffer on any). Idempotent: complete
    shards are skipped, partial ones resumed.

    ValueError (see :func:`plan_units`; ``drive_names`` name the drives, e.g. their files) for
    bad segment / situation labels, for drives none of whose samples lies in a scenario segment
    (before anything is written) and for a buffer in which every cycle is filtered. More than
    :data:`dse.sim.playback_checks.FILTER_WARN_RATE` of the cycles filtered is a warning in the
    summary's ``"warnings"`` (and the log); ``"filtered_rate"`` is the buffer's share.

    With ``config.demonstrations`` "optimal" / "boltzmann" the drives are expert drives
    (``dse drive --expert``) and every demonstration is the expert's choice from the cycle's own
    set under ``theta_star`` (default :func:`dse.sim.expert.hidden_theta`), which the manifest
    records under ``"expert"`` (``dse evaluate --expert`` scores against it)."""
    workers = workers or os.cpu_count() or 1
    out = Path(out)
    units = plan_units(scenario, drives, config, drive_names)
    if not units:
        raise ValueError(no_units_message(scenario, drives, config.min_future_s))
    extra: dict[str, Any] = {}
    if config.demonstrations != "projected":
        if theta_star is None:
            theta_star = hidden_theta()
        extra["expert"] = {
            "demonstrations": config.demonstrations,
            "theta_star": theta_star_to_json(theta_star),
        }
    elif theta_star is not None:
        raise ValueError(
            "build_buffer(): theta_star is only used with demonstrations 'optimal' or 'boltzmann'"
        )
    manifest = create_or_check_manifest(
        out,
        playback_manifest(
            config,
            scenario=str(Path(scenario_path).resolve()),
            scenario_name=scenario.get("name", ""),
            inputs={
                "scenario_sha256": scenario_digest(scenario),
                "drives_sha256": [drive_digest(odo) for odo in drives],
            },
            **extra,
        ),
        defaults={"playback": PLAYBACK_ADDED_FIELDS},
    )
    # A resumed build uses the truth its first part was built with (the manifest check above
    # refuses another one).
    truth = theta_star_from_manifest(manifest)
    threads, prefetch = worker_threads(workers)
    jobs = [
        (
            k,
            str(scenario_path),
            drives[u.drive_id],
            u,
            str(out),
            config,
            threads,
            None,
            truth,
            prefetch,
        )
        for k, u in enumerate(units)
    ]
    sizes, names = [len(u.samples) for u in units], [u.name for u in units]
    result = run_jobs(jobs, sizes, workers, progress, executor, names)
    manifest = seal(out)
    return {
        **result,
        **filter_check(out, config.filter_distance_m),
        "manifest": manifest.get("code_version"),
    }


# --------------------------------------------------------------------------------------------
