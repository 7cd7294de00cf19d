"""Geometry of the course generator's pieces: path primitives (lines, arcs) in a piece's frame,
cross-sections of a stretch (lanes, curbs, parking strips) and the intersection piece.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dse.data.scenario import SITUATION_STRAIGHT_AT_LIGHT, SITUATION_TURN_AT_LIGHT
from dse.sim.course_params import (
    CORNER_RADIUS_M,
    CURB_MARGIN_M,
    EXIT_LENGTH_M,
    MAX_ARC_STEP_RAD,
    MAX_STEP_M,
    PARKING_STRIP_M,
    STOP_SETBACK_M,
    STUB_LENGTH_M,
)

__all__ = [
    "EPS",
    "HALF_PI",
    "Piece",
    "Pose",
    "Primitive",
    "Road",
    "blended",
    "intersection_piece",
    "plain_curbs",
    "sample_path",
]


HALF_PI = 0.5 * math.pi
EPS = 1e-9

Pose = tuple[float, float, float]  # x (m), y (m), heading (rad)
# A path primitive: ("line", length_m) or ("arc", curvature_1pm, length_m).
Primitive = tuple[Any, ...]
# --------------------------------------------------------------------------------------------
# Geometry of pieces
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Road:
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
class Piece:
    kind: str  # "straight" | "gentle" | "sharp" | "intersection"
    situation: int
    start: Pose
    prims: list[Primitive]
    road_a: Road  # road at the start (approach)
    road_e: Road  # road at the end (exit); equals road_a except at intersections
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


def sample_path(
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


def blended(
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
    n_arc = max(2, math.ceil(HALF_PI / MAX_ARC_STEP_RAD))
    phi = np.linspace(0.0, HALF_PI, n_arc + 1)[:, None]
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


def plain_curbs(piece: Piece) -> None:
    road = piece.road_a
    piece.curbs = [
        sample_path(piece.start, piece.prims, -road.br),
        sample_path(piece.start, piece.prims, road.bl),
    ]


_Layout = tuple[list[Primitive], list[np.ndarray], list[np.ndarray], tuple[float, float]]


def _straight_layout(la: float, road_a: Road, road_e: Road, crossing: Road) -> _Layout:
    """Straight on across ``crossing`` after ``la`` m of approach, in the piece's local frame:
    the route primitives, the four corner curbs and their stubs ((N, 2) m each) and the blend
    interval (m along the route)."""
    rc, ls = CORNER_RADIUS_M, STUB_LENGTH_M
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
    return prims, corners, stubs, (la, x_end - EXIT_LENGTH_M)


def _right_layout(la: float, r: float, road_a: Road, road_e: Road) -> _Layout:
    """A right turn of radius ``r`` m onto ``road_e`` after ``la`` m of approach (local frame;
    returns as :func:`_straight_layout`)."""
    rc, ls = CORNER_RADIUS_M, STUB_LENGTH_M
    r_fillet = r - max(road_a.br, road_e.br)
    xs = la + STOP_SETBACK_M
    xe = xs + r
    x0 = xe + (road_e.n - 0.5) * road_e.w
    y_south = -(road_a.br_stub + rc)
    y_end = min(-r, y_south) - EXIT_LENGTH_M
    prims: list[Primitive] = [("line", xs), ("arc", -1.0 / r, HALF_PI * r), ("line", -y_end - r)]
    c_sw = (xe - road_e.br, -road_a.br)
    sw = _corner(c_sw, (1, 0), (0, -1), r_fillet, c_sw[0] - r_fillet, c_sw[1] - r_fillet - y_end)
    c_nw = (x0 - road_e.half_width, road_a.bl)
    nw = _corner(c_nw, (1, 0), (0, 1), rc, c_nw[0] - rc, ls)
    c_ne = (x0 + road_e.half_width, road_a.bl)
    ne = _corner(c_ne, (0, -1), (1, 0), rc, ls, ls)
    c_se = (xe + road_e.bl, -road_a.br_stub)
    se = _corner(c_se, (0, 1), (1, 0), rc, c_se[1] - rc - y_end, ls)
    corners = [sw, nw, ne, se]
    stubs = [nw[-30:], ne, se[-30:]]
    return prims, corners, stubs, (la, xs + HALF_PI * r)


def _left_layout(la: float, r: float, road_a: Road, road_e: Road) -> _Layout:
    """A left turn of radius ``r`` m onto ``road_e`` after ``la`` m of approach (local frame;
    returns as :func:`_straight_layout`)."""
    rc, ls = CORNER_RADIUS_M, STUB_LENGTH_M
    r_fillet = r - max(road_a.bl, road_e.bl)
    xs = la + STOP_SETBACK_M + max(0.0, rc - r_fillet)
    xe = xs + r
    x0 = xe - (road_e.n - 0.5) * road_e.w
    y_north = max(road_a.bl + r_fillet, road_a.bl + rc)
    y_end = max(r, y_north) + EXIT_LENGTH_M
    prims: list[Primitive] = [("line", xs), ("arc", 1.0 / r, HALF_PI * r), ("line", y_end - r)]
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
    return prims, corners, stubs, (la, xs + HALF_PI * r)


def intersection_piece(
    start: Pose,
    turn: str,
    approach_m: float,
    road_a: Road,
    road_e: Road,
    crossing: Road,
    turn_radius_m: float,
) -> Piece:
    """Build an intersection piece in a local frame (x along the approach, route lane on y = 0).

    `road_e` is the road after the intersection: for a turn it is the crossing road itself, for
    straight on it continues the approach road and `crossing` gives the crossing road.
    """
    la, r = approach_m, turn_radius_m
    if turn == "straight":
        prims, corners, stubs, blend = _straight_layout(la, road_a, road_e, crossing)
    elif turn == "right":
        prims, corners, stubs, blend = _right_layout(la, r, road_a, road_e)
    elif turn == "left":
        prims, corners, stubs, blend = _left_layout(la, r, road_a, road_e)
    else:
        raise ValueError(f"intersection_piece(): unknown turn {turn!r}")
    situation = SITUATION_STRAIGHT_AT_LIGHT if turn == "straight" else SITUATION_TURN_AT_LIGHT
    piece = Piece(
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
