"""A recorded vehicle as a dse drive: its odometry along the route (smoothed speed, the
situation labels and segments) and the other recorded vehicles around it as road users.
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
from dse.importers.commonroad.tracks import TrackData
from dse.util import polyline as pl

FloatArray = NDArray[np.float64]

__all__ = [
    "road_users_near",
    "smooth",
    "track_odometry",
    "user_rows",
]


def smooth(v: FloatArray, window: int) -> FloatArray:
    if window <= 1 or len(v) < 3:
        return v
    window = min(window, len(v) if len(v) % 2 else len(v) - 1)
    half = window // 2
    padded = np.pad(v, half, mode="edge")
    return np.asarray(np.convolve(padded, np.ones(window) / window, mode="valid"), np.float64)


def track_odometry(
    track: TrackData, route_points: FloatArray, config: ImportConfig, dt: float, split: str
) -> tuple[Odometry, list[dict[str, Any]], dict[str, Any]]:
    """The rear-axle odometry of a track on its route, the route's segments and stats."""
    c, sn = np.cos(track.yaw), np.sin(track.yaw)
    x = track.x - config.center_offset_m * c
    y = track.y - config.center_offset_m * sn
    v = np.maximum(track.v, 0.0)
    window = max(1, round(config.accel_smoothing_s / dt))
    window += 1 - window % 2  # odd, centred
    a = np.gradient(smooth(v, window), track.t) if len(v) > 1 else np.zeros_like(v)
    s, _ = pl.project_many(route_points, np.column_stack([x, y]))
    situation, extra = hindsight_situations(track.t, track.yaw, v, config)
    segments, seg_id = situation_segments(s, situation, split)
    odo = Odometry(
        t=track.t, x=x, y=y, yaw=track.yaw, v=v, a=a, s=s, segment_id=seg_id, situation=situation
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
