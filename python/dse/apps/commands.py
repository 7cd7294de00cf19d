"""The ``dse`` sub-commands: each ``cmd_<name>(args)`` runs one command from its parsed
arguments (:mod:`dse.apps.cli` parses them) and returns the exit status. Every command that
writes outputs also writes its resolved configuration beside them."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tqdm import tqdm

from dse.apps.closed_loop import main_closed_loop
from dse.apps.demo import DemoConfig, run_demo
from dse.apps.real import config_from_args, run_real
from dse.apps.traffic_loop import run_traffic
from dse.data.buffer import Buffer
from dse.data.buffer_verify import verify_buffer
from dse.data.odometry import Odometry
from dse.data.scenario import read_scenario, write_scenario
from dse.eval.baselines import DirectSearchCache
from dse.eval.closed_loop import ClosedLoopConfig
from dse.eval.open_loop import EvaluateConfig, evaluate_run
from dse.eval.traffic_loop import TrafficLoopConfig
from dse.importers.commonroad import ImportConfig, import_commonroad
from dse.irl.direct_search import DirectSearchConfig, train_direct_search
from dse.irl.export import ExportConfig, export_run
from dse.irl.registry import DIRECT_SEARCH
from dse.irl.train import TrainConfig, saved_config, train
from dse.report.synthetic import ReportConfig, write_report
from dse.sim.course import generate_course
from dse.sim.course_params import CourseParams
from dse.sim.driver import DriverStyle, drive
from dse.sim.expert import drive_expert
from dse.sim.multi_playback import SelectionConfig, build_multi_buffer, find_drive_sources
from dse.sim.playback import PlaybackConfig, build_buffer
from dse.util.config import load_config, write_config
from dse.viz.buffer_cycle import plot_buffer_cycle
from dse.viz.course import plot_course

__all__ = [
    "cmd_buffer_build",
    "cmd_buffer_info",
    "cmd_buffer_show",
    "cmd_demo",
    "cmd_drive",
    "cmd_evaluate",
    "cmd_export",
    "cmd_import_commonroad",
    "cmd_real",
    "cmd_report",
    "cmd_scenario_generate",
    "cmd_train",
]


def cmd_demo(args: argparse.Namespace) -> int:
    run_demo(DemoConfig.from_args(args))
    return 0


def cmd_scenario_generate(args: argparse.Namespace) -> int:
    params = CourseParams(seed=args.seed)
    course = generate_course(params)
    out = Path(args.out)
    write_scenario(course, out)
    plot_course(course, out.with_suffix(".png"))
    write_config(params, out.parent, name=out.stem + ".config.json", command="scenario generate")
    print(f"wrote {out} ({len(course['lanes'])} lanes, {len(course['segments'])} segments)")
    return 0


def cmd_drive(args: argparse.Namespace) -> int:
    scenario = read_scenario(args.scenario)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if args.expert:
        odo = drive_expert(
            scenario, str(args.scenario), beta=args.beta, seed=args.seed, policies=args.policies
        )
    else:
        style = {"calm": DriverStyle.calm, "sporty": DriverStyle.sporty}[args.style]()
        odo = drive(scenario, style, seed=args.seed)
    odo.to_csv(out)
    plot_course(scenario, out.with_suffix(".png"), odometry=odo)
    write_config(
        {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "func"},
        out.parent,
        name=out.stem + ".config.json",
        command="drive",
    )
    print(
        f"wrote {out}: {len(odo.t)} samples, {odo.t[-1]:.1f} s, mean speed {odo.v.mean():.1f} m/s"
    )
    return 0


def _check_out_dir(out: str | Path) -> None:
    """ValueError when the buffer's output folder ``out`` (or a folder above it) is a file."""
    p = Path(out)
    for q in (p, *p.parents):
        if q.exists():
            if not q.is_dir():
                raise ValueError(
                    f"--out {p} must be a folder (new or a buffer to resume), but {q} is a file"
                )
            break


