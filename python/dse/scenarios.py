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
import json
import math
import os
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from dse import _polyline as pl

__all__ = [
    "CURB_MARGIN_M",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "PARKING_STRIP_M",
    "SITUATION_LANE_FOLLOWING",
    "SITUATION_NAMES",
    "SITUATION_SHARP_TURN",
    "SITUATION_STRAIGHT_AT_LIGHT",
    "SITUATION_TURN_AT_LIGHT",
    "CourseParams",
    "default_course",
    "generate_course",
    "light_state",
    "light_state_at",
    "plot_course",
    "read_scenario",
    "route_centerline",
    "route_lane_starts",
    "route_stop_lines",
    "validate_scenario",
    "write_scenario",
]

FORMAT_NAME = "dse-scenario"
FORMAT_VERSION = 1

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

#: Curb distance outside the outermost lane edge (m).
CURB_MARGIN_M = 0.5
#: Curb distance outside the route lane edge where the road has a parking strip (m).
PARKING_STRIP_M = 2.3
#: Gap between a parked car and the route lane edge (m).
PARKED_CAR_GAP_M = 0.25
#: Length of the crossing road's curb stubs beyond an intersection (m).
STUB_LENGTH_M = 25.0
#: Corner (fillet) radius of intersection corners the route does not turn around (m).
CORNER_RADIUS_M = 5.0
#: Distance from a stop line to where the crossing (or the turn) begins (m).
STOP_SETBACK_M = 1.5
#: Straight exit of an intersection piece beyond the crossing (m).
EXIT_LENGTH_M = 15.0
#: Centreline sampling: at most this spacing (m) ...
MAX_STEP_M = 1.0
#: ... and at most this heading change per step on arcs (rad), so tight arcs are denser.
MAX_ARC_STEP_RAD = 0.05
#: Coordinates in the JSON are rounded to this many decimals (0.1 mm).
COORD_DECIMALS = 4

_HALF_PI = 0.5 * math.pi
_EPS = 1e-9

Pose = tuple[float, float, float]  # x (m), y (m), heading (rad)
# A path primitive: ("line", length_m) or ("arc", curvature_1pm, length_m).
Primitive = tuple[Any, ...]


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------


def _fail(owner: str, name: str, expected: str, value: object) -> ValueError:
    return ValueError(f"{owner}: {name} must be {expected}, got {value!r}")


def _check_range(
    owner: str, name: str, value: object, lo: float, hi: float, integer: bool = False
) -> tuple[Any, Any]:
    """Check a (min, max) pair inside [lo, hi]; return it as a tuple."""
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise _fail(owner, name, "a (min, max) pair", value)
    a, b = value
    for v in (a, b):
        ok_type = isinstance(v, int) if integer else isinstance(v, (int, float))
        if isinstance(v, bool) or not ok_type or not math.isfinite(float(v)):
            kind = "integers" if integer else "finite numbers"
            raise _fail(owner, name, f"a (min, max) pair of {kind}", value)
    if not (lo <= a <= b <= hi):
        raise _fail(owner, name, f"a pair with {lo} <= min <= max <= {hi}", value)
    return (a, b)


def _check_number(owner: str, name: str, value: object, lo: float, hi: float) -> None:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(float(value))
        or not (lo <= value <= hi)
    ):
        raise _fail(owner, name, f"a number in [{lo}, {hi}]", value)


