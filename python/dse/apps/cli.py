"""The ``dse`` command line: thin wrappers over the package's functions. Every command that
writes outputs also writes its resolved configuration beside them."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from pathlib import Path

from dse.util.workers import TaskFailedError

#: The other road users' future (dse.sim.playback_config.PREDICTORS; kept literal here so that
#: parsing the command line loads no extension: a test checks the two agree).
PREDICTOR_CHOICES = ("constant_velocity", "constant_acceleration", "oracle")

#: The ``dse`` command's sub-command table.
SubParsers = argparse._SubParsersAction

__all__ = [
    "DATA_COMMANDS",
    "DISTRIBUTION",
    "EXTRA_OF_MODULE",
    "build_parser",
    "main",
]


def _executor_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--executor",
        choices=["local", "ray"],  # dse.util.workers.EXECUTORS
        default=None,
        help="where the units of work run: local processes (default) or Ray tasks (the ray "
        "extra); the results are the same",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        help="the Ray cluster to join (default: start a local Ray with --workers CPUs)",
    )


def _add_demo(sub: SubParsers) -> None:
    demo = sub.add_parser("demo", help="the main job on the built-in default scenario suite")
    demo.add_argument("--out", type=Path, default=None, help="output directory (runs/demo)")
    demo.add_argument("--config", type=Path, default=None, help="TOML file with DemoConfig fields")
    demo.add_argument("--cycles", type=int, default=None, help="closed-loop cycles")
    demo.add_argument("--policies", type=int, default=None, help="policies per cycle")
    demo.set_defaults(func="cmd_demo")


def _add_scenario(sub: SubParsers) -> None:
    scen = sub.add_parser("scenario", help="scenario suite").add_subparsers(
        dest="scenario_command", required=True
    )
    gen = scen.add_parser("generate", help="generate a procedural urban course")
    gen.add_argument("--out", type=Path, required=True, help="scenario JSON to write")
    gen.add_argument("--seed", type=int, default=0)
    gen.set_defaults(func="cmd_scenario_generate")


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
    drv.set_defaults(func="cmd_drive")


def _add_buffer(sub: SubParsers) -> None:
    buf = sub.add_parser("buffer", help="the planning-cycle buffer").add_subparsers(
        dest="buffer_command", required=True
    )
    build = buf.add_parser("build", help="playback simulation of drives into a buffer")
    build.add_argument("scenario", type=Path, nargs="?", help="scenario JSON of the --drives")
    build.add_argument("--drives", type=Path, nargs="+", help="odometry CSVs")
    build.add_argument(
        "--label-from-scenario",
        action="store_true",
        help="--drives are recordings of one's own with only t, x, y, yaw, v (a optional): "
        "compute s, segment_id and situation from the scenario's route and segments "
        "(docs/own-data.md); the labelled CSVs go to OUT/labelled_drives/",
    )
    build.add_argument(
        "--imported",
        type=Path,
        nargs="+",
        help="instead: `dse import` output folders / scenario JSONs (CSV beside), many scenarios",
    )
    build.add_argument("--out", type=Path, required=True, help="buffer directory")
    build.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    _executor_arguments(build)
    build.add_argument("--policies", type=int, default=4096)
    build.add_argument("--seed", type=int, default=0)
    build.add_argument("--horizon-s", type=float, default=None, help="planning horizon (5 s)")
    build.add_argument("--stride", type=int, default=None, help="plan every k-th sample (1)")
    _sampling_arguments(build, "the planner's 2")
    build.add_argument("--predictor", choices=PREDICTOR_CHOICES, default="constant_velocity")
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
    build.set_defaults(func="cmd_buffer_build")
    info = buf.add_parser("info", help="counts per split / situation, filtered, size")
    info.add_argument("buffer", type=Path)
    info.set_defaults(func="cmd_buffer_info")
    verify = buf.add_parser(
        "verify", help="decode every chunk and compare every shard's digest (exit 1: damaged)"
    )
    verify.add_argument("buffer", type=Path)
    verify.set_defaults(func="cmd_buffer_verify")
    show = buf.add_parser("show", help="picture of one cycle's policy set (paper Fig. 1)")
    show.add_argument("buffer", type=Path)
    show.add_argument("--cycle", type=int, required=True, help="cycle position in the buffer")
    show.add_argument("--out", type=Path, required=True, help="PNG to write")
    show.set_defaults(func="cmd_buffer_show")


def _add_method_options(trn: argparse.ArgumentParser) -> None:
    """The options of ``dse train`` that only one method reads."""
    trn.add_argument("--clusters", type=int, default=None, help="pilirl: reward functions N")
    trn.add_argument(
        "--online-rule",
        choices=("situation", "paper"),
        default=None,
        help="pilirl: the mixture while driving (default situation: the training posterior of "
        "the cycle's online label; paper: from the previous optimal policy)",
    )
    trn.add_argument(
        "--split-epoch",
        type=int,
        default=None,
        help="pilirl: the clusters start as one (PIIRL) and split before this epoch + 1 "
        "(default 2; 0: each starts apart at random, the paper's start)",
    )
    trn.add_argument(
        "--split-std",
        type=float,
        default=None,
        help="pilirl: the split's Gaussian noise in log theta (default 0.3)",
    )
    trn.add_argument("--subset", type=int, default=None, help="pidirl: K input policies")
    trn.add_argument(
        "--subset-rule",
        choices=("stride", "stratified"),
        default=None,
        help="pidirl: which K policies (default stride; stratified: every child of every level)",
    )
    trn.add_argument(
        "--kernel",
        type=int,
        choices=(1, 3),
        default=None,
        help="pidirl: conv width along the policy axis (default 3; 1: per policy)",
    )
    trn.add_argument("--history", type=int, default=None, help="pidirl: inference history h")
    trn.add_argument(
        "--budget", type=int, default=None, help="direct-search: objective evaluations (400)"
    )
    trn.add_argument("--popsize", type=int, default=None, help="direct-search: CMA-ES lambda (12)")
    trn.add_argument("--sigma0", type=float, default=None, help="direct-search: step in log θ (1)")


def _add_train(sub: SubParsers) -> None:
    trn = sub.add_parser("train", help="train a reward model (inverse RL) on a cycle buffer")
    trn.add_argument("buffer", type=Path)
    trn.add_argument(
        "--method",
        choices=["piirl", "piirl-situation", "pilirl", "pidirl", "pidirl-set", "direct-search"],
        default=None,
        help="reward model (default piirl); direct-search: the best fixed theta found by CMA-ES "
        "on the train split's mean d(zeta, pi*) (a baseline)",
    )
    trn.add_argument("--out", type=Path, required=True, help="run folder")
    trn.add_argument("--config", type=Path, default=None, help="TOML file with TrainConfig fields")
    trn.add_argument("--epochs", type=int, default=None)
    trn.add_argument("--batch-size", type=int, default=None, help="cycles per mini-batch")
    trn.add_argument("--lr", type=float, default=None, help="Adam step (method default)")
    trn.add_argument(
        "--weight-decay",
        type=float,
        default=None,
        help="L2 on log theta (linear methods), decoupled AdamW decay (pidirl*); default 0",
    )
    trn.add_argument(
        "--lr-schedule",
        choices=["constant", "cosine", "step"],  # dse.irl.selection.LR_SCHEDULES
        default=None,
        help="learning rate over the epochs (default constant)",
    )
    trn.add_argument(
        "--validation",
        type=float,
        default=None,
        help="share of train segments / files held out to select the kept epoch "
        "(default 0.2; 0: fit all, keep the last epoch)",
    )
    trn.add_argument(
        "--test-split",
        choices=["test", "train", "none"],
        default=None,
        help="split evaluated every epoch for the curves only, never for selection (default "
        "test; none: a buffer without a test split)",
    )
    trn.add_argument(
        "--select",
        choices=["val_nll", "val_optimal_distance", "val_ed"],  # SELECT_METRICS
        default=None,
        help="validation metric the kept epoch minimises (default val_optimal_distance)",
    )
    trn.add_argument(
        "--refit",
        action="store_true",
        help="after selection, retrain on the whole train split for the selected epochs",
    )
    trn.add_argument(
        "--patience",
        type=int,
        default=None,
        help="stop after N epochs without a better validation metric (default 0: off)",
    )
    trn.add_argument("--seed", type=int, default=None)
    _add_method_options(trn)
    trn.add_argument("--threads", type=int, default=None, help="torch threads")
    trn.add_argument(
        "--stream-mb",
        type=float,
        default=None,
        help="stream the splits from the buffer in windows of whole drives of at most this many "
        "MB (bounded memory); default 0: in memory",
    )
    trn.add_argument(
        "--stream-read-ahead",
        action="store_true",
        help="with --stream-mb: read the next window on a background thread while the current "
        "one trains (windows of half the cap, so the two stay under it)",
    )
    trn.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    trn.add_argument("--tensorboard", action="store_true", help="also log to RUN_DIR/tensorboard")
    trn.add_argument("--no-progress", action="store_true", help="no progress bars")
    trn.set_defaults(func="cmd_train")


def _add_evaluate(sub: SubParsers) -> None:
    ev = sub.add_parser("evaluate", help="evaluate trained runs on the test split")
    ev.add_argument("runs", type=Path, nargs="+", help="run folders")
    ev.add_argument("--split", choices=["train", "test"], default=None)
    ev.add_argument("--buffer", type=Path, default=None, help="default: the training buffer")
    ev.add_argument("--expert", action="store_true", help="buffer of expert drives (theta*)")
    ev.add_argument("--match-threshold-m", type=float, default=None)
    ev.add_argument("--history", type=int, default=None, help="pidirl: override history h")
    ev.add_argument("--threads", type=int, default=None, help="torch threads per run (1)")
    ev.add_argument(
        "--workers", type=int, default=1, help="runs evaluated at once (1: here; 0: all cores)"
    )
    ev.add_argument(
        "--stream-mb",
        type=float,
        default=None,
        help="read the split in windows of whole drives of at most MB megabytes (0: in memory)",
    )
    _executor_arguments(ev)
    ev.add_argument(
        "--direct-search-budget",
        type=int,
        default=None,
        help="objective evaluations of the direct-search baseline when it is fitted here (400)",
    )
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
    ev.set_defaults(func="cmd_evaluate")


def _add_export(sub: SubParsers) -> None:
    exp = sub.add_parser("export", help="export a trained run for the C++ planner (--reward)")
    exp.add_argument("run_dir", type=Path, help="run folder (dse train --out)")
    exp.add_argument(
        "--out",
        type=Path,
        default=None,
        help="FILE.pt / FILE.pt2 (pidirl*, by --format) / FILE.json (RUN_DIR/reward_model.*)",
    )
    exp.add_argument(
        "--format",
        choices=("torchscript", "aoti"),
        default=None,
        help="an encoder's runtime: TorchScript (.pt, default) or AOTInductor (.pt2; compiles "
        "with g++ for this CPU)",
    )
    exp.add_argument("--verify-cycles", type=int, default=None, help="cycles of the check (32)")
    exp.add_argument("--rtol", type=float, default=None, help="relative tolerance (1e-5)")
    exp.add_argument("--threads", type=int, default=None)
    exp.set_defaults(func="cmd_export")


def _add_report(sub: SubParsers) -> None:
    rep = sub.add_parser("report", help="Markdown report with plots of the runs in a folder")
    rep.add_argument("run_dir", type=Path, help="a run folder or a folder of run folders")
    rep.add_argument("--out", type=Path, default=None, help="Markdown file (RUN_DIR/report.md)")
    rep.add_argument("--expert", action="store_true", help="buffer of expert drives (theta*)")
    rep.add_argument("--match-threshold-m", type=float, default=None)
    rep.add_argument("--reevaluate", action="store_true", help="evaluate every run again")
    rep.add_argument("--real", type=Path, default=None, help="append `dse real`'s OUT section")
    rep.set_defaults(func="cmd_report")


def _sampling_arguments(parser: argparse.ArgumentParser, defaults: str) -> None:
    """The policy set's acceleration sampling (PlaybackConfig.sample_jerk_mps3, ...)."""
    parser.add_argument(
        "--sample-jerk",
        type=float,
        default=None,
        help=f"acceleration span per control point around its parent's, m/s^3 ({defaults})",
    )
    parser.add_argument(
        "--accel-concentration",
        type=float,
        default=None,
        help="acceleration samples spaced |u|^c around the parent's (>= 1; 1: uniform)",
    )


