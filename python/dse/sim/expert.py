"""The expert demonstrator: drives with the planner itself under a hidden, situation-dependent
reward theta* and a Boltzmann-noisy choice among the policy set, so that tests and benchmarks
can check that learning recovers a known truth."""

from __future__ import annotations

from typing import Any

import numpy as np

from dse import _core
from dse.data.odometry import Odometry
from dse.data.scenario import ScenarioDoc, SegmentDoc

__all__ = [
    "drive_expert",
    "hidden_theta",
    "theta_for",
    "theta_star_from_manifest",
    "theta_star_to_json",
]


def hidden_theta() -> dict[int, np.ndarray]:
    """The hidden truth theta*(situation), for raw features (a variation of the baseline):
    sharp turns tolerate lateral offset and value lateral comfort, lights weigh the stop line
    proximity and smooth braking, lane following keeps the centre tightly."""
    base = np.asarray(_core.default_theta())
    names = list(_core.FEATURE_NAMES)

    def with_(**scale: float) -> np.ndarray:
        th = base.copy()
        for k, v in scale.items():
            th[names.index(k)] *= v
        return th

    return {
        1: with_(centerline=0.25, lat_acceleration=3.0, lon_velocity=0.5),
        2: with_(proximity=3.0, lon_jerk=3.0, lon_acceleration=2.0),
        3: with_(proximity=3.0, lon_acceleration=2.0),
        4: with_(centerline=2.0, lon_velocity=2.0),
    }


def theta_for(theta_star: dict[int, np.ndarray], situation: int) -> np.ndarray:
    """theta*(situation) (15,): the situation's weights, the baseline theta0 outside 1..4 (what
    the expert drives with there; one rule for the drive, the buffer and the evaluation)."""
    th = theta_star.get(int(situation))
    return np.asarray(th if th is not None else _core.default_theta(), dtype=np.float64)


def theta_star_to_json(theta_star: dict[int, np.ndarray]) -> dict[str, list[float]]:
    """theta* as a buffer manifest stores it: ``{"1": [15 floats], ...}``."""
    return {str(int(k)): [float(x) for x in v] for k, v in sorted(theta_star.items())}


def theta_star_from_manifest(manifest: dict[str, Any]) -> dict[int, np.ndarray] | None:
    """The theta* a buffer of expert demonstrations was built with (``manifest["expert"]``),
    or None for a buffer without one."""
    expert = manifest.get("expert")
    if not isinstance(expert, dict) or not isinstance(expert.get("theta_star"), dict):
        return None
    return {int(k): np.asarray(v, dtype=np.float64) for k, v in expert["theta_star"].items()}


def _situation_at(segments: list[SegmentDoc], s: float) -> tuple[int, int]:
    for seg in segments:
        if seg["s_start_m"] <= s < seg["s_end_m"]:
            return int(seg["id"]), int(seg["situation"])
    return -1, 0


def drive_expert(
    scenario: ScenarioDoc,
    scenario_path: str,
    *,
    theta_star: dict[int, np.ndarray] | None = None,
    beta: float = 1.0,
    seed: int = 0,
    max_cycles: int = 3000,
    policies: int = 4096,
    cycle_s: float = 0.1,
) -> Odometry:
    """Drives the route closed loop: each cycle plans with theta*(current situation), draws a
    policy with probability proportional to exp(beta * value) over the valid ones (numpy, no
    per-policy Python), executes it for ``cycle_s`` and records 10 Hz odometry."""
    if not beta > 0:
        raise ValueError(f"drive_expert(): beta must be positive, got {beta}")
    theta_star = theta_star or hidden_theta()
    sc = _core.Scenario.load(scenario_path)
    params = _core.PlannerParams()
    params.tree.branching = _core.PolicyTreeParams.branching_for(policies)
    params.tree.seed = seed
    planner = _core.Planner(sc, params)
    steps = round(cycle_s / params.tree.dt_s)
    rng = np.random.default_rng(seed)
    segments = scenario.get("segments", [])
    route_len = planner.route.length
    state = np.array([sc.ego.x, sc.ego.y, sc.ego.yaw, sc.ego.v, 0.0, 0.0])
    rows: list[list[float]] = []
    s_prev = 0.0
    for k in range(max_cycles):
        t = k * cycle_s
        seg_id, situation = _situation_at(segments, s_prev)
        theta = theta_for(theta_star, situation)
        ps = planner.plan(state, theta, t)
        rows.append([t, *state[:5], ps.route_s_m, seg_id, situation])
        s_prev = ps.route_s_m
        if ps.route_s_m > route_len - 8.0:
            break
        valid = np.flatnonzero(ps.valid)
        if len(valid) == 0:
            choice = ps.optimal_index
        else:
            logits = beta * ps.value[valid].astype(np.float64)
            p = np.exp(logits - logits.max())
            choice = int(rng.choice(valid, p=p / p.sum()))
        state = planner.policy_states([choice])[0, steps].astype(np.float64)
    arr = np.asarray(rows)
    return Odometry(
        t=arr[:, 0],
        x=arr[:, 1],
        y=arr[:, 2],
        yaw=arr[:, 3],
        v=arr[:, 4],
        a=arr[:, 5],
        s=arr[:, 6],
        segment_id=arr[:, 7].astype(np.int64),
        situation=arr[:, 8].astype(np.int64),
    )
