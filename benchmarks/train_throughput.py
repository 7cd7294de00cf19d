"""Training throughput: cycles per second of one training epoch for every method, and of the
online evaluation pass that follows each epoch (ED / NLL over the split); with --processes, whole
``dse train`` runs as data-parallel groups of 1 and 2 processes (torchrun, gloo), their median
epoch time, train cycles/s and each process's peak resident memory beside the in-memory size of
the split it loads; with --stream-mb, each group also streams its splits from the buffer in
windows of at most that many MB (``dse train --stream-mb``, dse.irl.stream), the largest window
it read beside.

Usage: python benchmarks/train_throughput.py [--buffer DIR] [--methods piirl,pidirl] [--threads 1]
                                             [--processes 1 2] [--epochs 3] [--seconds 60]
                                             [--stream-mb 64] [--stream-read-ahead]
Without --buffer it builds a small buffer first (the default course, --seconds of calm driving at
256 policies, into a temporary folder; the build time is not part of the figures). Not a test.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from dse.irl.data import action_scale, load_cycles
from dse.irl.maths import FeatureScale
from dse.irl.registry import METHODS
from dse.irl.stream import data_bytes
from dse.irl.train import TrainConfig, build_model, make_optimizer, run_epoch


def small_buffer(root: Path, seconds: float = 60.0) -> Path:
    from dse.data.scenario import write_scenario
    from dse.sim.course import default_course
    from dse.sim.driver import DriverStyle, drive
    from dse.sim.playback import PlaybackConfig, build_buffer

    scenario = default_course()
    path = root / "course.json"
    write_scenario(scenario, path)
    drives = [drive(scenario, DriverStyle.calm(), seed=0, max_time_s=seconds)]
    out = root / "buffer"
    build_buffer(path, scenario, drives, out, PlaybackConfig(policies=256), workers=1)
    return out


def measure(buffer: Path, method: str, threads: int, batch_size: int) -> dict[str, float]:
    torch.set_num_threads(threads)
    config = TrainConfig(method=method, batch_size=batch_size, progress=False).resolved()
    data = load_cycles(buffer, "train", subset=config.subset if config.deep else None)
    scale = FeatureScale.from_features(data.features, data.valid)
    model = build_model(config, scale, action_scale(data) if config.deep else None)
    optimizer = make_optimizer(model, float(config.lr or 1e-3))
    t0 = time.perf_counter()
    run_epoch(model, optimizer, data, config.batch_size, seed=0)
    train_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.eval()
    model.score(data)
    eval_s = time.perf_counter() - t0
    targets = int(data.target.sum())
    return {
        "targets": targets,
        "policies": data.policies,
        "train_cycles_per_s": targets / train_s,
        "eval_cycles_per_s": len(data) / eval_s,
        "epoch_s": train_s + eval_s,
    }


# Runs a command and prints the peak resident memory (KiB) of its largest descendant process.
_PEAK_RSS = (
    "import resource, subprocess, sys; r = subprocess.run(sys.argv[1:]).returncode; "
    "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(r)"
)


def split_bytes(buffer: Path, method: str) -> int:
    """Bytes of the train split's tensors as ``dse train`` holds them in memory."""
    config = TrainConfig(method=method, progress=False).resolved()
    return data_bytes(load_cycles(buffer, "train", subset=config.subset if config.deep else None))


