"""Procedural urban courses made of the paper's four situations, in the dse scenario format.

A course is one continuous route: a chain of pieces joined tangentially (position and heading),
each piece its own route lane and its own labelled segment:

* ``straight`` and ``gentle`` (radius >= 80 m) pieces: situation 4, lane following;
* ``sharp`` pieces (lead-in, arc of radius ~8-25 m turning 60-120 deg, lead-out): situation 1;
* ``intersection`` pieces (straight approach with a stop line and a traffic light, the crossing,
  a short exit): situation 2 when the route turns there, 3 when it goes straight on.

Conventions (right-hand traffic): the route lane is the rightmost lane of its direction; a
second lane of the same direction lies to its left (``left`` / ``right`` links); the lanes of the
opposite direction lie beyond them (reversed centrelines, not on the route). Curbs are polylines
offset ``CURB_MARGIN_M`` outside the outermost lanes on both sides of the carriageway, or
``PARKING_STRIP_M`` outside the route lane where the road has a parking strip; parked cars stand in
that strip, beside the route lane, never on it. Intersections have rounded corners; the crossing
road appears as short curb stubs. Lane width, lanes per direction, speed limit and parking change
only at intersections (a *stretch* is the road between two intersections).

The generator is deterministic for a given :class:`CourseParams` (``numpy.random.default_rng``
seeded with ``seed``). The JSON layout is ``docs/scenario-format.md`` (format "dse-scenario",
version 1); :func:`validate_scenario` checks it in Python with errors naming the field path and
the bad value. Units: metres, radians, seconds, m/s.
"""

from __future__ import annotations

import copy
import math
from typing import Any, cast

import numpy as np

from dse.data.scenario import (
    FORMAT_NAME,
    FORMAT_VERSION,
    SITUATION_LANE_FOLLOWING,
    SITUATION_SHARP_TURN,
    SITUATION_TURN_AT_LIGHT,
    BoundaryDoc,
    LaneDoc,
    ObjectDoc,
    ScenarioDoc,
    SegmentDoc,
    StopLineDoc,
    route_points_and_lanes,
    route_stop_lines,
    validate_scenario,
)
from dse.sim.course_geometry import (
    HALF_PI,
    Piece,
    Pose,
    Road,
    intersection_piece,
    plain_curbs,
    sample_path,
)
from dse.sim.course_lanes import piece_lanes, round_points
from dse.sim.course_params import PARKED_CAR_GAP_M, CourseParams
from dse.util import polyline as pl

__all__ = [
    "default_course",
    "generate_course",
]


# --------------------------------------------------------------------------------------------
# The generator
# --------------------------------------------------------------------------------------------