@dataclass(frozen=True)
class CourseParams:
    """Parameters of :func:`generate_course`. Validated on construction (ValueError names the
    field and the bad value). Ranges are (min, max) pairs sampled uniformly."""

    seed: int = 2020  #: RNG seed; the course is a pure function of these parameters.
    target_length_m: float = 2300.0  #: Route length to reach (when num_pieces is None).
    num_pieces: int | None = None  #: Exact number of pieces (>= 6) instead of a length.
    sharp_radius_m: tuple[float, float] = (8.0, 25.0)  #: Radii of sharp turns (situation 1).
    sharp_angle_deg: tuple[float, float] = (60.0, 120.0)  #: Heading change of sharp turns.
    gentle_radius_m: tuple[float, float] = (80.0, 300.0)  #: Radii of lane-following curves.
    lane_width_m: tuple[float, float] = (3.0, 3.75)  #: Lane widths, per stretch.
    lanes_per_direction: tuple[int, int] = (1, 2)  #: Lanes per direction, per stretch.
    speed_limit_kph: tuple[float, float] = (30.0, 50.0)  #: Limits (10 km/h steps), per stretch.
    parking_probability: float = 0.5  #: Share of stretches with a parking strip.
    parked_cars_per_100m: float = 3.0  #: Parked-car density on straight pieces with parking.
    red_arrival_probability: float = 0.6  #: Lights timed to be red on a nominal arrival.
    light_cycle_s: tuple[float, float] = (60.0, 90.0)  #: Traffic-light cycle lengths.
    green_fraction: tuple[float, float] = (0.35, 0.5)  #: Green time / cycle.
    initial_speed_mps: float = 8.0  #: Ego speed at the route start.
    #: Relative frequency of situations 1, 2, 3, 4 among the pieces after the mandatory ones.
    situation_weights: tuple[float, float, float, float] = (0.25, 0.17, 0.17, 0.41)
    #: Every situation appears at least this often (so that train and test splits by segment
    #: can both hold every situation).
    min_per_situation: int = 2
    name: str = "urban-course"  #: Scenario name.

    def __post_init__(self) -> None:
        owner = "CourseParams"
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise _fail(owner, "seed", "a non-negative integer", self.seed)
        _check_number(owner, "target_length_m", self.target_length_m, 300.0, 100_000.0)
        if self.num_pieces is not None and (
            isinstance(self.num_pieces, bool)
            or not isinstance(self.num_pieces, int)
            or not (6 <= self.num_pieces <= 2000)
        ):
            raise _fail(owner, "num_pieces", "None or an integer in [6, 2000]", self.num_pieces)
        ranges: dict[str, tuple[float, float, bool]] = {
            "sharp_radius_m": (5.0, 60.0, False),
            "sharp_angle_deg": (30.0, 150.0, False),
            "gentle_radius_m": (60.0, 2000.0, False),
            "lane_width_m": (2.5, 4.5, False),
            "lanes_per_direction": (1, 2, True),
            "speed_limit_kph": (10.0, 70.0, False),
            "light_cycle_s": (20.0, 300.0, False),
            "green_fraction": (0.1, 0.9, False),
        }
        for name, (lo, hi, integer) in ranges.items():
            object.__setattr__(
                self, name, _check_range(owner, name, getattr(self, name), lo, hi, integer)
            )
        _check_number(owner, "parking_probability", self.parking_probability, 0.0, 1.0)
        _check_number(owner, "parked_cars_per_100m", self.parked_cars_per_100m, 0.0, 12.0)
        _check_number(owner, "red_arrival_probability", self.red_arrival_probability, 0.0, 1.0)
        _check_number(owner, "initial_speed_mps", self.initial_speed_mps, 0.0, 30.0)
        w = self.situation_weights
        if (
            not isinstance(w, (tuple, list))
            or len(w) != 4
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in w)
            or any(not math.isfinite(x) or x < 0.0 for x in w)
            or sum(w) <= 0.0
        ):
            raise _fail(owner, "situation_weights", "4 non-negative numbers, not all zero", w)
        object.__setattr__(self, "situation_weights", tuple(float(x) for x in w))
        if (
            isinstance(self.min_per_situation, bool)
            or not isinstance(self.min_per_situation, int)
            or not (1 <= self.min_per_situation <= 20)
        ):
            raise _fail(owner, "min_per_situation", "an integer in [1, 20]", self.min_per_situation)
        if self.num_pieces is not None and self.num_pieces < 4 * self.min_per_situation + 2:
            raise _fail(
                owner,
                "num_pieces",
                f">= 4 * min_per_situation + 2 = {4 * self.min_per_situation + 2}",
                self.num_pieces,
            )
        if not isinstance(self.name, str):
            raise _fail(owner, "name", "a string", self.name)

    def to_dict(self) -> dict[str, Any]:
        """The parameters as a JSON-ready dict (tuples become lists)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


# --------------------------------------------------------------------------------------------
# Geometry of pieces
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Road:
    """Cross-section of a stretch, relative to the route lane centreline."""

    n: int  # lanes per direction
    w: float  # lane width (m)
    limit_kph: float
    parking: bool

    @property
    def br(self) -> float:
        """Right curb offset from the route lane centreline (m)."""
        return 0.5 * self.w + (PARKING_STRIP_M if self.parking else CURB_MARGIN_M)

    @property
    def bl(self) -> float:
        """Left curb offset (beyond the opposite lanes) from the route lane centreline (m)."""
        return (2 * self.n - 0.5) * self.w + CURB_MARGIN_M

    @property
    def br_stub(self) -> float:
        """Right curb offset of the same road without parking (used for stubs)."""
        return 0.5 * self.w + CURB_MARGIN_M

    @property
    def half_width(self) -> float:
        """Distance from the divider to either curb without parking (m)."""
        return self.n * self.w + CURB_MARGIN_M

    @property
    def limit_mps(self) -> float:
        return self.limit_kph / 3.6


@dataclass
class _Piece:
    kind: str  # "straight" | "gentle" | "sharp" | "intersection"
    situation: int
    start: Pose
    prims: list[Primitive]
    road_a: _Road  # road at the start (approach)
    road_e: _Road  # road at the end (exit); equals road_a except at intersections
    stop_s: float | None = None  # stop-line arc length along the piece
    blend: tuple[float, float] | None = None  # arc-length interval where offsets change
    curbs: list[np.ndarray] = field(default_factory=list)
    stub_curbs: list[np.ndarray] = field(default_factory=list)
    objects: list[dict[str, float]] = field(default_factory=list)
    turn: str = "none"  # "left" | "right" | "straight" | "none"

    @property
    def length(self) -> float:
        return float(sum(p[-1] for p in self.prims))

    @property
    def end(self) -> Pose:
        return _eval_prims(self.start, self.prims, np.array([self.length]))[0][0]


def _prim_starts(start: Pose, prims: Sequence[Primitive]) -> list[tuple[Pose, float]]:
    """Start pose and start arc length of every primitive."""
    out: list[tuple[Pose, float]] = []
    x, y, h = start
    s = 0.0
    for p in prims:
        out.append(((x, y, h), s))
        if p[0] == "line":
            length = p[1]
            x, y = x + length * math.cos(h), y + length * math.sin(h)
        else:
            k, length = p[1], p[2]
            h1 = h + k * length
            x, y = x + (math.sin(h1) - math.sin(h)) / k, y - (math.cos(h1) - math.cos(h)) / k
            h = h1
        s += p[-1]
    return out


def _eval_prims(
    start: Pose, prims: Sequence[Primitive], s: np.ndarray
) -> tuple[list[Pose], np.ndarray]:
    """Evaluate the chain at arc lengths `s` (M,). Returns (poses, kappa) with M poses."""
    starts = _prim_starts(start, prims)
    bounds = np.array([s0 for _, s0 in starts] + [starts[-1][1] + prims[-1][-1]])
    idx = np.clip(np.searchsorted(bounds, s, side="right") - 1, 0, len(prims) - 1)
    poses: list[Pose] = []
    kappa = np.zeros(len(s))
    for m, (si, j) in enumerate(zip(s, idx, strict=True)):
        (x0, y0, h0), s0 = starts[j]
        u = float(si) - s0
        p = prims[j]
        if p[0] == "line":
            poses.append((x0 + u * math.cos(h0), y0 + u * math.sin(h0), h0))
        else:
            k = p[1]
            h = h0 + k * u
            poses.append(
                (x0 + (math.sin(h) - math.sin(h0)) / k, y0 - (math.cos(h) - math.cos(h0)) / k, h)
            )
            kappa[m] = k
    return poses, kappa


def _s_grid(prims: Sequence[Primitive], max_offset: float) -> np.ndarray:
    """Arc-length samples of a primitive chain: <= MAX_STEP_M apart on the offset curve and
    <= MAX_ARC_STEP_RAD of heading change on arcs."""
    parts = [np.array([0.0])]
    s0 = 0.0
    for p in prims:
        length = p[-1]
        step = MAX_STEP_M
        if p[0] == "arc":
            k = abs(p[1])
            step = min(step, MAX_ARC_STEP_RAD / k)
            step = min(step, MAX_STEP_M / (1.0 + k * max_offset))
        n = max(1, math.ceil(length / step - 1e-9))
        parts.append(s0 + np.linspace(0.0, length, n + 1)[1:])
        s0 += length
    return np.concatenate(parts)


def _sample(
    start: Pose, prims: Sequence[Primitive], offset: Callable[[np.ndarray], np.ndarray] | float
) -> np.ndarray:
    """Sample the chain offset laterally (positive: left) by `offset` (m, constant or a function
    of the piece arc length). Returns points (N, 2)."""
    if callable(offset):
        probe = _s_grid(prims, 0.0)
        max_off = float(np.max(np.abs(offset(probe))))
    else:
        max_off = abs(offset)
    s = _s_grid(prims, max_off)
    poses, _ = _eval_prims(start, prims, s)
    arr = np.array(poses)
    d = offset(s) if callable(offset) else np.full(len(s), float(offset))
    x = arr[:, 0] - d * np.sin(arr[:, 2])
    y = arr[:, 1] + d * np.cos(arr[:, 2])
    return np.column_stack([x, y]).astype(np.float64)


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return np.asarray(u * u * (3.0 - 2.0 * u), dtype=np.float64)


def _blended(
    d_a: float, d_e: float, blend: tuple[float, float] | None
) -> Callable[[np.ndarray], np.ndarray] | float:
    if blend is None or abs(d_a - d_e) < 1e-12:
        return d_a
    s0, s1 = blend

    def f(s: np.ndarray) -> np.ndarray:
        return np.asarray(
            d_a + (d_e - d_a) * _smoothstep((np.asarray(s) - s0) / (s1 - s0)), dtype=np.float64
        )

    return f


def _line_points(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Points from a to b (inclusive) at most MAX_STEP_M apart, (N, 2)."""
    n = max(1, math.ceil(float(np.hypot(*(b - a))) / MAX_STEP_M))
    u = np.linspace(0.0, 1.0, n + 1)[:, None]
    return np.asarray(a[None, :] + u * (b - a)[None, :], dtype=np.float64)


