"""CPU time of a closed-loop drive with a planner option on and off: the map prefetch thread
(``--option prefetch_maps``, the default) or the per-segment culling of road users
(``--option cull_users``).

The prefetch thread builds the next feature-map window while the planner rolls out the current
cycle: it hides the build's latency on a vehicle, where a core is spare. In a batch job whose
workers already fill every core (``dse closed-loop``, a buffer build) it only adds CPU time:
each guess that the vehicle does not take is a wasted build, and a right guess is a build the
cycle would have made anyway. The culling has each rollout segment look only at the road users
it can come within the proximity cutoff of; without it every user is looked at every step,
which dominates a cycle among dense recorded traffic.

This benchmark drives the same scenarios both ways (alternating, one planner thread, the bound
C++ closed loop), checks that the drives are identical, and reports the median process CPU
seconds (all threads) and wall seconds per drive, with the ratio off / on measured in the same
run.

Usage: python benchmarks/closed_loop_cpu.py [SCENARIO ...] [--option prefetch_maps]
           [--cycles 60] [--repeats 5] [--start-time 0] [--predictor cv]
SCENARIO: scenario JSONs, default the test scenarios; a ``dse closed-loop`` output's
``drives/*/scenario.json`` keeps its recording's clock and starts 1 s in (``--start-time 1``).
Not a test: the timings depend on the machine's load.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from dse import _core
from dse.sim.playback_config import PlaybackConfig

HERE = Path(__file__).resolve().parent
DEFAULT_SCENARIOS = [HERE.parent / "tests" / "data" / n for n in ("curve.json", "straight.json")]


OPTIONS = ("prefetch_maps", "cull_users")


def drive(
    path: Path, option: str, on: bool, cycles: int, start_s: float, config: PlaybackConfig
) -> tuple[float, float, np.ndarray]:
    """(CPU s, wall s, the driven states) of one closed-loop drive with PlannerParams
    ``option`` set to ``on``."""
    scenario = _core.Scenario.load(str(path))
    params = config.planner_params(threads=1)
    setattr(params, option, on)
    planner = _core.Planner(scenario, params)
    loop = _core.ClosedLoopParams()
    loop.cycles = cycles
    loop.start_time_s = start_s
    cpu, wall = time.process_time(), time.perf_counter()
    record = _core.drive_closed_loop(planner, scenario.ego, _core.default_theta(), loop)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    return cpu, wall, np.asarray(record["state"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", type=Path, default=DEFAULT_SCENARIOS)
    ap.add_argument("--option", choices=OPTIONS, default="prefetch_maps")
    ap.add_argument("--predictor", default=PlaybackConfig().predictor)
    ap.add_argument("--cycles", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--policies", type=int, default=2048)
    ap.add_argument("--start-time", type=float, default=0.0, help="scenario time of cycle 1, s")
    args = ap.parse_args()
    config = PlaybackConfig(policies=args.policies, predictor=args.predictor)
    name = args.option
    rows = []
    for path in args.scenarios:
        times: dict[bool, list[tuple[float, float]]] = {True: [], False: []}
        states: dict[bool, np.ndarray] = {}
        for _ in range(args.repeats):
            for on in (True, False):
                cpu, wall, st = drive(path, name, on, args.cycles, args.start_time, config)
                times[on].append((cpu, wall))
                if on in states and not np.array_equal(states[on], st):
                    raise SystemExit(f"{path}: a repeated drive differs ({name}={on})")
                states[on] = st
        if not np.array_equal(states[True], states[False]):
            raise SystemExit(f"{path}: the drives with {name} on and off differ")
        med = {
            p: (statistics.median(c for c, _ in t), statistics.median(w for _, w in t))
            for p, t in times.items()
        }
        rows.append((path, med))
        print(
            f"{path}: {len(states[True])} cycles, identical drives; CPU s per drive "
            f"{name} on {med[True][0]:.3f}, off {med[False][0]:.3f} "
            f"(ratio {med[False][0] / med[True][0]:.2f}); wall s {med[True][1]:.3f} / "
            f"{med[False][1]:.3f}",
            flush=True,
        )
    cpu_on = sum(m[True][0] for _, m in rows)
    cpu_off = sum(m[False][0] for _, m in rows)
    print(
        f"all {len(rows)} scenarios: CPU s {cpu_on:.2f} with {name} on, {cpu_off:.2f} off "
        f"(ratio {cpu_off / cpu_on:.2f})"
    )


if __name__ == "__main__":
    main()
