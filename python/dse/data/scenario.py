"""The dse scenario format (docs/scenario-format.md, format "dse-scenario", version 2; version 1
is still read): its situation ids, validation with errors naming the field path and the bad value,
atomic JSON I/O, the route helpers every layer shares (route centreline, lane starts, stop lines
along the route) and the traffic-light schedule (the C++ core's ``TrafficLight::state_at``,
through the bindings). Units: metres, radians, seconds, m/s.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, NotRequired, TypedDict

import numpy as np

from dse import _core
from dse.util import polyline as pl
from dse.util.io import atomic_write_text, read_json


class LightDoc(TypedDict, total=False):
    """A fixed-time traffic light (``cycle_s``, ``green_s`` required)."""

    cycle_s: float
    green_s: float
    yellow_s: float
    offset_s: float


class LaneDoc(TypedDict, total=False):
    """A lane: ``centerline`` (>= 2 points), width, speed limit, links to other lane ids."""

    id: int
    centerline: list[list[float]]
    width_m: float
    speed_limit_mps: float
    successors: list[int]
    left: int | None
    right: int | None


class BoundaryDoc(TypedDict):
    """A road boundary (curb) polyline."""

    id: int
    points: list[list[float]]


class StopLineDoc(TypedDict, total=False):
    """A stop line across ``lane`` at arc length ``s_m``, with an optional light."""

    id: int
    lane: int
    s_m: float
    light: LightDoc | None


class ObjectDoc(TypedDict):
    """A static object as an oriented box (centre, heading, size)."""

    id: int
    x: float
    y: float
    yaw: float
    length_m: float
    width_m: float


class RoadUserDoc(TypedDict):
    """Another road user: its size and recorded rows ``[t, x, y, yaw, v]``."""

    id: int
    length_m: float
    width_m: float
    trajectory: list[list[float]]


class EgoDoc(TypedDict):
    """The ego's start state (rear axle); ``a`` and ``steer`` from format version 2 on (0 when
    absent)."""

    x: float
    y: float
    yaw: float
    v: float
    a: NotRequired[float]
    steer: NotRequired[float]


class SegmentDoc(TypedDict, total=False):
    """A labelled stretch of the route (``split``: set by the CommonRoad import)."""

    id: int
    s_start_m: float
    s_end_m: float
    situation: int
    split: str


class ScenarioDoc(TypedDict, total=False):
    """A scenario document (docs/scenario-format.md, versions 1 and 2) as :func:`read_scenario`
    returns it and :func:`write_scenario` writes it: ``format``, ``version``, ``lanes``,
    ``route`` and ``ego`` are required (checked by :func:`validate_scenario`), the rest
    optional. ``split`` and ``source`` are written by the CommonRoad import (the recording's
    split and origin), ``generator`` by the course generator (its parameters)."""

    format: str
    version: int
    name: str
    lanes: list[LaneDoc]
    boundaries: list[BoundaryDoc]
    stop_lines: list[StopLineDoc]
    objects: list[ObjectDoc]
    road_users: list[RoadUserDoc]
    route: list[int]
    ego: EgoDoc
    segments: list[SegmentDoc]
    split: str
    source: dict[str, Any]
    generator: dict[str, Any]


__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "MAX_COORDINATE_M",
    "SITUATION_LANE_FOLLOWING",
    "SITUATION_NAMES",
    "SITUATION_SHARP_TURN",
    "SITUATION_STRAIGHT_AT_LIGHT",
    "SITUATION_TURN_AT_LIGHT",
    "BoundaryDoc",
    "EgoDoc",
    "LaneDoc",
    "LightDoc",
    "ObjectDoc",
    "RoadUserDoc",
    "ScenarioDoc",
    "SegmentDoc",
    "StopLineDoc",
    "light_state",
    "light_state_at",
    "read_scenario",
    "route_centerline",
    "route_lane_starts",
    "route_points_and_lanes",
    "route_stop_lines",
    "traffic_light",
    "validate_scenario",
    "write_scenario",
]


FORMAT_NAME = "dse-scenario"
#: Version 2 adds the ego's start acceleration and steering; version 1 files are still read.
FORMAT_VERSION = 2
#: The largest |x| or |y| (m) a scenario may hold (``dse::kMaxCoordinateM``): the planner's
#: states are float32, which at 1e5 m round a position by up to 4 mm (0.5 m at 1e7 m).
MAX_COORDINATE_M: float = float(_core.MAX_COORDINATE_M)

SITUATION_SHARP_TURN = 1
SITUATION_TURN_AT_LIGHT = 2
SITUATION_STRAIGHT_AT_LIGHT = 3
SITUATION_LANE_FOLLOWING = 4
SITUATION_NAMES: dict[int, str] = {
    SITUATION_SHARP_TURN: "sharp turn",
    SITUATION_TURN_AT_LIGHT: "stop / start / turn at a light",
    SITUATION_STRAIGHT_AT_LIGHT: "stop / start at a light",
    SITUATION_LANE_FOLLOWING: "lane following",
}

# --------------------------------------------------------------------------------------------
# Route helpers (shared with the driver model)
# --------------------------------------------------------------------------------------------


def route_centerline(scenario: ScenarioDoc) -> np.ndarray:
    """The route's concatenated centreline (N, 2) float64: the route lanes' centrelines in
    order, a start point that repeats the previous lane's end dropped (as the C++ ``Route``)."""
    return route_points_and_lanes(scenario)[0]


