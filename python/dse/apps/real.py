"""``dse real``: the real-driving pipeline on CommonRoad recordings (NGSIM), one command.

1. import the CommonRoad files (:func:`dse.importers.commonroad.import_commonroad`: one scenario
   JSON and one odometry CSV per recorded vehicle, kinematic situation labels, split by file);
2. play every imported drive back into ONE multi-scenario buffer
   (:func:`dse.sim.multi_playback.build_multi_buffer`);
3. train every inverse-RL method on the training files' cycles (:func:`dse.irl.train.train`),
   and the direct-search baseline (:func:`dse.irl.direct_search.train_direct_search`);
4. evaluate each on the held-out files beside theta0, uniform, floor and direct search
   (:func:`dse.eval.open_loop.evaluate_run`);
5. drive the held-out drives closed loop among their recorded traffic with theta0 and every run
   (:func:`dse.eval.traffic_loop.evaluate_traffic`, ``OUT/closed_loop/``);
6. write the report's real-data section (:func:`dse.report.real.write_real_report`).

Layout of ``OUT`` (every stage resumes: a finished stage is reused, a killed one goes on)::

    OUT/config.json          the resolved RealConfig
    OUT/import/              dse import commonroad output (summary.json, import_config.json)
    OUT/buffer/              the multi-scenario buffer (build_config.json beside the manifest)
    OUT/runs/<method>/       one training run per method, with evaluation/
    OUT/closed_loop/         the closed loop among recorded traffic (summary.json, closed_loop.csv)
    OUT/real_summary.json    stage timings and counts
    OUT/report.md            the real-data section (plots in OUT/report_files/)

Defaults are sized for a 2-core machine (about 10 minutes, see docs/commonroad-import.md):
512 policies per cycle, a 3 s horizon, every 5th sample, at most 400 cycles per recording and
8 epochs per method; each is an option.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from dse.apps.traffic_loop import run_traffic
from dse.eval.baselines import DirectSearchCache
from dse.eval.closed_loop import CLOSED_LOOP_DIR
from dse.eval.open_loop import EvaluateConfig, evaluate_run
from dse.eval.traffic_loop import TrafficLoopConfig
from dse.importers.commonroad import ImportConfig, import_commonroad
from dse.irl.direct_search import DirectSearchConfig, train_direct_search
from dse.irl.registry import DIRECT_SEARCH, TRAINABLE
from dse.irl.train import TrainConfig, train
from dse.report.real import write_real_report
from dse.sim.multi_playback import SelectionConfig, build_multi_buffer, find_drive_sources
from dse.sim.playback import PREDICTORS, PlaybackConfig
from dse.util.config import load_config, to_jsonable, write_config
from dse.util.workers import Executor

__all__ = [
    "DEFAULT_DATA",
    "DEFAULT_FOLDERS",
    "RealConfig",
    "config_from_args",
    "run_real",
]

DEFAULT_DATA = Path("../shared/data/ngsim-commonroad")
#: Lankershim-2 and Peachtree for the urban situations, US-101 for lane following (issue 6).
#: Lankershim-1 (median track 1.6 s) adds almost nothing; with-traffic-lights/ repeats files.
#: Every folder of shared/data that adds drives: lankershim-1 (short tracks, still 138 of 4 s
#: or more) and with-traffic-lights (the only maps with lights and stop lines) included.
DEFAULT_FOLDERS = ("lankershim-1", "lankershim-2", "peachtree", "us101", "with-traffic-lights")


@dataclass(frozen=True)
class RealConfig:
    """What ``dse real`` runs. Loadable from TOML (``--config``), overridable by flags."""

    data: Path = DEFAULT_DATA  #: Folder of CommonRoad files (or of folders of them).
    out: Path = Path("runs/real")
    #: Sub-folders of ``data`` to import; empty: ``data`` itself (every file below it).
    folders: tuple[str, ...] = DEFAULT_FOLDERS
    #: Policies per buffered cycle (a power of two). 2048: at 3 s it filters 32 % of the moving
    #: training cycles against 40 % at 512 (benchmarks/filter_rate.py, docs/commonroad-import.md).
    policies: int = 2048
    #: Planning horizon (s). 3 s, not the paper's 5 s: at 2048 policies 32 % of the moving
    #: training cycles are filtered at 3 s, 49 % at 4 s and 63 % at 5 s (benchmarks/filter_rate.py).
    horizon_s: float = 3.0
    min_track_s: float = 4.0  #: Shorter recorded tracks are skipped (import and buffer).
    cycle_stride: int = 5  #: Plan at every k-th 10 Hz sample.
    #: The policy set's acceleration sampling (PlaybackConfig): a control point spans +- 4
    #: m/s^3 x its segment around its parent's acceleration (the planner's default 2), spaced
    #: uniformly (its default 2 crowds them near the parent's). NGSIM drivers change speed
    #: harder than the default set reaches: of 358 moving training cycles (P = 2048, 3 s) the
    #: default set filters 32 %, this one 23 % (median distance 0.58 -> 0.47 m;
    #: benchmarks/filter_rate.py --horizons 3 --policies 2048 --sampling 2:2 4:2 4:1 3:1).
    sample_jerk_mps3: float = 4.0
    accel_concentration: float = 1.0
    max_cycles_per_file: int = 400  #: Cap per recording (whole drives kept); 0: no cap.
    #: Other road users' future (PlaybackConfig.predictor): or "constant_acceleration", "oracle".
    predictor: str = "constant_velocity"
    epochs: int = 8  #: Per method (EM iterations for pilirl).
    #: Share of the training files held out to select each method's kept epoch (TrainConfig);
    #: 0: fit every training file and keep the last epoch.
    validation: float = 0.2
    #: Then retrain each method on every training file for the selected number of epochs.
    refit: bool = True
    methods: tuple[str, ...] = TRAINABLE  #: The learned methods and the direct-search baseline.
    subset: int = 256  #: pidirl: K input policies (<= policies).
    #: Processes of the import, the buffer build and the closed loop; 0: all cores.
    workers: int = 0
    #: Where the import's files, the buffer build's shards and the closed loop's drives run:
    #: "local" processes or "ray" tasks (the same results).
    executor: str = "local"
    ray_address: str = ""  #: The Ray cluster to join; "": start a local Ray.
    threads: int = 2  #: torch threads for training and evaluation.
    pictures: int = 4  #: Real test cycles drawn in the report.
    #: Closed loop among recorded traffic (dse.eval.traffic_loop) over at most this many
    #: held-out drives, round-robin over the recordings; 0: every held-out drive; -1: skip it.
    closed_loop_drives: int = 100
    seed: int = 0
    progress: bool = True

    def __post_init__(self) -> None:
        if self.policies < 16 or self.policies & (self.policies - 1):
            raise ValueError(
                f"RealConfig.policies must be a power of two >= 16, got {self.policies}"
            )
        for name in ("horizon_s", "min_track_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise ValueError(f"RealConfig.{name} must be positive, got {value!r}")
        if self.min_track_s < self.horizon_s:
            raise ValueError(
                f"RealConfig.min_track_s must be >= horizon_s ({self.horizon_s}): a shorter "
                f"track has no cycle with a full horizon of future, got {self.min_track_s}"
            )
        for name in ("cycle_stride", "epochs", "subset", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"RealConfig.{name} must be >= 1, got {getattr(self, name)}")
        try:  # before the import's minute, not after it
            PlaybackConfig(
                sample_jerk_mps3=self.sample_jerk_mps3, accel_concentration=self.accel_concentration
            )
        except ValueError as e:
            raise ValueError(f"RealConfig: {e}") from None
        if self.closed_loop_drives < -1:
            raise ValueError(
                "RealConfig.closed_loop_drives must be >= -1 (-1: no closed loop), got "
                f"{self.closed_loop_drives}"
            )
        for name in ("max_cycles_per_file", "workers", "pictures"):
            if getattr(self, name) < 0:
                raise ValueError(f"RealConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.subset > self.policies:
            raise ValueError(
                f"RealConfig.subset must be <= policies ({self.policies}), got {self.subset}"
            )
        self.build_executor()  # refuses a bad executor / address
        bad = [m for m in self.methods if m not in TRAINABLE]
        if bad or not self.methods:
            raise ValueError(f"RealConfig.methods must be among {list(TRAINABLE)}, got {bad}")
        if self.predictor not in PREDICTORS:
            raise ValueError(
                f"RealConfig.predictor must be one of {sorted(PREDICTORS)}, got {self.predictor!r}"
            )

    def build_executor(self) -> Executor:
        """The engine of the import, buffer build and closed loop (``executor``,
        ``ray_address``)."""
        return Executor.of(self.executor, self.ray_address, "RealConfig")

    def source_paths(self) -> list[Path]:
        """The folders (or files) to import; raises FileNotFoundError naming a missing one."""
        data = Path(self.data)
        if not data.exists():
            raise FileNotFoundError(
                f"dse real: {data} does not exist (the NGSIM CommonRoad files live in "
                "../shared/data/ngsim-commonroad; pass --data)"
            )
        paths = [data / f for f in self.folders] if self.folders else [data]
        missing = [str(p) for p in paths if not p.exists()]
        if missing:
            raise FileNotFoundError(f"dse real: {missing} do not exist")
        return paths


def _log(message: str) -> None:
    print(f"dse real: {message}", file=sys.stderr, flush=True)


def _import(config: RealConfig) -> dict[str, Any]:
    """Imports the files, or reuses ``OUT/import`` when it was made with the same options."""

    out = Path(config.out) / "import"
    import_config = ImportConfig(min_track_s=config.min_track_s, label_horizon_s=config.horizon_s)
    files = [str(p) for p in config.source_paths()]
    wanted = {"config": to_jsonable(import_config), "command": "import commonroad", "files": files}
    cfg_path, summary_path = out / "import_config.json", out / "summary.json"
    if cfg_path.exists() and summary_path.exists():
        if json.loads(cfg_path.read_text()) == wanted:
            _log(f"import: reusing {out}")
            return dict(json.loads(summary_path.read_text()))
    write_config(
        import_config, out, name="import_config.json", command="import commonroad", files=files
    )
    summary = import_commonroad(
        files,
        out,
        import_config,
        progress=config.progress,
        report=lambda skip: tqdm.write(skip.message, file=sys.stderr),
        workers=config.workers,
        executor=config.build_executor(),
    )
    return summary.to_dict()


def _build(config: RealConfig) -> dict[str, Any]:
    out = Path(config.out)
    playback = PlaybackConfig(
        policies=config.policies,
        horizon_s=config.horizon_s,
        min_future_s=config.horizon_s,
        cycle_stride=config.cycle_stride,
        seed=config.seed,
        predictor=config.predictor,
        sample_jerk_mps3=config.sample_jerk_mps3,
        accel_concentration=config.accel_concentration,
    )
    selection = SelectionConfig(
        min_track_s=config.min_track_s,
        max_cycles_per_group=config.max_cycles_per_file,
        seed=config.seed,
    )
    summary = build_multi_buffer(
        find_drive_sources([out / "import"]),
        out / "buffer",
        playback,
        selection,
        workers=config.workers or None,
        progress=config.progress,
        report=lambda message: tqdm.write(message, file=sys.stderr),
        executor=config.build_executor(),
    )
    write_config(
        playback,
        out / "buffer",
        name="build_config.json",
        command="buffer build --imported",
        imported=[str(out / "import")],
        selection=selection,
        summary={k: v for k, v in summary.items() if k != "skipped"},
    )
    return summary


def _train(config: RealConfig, method: str, run: Path) -> dict[str, Any]:
    """Trains (or resumes) ``method`` into ``run``; returns its last metrics row (and, for a
    learned method, ``kept_epoch``: the epoch its model is from and what selected it)."""
    buffer = Path(config.out) / "buffer"
    if method == DIRECT_SEARCH:
        _log(f"training {method}")
        ds = DirectSearchConfig(seed=config.seed, threads=config.threads, progress=config.progress)
        result = train_direct_search(buffer, ds, run, resume=True)
        return {"train_optimal_distance": result.train_optimal_distance}
    train_config = TrainConfig(
        method=method,
        epochs=config.epochs,
        seed=config.seed,
        threads=config.threads,
        subset=config.subset,
        progress=config.progress,
        validation=config.validation,
        refit=config.refit and config.validation > 0,
    )
    _log(f"training {method} ({config.epochs} epochs)")
    trained = train(buffer, train_config, run, resume=True)
    kept = {k: trained.selection.get(k) for k in ("epoch", "selected_by", "best_value")}
    return {**trained.metrics[-1], "kept_epoch": kept}


def _train_and_evaluate(config: RealConfig) -> dict[str, Any]:
    out = Path(config.out)
    results: dict[str, Any] = {}
    eval_config = EvaluateConfig(threads=config.threads, progress=config.progress)
    cache = DirectSearchCache(eval_config.direct_search_config())
    # The direct-search run first: the other evaluations take their baseline from it.
    for method in sorted(config.methods, key=lambda m: m != DIRECT_SEARCH):
        run = out / "runs" / method
        t0 = time.perf_counter()
        last = _train(config, method, run)
        cache.add_run(run)
        t1 = time.perf_counter()
        # A resume reads back the evaluations whose inputs are unchanged (inputs.sha256).
        summary = evaluate_run(run, eval_config, cache, reuse=True)
        t2 = time.perf_counter()
        results[method] = {
            "train_s": round(t1 - t0, 2),
            "evaluate_s": round(t2 - t1, 2),
            "evaluation_reused": bool(summary.get("reused")),
            "test_ed": summary["ed"]["mean"],
            "test_optimal_distance": summary["optimal_distance"]["mean"],
            "kept_epoch": last.pop("kept_epoch", None),
            "last_epoch": last,
        }
        _log(
            f"{method}: test ED {summary['ed']['mean']:.3f} m, optimal-policy distance "
            f"{summary['optimal_distance']['mean']:.3f} m"
            + (" (evaluation reused: its inputs are unchanged)" if summary.get("reused") else "")
        )
    return results


def _closed_loop(config: RealConfig) -> dict[str, Any]:
    """The closed-loop stage over the held-out drives with every trained run (resumes from the
    drives it finished); returns its targets and per-method summary."""
    out = Path(config.out)
    _log(f"closed loop among recorded traffic into {out / CLOSED_LOOP_DIR}")
    traffic = TrafficLoopConfig(
        max_drives=config.closed_loop_drives,
        workers=config.workers,
        seed=config.seed,
        progress=config.progress,
        executor=config.executor,
        ray_address=config.ray_address,
    )
    summary = run_traffic([out / "import"], [out / "runs"], out / CLOSED_LOOP_DIR, traffic)
    keys = (
        "drives",
        "completed_pct",
        "at_fault_collision_drives_pct",
        "ade_m",
        "ade_ratio_to_theta0",
    )
    return {
        "targets": summary.get("targets"),
        "methods": {m: {k: e.get(k) for k in keys} for m, e in summary["methods"].items()},
    }


def run_real(config: RealConfig) -> dict[str, Any]:
    """Runs the whole pipeline (see the module docstring); returns ``OUT/real_summary.json``."""

    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    config.source_paths()
    write_config(config, out, command="real")
    timings: dict[str, float] = {}
    start = time.perf_counter()

    t0 = time.perf_counter()
    _log(f"importing {config.source_paths()} into {out / 'import'}")
    imported = _import(config)
    timings["import_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    _log(f"playing the imported drives back into {out / 'buffer'}")
    build = _build(config)
    timings["buffer_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    methods = _train_and_evaluate(config)
    timings["train_evaluate_s"] = time.perf_counter() - t0

    closed: dict[str, Any] | None = None
    if config.closed_loop_drives >= 0:
        t0 = time.perf_counter()
        closed = _closed_loop(config)
        timings["closed_loop_s"] = time.perf_counter() - t0

    summary: dict[str, Any] = {
        "import": {
            k: imported.get(k)
            for k in (
                "files",
                "imported_files",
                "tracks",
                "seconds",
                "files_per_s",
                "situations_cycles_at_horizon",
                "skipped_counts",
            )
        },
        "buffer": {k: v for k, v in build.items() if k != "skipped"},
        "methods": methods,
        "closed_loop": closed,
        "timings": timings,
    }
    (out / "real_summary.json").write_text(json.dumps(to_jsonable(summary), indent=2) + "\n")
    t0 = time.perf_counter()
    report = write_real_report(out)
    timings["report_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - start
    summary["report"] = str(report)
    (out / "real_summary.json").write_text(json.dumps(to_jsonable(summary), indent=2) + "\n")
    _log(f"done in {timings['total_s']:.0f} s; report {report}")
    return summary


def config_from_args(args: Any) -> RealConfig:
    """The RealConfig of ``dse real``'s arguments (TOML file, then flags)."""
    given = {
        "data": getattr(args, "data", None),
        "out": getattr(args, "out", None),
        "folders": tuple(args.folders) if getattr(args, "folders", None) is not None else None,
        "policies": getattr(args, "policies", None),
        "horizon_s": getattr(args, "horizon_s", None),
        "min_track_s": getattr(args, "min_track_s", None),
        "cycle_stride": getattr(args, "stride", None),
        "sample_jerk_mps3": getattr(args, "sample_jerk", None),
        "accel_concentration": getattr(args, "accel_concentration", None),
        "max_cycles_per_file": getattr(args, "max_cycles_per_file", None),
        "predictor": getattr(args, "predictor", None),
        "epochs": getattr(args, "epochs", None),
        "methods": tuple(args.methods) if getattr(args, "methods", None) is not None else None,
        "workers": getattr(args, "workers", None),
        "executor": getattr(args, "executor", None),
        "ray_address": getattr(args, "ray_address", None),
        "closed_loop_drives": getattr(args, "closed_loop_drives", None),
        "progress": False if getattr(args, "no_progress", False) else None,
    }
    config = load_config(RealConfig, getattr(args, "config", None), **given)
    # TOML gives lists; the dataclass holds tuples.
    return RealConfig(
        **{
            **{k: getattr(config, k) for k in RealConfig.__dataclass_fields__},
            "folders": tuple(config.folders),
            "methods": tuple(config.methods),
        }
    )
