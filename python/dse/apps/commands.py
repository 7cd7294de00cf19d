"""The ``dse`` sub-commands that learn, evaluate and report (they need torch, the [train] extra;
the data commands are in :mod:`dse.apps.data_commands`): each ``cmd_<name>(args)`` runs one
command from its parsed arguments (:mod:`dse.apps.cli` parses them) and returns the exit
status. Every command that writes outputs also writes its resolved configuration beside them."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from dse.apps.closed_loop import main_closed_loop
from dse.apps.data_commands import executor_from_args
from dse.apps.demo import DemoConfig, run_demo
from dse.apps.real import config_from_args, run_real
from dse.apps.traffic_loop import run_traffic
from dse.eval.closed_loop import ClosedLoopConfig
from dse.eval.open_loop import EvaluateConfig, evaluate_runs
from dse.eval.traffic_loop import TrafficLoopConfig
from dse.irl import distributed
from dse.irl.direct_search import DirectSearchConfig, train_direct_search
from dse.irl.export import ExportConfig, export_run
from dse.irl.registry import DIRECT_SEARCH
from dse.irl.train import TrainConfig, saved_config, train
from dse.report.synthetic import ReportConfig, write_report
from dse.util.config import load_config

__all__ = [
    "cmd_demo",
    "cmd_evaluate",
    "cmd_export",
    "cmd_real",
    "cmd_report",
    "cmd_train",
]


def cmd_demo(args: argparse.Namespace) -> int:
    run_demo(DemoConfig.from_args(args))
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
        "split_epoch": args.split_epoch,
        "split_std": args.split_std,
        "subset": args.subset,
        "subset_rule": args.subset_rule,
        "kernel": args.kernel,
        "history": args.history,
        "threads": args.threads,
        "stream_mb": args.stream_mb,
        "stream_read_ahead": True if args.stream_read_ahead else None,
        "tensorboard": True if args.tensorboard else None,
        "progress": False if args.no_progress else None,
    }
    # A resumed run starts from its own resolved config; options given now override it.
    base = saved_config(args.out) if args.resume else {}
    overrides = {**base, **{k: v for k, v in given.items() if v is not None}}
    # No test split: --test-split none, or a resumed run that had none (an override of None
    # means "not given", so it is set after loading).
    no_test = args.test_split == "none" or (
        args.test_split is None and "test_split" in base and base["test_split"] is None
    )
    if args.test_split not in (None, "none"):
        overrides["test_split"] = args.test_split
    config = load_config(TrainConfig, args.config, **overrides)
    if no_test:
        config = dataclasses.replace(config, test_split=None)
    # Under torchrun: one process of a data-parallel group (dse.irl.distributed).
    group = distributed.init_from_env()
    result = train(args.buffer, config, args.out, resume=args.resume)
    if group.writes:
        kept = {k: result.selection.get(k) for k in ("epoch", "selected_by", "best_value")}
        brief: dict[str, object] = {
            "run": str(result.run_dir),
            "kept": kept,
            "last": result.metrics[-1],
        }
        if group.world > 1:
            brief["processes"] = group.world
        print(json.dumps(brief, indent=2))
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    if args.closed_loop:
        if args.workers != 1 or args.executor or args.ray_address:
            raise ValueError(
                "dse evaluate --closed-loop drives the synthetic course in this process: "
                "--workers, --executor and --ray-address are for the open-loop evaluation "
                "(`dse closed-loop` drives recorded traffic on an executor)"
            )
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
        stream_mb=args.stream_mb,
        progress=False if args.no_progress else None,
    )
    # One direct search per training buffer for all RUNS; a direct-search run among them is it.
    summaries = evaluate_runs(
        args.runs, config, workers=args.workers, executor=executor_from_args(args)
    )
    for run, summary in zip(args.runs, summaries, strict=True):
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
        ExportConfig,
        None,
        verify_cycles=args.verify_cycles,
        rtol=args.rtol,
        threads=args.threads,
        format=args.format,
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
        executor=args.executor,
        ray_address=args.ray_address,
        predictor=args.predictor,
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
