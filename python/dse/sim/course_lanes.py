"""The lanes of a course piece: the route lane, the second lane of the same direction and the
lanes of the opposite direction, with their ids and links, as scenario lane documents.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dse.sim.course_geometry import (
    Piece,
    blended,
    sample_path,
)
from dse.sim.course_params import COORD_DECIMALS

__all__ = [
    "has_neighbour",
    "has_opposite",
    "neighbour_id",
    "opposite_id",
    "piece_lanes",
    "round_points",
]


def round_points(points: np.ndarray) -> list[list[float]]:
    r = np.round(points, COORD_DECIMALS)
    # Rounding never merges neighbours (samples are >= ~0.3 m apart), but guard anyway.
    keep = np.concatenate(([True], np.any(np.abs(np.diff(r, axis=0)) > 0.0, axis=1)))
    return [[float(a), float(b)] for a, b in r[keep]]


def neighbour_id(k: int) -> int:
    """The id of the second same-direction lane of piece ``k`` (0-based)."""
    return 1000 + k + 1


def opposite_id(k: int, j: int) -> int:
    """The id of opposite-direction lane ``j`` (0: next to the divider) of piece ``k``."""
    return 2000 + 1000 * j + k + 1


def has_neighbour(pc: Piece) -> bool:
    """Whether the piece has a second lane in the route's direction (two lanes at both ends)."""
    return pc.road_a.n == 2 and pc.road_e.n == 2


def has_opposite(pc: Piece) -> bool:
    """Whether the piece has opposite-direction lanes (the same lane count at both ends)."""
    return pc.road_a.n == pc.road_e.n


def piece_lanes(
    k: int,
    pc: Piece,
    prv: Piece | None,
    nxt: Piece | None,
    centre: list[list[float]],
    width: float,
    limit: float,
) -> list[dict[str, Any]]:
    """The scenario lanes of piece ``k``: its route lane (id ``k + 1``, ``centre`` its rounded
    centreline), the second same-direction lane and the opposite-direction lanes where the
    piece has them (``width`` m, ``limit`` m/s; ``prv`` / ``nxt``: the neighbouring pieces)."""
    ra, re_ = pc.road_a, pc.road_e
    lane_id = k + 1
    lanes: list[dict[str, Any]] = [
        {
            "id": lane_id,
            "centerline": centre,
            "width_m": round(width, 4),
            "speed_limit_mps": limit,
            "successors": [lane_id + 1] if nxt is not None else [],
            "left": neighbour_id(k) if has_neighbour(pc) else None,
            "right": None,
        }
    ]
    if has_neighbour(pc):
        pts = sample_path(pc.start, pc.prims, blended(ra.w, re_.w, pc.blend))
        lanes.append(
            {
                "id": neighbour_id(k),
                "centerline": round_points(pts),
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
            off = blended((n + j) * ra.w, (n + j) * re_.w, pc.blend)
            pts = sample_path(pc.start, pc.prims, off)[::-1]
            succ = (
                [opposite_id(k - 1, j)]
                if prv is not None and has_opposite(prv) and prv.road_e.n == n
                else []
            )
            lanes.append(
                {
                    "id": opposite_id(k, j),
                    "centerline": round_points(pts),
                    "width_m": round(width, 4),
                    "speed_limit_mps": limit,
                    "successors": succ,
                    # Seen from the opposite direction the lane nearer the divider is left.
                    "left": opposite_id(k, j - 1) if j > 0 else None,
                    "right": opposite_id(k, j + 1) if j + 1 < n else None,
                }
            )
    return lanes
