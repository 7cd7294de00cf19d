"""Labels of a drive of one's own (issue 15): a recording that has only ``t, x, y, yaw, v`` gets
the route arc length ``s`` (projected onto the scenario's route, in order along the drive), the
acceleration ``a`` (from ``v``, when the recording has none), and the scenario segment and
situation of each sample from the segments' route intervals: the labelling of ``dse drive``.
A drive that leaves the route (another scenario's drive, a map in other coordinates) is refused
naming the sample, rather than labelled wrong."""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from dse.data.odometry import Odometry, validate_odometry
from dse.data.scenario import ScenarioDoc, route_centerline
from dse.util import polyline as pl

__all__ = [
    "MAX_ROUTE_OFFSET_M",
    "label_drive",
    "segment_labels",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The farthest a labelled drive's sample may lie from the route centreline (m): a lane and a
#: half beside it; farther, the drive is not on this scenario's route.
MAX_ROUTE_OFFSET_M = 6.0
#: Route segments behind / ahead of the last sample's foot point searched for the next one: the
#: projection follows the drive, so a route that passes near itself is not confused.
_BACK, _AHEAD = 4, 60


def segment_labels(scenario: ScenarioDoc, s: FloatArray) -> tuple[IntArray, IntArray]:
    """Segment id and situation (N,) int64 of route arc lengths `s` (N,); -1 / 0 outside every
    segment."""
    segs = sorted(scenario.get("segments", []), key=lambda sg: sg["s_start_m"])
    if not segs:
        return np.full(len(s), -1, dtype=np.int64), np.zeros(len(s), dtype=np.int64)
    start = np.array([sg["s_start_m"] for sg in segs])
    end = np.array([sg["s_end_m"] for sg in segs])
    ids = np.array([sg["id"] for sg in segs], dtype=np.int64)
    sit = np.array([sg["situation"] for sg in segs], dtype=np.int64)
    pos = np.clip(np.searchsorted(start, s, side="right") - 1, 0, None)
    inside = (s >= start[pos] - 1e-9) & (s <= end[pos] + 1e-9)
    return np.where(inside, ids[pos], -1), np.where(inside, sit[pos], 0)


def _route_s(points: FloatArray, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Arc length and signed offset of every sample, projected in order along the route."""
    s_cum = pl.arc_length(points)
    s0, _ = pl.project_many(points, np.column_stack([x[:1], y[:1]]))
    i = int(np.clip(np.searchsorted(s_cum, s0[0], side="right") - 1, 0, len(points) - 2))
    s = np.empty(len(x))
    d = np.empty(len(x))
    for k in range(len(x)):
        s[k], d[k], i = pl.project_window(points, s_cum, x[k], y[k], i - _BACK, i + _AHEAD)
    return s, d


def label_drive(odo: Odometry, scenario: ScenarioDoc, where: str = "label_drive()") -> Odometry:
    """The drive `odo` with ``s``, ``segment_id`` and ``situation`` computed from `scenario`
    (and ``a`` from ``v`` where ``odo.a`` is NaN, as :meth:`Odometry.from_csv` reads a missing
    column with ``derived_missing``). Raises ValueError naming `where`, the sample and its
    distance when the drive leaves the route by more than :data:`MAX_ROUTE_OFFSET_M`."""
    points = np.asarray(route_centerline(scenario), dtype=np.float64)
    s, d = _route_s(points, odo.x, odo.y)
    far = np.flatnonzero(np.abs(d) > MAX_ROUTE_OFFSET_M)
    if len(far):
        k = int(far[0])
        raise ValueError(
            f"{where}: sample {k} (t = {odo.t[k]:g} s, x = {odo.x[k]:g}, y = {odo.y[k]:g}) lies "
            f"{abs(d[k]):.1f} m from the route of scenario {scenario.get('name', '?')!r} (at most "
            f"{MAX_ROUTE_OFFSET_M:g} m): is this the scenario of the drive, in the same "
            "coordinates?"
        )
    a = odo.a
    if np.isnan(a).all():  # the column was missing (a partial NaN fails validation below)
        a = np.gradient(odo.v, odo.t) if len(odo.t) > 1 else np.zeros(len(odo.t))
    segment_id, situation = segment_labels(scenario, s)
    out = dataclasses.replace(odo, a=a, s=s, segment_id=segment_id, situation=situation)
    validate_odometry(out, where=where)
    return out
