"""Hindsight situation labels of imported drives and their segments along the route.

The labels here read the recorded future (the kinematics of ``[t, t + label_horizon_s]``): they
cut a drive into segments and are kept in the buffer as ``situation_hindsight`` for analysis.
No model reads them: a cycle's ``situation`` is the online label of ``dse._core.SituationRule``.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dse.importers.commonroad.reader import ImportConfig

__all__ = [
    "hindsight_situations",
    "situation_segments",
]


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

logger = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------------
# Situations
# --------------------------------------------------------------------------------------------


def hindsight_situations(
    t: FloatArray, yaw: FloatArray, v: FloatArray, config: ImportConfig
) -> tuple[IntArray, dict[str, int]]:
    """Hindsight situation id (N,) int64 of each sample from the recorded kinematics of its window
    ``[t_k, t_k + label_horizon_s]`` (s; near the end of the track the last full window, the
    whole track when it is shorter):

    * turn: the unwrapped heading (rad) of the window's samples with ``v >= heading_min_speed_mps``
      spans more than ``turn_threshold_deg``;
    * stop / start: the window's lowest speed is below ``stop_speed_mps`` (approaching a stop,
      waiting, or starting from it);

    1 turn, 2 both, 3 stop / start, 4 neither (lane following). Also returns how many samples
    are standing still for the whole window (a subset of the stop / start ones)."""
    n = len(t)
    unwrapped = np.unwrap(yaw)
    moving = v >= config.heading_min_speed_mps
    threshold = math.radians(config.turn_threshold_deg)
    out = np.empty(n, dtype=np.int64)
    # Near the end of the track the window slides back to stay inside it (the last full window).
    t_lo = np.minimum(t, t[-1] - config.label_horizon_s) if n else t
    lo = np.searchsorted(t, t_lo - 1e-9, side="left")
    hi = np.searchsorted(t, t_lo + config.label_horizon_s + 1e-9, side="right")
    standing = 0
    for k in range(n):
        window = slice(int(lo[k]), max(int(hi[k]), int(lo[k]) + 1))
        h = unwrapped[window][moving[window]]
        turn = h.size >= 2 and float(np.ptp(h)) > threshold
        vmin = float(np.min(v[window]))
        stop = vmin < config.stop_speed_mps
        standing += int(float(np.max(v[window])) < config.stop_speed_mps)
        out[k] = 2 if turn and stop else 1 if turn else 3 if stop else 4
    return out, {"standing": standing}


def situation_segments(
    s: FloatArray, situation: IntArray, split: str
) -> tuple[list[dict[str, Any]], IntArray]:
    """Runs of one situation (N,) in sample order as route segments: ``[{id, s_start_m, s_end_m,
    situation, split}]`` from the route arc lengths `s` (N,) in m (made non-decreasing), one
    segment ending where the next starts; a run without extent (standing) gets 1 cm. Returns the
    segments and the segment id (N,) int64 of every sample."""
    n = len(s)
    mono = np.maximum.accumulate(np.asarray(s, dtype=np.float64))
    seg_id = np.empty(n, dtype=np.int64)
    segments: list[dict[str, Any]] = []
    start = 0
    for k in range(1, n + 1):
        if k < n and situation[k] == situation[start]:
            continue
        s0 = float(mono[start])
        s1 = float(mono[k]) if k < n else float(mono[n - 1])
        if segments and s0 < segments[-1]["s_end_m"]:
            s0 = segments[-1]["s_end_m"]
        s1 = max(s1, s0 + 0.01)
        seg_id[start:k] = len(segments)
        segments.append(
            {
                "id": len(segments),
                "s_start_m": round(s0, 4),
                "s_end_m": round(s1, 4),
                "situation": int(situation[start]),
                "split": split,
            }
        )
        start = k
    return segments, seg_id
