"""The ``dse`` command line: thin wrappers over the package's functions. Every command that
writes outputs also writes its resolved configuration beside them."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from tqdm import tqdm

from dse.apps.closed_loop import main_closed_loop
from dse.apps.demo import DemoConfig, run_demo
from dse.apps.real import config_from_args, run_real
from dse.data.buffer import Buffer
from dse.data.odometry import Odometry
from dse.data.scenario import read_scenario, write_scenario
from dse.eval.closed_loop import ClosedLoopConfig
from dse.eval.open_loop import EvaluateConfig, evaluate_run
from dse.importers.commonroad import ImportConfig, import_commonroad
from dse.irl.export import ExportConfig, export_run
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

#: The ``dse`` command's sub-command table.
SubParsers = argparse._SubParsersAction

__all__ = [
    "build_parser",
    "main",
]


def _demo(args: argparse.Namespace) -> int:
    run_demo(DemoConfig.from_args(args))
    return 0


def _scenario_generate(args: argparse.Namespace) -> int:
    params = CourseParams(seed=args.seed)
    course = generate_course(params)
    out = Path(args.out)
    write_scenario(course, out)
    plot_course(course, out.with_suffix(".png"))
    write_config(params, out.parent, name=out.stem + ".config.json", command="scenario generate")
    print(f"wrote {out} ({len(course['lanes'])} lanes, {len(course['segments'])} segments)")
    return 0


def _drive(args: argparse.Namespace) -> int:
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


def _buffer_build(args: argparse.Namespace) -> int:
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
    drives = [Odometry.from_csv(p) for p in args.drives]
    summary = build_buffer(args.scenario, scenario, drives, args.out, config, workers=args.workers)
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


def _buffer_info(args: argparse.Namespace) -> int:
    print(json.dumps(Buffer(args.buffer).info(), indent=2))
    return 0


def _buffer_show(args: argparse.Namespace) -> int:
    path = plot_buffer_cycle(args.buffer, args.cycle, args.out)
    print(f"wrote {path}")
    return 0


def _import_commonroad(args: argparse.Namespace) -> int:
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


def _train(args: argparse.Namespace) -> int:
    given = {
        "method": args.method,
        "epochs": args.epochs,
        "batch_size": args.batch_size,
        "lr": args.lr,
        "seed": args.seed,
        "clusters": args.clusters,
        "subset": args.subset,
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
    print(json.dumps({"run": str(result.run_dir), **result.metrics[-1]}, indent=2))
    return 0


def _evaluate(args: argparse.Namespace) -> int:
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
    )
    for run in args.runs:
        summary = evaluate_run(run, config)
        ed = summary["ed"]["mean"]
        dist = summary["optimal_distance"]["mean"]
        print(
            f"{run}: {summary['method']} on {summary['cycles']} {config.split} cycles: "
            f"ED {ed:.3f} m, optimal-policy distance {dist:.3f} m"
        )
    return 0


def _export(args: argparse.Namespace) -> int:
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


def _real(args: argparse.Namespace) -> int:
    summary = run_real(config_from_args(args))
    print(json.dumps({"report": summary["report"], **summary["timings"]}, indent=2))
    return 0


def _report(args: argparse.Namespace) -> int:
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


def _add_demo(sub: SubParsers) -> None:
    demo = sub.add_parser("demo", help="the main job on the built-in default scenario suite")
    demo.add_argument("--out", type=Path, default=None, help="output directory (runs/demo)")
    demo.add_argument("--config", type=Path, default=None, help="TOML file with DemoConfig fields")
    demo.add_argument("--cycles", type=int, default=None, help="closed-loop cycles")
    demo.add_argument("--policies", type=int, default=None, help="policies per cycle")
    demo.set_defaults(func=_demo)


def _add_scenario(sub: SubParsers) -> None:
    scen = sub.add_parser("scenario", help="scenario suite").add_subparsers(
        dest="scenario_command", required=True
    )
    gen = scen.add_parser("generate", help="generate a procedural urban course")
    gen.add_argument("--out", type=Path, required=True, help="scenario JSON to write")
    gen.add_argument("--seed", type=int, default=0)
    gen.set_defaults(func=_scenario_generate)


def _add_drive(sub: SubParsers) -> None:
    drv = sub.add_parser("drive", help="drive a scenario with the human driver model")
    drv.add_argument("scenario", type=Path)
    drv.add_argument("--out", type=Path, required=True, help="odometry CSV to write")
    drv.add_argument("--style", choices=["calm", "sporty"], default="calm")
    drv.add_argument("--seed", type=int, default=0, help="driver noise seed")
    drv.add_argument(
        "--expert", action="store_true", help="the planner-based expert under hidden theta*"
    )
    drv.add_argument("--beta", type=float, default=1.0, help="expert's Boltzmann inverse temp.")
    drv.add_argument("--policies", type=int, default=4096, help="expert planner's policies")
    drv.set_defaults(func=_drive)


def _add_buffer(sub: SubParsers) -> None:
    buf = sub.add_parser("buffer", help="the planning-cycle buffer").add_subparsers(
        dest="buffer_command", required=True
    )
    build = buf.add_parser("build", help="playback simulation of drives into a buffer")
    build.add_argument("scenario", type=Path, nargs="?", help="scenario JSON of the --drives")
    build.add_argument("--drives", type=Path, nargs="+", help="odometry CSVs")
    build.add_argument(
        "--imported",
        type=Path,
        nargs="+",
        help="instead: `dse import` output folders / scenario JSONs (CSV beside), many scenarios",
    )
    build.add_argument("--out", type=Path, required=True, help="buffer directory")
    build.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    build.add_argument("--policies", type=int, default=4096)
    build.add_argument("--seed", type=int, default=0)
    build.add_argument("--horizon-s", type=float, default=None, help="planning horizon (5 s)")
    build.add_argument("--stride", type=int, default=None, help="plan every k-th sample (1)")
    build.add_argument(
        "--predictor", choices=["constant_velocity", "oracle"], default="constant_velocity"
    )
    build.add_argument(
        "--expert-demonstrations",
        choices=["projected", "optimal", "boltzmann"],
        default="projected",
        help="projected: the drive's future projected into the set (default; human drives); "
        "optimal / boltzmann: drives of `dse drive --expert`, the demonstration is the expert's "
        "argmax / Boltzmann draw under theta* from the cycle's own set",
    )
    build.add_argument("--expert-beta", type=float, default=1.0, help="boltzmann: inverse temp.")
    build.add_argument("--expert-seed", type=int, default=0, help="boltzmann: seed of the draws")
    build.add_argument(
        "--min-track-s", type=float, default=None, help="--imported: shortest drive (horizon)"
    )
    build.add_argument(
        "--max-cycles-per-file",
        type=int,
        default=0,
        help="--imported: cap of cycles per recording (0: none)",
    )
    build.set_defaults(func=_buffer_build)
    info = buf.add_parser("info", help="counts per split / situation, filtered, size")
    info.add_argument("buffer", type=Path)
    info.set_defaults(func=_buffer_info)
    show = buf.add_parser("show", help="picture of one cycle's policy set (paper Fig. 1)")
    show.add_argument("buffer", type=Path)
    show.add_argument("--cycle", type=int, required=True, help="cycle position in the buffer")
    show.add_argument("--out", type=Path, required=True, help="PNG to write")
    show.set_defaults(func=_buffer_show)


def _add_train(sub: SubParsers) -> None:
    trn = sub.add_parser("train", help="train a reward model (inverse RL) on a cycle buffer")
    trn.add_argument("buffer", type=Path)
    trn.add_argument(
        "--method",
        choices=["piirl", "piirl-situation", "pilirl", "pidirl", "pidirl-set"],
        default=None,
        help="reward model (default piirl)",
    )
    trn.add_argument("--out", type=Path, required=True, help="run folder")
    trn.add_argument("--config", type=Path, default=None, help="TOML file with TrainConfig fields")
    trn.add_argument("--epochs", type=int, default=None)
    trn.add_argument("--batch-size", type=int, default=None, help="cycles per mini-batch")
    trn.add_argument("--lr", type=float, default=None, help="Adam step (method default)")
    trn.add_argument("--seed", type=int, default=None)
    trn.add_argument("--clusters", type=int, default=None, help="pilirl: reward functions N")
    trn.add_argument("--subset", type=int, default=None, help="pidirl: K input policies")
    trn.add_argument("--history", type=int, default=None, help="pidirl: inference history h")
    trn.add_argument("--threads", type=int, default=None, help="torch threads")
    trn.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    trn.add_argument("--tensorboard", action="store_true", help="also log to RUN_DIR/tensorboard")
    trn.add_argument("--no-progress", action="store_true", help="no progress bars")
    trn.set_defaults(func=_train)


def _add_evaluate(sub: SubParsers) -> None:
    ev = sub.add_parser("evaluate", help="evaluate trained runs on the test split")
    ev.add_argument("runs", type=Path, nargs="+", help="run folders")
    ev.add_argument("--split", choices=["train", "test"], default=None)
    ev.add_argument("--buffer", type=Path, default=None, help="default: the training buffer")
    ev.add_argument("--expert", action="store_true", help="buffer of expert drives (theta*)")
    ev.add_argument("--match-threshold-m", type=float, default=None)
    ev.add_argument("--history", type=int, default=None, help="pidirl: override history h")
    ev.add_argument("--threads", type=int, default=None)
    ev.add_argument(
        "--closed-loop",
        action="store_true",
        help="drive the test segments in C++ with every run's exported model (RUNS: folders of "
        "runs; writes RUNS/closed_loop/)",
    )
    ev.add_argument("--policies", type=int, default=None, help="--closed-loop: planner policies")
    ev.add_argument("--drive", type=int, default=None, help="--closed-loop: reference drive id")
    ev.add_argument("--segments", type=int, nargs="+", default=None, help="--closed-loop: ids")
    ev.add_argument(
        "--closed-loop-config", type=Path, default=None, help="TOML with ClosedLoopConfig fields"
    )
    ev.add_argument("--no-progress", action="store_true", help="no progress bars")
    ev.set_defaults(func=_evaluate)


def _add_export(sub: SubParsers) -> None:
    exp = sub.add_parser("export", help="export a trained run for the C++ planner (--reward)")
    exp.add_argument("run_dir", type=Path, help="run folder (dse train --out)")
    exp.add_argument(
        "--out",
        type=Path,
        default=None,
        help="FILE.pt (pidirl*) / FILE.json (RUN_DIR/reward_model.*)",
    )
    exp.add_argument("--verify-cycles", type=int, default=None, help="cycles of the check (32)")
    exp.add_argument("--rtol", type=float, default=None, help="relative tolerance (1e-5)")
    exp.add_argument("--threads", type=int, default=None)
    exp.set_defaults(func=_export)


def _add_report(sub: SubParsers) -> None:
    rep = sub.add_parser("report", help="Markdown report with plots of the runs in a folder")
    rep.add_argument("run_dir", type=Path, help="a run folder or a folder of run folders")
    rep.add_argument("--out", type=Path, default=None, help="Markdown file (RUN_DIR/report.md)")
    rep.add_argument("--expert", action="store_true", help="buffer of expert drives (theta*)")
    rep.add_argument("--match-threshold-m", type=float, default=None)
    rep.add_argument("--reevaluate", action="store_true", help="evaluate every run again")
    rep.add_argument("--real", type=Path, default=None, help="append `dse real`'s OUT section")
    rep.set_defaults(func=_report)


def _add_real(sub: SubParsers) -> None:
    real = sub.add_parser(
        "real", help="CommonRoad/NGSIM: import, buffer, train + evaluate all methods, report"
    )
    real.add_argument("--data", type=Path, default=None, help="../shared/data/ngsim-commonroad")
    real.add_argument("--out", type=Path, default=None, help="output directory (runs/real)")
    real.add_argument("--config", type=Path, default=None, help="TOML file with RealConfig fields")
    real.add_argument("--folders", nargs="*", default=None, help="sub-folders of --data to import")
    real.add_argument("--policies", type=int, default=None, help="policies per cycle (512)")
    real.add_argument("--horizon-s", type=float, default=None, help="horizon (3 s)")
    real.add_argument("--min-track-s", type=float, default=None, help="shortest track (4 s)")
    real.add_argument("--stride", type=int, default=None, help="plan every k-th sample (5)")
    real.add_argument(
        "--max-cycles-per-file", type=int, default=None, help="cap per recording (400; 0: none)"
    )
    real.add_argument("--predictor", choices=["constant_velocity", "oracle"], default=None)
    real.add_argument("--epochs", type=int, default=None, help="per method (8)")
    real.add_argument("--methods", nargs="+", default=None, help="default: all five")
    real.add_argument("--workers", type=int, default=None, help="buffer processes (0: all cores)")
    real.add_argument("--no-progress", action="store_true", help="no progress bars")
    real.set_defaults(func=_real)


def _add_import(sub: SubParsers) -> None:
    imp = sub.add_parser("import", help="import recorded driving").add_subparsers(
        dest="import_command", required=True
    )
    cr = imp.add_parser(
        "commonroad", help="CommonRoad scenarios (e.g. NGSIM) to dse scenarios + odometry"
    )
    cr.add_argument("files", type=Path, nargs="+", help="CommonRoad files or folders of them")
    cr.add_argument("--out", type=Path, required=True, help="output directory")
    cr.add_argument("--config", type=Path, default=None, help="TOML file with ImportConfig fields")
    cr.add_argument("--min-track-s", type=float, default=None, help="shortest track kept (s)")
    cr.add_argument("--label-horizon-s", type=float, default=None, help="situation window (s)")
    cr.add_argument("--turn-threshold-deg", type=float, default=None, help="turn heading span")
    cr.add_argument("--stop-speed-mps", type=float, default=None, help="near-standstill speed")
    cr.add_argument("--test-every", type=int, default=None, help="window %% k == 0: test file")
    cr.set_defaults(func=_import_commonroad)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dse", description="dse, the driving style encoder")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_demo(sub)
    _add_scenario(sub)
    _add_drive(sub)
    _add_buffer(sub)
    _add_train(sub)
    _add_evaluate(sub)
    _add_export(sub)
    _add_report(sub)
    _add_real(sub)
    _add_import(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, FileNotFoundError, KeyError) as err:
        print(f"dse {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