def route_points_and_lanes(scenario: ScenarioDoc) -> tuple[np.ndarray, np.ndarray]:
    """Route centreline (N, 2) and the lane id of each point (N,) int64."""
    by_id = {lane["id"]: lane for lane in scenario["lanes"]}
    parts: list[np.ndarray] = []
    ids: list[np.ndarray] = []
    last: np.ndarray | None = None
    for lid in scenario["route"]:
        pts = np.asarray(by_id[lid]["centerline"], dtype=np.float64)
        if last is not None and np.hypot(*(pts[0] - last)) < pl.JOIN_TOLERANCE_M:
            pts = pts[1:]
        parts.append(pts)
        ids.append(np.full(len(pts), lid, dtype=np.int64))
        last = pts[-1]
    return np.concatenate(parts, axis=0), np.concatenate(ids)


def route_lane_starts(scenario: ScenarioDoc) -> dict[int, float]:
    """Route arc length (m) at which each route lane starts (like ``Route::lane_starts``)."""
    by_id = {lane["id"]: lane for lane in scenario["lanes"]}
    out: dict[int, float] = {}
    s = 0.0
    route = scenario["route"]
    for i, lid in enumerate(route):
        out[lid] = s
        pts = np.asarray(by_id[lid]["centerline"], dtype=np.float64)
        s += float(pl.arc_length(pts)[-1])
        if i + 1 < len(route):
            nxt = np.asarray(by_id[route[i + 1]]["centerline"][0], dtype=np.float64)
            s += float(np.hypot(*(nxt - pts[-1])))
    return out


def route_stop_lines(scenario: ScenarioDoc) -> list[tuple[float, StopLineDoc]]:
    """Stop lines on route lanes as (route arc length in m, the stop-line dict), sorted by s."""
    starts = route_lane_starts(scenario)
    out = [
        (starts[stop["lane"]] + float(stop["s_m"]), stop)
        for stop in scenario.get("stop_lines", [])
        if stop["lane"] in starts
    ]
    return sorted(out, key=lambda item: item[0])


