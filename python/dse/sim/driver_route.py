"""The route as the human driver model sees it: centreline, arc length, curvature, per-point lane
data and the speed-plan grids, the parked cars that reach into the route lane, and the braking
maths shared by the driver's longitudinal control.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from numpy.typing import NDArray

from dse.data.scenario import (
    ScenarioDoc,
    route_centerline,
    route_lane_starts,
    route_stop_lines,
    traffic_light,
)
from dse.util import polyline as pl

__all__ = [
    "BRAKE_SHARE",
    "COAST_SHARE",
    "CUT_RADIUS_M",
    "GRID_M",
    "LAT_PLAN_SHARE",
    "SUBSTEPS",
    "YELLOW_SHARE",
    "DriverRoute",
    "in_lane_obstacles",
    "needed_decel",
]


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
SUBSTEPS = 5  # integration / control steps per recorded sample
GRID_M = 0.5  # resolution of the speed-plan arrays along the route
BRAKE_SHARE = 0.7  # braking starts when the needed deceleration reaches this share of comfort
COAST_SHARE = 0.5  # ... and it stops accelerating at this share of the braking threshold
YELLOW_SHARE = 0.75  # at yellow it stops if that needs at most this share of max_decel_mps2
LAT_PLAN_SHARE = 0.85  # curve speeds are planned at this share of the lateral limit
CUT_RADIUS_M = 20.0  # full curve cutting at radii up to this, less on gentler curves
# --------------------------------------------------------------------------------------------
# The route as the driver sees it
# --------------------------------------------------------------------------------------------


class DriverRoute:
    """Route centreline with arc length, curvature, per-point lane data, and speed-plan grids."""

    def __init__(self, scenario: ScenarioDoc) -> None:
        pts = route_centerline(scenario)
        self.points: FloatArray = pts
        self.s_cum: FloatArray = pl.arc_length(pts)
        self.length = float(self.s_cum[-1])
        by_id = {lane["id"]: lane for lane in scenario["lanes"]}
        starts = route_lane_starts(scenario)
        route = scenario["route"]
        self.lane_start = np.array([starts[lid] for lid in route])
        self.lane_width = np.array([float(by_id[lid]["width_m"]) for lid in route])
        self.lane_limit = np.array([float(by_id[lid]["speed_limit_mps"]) for lid in route])
        self.grid = np.arange(0.0, self.length + GRID_M, GRID_M)
        self.n_grid = len(self.grid)
        self.s_list = self.s_cum.tolist()
        self.pts_list = [tuple(p) for p in pts.tolist()]
        self.head_list = pl.headings(pts).tolist()
        self.end_heading = self.head_list[-1]
        kappa = pl.curvature(pts)
        k_grid = np.interp(self.grid, self.s_cum, kappa)
        self.kappa = k_grid
        self.kappa_cum: list[float] = np.concatenate(([0.0], np.cumsum(k_grid))).tolist()
        # Conservative curvature for speed planning: the largest |kappa| within +-2 m.
        half = round(2.0 / GRID_M)
        padded = np.pad(np.abs(k_grid), half, mode="edge")
        windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
        self.kappa_abs_max = windows.max(axis=1)
        lane_idx = np.clip(np.searchsorted(self.lane_start, self.grid, side="right") - 1, 0, None)
        self.limit_grid = self.lane_limit[lane_idx]
        self.stop_lines = route_stop_lines(scenario)
        # The C++ lights of the stop lines, built once: the driver asks them every control step.
        self.lights = [traffic_light(stop) for _, stop in self.stop_lines]

    def lane_index(self, s: float) -> int:
        return max(0, int(np.searchsorted(self.lane_start, s, side="right")) - 1)

    def project(self, x: float, y: float, hint: int) -> tuple[float, float, int]:
        """Project (x, y) onto the segments near segment `hint` (the car moves at most a few
        segments per control step). Returns (s, d, segment index); d positive to the left."""
        pts, s_list = self.pts_list, self.s_list
        lo = max(hint - 2, 0)
        hi = min(hint + 8, len(pts) - 1)
        best = (math.inf, 0.0, 0.0, lo)
        for i in range(lo, hi):
            ax, ay = pts[i]
            bx, by = pts[i + 1]
            ex, ey = bx - ax, by - ay
            len2 = ex * ex + ey * ey
            u = ((x - ax) * ex + (y - ay) * ey) / len2
            u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
            fx, fy = ax + u * ex - x, ay + u * ey - y
            d2 = fx * fx + fy * fy
            if d2 < best[0]:
                cross = ex * (y - ay) - ey * (x - ax)
                best = (d2, u, cross, i)
        d2, u, cross, i = best
        s = s_list[i] + u * (s_list[i + 1] - s_list[i])
        return s, math.copysign(math.sqrt(d2), cross), i

    def mean_kappa(self, g0: int, g1: int) -> float:
        """Mean signed curvature over grid cells g0..g1-1."""
        if g1 <= g0:
            return 0.0
        return (self.kappa_cum[g1] - self.kappa_cum[g0]) / (g1 - g0)

    def grid_index(self, s: float) -> int:
        return min(max(round(s / GRID_M), 0), self.n_grid - 1)

    def point_at(self, s: float) -> tuple[float, float, float]:
        """(x, y, heading) on the centreline at arc length s; beyond the end, straight on."""
        if s >= self.length:
            x, y = self.points[-1]
            h = self.end_heading
            return (
                float(x) + (s - self.length) * math.cos(h),
                float(y) + (s - self.length) * math.sin(h),
                h,
            )
        i = min(max(bisect.bisect_right(self.s_list, s) - 1, 0), len(self.s_list) - 2)
        s0, s1 = self.s_list[i], self.s_list[i + 1]
        u = (s - s0) / (s1 - s0)
        (x0, y0), (x1, y1) = self.pts_list[i], self.pts_list[i + 1]
        return x0 + u * (x1 - x0), y0 + u * (y1 - y0), self.head_list[i]


def in_lane_obstacles(scenario: ScenarioDoc, route: DriverRoute) -> list[float]:
    """Route arc lengths (m) of the near ends of objects that reach into the route lane.

    An object blocks when any of its corners lies within the lane's half width of the route
    centreline (objects beside the lane, like parked cars in a parking strip, do not).
    """
    out: list[float] = []
    for ob in scenario.get("objects", []):
        c, s = math.cos(ob["yaw"]), math.sin(ob["yaw"])
        hl, hw = 0.5 * ob["length_m"], 0.5 * ob["width_m"]
        corners = np.array(
            [
                (ob["x"] + c * dx - s * dy, ob["y"] + s * dx + c * dy)
                for dx, dy in ((hl, -hw), (hl, hw), (-hl, hw), (-hl, -hw), (0.0, 0.0))
            ]
        )
        s_c, d_c = pl.project_many(route.points, corners)
        if abs(d_c[4]) > 30.0:
            continue
        half = 0.5 * route.lane_width[route.lane_index(float(s_c[4]))]
        # The box reaches into the lane if its lateral extent overlaps [-half, half].
        if d_c[:4].min() < half and d_c[:4].max() > -half:
            out.append(float(s_c[:4].min()))
    return sorted(out)


def needed_decel(gap: float, v: float, accel: float, jerk: float) -> float:
    """Constant deceleration b (m/s^2) that stops within `gap` metres a car at speed `v` whose
    acceleration first ramps from `accel` to -b at the jerk limit (the ramp's lost distance
    counted as v * t_ramp / 2). Solves (v / j) b^2 - (2 gap - v a / j) b + v^2 = 0 for its
    smaller root; inf when no such b exists."""
    if v <= 0.0:
        return 0.0
    if gap <= 0.0:
        return math.inf
    qa = v / jerk
    qb = 2.0 * gap - v * accel / jerk
    disc = qb * qb - 4.0 * qa * v * v
    if qb <= 0.0 or disc < 0.0:
        return math.inf
    return (qb - math.sqrt(disc)) / (2.0 * qa)
