"""The ``dse`` command line: thin wrappers over the package's functions. Every command that
writes outputs also writes its resolved configuration beside them."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path


def _demo(args: argparse.Namespace) -> int:
    from dse.demo import DemoConfig, run_demo

    run_demo(DemoConfig.from_args(args))
    return 0


def _scenario_generate(args: argparse.Namespace) -> int:
    from dse.config import write_config
    from dse.scenarios import CourseParams, generate_course, plot_course, write_scenario

    params = CourseParams(seed=args.seed)
    course = generate_course(params)
    out = Path(args.out)
    write_scenario(course, out)
    plot_course(course, out.with_suffix(".png"))
    write_config(params, out.parent, name=out.stem + ".config.json", command="scenario generate")
    print(f"wrote {out} ({len(course['lanes'])} lanes, {len(course['segments'])} segments)")
    return 0


def _drive(args: argparse.Namespace) -> int:
    from dse.config import write_config
    from dse.driver import DriverStyle, drive
    from dse.scenarios import plot_course, read_scenario

    scenario = read_scenario(args.scenario)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if args.expert:
        from dse.expert import drive_expert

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
    from dse.config import write_config
    from dse.driver import Odometry
    from dse.playback import PlaybackConfig, build_buffer
    from dse.scenarios import read_scenario

    scenario = read_scenario(args.scenario)
    drives = [Odometry.from_csv(p) for p in args.drives]
    config = PlaybackConfig(policies=args.policies, seed=args.seed)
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


def _buffer_info(args: argparse.Namespace) -> int:
    from dse.buffer import Buffer

    print(json.dumps(Buffer(args.buffer).info(), indent=2))
    return 0


def _buffer_show(args: argparse.Namespace) -> int:
    from dse.visualize import plot_buffer_cycle

    path = plot_buffer_cycle(args.buffer, args.cycle, args.out)
    print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dse", description="dse, the driving style encoder")
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="the main job on the built-in default scenario suite")
    demo.add_argument("--out", type=Path, default=None, help="output directory (runs/demo)")
    demo.add_argument("--config", type=Path, default=None, help="TOML file with DemoConfig fields")
    demo.add_argument("--cycles", type=int, default=None, help="closed-loop cycles")
    demo.add_argument("--policies", type=int, default=None, help="policies per cycle")
    demo.set_defaults(func=_demo)

    scen = sub.add_parser("scenario", help="scenario suite").add_subparsers(
        dest="scenario_command", required=True
    )
    gen = scen.add_parser("generate", help="generate a procedural urban course")
    gen.add_argument("--out", type=Path, required=True, help="scenario JSON to write")
    gen.add_argument("--seed", type=int, default=0)
    gen.set_defaults(func=_scenario_generate)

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

    buf = sub.add_parser("buffer", help="the planning-cycle buffer").add_subparsers(
        dest="buffer_command", required=True
    )
    build = buf.add_parser("build", help="playback simulation of drives into a buffer")
    build.add_argument("scenario", type=Path)
    build.add_argument("--drives", type=Path, nargs="+", required=True, help="odometry CSVs")
    build.add_argument("--out", type=Path, required=True, help="buffer directory")
    build.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    build.add_argument("--policies", type=int, default=4096)
    build.add_argument("--seed", type=int, default=0)
    build.set_defaults(func=_buffer_build)
    info = buf.add_parser("info", help="counts per split / situation, filtered, size")
    info.add_argument("buffer", type=Path)
    info.set_defaults(func=_buffer_info)
    show = buf.add_parser("show", help="picture of one cycle's policy set (paper Fig. 1)")
    show.add_argument("buffer", type=Path)
    show.add_argument("--cycle", type=int, required=True, help="cycle position in the buffer")
    show.add_argument("--out", type=Path, required=True, help="PNG to write")
    show.set_defaults(func=_buffer_show)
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
