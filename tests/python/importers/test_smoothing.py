"""The causal Kalman state estimate of recorded tracks (``ImportConfig.smoothing = "kalman"``):
it reads no later sample, tracks a clean manoeuvre, cuts position noise, refuses bad options."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dse.importers.commonroad import ImportConfig
from dse.importers.commonroad.drives import trailing_acceleration
from dse.importers.commonroad.smoothing import KalmanParams, kalman_track


def _arc(n: int = 120, v: float = 8.0, radius: float = 30.0):
    """A car on a left arc at constant speed, 10 Hz."""
    t = 0.1 * np.arange(n)
    phi = v * t / radius
    x, y = radius * np.sin(phi), radius * (1.0 - np.cos(phi))
    return t, x, y, phi, np.full(n, v)


def test_the_estimate_of_a_sample_reads_no_later_sample() -> None:
    t, x, y, yaw, v = _arc()
    full = kalman_track(t, x, y, yaw, v)
    rng = np.random.default_rng(0)
    for k in (0, 5, 40, 90):
        x2, y2 = x.copy(), y.copy()
        x2[k + 1 :] += rng.normal(0.0, 5.0, len(t) - k - 1)
        y2[k + 1 :] -= 3.0
        cut = kalman_track(t, x2, y2, yaw, v)
        for a, b in zip(full, cut, strict=True):
            np.testing.assert_array_equal(a[: k + 1], b[: k + 1])


def test_a_clean_arc_is_tracked_and_noise_is_cut() -> None:
    t, x, y, yaw, v = _arc()
    fx, fy, fyaw, fv, _ = kalman_track(t, x, y, yaw, v)
    settled = slice(20, None)
    assert np.abs(np.hypot(fx - x, fy - y)[settled]).max() < 0.05
    # The constant-acceleration model lags a rotating acceleration: 0.10 m/s on this arc.
    assert np.abs(fv - v)[settled].max() < 0.15
    assert np.degrees(np.abs(np.angle(np.exp(1j * (fyaw - yaw))))[settled]).max() < 1.0
    rng = np.random.default_rng(1)
    nx, ny = x + rng.normal(0, 0.15, len(t)), y + rng.normal(0, 0.15, len(t))
    gx, gy, *_ = kalman_track(t, nx, ny, yaw, v)
    raw = np.hypot(nx - x, ny - y)[settled].std()
    assert np.hypot(gx - x, gy - y)[settled].std() < 0.7 * raw


def test_a_standing_car_keeps_its_heading() -> None:
    t = 0.1 * np.arange(50)
    rng = np.random.default_rng(2)
    x, y = rng.normal(0, 0.05, 50), rng.normal(0, 0.05, 50)
    _, _, fyaw, fv, _ = kalman_track(t, x, y, np.full(50, 0.7), np.zeros(50))
    assert np.allclose(fyaw, 0.7) and fv.max() < KalmanParams().heading_min_speed_mps


def test_bad_options_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match=r"ImportConfig\.smoothing must be one of"):
        ImportConfig(smoothing="rts")
    with pytest.raises(ValueError, match=r"ImportConfig\.jerk_psd must be positive"):
        ImportConfig(jerk_psd=-1.0)
    with pytest.raises(ValueError, match=r"KalmanParams\.position_std_m must be positive"):
        KalmanParams(position_std_m=math.nan)


def test_the_recorded_state_s_acceleration_reads_no_later_sample() -> None:
    t = 0.1 * np.arange(60)
    v = np.where(t < 3.0, 2.0 * t, 6.0)
    a = trailing_acceleration(t, v, 5)
    assert a[0] == 0.0 and np.allclose(a[5:30], 2.0) and np.allclose(a[36:], 0.0)
    for k in (3, 20, 40):
        v2 = v.copy()
        v2[k + 1 :] = 0.0
        np.testing.assert_array_equal(trailing_acceleration(t, v2, 5)[: k + 1], a[: k + 1])