def _add_real(sub: SubParsers) -> None:
    real = sub.add_parser(
        "real", help="CommonRoad/NGSIM: import, buffer, train + evaluate all methods, report"
    )
    real.add_argument("--data", type=Path, default=None, help="../shared/data/ngsim-commonroad")
    real.add_argument("--out", type=Path, default=None, help="output directory (runs/real)")
    real.add_argument("--config", type=Path, default=None, help="TOML file with RealConfig fields")
    real.add_argument("--folders", nargs="*", default=None, help="sub-folders of --data to import")
    real.add_argument("--policies", type=int, default=None, help="policies per cycle (2048)")
    real.add_argument("--horizon-s", type=float, default=None, help="horizon (3 s)")
    real.add_argument("--min-track-s", type=float, default=None, help="shortest track (4 s)")
    real.add_argument("--stride", type=int, default=None, help="plan every k-th sample (5)")
    _sampling_arguments(real, "4")
    real.add_argument(
        "--max-cycles-per-file", type=int, default=None, help="cap per recording (400; 0: none)"
    )
    real.add_argument("--predictor", choices=PREDICTOR_CHOICES, default=None)
    real.add_argument("--epochs", type=int, default=None, help="per method (8)")
    real.add_argument("--methods", nargs="+", default=None, help="default: all five")
    real.add_argument(
        "--workers",
        type=int,
        default=None,
        help="import, buffer and closed-loop processes (0: all cores)",
    )
    _executor_arguments(real)
    real.add_argument(
        "--closed-loop-drives",
        type=int,
        default=None,
        help="held-out drives driven closed loop among recorded traffic (100; 0: all; -1: none)",
    )
    real.add_argument("--no-progress", action="store_true", help="no progress bars")
    real.set_defaults(func="cmd_real")