class _Generator:
    """Grows a course piece by piece, rejecting pieces that come too close to earlier ones."""

    def __init__(self, params: CourseParams) -> None:
        self.p = params
        self.rng = np.random.default_rng(params.seed)
        self.pieces: list[Piece] = []
        self.footprints: list[tuple[np.ndarray, float, np.ndarray]] = []

    # ---- random choices ----
    def uniform(self, rng_pair: tuple[float, float]) -> float:
        return float(self.rng.uniform(rng_pair[0], rng_pair[1]))

    def new_road(self) -> Road:
        p = self.p
        n = int(self.rng.integers(p.lanes_per_direction[0], p.lanes_per_direction[1] + 1))
        w = round(self.uniform(p.lane_width_m) / 0.05) * 0.05
        w = float(np.clip(w, p.lane_width_m[0], p.lane_width_m[1]))
        lo, hi = p.speed_limit_kph
        steps = np.arange(math.ceil(lo / 10.0) * 10.0, hi + 1e-9, 10.0)
        limit = float(self.rng.choice(steps)) if len(steps) else self.uniform((lo, hi))
        parking = bool(self.rng.random() < p.parking_probability)
        return Road(n=n, w=w, limit_kph=limit, parking=parking)

    # ---- heading bookkeeping: the course heads east, heading kept in [-90, 90] deg ----
    @staticmethod
    def room_left(h: float) -> float:
        return HALF_PI - h

    @staticmethod
    def room_right(h: float) -> float:
        return h + HALF_PI

    def make_piece(self, situation: int, start: Pose, road: Road) -> Piece | None:
        p, rng = self.p, self.rng
        h = start[2]
        if situation == SITUATION_LANE_FOLLOWING:
            if rng.random() < 0.55:
                piece = Piece(
                    "straight", 4, start, [("line", self.uniform((60.0, 180.0)))], road, road
                )
            else:
                radius = self.uniform(p.gentle_radius_m)
                angle = math.radians(self.uniform((10.0, 40.0)))
                angle = min(angle, 160.0 / radius)
                sign = 1.0 if rng.random() < 0.5 else -1.0
                room = self.room_left(h) if sign > 0 else self.room_right(h)
                if room < angle:
                    sign = -sign
                    room = self.room_left(h) if sign > 0 else self.room_right(h)
                angle = min(angle, room)
                if angle < math.radians(5.0):
                    return None
                prims = [
                    ("line", self.uniform((15.0, 40.0))),
                    ("arc", sign / radius, angle * radius),
                ]
                piece = Piece("gentle", 4, start, prims, road, road)
            plain_curbs(piece)
            return piece
        if situation == SITUATION_SHARP_TURN:
            lo_deg, hi_deg = p.sharp_angle_deg
            options = []
            for sign, room in ((1.0, self.room_left(h)), (-1.0, self.room_right(h))):
                hi = min(math.radians(hi_deg), room)
                if hi >= math.radians(lo_deg) - 1e-9:
                    options.append((sign, hi))
            if not options:
                return None
            sign, hi = options[int(rng.integers(len(options)))]
            angle = self.uniform((math.radians(lo_deg), hi))
            radius = self.uniform(p.sharp_radius_m)
            inside = road.bl if sign > 0 else road.br
            radius = max(radius, inside + 2.0)
            if radius > p.sharp_radius_m[1]:
                return None
            prims = [
                ("line", self.uniform((30.0, 40.0))),
                ("arc", sign / radius, angle * radius),
                ("line", self.uniform((15.0, 25.0))),
            ]
            piece = Piece("sharp", 1, start, prims, road, road)
            plain_curbs(piece)
            return piece
        # intersections
        if situation == SITUATION_TURN_AT_LIGHT:
            turns = [
                name
                for name, room in (("left", self.room_left(h)), ("right", self.room_right(h)))
                if room >= HALF_PI - 1e-9
            ]
            if not turns:
                return None
            turn = turns[int(rng.integers(len(turns)))]
            exit_road = self.new_road()
            crossing = exit_road
            if turn == "left":
                radius = max(road.bl, exit_road.bl) + self.uniform((2.5, 5.5))
            else:
                radius = max(road.br, exit_road.br) + self.uniform((3.0, 6.0))
        else:
            turn = "straight"
            crossing = self.new_road()
            exit_road = self.new_road() if rng.random() < 0.5 else road
            if exit_road is road and rng.random() < 0.5:
                exit_road = Road(road.n, road.w, road.limit_kph, not road.parking)
            radius = 0.0
        approach = self.uniform((40.0, 70.0))
        return intersection_piece(start, turn, approach, road, exit_road, crossing, radius)

    # ---- clearance between pieces ----
    def footprint(self, piece: Piece) -> tuple[np.ndarray, float, np.ndarray]:
        centre = sample_path(piece.start, piece.prims, 0.0)[::2]
        radius = max(piece.road_a.br, piece.road_a.bl, piece.road_e.br, piece.road_e.bl)
        curbs = np.concatenate([c[::2] for c in piece.curbs], axis=0)
        return centre, radius, curbs

    @staticmethod
    def _min_dist(a: np.ndarray, b: np.ndarray) -> float:
        if len(a) == 0 or len(b) == 0:
            return math.inf
        d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2)
        return float(np.sqrt(d2.min()))

    def fits(self, piece: Piece) -> bool:
        centre, radius, curbs = self.footprint(piece)
        gap = 3.0
        for k, (c_prev, r_prev, curbs_prev) in enumerate(self.footprints):
            adjacent = k == len(self.footprints) - 1
            if adjacent:
                prev = self.pieces[k]
                stubs_prev = (
                    np.concatenate(prev.stub_curbs, axis=0) if prev.stub_curbs else np.zeros((0, 2))
                )
                stubs_new = (
                    np.concatenate(piece.stub_curbs, axis=0)
                    if piece.stub_curbs
                    else np.zeros((0, 2))
                )
                if self._min_dist(centre, stubs_prev) < radius + 1.0:
                    return False
                if self._min_dist(stubs_new, c_prev) < r_prev + 1.0:
                    return False
                continue
            if self._min_dist(centre, c_prev) < radius + r_prev + gap:
                return False
            if self._min_dist(centre, curbs_prev) < radius + 1.0:
                return False
            if self._min_dist(curbs, c_prev) < r_prev + 1.0:
                return False
            if self._min_dist(curbs, curbs_prev) < 1.0:
                return False
        return True

    def place(self, piece: Piece) -> None:
        self.pieces.append(piece)
        self.footprints.append(self.footprint(piece))

    def try_place(self, situation: int, start: Pose, road: Road, attempts: int = 25) -> bool:
        for _ in range(attempts):
            piece = self.make_piece(situation, start, road)
            if piece is not None and self.fits(piece):
                self.place(piece)
                return True
        return False

    # ---- parked cars ----
    def park(self, piece: Piece) -> None:
        road = piece.road_a
        if piece.kind != "straight" or not road.parking or self.p.parked_cars_per_100m <= 0.0:
            return
        usable = piece.length - 20.0
        if usable < 6.0:
            return
        count = int(self.rng.poisson(self.p.parked_cars_per_100m * usable / 100.0))
        lengths = [self.uniform((4.2, 4.9)) for _ in range(count)]
        min_gap = 1.0
        while lengths and sum(lengths) + min_gap * (len(lengths) - 1) > usable:
            lengths.pop()
        free = usable - sum(lengths) - min_gap * max(len(lengths) - 1, 0)
        gaps = np.sort(self.rng.uniform(0.0, free, size=len(lengths)))
        slots = []
        pos = 10.0
        prev_gap = 0.0
        for length, gap in zip(lengths, gaps, strict=True):
            pos += gap - prev_gap
            prev_gap = gap
            slots.append((pos + 0.5 * length, length))
            pos += length + min_gap
        x0, y0, h = piece.start
        for s_c, length in slots:
            width = self.uniform((1.75, 1.95))
            lateral = -(0.5 * road.w + PARKED_CAR_GAP_M + 0.5 * width)
            piece.objects.append(
                {
                    "x": x0 + s_c * math.cos(h) - lateral * math.sin(h),
                    "y": y0 + s_c * math.sin(h) + lateral * math.cos(h),
                    "yaw": h + float(self.rng.normal(0.0, 0.02)),
                    "length_m": length,
                    "width_m": width,
                }
            )

    # ---- the course ----
    def run(self) -> list[Piece]:
        p, rng = self.p, self.rng
        road = self.new_road()
        start: Pose = (0.0, 0.0, 0.0)
        first = Piece("straight", 4, start, [("line", self.uniform((70.0, 100.0)))], road, road)
        plain_curbs(first)
        self.place(first)
        required = [1, 2, 3, 4] * p.min_per_situation
        rng.shuffle(required)
        weights = np.array(p.situation_weights) / sum(p.situation_weights)
        placed: list[int] = []
        final_len = 80.0

        def length_so_far() -> float:
            return sum(pc.length for pc in self.pieces)

        middle_count = 0
        guard = 0
        while True:
            guard += 1
            if guard > 10_000:
                raise RuntimeError("generate_course(): could not lay out the course")
            missing = list(required)
            for s in placed:
                if s in missing:
                    missing.remove(s)
            if p.num_pieces is not None:
                remaining_slots = p.num_pieces - 2 - middle_count
                if remaining_slots <= 0:
                    break
                force = len(missing) >= remaining_slots
            else:
                remaining = p.target_length_m - final_len - length_so_far()
                if remaining <= 0.0 and not missing:
                    break
                force = bool(missing) and (remaining <= 120.0 * len(missing) or rng.random() < 0.3)
            situation = int(missing[0]) if force else int(rng.choice([1, 2, 3, 4], p=weights))
            last = self.pieces[-1]
            start = last.end
            road = last.road_e
            if not self.try_place(situation, start, road):
                # Could not fit this situation here: put a straight in between and carry on.
                if not self.try_place(SITUATION_LANE_FOLLOWING, start, road):
                    raise RuntimeError("generate_course(): could not lay out the course")
                situation = SITUATION_LANE_FOLLOWING
            placed.append(situation)
            middle_count += 1
        last = self.pieces[-1]
        end_piece = Piece("straight", 4, last.end, [("line", final_len)], last.road_e, last.road_e)
        plain_curbs(end_piece)
        if not self.fits(end_piece):
            end_piece = Piece("straight", 4, last.end, [("line", 40.0)], last.road_e, last.road_e)
            plain_curbs(end_piece)
        self.place(end_piece)
        for pc in self.pieces:
            self.park(pc)
        return self.pieces


