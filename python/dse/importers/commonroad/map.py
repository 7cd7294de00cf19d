"""A CommonRoad lanelet network as a dse map: lanes (centreline, width, speed limit, links), road
boundaries (curbs) from the outline of the lanelet union, stop lines and their light schedules.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dse.importers.commonroad.reader import DECIMALS, CommonRoadImportError, ImportConfig, Skip
from dse.util import polyline as pl

__all__ = [
    "TL_DIRECTIONS",
    "LaneGeom",
    "MapData",
    "StopCandidate",
    "convert_map",
    "light_schedule",
    "round_points",
]


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

logger = logging.getLogger(__name__)
# Map
# --------------------------------------------------------------------------------------------


@dataclass
class LaneGeom:
    """A converted lanelet: the dse lane dict plus what route matching needs."""

    lane: dict[str, Any]
    centerline: FloatArray  # (N, 2)
    s_cum: FloatArray  # (N,)
    polygon: Any  # shapely Polygon
    adj_left: int | None
    adj_right: int | None
    left: FloatArray
    right: FloatArray


@dataclass
class StopCandidate:
    lane: int
    s_m: float
    lights: list[tuple[str, dict[str, Any] | None]]  # (direction, schedule); None: always green


@dataclass
class MapData:
    """A converted lanelet network. ``lanes``, ``boundaries`` are dse scenario entries;
    ``stop_candidates`` the stop lines with every light that controls them (a vehicle's scenario
    gets the light for the direction its route takes); ``skipped`` the lanelets left out."""

    lanes: list[dict[str, Any]]
    boundaries: list[dict[str, Any]]
    stop_candidates: list[StopCandidate]
    geoms: dict[int, LaneGeom]
    predecessors: dict[int, list[int]]
    skipped: list[Skip]
    approximate_lights: int = 0

    @property
    def lane_ids(self) -> list[int]:
        return [lane["id"] for lane in self.lanes]


def _resample(points: FloatArray, n: int) -> FloatArray:
    """`points` (M, 2) resampled at `n` equal fractions of its arc length, (n, 2)."""
    s = pl.arc_length(points)
    u = np.linspace(0.0, float(s[-1]), n)
    return np.column_stack([np.interp(u, s, points[:, 0]), np.interp(u, s, points[:, 1])])


def _simplify(points: FloatArray, tol: float) -> FloatArray:
    """Douglas-Peucker simplification keeping the end points; consecutive duplicates removed."""
    import shapely

    line = shapely.LineString(points)
    out = np.asarray(line.simplify(tol, preserve_topology=False).coords, dtype=np.float64)
    if out.shape[0] < 2:
        out = points[[0, -1]]
    keep = np.concatenate(([True], np.hypot(*np.diff(out, axis=0).T) > 1e-6))
    return np.ascontiguousarray(out[keep])


def _speed_limit(network: Any, lanelet: Any, default: float) -> float:
    """Smallest MAX_SPEED sign (m/s) on the lanelet, else `default`."""
    limits: list[float] = []
    for sign_id in sorted(lanelet.traffic_signs or ()):
        sign = network.find_traffic_sign_by_id(sign_id)
        if sign is None:
            continue
        for el in sign.traffic_sign_elements:
            name = getattr(el.traffic_sign_element_id, "name", str(el.traffic_sign_element_id))
            if name != "MAX_SPEED" or not el.additional_values:
                continue
            try:
                value = float(el.additional_values[0])
            except (TypeError, ValueError):
                continue
            if math.isfinite(value) and value > 0.0:
                limits.append(value)
    return min(limits) if limits else default


def _lane_geometry(
    lanelet: Any, config: ImportConfig, where: str
) -> tuple[FloatArray, float, FloatArray, FloatArray]:
    """Centreline (N, 2), width (m) and the resampled left / right bounds (M, 2) of a lanelet.
    Raises CommonRoadImportError naming the lanelet when its bounds are degenerate."""
    lid = lanelet.lanelet_id
    bounds = []
    for side in ("left", "right"):
        raw = np.asarray(getattr(lanelet, f"{side}_vertices"), dtype=np.float64)
        if raw.ndim != 2 or raw.shape[0] < 2 or raw.shape[1] != 2:
            raise CommonRoadImportError(
                f"{where}: lanelet {lid}: degenerate bounds: the {side} bound must hold >= 2 "
                f"points (x, y), got shape {raw.shape}"
            )
        if not np.isfinite(raw).all():
            raise CommonRoadImportError(
                f"{where}: lanelet {lid}: degenerate bounds: the {side} bound has non-finite points"
            )
        length = float(pl.arc_length(raw)[-1])
        if not length >= config.min_bound_length_m:
            raise CommonRoadImportError(
                f"{where}: lanelet {lid}: degenerate bounds: the {side} bound must be at least "
                f"{config.min_bound_length_m} m long, got {length:.4g} m"
            )
        bounds.append((raw, length))
    (left_raw, l_len), (right_raw, r_len) = bounds
    n = max(2, math.ceil(0.5 * (l_len + r_len) / config.resample_m) + 1)
    left, right = _resample(left_raw, n), _resample(right_raw, n)
    centre = 0.5 * (left + right)
    widths = np.hypot(*(left - right).T)
    width = float(np.median(widths))
    if not width >= config.min_lane_width_m:
        raise CommonRoadImportError(
            f"{where}: lanelet {lid}: degenerate bounds: the median distance between the left "
            f"and right bound must be >= {config.min_lane_width_m} m, got {width:.4g} m"
        )
    # The left bound must lie left of the direction of travel (else the lanelet is reversed or
    # its bounds cross): the sign of the cross product, at the majority of the points.
    tangent = np.gradient(centre, axis=0)
    cross = tangent[:, 0] * (left - centre)[:, 1] - tangent[:, 1] * (left - centre)[:, 0]
    if not np.count_nonzero(cross > 0.0) > 0.5 * n:
        raise CommonRoadImportError(
            f"{where}: lanelet {lid}: degenerate bounds: the left bound must lie left of the "
            f"right bound, got it on the right at {np.count_nonzero(cross <= 0.0)} of {n} points"
        )
    line = _simplify(centre, config.simplify_m)
    if line.shape[0] < 2 or float(pl.arc_length(line)[-1]) < config.min_bound_length_m:
        raise CommonRoadImportError(
            f"{where}: lanelet {lid}: degenerate bounds: the centreline is shorter than "
            f"{config.min_bound_length_m} m"
        )
    return line, width, left, right


TL_DIRECTIONS = {
    "right": {"right"},
    "straight": {"straight"},
    "left": {"left"},
    "leftStraight": {"left", "straight"},
    "straightRight": {"straight", "right"},
    "leftRight": {"left", "right"},
    "all": {"left", "straight", "right"},
}


def light_schedule(traffic_light: Any, dt: float) -> tuple[dict[str, float] | None, bool]:
    """A CommonRoad traffic light as a dse light ``{cycle_s, offset_s, green_s, yellow_s}``.

    CommonRoad's state at time step k is the cycle element at ``(k - time_offset) mod L``
    (L the cycle length in steps). dse is green for ``(t + offset_s) mod cycle_s`` in
    ``[0, green_s)``, then yellow, then red; so the cycle is rotated to start at its (longest)
    green run. Red-yellow counts as red, inactive as green. Returns (schedule or None when the
    light never stops anyone, exact): ``exact`` is false when the cycle is not one green run, one
    yellow run and one red run (then the green and yellow totals are kept).
    """
    cycle = getattr(traffic_light, "traffic_light_cycle", None)
    if cycle is None or not getattr(traffic_light, "active", True) or not cycle.active:
        return None, True
    seq: list[int] = []
    for el in cycle.cycle_elements or ():
        state = getattr(el.state, "value", str(el.state))
        code = {"green": 0, "inactive": 0, "yellow": 1}.get(state, 2)
        seq.extend([code] * int(el.duration))
    if not seq or all(c == 0 for c in seq):
        return None, True
    arr = np.asarray(seq)
    length = len(seq)
    starts = [i for i in range(length) if arr[i] == 0 and arr[i - 1] != 0]
    if not starts:  # no green at all: green_s = 0 from the yellow (or red) start
        starts = [i for i in range(length) if arr[i] != 2 and arr[i - 1] == 2] or [0]

    def run(i: int) -> int:
        k = 0
        while k < length and arr[(i + k) % length] == arr[i]:
            k += 1
        return k

    start = max(starts, key=run)
    rot = np.roll(arr, -start)
    green = int(np.count_nonzero(rot == 0))
    yellow = int(np.count_nonzero(rot == 1))
    expected = np.concatenate(
        [np.zeros(green, int), np.ones(yellow, int), np.full(length - green - yellow, 2)]
    )
    exact = bool(np.array_equal(rot, expected))
    offset_steps = (-(int(cycle.time_offset) + start)) % length
    return (
        {
            "cycle_s": round(length * dt, 9),
            "offset_s": round(offset_steps * dt, 9),
            "green_s": round(green * dt, 9),
            "yellow_s": round(yellow * dt, 9),
        },
        exact,
    )


def _boundaries(geoms: dict[int, LaneGeom], config: ImportConfig) -> list[dict[str, Any]]:
    """Curbs: the outline of the union of the lanelets, where it runs along a lanelet bound that
    has no adjacent lanelet (so neither the map's open ends nor bounds inside intersections)."""
    import shapely
    from shapely.ops import linemerge, unary_union

    if not geoms:
        return []
    eps = 0.05  # closes floating-point slivers between adjacent lanelets
    polys = [g.polygon.buffer(eps, join_style="mitre") for g in geoms.values()]
    union = unary_union([p for p in polys if not p.is_empty]).buffer(-eps, join_style="mitre")
    candidates = []
    for g in geoms.values():
        if g.adj_left is None:
            candidates.append(shapely.LineString(g.left))
        if g.adj_right is None:
            candidates.append(shapely.LineString(g.right))
    if not candidates or union.is_empty:
        return []
    near = unary_union([c.buffer(0.25, cap_style="flat") for c in candidates])
    parts = union.boundary.intersection(near)
    lines: list[Any] = []
    if parts.geom_type == "LineString":
        lines = [parts]
    elif hasattr(parts, "geoms"):
        lines = [p for p in parts.geoms if p.geom_type == "LineString"]
    if not lines:
        return []
    merged = linemerge(lines)
    pieces = list(merged.geoms) if hasattr(merged, "geoms") else [merged]
    on_bounds = shapely.MultiLineString(candidates)
    out: list[dict[str, Any]] = []
    for piece in pieces:
        coords = np.asarray(piece.coords, dtype=np.float64)
        # The buffer also catches the first 25 cm of the map's open ends (lanelet start / end
        # edges) at each corner: keep only vertices on a candidate bound.
        keep = shapely.distance(shapely.points(coords), on_bounds) <= 2.0 * eps
        breaks = np.flatnonzero(np.diff(keep.astype(np.int8)) != 0) + 1
        for run in np.split(np.arange(len(coords)), breaks):
            if not keep[run[0]] or len(run) < 2:
                continue
            pts = coords[run]
            if float(pl.arc_length(pts)[-1]) < 1.0:
                continue
            pts = _simplify(pts, config.simplify_m)
            if pts.shape[0] >= 2:
                out.append({"id": len(out) + 1, "points": round_points(pts)})
    return out


def round_points(points: FloatArray) -> list[list[float]]:
    return [[round(float(x), DECIMALS), round(float(y), DECIMALS)] for x, y in points]


def _lane_geom(network: Any, lanelet: Any, config: ImportConfig, where: str) -> LaneGeom:
    """The dse lane of one lanelet with its geometry (centreline without repeated points after
    rounding, polygon, bounds); raises :class:`CommonRoadImportError` for degenerate bounds."""
    import shapely

    lid = int(lanelet.lanelet_id)
    line, width, left, right = _lane_geometry(lanelet, config, where)
    polygon = shapely.Polygon(np.vstack([left, right[::-1]]))
    if not polygon.is_valid:
        polygon = polygon.buffer(0)
    lane = {
        "id": lid,
        "centerline": round_points(line),
        "width_m": round(width, 4),
        "speed_limit_mps": round(_speed_limit(network, lanelet, config.default_speed_limit_mps), 4),
        "successors": [int(s) for s in (lanelet.successor or [])],
        "left": int(lanelet.adj_left)
        if lanelet.adj_left is not None and lanelet.adj_left_same_direction
        else None,
        "right": int(lanelet.adj_right)
        if lanelet.adj_right is not None and lanelet.adj_right_same_direction
        else None,
    }
    # JSON rounding may merge points: the lane must keep distinct consecutive points.
    pts = np.asarray(lane["centerline"])
    keep = np.concatenate(([True], np.hypot(*np.diff(pts, axis=0).T) > 0.0))
    lane["centerline"] = pts[keep].tolist()
    return LaneGeom(
        lane=lane,
        centerline=pts[keep],
        s_cum=pl.arc_length(pts[keep]),
        polygon=polygon,
        adj_left=lanelet.adj_left,
        adj_right=lanelet.adj_right,
        left=left,
        right=right,
    )


def _drop_dangling_links(geoms: dict[int, LaneGeom]) -> None:
    """Removes successors (and self-loops), neighbours and adjacencies that point to lanelets
    not in ``geoms`` (skipped ones)."""
    known = set(geoms)
    for g in geoms.values():
        g.lane["successors"] = [s for s in g.lane["successors"] if s in known and s != g.lane["id"]]
        for side in ("left", "right"):
            if g.lane[side] not in known:
                g.lane[side] = None
        # Adjacency to a skipped lanelet: its bound is no longer shared with a kept lanelet.
        if g.adj_left is not None and g.adj_left not in known:
            g.adj_left = None
        if g.adj_right is not None and g.adj_right not in known:
            g.adj_right = None


def _stop_candidates(
    network: Any, geoms: dict[int, LaneGeom], dt: float
) -> tuple[list[StopCandidate], int]:
    """The stop lines of the kept lanelets (at the projection of their midpoint, m along the
    lane) with their traffic lights' schedules, and how many schedules are approximate."""
    stops: list[StopCandidate] = []
    approximate = 0
    for lanelet in sorted(network.lanelets, key=lambda ll: ll.lanelet_id):
        lid = int(lanelet.lanelet_id)
        stop = getattr(lanelet, "stop_line", None)
        if stop is None or lid not in geoms or stop.start is None or stop.end is None:
            continue
        mid = 0.5 * (np.asarray(stop.start, float) + np.asarray(stop.end, float))
        if not np.isfinite(mid).all():
            continue
        g = geoms[lid]
        s_m = float(np.clip(pl.project_many(g.centerline, mid[None, :])[0][0], 0.0, g.s_cum[-1]))
        refs = set(stop.traffic_light_ref or ()) | set(lanelet.traffic_lights or ())
        lights: list[tuple[str, dict[str, Any] | None]] = []
        for ref in sorted(refs):
            tl = network.find_traffic_light_by_id(ref)
            if tl is None:
                continue
            schedule, exact = light_schedule(tl, dt)
            approximate += int(not exact)
            direction = getattr(tl.direction, "value", "all")
            lights.append((direction, schedule))
        stops.append(StopCandidate(lane=lid, s_m=math.floor(s_m * 1e4) / 1e4, lights=lights))
    return stops, approximate


def convert_map(network: Any, dt: float, config: ImportConfig, where: str) -> MapData:
    """Convert a CommonRoad ``LaneletNetwork`` (see the module docstring for the rules).
    Degenerate lanelets are skipped (listed in ``skipped``) and links to them dropped."""
    skipped: list[Skip] = []
    geoms: dict[int, LaneGeom] = {}
    for lanelet in sorted(network.lanelets, key=lambda ll: ll.lanelet_id):
        lid = int(lanelet.lanelet_id)
        try:
            geoms[lid] = _lane_geom(network, lanelet, config, where)
        except CommonRoadImportError as e:
            skipped.append(Skip(where, "lanelet", lid, "degenerate_lanelet", str(e)))
    _drop_dangling_links(geoms)
    predecessors: dict[int, list[int]] = {lid: [] for lid in geoms}
    for lid, g in geoms.items():
        for s in g.lane["successors"]:
            predecessors[s].append(lid)
    stops, approximate = _stop_candidates(network, geoms, dt)
    lanes = [geoms[lid].lane for lid in sorted(geoms)]
    return MapData(
        lanes=lanes,
        boundaries=_boundaries(geoms, config),
        stop_candidates=stops,
        geoms=geoms,
        predecessors=predecessors,
        skipped=skipped,
        approximate_lights=approximate,
    )


# --------------------------------------------------------------------------------------------
