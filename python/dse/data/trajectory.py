"""Drives as arrays: the :class:`Drive` record (per cycle: time, rear-axle pose, speed,
acceleration, steering, and the weights and reward status where a learned reward drove), and the
output of the ``dse-plan`` executable (``trajectory.csv`` beside ``config.json``) read as one.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dse import _core

__all__ = [
    "Drive",
    "planner_drive",
    "read_trajectory",
]


@dataclass
class Drive:
    """One drive through a segment, per cycle (n,): time ``t`` (scenario time), rear-axle
    ``x``, ``y``, ``yaw``, speed ``v``, acceleration ``a``, steering ``steer``; ``theta``
    (n, 15) or None; ``reward_status`` (n,) str or None; ``inference_ms`` (n,) or None;
    ``fallback_brake`` (n,) bool, the cycles the planner found no valid policy and braked (None
    for a recorded drive)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    a: np.ndarray
    steer: np.ndarray
    theta: np.ndarray | None = None
    reward_status: np.ndarray | None = None
    inference_ms: np.ndarray | None = None
    total_ms: np.ndarray | None = None
    fallback_brake: np.ndarray | None = None

    @classmethod
    def from_states(cls, t: np.ndarray, states: np.ndarray, **extra: Any) -> Drive:
        """A drive from times (n,) and state rows (n, 6) x, y, yaw, v, a, steer (float64)."""
        st = np.asarray(states, dtype=np.float64)
        return cls(
            t=np.asarray(t, dtype=np.float64),
            x=st[:, 0],
            y=st[:, 1],
            yaw=st[:, 2],
            v=st[:, 3],
            a=st[:, 4],
            steer=st[:, 5],
            **extra,
        )


def read_trajectory(path: Path) -> dict[str, np.ndarray]:
    """The trajectory.csv of dse-plan as columns (numeric where possible)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{path}: no cycles recorded")
    out: dict[str, np.ndarray] = {}
    for key in rows[0]:
        values = [r[key] for r in rows]
        try:
            out[key] = np.asarray(values, dtype=float)
        except ValueError:
            out[key] = np.asarray(values)
    return out


def planner_drive(out: Path, t0: float) -> Drive:
    """A ``dse-plan`` output folder as a :class:`Drive` (times shifted to scenario time). The
    weights come from the trajectory's ``theta_*`` columns, or config.json's fixed theta."""

    traj = read_trajectory(out / "trajectory.csv")
    names = [f"theta_{n}" for n in _core.FEATURE_NAMES]
    if all(n in traj for n in names):
        theta = np.column_stack([traj[n] for n in names])
    else:
        fixed = np.asarray(json.loads((out / "config.json").read_text())["theta"], dtype=float)
        theta = np.tile(fixed, (len(traj["t"]), 1))
    return Drive(
        t=traj["t"] + t0,
        x=traj["x"],
        y=traj["y"],
        yaw=traj["yaw"],
        v=traj["v"],
        a=traj["a"],
        steer=traj["steer"],
        theta=theta,
        reward_status=traj.get("reward_status"),
        inference_ms=traj.get("inference_ms"),
        total_ms=traj.get("total_ms"),
        fallback_brake=traj["fallback_brake"].astype(bool) if "fallback_brake" in traj else None,
    )
