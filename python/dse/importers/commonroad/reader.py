"""Reading CommonRoad files with commonroad-io (quietly), the import's options and the reasons a
file, lanelet or track is skipped.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dse.importers.commonroad.smoothing import SMOOTHING_MODES

__all__ = [
    "CREDITS",
    "DECIMALS",
    "VEHICLE_TYPES",
    "WINDOW_RE",
    "CommonRoadImportError",
    "ImportConfig",
    "Skip",
    "quiet_commonroad",
    "read_commonroad",
]


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

logger = logging.getLogger(__name__)
#: Obstacle types that can be the ego (recorded *vehicles*); the others only become road users.
VEHICLE_TYPES = frozenset(
    {"car", "truck", "bus", "motorcycle", "priorityVehicle", "taxi", "train", "unknown"}
)
DECIMALS = 4  # coordinates in the JSON: 0.1 mm
CREDITS = "NGSIM (US DOT); maps NGSIM + OpenStreetMap (ODbL); CommonRoad conversion, TU Munich"
WINDOW_RE = re.compile(r"^(?P<map>.+?)_(?P<window>\d+)_[A-Z]+-\d+$")


class CommonRoadImportError(ValueError):
    """A file, lanelet or track that cannot be imported; the message names the file and the id."""


@dataclass(frozen=True)
class ImportConfig:
    """Parameters of the CommonRoad import (units SI; all land in the resolved config)."""

    min_track_s: float = 5.0  #: Tracks shorter than this are skipped (playback needs a future).
    resample_m: float = 1.0  #: Bounds are resampled at about this spacing before averaging.
    simplify_m: float = 0.01  #: Centreline / curb simplification tolerance (Douglas-Peucker).
    min_lane_width_m: float = 0.5  #: A lanelet whose median width is below this is degenerate.
    min_bound_length_m: float = 0.1  #: A lanelet with a shorter bound is degenerate.
    #: Lanelets without a MAX_SPEED sign: 65 mph, the posted limit of the US-101 study section
    #: (the urban NGSIM maps carry signs on every lanelet).
    default_speed_limit_mps: float = 29.0576
    #: Rear axle to vehicle centre (m), the planner's ``VehicleParams().center_offset_m()``.
    center_offset_m: float = 1.35
    #: The vehicle state of each sample: "none" (the recorded position, heading and speed,
    #: acceleration from a centred moving mean of the speed) or "kalman", a causal constant-
    #: acceleration Kalman filter on the positions (dse.importers.commonroad.smoothing), which
    #: filters more demonstrations out (measured: docs/commonroad-import.md).
    smoothing: str = "none"
    position_std_m: float = 0.15  #: "kalman": measurement noise of the recorded positions.
    jerk_psd: float = 2.0  #: "kalman": spectral density of the white jerk (m^2/s^5).
    #: "none": acceleration = the slope of v over this trailing window (causal).
    accel_smoothing_s: float = 0.5
    label_horizon_s: float = 5.0  #: Window [t, t + this] the situation of cycle t is read from.
    turn_threshold_deg: float = 30.0  #: Heading span in the window above this: a turn.
    heading_min_speed_mps: float = 2.0  #: Headings of slower samples are ignored (noisy).
    stop_speed_mps: float = 0.5  #: Speed below this in the window: a stop / start.
    route_extension_m: float = 40.0  #: The route continues this far beyond the track's end.
    max_route_hops: int = 3  #: Successor steps the route may take between two samples.
    max_median_offset_m: float = 2.0  #: Tracks whose median distance to the route exceeds this ...
    max_offset_m: float = 8.0  #: ... or whose largest distance exceeds this are skipped (off map).
    road_user_range_m: float = 100.0  #: Road users never closer to the ego than this are left out.
    test_every: int = 3  #: Files with window index % test_every == 0 are test files.
    #: Keep each recorded track once over the batch (a test file's copy first): windows of
    #: one recording share vehicles, sample for sample (dse.importers.commonroad.duplicates).
    drop_duplicates: bool = True

    def __post_init__(self) -> None:
        for name in (
            "min_track_s",
            "resample_m",
            "simplify_m",
            "min_lane_width_m",
            "min_bound_length_m",
            "default_speed_limit_mps",
            "accel_smoothing_s",
            "position_std_m",
            "jerk_psd",
            "label_horizon_s",
            "turn_threshold_deg",
            "heading_min_speed_mps",
            "stop_speed_mps",
            "max_median_offset_m",
            "max_offset_m",
            "road_user_range_m",
        ):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not math.isfinite(value)
                or not value > 0.0
            ):
                raise ValueError(f"ImportConfig.{name} must be positive, got {value!r}")
        for name in ("center_offset_m", "route_extension_m"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
                raise ValueError(f"ImportConfig.{name} must be >= 0, got {value!r}")
        if self.smoothing not in SMOOTHING_MODES:
            raise ValueError(
                f"ImportConfig.smoothing must be one of {list(SMOOTHING_MODES)}, "
                f"got {self.smoothing!r}"
            )
        if not isinstance(self.drop_duplicates, bool):
            raise ValueError(
                f"ImportConfig.drop_duplicates must be true or false, got {self.drop_duplicates!r}"
            )
        for name in ("max_route_hops", "test_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"ImportConfig.{name} must be an integer >= 1, got {value!r}")


@dataclass(frozen=True)
class Skip:
    """One thing left out: ``kind`` is "file", "lanelet" or "track"; ``object_id`` the lanelet or
    obstacle id (None for a file); ``reason`` a short key counted in the summary."""

    file: str
    kind: str
    object_id: int | None
    reason: str
    message: str


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


@contextlib.contextmanager
def quiet_commonroad() -> Iterator[None]:
    """commonroad-io logs a warning per deprecated tag (hundreds per NGSIM file): silence it."""
    log = logging.getLogger("commonroad")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


def read_commonroad(path: str | os.PathLike[str]) -> tuple[Any, str, Any]:
    """Read a CommonRoad file with commonroad-io. Returns (the ``Scenario``, the format version,
    e.g. "2018b", or "" where the reader does not say, the ``PlanningProblemSet``). Raises
    :class:`CommonRoadImportError` naming the file when it is not a readable CommonRoad file."""
    # heavy optional dependency: commonroad-io, needed by the CommonRoad import only
    from commonroad.common.file_reader import CommonRoadFileReader

    p = Path(path)
    if not p.is_file():
        raise CommonRoadImportError(f"{p}: not a file")
    try:
        with quiet_commonroad():
            reader = CommonRoadFileReader(str(p))
            scenario, problems = reader.open()
    except Exception as e:  # the reader raises anything from XML errors to AttributeError
        detail = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CommonRoadImportError(
            f"{p}: not a readable CommonRoad file ({type(e).__name__}: {detail[:160]})"
        ) from e
    version = str(getattr(getattr(reader, "file_reader", None), "_commonroad_version", "") or "")
    dt = scenario.dt
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise CommonRoadImportError(f"{p}: time step size must be positive, got {scenario.dt!r}")
    return scenario, version, problems


# --------------------------------------------------------------------------------------------
