"""Collisions of a drive with recorded road users, from the footprint contacts of
``_core.drive_contacts``: one event per run of contact samples with one road user, classified
where it starts as nuPlan classifies them (see :mod:`dse.eval.traffic_metrics`). Shared by the
closed loop among recorded traffic and the synthetic course's closed loop."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dse.data.trajectory import Drive

__all__ = [
    "STOPPED_MPS",
    "Collision",
    "collision_events",
]

STOPPED_MPS = 0.05  #: the ego stands below this (nuPlan's stopped-ego threshold)


@dataclass(frozen=True)
class Collision:
    """One collision with a road user: where it starts and how it is classified."""

    time_s: float
    step: int
    user_id: int
    kind: str  # ego_stopped, front, rear, lateral
    at_fault: bool
    ego_speed_mps: float
    user_speed_mps: float


def _user_state(user: Mapping[str, Any], t: float) -> np.ndarray | None:
    """Road user ``user`` (scenario doc) at time t: [x, y, yaw, v], interpolated; None when
    absent."""
    traj = np.asarray(user["trajectory"], dtype=np.float64)
    if t < traj[0, 0] - 1e-9 or t > traj[-1, 0] + 1e-9:
        return None
    yaw = np.unwrap(traj[:, 3])
    return np.array(
        [
            np.interp(t, traj[:, 0], traj[:, 1]),
            np.interp(t, traj[:, 0], traj[:, 2]),
            np.interp(t, traj[:, 0], yaw),
            np.interp(t, traj[:, 0], traj[:, 4]),
        ]
    )


def _classify(
    ego: np.ndarray, centre: np.ndarray, half_length: float, user: np.ndarray
) -> tuple[str, bool]:
    """Kind and fault of a collision starting with the ego at ``ego`` ([x, y, yaw, v] rear
    axle), its centre ``centre``, and the user at ``user`` ([x, y, yaw, v], box centre)."""
    heading = np.array([math.cos(ego[2]), math.sin(ego[2])])
    rel = user[:2] - centre
    ahead = float(rel @ heading)
    if ego[3] < STOPPED_MPS:
        return "ego_stopped", False
    kind = "front" if ahead > half_length else "rear" if ahead < -half_length else "lateral"
    if kind == "rear":
        return kind, False
    if kind == "front" or abs(user[3]) < STOPPED_MPS:
        return kind, True
    norm = float(np.hypot(*rel))
    toward = rel / norm if norm > 1e-9 else heading
    ego_closing = float(ego[3] * heading @ toward)
    user_closing = float(user[3] * np.array([math.cos(user[2]), math.sin(user[2])]) @ -toward)
    return kind, ego_closing >= user_closing


def collision_events(
    contacts: np.ndarray,
    drive: Drive,
    users: Sequence[Mapping[str, Any]],
    vehicle: Any,
) -> tuple[list[Collision], int]:
    """The collisions of a drive from its (sample, road-user index) contact pairs
    (``_core.drive_contacts``): one per run of consecutive contact samples with one user,
    classified at its first sample. Returns (collisions, overlaps present at the first sample)."""
    out: list[Collision] = []
    initial = 0
    c = 0.5 * float(vehicle.wheelbase_m)
    half_length = 0.5 * float(vehicle.length_m)
    for u in np.unique(contacts[:, 1]) if len(contacts) else []:
        steps = np.sort(contacts[contacts[:, 1] == u, 0])
        starts = steps[np.concatenate([[True], np.diff(steps) > 1])]
        for step in starts:
            if step == 0:
                initial += 1
                continue
            t = float(drive.t[step])
            ego = np.array([drive.x[step], drive.y[step], drive.yaw[step], drive.v[step]])
            centre = ego[:2] + c * np.array([math.cos(ego[2]), math.sin(ego[2])])
            state = _user_state(users[int(u)], t)
            if state is None:  # cannot happen: the contact was found at this time
                raise ValueError(f"collision_events(): road user {u} is absent at t = {t}")
            kind, fault = _classify(ego, centre, half_length, state)
            out.append(
                Collision(t, int(step), int(users[int(u)]["id"]), kind, fault, ego[3], state[3])
            )
    out.sort(key=lambda col: col.time_s)
    return out, initial
