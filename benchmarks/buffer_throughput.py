"""Buffer build throughput: playback cycles per second at P = 4,096 with 1 and 2 worker
processes (the default course, one human drive cut to --seconds of driving), with the local
executor and, with --executor local ray, Ray tasks on a local Ray of 2 CPUs (started before the
timing; its start is printed apart), and the ratios measured in the same run.

Usage: python benchmarks/buffer_throughput.py [--seconds 60] [--policies 4096] [--repeats 2]
                                              [--executor local ray]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from dse.data.scenario import write_scenario
from dse.sim.course import default_course
from dse.sim.driver import DriverStyle, drive
from dse.sim.playback import PlaybackConfig, build_buffer
from dse.util.workers import EXECUTORS, Executor


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="seconds of driving")
    parser.add_argument("--policies", type=int, default=4096)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--executor", nargs="+", default=["local"], choices=EXECUTORS)
    args = parser.parse_args()
    course = default_course()
    odo = drive(course, DriverStyle.calm(), seed=0, max_time_s=args.seconds + 5.0)
    config = PlaybackConfig(policies=args.policies)
    if "ray" in args.executor:
        import ray

        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        t0 = time.perf_counter()
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        print(f"local Ray of 2 CPUs started in {time.perf_counter() - t0:.1f} s")
    runs = [(e, w) for e in args.executor for w in (1, 2)]
    rates: dict[tuple[str, int], list[float]] = {r: [] for r in runs}
    with tempfile.TemporaryDirectory() as tmp:
        scenario = Path(tmp) / "course.json"
        write_scenario(course, scenario)
        for r in range(args.repeats):
            for kind, workers in runs:
                out = Path(tmp) / f"buf-{kind}-{workers}-{r}"
                s = build_buffer(
                    scenario, course, [odo], out, config, workers, False, executor=Executor(kind)
                )
                rates[(kind, workers)].append(s["cycles_per_s"])
                cycles = s["cycles"]
    med = {k: statistics.median(v) for k, v in rates.items()}
    print(
        f"buffer_throughput: P = {args.policies}, {cycles} cycles per build, "
        f"median of {args.repeats}"
    )
    print(f"{'executor':>8} {'workers':>8} {'cycles/s':>10} {'vs local 1':>11}")
    for kind, workers in runs:
        ratio = med[(kind, workers)] / med[("local", 1)] if ("local", 1) in med else float("nan")
        print(f"{kind:>8} {workers:>8} {med[(kind, workers)]:>10.1f} {ratio:>11.2f}")
    for kind in args.executor:
        print(f"{kind}: 2-worker speed-up {med[(kind, 2)] / med[(kind, 1)]:.2f}x")


if __name__ == "__main__":
    main()
