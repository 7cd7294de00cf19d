"""Parameters of the procedural course generator (:class:`CourseParams`) and the fixed layout
constants of its pieces (curb margins, parking strips, stubs, corner radii, sampling).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

__all__ = [
    "COORD_DECIMALS",
    "CORNER_RADIUS_M",
    "CURB_MARGIN_M",
    "EXIT_LENGTH_M",
    "MAX_ARC_STEP_RAD",
    "MAX_STEP_M",
    "PARKED_CAR_GAP_M",
    "PARKING_STRIP_M",
    "STOP_SETBACK_M",
    "STUB_LENGTH_M",
    "CourseParams",
]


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
