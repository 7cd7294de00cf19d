"""dse against Frenetix: ms per planning cycle at matched trajectory counts (4,000 / 16,000 /
65,536; 16,000 is the headline) on the same 5 s horizon at 0.1 s (50 steps) and the same road,
dse on 1 and 2 threads, Frenetix serial and in its concurrent mode, all in one run.

dse (``Planner.plan``, timed by its C++ ``PlanTiming.total_ms``): samples a policy tree of 4
control points x (steering, acceleration) with the branching split over the 4 levels (product =
the count), rolls it out with the kinematic bicycle model (shared prefixes once), computes the
15 PI features of every policy over the 50 steps with bilinear lookups in the distance-
transformed feature maps (centreline, lane direction, curbs, static objects; the map window is
built before timing and reused), checks validity (footprint against curbs and objects, red stop
line, physical limits), values -theta.f and selects the optimal policy.
Frenetix 0.4.0 (``TrajectoryHandler``, wall time of the C++ calls ``reset_Trajectories``,
``generate_trajectories``, ``evaluate_all_current_functions[_concurrent](True)`` and ``sort``;
the sampling matrix is built before timing): samples quartic longitudinal (end velocity 0 to
1.2 x the speed limit) x quintic lateral (end offset across both lanes) Frenet polynomials over
end times 1-5 s, converts them to Cartesian on the scenario's route centreline
(``FillCoordinates``, padded at constant speed to 5 s: 51 points), runs 4 feasibility checks,
CheckYawRateConstraint, CheckAccelerationConstraint, CheckCurvatureConstraint and
CheckCurvatureRateConstraint (dse's wheelbase, steering and acceleration limits), and on every
trajectory 18 cost functions (Calculate<name>Cost): the 14 of PLAIN_COSTS (Acceleration,
DistanceToReferencePath, Jerk, LateralAcceleration, LateralJerk, LateralVelocity,
LongitudinalAcceleration, LongitudinalJerk, LongitudinalVelocity, NegativeAcceleration,
NegativeOrientationOffset, OrientationOffset, PositiveAcceleration, PositiveOrientationOffset),
NegativeVelocityOffset, PositiveVelocityOffset and VelocityOffset (to the speed limit) and
DistanceToObstacle (the scenario's static objects). Not registered: the collision-probability
costs (they need predictions; the scenario has no road users) and LaneCenterOffset,
SteeringAngle, SteeringRate and Yaw (Frenetix 0.4.0 prints "not implemented" for them).

Usage: python benchmarks/frenetix_compare.py [--counts 4000 16000 65536] [--repeats 20]
           [--warmup 2] [--scenario PATH] [--json FILE]
Not a test. Needs ``pip install frenetix`` (optional: without it the script says so and exits
0). Ratio: Frenetix median / dse median at the same count and thread count (concurrent: against
dse on the most threads measured).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import itertools
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

import dse
from planner_throughput import DEFAULT_SCENARIO

try:
    import frenetix
    import frenetix.trajectory_functions.cost_functions as cf
    import frenetix.trajectory_functions.feasability_functions as ff
except ImportError:
    frenetix = None

V_SWITCH_MPS = 7.319  # CommonRoad vehicle 2 (Frenetix's default); dse has no such limit
# Cost functions without parameters (class Calculate<name>Cost); frenetix_setup adds the others.
PLAIN_COSTS = (
    "Acceleration DistanceToReferencePath Jerk LateralAcceleration LateralJerk LateralVelocity "
    "LongitudinalAcceleration LongitudinalJerk LongitudinalVelocity NegativeAcceleration "
    "NegativeOrientationOffset OrientationOffset PositiveAcceleration PositiveOrientationOffset"
).split()


def factors(count: int, k: int) -> list[int]:
    """`k` factors of `count`, as even as a greedy split gets them, largest first."""
    out, rest = [], count
    for i in range(k - 1):
        target = rest ** (1.0 / (k - i))
        out.append(min(d for d in range(1, rest + 1) if rest % d == 0 and d >= target - 1e-9))
        rest //= out[-1]
    return sorted([*out, rest], reverse=True)


def summary(ms: list[float], count: int) -> dict[str, float]:
    median = statistics.median(ms)
    return {
        "median_ms": median,
        "p90_ms": float(np.percentile(ms, 90)),
        "us_per_traj": median * 1e3 / count,
    }


def time_dse(scenario, count, threads, warmup, repeats, bar) -> dict:
    params = dse.PlannerParams()
    params.tree.branching = factors(count, dse.NUM_CONTROL_POINTS)
    params.num_threads = threads
    planner = dse.Planner(scenario, params)
    theta = np.asarray(dse.default_theta())
    ms = []
    for i in range(warmup + repeats):  # the first plan builds the map window
        ps = planner.plan(scenario.ego, theta, 0.1 * i)
        if i >= warmup:
            ms.append(ps.timing.total_ms)
            bar.update()
    return {
        "planner": "dse",
        "threads": threads,
        "count": ps.num_policies,
        "branching": list(params.tree.branching),
        "steps": planner.num_steps,
        "valid": ps.num_valid / ps.num_policies,
        **summary(ms, ps.num_policies),
    }


def frenetix_setup(scenario: dse.Scenario, vehicle: dse.VehicleParams, horizon: float, dt: float):
    line = scenario.route().centerline
    ref = np.array([line.point_at(s) for s in np.arange(0.0, line.length, 0.5)], np.float64)
    cosy = frenetix.CoordinateSystemWrapper(ref)
    ego = scenario.ego
    x0 = frenetix.CartesianPlannerState(np.array([ego.x, ego.y]), ego.yaw, ego.v, 0.0, 0.0)
    x0_cl = frenetix.compute_initial_state(cosy, x0, vehicle.wheelbase_m, False)
    handler = frenetix.TrajectoryHandler(dt)
    wb, steer = vehicle.wheelbase_m, vehicle.max_steer_rad
    for check in (
        ff.CheckYawRateConstraint(deltaMax=steer, wheelbase=wb, wholeTrajectory=False),
        ff.CheckAccelerationConstraint(V_SWITCH_MPS, vehicle.max_accel_mps2, False),
        ff.CheckCurvatureConstraint(deltaMax=steer, wheelbase=wb, wholeTrajectory=False),
        ff.CheckCurvatureRateConstraint(wb, vehicle.max_steer_rate_radps, False),
    ):
        handler.add_feasability_function(check)
    v_ref = scenario.road.lane(scenario.route().lane_ids[0]).speed_limit_mps
    objects = np.array([[o.x, o.y] for o in scenario.road.objects] or [[1e6, 1e6]], np.float64)
    costs = [
        *((n, ()) for n in PLAIN_COSTS),
        ("NegativeVelocityOffset", (v_ref,)),
        ("PositiveVelocityOffset", (v_ref,)),
        ("VelocityOffset", (v_ref, dt, 1.0, False, 2)),
        ("DistanceToObstacle", (objects,)),
    ]
    for name, extra in costs:
        handler.add_cost_function(getattr(cf, f"Calculate{name}Cost")(name, 1.0, *extra))
    handler.add_function(
        frenetix.trajectory_functions.FillCoordinates(
            lowVelocityMode=False,
            initialOrientation=ego.yaw,
            coordinateSystem=cosy,
            horizon=horizon,
        )
    )
    return handler, x0_cl, v_ref, [n for n, _ in costs]


def sampling_matrix(x0_cl, count: int, horizon: float, v_ref: float) -> np.ndarray:
    """Rows [t0, t1, s0, ss0, sss0, ss1, sss1, d0, dd0, ddd0, d1, dd1, ddd1]: end offsets across
    both lanes x end velocities 0..1.2 v_ref x end times 1 s..horizon, `count` rows."""
    n_d, n_v, n_t = factors(count, 3)
    lon, lat = list(x0_cl.x0_lon), list(x0_cl.x0_lat)
    grid = itertools.product(
        np.linspace(1.0, horizon, n_t),
        np.linspace(0.0, 1.2 * v_ref, n_v),
        np.linspace(-1.5, 5.0, n_d),
    )
    return np.array([[0.0, t1, *lon, v1, 0.0, *lat, d1, 0.0, 0.0] for t1, v1, d1 in grid])


def time_frenetix(setup, count, concurrent, warmup, repeats, horizon, bar) -> dict:
    handler, x0_cl, v_ref, _ = setup
    matrix = sampling_matrix(x0_cl, count, horizon, v_ref)
    evaluate = (
        handler.evaluate_all_current_functions_concurrent
        if concurrent
        else handler.evaluate_all_current_functions
    )
    ms = []
    for i in range(warmup + repeats):
        t0 = time.perf_counter()
        handler.reset_Trajectories()
        handler.generate_trajectories(matrix, False)
        evaluate(True)  # every cost on every trajectory, as Frenetix-Motion-Planner does
        handler.sort()
        if i >= warmup:
            ms.append((time.perf_counter() - t0) * 1e3)
            bar.update()
    steps = len(next(iter(handler.get_sorted_trajectories())).cartesian.x) - 1  # points - 1
    return {
        "planner": "frenetix",
        "threads": (os.cpu_count() or 1) if concurrent else 1,
        "concurrent": concurrent,
        "count": len(matrix),
        "steps": steps,
        "valid": handler.get_feasible_count() / len(matrix),
        **summary(ms, len(matrix)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", type=int, nargs="+", default=[4000, 16000, 65536])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    args = parser.parse_args()
    if frenetix is None:
        print("frenetix_compare: skipped, frenetix is not installed (pip install frenetix)")
        sys.exit(0)
    scenario = dse.Scenario.load(str(args.scenario))
    params = dse.PlannerParams()
    horizon, dt = params.tree.horizon_s, params.tree.dt_s
    cores = os.cpu_count() or 1
    dse_threads = sorted({1, min(2, cores)})
    setup = frenetix_setup(scenario, params.vehicle, horizon, dt)
    rows = []
    total = len(args.counts) * (len(dse_threads) + 2) * args.repeats
    with tqdm(total=total, unit="cycle", desc="frenetix_compare") as bar:
        for count in args.counts:
            for threads in dse_threads:
                rows.append(time_dse(scenario, count, threads, args.warmup, args.repeats, bar))
            for concurrent in (False, True):
                r = time_frenetix(setup, count, concurrent, args.warmup, args.repeats, horizon, bar)
                base = [d for d in rows if d["planner"] == "dse" and d["count"] == count]
                match = [d for d in base if d["threads"] == r["threads"]] or base[-1:]
                r["ratio"] = r["median_ms"] / match[0]["median_ms"]
                rows.append(r)
    version = importlib.metadata.version("frenetix")
    print(
        f"frenetix_compare on {args.scenario.name}: {horizon:g} s horizon, dt {dt:g} s, "
        f"{args.repeats} cycles each after {args.warmup} warm-up, {cores} cores, "
        f"frenetix {version}: 4 feasibility checks, {len(setup[3])} costs"
    )
    print(
        f"{'planner':<22} {'count':>6} {'median ms':>10} {'p90 ms':>8} {'us/traj':>8} "
        f"{'valid':>6} {'Fx/dse':>7}"
    )
    for r in rows:
        if r["planner"] == "dse":
            name = f"dse {r['threads']} thread{'s' * (r['threads'] > 1)}"
        else:
            name = f"frenetix {'concurrent ' + str(r['threads']) if r['concurrent'] else 'serial'}"
        ratio = f"{r['ratio']:>7.2f}" if "ratio" in r else f"{'':>7}"
        print(
            f"{name:<22} {r['count']:>6} {r['median_ms']:>10.2f} {r['p90_ms']:>8.2f} "
            f"{r['us_per_traj']:>8.2f} {r['valid']:>6.2f} {ratio}"
        )
    print(
        "valid: dse's valid policies, Frenetix's feasible trajectories; "
        "Fx/dse: Frenetix median / dse median, same count and threads."
    )
    # The headline of issue 17: Frenetix's one-thread cycle over dse's on every thread it has.
    for count in args.counts:
        fx = [
            r for r in rows if r["planner"] != "dse" and r["count"] == count and not r["concurrent"]
        ]
        ours = [r for r in rows if r["planner"] == "dse" and r["count"] == count]
        if fx and ours:
            best = min(ours, key=lambda r: r["median_ms"])
            print(
                f"count {count}: Frenetix serial / dse on {best['threads']} threads = "
                f"{fx[0]['median_ms'] / best['median_ms']:.1f}x (issue 17 target at 16,000: >= 35x)"
            )
    if args.json:
        config = {**vars(args), "horizon_s": horizon, "dt_s": dt, "cores": cores}
        config |= {"frenetix_version": version, "frenetix_costs": setup[3]}
        args.json.write_text(
            json.dumps({"config": config, "rows": rows}, indent=2, default=str) + "\n"
        )


if __name__ == "__main__":
    main()
