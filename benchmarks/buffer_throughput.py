"""Buffer build throughput: playback cycles per second at P = 4,096 with 1 and 2 worker
processes (the default course, one human drive cut to --seconds of driving), and the ratio of
the two measured in the same run.

Usage: python benchmarks/buffer_throughput.py [--seconds 60] [--policies 4096] [--repeats 2]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

from dse.data.scenario import write_scenario
from dse.sim.course import default_course
from dse.sim.driver import DriverStyle, drive
from dse.sim.playback import PlaybackConfig, build_buffer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="seconds of driving")
    parser.add_argument("--policies", type=int, default=4096)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    course = default_course()
    odo = drive(course, DriverStyle.calm(), seed=0, max_time_s=args.seconds + 5.0)
    config = PlaybackConfig(policies=args.policies)
    rates: dict[int, list[float]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        scenario = Path(tmp) / "course.json"
        write_scenario(course, scenario)
        for r in range(args.repeats):
            for workers in (1, 2):
                out = Path(tmp) / f"buf-{workers}-{r}"
                s = build_buffer(scenario, course, [odo], out, config, workers, progress=False)
                rates[workers].append(s["cycles_per_s"])
                cycles = s["cycles"]
    med = {w: statistics.median(v) for w, v in rates.items()}
    print(
        f"buffer_throughput: P = {args.policies}, {cycles} cycles per build, "
        f"median of {args.repeats}"
    )
    print(f"{'workers':>8} {'cycles/s':>10}")
    for w in (1, 2):
        print(f"{w:>8} {med[w]:>10.1f}")
    print(f"2-worker speed-up: {med[2] / med[1]:.2f}x (target: >= 20 cycles/s with 2 workers)")


if __name__ == "__main__":
    main()
