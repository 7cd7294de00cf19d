"""Time of a full default reproduction: every inverse-RL method trained for ``--target-epochs``
(150) epochs with the default TrainConfig on the default demo buffer (``dse demo``: P = 1024,
three calm drives), each run as ``dse train`` does it: data loading, the epoch-0 evaluation,
then per epoch the training pass, train / test ED and NLL, a checkpoint and the metrics files.

Usage: python benchmarks/reproduce.py --buffer runs/demo/buffer [--epochs 3] [--target-epochs 150]
    [--methods piirl,...] [--threads 2] [--keep DIR] [--jobs 2]

By default every method trains ``--epochs`` epochs only and the 150-epoch time is an
EXTRAPOLATION, printed as such: the measured setup (until the epoch-0 row is logged) plus
``target_epochs`` times the mean wall time of one epoch (from the ``elapsed_s`` of the metrics
rows, epochs 1..E: so training, evaluation, checkpoint and metrics writes are all in it). With
``--epochs`` equal to ``--target-epochs`` the figure is measured end to end. Not a test.

``--jobs J`` trains J methods at a time in separate processes (one torch thread each is the
default then: on two cores, two single-threaded runs use them better than one run with two
threads); the reproduction time is then the wall time of that schedule (methods taken longest
first), measured or extrapolated from the per-method figures, which were themselves timed with
J runs sharing the machine.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from dse.irl.registry import METHODS
from dse.irl.train import TrainConfig, train

TARGET_S = 30 * 60.0


def time_method(
    method: str, buffer: Path, epochs: int, target_epochs: int, threads: int | None, root: Path
) -> dict[str, float]:
    """Trains one method for ``epochs`` epochs; its setup, per-epoch and total (measured or
    extrapolated to ``target_epochs``) seconds."""
    options = {"threads": threads} if threads else {}
    config = TrainConfig(method=method, epochs=epochs, progress=False, **options)
    t0 = time.perf_counter()
    result = train(buffer, config, root / method)
    wall = time.perf_counter() - t0
    rows = result.metrics
    setup = rows[0]["elapsed_s"]
    # epoch 1 is timed from the end of epoch 0's row; the slope is over epochs 2..E
    per_epoch = (rows[-1]["elapsed_s"] - rows[1]["elapsed_s"]) / (len(rows) - 2)
    return {
        "setup": setup,
        "per_epoch": per_epoch,
        "train": sum(r["seconds"] for r in rows[2:]) / (len(rows) - 2),
        "eval": sum(r["eval_seconds"] for r in rows[2:]) / (len(rows) - 2),
        "total": wall if epochs >= target_epochs else setup + target_epochs * per_epoch,
    }


def makespan(totals: list[float], jobs: int) -> float:
    """Wall time of running the runs ``totals`` on ``jobs`` workers, longest first."""
    workers = [0.0] * jobs
    for t in sorted(totals, reverse=True):
        workers[workers.index(min(workers))] += t
    return max(workers)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--buffer", type=Path, required=True, help="the default demo buffer")
    parser.add_argument("--epochs", type=int, default=3, help="epochs timed per method (>= 2)")
    parser.add_argument("--target-epochs", type=int, default=150)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--threads", type=int, default=None, help="default: TrainConfig's")
    parser.add_argument("--keep", type=Path, default=None, help="keep the runs in this folder")
    parser.add_argument("--jobs", type=int, default=1, help="methods trained at a time")
    args = parser.parse_args()
    if args.epochs < 2:
        parser.error("--epochs must be >= 2 (one epoch interval is needed for the slope)")
    if args.jobs < 1:
        parser.error("--jobs must be >= 1")
    measured = args.epochs >= args.target_epochs
    methods = args.methods.split(",")
    threads = args.threads if args.threads else (1 if args.jobs > 1 else None)
    print(
        f"buffer {args.buffer}, {os.cpu_count()} cores, load average "
        f"{os.getloadavg()[0]:.1f}; {args.epochs} epochs timed per method, {args.jobs} at a time"
    )
    head = ("method", "setup s", "s/epoch", "train s", "eval s", "total s")
    print(f"{head[0]:<16} {head[1]:>8} {head[2]:>8} {head[3]:>8} {head[4]:>7} {head[5]:>9}")
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            futures = {
                m: pool.submit(
                    time_method, m, args.buffer, args.epochs, args.target_epochs, threads, root
                )
                for m in methods
            }
            results = {m: f.result() for m, f in futures.items()}
        wall = time.perf_counter() - t0
    for m, r in results.items():
        print(
            f"{m:<16} {r['setup']:>8.1f} {r['per_epoch']:>8.2f} {r['train']:>8.2f} "
            f"{r['eval']:>7.2f} {r['total']:>9.0f}"
        )
    total = wall if measured else makespan([r["total"] for r in results.values()], args.jobs)
    label = "measured" if measured else f"EXTRAPOLATED from {args.epochs} timed epochs per method"
    print(
        f"full reproduction ({args.target_epochs} epochs x {len(methods)} methods, {args.jobs} "
        f"at a time, torch threads {threads or 'default'}): {total / 60:.1f} min ({label}); "
        f"{total / TARGET_S:.2f} x the 30 min target"
    )


if __name__ == "__main__":
    main()