def _add_closed_loop(sub: SubParsers) -> None:
    cl = sub.add_parser(
        "closed-loop",
        help="drive held-out imported drives among their recorded traffic with every run",
    )
    cl.add_argument("imported", type=Path, nargs="+", help="dse import commonroad output folders")
    cl.add_argument("--runs", type=Path, nargs="+", required=True, help="run folders (one buffer)")
    cl.add_argument("--out", type=Path, required=True, help="output directory")
    cl.add_argument("--config", type=Path, default=None, help="TOML with TrafficLoopConfig fields")
    cl.add_argument("--split", choices=["train", "test"], default=None, help="(test)")
    cl.add_argument("--max-drives", type=int, default=None, help="cap, round-robin (100; 0: all)")
    cl.add_argument("--workers", type=int, default=None, help="processes (0: all cores)")
    _executor_arguments(cl)
    cl.add_argument(
        "--predictor",
        choices=[p for p in PREDICTOR_CHOICES if p != "oracle"],
        default=None,
        help="how every method predicts the replayed vehicles (default: the runs' buffer's)",
    )
    cl.add_argument("--no-animations", action="store_true", help="pictures without GIFs")
    cl.add_argument("--no-progress", action="store_true", help="no progress bars")
    cl.set_defaults(func="cmd_closed_loop")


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
    cr.add_argument(
        "--workers", type=int, default=1, help="files imported at once (1: here; 0: all cores)"
    )
    _executor_arguments(cr)
    cr.set_defaults(func="cmd_import_commonroad")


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
    _add_closed_loop(sub)
    return parser