def _corner(
    c: tuple[float, float],
    u1: tuple[float, float],
    u2: tuple[float, float],
    r: float,
    l1: float,
    l2: float,
) -> np.ndarray:
    """A curb around a rounded corner, in local coordinates (N, 2).

    The curb runs along direction `u1` towards the corner point `c` (covering `l1` metres before
    the fillet), turns around a fillet of radius `r` and leaves along `u2` for `l2` metres.
    """
    cc, a, b = np.array(c), np.array(u1), np.array(u2)
    t1, t2 = cc - a * r, cc + b * r
    centre = cc - a * r + b * r
    n_arc = max(2, math.ceil(_HALF_PI / MAX_ARC_STEP_RAD))
    phi = np.linspace(0.0, _HALF_PI, n_arc + 1)[:, None]
    arc = centre[None, :] + r * (-b[None, :] * np.cos(phi) + a[None, :] * np.sin(phi))
    parts = []
    if l1 > 1e-6:
        parts.append(_line_points(t1 - a * l1, t1)[:-1])
    parts.append(arc)
    if l2 > 1e-6:
        parts.append(_line_points(t2, t2 + b * l2)[1:])
    return np.concatenate(parts, axis=0)


def _to_world(pose: Pose, local: np.ndarray) -> np.ndarray:
    x0, y0, h0 = pose
    c, s = math.cos(h0), math.sin(h0)
    return np.column_stack(
        [x0 + c * local[:, 0] - s * local[:, 1], y0 + s * local[:, 0] + c * local[:, 1]]
    )