def measure_group(
    buffer: Path,
    method: str,
    processes: int,
    threads: int,
    epochs: int,
    out: Path,
    stream_mb: float = 0.0,
    read_ahead: bool = False,
) -> dict[str, float]:
    """One ``dse train`` run as a torchrun group of ``processes`` (every train cycle fitted, no
    test split; streamed in windows of ``stream_mb`` MB, 0: in memory): the median epoch's
    training seconds and the median seconds of the evaluation after it, train cycles/s, the
    peak RSS of one process and the largest window read (MB; 0 in memory); ``read_ahead``:
    the next window read on a background thread (``--stream-read-ahead``)."""
    run = out / f"{method}_{processes}_{stream_mb:g}{'_ahead' if read_ahead else ''}"
    launch = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
    launch += ["--nproc-per-node", str(processes), "-m", "dse", "train", str(buffer)]
    launch += ["--method", method, "--epochs", str(epochs), "--threads", str(threads)]
    launch += ["--validation", "0", "--test-split", "none", "--no-progress", "--out", str(run)]
    launch += ["--stream-mb", str(stream_mb)] + (["--stream-read-ahead"] if read_ahead else [])
    proc = subprocess.run(
        [sys.executable, "-c", _PEAK_RSS, *launch], capture_output=True, text=True
    )
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(launch)} failed:\n{proc.stderr[-6000:]}")
    rows = json.loads((run / "metrics.json").read_text())[1:]
    cycles = int(json.loads((run / "config.json").read_text())["train_cycles"])
    epoch_s = statistics.median(r["seconds"] for r in rows)
    stream = json.loads((run / "selection.json").read_text())["stream"]
    return {
        "epoch_s": epoch_s,
        "eval_s": statistics.median(r["eval_seconds"] for r in rows),
        "cycles_per_s": cycles / epoch_s,
        "peak_rss_mb": int(proc.stdout.split()[-1]) / 1024,
        "window_mb": stream["train"]["peak_bytes"] / 2**20 if stream else 0.0,
    }


def groups(
    buffer: Path,
    methods: list[str],
    processes: list[int],
    threads: int,
    epochs: int,
    stream_mb: float,
    read_ahead: bool = False,
) -> None:
    print(f"\ndata-parallel groups: {threads} thread(s) per process, {epochs} epochs each")
    print(
        f"{'method':<16} {'data':>18} {'procs':>5} {'s/epoch':>8} {'eval s':>7} {'cycles/s':>9} "
        f"{'vs 1':>5} {'peak RSS MB/proc':>17} {'split MB':>9} {'window MB':>10}"
    )
    modes = [(0.0, False)]
    if stream_mb > 0:
        modes += [(stream_mb, False)] + ([(stream_mb, True)] if read_ahead else [])
    with tempfile.TemporaryDirectory() as tmp:
        for method in methods:
            size = split_bytes(buffer, method) / 2**20
            for mode, ahead in modes:
                base = None
                data = f"stream {mode:g} MB" if mode else "in memory"
                data += " ahead" if ahead else ""
                for n in processes:
                    r = measure_group(buffer, method, n, threads, epochs, Path(tmp), mode, ahead)
                    base = base or r["cycles_per_s"]
                    print(
                        f"{method:<16} {data:>18} {n:>5} {r['epoch_s']:>8.2f} {r['eval_s']:>7.2f} "
                        f"{r['cycles_per_s']:>9.0f} {r['cycles_per_s'] / base:>5.2f} "
                        f"{r['peak_rss_mb']:>17.0f} {size:>9.1f} {r['window_mb']:>10.1f}"
                    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--buffer", type=Path, default=None)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--processes", type=int, nargs="*", default=[], help="e.g. 1 2")
    parser.add_argument("--epochs", type=int, default=3, help="epochs of each group run")
    parser.add_argument("--seconds", type=float, default=60.0, help="driving of the built buffer")
    parser.add_argument(
        "--stream-mb", type=float, default=0.0, help="groups: also streamed in windows of N MB"
    )
    parser.add_argument(
        "--stream-read-ahead",
        action="store_true",
        help="groups: also streamed with the next window read ahead (windows of half the cap)",
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        buffer = args.buffer or small_buffer(Path(tmp), args.seconds)
        print(f"buffer {buffer}, {args.threads} thread(s), batch {args.batch_size}")
        print(f"{'method':<16} {'train cycles/s':>15} {'eval cycles/s':>14} {'s/epoch':>8}")
        for method in args.methods.split(","):
            r = measure(Path(buffer), method, args.threads, args.batch_size)
            print(
                f"{method:<16} {r['train_cycles_per_s']:>15.0f} {r['eval_cycles_per_s']:>14.0f} "
                f"{r['epoch_s']:>8.2f}   ({r['targets']} train cycles x {r['policies']} policies)"
            )
        if args.processes:
            groups(
                Path(buffer),
                args.methods.split(","),
                args.processes,
                args.threads,
                args.epochs,
                args.stream_mb,
                args.stream_read_ahead,
            )


if __name__ == "__main__":
    main()
