"""Planner throughput: median ms per cycle and policy-steps per second for P = 4,096, 16,384 and
65,536 policies (5 s horizon at 0.1 s, all 15 features), with the scaling ratio against the
smallest P measured in the same run, on 1 and on all threads.

Usage: python benchmarks/planner_throughput.py [--repeats 30] [--scenario PATH]
Not a test: timings are medians over repeated cycles on a warm planner (the feature map is built
once before timing and its build time is reported separately).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

import dse

HERE = Path(__file__).resolve().parent
DEFAULT_SCENARIO = HERE.parent / "tests" / "data" / "straight.json"


def measure(scenario: dse.Scenario, policies: int, threads: int, repeats: int) -> dict[str, float]:
    params = dse.PlannerParams()
    params.tree.branching = dse.PolicyTreeParams.branching_for(policies)
    params.num_threads = threads
    planner = dse.Planner(scenario, params)
    theta = np.asarray(dse.default_theta())
    state = scenario.ego
    first = planner.plan(state, theta, 0.0)  # builds the map window
    cycle_ms, wall_ms = [], []
    for i in range(repeats):
        t0 = time.perf_counter()
        ps = planner.plan(state, theta, 0.1 * (i + 1))
        wall_ms.append((time.perf_counter() - t0) * 1e3)
        cycle_ms.append(ps.timing.total_ms)
    median = statistics.median(cycle_ms)
    steps = policies * planner.num_steps
    return {
        "policies": policies,
        "threads": threads,
        "median_ms": median,
        "p90_ms": float(np.percentile(cycle_ms, 90)),
        "wall_median_ms": statistics.median(wall_ms),
        "policy_steps_per_s": steps / (median / 1e3),
        "map_build_ms": first.timing.map_ms,
        "valid_fraction": first.num_valid / policies,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    parser.add_argument("--policies", type=int, nargs="+", default=[4096, 16384, 65536])
    args = parser.parse_args()
    scenario = dse.Scenario.load(str(args.scenario))
    cores = os.cpu_count() or 1
    rows = []
    for threads in sorted({1, min(2, cores), cores}):
        base = None
        for p in args.policies:
            r = measure(scenario, p, threads, args.repeats)
            base = base or r
            r["scaling"] = (r["median_ms"] / base["median_ms"]) / (p / base["policies"])
            rows.append(r)
    print(
        f"planner_throughput on {args.scenario.name}: 5 s horizon, dt 0.1 s, 15 features, "
        f"{args.repeats} cycles each, {cores} cores"
    )
    print(
        f"{'P':>7} {'threads':>7} {'median ms':>10} {'p90 ms':>8} {'M policy-steps/s':>17} "
        f"{'time/P ratio':>12} {'map build ms':>12} {'valid':>6}"
    )
    for r in rows:
        print(
            f"{r['policies']:>7} {r['threads']:>7} {r['median_ms']:>10.2f} {r['p90_ms']:>8.2f} "
            f"{r['policy_steps_per_s'] / 1e6:>17.1f} {r['scaling']:>12.2f} "
            f"{r['map_build_ms']:>12.1f} {r['valid_fraction']:>6.2f}"
        )
    print("time/P ratio: (median / median at the smallest P) / (P / smallest P); 1.0 = linear.")


if __name__ == "__main__":
    main()