def cmd_buffer_build(args: argparse.Namespace) -> int:
    options = {"horizon_s": args.horizon_s, "cycle_stride": args.stride}
    config = PlaybackConfig(
        policies=args.policies,
        seed=args.seed,
        predictor=args.predictor,
        demonstrations=args.expert_demonstrations,
        demonstration_beta=args.expert_beta,
        demonstration_seed=args.expert_seed,
        **{k: v for k, v in options.items() if v is not None},
        **({"min_future_s": args.horizon_s} if args.horizon_s is not None else {}),
    )
    if args.imported:
        return _buffer_build_imported(args, config)
    if args.scenario is None or not args.drives:
        raise ValueError("buffer build needs SCENARIO and --drives, or --imported DIR...")
    scenario = read_scenario(args.scenario)
    drives = [Odometry.from_csv(p, require_labels=True) for p in args.drives]
    _check_out_dir(args.out)
    summary = build_buffer(
        args.scenario,
        scenario,
        drives,
        args.out,
        config,
        workers=args.workers,
        drive_names=[str(p) for p in args.drives],
    )
    for warning in summary["warnings"]:
        print(f"dse buffer: warning: {warning}", file=sys.stderr)
    write_config(
        config,
        Path(args.out),
        name="build_config.json",
        scenario=str(args.scenario),
        drives=[str(p) for p in args.drives],
        workers=args.workers,
        summary=summary,
    )
    print(json.dumps(summary, indent=2))
    return 0


def _buffer_build_imported(args: argparse.Namespace, config: PlaybackConfig) -> int:
    selection = SelectionConfig(
        min_track_s=args.min_track_s if args.min_track_s is not None else config.min_future_s,
        max_cycles_per_group=args.max_cycles_per_file,
        seed=args.seed,
    )
    sources = find_drive_sources(args.imported)
    _check_out_dir(args.out)
    summary = build_multi_buffer(
        sources,
        args.out,
        config,
        selection,
        workers=args.workers,
        report=lambda message: tqdm.write(message, file=sys.stderr),
    )
    write_config(
        config,
        Path(args.out),
        name="build_config.json",
        imported=[str(p) for p in args.imported],
        selection=selection,
        workers=args.workers,
        summary={k: v for k, v in summary.items() if k != "skipped"},
    )
    print(json.dumps({k: v for k, v in summary.items() if k != "skipped"}, indent=2))
    return 0


def cmd_buffer_info(args: argparse.Namespace) -> int:
    print(json.dumps(Buffer(args.buffer).info(), indent=2))
    return 0


def cmd_buffer_verify(args: argparse.Namespace) -> int:
    result = verify_buffer(args.buffer, report=lambda line: print(line, file=sys.stderr))
    print(json.dumps(result, indent=2))
    if result["damaged"]:
        print(
            f"{args.buffer}: {len(result['damaged'])} of {result['shards']} shards damaged",
            file=sys.stderr,
        )
        return 1
    return 0


def cmd_buffer_show(args: argparse.Namespace) -> int:
    path = plot_buffer_cycle(args.buffer, args.cycle, args.out)
    print(f"wrote {path}")
    return 0


def cmd_import_commonroad(args: argparse.Namespace) -> int:
    config = load_config(
        ImportConfig,
        args.config,
        min_track_s=args.min_track_s,
        label_horizon_s=args.label_horizon_s,
        turn_threshold_deg=args.turn_threshold_deg,
        stop_speed_mps=args.stop_speed_mps,
        test_every=args.test_every,
    )
    out = Path(args.out)
    write_config(
        config,
        out,
        name="import_config.json",
        command="import commonroad",
        files=[str(p) for p in args.files],
    )
    summary = import_commonroad(
        args.files,
        out,
        config,
        progress=True,
        report=lambda skip: tqdm.write(skip.message, file=sys.stderr),
    )
    d = summary.to_dict()
    brief = {
        k: d[k]
        for k in (
            "files",
            "imported_files",
            "tracks",
            "seconds",
            "situations_cycles_at_horizon",
            "skipped_counts",
        )
    }
    print(json.dumps(brief, indent=2))
    print(f"wrote {out / 'summary.json'} and {out / 'import_config.json'}")
    return 0


