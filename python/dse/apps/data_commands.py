"""The ``dse`` sub-commands that prepare data and plan without learning: scenario generation,
the human and expert drivers, the buffer (build, info, verify, show) and the CommonRoad import.
None of them needs torch, so a plain ``pip install driving-style-encoder`` runs them; the
learning commands are in :mod:`dse.apps.commands`. Each ``cmd_<name>(args)`` runs one command
from its parsed arguments and returns the exit status; every command that writes outputs also
writes its resolved configuration beside them."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tqdm import tqdm

from dse.data.buffer import INDEX_FILE, Buffer
from dse.data.buffer_verify import verify_buffer
from dse.data.odometry import Odometry
from dse.data.scenario import read_scenario, write_scenario
from dse.sim.course import generate_course
from dse.sim.course_params import CourseParams
from dse.sim.driver import DriverStyle, drive
from dse.sim.expert import drive_expert
from dse.sim.labels import label_drive
from dse.sim.multi_playback import SelectionConfig, build_multi_buffer, find_drive_sources
from dse.sim.playback import PlaybackConfig, build_buffer
from dse.util.config import load_config, write_config
from dse.util.workers import Executor
from dse.viz.buffer_cycle import plot_buffer_cycle
from dse.viz.course import plot_course

__all__ = [
    "cmd_buffer_build",
    "cmd_buffer_info",
    "cmd_buffer_show",
    "cmd_buffer_verify",
    "cmd_drive",
    "cmd_import_commonroad",
    "cmd_scenario_generate",
]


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
    options = {
        "horizon_s": args.horizon_s,
        "cycle_stride": args.stride,
        "sample_jerk_mps3": args.sample_jerk,
        "accel_concentration": args.accel_concentration,
    }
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
    if args.label_from_scenario:
        drives = [
            label_drive(
                Odometry.from_csv(p, validate=False, derived_missing=True),
                scenario,
                where=f"{p} (--label-from-scenario {args.scenario})",
            )
            for p in args.drives
        ]
    else:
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
        executor=executor_from_args(args),
    )
    for warning in summary["warnings"]:
        print(f"dse buffer: warning: {warning}", file=sys.stderr)
    if args.label_from_scenario:
        labelled = Path(args.out) / "labelled_drives"
        labelled.mkdir(exist_ok=True)
        for i, (path, odo) in enumerate(zip(args.drives, drives, strict=True)):
            odo.to_csv(labelled / f"{i}-{Path(path).name}")  # unique: names may repeat
        print(f"labelled drives (s, segment_id, situation from the scenario): {labelled}")
    write_config(
        config,
        Path(args.out),
        name="build_config.json",
        scenario=str(args.scenario),
        drives=[str(p) for p in args.drives],
        label_from_scenario=args.label_from_scenario,
        workers=args.workers,
        summary=summary,
    )
    print(json.dumps(summary, indent=2))
    return 0


def executor_from_args(args: argparse.Namespace) -> Executor:
    """The engine of ``--executor`` / ``--ray-address`` (local processes by default)."""
    return Executor(getattr(args, "executor", None) or "local", getattr(args, "ray_address", None))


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
        executor=executor_from_args(args),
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
        shards = [n for n in result["damaged"] if n != INDEX_FILE]
        what = f"{len(shards)} of {result['shards']} shards damaged" if shards else ""
        if INDEX_FILE in result["damaged"]:
            what += (" and " if what else "") + (
                f"the sealed index {INDEX_FILE} damaged (a rerun of the build into the buffer "
                "writes it again)"
            )
        print(f"{args.buffer}: {what}", file=sys.stderr)
        return 1
    return 0


def cmd_buffer_show(args: argparse.Namespace) -> int:
    path = plot_buffer_cycle(args.buffer, args.cycle, args.out)
    print(f"wrote {path}")
    return 0


def cmd_import_commonroad(args: argparse.Namespace) -> int:
    # commonroad-io is the optional [commonroad] extra: imported here so that the other data
    # commands work without it (dse.apps.cli names the extra when it is missing).
    from dse.importers.commonroad import ImportConfig, import_commonroad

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
        workers=args.workers,
        **executor_from_args(args).describe(),
    )
    summary = import_commonroad(
        args.files,
        out,
        config,
        progress=True,
        report=lambda skip: tqdm.write(skip.message, file=sys.stderr),
        workers=args.workers,
        executor=executor_from_args(args),
    )
    d = summary.to_dict()
    brief = {
        k: d[k]
        for k in (
            "files",
            "imported_files",
            "tracks",
            "planning_scenarios",
            "seconds",
            "situations_cycles_at_horizon",
            "skipped_counts",
        )
    }
    print(json.dumps(brief, indent=2))
    print(f"wrote {out / 'summary.json'} and {out / 'import_config.json'}")
    return 0
