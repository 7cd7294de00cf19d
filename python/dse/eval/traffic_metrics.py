"""Scores of one closed-loop drive among recorded traffic, as a planning benchmark scores them
(nuPlan's closed-loop metrics, CommonRoad's collision and road-compliance checks).

The footprint contacts come from C++ (``_core.drive_contacts``: the ego as its rectangle
against the road boundaries, static objects and every recorded road user's box at each
0.1 s sample, plus the time to collision); this module turns them into events and per-drive
numbers. Definitions (the vehicle centre is the rear axle + wheelbase / 2):

* **collisions**: a contact with a road user that starts after the drive's first sample (an
  overlap already there at the start is the recording's, not the planner's, and is counted
  apart as ``initial_overlaps``). Each is classified where it starts, from the road user's
  centre in the ego's frame: ``ego_stopped`` (the ego stands, v < 0.05 m/s), ``front`` (the
  user's centre ahead of the ego's front bumper), ``rear`` (behind its rear bumper), or
  ``lateral``. **At fault** (nuPlan's rule): the ego moves and it is a front collision, or the
  road user stands, or a lateral one in which the ego's velocity towards the user exceeds the
  user's towards the ego. Rear collisions by a replayed (non-reactive) vehicle are not at fault.
* **curb contacts**: times the rectangle starts meeting a road boundary (``curb_contact_s``:
  seconds in contact); **object contacts** likewise for static objects.
* **red-light violations**: the front bumper crossing a route stop line while its light is red.
* **off-route**: seconds with the centre more than ``OFF_ROUTE_M`` from the route centreline.
* **ADE / FDE**: mean and final rear-axle distance to the human at the same times.
* **progress ratio**: route progress of the centre over the human's, where the human's is
  capped at what the route leaves before the drive stops (``stop_before_end_m``); **completed**
  when it is at least ``COMPLETION`` (a human that moves less than 1 m leaves nothing to
  complete: completed, ratio NaN).
* **speed RMSE** against the human at the same times; **RMS jerk** (longitudinal d a / dt) and
  **comfort exceedance**: the share of samples beyond nuPlan's comfort limits
  (``COMFORT_LIMITS``); **minimum time to collision** over the drive (s; NaN when never within
  the horizon).
* **brake fallbacks**: cycles in which the planner found no valid policy and braked;
  **stopped_s**: seconds the ego stands while the human drives (>= ``MOVING_MPS``); and
  **shortfall**, why a drive is not completed (empty when it is), the first that applies of
  ``SHORTFALLS``: "no valid policy" (a brake fallback), "stopped" (``stopped_s`` >=
  ``STOPPED_SHORTFALL_S``), "slower" (it drove, behind the human).

Per-sample numbers (displacement, speed error) carry the human's online situation label and
whether the human moves at that time, so every method is grouped by the same cycles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from dse import _core
from dse.data.trajectory import Drive
from dse.eval.closed_loop_metrics import Course, derivative, rising_edges
from dse.eval.collisions import STOPPED_MPS, Collision, collision_events

__all__ = [
    "COMFORT_LIMITS",
    "COMPLETION",
    "MOVING_MPS",
    "OFF_ROUTE_M",
    "SHORTFALLS",
    "DriveScore",
    "score_drive",
    "shortfall",
]

MOVING_MPS = 0.5  #: a cycle is a moving one when the human drives at least this fast
COMPLETION = 0.9  #: progress ratio of a completed drive
OFF_ROUTE_M = 3.5  #: centre this far from the route centreline: off the route (a lane width)
TTC_HORIZON_S = 3.0
STOPPED_SHORTFALL_S = 1.0  #: standing this long while the human drives: a "stopped" shortfall
#: Why a drive is not completed, in the order they are tested (:func:`shortfall`).
SHORTFALLS = ("no valid policy", "stopped", "slower")
#: nuPlan's comfort limits: longitudinal acceleration range, |lateral acceleration|,
#: |longitudinal jerk|, |yaw rate| (m/s^2, m/s^3, rad/s).
COMFORT_LIMITS = {
    "lon_accel_min": -4.05,
    "lon_accel_max": 2.40,
    "lat_accel": 4.89,
    "lon_jerk": 4.13,
    "yaw_rate": 0.95,
}


@dataclass
class DriveScore:
    """A drive's numbers (``metrics``), its collisions, and its per-sample arrays grouped by
    the human's situation label and motion."""

    metrics: dict[str, Any]
    collisions: list[Collision]
    displacement_m: np.ndarray  # (n,) at the matched samples
    speed_error_mps: np.ndarray  # (n,)
    situation: np.ndarray  # (n,) the human's online label there
    moving: np.ndarray  # (n,) bool: the human drives there


def _comfort(drive: Drive, wheelbase: float) -> tuple[float, float]:
    """(RMS longitudinal jerk, share of samples beyond a comfort limit)."""
    lim = COMFORT_LIMITS
    jerk = derivative(drive.a, drive.t)
    curvature = np.tan(drive.steer) / wheelbase
    lat = drive.v**2 * curvature
    yaw_rate = drive.v * curvature
    bad = (drive.a < lim["lon_accel_min"]) | (drive.a > lim["lon_accel_max"])
    bad |= (np.abs(lat) > lim["lat_accel"]) | (np.abs(yaw_rate) > lim["yaw_rate"])
    bad[1:] |= np.abs(np.diff(drive.a) / np.maximum(np.diff(drive.t), 1e-9)) > lim["lon_jerk"]
    rms = float(np.sqrt(np.mean(jerk**2))) if len(jerk) else math.nan
    return rms, float(bad.mean()) if len(bad) else math.nan


