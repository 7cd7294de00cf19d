"""Picture of a scenario: lanes, curbs, stop lines, objects and the route coloured by situation,
with an optional recorded drive and driven paths on top.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon
from numpy.typing import ArrayLike

from dse.data.scenario import SITUATION_NAMES, ScenarioDoc, route_centerline, validate_scenario
from dse.util import polyline as pl
from dse.viz.style import SITUATION_COLORS

__all__ = [
    "plot_course",
]


# --------------------------------------------------------------------------------------------


def _view_box(
    scenario: ScenarioDoc, extent: tuple[float, float, float, float] | None
) -> tuple[np.ndarray, np.ndarray]:
    """The lower-left and upper-right corners (2,) in m of the view: ``extent`` (x_min, x_max,
    y_min, y_max) if given, else every lane and curb point with a 10 m margin."""
    all_pts = np.concatenate(
        [np.asarray(lane["centerline"], dtype=float) for lane in scenario["lanes"]]
        + [np.asarray(b["points"], dtype=float) for b in scenario.get("boundaries", [])]
    )
    lo, hi = all_pts.min(axis=0) - 10.0, all_pts.max(axis=0) + 10.0
    if extent is not None:
        lo, hi = np.array([extent[0], extent[2]]), np.array([extent[1], extent[3]])
    return lo, hi


def _box_corners(
    x: ArrayLike, y: ArrayLike, yaw: ArrayLike, length_m: ArrayLike, width_m: ArrayLike
) -> np.ndarray:
    """(..., 4, 2) corners in m of oriented boxes centred at (``x``, ``y``) m with heading
    ``yaw`` rad and size ``length_m`` x ``width_m`` (all broadcast together), counter-clockwise
    from the front right: front right, front left, rear left, rear right."""
    x, y, yaw, hl, hw = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (x, y, yaw, length_m, width_m))
    )
    dx = 0.5 * hl[..., None] * np.array([1.0, 1.0, -1.0, -1.0])
    dy = 0.5 * hw[..., None] * np.array([-1.0, 1.0, 1.0, -1.0])
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    return np.stack([x[..., None] + c * dx - s * dy, y[..., None] + s * dx + c * dy], axis=-1)


def _draw_lanes(ax: Any, scenario: ScenarioDoc) -> None:
    """Lane edges (grey), the centrelines of the lanes off the route (dashed) and the curbs."""
    route_ids = set(scenario["route"])
    for lane in scenario["lanes"]:
        c = np.asarray(lane["centerline"], dtype=float)
        h = np.arctan2(np.gradient(c[:, 1]), np.gradient(c[:, 0]))
        nrm = np.column_stack([-np.sin(h), np.cos(h)]) * (0.5 * lane["width_m"])
        for sign in (-1.0, 1.0):
            e = c + sign * nrm
            ax.plot(e[:, 0], e[:, 1], color="0.75", lw=0.3, zorder=1)
        if lane["id"] not in route_ids:
            ax.plot(c[:, 0], c[:, 1], color="0.6", lw=0.4, ls=(0, (4, 4)), zorder=1)
    for b in scenario.get("boundaries", []):
        pts = np.asarray(b["points"], dtype=float)
        ax.plot(pts[:, 0], pts[:, 1], color="black", lw=0.8, zorder=2)


def _draw_route(ax: Any, scenario: ScenarioDoc, route_pts: np.ndarray, s_cum: np.ndarray) -> None:
    """The route centreline ``route_pts`` (N, 2) (arc length ``s_cum`` (N,) m) coloured by the
    situation of each segment."""
    for seg in scenario.get("segments", []):
        mask = (s_cum >= seg["s_start_m"] - 1e-6) & (s_cum <= seg["s_end_m"] + 1e-6)
        pts = route_pts[mask]
        if len(pts) >= 2:
            ax.plot(
                pts[:, 0], pts[:, 1], color=SITUATION_COLORS[seg["situation"]], lw=2.0, zorder=3
            )


def _draw_objects_and_stop_lines(ax: Any, scenario: ScenarioDoc) -> None:
    """The parked cars as rectangles and the stop lines (red) across their lanes."""
    for ob in scenario.get("objects", []):
        corners = _box_corners(ob["x"], ob["y"], ob["yaw"], ob["length_m"], ob["width_m"])
        ax.add_patch(Polygon(corners, closed=True, fc="0.35", ec="black", lw=0.3, zorder=4))
    by_id = {lane["id"]: lane for lane in scenario["lanes"]}
    for stop in scenario.get("stop_lines", []):
        lane = by_id[stop["lane"]]
        c = np.asarray(lane["centerline"], dtype=float)
        x, y, h = pl.interpolate(c, pl.arc_length(c), float(stop["s_m"]))
        hw = 0.5 * lane["width_m"]
        nx, ny = -math.sin(h) * hw, math.cos(h) * hw
        ax.plot([x - nx, x + nx], [y - ny, y + ny], color="red", lw=2.0, zorder=5)


def _legend_handles(with_odometry: bool) -> list[Line2D]:
    """Legend entries: the situations' colours, curb, stop line and (``with_odometry``) the
    human path."""
    handles = [
        Line2D([], [], color=SITUATION_COLORS[k], lw=2.0, label=f"{k}: {name}")
        for k, name in SITUATION_NAMES.items()
    ]
    handles += [
        Line2D([], [], color="black", lw=0.8, label="curb"),
        Line2D([], [], color="red", lw=2.0, label="stop line"),
    ]
    if with_odometry:
        handles.append(Line2D([], [], color="magenta", lw=0.8, label="human path"))
    return handles


def plot_course(
    scenario: ScenarioDoc,
    path: str | os.PathLike[str],
    odometry: Any = None,
    extent: tuple[float, float, float, float] | None = None,
    paths: dict[str, tuple[Any, Any]] | None = None,
    title: str | None = None,
) -> Path:
    """Write a PNG top view of the course: lane edges (grey), other lanes' centrelines (dashed),
    the route centreline coloured by the situation of its segment, curbs (black), parked cars,
    stop lines (red) and, given an odometry (anything with arrays ``x``, ``y``, e.g.
    :class:`dse.data.odometry.Odometry`), the driven path. Uses matplotlib's Agg canvas (no display
    needed). `extent` (x_min, x_max, y_min, y_max) in metres zooms in. `paths`: more driven
    paths, ``{label: (anything with x, y, matplotlib colour)}``, drawn over the human's.
    Returns the path."""

    validate_scenario(scenario, where="plot_course()")
    route_pts = route_centerline(scenario)
    s_cum = pl.arc_length(route_pts)
    lo, hi = _view_box(scenario, extent)
    aspect = (hi[1] - lo[1]) / max(hi[0] - lo[0], 1.0)
    width_in = 16.0
    height_in = float(np.clip(width_in * aspect, 4.0, 24.0))
    fig = Figure(figsize=(width_in, height_in), dpi=150)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    _draw_lanes(ax, scenario)
    _draw_route(ax, scenario, route_pts, s_cum)
    _draw_objects_and_stop_lines(ax, scenario)
    if odometry is not None:
        ax.plot(
            np.asarray(odometry.x),
            np.asarray(odometry.y),
            color="magenta",
            lw=0.6,
            alpha=0.8,
            zorder=6,
        )
    handles = _legend_handles(odometry is not None)
    for label, (path_xy, color) in (paths or {}).items():
        ax.plot(np.asarray(path_xy.x), np.asarray(path_xy.y), color=color, lw=0.9, zorder=7)
        handles.append(Line2D([], [], color=color, lw=0.9, label=label))
    ax.legend(handles=handles, loc="best", fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{scenario.get('name', 'scenario')}: route {s_cum[-1]:.0f} m")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    return out
