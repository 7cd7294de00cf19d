"""Training throughput: cycles per second of one training epoch for every method, and of the
online evaluation pass that follows each epoch (ED / NLL over the split).

Usage: python benchmarks/train_throughput.py [--buffer DIR] [--methods piirl,pidirl] [--threads 1]
Without --buffer it builds a small buffer first (the default course, 60 s of calm driving at 256
policies, into a temporary folder; the build time is not part of the figures). Not a test.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from dse.irl.data import action_scale, load_cycles
from dse.irl.maths import FeatureScale
from dse.irl.registry import METHODS
from dse.irl.train import TrainConfig, build_model, make_optimizer, run_epoch


def small_buffer(root: Path) -> Path:
    from dse.data.scenario import write_scenario
    from dse.sim.course import default_course
    from dse.sim.driver import DriverStyle, drive
    from dse.sim.playback import PlaybackConfig, build_buffer

    scenario = default_course()
    path = root / "course.json"
    write_scenario(scenario, path)
    drives = [drive(scenario, DriverStyle.calm(), seed=0, max_time_s=60.0)]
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--buffer", type=Path, default=None)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batch-size", type=int, default=32)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        buffer = args.buffer or small_buffer(Path(tmp))
        print(f"buffer {buffer}, {args.threads} thread(s), batch {args.batch_size}")
        print(f"{'method':<16} {'train cycles/s':>15} {'eval cycles/s':>14} {'s/epoch':>8}")
        for method in args.methods.split(","):
            r = measure(Path(buffer), method, args.threads, args.batch_size)
            print(
                f"{method:<16} {r['train_cycles_per_s']:>15.0f} {r['eval_cycles_per_s']:>14.0f} "
                f"{r['epoch_s']:>8.2f}   ({r['targets']} train cycles x {r['policies']} policies)"
            )


if __name__ == "__main__":
    main()
