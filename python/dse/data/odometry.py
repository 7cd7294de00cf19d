"""Recorded drives (odometry): the :class:`Odometry` record, its CSV file format and the checks of
its values. Every layer that reads or writes a drive (the human driver model, the expert, the
playback, the CommonRoad import) uses this one record.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from dse import _core
from dse.util.io import decode_utf8
from dse.util.series import window_slope

__all__ = [
    "FLOAT_COLUMNS",
    "INT_COLUMNS",
    "MAX_COORDINATE_M",
    "MAX_STEP_M",
    "MEASURED_COLUMNS",
    "ODOMETRY_COLUMNS",
    "Odometry",
    "steering_from_odometry",
    "validate_odometry",
]


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Largest position change between consecutive odometry samples accepted by
#: :func:`validate_odometry` (m): 5 m per 0.1 s step is 180 km/h.
MAX_STEP_M = 5.0
#: CSV column order of :meth:`Odometry.to_csv`.
ODOMETRY_COLUMNS = ("t", "x", "y", "yaw", "v", "a", "s", "segment_id", "situation")
FLOAT_COLUMNS = ("t", "x", "y", "yaw", "v", "a", "s")
#: What a recording of one's own measures; ``a``, ``s`` and the labels can be derived
#: (:func:`dse.sim.labels.label_drive`).
MEASURED_COLUMNS = ("t", "x", "y", "yaw", "v")
INT_COLUMNS = ("segment_id", "situation")
# Odometry
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Odometry:
    """A recorded drive: N samples, every field an (N,) read-only array.

    ``t`` time (s), ``x``, ``y`` rear-axle position (m), ``yaw`` heading (rad), ``v`` speed
    (m/s), ``a`` longitudinal acceleration (m/s^2), ``s`` route arc length of the position's
    projection (m) (float64), ``segment_id`` and ``situation`` of the scenario segment at ``s``
    (int64; -1 and 0 where no segment covers ``s``). Construction checks shapes only; use
    :func:`validate_odometry` for the values.
    """

    t: FloatArray
    x: FloatArray
    y: FloatArray
    yaw: FloatArray
    v: FloatArray
    a: FloatArray
    s: FloatArray
    segment_id: IntArray
    situation: IntArray

    def __post_init__(self) -> None:
        n: int | None = None
        for f in fields(self):
            raw = getattr(self, f.name)
            dtype = np.int64 if f.name in INT_COLUMNS else np.float64
            try:
                arr = np.array(raw, dtype=dtype)
            except (TypeError, ValueError) as e:
                raise ValueError(f"Odometry: {f.name} must be numeric, got {raw!r:.60}") from e
            if arr.ndim != 1:
                raise ValueError(f"Odometry: {f.name} must be 1-D, got shape {arr.shape}")
            if n is None:
                n = arr.shape[0]
            elif arr.shape[0] != n:
                raise ValueError(
                    f"Odometry: {f.name} must have the length of t ({n}), got {arr.shape[0]}"
                )
            arr.setflags(write=False)
            object.__setattr__(self, f.name, arr)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self) else 0.0

    def yaw_rate(self) -> FloatArray:
        """Yaw rate (N,) in rad/s from the unwrapped heading (central differences)."""
        if len(self) < 2:
            return np.zeros(len(self))
        return np.gradient(np.unwrap(self.yaw), self.t)

    def lateral_acceleration(self) -> FloatArray:
        """Lateral acceleration v * yaw_rate (N,) in m/s^2."""
        return self.v * self.yaw_rate()

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write a CSV with the header ``t,x,y,yaw,v,a,s,segment_id,situation`` (floats with 17
        significant digits, so reading it back gives the same numbers). Returns the path."""
        out = Path(path)
        cols = [getattr(self, name) for name in ODOMETRY_COLUMNS]
        with out.open("w", encoding="utf-8") as f:
            f.write(",".join(ODOMETRY_COLUMNS) + "\n")
            for i in range(len(self)):
                vals = [repr(float(c[i])) for c in cols[:7]] + [str(int(c[i])) for c in cols[7:]]
                f.write(",".join(vals) + "\n")
        return out

    @classmethod
    def from_csv(
        cls,
        path: str | os.PathLike[str],
        validate: bool = True,
        require_labels: bool = False,
        derived_missing: bool = False,
    ) -> Odometry:
        """Read a CSV written by :meth:`to_csv` (columns by header name; ``segment_id`` and
        ``situation`` may be missing and default to -1 / 0, unless `require_labels`: then
        ValueError). With `derived_missing` only ``t, x, y, yaw, v`` are required and a missing
        ``a`` or ``s`` reads as NaN, for :func:`dse.sim.labels.label_drive` to compute (it then
        validates). Validates with :func:`validate_odometry` unless `validate` is false.
        ValueError names the file, line and column of a bad entry."""
        p = Path(path)
        where = f"Odometry.from_csv({p})"
        try:
            lines = decode_utf8(p.read_bytes(), where).splitlines()
        except OSError as e:
            raise ValueError(f"{where}: cannot read the file: {e}") from e
        if not lines:
            raise ValueError(f"{where}: the file is empty")
        header = [h.strip() for h in lines[0].split(",")]
        required = MEASURED_COLUMNS if derived_missing else FLOAT_COLUMNS
        missing = [c for c in required if c not in header]
        if missing:
            raise ValueError(
                f"{where}: header must name columns {list(ODOMETRY_COLUMNS)}, "
                f"missing {missing}, got {header}"
            )
        missing_labels = [c for c in INT_COLUMNS if c not in header]
        if require_labels and missing_labels:
            raise ValueError(
                f"{where}: header must name the label columns {list(INT_COLUMNS)} (the scenario "
                f"segment and situation 1..4 of each sample), missing {missing_labels}, "
                f"got {header}"
            )
        idx = {name: header.index(name) for name in header}
        data: dict[str, list[float]] = {name: [] for name in ODOMETRY_COLUMNS}
        for lineno, line in enumerate(lines[1:], start=2):
            if not line.strip():
                continue
            cells = line.split(",")
            if len(cells) != len(header):
                raise ValueError(
                    f"{where}: line {lineno} must have {len(header)} columns, got {len(cells)}"
                )
            for name in ODOMETRY_COLUMNS:
                if name not in idx:
                    fill = -1.0 if name == "segment_id" else 0.0
                    data[name].append(math.nan if name in ("a", "s") else fill)
                    continue
                cell = cells[idx[name]].strip()
                try:
                    data[name].append(int(cell) if name in INT_COLUMNS else float(cell))
                except ValueError as e:
                    raise ValueError(
                        f"{where}: line {lineno} column {name} must be a number, got {cell!r}"
                    ) from e
        odom = cls(**{name: np.asarray(vals) for name, vals in data.items()})
        if validate:
            validate_odometry(odom, where=where)
        return odom