def traffic_light(stop_line: StopLineDoc) -> _core.TrafficLight | None:
    """The stop line's light as the C++ core's ``TrafficLight`` (the one home of the schedule:
    green for ``(t + offset) mod cycle`` in [0, green), yellow in [green, green + yellow), red
    for the rest; defaults as the C++ scenario reader), or None for a stop line without one."""
    light = stop_line.get("light")
    if not light:
        return None
    return _core.TrafficLight(
        cycle_s=float(light["cycle_s"]),
        offset_s=float(light.get("offset_s", 0.0)),
        green_s=float(light["green_s"]),
        yellow_s=float(light.get("yellow_s", 0.0)),
    )


def light_state_at(stop_line: StopLineDoc, time_s: float) -> int:
    """Light state of a stop line at ``time_s``: 0 green, 1 yellow, 2 red (``TrafficLight::
    state_at`` through the bindings); a stop line without a light is always green."""
    light = traffic_light(stop_line)
    return 0 if light is None else int(light.state_at(float(time_s)))


def light_state(stop_line: StopLineDoc, time_s: float | np.ndarray) -> np.ndarray:
    """:func:`light_state_at` of every time in ``time_s`` (scalar or array), int64 of its shape."""
    t = np.asarray(time_s, dtype=np.float64)
    light = traffic_light(stop_line)
    if light is None:
        return np.zeros(t.shape, dtype=np.int64)
    states = [int(light.state_at(float(x))) for x in t.ravel()]
    return np.asarray(states, dtype=np.int64).reshape(t.shape)


# --------------------------------------------------------------------------------------------
# Validation and I/O
# --------------------------------------------------------------------------------------------