def _merge_polylines(lines: list[list[list[float]]], tol: float = 1e-3) -> list[list[list[float]]]:
    """Join polylines that share an end point (either orientation)."""
    pool = [list(line) for line in lines]
    merged = True
    while merged:
        merged = False
        for i in range(len(pool)):
            a = pool[i]
            for j in range(len(pool)):
                if i == j:
                    continue
                b = pool[j]

                def close(p: list[float], q: list[float]) -> bool:
                    return abs(p[0] - q[0]) < tol and abs(p[1] - q[1]) < tol

                if close(a[-1], b[0]):
                    joined = a + b[1:]
                elif close(a[-1], b[-1]):
                    joined = a + b[-2::-1]
                elif close(a[0], b[-1]):
                    joined = b + a[1:]
                elif close(a[0], b[0]):
                    joined = b[::-1] + a[1:]
                else:
                    continue
                pool[i] = joined
                del pool[j]
                merged = True
                break
            if merged:
                break
    return pool


def _light_schedule(scenario: ScenarioDoc, rng: np.random.Generator, params: CourseParams) -> None:
    """Give every stop line a fixed-time light, timed against a nominal drive so that a car
    arriving meets red at about `red_arrival_probability` of them."""
    route_pts, lane_of = route_points_and_lanes(scenario)
    s_cum = pl.arc_length(route_pts)
    kappa = np.abs(pl.curvature(route_pts))
    limits = {lane["id"]: lane["speed_limit_mps"] for lane in scenario["lanes"]}
    v_lim = np.array([0.9 * limits[lid] for lid in lane_of])
    v_curve = np.sqrt(2.0 / np.maximum(kappa, 1e-6))
    v = np.minimum(v_lim, v_curve)
    ds = np.diff(s_cum)
    for i in range(len(v) - 2, -1, -1):  # braking at 1.5 m/s^2
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 3.0 * ds[i]))
    v[0] = min(v[0], scenario["ego"]["v"])
    for i in range(1, len(v)):  # accelerating at 1.2 m/s^2
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2.4 * ds[i - 1]))
    v_mid = np.maximum(0.5 * (v[1:] + v[:-1]), 0.5)
    t_cum = np.concatenate(([0.0], np.cumsum(ds / v_mid)))
    delay = 0.0
    for s_stop, stop in route_stop_lines(scenario):
        i = int(np.searchsorted(s_cum, s_stop))
        t_arr = float(np.interp(s_stop, s_cum, t_cum)) + delay
        v_arr = float(v[min(i, len(v) - 1)])
        limit_kph = limits[stop["lane"]] * 3.6
        cycle = float(round(float(rng.uniform(*params.light_cycle_s))))
        green = float(round(cycle * float(rng.uniform(*params.green_fraction))))
        yellow = 3.0 if limit_kph <= 35.0 else (3.5 if limit_kph <= 45.0 else 4.0)
        red = cycle - green - yellow
        if rng.random() < params.red_arrival_probability:
            u = float(rng.uniform(0.4, 0.85))  # how far into red the nominal car arrives
            phase = green + yellow + u * red
            delay += (1.0 - u) * red + v_arr / 3.0 + v_arr / 2.4
        else:
            phase = float(rng.uniform(0.1, 0.6)) * green
        offset = (phase - t_arr) % cycle
        stop["light"] = {
            "cycle_s": cycle,
            "offset_s": round(offset, 3),
            "green_s": green,
            "yellow_s": yellow,
        }


