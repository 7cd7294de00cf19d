"""Scores of closed-loop drives: the scenario geometry they need (:class:`Course`: route, road
boundaries, stop lines, the vehicle's size), the per-drive samples and counts
(:func:`drive_samples`) and their pooling into one table row (:func:`aggregate`). The metric
definitions are in :mod:`dse.eval.closed_loop`'s docstring.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from dse import _core
from dse.data.scenario import ScenarioDoc, light_state, route_centerline, route_stop_lines
from dse.data.trajectory import Drive
from dse.eval.collisions import collision_events
from dse.util import polyline as pl

__all__ = [
    "Course",
    "aggregate",
    "derivative",
    "drive_samples",
    "rising_edges",
    "rms",
]

# ------------------------------------------------------------------------------------------
# Geometry and metrics
# ------------------------------------------------------------------------------------------


class Course:
    """The scenario geometry the metrics need: the route centreline, the route's stop lines,
    the scenario in C++ (``core``, for the footprint contacts), the vehicle's dimensions."""

    def __init__(self, scenario: ScenarioDoc, vehicle: Any):
        self.scenario = scenario
        self.route = route_centerline(scenario)
        self.route_s = pl.arc_length(self.route)
        self.stops = route_stop_lines(scenario)
        self.vehicle = vehicle
        self.core = _core.Scenario.from_json(json.dumps(scenario))
        self.wheelbase = float(vehicle.wheelbase_m)
        self.half_length = 0.5 * float(vehicle.length_m)
        self.segments = {int(s["id"]): s for s in scenario.get("segments", [])}

    def centre(self, d: Drive) -> np.ndarray:
        c = 0.5 * self.wheelbase
        return np.column_stack([d.x + c * np.cos(d.yaw), d.y + c * np.sin(d.yaw)])

    def route_frenet(
        self, pts: np.ndarray, s_lo: float, s_hi: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Route arc length and signed lateral offset of each point (M, 2), projected onto the
        route between s_lo and s_hi only (the course may pass near itself elsewhere)."""
        lo = max(0, int(np.searchsorted(self.route_s, s_lo)) - 1)
        hi = min(len(self.route), int(np.searchsorted(self.route_s, s_hi)) + 1)
        s, d = pl.project_many(self.route[lo:hi], pts)
        return s + self.route_s[lo], d

    def route_position(self, pts: np.ndarray, s_lo: float, s_hi: float) -> np.ndarray:
        """Route arc length of each point (M, 2) (:meth:`route_frenet`)."""
        return self.route_frenet(pts, s_lo, s_hi)[0]

    def red_violations(self, front_s: np.ndarray, t: np.ndarray) -> int:
        """Crossings of a route stop line by the front bumper (route arc length ``front_s``,
        consecutive samples) while the light is red at scenario time ``t``."""

        count = 0
        for s_stop, stop in self.stops:
            crossed = np.flatnonzero((front_s[:-1] < s_stop) & (front_s[1:] >= s_stop)) + 1
            if len(crossed):
                count += int((light_state(stop, t[crossed]) == 2).sum())
        return count


def _dedup(pts: np.ndarray, tol: float = 0.01) -> np.ndarray:
    """Drops points within ``tol`` of the previous kept one (a standing vehicle)."""
    keep = [0]
    for i in range(1, len(pts)):
        if np.hypot(*(pts[i] - pts[keep[-1]])) > tol:
            keep.append(i)
    return pts[keep]


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if len(x) else math.nan


def rising_edges(mask: np.ndarray) -> int:
    """How many times ``mask`` turns true (a true first sample counts)."""
    m = np.asarray(mask, dtype=bool)
    return int(m[0]) + int((m[1:] & ~m[:-1]).sum()) if len(m) else 0


def derivative(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    dt = np.diff(t)
    ok = dt > 1e-9
    return np.diff(x)[ok] / dt[ok]


def drive_samples(
    course: Course, seg_id: int, d: Drive, human: Drive, is_human: bool = False
) -> dict[str, Any]:
    """Per-sample arrays and per-drive counts of one drive through segment ``seg_id`` (see the
    module docstring); the drive is cut where the vehicle centre passes the segment end."""
    seg = course.segments[seg_id]
    s_start, s_end = float(seg["s_start_m"]), float(seg["s_end_m"])
    centre = course.centre(d)
    s = course.route_position(centre, s_start - 30.0, s_end + 80.0)
    past = np.flatnonzero(s >= s_end)
    completed = bool(is_human or len(past) > 0)
    n_in = len(s) if is_human or not len(past) else max(int(past[0]), 1)
    stop = min(len(s), n_in + 1)  # the first sample past the end only closes crossings
    sl = slice(0, stop)
    t, pts, ss = d.t[sl], centre[sl], s[sl]
    inside = np.arange(stop) < n_in  # the evaluated samples
    # The footprint: the ego's rectangle against the road boundaries and the road users.
    states = np.column_stack([d.x, d.y, d.yaw, d.v, d.a, d.steer])[sl][inside]
    found = _core.drive_contacts(course.core, t[inside], states, course.vehicle, 0.0)
    contact = np.asarray(found["curb"], dtype=bool)
    sub = Drive.from_states(t[inside], states)
    collisions, _ = collision_events(
        np.asarray(found["user_contacts"]),
        sub,
        course.scenario.get("road_users", []),
        course.vehicle,
    )
    human_c = course.centre(human)
    human_pts = _dedup(human_c)
    if len(human_pts) >= 2:
        _, lat = pl.project_many(human_pts, pts[inside])
        lat_dev = np.abs(lat)
    else:
        lat_dev = np.hypot(*(pts[inside] - human_pts[0]).T)
    hs = course.route_position(human_c, s_start - 30.0, s_end + 80.0)
    hs = np.maximum.accumulate(hs)
    uniq, first = np.unique(hs, return_index=True)
    human_v = human.v[first]
    s_in = ss[inside]
    cover = (s_in >= uniq[0]) & (s_in <= uniq[-1])
    speed_err = d.v[sl][inside][cover] - np.interp(s_in[cover], uniq, human_v)
    v, a, steer = d.v[sl][inside], d.a[sl][inside], d.steer[sl][inside]
    a_lat = v**2 * np.tan(steer) / course.wheelbase
    ti = t[inside]
    out: dict[str, Any] = {
        "completed": completed,
        "time_s": float(t[stop - 1] - t[0]) if completed and len(t) else math.nan,
        "cycles": int(inside.sum()),
        "curb_contacts": rising_edges(contact),
        "curb_contact_s": float(contact.sum() * 0.1),
        "red_violations": course.red_violations(ss + course.half_length, t),
        "collisions": len(collisions),
        "at_fault_collisions": sum(c.at_fault for c in collisions),
        "progress_m": float(min(ss.max(), s_end) - s_start),
        "lat_dev": lat_dev,
        "speed_err": speed_err,
        "jerk_lon": derivative(a, ti),
        "jerk_lat": derivative(a_lat, ti),
        "t": ti,
    }
    if d.theta is not None:
        out["theta"] = d.theta[sl][inside]
    if d.reward_status is not None:
        out["reward_fallbacks"] = int(np.sum(d.reward_status[sl][inside] != "ok"))
    if d.inference_ms is not None:
        out["inference_ms"] = d.inference_ms[sl][inside]
    return out


def aggregate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """Pooled metrics of several drives' samples (one row of the table)."""

    def cat(key: str) -> np.ndarray:
        parts = [s[key] for s in samples if key in s]
        return np.concatenate(parts) if parts else np.zeros(0)

    lat = cat("lat_dev")
    inf_ms = cat("inference_ms")
    out: dict[str, Any] = {
        "segments": len(samples),
        "completed": int(sum(s["completed"] for s in samples)),
        "completion_rate": float(np.mean([s["completed"] for s in samples])) if samples else 0.0,
        "curb_contacts": int(sum(s["curb_contacts"] for s in samples)),
        "curb_contact_s": float(sum(s["curb_contact_s"] for s in samples)),
        "red_violations": int(sum(s["red_violations"] for s in samples)),
        "collisions": int(sum(s.get("collisions", 0) for s in samples)),
        "at_fault_collisions": int(sum(s.get("at_fault_collisions", 0) for s in samples)),
        "lat_dev_mean_m": float(lat.mean()) if len(lat) else math.nan,
        "lat_dev_p95_m": float(np.quantile(lat, 0.95)) if len(lat) else math.nan,
        "speed_rmse_mps": rms(cat("speed_err")),
        "jerk_lon_rms": rms(cat("jerk_lon")),
        "jerk_lat_rms": rms(cat("jerk_lat")),
        "cycles": int(sum(s["cycles"] for s in samples)),
    }
    if any("reward_fallbacks" in s for s in samples):
        out["reward_fallbacks"] = int(sum(s.get("reward_fallbacks", 0) for s in samples))
    if len(inf_ms):
        out["inference_ms_median"] = float(np.median(inf_ms))
    theta = cat("theta")
    if len(theta):
        out["log10_theta_mean"] = np.log10(np.maximum(theta, 1e-30)).mean(0).tolist()
    return out


# ------------------------------------------------------------------------------------------
# The evaluation
# ------------------------------------------------------------------------------------------
