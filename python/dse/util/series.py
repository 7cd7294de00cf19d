"""Time-series estimates from recorded samples (10 Hz NGSIM states are noisy: a one-step
difference of the heading turns 0.01 rad of noise into 0.1 rad/s of yaw rate)."""

from __future__ import annotations

import numpy as np

__all__ = ["robust_slope", "window_slope"]


def window_slope(t: np.ndarray, y: np.ndarray, before_s: float, after_s: float) -> np.ndarray:
    """The least-squares slope (N,) of ``y`` over ``t`` in each sample's window
    ``[t_i - before_s, t_i + after_s]``, clipped to the series; 0 where a window holds fewer than
    two distinct times. ``t`` must be increasing; ``y`` finite (N,)."""
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError(f"window_slope(): t {t.shape} and y {y.shape} must be equal 1-D shapes")
    if before_s < 0.0 or after_s < 0.0:
        raise ValueError(f"window_slope(): windows must be >= 0, got {before_s}, {after_s}")
    n = len(t)
    if n == 0:
        return np.zeros(0)
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("window_slope(): t must be strictly increasing")
    tc = t - t[0]  # sums of small numbers: no cancellation at recording times of 1e3 s
    lo = np.searchsorted(t, t - before_s - 1e-9, side="left")
    hi = np.searchsorted(t, t + after_s + 1e-9, side="right")

    def window_sum(v: np.ndarray) -> np.ndarray:
        c = np.concatenate(([0.0], np.cumsum(v)))
        return c[hi] - c[lo]

    count = (hi - lo).astype(np.float64)
    st, sy = window_sum(tc), window_sum(y)
    stt, sty = window_sum(tc * tc), window_sum(tc * y)
    denom = count * stt - st * st
    ok = (count >= 2) & (denom > 1e-12 * np.maximum(count * stt, 1e-300))
    return np.where(ok, (count * sty - st * sy) / np.where(ok, denom, 1.0), 0.0)


def robust_slope(t: np.ndarray, y: np.ndarray) -> float:
    """The Theil-Sen slope of ``y`` over ``t``: the median of the slopes between every pair of
    samples, which a short dip of NGSIM's speeds (3 m/s for 0.4 s, then back) barely moves
    while it tilts a least-squares line. 0 for fewer than two samples; ``t`` strictly
    increasing."""
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError(f"robust_slope(): t {t.shape} and y {y.shape} must be equal 1-D shapes")
    if len(t) < 2:
        return 0.0
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("robust_slope(): t must be strictly increasing")
    i, j = np.triu_indices(len(t), 1)
    return float(np.median((y[j] - y[i]) / (t[j] - t[i])))