def _course_scenario(
    params: CourseParams,
    lanes: list[dict[str, Any]],
    curbs: list[list[list[float]]],
    stop_lines: list[dict[str, Any]],
    objects: list[dict[str, Any]],
    route: list[int],
    segments: list[dict[str, Any]],
) -> ScenarioDoc:
    """The scenario dict of a generated course (before its light schedules): the curbs merged
    into boundaries, the ego at the start of the first lane."""
    boundaries = [{"id": i + 1, "points": line} for i, line in enumerate(_merge_polylines(curbs))]
    first = lanes[0]["centerline"]
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "name": params.name,
        # The pieces are built as plain dicts; validate_scenario checks the assembled document.
        "lanes": cast(list[LaneDoc], lanes),
        "boundaries": cast(list[BoundaryDoc], boundaries),
        "stop_lines": cast(list[StopLineDoc], stop_lines),
        "objects": cast(list[ObjectDoc], objects),
        "road_users": [],
        "route": route,
        "ego": {
            "x": first[0][0],
            "y": first[0][1],
            "yaw": round(math.atan2(first[1][1] - first[0][1], first[1][0] - first[0][0]), 6),
            "v": float(params.initial_speed_mps),
        },
        "segments": cast(list[SegmentDoc], segments),
        "generator": {"module": "dse.sim.course", "params": params.to_dict()},
    }