def shortfall(metrics: dict[str, Any]) -> str:
    """Why a drive with ``metrics`` (``completed``, ``brake_fallbacks``, ``stopped_s``) is not
    completed: the first of :data:`SHORTFALLS` that applies; "" for a completed one."""
    if metrics["completed"]:
        return ""
    if metrics["brake_fallbacks"] > 0:
        return SHORTFALLS[0]
    if metrics["stopped_s"] >= STOPPED_SHORTFALL_S:
        return SHORTFALLS[1]
    return SHORTFALLS[2]


def score_drive(
    course: Course,
    human: Drive,
    drive: Drive,
    human_labels: np.ndarray,
    stop_before_end_m: float,
) -> DriveScore:
    """Scores ``drive`` (a method's, or the human's own) against ``human`` on the course's
    scenario (its road users replayed from the recording, the course's vehicle as the ego);
    ``human_labels`` (the human's online situation per sample). See the module docstring."""
    vehicle = course.vehicle
    if len(drive.t) < 2:
        raise ValueError(f"score_drive(): a drive needs >= 2 samples, got {len(drive.t)}")
    if len(human_labels) != len(human.t):
        raise ValueError(
            f"score_drive(): {len(human_labels)} labels for {len(human.t)} human samples"
        )
    states = np.column_stack([drive.x, drive.y, drive.yaw, drive.v, drive.a, drive.steer])
    contacts = _core.drive_contacts(
        course.core, drive.t, states, vehicle, TTC_HORIZON_S, STOPPED_MPS
    )
    collisions, initial = collision_events(
        np.asarray(contacts["user_contacts"]), drive, course.scenario.get("road_users", []), vehicle
    )
    # Matched samples: the drive's times within the human's.
    inside = (drive.t >= human.t[0] - 1e-9) & (drive.t <= human.t[-1] + 1e-9)
    t = drive.t[inside]
    hx, hy = np.interp(t, human.t, human.x), np.interp(t, human.t, human.y)
    hv = np.interp(t, human.t, human.v)
    disp = np.hypot(drive.x[inside] - hx, drive.y[inside] - hy)
    speed_err = drive.v[inside] - hv
    idx = np.clip(np.searchsorted(human.t, t - 1e-9), 0, len(human.t) - 1)
    # Progress along the route, of the drive and of the human (capped where the drive stops).
    s_h, _ = course.route_frenet(course.centre(human), 0.0, float(course.route_s[-1]))
    s_d, lat = course.route_frenet(
        course.centre(drive), float(s_h[0]) - 20.0, float(s_h[-1]) + 100.0
    )
    off = np.abs(lat)
    human_progress = min(
        float(s_h[-1] - s_h[0]), float(course.route_s[-1]) - stop_before_end_m - float(s_h[0])
    )
    progress = float(s_d[-1] - s_d[0])
    ratio = progress / human_progress if human_progress >= 1.0 else math.nan
    front_s = s_d + course.half_length
    jerk_rms, comfort = _comfort(drive, course.wheelbase)
    ttc = np.asarray(contacts["ttc_s"])
    dt = float(np.median(np.diff(drive.t)))
    metrics: dict[str, Any] = {
        "samples": len(drive.t),
        "duration_s": float(drive.t[-1] - drive.t[0]),
        "completed": bool(math.isnan(ratio) or ratio >= COMPLETION),
        "progress_ratio": ratio,
        "collisions": len(collisions),
        "at_fault_collisions": sum(c.at_fault for c in collisions),
        "initial_overlaps": initial,
        "curb_contacts": rising_edges(contacts["curb"]),
        "curb_contact_s": float(np.sum(contacts["curb"]) * dt),
        "object_contacts": rising_edges(contacts["object"]),
        "red_violations": course.red_violations(front_s, drive.t),
        "off_route_s": float(np.sum(off > OFF_ROUTE_M) * dt),
        "ade_m": float(disp.mean()) if len(disp) else math.nan,
        "fde_m": float(disp[-1]) if len(disp) else math.nan,
        "speed_rmse_mps": float(np.sqrt(np.mean(speed_err**2))) if len(t) else math.nan,
        "jerk_lon_rms": jerk_rms,
        "comfort_exceedance": comfort,
        "min_ttc_s": float(ttc.min()) if np.isfinite(ttc).any() else math.nan,
        "brake_fallbacks": int(np.sum(drive.fallback_brake))
        if drive.fallback_brake is not None
        else 0,
        "stopped_s": float(np.sum((drive.v[inside] < STOPPED_MPS) & (hv >= MOVING_MPS)) * dt),
    }
    metrics["shortfall"] = shortfall(metrics)
    return DriveScore(
        metrics=metrics,
        collisions=collisions,
        displacement_m=disp,
        speed_error_mps=speed_err,
        situation=np.asarray(human_labels)[idx],
        moving=human.v[idx] >= MOVING_MPS,
    )