#: The commands of :mod:`dse.apps.data_commands` (no torch needed); the others are in
#: :mod:`dse.apps.commands`.
DATA_COMMANDS = frozenset(
    {
        "cmd_scenario_generate",
        "cmd_drive",
        "cmd_buffer_build",
        "cmd_buffer_info",
        "cmd_buffer_verify",
        "cmd_buffer_show",
        "cmd_import_commonroad",
    }
)
#: The optional dependencies and the extra of the distribution that installs each.
EXTRA_OF_MODULE = {
    "torch": "train",
    "cma": "train",
    "markdown_it": "train",
    "plotly": "train",
    "commonroad": "commonroad",
    "shapely": "commonroad",
    "ray": "ray",
}
DISTRIBUTION = "driving-style-encoder"


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # The command implementations import torch, matplotlib and zarr (seconds); loading them only
    # once the arguments parsed keeps `dse --help` and argument errors instant.
    module = "dse.apps.data_commands" if args.func in DATA_COMMANDS else "dse.apps.commands"
    try:
        commands = importlib.import_module(module)
        return int(getattr(commands, args.func)(args))
    except ModuleNotFoundError as err:
        missing = (err.name or "").split(".")[0]
        if missing not in EXTRA_OF_MODULE:
            raise
        extra = EXTRA_OF_MODULE[missing]
        print(
            f"dse {args.command}: error: this command needs {missing}, which is not installed: "
            f"pip install '{DISTRIBUTION}[{extra}]'",
            file=sys.stderr,
        )
        return 2
    except (ValueError, FileNotFoundError, KeyError) as err:
        print(f"dse {args.command}: error: {err}", file=sys.stderr)
        return 2
    except TaskFailedError as err:  # a unit of work failed on every try (its name, its error)
        print(f"dse {args.command}: error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
