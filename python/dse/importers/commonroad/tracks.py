"""Recorded obstacles of a CommonRoad scenario as tracks (shape centre, heading, speed per time
step), and the checks a track must pass to become an ego drive.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dse.importers.commonroad.reader import CommonRoadImportError, Skip

__all__ = [
    "TrackData",
    "check_track",
    "read_tracks",
]


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

logger = logging.getLogger(__name__)
# Tracks
# --------------------------------------------------------------------------------------------


@dataclass
class TrackData:
    """A recorded obstacle: N samples at the file's dt. ``x``, ``y`` the shape centre (m), ``yaw``
    (rad), ``v`` (m/s), ``t`` = time_step * dt (s), all (N,) float64."""

    obstacle_id: int
    obstacle_type: str
    length_m: float
    width_m: float
    t: FloatArray
    x: FloatArray
    y: FloatArray
    yaw: FloatArray
    v: FloatArray

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0


def _shape_size(shape: Any) -> tuple[float, float, float]:
    """(length, width, origin_x_shift) in m of a CommonRoad obstacle shape."""
    length = getattr(shape, "length", None)
    width = getattr(shape, "width", None)
    if isinstance(length, (int, float)) and isinstance(width, (int, float)):
        return float(length), float(width), float(getattr(shape, "origin_x_shift", 0.0) or 0.0)
    radius = getattr(shape, "radius", None)
    if isinstance(radius, (int, float)):
        return 2.0 * float(radius), 2.0 * float(radius), 0.0
    vertices = getattr(shape, "vertices", None)
    if vertices is not None:
        v = np.asarray(vertices, dtype=np.float64)
        if v.ndim == 2 and v.shape[0] >= 3:
            return float(np.ptp(v[:, 0])), float(np.ptp(v[:, 1])), 0.0
    return 4.5, 1.8, 0.0


def read_tracks(scenario: Any, where: str) -> tuple[list[TrackData], list[Skip]]:
    """Every dynamic obstacle with a trajectory, as :class:`TrackData` (centre of its shape).
    Obstacles without a trajectory (set-based or no prediction) are skipped; tracks with gaps
    or non-finite values are returned, :func:`check_track` reports them."""
    # heavy optional dependency: commonroad-io, needed by the CommonRoad import only
    from commonroad.prediction.prediction import TrajectoryPrediction

    dt = float(scenario.dt)
    tracks: list[TrackData] = []
    skipped: list[Skip] = []
    for ob in sorted(scenario.dynamic_obstacles, key=lambda o: o.obstacle_id):
        oid = int(ob.obstacle_id)
        otype = str(getattr(ob.obstacle_type, "value", ob.obstacle_type))
        if not isinstance(ob.prediction, TrajectoryPrediction):
            kind = type(ob.prediction).__name__ if ob.prediction is not None else "no"
            skipped.append(
                Skip(
                    where,
                    "track",
                    oid,
                    "no_trajectory",
                    f"{where}: obstacle {oid}: {kind} prediction, not a recorded trajectory",
                )
            )
            continue
        states = [ob.initial_state, *ob.prediction.trajectory.state_list]
        length, width, shift = _shape_size(ob.obstacle_shape)
        n = len(states)
        steps: FloatArray = np.empty(n)
        pos: FloatArray = np.full((n, 2), np.nan)
        yaw: FloatArray = np.full(n, np.nan)
        v: FloatArray = np.full(n, np.nan)
        try:
            for i, st in enumerate(states):
                steps[i] = float(getattr(st, "time_step", np.nan))
                p = getattr(st, "position", None)
                if p is not None and np.shape(p) == (2,):
                    pos[i] = np.asarray(p, dtype=np.float64)
                yaw[i] = float(getattr(st, "orientation", np.nan))
                v[i] = float(getattr(st, "velocity", np.nan))
        except (TypeError, ValueError) as e:  # e.g. an interval instead of an exact value
            skipped.append(
                Skip(
                    where,
                    "track",
                    oid,
                    "bad_state",
                    f"{where}: obstacle {oid}: state {i} is not exact ({type(e).__name__}: {e})",
                )
            )
            continue
        if shift:  # the position is not the rectangle centre
            pos = pos + (-shift) * np.column_stack([np.cos(yaw), np.sin(yaw)])
        tracks.append(
            TrackData(
                obstacle_id=oid,
                obstacle_type=otype,
                length_m=length if length > 0 else 4.5,
                width_m=width if width > 0 else 1.8,
                t=steps * dt,
                x=pos[:, 0],
                y=pos[:, 1],
                yaw=yaw,
                v=v,
            )
        )
    return tracks, skipped


def check_track(track: TrackData, dt: float, where: str) -> None:
    """Raise CommonRoadImportError naming the file, the obstacle and the time step when the track
    has a non-finite value or a gap (consecutive time steps must differ by one)."""
    oid = track.obstacle_id
    steps = track.t / dt
    for name in ("t", "x", "y", "yaw", "v"):
        arr = getattr(track, name)
        bad = np.flatnonzero(~np.isfinite(arr))
        if len(bad):
            i = int(bad[0])
            at = f"time step {round(steps[i])}" if np.isfinite(steps[i]) else f"sample {i}"
            what = {"t": "time_step", "x": "position", "y": "position", "yaw": "orientation"}
            raise CommonRoadImportError(
                f"{where}: obstacle {oid}: {what.get(name, 'velocity')} is not finite at {at} "
                f"(NaN or missing)"
            )
    gaps = np.flatnonzero(np.abs(np.diff(steps) - 1.0) > 1e-6)
    if len(gaps):
        i = int(gaps[0])
        raise CommonRoadImportError(
            f"{where}: obstacle {oid}: track has a gap: time step {round(steps[i + 1])} follows "
            f"time step {round(steps[i])}"
        )
