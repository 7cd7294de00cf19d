"""Planner throughput: median ms per cycle and policy-steps per second for P = 4,096, 16,384 and
65,536 policies (5 s horizon at 0.1 s, all 15 features), with the scaling ratio against the
smallest P measured in the same run, on 1 and on all threads, for each rollout kernel (the
scalar reference and the vectorised ones this CPU runs), with each kernel's speed-up over the
scalar kernel. The kernels take turns in rounds of consecutive cycles (each round after one
untimed cycle that warms the caches for it: a 16,384-policy tree's states alone are 20 MB), so
that a change in the machine's load shifts them alike.

Usage: python benchmarks/planner_throughput.py [--repeats 30] [--scenario PATH]
           [--policies 4096 16384 65536] [--kernels scalar sse2 avx2]
Not a test: timings are medians over repeated cycles on a warm planner (the feature map is built
once before timing and its build time is reported separately).
"""

from __future__ import annotations

import argparse
import os
import statistics
from pathlib import Path

import numpy as np

import dse

HERE = Path(__file__).resolve().parent
DEFAULT_SCENARIO = HERE.parent / "tests" / "data" / "straight.json"
ROUNDS = 5  # turns of the kernels, each of repeats / ROUNDS consecutive cycles


def measure(
    scenario: dse.Scenario, policies: int, threads: int, repeats: int, kernels: list[str]
) -> list[dict[str, float | str]]:
    planners = {}
    for name in kernels:
        params = dse.PlannerParams()
        params.tree.branching = dse.PolicyTreeParams.branching_for(policies)
        params.num_threads = threads
        params.rollout = getattr(dse.RolloutKernel, name.upper())
        planners[name] = dse.Planner(scenario, params)
    theta = np.asarray(dse.default_theta())
    state = scenario.ego
    first = {k: p.plan(state, theta, 0.0) for k, p in planners.items()}  # builds the map window
    cycle_ms: dict[str, list[float]] = {k: [] for k in kernels}
    rounds = min(ROUNDS, repeats)
    for r in range(rounds):
        for k, planner in planners.items():
            planner.plan(state, theta, 0.05)  # warms the caches for this kernel, not timed
            for i in range(r, repeats, rounds):
                cycle_ms[k].append(planner.plan(state, theta, 0.1 * (i + 1)).timing.total_ms)
    steps = policies * planners[kernels[0]].num_steps
    rows: list[dict[str, float | str]] = []
    for k in kernels:
        median = statistics.median(cycle_ms[k])
        rows.append(
            {
                "kernel": k,
                "policies": policies,
                "threads": threads,
                "median_ms": median,
                "p90_ms": float(np.percentile(cycle_ms[k], 90)),
                "policy_steps_per_s": steps / (median / 1e3),
                "speedup": statistics.median(cycle_ms[kernels[0]]) / median,
                "map_build_ms": first[k].timing.map_ms,
                "valid_fraction": first[k].num_valid / policies,
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    parser.add_argument("--policies", type=int, nargs="+", default=[4096, 16384, 65536])
    available = [
        k
        for k in ("scalar", "sse2", "avx2")
        if dse.cpu_supports(getattr(dse.RolloutKernel, k.upper()))
    ]
    parser.add_argument(
        "--kernels",
        nargs="+",
        choices=["scalar", "sse2", "avx2"],
        default=available,
        help="rollout kernels; the first is the speed-up's baseline (default: %(default)s)",
    )
    args = parser.parse_args()
    scenario = dse.Scenario.load(str(args.scenario))
    cores = os.cpu_count() or 1
    rows = []
    for threads in sorted({1, min(2, cores), cores}):
        base: dict[str, float] = {}
        for p in args.policies:
            for r in measure(scenario, p, threads, args.repeats, args.kernels):
                k = str(r["kernel"])
                base.setdefault(k, float(r["median_ms"]) / p)
                r["scaling"] = float(r["median_ms"]) / p / base[k]
                rows.append(r)
    print(
        f"planner_throughput on {args.scenario.name}: 5 s horizon, dt 0.1 s, 15 features, "
        f"{args.repeats} cycles each, {cores} cores, kernels {', '.join(args.kernels)} "
        f"(auto = {dse.Planner(scenario, dse.PlannerParams()).rollout_kernel.name.lower()})"
    )
    print(
        f"{'P':>7} {'threads':>7} {'kernel':>7} {'median ms':>10} {'p90 ms':>8} "
        f"{'M policy-steps/s':>17} {'speed-up':>9} {'time/P ratio':>12} {'map build ms':>12} "
        f"{'valid':>6}"
    )
    for r in rows:
        print(
            f"{r['policies']:>7} {r['threads']:>7} {r['kernel']:>7} {r['median_ms']:>10.2f} "
            f"{r['p90_ms']:>8.2f} {float(r['policy_steps_per_s']) / 1e6:>17.1f} "
            f"{r['speedup']:>9.2f} {r['scaling']:>12.2f} {r['map_build_ms']:>12.1f} "
            f"{r['valid_fraction']:>6.2f}"
        )
    print(
        f"speed-up: the {args.kernels[0]} kernel's median / this kernel's, same cycles, "
        "in turns; time/P ratio: (median / median at the smallest P) / (P / smallest P), "
        "per kernel; 1.0 = linear."
    )


if __name__ == "__main__":
    main()