def _plain_curbs(piece: _Piece) -> None:
    road = piece.road_a
    piece.curbs = [
        _sample(piece.start, piece.prims, -road.br),
        _sample(piece.start, piece.prims, road.bl),
    ]


def _intersection(
    start: Pose,
    turn: str,
    approach_m: float,
    road_a: _Road,
    road_e: _Road,
    crossing: _Road,
    turn_radius_m: float,
) -> _Piece:
    """Build an intersection piece in a local frame (x along the approach, route lane on y = 0).

    `road_e` is the road after the intersection: for a turn it is the crossing road itself, for
    straight on it continues the approach road and `crossing` gives the crossing road.
    """
    la, r = approach_m, turn_radius_m
    rc, ls = CORNER_RADIUS_M, STUB_LENGTH_M
    corners: list[np.ndarray] = []
    stubs: list[np.ndarray] = []
    if turn == "straight":
        hc = crossing.half_width
        x0 = la + STOP_SETBACK_M + rc + hc
        x_end = x0 + hc + rc + EXIT_LENGTH_M
        prims: list[Primitive] = [("line", x_end)]
        sw = _corner((x0 - hc, -road_a.br), (1, 0), (0, -1), rc, x0 - hc - rc, ls)
        nw = _corner((x0 - hc, road_a.bl), (1, 0), (0, 1), rc, x0 - hc - rc, ls)
        ne = _corner((x0 + hc, road_e.bl), (0, -1), (1, 0), rc, ls, x_end - x0 - hc - rc)
        se = _corner((x0 + hc, -road_e.br), (0, 1), (1, 0), rc, ls, x_end - x0 - hc - rc)
        corners = [sw, nw, ne, se]
        stubs = [sw[-30:], nw[-30:], ne[:30], se[:30]]
        blend = (la, x_end - EXIT_LENGTH_M)
    elif turn == "right":
        r_fillet = r - max(road_a.br, road_e.br)
        xs = la + STOP_SETBACK_M
        xe = xs + r
        x0 = xe + (road_e.n - 0.5) * road_e.w
        y_south = -(road_a.br_stub + rc)
        y_end = min(-r, y_south) - EXIT_LENGTH_M
        prims = [("line", xs), ("arc", -1.0 / r, _HALF_PI * r), ("line", -y_end - r)]
        c_sw = (xe - road_e.br, -road_a.br)
        sw = _corner(
            c_sw, (1, 0), (0, -1), r_fillet, c_sw[0] - r_fillet, c_sw[1] - r_fillet - y_end
        )
        c_nw = (x0 - road_e.half_width, road_a.bl)
        nw = _corner(c_nw, (1, 0), (0, 1), rc, c_nw[0] - rc, ls)
        c_ne = (x0 + road_e.half_width, road_a.bl)
        ne = _corner(c_ne, (0, -1), (1, 0), rc, ls, ls)
        c_se = (xe + road_e.bl, -road_a.br_stub)
        se = _corner(c_se, (0, 1), (1, 0), rc, c_se[1] - rc - y_end, ls)
        corners = [sw, nw, ne, se]
        stubs = [nw[-30:], ne, se[-30:]]
        blend = (la, xs + _HALF_PI * r)
    elif turn == "left":
        r_fillet = r - max(road_a.bl, road_e.bl)
        xs = la + STOP_SETBACK_M + max(0.0, rc - r_fillet)
        xe = xs + r
        x0 = xe - (road_e.n - 0.5) * road_e.w
        y_north = max(road_a.bl + r_fillet, road_a.bl + rc)
        y_end = max(r, y_north) + EXIT_LENGTH_M
        prims = [("line", xs), ("arc", 1.0 / r, _HALF_PI * r), ("line", y_end - r)]
        c_nw = (xe - road_e.bl, road_a.bl)
        nw = _corner(c_nw, (1, 0), (0, 1), r_fillet, c_nw[0] - r_fillet, y_end - c_nw[1] - r_fillet)
        c_sw = (x0 - road_e.half_width, -road_a.br)
        sw = _corner(c_sw, (1, 0), (0, -1), rc, c_sw[0] - rc, ls)
        c_ne = (xe + road_e.br, road_a.bl)
        ne = _corner(c_ne, (0, -1), (1, 0), rc, y_end - c_ne[1] - rc, ls)
        c_se = (x0 + road_e.half_width, -road_a.br_stub)
        se = _corner(c_se, (0, 1), (1, 0), rc, ls, ls)
        corners = [sw, nw, ne, se]
        stubs = [sw[-30:], ne[-30:], se]
        blend = (la, xs + _HALF_PI * r)
    else:
        raise ValueError(f"_intersection(): unknown turn {turn!r}")
    situation = SITUATION_STRAIGHT_AT_LIGHT if turn == "straight" else SITUATION_TURN_AT_LIGHT
    piece = _Piece(
        kind="intersection",
        situation=situation,
        start=start,
        prims=prims,
        road_a=road_a,
        road_e=road_e,
        stop_s=la,
        blend=blend,
        turn=turn,
    )
    piece.curbs = [_to_world(start, c) for c in corners]
    piece.stub_curbs = [_to_world(start, c) for c in stubs]
    return piece


