"""A recorded vehicle as a dse drive: its odometry along the route (the state of each sample
from that sample and the ones before it, the hindsight situation labels and segments) and the
other recorded vehicles around it as road users.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dse.data.odometry import Odometry
from dse.importers.commonroad.reader import (
    DECIMALS,
    ImportConfig,
)
from dse.importers.commonroad.situations import hindsight_situations, situation_segments
from dse.importers.commonroad.smoothing import KalmanParams, kalman_track
from dse.importers.commonroad.tracks import TrackData
from dse.util import polyline as pl

FloatArray = NDArray[np.float64]

__all__ = [
    "road_users_near",
    "track_odometry",
    "trailing_acceleration",
    "user_rows",
]


def trailing_acceleration(t: FloatArray, v: FloatArray, window: int) -> FloatArray:
    """Acceleration (N,) m/s^2 from speeds ``v`` (N,) at times ``t`` (N,): the backward difference
    of ``v`` over ``window`` samples (fewer at the start), i.e. the slope of a trailing mean.
    Sample k reads samples k - window .. k only (the state must not see the future)."""
    n = len(v)
    if n < 2:
        return np.zeros(n)
    back = np.maximum(np.arange(n) - max(1, window), 0)
    dt = t - t[back]
    return np.where(dt > 0, (v - v[back]) / np.where(dt > 0, dt, 1.0), 0.0)


def track_odometry(
    track: TrackData, route_points: FloatArray, config: ImportConfig, dt: float, split: str
) -> tuple[Odometry, list[dict[str, Any]], dict[str, Any]]:
    """The rear-axle odometry of a track on its route, the route's segments and stats. The state
    of each sample is ``config.smoothing``'s: the causal Kalman estimate or the recorded one."""
    # The rear axle (the planner's reference point), whose velocity points along the heading.
    x = track.x - config.center_offset_m * np.cos(track.yaw)
    y = track.y - config.center_offset_m * np.sin(track.yaw)
    if config.smoothing == "kalman":
        params = KalmanParams(config.position_std_m, config.jerk_psd)
        x, y, yaw, v, a = kalman_track(track.t, x, y, track.yaw, track.v, params)
    else:
        yaw = track.yaw
        v = np.maximum(track.v, 0.0)
        a = trailing_acceleration(track.t, v, max(1, round(config.accel_smoothing_s / dt)))
    s, _ = pl.project_many(route_points, np.column_stack([x, y]))
    situation, extra = hindsight_situations(track.t, yaw, v, config)
    segments, seg_id = situation_segments(s, situation, split)
    odo = Odometry(
        t=track.t, x=x, y=y, yaw=yaw, v=v, a=a, s=s, segment_id=seg_id, situation=situation
    )
    return odo, segments, extra


def user_rows(track: TrackData) -> FloatArray:
    """Finite rows ``[t, x, y, yaw, v]`` (M, 5) of a road user, rounded as written, t increasing."""
    rows = np.column_stack([track.t, track.x, track.y, track.yaw, np.maximum(track.v, 0.0)])
    rows = rows[np.isfinite(rows).all(axis=1)]
    for col, decimals in enumerate((6, DECIMALS, DECIMALS, 5, 4)):
        rows[:, col] = np.round(rows[:, col], decimals)
    if rows.shape[0] >= 2:
        rows = rows[np.concatenate(([True], np.diff(rows[:, 0]) > 0))]
    return rows


def road_users_near(
    tracks: Sequence[TrackData],
    rows_by_id: dict[int, FloatArray],
    ego: TrackData,
    config: ImportConfig,
) -> list[dict[str, Any]]:
    """Other recorded obstacles during the ego's track, as dse road users (centre, rows within the
    ego's time window, at least 2 finite rows, once within ``road_user_range_m`` of the ego)."""
    t0, t1 = float(ego.t[0]), float(ego.t[-1])
    out: list[dict[str, Any]] = []
    for other in tracks:
        if other.obstacle_id == ego.obstacle_id:
            continue
        rows = rows_by_id[other.obstacle_id]
        rows = rows[(rows[:, 0] >= t0 - 1e-6) & (rows[:, 0] <= t1 + 1e-6)]
        if rows.shape[0] < 2:
            continue
        ex = np.interp(rows[:, 0], ego.t, ego.x)
        ey = np.interp(rows[:, 0], ego.t, ego.y)
        if float(np.min(np.hypot(rows[:, 1] - ex, rows[:, 2] - ey))) > config.road_user_range_m:
            continue
        out.append(
            {
                "id": other.obstacle_id,
                "type": other.obstacle_type,
                "length_m": round(other.length_m, 4),
                "width_m": round(other.width_m, 4),
                "trajectory": rows.tolist(),
            }
        )
    return out
