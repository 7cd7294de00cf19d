"""Playback simulation of recorded drives (the paper's Sections V-A and VI-A): every planning
cycle resets the ego to the recorded state, plans the policy set, projects the human's next
horizon into it, and records the cycle in the buffer.

The unit of work is one drive segment (a contiguous run of odometry samples inside one scenario
segment), written as its own shard: units run in parallel processes and a killed build resumes
where each shard's last committed chunk ended.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing as mp
import os
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dse import _core
from dse.buffer import ShardWriter, create_or_check_manifest
from dse.driver import Odometry
from dse.expert import theta_for, theta_star_from_manifest, theta_star_to_json

SPLIT_TEST_EVERY = 3  # per situation, every third course segment is a test segment
PREDICTORS = {
    "constant_velocity": _core.PredictionMode.CONSTANT_VELOCITY,
    "oracle": _core.PredictionMode.ORACLE,
}
#: PlaybackConfig fields added after buffer schema 1 was first written, with the value that
#: older buffers were built with (their manifests lack the field; resuming them still works).
PLAYBACK_ADDED_FIELDS: dict[str, Any] = {
    "predictor": "constant_velocity",
    "demonstrations": "projected",
    "demonstration_beta": 1.0,
    "demonstration_seed": 0,
}
#: How a cycle's demonstration index is chosen (``PlaybackConfig.demonstrations``):
#: "projected": the recorded 5 s future projected into the set (the closest valid policy; the
#: only choice for human drives); "optimal": the expert planner's own choice from the set, the
#: argmax of ``-theta*(situation) . f`` over the valid policies; "boltzmann": a seeded draw from
#: ``p(pi | theta*) ∝ exp(beta * -theta* . f)``, the max-ent model's own assumption.
DEMONSTRATIONS = ("projected", "optimal", "boltzmann")
#: Segment ids of a multi-scenario buffer: drive_id * SEGMENT_ID_STRIDE + the scenario's own id.
SEGMENT_ID_STRIDE = 1000


@dataclass(frozen=True)
class PlaybackConfig:
    """Parameters of a buffer build (all of them land in the buffer's manifest)."""

    policies: int = 4096  # a power of two
    horizon_s: float = 5.0
    dt_s: float = 0.1
    seed: int = 0
    cycle_stride: int = 1  # plan at every k-th odometry sample (10 Hz odometry: 1 = 10 Hz)
    filter_distance_m: float = 1.0  # demonstrations farther than this from every policy are flagged
    min_future_s: float = 5.0  # a cycle needs this much recorded future
    weight_lon: float = 1.0
    weight_lat: float = 1.0
    weight_yaw: float = 1.0
    #: Future of the other road users: "constant_velocity" (default) or "oracle" (recorded).
    predictor: str = "constant_velocity"
    #: One of DEMONSTRATIONS. "optimal" / "boltzmann" need an expert drive (its hidden theta*
    #: lands in the manifest under "expert"): the demonstration is then the expert's choice from
    #: the very set it is stored with, not a projection of its replanned future.
    demonstrations: str = "projected"
    demonstration_beta: float = 1.0  #: "boltzmann": inverse temperature on raw -theta* . f
    demonstration_seed: int = 0  #: "boltzmann": seed of the draws (one stream per cycle)

    def __post_init__(self) -> None:
        if self.demonstrations not in DEMONSTRATIONS:
            raise ValueError(
                f"PlaybackConfig.demonstrations must be one of {list(DEMONSTRATIONS)}, "
                f"got {self.demonstrations!r}"
            )
        beta = self.demonstration_beta
        if not (isinstance(beta, (int, float)) and math.isfinite(beta) and beta > 0):
            raise ValueError(f"PlaybackConfig.demonstration_beta must be positive, got {beta!r}")
        if self.predictor not in PREDICTORS:
            raise ValueError(
                f"PlaybackConfig.predictor must be one of {sorted(PREDICTORS)}, "
                f"got {self.predictor!r}"
            )
        if self.policies < 16 or self.policies & (self.policies - 1):
            raise ValueError(
                f"PlaybackConfig.policies must be a power of two >= 16, got {self.policies}"
            )
        for name in ("horizon_s", "dt_s", "filter_distance_m", "min_future_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"PlaybackConfig.{name} must be positive, got {value!r}")
        if self.cycle_stride < 1:
            raise ValueError(f"PlaybackConfig.cycle_stride must be >= 1, got {self.cycle_stride}")
        if self.min_future_s > self.horizon_s + 1e-9:
            raise ValueError(
                f"PlaybackConfig.min_future_s must be <= horizon_s ({self.horizon_s}), "
                f"got {self.min_future_s}"
            )

    def planner_params(self, threads: int = 1) -> _core.PlannerParams:
        params = _core.PlannerParams()
        params.tree.branching = _core.PolicyTreeParams.branching_for(self.policies)
        params.tree.horizon_s = self.horizon_s
        params.tree.dt_s = self.dt_s
        params.tree.seed = self.seed
        params.prediction = PREDICTORS[self.predictor]
        params.num_threads = threads
        return params

    def demonstration_params(self) -> _core.DemonstrationParams:
        p = _core.DemonstrationParams()
        p.weight_lon, p.weight_lat, p.weight_yaw = self.weight_lon, self.weight_lat, self.weight_yaw
        return p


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


def segment_splits(scenario: dict[str, Any]) -> dict[int, str]:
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


def steering_from_odometry(odo: Odometry, wheelbase_m: float, max_steer: float) -> np.ndarray:
    """Steering angle implied by the recorded yaw rate, atan(L * yaw_rate / v); 0 when slow."""
    yaw = np.unwrap(odo.yaw)
    rate = np.gradient(yaw, odo.t)
    v = np.maximum(odo.v, 1e-3)
    steer = np.arctan(wheelbase_m * rate / v)
    steer[odo.v < 0.5] = 0.0
    return np.clip(steer, -max_steer, max_steer)


@dataclass(frozen=True)
class Unit:
    """One drive segment: the odometry sample indices planned from."""

    drive_id: int
    segment_id: int
    situation: int
    split: str
    samples: tuple[int, ...]


def plan_units(
    scenario: dict[str, Any], drives: Sequence[Odometry], config: PlaybackConfig
) -> list[Unit]:
    """Cuts every drive into units: contiguous runs of one segment, every ``cycle_stride``-th
    sample, keeping only samples with at least ``min_future_s`` of recorded future."""
    splits = segment_splits(scenario)
    units = []
    for drive_id, odo in enumerate(drives):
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


def run_unit(
    scenario_path: str,
    odo: Odometry,
    unit: Unit,
    buffer_dir: str,
    config: PlaybackConfig,
    threads: int = 1,
    attrs: dict[str, Any] | None = None,
    theta_star: dict[int, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Plays back one unit into its shard (resuming a partial shard). Returns counts.
    ``attrs``: extra shard attributes (a multi-scenario buffer records the scenario here).
    ``theta_star``: the expert's hidden weights per situation, needed (only) by
    ``config.demonstrations`` "optimal" and "boltzmann" (see :func:`expert_demonstration`)."""
    if config.demonstrations != "projected" and theta_star is None:
        raise ValueError(
            f"run_unit(): demonstrations={config.demonstrations!r} needs the expert's theta_star"
        )
    writer = ShardWriter(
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
    if writer.complete:
        return {"cycles": 0, "skipped": len(unit.samples), "filtered": 0}
    scenario = _core.Scenario.load(scenario_path)
    params = config.planner_params(threads)
    planner = _core.Planner(scenario, params)
    demo = _core.Demonstration(config.demonstration_params())
    theta0 = np.asarray(_core.default_theta())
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
        try:
            ps = planner.plan(state, theta0, float(t[i]))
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
        if config.demonstrations == "projected":
            filtered = demo_index < 0 or not demo_distance <= config.filter_distance_m
        else:  # an exact choice from the set: only a cycle without a valid policy lacks one
            filtered = demo_index < 0
        t_steps = t[i] + config.dt_s * np.arange(steps + 1)
        inside = t_steps <= zeta[-1, 0] + 1e-9
        human = np.full((steps + 1, 2), np.nan, np.float32)
        human[inside, 0] = np.interp(t_steps[inside], zeta[:, 0], zeta[:, 1])
        human[inside, 1] = np.interp(t_steps[inside], zeta[:, 0], zeta[:, 2])
        filtered_count += int(filtered)
        writer.append(
            {
                "features": features,
                "actions": actions,
                "valid": valid,
                "distance": distance,
                "demo_index": demo_index,
                "demo_distance": demo_distance,
                "filtered": filtered,
                "situation": unit.situation,
                "segment_id": unit.segment_id,
                "drive_id": unit.drive_id,
                "split": split_id,
                "ego_state": state,
                "time_s": t[i],
                "route_s": odo.s[i],
                "status": status,
                "optimal_index": optimal,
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


def _run_unit_star(args: tuple[Any, ...]) -> tuple[int, dict[str, Any]]:
    index, *rest = args
    return index, run_unit(*rest)


def _manifest(config: PlaybackConfig, **extra: Any) -> dict[str, Any]:
    params = config.planner_params()
    return {
        "policies": config.policies,
        "steps": params.tree.num_steps,
        "planner": repr(params),
        "demonstration": repr(config.demonstration_params()),
        "playback": dataclasses.asdict(config),
        "theta0": list(_core.default_theta()),
        "feature_names": list(_core.FEATURE_NAMES),
        **extra,
        "code_version": code_version(),
    }


def _run_jobs(
    jobs: Sequence[tuple[Any, ...]], sizes: Sequence[int], workers: int, progress: bool
) -> dict[str, Any]:
    """Runs ``run_unit`` jobs ``(k, *args)`` in ``workers`` processes; ``sizes[k]``: the cycles
    of job k (for the progress bar). Returns the summed counts and the throughput."""
    from tqdm import tqdm

    totals = {"cycles": 0, "skipped": 0, "filtered": 0}
    start = time.perf_counter()
    bar = tqdm(total=sum(sizes), unit="cycle", desc="buffer build", disable=not progress)
    if workers == 1:
        results: Any = (_run_unit_star(j) for j in jobs)
        for k, r in results:
            for key in totals:
                totals[key] += r[key]
            bar.update(sizes[k])
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(workers) as pool:
            for k, r in pool.imap_unordered(_run_unit_star, jobs):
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
    }


def build_buffer(
    scenario_path: str | Path,
    scenario: dict[str, Any],
    drives: Sequence[Odometry],
    out: str | Path,
    config: PlaybackConfig,
    workers: int | None = None,
    progress: bool = True,
    theta_star: dict[int, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Plays back all drives into the buffer at ``out`` with ``workers`` processes (default: all
    cores). Idempotent: complete shards are skipped, partial ones resumed.

    With ``config.demonstrations`` "optimal" / "boltzmann" the drives are expert drives
    (``dse drive --expert``) and every demonstration is the expert's choice from the cycle's own
    set under ``theta_star`` (default :func:`dse.expert.hidden_theta`), which the manifest
    records under ``"expert"`` (``dse evaluate --expert`` scores against it)."""
    workers = workers or os.cpu_count() or 1
    out = Path(out)
    extra: dict[str, Any] = {}
    if config.demonstrations != "projected":
        if theta_star is None:
            from dse.expert import hidden_theta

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
        _manifest(
            config,
            scenario=str(Path(scenario_path).resolve()),
            scenario_name=scenario.get("name", ""),
            **extra,
        ),
        defaults={"playback": PLAYBACK_ADDED_FIELDS},
    )
    # A resumed build uses the truth its first part was built with (the manifest check above
    # refuses another one).
    truth = theta_star_from_manifest(manifest)
    units = plan_units(scenario, drives, config)
    threads = max(1, (os.cpu_count() or 1) // workers)
    jobs = [
        (k, str(scenario_path), drives[u.drive_id], u, str(out), config, threads, None, truth)
        for k, u in enumerate(units)
    ]
    result = _run_jobs(jobs, [len(u.samples) for u in units], workers, progress)
    return {**result, "manifest": manifest.get("code_version")}


# --------------------------------------------------------------------------------------------
# Many scenarios: imported recordings (one scenario + one odometry per recorded vehicle)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DriveSource:
    """One recorded drive with its own scenario, as ``dse import commonroad`` writes them:
    ``scenario`` (JSON) and ``odometry`` (CSV) paths; ``name`` identifies it in the buffer
    (``<folder>/<file stem>/<obstacle id>``); ``group`` is the recording it belongs to (the
    CommonRoad file: the unit of the split and of ``max_cycles_per_group``)."""

    scenario: str
    odometry: str
    name: str
    group: str


def find_drive_sources(paths: Sequence[str | Path]) -> list[DriveSource]:
    """Drive sources from import output folders (every ``*.json`` below with a ``*.csv`` of the
    same stem beside it) or from scenario JSON files (CSV beside), sorted by name. Raises
    ValueError naming the path when a path does not exist or a folder holds no pair."""
    found: dict[str, DriveSource] = {}
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            pairs = [j for j in sorted(p.rglob("*.json")) if j.with_suffix(".csv").is_file()]
            if not pairs:
                raise ValueError(
                    f"find_drive_sources(): {p} holds no scenario JSON + odometry CSV pair "
                    "(run `dse import commonroad ... --out DIR` first)"
                )
            base = p
        elif p.is_file() and p.suffix == ".json":
            if not p.with_suffix(".csv").is_file():
                raise ValueError(
                    f"find_drive_sources(): {p} has no odometry "
                    f"{p.with_suffix('.csv').name} beside it"
                )
            pairs, base = [p], p.parent.parent.parent
        else:
            raise ValueError(f"find_drive_sources(): {p} is neither a folder nor a scenario JSON")
        for j in pairs:
            try:
                rel = j.relative_to(base)
            except ValueError:
                rel = Path(j.name)
            name = str(rel.with_suffix(""))
            found[name] = DriveSource(
                scenario=str(j.resolve()),
                odometry=str(j.with_suffix(".csv").resolve()),
                name=name,
                group=str(rel.parent) if str(rel.parent) != "." else j.parent.name,
            )
    return [found[k] for k in sorted(found)]


@dataclass(frozen=True)
class SelectionConfig:
    """Which drives of many enter a multi-scenario buffer (recorded in its manifest)."""

    min_track_s: float = 5.0  #: Drives shorter than this are skipped (counted ``too_short``).
    #: At most this many cycles per group (recording); whole drives are kept, in a seeded random
    #: order, until the next one would pass the cap (``over_cap``). 0: no cap.
    max_cycles_per_group: int = 0
    seed: int = 0  #: Order of the drives tried against the cap.

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_track_s) and self.min_track_s >= 0):
            raise ValueError(f"SelectionConfig.min_track_s must be >= 0, got {self.min_track_s!r}")
        if self.max_cycles_per_group < 0:
            raise ValueError(
                "SelectionConfig.max_cycles_per_group must be >= 0, "
                f"got {self.max_cycles_per_group}"
            )


def _group_seed(seed: int, group: str) -> int:
    return (seed * 1_000_003 + sum((i + 1) * ord(c) for i, c in enumerate(group))) % 2**32


def build_multi_buffer(
    sources: Sequence[DriveSource],
    out: str | Path,
    config: PlaybackConfig,
    selection: SelectionConfig | None = None,
    workers: int | None = None,
    progress: bool = True,
    report: Any = None,
    situation_names: dict[int, str] | None = None,
) -> dict[str, Any]:
    """Plays back many drives, each in its own scenario, into ONE buffer at ``out``.

    Drive ids are unique across scenarios (their order in the sorted ``sources`` after the
    selection); segment ids are ``drive_id * SEGMENT_ID_STRIDE + the scenario's segment id``,
    unique too. The manifest lists every drive under ``"scenarios"`` (drive id, name, group,
    scenario, odometry, split); every shard carries ``scenario``, ``source`` (the name),
    ``group`` and ``local_segment_id``. Splits come from the scenarios' segments (the import
    splits by file); ``situation_names`` (e.g. the import's kinematic labels) go into the
    manifest and name the situations in ``Buffer.info``. A source that cannot be read is
    skipped with a message (``report``: a callable taking it, default: ignored; all of them are
    in the summary's ``skipped``) and the batch goes on; short drives and drives over the
    per-group cap are counted. Idempotent and resumable like :func:`build_buffer`; resuming
    with another selection is refused."""
    from dse.scenarios import read_scenario

    if config.demonstrations != "projected":
        raise ValueError(
            "build_multi_buffer(): recorded drives have no hidden theta*; demonstrations must be "
            f"'projected', got {config.demonstrations!r}"
        )
    selection = selection or SelectionConfig()
    workers = workers or os.cpu_count() or 1
    out = Path(out)
    emit = report or (lambda message: None)
    skipped: list[dict[str, Any]] = []
    counts: dict[str, int] = {}

    def skip(src: DriveSource, reason: str, message: str) -> None:
        counts[reason] = counts.get(reason, 0) + 1
        skipped.append({"name": src.name, "reason": reason, "message": message})
        if reason not in ("too_short", "over_cap", "no_cycles"):
            emit(message)

    loaded: list[tuple[DriveSource, dict[str, Any], Odometry, int]] = []
    for src in sorted(sources, key=lambda s: s.name):
        try:
            scenario = read_scenario(src.scenario)
            odo = Odometry.from_csv(src.odometry)
        except (ValueError, OSError, KeyError) as err:
            skip(src, "bad_input", f"{src.name}: cannot be read: {err}")
            continue
        if odo.duration_s < selection.min_track_s:
            skip(
                src,
                "too_short",
                f"{src.name}: track of {odo.duration_s:.1f} s is shorter than "
                f"min_track_s = {selection.min_track_s} s",
            )
            continue
        n_cycles = sum(len(u.samples) for u in plan_units(scenario, [odo], config))
        if n_cycles == 0:
            skip(src, "no_cycles", f"{src.name}: no cycle with {config.min_future_s} s of future")
            continue
        loaded.append((src, scenario, odo, n_cycles))
    if selection.max_cycles_per_group:
        by_group: dict[str, list[int]] = {}
        for k, (src, *_rest) in enumerate(loaded):
            by_group.setdefault(src.group, []).append(k)
        keep: set[int] = set()
        for group, members in by_group.items():
            order = np.random.default_rng(_group_seed(selection.seed, group)).permutation(members)
            total = 0
            for k in order:
                n = loaded[int(k)][3]
                if total + n <= selection.max_cycles_per_group or total == 0:
                    keep.add(int(k))
                    total += n
                else:
                    skip(loaded[int(k)][0], "over_cap", f"{loaded[int(k)][0].name}: over the cap")
        loaded = [x for k, x in enumerate(loaded) if k in keep]
    if len(loaded) > np.iinfo(np.int16).max:
        raise ValueError(
            f"build_multi_buffer(): {len(loaded)} drives exceed the buffer's int16 drive ids; "
            "lower max_cycles_per_group or split the sources"
        )
    drives_table = []
    units: list[Unit] = []
    jobs: list[tuple[Any, ...]] = []
    threads = max(1, (os.cpu_count() or 1) // workers)
    for drive_id, (src, scenario, odo, _n) in enumerate(loaded):
        drive_units = plan_units(scenario, [odo], config)
        drives_table.append(
            {
                "drive_id": drive_id,
                "name": src.name,
                "group": src.group,
                "scenario": src.scenario,
                "odometry": src.odometry,
                "split": scenario.get("split", ""),
                "scenario_name": scenario.get("name", ""),
                "cycles": sum(len(u.samples) for u in drive_units),
            }
        )
        for u in drive_units:
            if u.segment_id >= SEGMENT_ID_STRIDE:
                raise ValueError(
                    f"build_multi_buffer(): {src.name}: segment id {u.segment_id} must be below "
                    f"{SEGMENT_ID_STRIDE}"
                )
            unit = dataclasses.replace(
                u, drive_id=drive_id, segment_id=drive_id * SEGMENT_ID_STRIDE + u.segment_id
            )
            attrs = {
                "scenario": src.scenario,
                "source": src.name,
                "group": src.group,
                "local_segment_id": u.segment_id,
            }
            jobs.append((len(units), src.scenario, odo, unit, str(out), config, threads, attrs))
            units.append(unit)
    manifest = create_or_check_manifest(
        out,
        _manifest(
            config,
            scenarios=drives_table,
            selection=dataclasses.asdict(selection),
            **(
                {"situation_names": {str(k): v for k, v in situation_names.items()}}
                if situation_names
                else {}
            ),
        ),
        defaults={"playback": PLAYBACK_ADDED_FIELDS},
    )
    result = _run_jobs(jobs, [len(u.samples) for u in units], workers, progress)
    return {
        **result,
        "drives": len(loaded),
        "sources": len(sources),
        "skipped_counts": counts,
        "skipped": skipped,
        "manifest": manifest.get("code_version"),
    }