def _train_direct_search(args: argparse.Namespace) -> int:
    """``dse train --method direct-search``: its own options (TOML file, then flags)."""
    saved = Path(args.out) / "config.json"
    fields = DirectSearchConfig.__dataclass_fields__
    base = (
        {k: v for k, v in json.loads(saved.read_text())["config"].items() if k in fields}
        if args.resume and saved.exists()
        else {}
    )
    given = {
        "budget": args.budget,
        "popsize": args.popsize,
        "sigma0": args.sigma0,
        "seed": args.seed,
        "threads": args.threads,
        "progress": False if args.no_progress else None,
    }
    overrides = {**base, **{k: v for k, v in given.items() if v is not None}}
    config = load_config(DirectSearchConfig, args.config, **overrides)
    result = train_direct_search(args.buffer, config, args.out, resume=args.resume)
    brief = {k: v for k, v in result.to_json().items() if k not in ("config", "theta0")}
    print(json.dumps({"run": str(args.out), **brief}, indent=2))
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    if args.method == DIRECT_SEARCH:
        return _train_direct_search(args)
    only = [f"--{k}" for k in ("budget", "popsize", "sigma0") if getattr(args, k) is not None]
    if only:
        raise ValueError(f"{', '.join(only)} only apply to --method {DIRECT_SEARCH}")
    given = {
        "method": args.method,
        "epochs": args.epochs,
        "batch_size": args.batch_size,
        "lr": args.lr,
        "weight_decay": args.weight_decay,
        "lr_schedule": args.lr_schedule,
        "validation": args.validation,
        "select": args.select,
        "patience": args.patience,
        "refit": True if args.refit else None,
        "seed": args.seed,
        "clusters": args.clusters,
        "online_rule": args.online_rule,
        "subset": args.subset,
        "subset_rule": args.subset_rule,
        "kernel": args.kernel,
        "history": args.history,
        "threads": args.threads,
        "tensorboard": True if args.tensorboard else None,
        "progress": False if args.no_progress else None,
    }
    # A resumed run starts from its own resolved config; options given now override it.
    base = saved_config(args.out) if args.resume else {}
    overrides = {**base, **{k: v for k, v in given.items() if v is not None}}
    config = load_config(TrainConfig, args.config, **overrides)
    result = train(args.buffer, config, args.out, resume=args.resume)
    kept = {k: result.selection.get(k) for k in ("epoch", "selected_by", "best_value")}
    brief = {"run": str(result.run_dir), "kept": kept, "last": result.metrics[-1]}
    print(json.dumps(brief, indent=2))
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    if args.closed_loop:
        closed = load_config(
            ClosedLoopConfig,
            args.closed_loop_config,
            split=args.split,
            policies=args.policies,
            drive=args.drive,
            threads=args.threads,
            segments=tuple(args.segments) if args.segments else None,
            progress=False if args.no_progress else None,
        )
        return main_closed_loop(list(args.runs), closed)
    config = load_config(
        EvaluateConfig,
        None,
        split=args.split,
        buffer=args.buffer,
        expert=True if args.expert else None,
        match_threshold_m=args.match_threshold_m,
        history=args.history,
        threads=args.threads,
        direct_search_budget=args.direct_search_budget,
        progress=False if args.no_progress else None,
    )
    # One direct search per training buffer for all RUNS; a direct-search run among them is it.
    cache = DirectSearchCache(config.direct_search_config())
    for run in args.runs:
        cache.add_run(Path(run))
    for run in args.runs:
        summary = evaluate_run(run, config, cache)
        ed = summary["ed"]["mean"]
        dist = summary["optimal_distance"]["mean"]
        ds = summary["baselines"].get("direct_search", {})
        print(
            f"{run}: {summary['method']} on {summary['cycles']} {config.split} cycles: "
            f"ED {ed:.3f} m, optimal-policy distance {dist:.3f} m (θ0 "
            f"{summary['baselines']['theta0']['optimal_distance']:.3f} m, direct search "
            f"{_m(ds.get('optimal_distance'))}, floor "
            f"{summary['baselines']['floor']['optimal_distance']:.3f} m)"
        )
    return 0


def _m(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3f} m"


def cmd_export(args: argparse.Namespace) -> int:
    config = load_config(
        ExportConfig, None, verify_cycles=args.verify_cycles, rtol=args.rtol, threads=args.threads
    )
    result = export_run(args.run_dir, args.out, config)
    print(
        f"wrote {result['path']} ({result['metadata']['model']} model of {result['run']}; "
        f"checked on {result['verified_cycles']} cycles, max relative difference "
        f"{result['max_relative_difference']:.2g})"
    )
    return 0


def cmd_real(args: argparse.Namespace) -> int:
    summary = run_real(config_from_args(args))
    print(json.dumps({"report": summary["report"], **summary["timings"]}, indent=2))
    return 0


def cmd_closed_loop(args: argparse.Namespace) -> int:
    config = load_config(
        TrafficLoopConfig,
        args.config,
        split=args.split,
        max_drives=args.max_drives,
        workers=args.workers,
        animations=False if args.no_animations else None,
        progress=False if args.no_progress else None,
    )
    run_traffic(list(args.imported), list(args.runs), args.out, config)
    print(f"wrote {args.out / 'summary.json'} and {args.out / 'closed_loop.csv'}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    config = load_config(
        ReportConfig,
        None,
        out=args.out,
        expert=True if args.expert else None,
        match_threshold_m=args.match_threshold_m,
        reevaluate=True if args.reevaluate else None,
        real=args.real,
    )
    print(f"wrote {write_report(args.run_dir, config)}")
    return 0
