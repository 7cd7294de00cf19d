"""Time of a full default reproduction: every inverse-RL method trained for ``--target-epochs``
(150) epochs with the default TrainConfig on the default demo buffer (``dse demo``: P = 1024,
three calm drives), each run as ``dse train`` does it: data loading, the epoch-0 evaluation,
then per epoch the training pass, train / test ED and NLL, a checkpoint and the metrics files.

Usage: python benchmarks/reproduce.py --buffer runs/demo/buffer [--epochs 3] [--target-epochs 150]
    [--methods piirl,...] [--threads 2] [--keep DIR]

By default every method trains ``--epochs`` epochs only and the 150-epoch time is an
EXTRAPOLATION, printed as such: the measured setup (until the epoch-0 row is logged) plus
``target_epochs`` times the mean wall time of one epoch (from the ``elapsed_s`` of the metrics
rows, epochs 1..E: so training, evaluation, checkpoint and metrics writes are all in it). With
``--epochs`` equal to ``--target-epochs`` the figure is measured end to end. Not a test.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from dse.irl.train import METHODS, TrainConfig, train

TARGET_S = 30 * 60.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--buffer", type=Path, required=True, help="the default demo buffer")
    parser.add_argument("--epochs", type=int, default=3, help="epochs timed per method (>= 2)")
    parser.add_argument("--target-epochs", type=int, default=150)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--threads", type=int, default=None, help="default: TrainConfig's")
    parser.add_argument("--keep", type=Path, default=None, help="keep the runs in this folder")
    args = parser.parse_args()
    if args.epochs < 2:
        parser.error("--epochs must be >= 2 (one epoch interval is needed for the slope)")
    measured = args.epochs >= args.target_epochs
    total = 0.0
    print(
        f"buffer {args.buffer}, {os.cpu_count()} cores, load average "
        f"{os.getloadavg()[0]:.1f}; {args.epochs} epochs timed per method"
    )
    head = ("method", "setup s", "s/epoch", "train s", "eval s", "total s")
    print(f"{head[0]:<16} {head[1]:>8} {head[2]:>8} {head[3]:>8} {head[4]:>7} {head[5]:>9}")
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        for method in args.methods.split(","):
            options = {"threads": args.threads} if args.threads else {}
            config = TrainConfig(method=method, epochs=args.epochs, progress=False, **options)
            t0 = time.perf_counter()
            result = train(args.buffer, config, root / method)
            wall = time.perf_counter() - t0
            rows = result.metrics
            setup = rows[0]["elapsed_s"]
            per_epoch = (rows[-1]["elapsed_s"] - rows[1]["elapsed_s"]) / (len(rows) - 2)
            # epoch 1 is timed from the end of epoch 0's row; the slope is over epochs 2..E
            train_s = sum(r["seconds"] for r in rows[2:]) / (len(rows) - 2)
            eval_s = sum(r["eval_seconds"] for r in rows[2:]) / (len(rows) - 2)
            run_total = wall if measured else setup + args.target_epochs * per_epoch
            total += run_total
            print(
                f"{method:<16} {setup:>8.1f} {per_epoch:>8.2f} {train_s:>8.2f} {eval_s:>7.2f} "
                f"{run_total:>9.0f}",
                flush=True,
            )
    label = "measured" if measured else f"EXTRAPOLATED from {args.epochs} timed epochs per method"
    print(
        f"full reproduction ({args.target_epochs} epochs x {len(args.methods.split(','))} "
        f"methods): {total / 60:.1f} min ({label}); {total / TARGET_S:.2f} x the 30 min target"
    )


if __name__ == "__main__":
    main()