# --------------------------------------------------------------------------------------------
# The generator
# --------------------------------------------------------------------------------------------


class _Generator:
    """Grows a course piece by piece, rejecting pieces that come too close to earlier ones."""

    def __init__(self, params: CourseParams) -> None:
        self.p = params
        self.rng = np.random.default_rng(params.seed)
        self.pieces: list[_Piece] = []
        self.footprints: list[tuple[np.ndarray, float, np.ndarray]] = []

    # ---- random choices ----
    def uniform(self, rng_pair: tuple[float, float]) -> float:
        return float(self.rng.uniform(rng_pair[0], rng_pair[1]))

    def new_road(self) -> _Road:
        p = self.p
        n = int(self.rng.integers(p.lanes_per_direction[0], p.lanes_per_direction[1] + 1))
        w = round(self.uniform(p.lane_width_m) / 0.05) * 0.05
        w = float(np.clip(w, p.lane_width_m[0], p.lane_width_m[1]))
        lo, hi = p.speed_limit_kph
        steps = np.arange(math.ceil(lo / 10.0) * 10.0, hi + 1e-9, 10.0)
        limit = float(self.rng.choice(steps)) if len(steps) else self.uniform((lo, hi))
        parking = bool(self.rng.random() < p.parking_probability)
        return _Road(n=n, w=w, limit_kph=limit, parking=parking)

    # ---- heading bookkeeping: the course heads east, heading kept in [-90, 90] deg ----
    @staticmethod
    def room_left(h: float) -> float:
        return _HALF_PI - h

    @staticmethod
    def room_right(h: float) -> float:
        return h + _HALF_PI

    def make_piece(self, situation: int, start: Pose, road: _Road) -> _Piece | None:
        p, rng = self.p, self.rng
        h = start[2]
        if situation == SITUATION_LANE_FOLLOWING:
            if rng.random() < 0.55:
                piece = _Piece(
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
                piece = _Piece("gentle", 4, start, prims, road, road)
            _plain_curbs(piece)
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
            piece = _Piece("sharp", 1, start, prims, road, road)
            _plain_curbs(piece)
            return piece
        # intersections
        if situation == SITUATION_TURN_AT_LIGHT:
            turns = [
                name
                for name, room in (("left", self.room_left(h)), ("right", self.room_right(h)))
                if room >= _HALF_PI - 1e-9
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
                exit_road = _Road(road.n, road.w, road.limit_kph, not road.parking)
            radius = 0.0
        approach = self.uniform((40.0, 70.0))
        return _intersection(start, turn, approach, road, exit_road, crossing, radius)

    # ---- clearance between pieces ----
    def footprint(self, piece: _Piece) -> tuple[np.ndarray, float, np.ndarray]:
        centre = _sample(piece.start, piece.prims, 0.0)[::2]
        radius = max(piece.road_a.br, piece.road_a.bl, piece.road_e.br, piece.road_e.bl)
        curbs = np.concatenate([c[::2] for c in piece.curbs], axis=0)
        return centre, radius, curbs

    @staticmethod
    def _min_dist(a: np.ndarray, b: np.ndarray) -> float:
        if len(a) == 0 or len(b) == 0:
            return math.inf
        d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2)
        return float(np.sqrt(d2.min()))

    def fits(self, piece: _Piece) -> bool:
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

    def place(self, piece: _Piece) -> None:
        self.pieces.append(piece)
        self.footprints.append(self.footprint(piece))

    def try_place(self, situation: int, start: Pose, road: _Road, attempts: int = 25) -> bool:
        for _ in range(attempts):
            piece = self.make_piece(situation, start, road)
            if piece is not None and self.fits(piece):
                self.place(piece)
                return True
        return False

    # ---- parked cars ----
    def park(self, piece: _Piece) -> None:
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
    def run(self) -> list[_Piece]:
        p, rng = self.p, self.rng
        road = self.new_road()
        start: Pose = (0.0, 0.0, 0.0)
        first = _Piece("straight", 4, start, [("line", self.uniform((70.0, 100.0)))], road, road)
        _plain_curbs(first)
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
        end_piece = _Piece("straight", 4, last.end, [("line", final_len)], last.road_e, last.road_e)
        _plain_curbs(end_piece)
        if not self.fits(end_piece):
            end_piece = _Piece("straight", 4, last.end, [("line", 40.0)], last.road_e, last.road_e)
            _plain_curbs(end_piece)
        self.place(end_piece)
        for pc in self.pieces:
            self.park(pc)
        return self.pieces


def _round_points(points: np.ndarray) -> list[list[float]]:
    r = np.round(points, COORD_DECIMALS)
    # Rounding never merges neighbours (samples are >= ~0.3 m apart), but guard anyway.
    keep = np.concatenate(([True], np.any(np.abs(np.diff(r, axis=0)) > 0.0, axis=1)))
    return [[float(a), float(b)] for a, b in r[keep]]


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


def _light_schedule(
    scenario: dict[str, Any], rng: np.random.Generator, params: CourseParams
) -> None:
    """Give every stop line a fixed-time light, timed against a nominal drive so that a car
    arriving meets red at about `red_arrival_probability` of them."""
    route_pts, lane_of = _route_points_and_lanes(scenario)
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


def generate_course(params: CourseParams) -> dict[str, Any]:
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

    def neighbour_id(k: int) -> int:
        return 1000 + k + 1

    def opposite_id(k: int, j: int) -> int:
        return 2000 + 1000 * j + k + 1

    def has_neighbour(pc: _Piece) -> bool:
        return pc.road_a.n == 2 and pc.road_e.n == 2

    def has_opposite(pc: _Piece) -> bool:
        return pc.road_a.n == pc.road_e.n

    for k, pc in enumerate(pieces):
        ra, re_ = pc.road_a, pc.road_e
        width = min(ra.w, re_.w)
        limit = round(min(ra.limit_mps, re_.limit_mps), 4)
        centre = _round_points(_sample(pc.start, pc.prims, 0.0))
        nxt = pieces[k + 1] if k + 1 < n_pieces else None
        prv = pieces[k - 1] if k > 0 else None
        lane_id = k + 1
        route.append(lane_id)
        lanes.append(
            {
                "id": lane_id,
                "centerline": centre,
                "width_m": round(width, 4),
                "speed_limit_mps": limit,
                "successors": [lane_id + 1] if nxt is not None else [],
                "left": neighbour_id(k) if has_neighbour(pc) else None,
                "right": None,
            }
        )
        if has_neighbour(pc):
            pts = _sample(pc.start, pc.prims, _blended(ra.w, re_.w, pc.blend))
            lanes.append(
                {
                    "id": neighbour_id(k),
                    "centerline": _round_points(pts),
                    "width_m": round(width, 4),
                    "speed_limit_mps": limit,
                    "successors": [neighbour_id(k + 1)]
                    if nxt is not None and has_neighbour(nxt)
                    else [],
                    "left": None,
                    "right": lane_id,
                }
            )
        if has_opposite(pc):
            n = ra.n
            for j in range(n):
                off = _blended((n + j) * ra.w, (n + j) * re_.w, pc.blend)
                pts = _sample(pc.start, pc.prims, off)[::-1]
                succ = (
                    [opposite_id(k - 1, j)]
                    if prv is not None and has_opposite(prv) and prv.road_e.n == n
                    else []
                )
                lanes.append(
                    {
                        "id": opposite_id(k, j),
                        "centerline": _round_points(pts),
                        "width_m": round(width, 4),
                        "speed_limit_mps": limit,
                        "successors": succ,
                        # Seen from the opposite direction the lane nearer the divider is left.
                        "left": opposite_id(k, j - 1) if j > 0 else None,
                        "right": opposite_id(k, j + 1) if j + 1 < n else None,
                    }
                )
        curbs.extend(_round_points(c) for c in pc.curbs)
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
    boundaries = [{"id": i + 1, "points": line} for i, line in enumerate(_merge_polylines(curbs))]
    first = lanes[0]["centerline"]
    scenario: dict[str, Any] = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "name": params.name,
        "lanes": lanes,
        "boundaries": boundaries,
        "stop_lines": stop_lines,
        "objects": objects,
        "road_users": [],
        "route": route,
        "ego": {
            "x": first[0][0],
            "y": first[0][1],
            "yaw": round(math.atan2(first[1][1] - first[0][1], first[1][0] - first[0][0]), 6),
            "v": float(params.initial_speed_mps),
        },
        "segments": segments,
        "generator": {"module": "dse.scenarios", "params": params.to_dict()},
    }
    _light_schedule(scenario, gen.rng, params)
    validate_scenario(scenario, where="generate_course()")
    return scenario