def generate_course(params: CourseParams) -> ScenarioDoc:
    """Generate a course as a scenario dict (JSON-ready, ``docs/scenario-format.md``).

    Deterministic for `params`. The dict holds ``lanes`` (route lanes have ids 1..K in route
    order; the second lane of the same direction is 1000 + k, opposite-direction lanes
    2000 + k / 3000 + k), ``boundaries`` (curbs), ``stop_lines`` with ``light`` schedules,
    ``objects`` (parked cars), ``road_users`` (empty), ``route``, ``ego`` (the route start),
    ``segments`` (one per piece, situation 1..4) and ``generator`` (the parameters used).
    """
    if not isinstance(params, CourseParams):
        raise ValueError(f"generate_course(): params must be a CourseParams, got {params!r}")
    gen = _Generator(params)
    pieces = gen.run()
    lanes: list[dict[str, Any]] = []
    route: list[int] = []
    curbs: list[list[list[float]]] = []
    stop_lines: list[dict[str, Any]] = []
    objects: list[dict[str, Any]] = []
    segments: list[dict[str, Any]] = []
    s_route = 0.0
    n_pieces = len(pieces)
    for k, pc in enumerate(pieces):
        ra, re_ = pc.road_a, pc.road_e
        width = min(ra.w, re_.w)
        limit = round(min(ra.limit_mps, re_.limit_mps), 4)
        centre = round_points(sample_path(pc.start, pc.prims, 0.0))
        nxt = pieces[k + 1] if k + 1 < n_pieces else None
        prv = pieces[k - 1] if k > 0 else None
        lane_id = k + 1
        route.append(lane_id)
        lanes += piece_lanes(k, pc, prv, nxt, centre, width, limit)
        curbs.extend(round_points(c) for c in pc.curbs)
        length = float(pl.arc_length(np.array(centre))[-1])
        if pc.stop_s is not None:
            stop_lines.append(
                {"id": len(stop_lines) + 1, "lane": lane_id, "s_m": round(pc.stop_s, 4)}
            )
        for obj in pc.objects:
            objects.append(
                {"id": len(objects) + 1, **{key: round(val, 4) for key, val in obj.items()}}
            )
        segments.append(
            {
                "id": k,
                "s_start_m": round(s_route, 4),
                "s_end_m": round(s_route + length, 4),
                "situation": pc.situation,
            }
        )
        s_route += length
    scenario = _course_scenario(params, lanes, curbs, stop_lines, objects, route, segments)
    _light_schedule(scenario, gen.rng, params)
    validate_scenario(scenario, where="generate_course()")
    return scenario


_DEFAULT: ScenarioDoc | None = None


def default_course() -> ScenarioDoc:
    """The built-in default suite: ``generate_course(CourseParams())`` (fixed seed 2020, about
    2.4 km, every situation at least twice). Returns a fresh copy each call."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = generate_course(CourseParams())
    return copy.deepcopy(_DEFAULT)