#: The largest |x| or |y| (m) of a drive: the scenario's range (``dse::kMaxCoordinateM``).
MAX_COORDINATE_M: float = float(_core.MAX_COORDINATE_M)


def validate_odometry(
    odometry: Odometry, *, max_step_m: float = MAX_STEP_M, where: str = "validate_odometry()"
) -> None:
    """Check an odometry's values; raise ValueError naming the field, the index and the value.

    Requires at least one sample, finite float fields, time strictly increasing, ``v >= 0``,
    positions within :data:`MAX_COORDINATE_M` of the origin (the scenario's range) and no position
    jump larger than `max_step_m` (default :data:`MAX_STEP_M` = 5 m) between
    consecutive samples.
    """
    if not isinstance(odometry, Odometry):
        raise ValueError(f"{where}: expected an Odometry, got {type(odometry).__name__}")
    n = len(odometry)
    if n == 0:
        raise ValueError(f"{where}: the odometry must hold at least one sample, got 0")
    for name in FLOAT_COLUMNS:
        arr = getattr(odometry, name)
        bad = np.flatnonzero(~np.isfinite(arr))
        if len(bad):
            i = int(bad[0])
            raise ValueError(f"{where}: {name}[{i}] must be finite, got {float(arr[i])!r}")
    dt = np.diff(odometry.t)
    bad = np.flatnonzero(dt <= 0.0)
    if len(bad):
        i = int(bad[0]) + 1
        raise ValueError(
            f"{where}: t must increase strictly, t[{i}] = {float(odometry.t[i])!r} after "
            f"t[{i - 1}] = {float(odometry.t[i - 1])!r}"
        )
    bad = np.flatnonzero(odometry.v < 0.0)
    if len(bad):
        i = int(bad[0])
        raise ValueError(f"{where}: v[{i}] must be >= 0, got {float(odometry.v[i])!r}")
    far = np.flatnonzero(np.maximum(np.abs(odometry.x), np.abs(odometry.y)) > MAX_COORDINATE_M)
    if len(far):
        i = int(far[0])
        raise ValueError(
            f"{where}: (x, y)[{i}] = ({float(odometry.x[i])!r}, {float(odometry.y[i])!r}) must "
            f"lie within {MAX_COORDINATE_M:g} m of the origin in x and y (the scenario's range: "
            "the planner's float32 states); recentre the drive with its map"
        )
    step = np.hypot(np.diff(odometry.x), np.diff(odometry.y))
    bad = np.flatnonzero(step > max_step_m)
    if len(bad):
        i = int(bad[0]) + 1
        raise ValueError(
            f"{where}: position jumps {step[i - 1]:.3f} m from sample {i - 1} to sample {i} "
            f"(at most {max_step_m} m per step), got (x, y)[{i}] = "
            f"({float(odometry.x[i])!r}, {float(odometry.y[i])!r})"
        )


# --------------------------------------------------------------------------------------------
# The route as the driver sees it


#: Trailing window (s) of the yaw-rate fit behind a recorded sample's steering angle (the
#: acceleration's is ImportConfig.accel_smoothing_s, also 0.5 s and trailing).
STEER_WINDOW_S = 0.5


def steering_from_odometry(odo: Odometry, wheelbase_m: float, max_steer: float) -> np.ndarray:
    """Steering angle implied by the recorded yaw rate, atan(L * yaw_rate / v); 0 when slow.
    The yaw rate is the least-squares slope of the heading over the trailing ``STEER_WINDOW_S``
    (causal: the state a model reads knows nothing after its cycle; a one-step difference of
    NGSIM's headings reads 0.1 rad/s of noise, a full steering lock at walking pace, and the
    centred difference it replaces read 0.1 s ahead). The first sample, without a past, steers
    straight."""
    yaw = np.unwrap(odo.yaw)
    rate = window_slope(odo.t, yaw, STEER_WINDOW_S, 0.0) if len(yaw) >= 2 else np.zeros(len(yaw))
    v = np.maximum(odo.v, 1e-3)
    steer = np.arctan(wheelbase_m * rate / v)
    steer[odo.v < 0.5] = 0.0
    return np.clip(steer, -max_steer, max_steer)
