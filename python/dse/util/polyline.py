"""Small numpy polyline helpers for the scenario generator and the human driver model.

This is the human model's own geometry (arc length, projection, curvature), kept apart from the
planner's C++ features on purpose: the driver must not depend on the planner it is learned for.
All points are metres in the scenario's planar frame; arrays are float64.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "JOIN_TOLERANCE_M",
    "arc_length",
    "as_points",
    "chain",
    "curvature",
    "headings",
    "interpolate",
    "project_many",
    "project_window",
    "self_overlap",
    "wrap_angle",
]

FloatArray = NDArray[np.float64]

#: Consecutive points closer than this are treated as one point when chaining lanes (m).
JOIN_TOLERANCE_M = 1e-6


def as_points(points: ArrayLike) -> FloatArray:
    """Return `points` as a C-contiguous float64 array of shape (N, 2)."""
    arr = np.ascontiguousarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"as_points(): points must have shape (N, 2), got {arr.shape}")
    return arr


def arc_length(points: ArrayLike) -> FloatArray:
    """Cumulative arc length (N,) in metres of a polyline `points` (N, 2); starts at 0."""
    pts = as_points(points)
    seg = np.hypot(np.diff(pts[:, 0]), np.diff(pts[:, 1]))
    return np.concatenate(([0.0], np.cumsum(seg)))


def headings(points: ArrayLike) -> FloatArray:
    """Heading (N - 1,) in radians of each segment of `points` (N, 2)."""
    d = np.diff(as_points(points), axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Wrap angles (any shape) to [-pi, pi)."""
    return (np.asarray(angle, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def curvature(points: ArrayLike) -> FloatArray:
    """Signed curvature (N,) in 1/m at the vertices of `points` (N, 2), N >= 2.

    Turning angle at a vertex divided by the mean length of its two segments (positive: left);
    the end points copy their neighbours.
    """
    pts = as_points(points)
    n = pts.shape[0]
    kappa = np.zeros(n)
    if n < 3:
        return kappa
    h = headings(pts)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    turn = wrap_angle(np.diff(h))
    kappa[1:-1] = turn / (0.5 * (seg[:-1] + seg[1:]))
    kappa[0] = kappa[1]
    kappa[-1] = kappa[-2]
    return kappa


def chain(polylines: Sequence[ArrayLike]) -> FloatArray:
    """Concatenate polylines (each (Ni, 2)) into one, dropping a start point that repeats the
    previous end (as the C++ `Route` does). Returns (M, 2)."""
    out: list[FloatArray] = []
    for line in polylines:
        pts = as_points(line)
        if out and np.hypot(*(pts[0] - out[-1][-1])) < JOIN_TOLERANCE_M:
            pts = pts[1:]
        out.append(pts)
    return np.concatenate(out, axis=0)


def interpolate(points: ArrayLike, s_cum: FloatArray, s: float) -> tuple[float, float, float]:
    """Point (x, y) and segment heading at arc length `s` (clamped to the polyline)."""
    pts = as_points(points)
    s = float(np.clip(s, 0.0, s_cum[-1]))
    i = int(np.clip(np.searchsorted(s_cum, s, side="right") - 1, 0, len(s_cum) - 2))
    seg_len = s_cum[i + 1] - s_cum[i]
    u = (s - s_cum[i]) / seg_len if seg_len > 0.0 else 0.0
    p = pts[i] + u * (pts[i + 1] - pts[i])
    d = pts[i + 1] - pts[i]
    return float(p[0]), float(p[1]), float(np.arctan2(d[1], d[0]))


def project_window(
    points: FloatArray, s_cum: FloatArray, x: float, y: float, lo: int, hi: int
) -> tuple[float, float, int]:
    """Project (x, y) onto segments lo..hi-1 of `points` (N, 2).

    Returns (s, d, i): arc length of the foot point, signed lateral offset (positive: left of
    the polyline) and the segment index. Cheap enough to call every control step.
    """
    lo = max(0, lo)
    hi = min(points.shape[0] - 1, hi)
    a = points[lo:hi]
    ab = points[lo + 1 : hi + 1] - a
    ap = np.array([x, y]) - a
    len2 = np.einsum("ij,ij->i", ab, ab)
    u = np.clip(np.einsum("ij,ij->i", ap, ab) / len2, 0.0, 1.0)
    foot = a + u[:, None] * ab
    dist2 = np.einsum("ij,ij->i", foot - np.array([x, y]), foot - np.array([x, y]))
    k = int(np.argmin(dist2))
    i = lo + k
    cross = ab[k, 0] * ap[k, 1] - ab[k, 1] * ap[k, 0]
    d = float(np.sqrt(dist2[k])) * (1.0 if cross >= 0.0 else -1.0)
    s = float(s_cum[i] + u[k] * np.sqrt(len2[k]))
    return s, d, i


def project_many(
    points: ArrayLike, query: ArrayLike, chunk: int = 256
) -> tuple[FloatArray, FloatArray]:
    """Project every query point (M, 2) onto the whole polyline `points` (N, 2).

    Returns (s, d), each (M,): arc length of the nearest foot point and the signed lateral offset
    (positive: left). Global nearest point, computed in chunks to bound memory.
    """
    pts = as_points(points)
    q = as_points(query)
    s_cum = arc_length(pts)
    a = pts[:-1]
    ab = pts[1:] - a
    len2 = np.einsum("ij,ij->i", ab, ab)
    s_out = np.empty(q.shape[0])
    d_out = np.empty(q.shape[0])
    for start in range(0, q.shape[0], chunk):
        qc = q[start : start + chunk]
        ap = qc[:, None, :] - a[None, :, :]
        u = np.clip(np.einsum("mij,ij->mi", ap, ab) / len2, 0.0, 1.0)
        diff = ap - u[..., None] * ab[None, :, :]
        dist2 = np.einsum("mij,mij->mi", diff, diff)
        k = np.argmin(dist2, axis=1)
        rows = np.arange(qc.shape[0])
        cross = ab[k, 0] * ap[rows, k, 1] - ab[k, 1] * ap[rows, k, 0]
        d_out[start : start + chunk] = np.sqrt(dist2[rows, k]) * np.where(cross >= 0.0, 1.0, -1.0)
        s_out[start : start + chunk] = s_cum[k] + u[rows, k] * np.sqrt(len2[k])
    return s_out, d_out


def self_overlap(
    points: ArrayLike, reach: float, separation: float, chunk: int = 256
) -> tuple[int, float, float, float] | None:
    """The first vertex that lies within ``reach`` of the polyline at a place more than
    ``separation`` away along it (a line that doubles back or loops), or None.

    Returns (vertex index, its arc length, the arc length of the nearby place, the distance).
    A lane's rule (docs/scenario-format.md): ``reach`` = its width, ``separation`` = twice it;
    only turns tighter than about 0.55 widths in radius (or sharper than 120 degrees at one
    vertex) come so close to themselves. The C++ twin is ``dse::self_overlap``.
    """
    pts = as_points(points)
    s_cum = arc_length(pts)
    if s_cum[-1] <= separation:
        return None  # no two places so far apart along it
    a = pts[:-1]
    ab = pts[1:] - a
    len2 = np.einsum("ij,ij->i", ab, ab)
    seg_len = np.sqrt(len2)
    for start in range(0, pts.shape[0], chunk):
        qc = pts[start : start + chunk]
        ap = qc[:, None, :] - a[None, :, :]
        u = np.clip(np.einsum("mij,ij->mi", ap, ab) / len2, 0.0, 1.0)
        diff = ap - u[..., None] * ab[None, :, :]
        dist = np.sqrt(np.einsum("mij,mij->mi", diff, diff))
        s_near = s_cum[:-1][None, :] + u * seg_len[None, :]
        gap = np.abs(s_near - s_cum[start : start + chunk, None])
        bad = (dist < reach) & (gap > separation)
        if bad.any():
            m, j = np.argwhere(bad)[0]
            i = start + int(m)
            return i, float(s_cum[i]), float(s_near[m, j]), float(dist[m, j])
    return None