class _Checker:
    def __init__(self, where: str) -> None:
        self.where = where

    def fail(self, path: str, what: str, value: object) -> ValueError:
        shown = json.dumps(value) if _jsonable(value) else repr(value)
        if len(shown) > 80:
            shown = shown[:77] + "..."
        return ValueError(f"{self.where}: {path} {what}, got {shown}")

    def obj(self, value: object, path: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(path, "must be an object", value)
        return value

    def req(self, d: dict[str, Any], path: str, key: str) -> Any:
        if key not in d:
            raise ValueError(
                f"{self.where}: {path}.{key} is missing"
                if path
                else f"{self.where}: {key} is missing"
            )
        return d[key]

    def arr(self, value: object, path: str) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(path, "must be an array", value)
        return value

    def integer(self, value: object, path: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(path, "must be an integer", value)
        return value

    def number(self, value: object, path: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(path, "must be a number", value)
        if not math.isfinite(value):
            raise self.fail(path, "must be finite", value)
        return float(value)

    def positive(self, value: object, path: str) -> float:
        x = self.number(value, path)
        if not x > 0.0:
            raise self.fail(path, "must be positive", value)
        return x

    def polyline(self, value: object, path: str) -> np.ndarray:
        pts = self.arr(value, path)
        if len(pts) < 2:
            raise self.fail(path, "must hold at least 2 points", value)
        out = np.empty((len(pts), 2))
        for i, pt in enumerate(pts):
            p = f"{path}[{i}]"
            if not isinstance(pt, list) or len(pt) != 2:
                raise self.fail(p, "must be a pair [x, y]", pt)
            out[i, 0] = self.number(pt[0], f"{p}[0]")
            out[i, 1] = self.number(pt[1], f"{p}[1]")
        self.coordinates(out, path)
        seg = np.hypot(*np.diff(out, axis=0).T)
        bad = np.flatnonzero(seg <= 1e-9)
        if len(bad):
            i = int(bad[0])
            raise self.fail(f"{path}[{i + 1}]", f"must differ from point {i}", pts[i + 1])
        return out

    def coordinates(self, xy: np.ndarray, path: str) -> None:
        """:meth:`coordinate` of every row of a polyline ``xy`` (N, 2), naming ``path[i]``."""
        far = np.flatnonzero(np.abs(xy).max(axis=1) > MAX_COORDINATE_M)
        if len(far):
            self.coordinate(float(xy[far[0], 0]), float(xy[far[0], 1]), f"{path}[{far[0]}]")

    def coordinate(self, x: float, y: float, path: str) -> None:
        """|x|, |y| <= MAX_COORDINATE_M (the planner's float32 states), else ValueError."""
        if abs(x) > MAX_COORDINATE_M or abs(y) > MAX_COORDINATE_M:
            raise self.fail(
                path,
                f"must lie within {MAX_COORDINATE_M:g} m of the origin in x and y (the "
                "planner's float32 states would round it by more than 4 mm; recentre the map "
                "by subtracting an origin from every coordinate)",
                [x, y],
            )

    def unique_ids(self, items: list[Any], path: str) -> list[int]:
        ids: list[int] = []
        seen: set[int] = set()
        for i, item in enumerate(items):
            d = self.obj(item, f"{path}[{i}]")
            iid = self.integer(self.req(d, f"{path}[{i}]", "id"), f"{path}[{i}].id")
            if iid in seen:
                raise self.fail(f"{path}[{i}].id", "must be unique", iid)
            seen.add(iid)
            ids.append(iid)
        return ids


def _jsonable(value: object) -> bool:
    try:
        json.dumps(value)
    except (TypeError, ValueError):
        return False
    return True


def validate_scenario(scenario: object, where: str = "validate_scenario()") -> None:
    """Check a scenario dict against docs/scenario-format.md (version 1).

    Raises ValueError ``"<where>: <field path> <what>, got <value>"``, e.g.
    ``"validate_scenario(): lanes[2].width_m must be positive, got -1"``. Checks types, required
    fields, finiteness, unique ids, polylines (>= 2 points, consecutive points distinct), links to
    known lanes, stop lines within their lane, light timing, strictly increasing road-user times,
    the route chain (each lane a successor of the one before), ego speed >= 0 and segments.
    Unknown extra fields are allowed.
    """
    ck = _Checker(where)
    sc = ck.obj(scenario, "scenario")
    fmt = ck.req(sc, "", "format")
    if fmt != FORMAT_NAME:
        raise ck.fail("format", f'must be "{FORMAT_NAME}"', fmt)
    version = ck.req(sc, "", "version")
    if (
        isinstance(version, bool)
        or not isinstance(version, int)
        or not 1 <= version <= FORMAT_VERSION
    ):
        raise ck.fail(
            "version", f"must be in [1, {FORMAT_VERSION}] (this reader's versions)", version
        )
    if "name" in sc and not isinstance(sc["name"], str):
        raise ck.fail("name", "must be a string", sc["name"])
    lane_len, successors = _check_lanes(ck, sc)
    boundaries = ck.arr(sc.get("boundaries", []), "boundaries")
    ck.unique_ids(boundaries, "boundaries")
    for i, b in enumerate(boundaries):
        ck.polyline(ck.req(b, f"boundaries[{i}]", "points"), f"boundaries[{i}].points")
    _check_stop_lines(ck, sc, lane_len)
    _check_objects_and_users(ck, sc)
    _check_route_ego_segments(ck, sc, successors)


def _check_lanes(ck: _Checker, sc: dict[str, Any]) -> tuple[dict[int, float], dict[int, list[int]]]:
    """Lanes: ids, centrelines, widths, speed limits, links. Returns each lane's length (m) and
    successors."""
    lanes = ck.arr(ck.req(sc, "", "lanes"), "lanes")
    if not lanes:
        raise ck.fail("lanes", "must hold at least one lane", lanes)
    known = set(ck.unique_ids(lanes, "lanes"))
    lane_len: dict[int, float] = {}
    successors: dict[int, list[int]] = {}
    for i, lane in enumerate(lanes):
        p = f"lanes[{i}]"
        pts = ck.polyline(ck.req(lane, p, "centerline"), f"{p}.centerline")
        lane_len[lane["id"]] = float(pl.arc_length(pts)[-1])
        width = ck.positive(ck.req(lane, p, "width_m"), f"{p}.width_m")
        overlap = pl.self_overlap(pts, width, 2.0 * width)
        if overlap is not None:
            k, s_k, s_near, dist = overlap
            raise ck.fail(
                f"{p}.centerline[{k}]",
                f"(s = {s_k:.1f} m) lies {dist:.2f} m from s = {s_near:.1f} m, within the lane "
                f"width {width:g} m of a place more than twice the width away along it: a lane "
                "that doubles back or loops makes the route position ambiguous (split it)",
                pts[k].tolist(),
            )
        ck.positive(ck.req(lane, p, "speed_limit_mps"), f"{p}.speed_limit_mps")
        succ = ck.arr(lane.get("successors", []), f"{p}.successors")
        for k, sid in enumerate(succ):
            ck.integer(sid, f"{p}.successors[{k}]")
            if sid not in known:
                raise ck.fail(f"{p}.successors[{k}]", "must be a known lane id", sid)
        successors[lane["id"]] = list(succ)
        for side in ("left", "right"):
            nb = lane.get(side)
            if nb is not None:
                ck.integer(nb, f"{p}.{side}")
                if nb not in known:
                    raise ck.fail(f"{p}.{side}", "must be a known lane id or null", nb)
    return lane_len, successors


def _check_stop_lines(ck: _Checker, sc: dict[str, Any], lane_len: dict[int, float]) -> None:
    """Stop lines: on a known lane, within it, and their light timing."""
    stops = ck.arr(sc.get("stop_lines", []), "stop_lines")
    ck.unique_ids(stops, "stop_lines")
    for i, stop in enumerate(stops):
        p = f"stop_lines[{i}]"
        lid = ck.integer(ck.req(stop, p, "lane"), f"{p}.lane")
        if lid not in lane_len:
            raise ck.fail(f"{p}.lane", "must be a known lane id", lid)
        s_m = ck.number(ck.req(stop, p, "s_m"), f"{p}.s_m")
        if not 0.0 <= s_m <= lane_len[lid] + 1e-9:
            raise ck.fail(f"{p}.s_m", f"must be in [0, {lane_len[lid]:.4f}] (lane {lid})", s_m)
        light = stop.get("light")
        if light is not None:
            lp = f"{p}.light"
            ck.obj(light, lp)
            cycle = ck.positive(ck.req(light, lp, "cycle_s"), f"{lp}.cycle_s")
            ck.number(light.get("offset_s", 0.0), f"{lp}.offset_s")
            green = ck.number(ck.req(light, lp, "green_s"), f"{lp}.green_s")
            if not 0.0 <= green <= cycle:
                raise ck.fail(f"{lp}.green_s", "must be in [0, cycle_s]", green)
            yellow = ck.number(light.get("yellow_s", 0.0), f"{lp}.yellow_s")
            if not (yellow >= 0.0 and green + yellow <= cycle):
                raise ck.fail(f"{lp}.yellow_s", "must be in [0, cycle_s - green_s]", yellow)


def _check_objects_and_users(ck: _Checker, sc: dict[str, Any]) -> None:
    """Static objects (pose, size) and road users (size, rows of strictly increasing time)."""
    objects = ck.arr(sc.get("objects", []), "objects")
    ck.unique_ids(objects, "objects")
    for i, ob in enumerate(objects):
        p = f"objects[{i}]"
        for key in ("x", "y", "yaw"):
            ck.number(ck.req(ob, p, key), f"{p}.{key}")
        ck.coordinate(ob["x"], ob["y"], f"{p} (x, y)")
        for key in ("length_m", "width_m"):
            ck.positive(ck.req(ob, p, key), f"{p}.{key}")
    users = ck.arr(sc.get("road_users", []), "road_users")
    ck.unique_ids(users, "road_users")
    for i, user in enumerate(users):
        p = f"road_users[{i}]"
        for key in ("length_m", "width_m"):
            ck.positive(ck.req(user, p, key), f"{p}.{key}")
        rows = ck.arr(ck.req(user, p, "trajectory"), f"{p}.trajectory")
        if not rows:
            raise ck.fail(f"{p}.trajectory", "must hold at least one row", rows)
        t_prev = -math.inf
        for k, row in enumerate(rows):
            rp = f"{p}.trajectory[{k}]"
            if not isinstance(row, list) or len(row) != 5:
                raise ck.fail(rp, "must be a row [t, x, y, yaw, v]", row)
            vals = [ck.number(x, f"{rp}[{j}]") for j, x in enumerate(row)]
            ck.coordinate(vals[1], vals[2], f"{rp} (x, y)")
            if not vals[0] > t_prev:
                raise ck.fail(f"{rp}[0]", "time must increase strictly", vals[0])
            t_prev = vals[0]


def _check_route_ego_segments(
    ck: _Checker, sc: dict[str, Any], successors: dict[int, list[int]]
) -> None:
    """The route chain (each lane a successor of the one before), the ego state, segments."""
    route = ck.arr(ck.req(sc, "", "route"), "route")
    if not route:
        raise ck.fail("route", "must hold at least one lane id", route)
    for i, lid in enumerate(route):
        ck.integer(lid, f"route[{i}]")
        if lid not in successors:
            raise ck.fail(f"route[{i}]", "must be a known lane id", lid)
        if i > 0 and lid not in successors[route[i - 1]]:
            raise ck.fail(f"route[{i}]", f"must be a successor of lane {route[i - 1]}", lid)
    ego = ck.obj(ck.req(sc, "", "ego"), "ego")
    for key in ("x", "y", "yaw"):
        ck.number(ck.req(ego, "ego", key), f"ego.{key}")
    ck.coordinate(ego["x"], ego["y"], "ego (x, y)")
    v = ck.number(ck.req(ego, "ego", "v"), "ego.v")
    if v < 0.0:
        raise ck.fail("ego.v", "must be >= 0", v)
    for key in ("a", "steer"):
        if key in ego:
            if sc["version"] < 2:
                raise ck.fail(f"ego.{key}", "needs format version 2", sc["version"])
            ck.number(ego[key], f"ego.{key}")
    segments = ck.arr(sc.get("segments", []), "segments")
    ck.unique_ids(segments, "segments")
    for i, seg in enumerate(segments):
        p = f"segments[{i}]"
        s0 = ck.number(ck.req(seg, p, "s_start_m"), f"{p}.s_start_m")
        s1 = ck.number(ck.req(seg, p, "s_end_m"), f"{p}.s_end_m")
        if not s1 > s0:
            raise ck.fail(f"{p}.s_end_m", "must exceed s_start_m", s1)
        situation = ck.integer(ck.req(seg, p, "situation"), f"{p}.situation")
        if situation not in SITUATION_NAMES:
            raise ck.fail(f"{p}.situation", "must be in 1..4", situation)


def write_scenario(scenario: ScenarioDoc, path: str | os.PathLike[str]) -> Path:
    """Validate `scenario` and write it as JSON to `path` (atomically: a temporary file in the
    same folder is renamed). Returns the path."""
    validate_scenario(scenario, where="write_scenario()")
    text = json.dumps(scenario, separators=(",", ":"), allow_nan=False)
    return atomic_write_text(path, text + "\n")


def read_scenario(path: str | os.PathLike[str]) -> ScenarioDoc:
    """Read and validate a scenario JSON file; ValueError names the file, the field and the bad
    value (``"read_scenario(course.json): lanes[0].width_m must be positive, got 0"``)."""
    where = f"read_scenario({Path(path)})"
    doc: ScenarioDoc = read_json(path, where=where)
    validate_scenario(doc, where=where)
    return doc


# --------------------------------------------------------------------------------------------
# Picture
