"""Cycle latency of the real-time loop with a learned reward: ``dse-plan --reward ENCODER`` on
the default course for P = 4,096 and 16,384 policies, N cycles, R repeats, with the encoder in
each runtime (TorchScript ``.pt`` and AOTInductor ``.pt2``, the same weights), against the
baseline (``dse-plan`` without ``--reward``, the fixed hand-tuned theta) in the same run.

Prints the median and the 99th percentile of the full cycle (``trajectory.csv`` ``total_ms``:
map + sampling / rollout / features + selection + the encoder's inference for the next cycle)
and of the inference alone (``inference_ms``), pooled over the repeats, and the ratio of the
full cycle to the baseline's, with the map prefetch thread on and off (``--no-map-prefetch``:
every new feature-map window is rasterised inside the cycle that needs it) and the p99 / median
of each. The cycles run at the vehicle's 10 Hz (``dse-plan --realtime``), so the prefetch thread
builds the next window in the time between cycles; ``--back-to-back`` plans them without pause
(the prefetch then competes with the next cycle for the two cores). Targets on the 2-core dev
machine: inference <= 10 ms; at P = 16,384 the full cycle <= 50 ms at the 99th percentile and
its p99 <= 1.3 x its median (issue 17).

Usage: python benchmarks/cycle_latency.py [--model ENCODER.pt|.pt2 ...] [--cycles 200]
       [--repeats 3] [--policies 4096 16384] [--threads 2] [--inference-threads 1]
       [--formats torchscript aoti] [--prefetch on off] [--back-to-back]
Without --model it trains a tiny PIDIRL encoder first (the default course, 20 s of calm driving
at 1,024 policies, one epoch, K = 256; the weights do not change the latency) and exports it in
every format of --formats (the AOTInductor compile takes a minute). Not a test.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def tiny_encoders(root: Path, method: str, formats: list[str]) -> list[Path]:
    from dse.data.scenario import write_scenario
    from dse.irl.export import ENCODER_FORMATS, ExportConfig, export_run
    from dse.irl.train import TrainConfig, train
    from dse.sim.course import default_course
    from dse.sim.driver import DriverStyle, drive
    from dse.sim.playback import PlaybackConfig, build_buffer

    scenario = default_course()
    path = root / "course.json"
    write_scenario(scenario, path)
    drives = [drive(scenario, DriverStyle.calm(), seed=0, max_time_s=20.0)]
    buffer = root / "buffer"
    build_buffer(path, scenario, drives, buffer, PlaybackConfig(policies=1024), progress=False)
    config = TrainConfig(method=method, epochs=1, test_split=None, progress=False)
    train(buffer, config, root / "run")
    out = []
    for fmt in formats:
        path = root / fmt / ("encoder" + ENCODER_FORMATS[fmt])
        out.append(Path(export_run(root / "run", path, ExportConfig(format=fmt))["path"]))
    return out


def run(
    exe: Path,
    scenario: Path,
    out: Path,
    policies: int,
    args: argparse.Namespace,
    model: Path | None,
    prefetch: bool,
) -> dict[str, np.ndarray]:
    from dse.data.trajectory import read_trajectory

    cmd = [str(exe), str(scenario), "--out", str(out), "--cycles", str(args.cycles)]
    cmd += ["--policies", str(policies), "--threads", str(args.threads)]
    cmd += [] if prefetch else ["--no-map-prefetch"]
    cmd += [] if args.back_to_back else ["--realtime"]
    if model is not None:
        cmd += ["--reward", str(model), "--inference-threads", str(args.inference_threads)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr.strip()[-1000:]}")
    traj = read_trajectory(out / "trajectory.csv")
    # The first cycle builds the feature map and loads the model: reported, not pooled.
    return {k: traj[k][1:] for k in ("total_ms", "inference_ms")}


def stats(x: np.ndarray) -> tuple[float, float]:
    return float(np.median(x)), float(np.quantile(x, 0.99))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--model", type=Path, nargs="+", default=None, help="exported encoders (.pt / .pt2)"
    )
    parser.add_argument(
        "--formats",
        nargs="+",
        default=["torchscript", "aoti"],
        choices=["torchscript", "aoti"],
        help="runtimes of the tiny encoder (without --model)",
    )
    parser.add_argument("--method", default="pidirl", choices=["pidirl", "pidirl-set"])
    parser.add_argument("--cycles", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--policies", type=int, nargs="+", default=[4096, 16384])
    parser.add_argument("--threads", type=int, default=2, help="planner threads")
    parser.add_argument("--inference-threads", type=int, default=1, help="libtorch threads")
    parser.add_argument(
        "--prefetch",
        nargs="+",
        default=["on", "off"],
        choices=["on", "off"],
        help="the map prefetch thread (dse-plan --no-map-prefetch for off)",
    )
    parser.add_argument(
        "--back-to-back",
        action="store_true",
        help="plan the cycles back to back instead of at the vehicle's 10 Hz (dse-plan --realtime)",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()

    from dse.data.scenario import write_scenario
    from dse.sim.course import default_course
    from dse.util.executables import dse_plan_executable

    exe = dse_plan_executable()
    results: list[dict[str, object]] = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        models = args.model or tiny_encoders(root, args.method, args.formats)
        scenario = root / "course_bench.json"
        write_scenario(default_course(), scenario)
        names = ", ".join(str(m) for m in models)
        print(f"models {names}; {args.cycles} cycles x {args.repeats} repeats, dse-plan {exe}")
        header = (
            f"{'P':>6} | {'prefetch':<8} | {'reward':<11} | {'cycle med / p99 ms':>18} | "
            f"{'p99/med':>7} | {'inference med / p99 ms':>22} | vs baseline (median)"
        )
        print(header)
        print("-" * len(header))
        rewards: list[Path | None] = [None, *models]
        for p in args.policies:
            for prefetch in args.prefetch:
                total: dict[Path | None, list[np.ndarray]] = {m: [] for m in rewards}
                inference: dict[Path | None, list[np.ndarray]] = {m: [] for m in rewards}
                for r in range(args.repeats):  # interleaved: every reward once per repeat
                    for i, m in enumerate(rewards):
                        out = root / f"{p}_{prefetch}_{r}_{i}"
                        f = run(exe, scenario, out, p, args, m, prefetch == "on")
                        total[m].append(f["total_ms"])
                        inference[m].append(f["inference_ms"])
                bm, _ = stats(np.concatenate(total[None]))
                for m in rewards:
                    fm, fp = stats(np.concatenate(total[m]))
                    runtime = (
                        "none" if m is None else "aoti" if m.suffix == ".pt2" else "torchscript"
                    )
                    row = {
                        "policies": p,
                        "prefetch": prefetch == "on",
                        "realtime": not args.back_to_back,
                        "runtime": runtime,
                        "model": None if m is None else str(m),
                        "cycle_ms_median": fm,
                        "cycle_ms_p99": fp,
                        "p99_over_median": fp / fm,
                        "ratio_median": fm / bm,
                        "cycle_target_met": p != 16384 or fp <= 50.0,
                        "p99_target_met": fp <= 1.3 * fm,
                    }
                    inf = ""
                    if m is not None:
                        im, ip = stats(np.concatenate(inference[m]))
                        row |= {
                            "inference_ms_median": im,
                            "inference_ms_p99": ip,
                            "inference_target_met": ip <= 10.0,
                        }
                        inf = f"{im:>10.2f} / {ip:>9.2f}"
                    results.append(row)
                    print(
                        f"{p:>6} | {prefetch:<8} | {runtime:<11} | {fm:>7.2f} / {fp:>8.2f} | "
                        f"{fp / fm:>7.2f} | {inf:>22} | {fm / bm:.2f}"
                    )
    print(
        "targets: inference p99 <= 10 ms; at P = 16384 the full cycle p99 <= 50 ms and "
        "p99 <= 1.3 x median (issue 17, with the map prefetch):"
    )
    for row in results:
        line = f"  P = {row['policies']}, prefetch {'on' if row['prefetch'] else 'off'}, "
        line += f"{row['runtime']}:"
        if "inference_target_met" in row:
            line += f" inference {'met' if row['inference_target_met'] else 'MISSED'}"
        if row["policies"] == 16384:
            line += f" cycle {'met' if row['cycle_target_met'] else 'MISSED'},"
            line += f" p99/median {'met' if row['p99_target_met'] else 'MISSED'}"
        print(line)
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