_DEFAULT: dict[str, Any] | None = None


def default_course() -> dict[str, Any]:
    """The built-in default suite: ``generate_course(CourseParams())`` (fixed seed 2020, about
    2.4 km, every situation at least twice). Returns a fresh copy each call."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = generate_course(CourseParams())
    return copy.deepcopy(_DEFAULT)


# --------------------------------------------------------------------------------------------
# Route helpers (shared with the driver model)
# --------------------------------------------------------------------------------------------


def route_centerline(scenario: dict[str, Any]) -> np.ndarray:
    """The route's concatenated centreline (N, 2) float64: the route lanes' centrelines in
    order, a start point that repeats the previous lane's end dropped (as the C++ ``Route``)."""
    return _route_points_and_lanes(scenario)[0]


def _route_points_and_lanes(scenario: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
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


def route_lane_starts(scenario: dict[str, Any]) -> dict[int, float]:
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


def route_stop_lines(scenario: dict[str, Any]) -> list[tuple[float, dict[str, Any]]]:
    """Stop lines on route lanes as (route arc length in m, the stop-line dict), sorted by s."""
    starts = route_lane_starts(scenario)
    out = [
        (starts[stop["lane"]] + float(stop["s_m"]), stop)
        for stop in scenario.get("stop_lines", [])
        if stop["lane"] in starts
    ]
    return sorted(out, key=lambda item: item[0])


def light_state(stop_line: dict[str, Any], time_s: float | np.ndarray) -> np.ndarray:
    """Light state of a stop line at `time_s` (scalar or array): 0 green, 1 yellow, 2 red.

    Green for ``(t + offset) mod cycle`` in [0, green), yellow in [green, green + yellow), red
    for the rest (docs/scenario-format.md); a stop line without a light is always green.
    """
    t = np.asarray(time_s, dtype=np.float64)
    light = stop_line.get("light")
    if not light:
        return np.zeros(t.shape, dtype=np.int64)
    cycle = float(light["cycle_s"])
    phase = np.mod(t + float(light.get("offset_s", 0.0)), cycle)
    green = float(light["green_s"])
    yellow = float(light.get("yellow_s", 0.0))
    return np.where(phase < green, 0, np.where(phase < green + yellow, 1, 2)).astype(np.int64)


def light_state_at(stop_line: dict[str, Any], time_s: float) -> int:
    """Scalar version of :func:`light_state`: 0 green, 1 yellow, 2 red at `time_s`."""
    light = stop_line.get("light")
    if not light:
        return 0
    phase = math.fmod(time_s + float(light.get("offset_s", 0.0)), float(light["cycle_s"]))
    if phase < 0.0:
        phase += float(light["cycle_s"])
    green = float(light["green_s"])
    if phase < green:
        return 0
    return 1 if phase < green + float(light.get("yellow_s", 0.0)) else 2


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
        seg = np.hypot(*np.diff(out, axis=0).T)
        bad = np.flatnonzero(seg <= 1e-9)
        if len(bad):
            i = int(bad[0])
            raise self.fail(f"{path}[{i + 1}]", f"must differ from point {i}", pts[i + 1])
        return out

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
    if isinstance(version, bool) or not isinstance(version, int) or version != FORMAT_VERSION:
        raise ck.fail("version", f"must be {FORMAT_VERSION} (this reader's version)", version)
    if "name" in sc and not isinstance(sc["name"], str):
        raise ck.fail("name", "must be a string", sc["name"])

    lanes = ck.arr(ck.req(sc, "", "lanes"), "lanes")
    if not lanes:
        raise ck.fail("lanes", "must hold at least one lane", lanes)
    lane_ids = ck.unique_ids(lanes, "lanes")
    known = set(lane_ids)
    lane_len: dict[int, float] = {}
    successors: dict[int, list[int]] = {}
    for i, lane in enumerate(lanes):
        p = f"lanes[{i}]"
        pts = ck.polyline(ck.req(lane, p, "centerline"), f"{p}.centerline")
        lane_len[lane["id"]] = float(pl.arc_length(pts)[-1])
        ck.positive(ck.req(lane, p, "width_m"), f"{p}.width_m")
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

    boundaries = ck.arr(sc.get("boundaries", []), "boundaries")
    ck.unique_ids(boundaries, "boundaries")
    for i, b in enumerate(boundaries):
        ck.polyline(ck.req(b, f"boundaries[{i}]", "points"), f"boundaries[{i}].points")

    stops = ck.arr(sc.get("stop_lines", []), "stop_lines")
    ck.unique_ids(stops, "stop_lines")
    for i, stop in enumerate(stops):
        p = f"stop_lines[{i}]"
        lid = ck.integer(ck.req(stop, p, "lane"), f"{p}.lane")
        if lid not in known:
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

    objects = ck.arr(sc.get("objects", []), "objects")
    ck.unique_ids(objects, "objects")
    for i, ob in enumerate(objects):
        p = f"objects[{i}]"
        for key in ("x", "y", "yaw"):
            ck.number(ck.req(ob, p, key), f"{p}.{key}")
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
            if not vals[0] > t_prev:
                raise ck.fail(f"{rp}[0]", "time must increase strictly", vals[0])
            t_prev = vals[0]

    route = ck.arr(ck.req(sc, "", "route"), "route")
    if not route:
        raise ck.fail("route", "must hold at least one lane id", route)
    for i, lid in enumerate(route):
        ck.integer(lid, f"route[{i}]")
        if lid not in known:
            raise ck.fail(f"route[{i}]", "must be a known lane id", lid)
        if i > 0 and lid not in successors[route[i - 1]]:
            raise ck.fail(f"route[{i}]", f"must be a successor of lane {route[i - 1]}", lid)

    ego = ck.obj(ck.req(sc, "", "ego"), "ego")
    for key in ("x", "y", "yaw"):
        ck.number(ck.req(ego, "ego", key), f"ego.{key}")
    v = ck.number(ck.req(ego, "ego", "v"), "ego.v")
    if v < 0.0:
        raise ck.fail("ego.v", "must be >= 0", v)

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


def write_scenario(scenario: dict[str, Any], path: str | os.PathLike[str]) -> Path:
    """Validate `scenario` and write it as JSON to `path` (atomically: a temporary file in the
    same folder is renamed). Returns the path."""
    validate_scenario(scenario, where="write_scenario()")
    out = Path(path)
    text = json.dumps(scenario, separators=(",", ":"), allow_nan=False)
    fd, tmp = tempfile.mkstemp(prefix=out.name + ".", suffix=".tmp", dir=out.parent or ".")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.write("\n")
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return out


def read_scenario(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and validate a scenario JSON file; ValueError names the file, the field and the bad
    value (``"read_scenario(course.json): lanes[0].width_m must be positive, got 0"``)."""
    p = Path(path)
    where = f"read_scenario({p})"
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ValueError(f"{where}: cannot read the file: {e}") from e
    try:
        doc: dict[str, Any] = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{where}: malformed JSON: {e}") from e
    validate_scenario(doc, where=where)
    return doc


# --------------------------------------------------------------------------------------------
# Picture
# --------------------------------------------------------------------------------------------

_SITUATION_COLORS = {1: "#d62728", 2: "#ff7f0e", 3: "#1f77b4", 4: "#2ca02c"}


def plot_course(
    scenario: dict[str, Any],
    path: str | os.PathLike[str],
    odometry: Any = None,
    extent: tuple[float, float, float, float] | None = None,
    paths: dict[str, tuple[Any, Any]] | None = None,
    title: str | None = None,
) -> Path:
    """Write a PNG top view of the course: lane edges (grey), other lanes' centrelines (dashed),
    the route centreline coloured by the situation of its segment, curbs (black), parked cars,
    stop lines (red) and, given an odometry (anything with arrays ``x``, ``y``, e.g.
    :class:`dse.driver.Odometry`), the driven path. Uses matplotlib's Agg canvas (no display
    needed). `extent` (x_min, x_max, y_min, y_max) in metres zooms in. `paths`: more driven
    paths, ``{label: (anything with x, y, matplotlib colour)}``, drawn over the human's.
    Returns the path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Polygon

    validate_scenario(scenario, where="plot_course()")
    route_pts = route_centerline(scenario)
    s_cum = pl.arc_length(route_pts)
    all_pts = np.concatenate(
        [np.asarray(lane["centerline"], dtype=float) for lane in scenario["lanes"]]
        + [np.asarray(b["points"], dtype=float) for b in scenario.get("boundaries", [])]
    )
    lo, hi = all_pts.min(axis=0) - 10.0, all_pts.max(axis=0) + 10.0
    if extent is not None:
        lo, hi = np.array([extent[0], extent[2]]), np.array([extent[1], extent[3]])
    aspect = (hi[1] - lo[1]) / max(hi[0] - lo[0], 1.0)
    width_in = 16.0
    height_in = float(np.clip(width_in * aspect, 4.0, 24.0))
    fig = Figure(figsize=(width_in, height_in), dpi=150)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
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
    for seg in scenario.get("segments", []):
        mask = (s_cum >= seg["s_start_m"] - 1e-6) & (s_cum <= seg["s_end_m"] + 1e-6)
        pts = route_pts[mask]
        if len(pts) >= 2:
            ax.plot(
                pts[:, 0], pts[:, 1], color=_SITUATION_COLORS[seg["situation"]], lw=2.0, zorder=3
            )
    for ob in scenario.get("objects", []):
        cy, sy = math.cos(ob["yaw"]), math.sin(ob["yaw"])
        hl, hw = 0.5 * ob["length_m"], 0.5 * ob["width_m"]
        corners = [
            (ob["x"] + cy * dx - sy * dy, ob["y"] + sy * dx + cy * dy)
            for dx, dy in ((hl, -hw), (hl, hw), (-hl, hw), (-hl, -hw))
        ]
        ax.add_patch(Polygon(corners, closed=True, fc="0.35", ec="black", lw=0.3, zorder=4))
    by_id = {lane["id"]: lane for lane in scenario["lanes"]}
    for stop in scenario.get("stop_lines", []):
        lane = by_id[stop["lane"]]
        c = np.asarray(lane["centerline"], dtype=float)
        x, y, h = pl.interpolate(c, pl.arc_length(c), float(stop["s_m"]))
        hw = 0.5 * lane["width_m"]
        nx, ny = -math.sin(h) * hw, math.cos(h) * hw
        ax.plot([x - nx, x + nx], [y - ny, y + ny], color="red", lw=2.0, zorder=5)
    if odometry is not None:
        ax.plot(
            np.asarray(odometry.x),
            np.asarray(odometry.y),
            color="magenta",
            lw=0.6,
            alpha=0.8,
            zorder=6,
        )
    handles = [
        Line2D([], [], color=_SITUATION_COLORS[k], lw=2.0, label=f"{k}: {name}")
        for k, name in SITUATION_NAMES.items()
    ]
    handles += [
        Line2D([], [], color="black", lw=0.8, label="curb"),
        Line2D([], [], color="red", lw=2.0, label="stop line"),
    ]
    if odometry is not None:
        handles.append(Line2D([], [], color="magenta", lw=0.8, label="human path"))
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
