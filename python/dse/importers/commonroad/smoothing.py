"""A causal state estimate of a recorded track (``ImportConfig.smoothing = "kalman"``, not the
default): a constant-acceleration Kalman filter on the rear-axle position, from which heading,
speed and acceleration follow. Measured on the NGSIM training files it filters MORE
demonstrations out than the recorded state (docs/commonroad-import.md, benchmarks/filter_rate.py),
so it stays an option, kept for that comparison.

Why: NGSIM positions come from video (10 Hz). Against a 2 s Savitzky-Golay fit the positions are
off by only 7-12 cm (rms, per folder), but the recorded heading is off the direction of travel by
2.4-2.6 deg (urban folders) and the recorded speed off the speed of the positions by 0.36-0.58 m/s
(rms). The planner plans from that state: 2.5 deg of heading error alone moves the end of a
5 s, 10 m/s policy by 2 m sideways, beyond the 1 m at which a demonstration is filtered out.

Why a filter and not a smoother: the state of a cycle is what the planner and every model read,
so it must not use samples after the cycle (an RTS or Savitzky-Golay smoother would). The
forward pass of the Kalman filter reads samples 0..k only.

Model, per axis (x, y independent, same noise, so one gain sequence serves both): state
[p, v, a], ``p' = v``, ``v' = a``, ``a' = white jerk`` of spectral density ``jerk_psd``
(m^2/s^5); measurement p with standard deviation ``position_std_m``. The caller passes the
rear-axle position (the planner's reference point), whose velocity points along the heading.
Heading: the direction of the filtered velocity while the filtered speed is at least
``heading_min_speed_mps``, held (or the recorded heading, before the vehicle first moves) below
it; speed: the filtered speed; acceleration: the filtered acceleration along the heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "SMOOTHING_MODES",
    "KalmanParams",
    "kalman_track",
]

FloatArray = NDArray[np.float64]

#: ``ImportConfig.smoothing``: "kalman" (this module) or "none" (the recorded state as it is).
SMOOTHING_MODES = ("kalman", "none")


@dataclass(frozen=True)
class KalmanParams:
    """Noise of the constant-acceleration model (SI units)."""

    position_std_m: float = 0.15  #: Measurement noise of the recorded position.
    jerk_psd: float = 2.0  #: Spectral density of the white jerk (m^2/s^5).
    heading_min_speed_mps: float = 1.0  #: Slower: the heading is held, not read off v.

    def __post_init__(self) -> None:
        for name in ("position_std_m", "jerk_psd", "heading_min_speed_mps"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"KalmanParams.{name} must be positive, got {value!r}")


def _model(dt: float, q: float) -> tuple[FloatArray, FloatArray]:
    """Transition F (3, 3) and process noise Q (3, 3) of a white-jerk model over ``dt`` s."""
    f = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    qm = q * np.array(
        [
            [dt**5 / 20, dt**4 / 8, dt**3 / 6],
            [dt**4 / 8, dt**3 / 3, dt**2 / 2],
            [dt**3 / 6, dt**2 / 2, dt],
        ]
    )
    return f, qm


def kalman_track(
    t: FloatArray,
    x: FloatArray,
    y: FloatArray,
    yaw: FloatArray,
    v: FloatArray,
    params: KalmanParams | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The filtered ``(x, y, yaw, v, a)`` (N,) of a track sampled at times ``t`` (N,) s (strictly
    increasing) with recorded centre positions ``x``, ``y`` (m), heading ``yaw`` (rad) and
    speed ``v`` (m/s). Sample k reads samples 0..k only. The first sample starts from the
    recorded position, heading and speed with zero acceleration."""
    p = params or KalmanParams()
    n = len(t)
    r = p.position_std_m**2
    z = np.column_stack([x, y])  # (N, 2): both axes share one gain sequence
    state: FloatArray = np.zeros((3, 2))
    state[0] = z[0]
    state[1] = [v[0] * math.cos(yaw[0]), v[0] * math.sin(yaw[0])]
    cov: FloatArray = np.diag([r, 1.0, 1.0])
    out = np.empty((n, 3, 2))
    out[0] = state
    for k in range(1, n):
        f, qm = _model(float(t[k] - t[k - 1]), p.jerk_psd)
        state = f @ state
        cov = f @ cov @ f.T + qm
        gain = cov[:, 0] / (cov[0, 0] + r)  # (3,): H = [1, 0, 0]
        state = state + np.outer(gain, z[k] - state[0])
        cov = cov - np.outer(gain, cov[0])
        out[k] = state
    vx, vy = out[:, 1, 0], out[:, 1, 1]
    speed = np.hypot(vx, vy)
    heading = np.empty(n)
    last = float(yaw[0])
    for k in range(n):
        if speed[k] >= p.heading_min_speed_mps:
            last = math.atan2(vy[k], vx[k])
        heading[k] = last
    accel = out[:, 2, 0] * np.cos(heading) + out[:, 2, 1] * np.sin(heading)
    return out[:, 0, 0].copy(), out[:, 0, 1].copy(), heading, speed, accel
