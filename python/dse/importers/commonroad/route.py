"""Route matching: the successor chain of lanelets that best covers a track (dynamic programming
over the samples), extended ahead along the straightest successors, and the stop lines on it.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dse.importers.commonroad.map import TL_DIRECTIONS, LaneGeom, MapData
from dse.importers.commonroad.reader import ImportConfig
from dse.util import polyline as pl

__all__ = [
    "extend_route",
    "lane_heading",
    "match_route",
    "route_stop_lines_of",
    "route_turn",
]


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

logger = logging.getLogger(__name__)
# --------------------------------------------------------------------------------------------
# Route
# --------------------------------------------------------------------------------------------


def _reachable(start: int, succ: dict[int, list[int]], max_hops: int) -> dict[int, tuple[int, ...]]:
    """Lanes reachable from `start` in 1..max_hops successor steps, each with its path (the
    lanes after `start`, ending at it), the shortest path first found."""
    out: dict[int, tuple[int, ...]] = {}
    frontier: list[tuple[int, tuple[int, ...]]] = [(start, ())]
    for _ in range(max_hops):
        nxt: list[tuple[int, tuple[int, ...]]] = []
        for lane, path in frontier:
            for s in succ.get(lane, []):
                if s == start or s in out:
                    continue
                out[s] = (*path, s)
                nxt.append((s, (*path, s)))
        frontier = nxt
    return out


def match_route(
    map_data: MapData, x: FloatArray, y: FloatArray, yaw: FloatArray, config: ImportConfig
) -> list[int]:
    """The successor chain of lanes that best covers a track (N,) of centre positions (m) and
    headings (rad): dynamic programming over the samples, each sample costing 1 outside the
    route's current lane (or when its heading is more than 60 deg off the lane's) plus a small
    tie-break on the distance to the centreline; between two samples the route stays or moves
    up to ``max_route_hops`` successors on. Returns the lane ids in order ([] when no lanelet
    contains any sample)."""
    # heavy optional dependency: shapely, needed by the CommonRoad import only
    import shapely

    n = len(x)
    geoms = map_data.geoms
    ids = sorted(geoms)
    hit: dict[int, np.ndarray] = {}
    dist: dict[int, np.ndarray] = {}
    for lid in ids:
        g = geoms[lid]
        inside = shapely.contains_xy(g.polygon, x, y)
        if not inside.any():
            continue
        s, d = pl.project_many(g.centerline, np.column_stack([x, y]))
        seg = np.clip(np.searchsorted(g.s_cum, s, side="right") - 1, 0, len(g.s_cum) - 2)
        heading = pl.headings(g.centerline)[seg]
        ok = inside & (np.abs(pl.wrap_angle(yaw - heading)) < math.radians(60.0))
        if ok.any():
            hit[lid] = ok
            dist[lid] = np.minimum(np.abs(d), 5.0) / 5.0
    if not hit:
        return []
    states = sorted(hit)
    succ = {lid: geoms[lid].lane["successors"] for lid in geoms}
    reach = {lid: _reachable(lid, succ, config.max_route_hops) for lid in states}
    cost = np.array([[0.0 if hit[lid][k] else 1.0 for lid in states] for k in range(n)])
    cost += 0.05 * np.array([dist[lid] for lid in states]).T
    m = len(states)
    index = {lid: j for j, lid in enumerate(states)}
    # moves[j] = [(i, hops, path)]: the route may come to state j from state i.
    moves: list[list[tuple[int, tuple[int, ...]]]] = [[] for _ in range(m)]
    for i, lid in enumerate(states):
        for target, path in reach[lid].items():
            if target in index:
                moves[index[target]].append((i, path))
    total = cost[0].copy()
    back = np.full((n, m), -1, dtype=np.int64)
    for k in range(1, n):
        new = total.copy()  # staying in the lane
        arg = np.arange(m)
        for j in range(m):
            for i, path in moves[j]:
                c = total[i] + 1e-3 * len(path)
                if c < new[j]:
                    new[j] = c
                    arg[j] = i
        total = new + cost[k]
        back[k] = arg
    j = int(np.argmin(total))
    chain = [j]
    for k in range(n - 1, 0, -1):
        j = int(back[k, j])
        chain.append(j)
    chain.reverse()
    route: list[int] = [states[chain[0]]]
    for j in chain[1:]:
        lid = states[j]
        if lid != route[-1]:
            route.extend(reach[route[-1]][lid])
    return route


def lane_heading(geom: LaneGeom, at_end: bool) -> float:
    h = pl.headings(geom.centerline)
    return float(h[-1] if at_end else h[0])


def extend_route(route: list[int], map_data: MapData, ahead_m: float) -> list[int]:
    """Append the straightest successors until `ahead_m` of lane lies beyond the route's last
    lane; no lane twice."""
    geoms = map_data.geoms
    out = list(route)
    extra = 0.0
    while extra < ahead_m:
        last = geoms[out[-1]]
        options = [s for s in last.lane["successors"] if s not in out]
        if not options:
            break
        h = lane_heading(last, at_end=True)
        best = min(
            options,
            key=lambda s: abs(float(pl.wrap_angle(lane_heading(geoms[s], False) - h))),
        )
        out.append(best)
        extra += float(geoms[best].s_cum[-1])
    return out


def route_turn(route: list[int], lane: int, map_data: MapData) -> str:
    """Direction the route takes after `lane`: heading change over the next 30 m of route."""
    geoms = map_data.geoms
    i = route.index(lane)
    h0 = lane_heading(geoms[lane], at_end=True)
    h1, travelled = h0, 0.0
    for lid in route[i + 1 :]:
        h1 = lane_heading(geoms[lid], at_end=True)
        travelled += float(geoms[lid].s_cum[-1])
        if travelled >= 30.0:
            break
    turn = math.degrees(float(pl.wrap_angle(h1 - h0)))
    return "left" if turn > 30.0 else "right" if turn < -30.0 else "straight"


def route_stop_lines_of(map_data: MapData, route: list[int]) -> list[dict[str, Any]]:
    """The dse stop lines of a vehicle's scenario: on a route lane the light for the direction
    the route takes, elsewhere the light for all directions (else the first)."""
    out: list[dict[str, Any]] = []
    for cand in map_data.stop_candidates:
        stop: dict[str, Any] = {"id": len(out) + 1, "lane": cand.lane, "s_m": cand.s_m}
        if cand.lights:
            want = route_turn(route, cand.lane, map_data) if cand.lane in route else "all"
            chosen = next(
                (s for d, s in cand.lights if want in TL_DIRECTIONS.get(d, set()) or d == want),
                None,
            )
            if chosen is None:
                chosen = next((s for d, s in cand.lights if d == "all"), cand.lights[0][1])
            if chosen is not None:
                stop["light"] = chosen
        out.append(stop)
    return out
