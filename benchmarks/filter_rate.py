"""Filter rate of real demonstrations against the planning horizon, the policy count and the
import's state estimate: the share of cycles whose recorded future lies farther than 1 m
(``PlaybackConfig.filter_distance_m``) from every valid policy of the set planned from the
recorded state, i.e. the cycles a buffer build flags and training leaves out.

Only the TRAINING files of shared/data are read (``file_split``): the held-out files never
choose a parameter. Cycles: every ``--stride``-th sample of every imported drive with a full
horizon of recorded future, at most ``--cycles-per-folder`` per folder (seeded draw), the same
samples for every configuration of one horizon. Moving: recorded speed >= 0.5 m/s.

Usage: python benchmarks/filter_rate.py [--data ../shared/data/ngsim-commonroad]
           [--folders lankershim-2 peachtree us101] [--horizons 3 4 5] [--policies 512 2048]
           [--smoothing none kalman] [--sampling 2:2 4:1] [--cycles-per-folder 150]
           [--out runs/filter_rate]
``--sampling JERK:CONC`` sets the policy set's acceleration sampling (PlaybackConfig
sample_jerk_mps3 and accel_concentration; default: the planner's, 2:2).
Not a test. Writes OUT/filter_rate.json, OUT/filter_rate.md, OUT/filter_rate.png and the
resolved configuration OUT/config.json; prints the table.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

from dse import _core
from dse.data.odometry import Odometry, steering_from_odometry
from dse.importers.commonroad import ImportConfig, import_commonroad
from dse.importers.commonroad.convert import file_split
from dse.sim.multi_playback import find_drive_sources
from dse.sim.playback import PlaybackConfig
from dse.util.config import write_config

HERE = Path(__file__).resolve().parent
DEFAULT_DATA = HERE.parents[1] / "shared" / "data" / "ngsim-commonroad"


@functools.lru_cache(maxsize=4096)
def _odometry(path: str) -> Odometry:
    return Odometry.from_csv(path)


def _import(files: list[Path], out: Path, smoothing: str, horizon: float) -> Path:
    """Imports ``files`` with ``smoothing`` into ``out/import-<smoothing>`` (once)."""
    target = out / f"import-{smoothing}"
    if not (target / "summary.json").exists():
        config = ImportConfig(smoothing=smoothing, min_track_s=horizon + 1.0)
        import_commonroad(files, target, config, report=lambda s: None)
    return target


def _cycles(
    target: Path, horizon: float, stride: int, per_folder: int, seed: int
) -> list[tuple[str, str, int]]:
    """(scenario, odometry, sample) of the drawn cycles: at most ``per_folder`` per folder."""
    by_folder: dict[str, list[tuple[str, str, int]]] = {}
    for src in find_drive_sources([target]):
        odo = _odometry(src.odometry)
        ok = np.flatnonzero(odo.t + horizon <= odo.t[-1] + 1e-9)[::stride]
        folder = src.name.split("/")[0]
        by_folder.setdefault(folder, []).extend((src.scenario, src.odometry, int(i)) for i in ok)
    rng = np.random.default_rng(seed)
    out: list[tuple[str, str, int]] = []
    for folder in sorted(by_folder):
        pool = by_folder[folder]
        pick = rng.permutation(len(pool))[:per_folder]
        out.extend(pool[i] for i in sorted(pick))
    return out


def _distances(cycles: list[tuple[str, str, int]], config: PlaybackConfig) -> np.ndarray:
    """Demonstration distance (m; inf: no valid policy or off the map) of every cycle."""
    params = config.planner_params(threads=2)
    demo = _core.Demonstration(config.demonstration_params())
    theta0 = np.asarray(_core.default_theta())
    out = np.full(len(cycles), np.inf)
    planners: dict[str, Any] = {}
    drives: dict[str, tuple[Odometry, np.ndarray]] = {}
    for k, (scenario, odometry, i) in enumerate(cycles):
        if scenario not in planners:
            planners = {scenario: _core.Planner(_core.Scenario.load(scenario), params)}
        if odometry not in drives:
            odo = _odometry(odometry)
            steer = steering_from_odometry(
                odo, params.vehicle.wheelbase_m, params.vehicle.max_steer_rad
            )
            drives = {odometry: (odo, steer)}
        planner = planners[scenario]
        odo, steer = drives[odometry]
        state = [odo.x[i], odo.y[i], odo.yaw[i], odo.v[i], odo.a[i], steer[i]]
        hi = int(np.searchsorted(odo.t, odo.t[i] + config.horizon_s + 1e-9, side="right"))
        zeta = np.column_stack([odo.t, odo.x, odo.y, odo.yaw, odo.v])[i : max(hi, i + 2)]
        try:
            planner.plan(state, theta0, float(odo.t[i]))
            res = demo.project(planner, zeta)
        except ValueError:
            continue  # off the map: counted as filtered, as the buffer build does
        if res.index >= 0:
            out[k] = res.min_distance
    return out


def _plot(rows: list[dict[str, Any]], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4))
    for (smoothing, policies, sampling), group in _groups(rows).items():
        hs = [r["horizon_s"] for r in group]
        label = f"{smoothing}, P={policies}, sampling {sampling}"
        ax.plot(hs, [100 * r["moving_rate"] for r in group], "o-", label=label)
    ax.set_xlabel("planning horizon (s)")
    ax.set_ylabel("moving cycles filtered (%)")
    ax.set_title("Real demonstrations farther than 1 m from every valid policy (train files)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _groups(rows: list[dict[str, Any]]) -> dict[tuple[str, int, str], list[dict[str, Any]]]:
    out: dict[tuple[str, int, str], list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault((r["smoothing"], r["policies"], r["sampling"]), []).append(r)
    return out


def _markdown(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| state estimate | policies | sampling (jerk:conc) | horizon (s) | cycles | filtered | "
        "moving cycles | moving filtered | median d, moving (m) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['smoothing']} | {r['policies']} | {r['sampling']} | {r['horizon_s']:g} | "
            f"{r['cycles']} | "
            f"{100 * r['rate']:.1f} % | {r['moving_cycles']} | {100 * r['moving_rate']:.1f} % | "
            f"{r['moving_median_m']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--folders", nargs="+", default=["lankershim-2", "peachtree", "us101"])
    parser.add_argument("--horizons", nargs="+", type=float, default=[3.0, 4.0, 5.0])
    parser.add_argument("--policies", nargs="+", type=int, default=[512, 2048])
    parser.add_argument("--smoothing", nargs="+", default=["none", "kalman"])
    parser.add_argument(
        "--sampling",
        nargs="+",
        default=["2:2"],
        help="acceleration sampling JERK:CONC (sample_jerk_mps3:accel_concentration)",
    )
    parser.add_argument("--stride", type=int, default=10, help="every k-th 10 Hz sample")
    parser.add_argument("--cycles-per-folder", type=int, default=150)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/filter_rate"))
    args = parser.parse_args()
    if not args.data.is_dir():
        raise SystemExit(
            f"{args.data} is absent: the NGSIM CommonRoad files live in ../shared/data"
        )
    files = [
        p
        for folder in args.folders
        for p in sorted((args.data / folder).glob("*.xml"))
        if file_split(p) == "train"
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    write_config(
        {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        args.out,
        command="benchmarks/filter_rate.py",
        files=[str(p) for p in files],
    )
    rows: list[dict[str, Any]] = []
    longest = max(args.horizons)
    jobs = [
        (s, p, m, h)
        for s in args.smoothing
        for p in args.policies
        for m in args.sampling
        for h in args.horizons
    ]
    for smoothing, policies, sampling, horizon in tqdm(jobs, desc="configurations", unit="config"):
        target = _import(files, args.out, smoothing, longest)
        # The same cycles for every horizon: drawn once with the longest one's future.
        cycles = _cycles(target, longest, args.stride, args.cycles_per_folder, args.seed)
        jerk, conc = (float(x) for x in sampling.split(":"))
        config = PlaybackConfig(
            policies=policies,
            horizon_s=horizon,
            min_future_s=horizon,
            sample_jerk_mps3=jerk,
            accel_concentration=conc,
        )
        d = _distances(cycles, config)
        v = np.array([_odometry(o).v[i] for _, o, i in cycles])
        moving = v >= 0.5
        bad = ~(d <= config.filter_distance_m)
        rows.append(
            {
                "smoothing": smoothing,
                "policies": policies,
                "sampling": sampling,
                "horizon_s": horizon,
                "cycles": len(d),
                "rate": float(bad.mean()),
                "moving_cycles": int(moving.sum()),
                "moving_rate": float(bad[moving].mean()) if moving.any() else float("nan"),
                "moving_median_m": float(np.median(d[moving])) if moving.any() else float("nan"),
                "playback": dataclasses.asdict(config),
            }
        )
    (args.out / "filter_rate.json").write_text(json.dumps(rows, indent=1) + "\n")
    table = _markdown(rows)
    (args.out / "filter_rate.md").write_text(table)
    _plot(rows, args.out / "filter_rate.png")
    print(table)


if __name__ == "__main__":
    main()
