"""Import CommonRoad scenarios (e.g. the NGSIM recordings converted by TU Munich) as dse
scenarios and human odometry.

Files are read with the PyPI package ``commonroad-io`` (CommonRoad 2018b and 2020a XML, and
whatever else its reader accepts). Each file becomes:

* one **map** (kept in memory): every lanelet whose bounds are usable becomes a lane (centreline
  = mean of the left and right bound, both resampled at equal fractions of their arc lengths,
  then simplified; width = median distance between the bounds; speed limit = the smallest
  ``MAX_SPEED`` traffic sign of the lanelet, else :attr:`ImportConfig.default_speed_limit_mps`;
  successors; left / right neighbours only where CommonRoad marks them as the same direction).
  Road boundaries (curbs) are the parts of the outline of the union of all lanelets that lie on a
  lanelet bound without an adjacent lanelet (so bounds inside intersections, where lanelets
  overlap, are not curbs). Stop lines and their traffic lights are taken where the file has them
  (the 2020a files in ``with-traffic-lights/``);
* **per recorded vehicle** whose track is long enough and clean: one dse scenario JSON (the map,
  the vehicle's own route, its first state as ``ego``, its situation ``segments``, every other
  recorded road user near it as ``road_users`` with its recorded trajectory) and one odometry CSV
  (:class:`dse.driver.Odometry`). One scenario per vehicle because a dse scenario has exactly one
  route, and :func:`dse.playback.build_buffer` plays drives back on one scenario.

Conventions. CommonRoad positions are the centre of the obstacle's shape; the dse state is the
rear axle, :attr:`ImportConfig.center_offset_m` (the planner's ``VehicleParams.center_offset_m``)
behind the centre along the heading; road users stay centre-referenced. Times are
``time_step * dt`` of the file (the same clock as the traffic lights). The route is the successor
chain of lanelets that best covers the track (dynamic programming over the samples), extended
ahead by :attr:`ImportConfig.route_extension_m` along the straightest successors.

Situations are labelled from the kinematics of each cycle's horizon (the maps mostly lack
lights): *turn* when the heading of the moving samples spans more than ``turn_threshold_deg``
over ``[t, t + label_horizon_s]``, *stop / start* when the speed drops below
``stop_speed_mps`` in that window; situation ids 1 turn, 2 stop / start and turn, 3 stop / start,
4 lane following (the paper's four, without the traffic light). Runs of one label become the
route's ``segments``.

Splits are by file: files named ``<map>_<window>_T-<n>`` (the NGSIM windows of one map) are test
files when ``window % test_every == 0`` (Lankershim-2: windows 3, 12 and 15), so cycles of one
recording never end up in both splits. Every segment and the scenario carry ``"split"``.

Bad input never stops the batch: a file that is not CommonRoad, a lanelet with degenerate bounds,
a track with gaps or NaN, a file with no drivable vehicle are reported (file and object id) and
counted in the summary.

Data credits: NGSIM (US DOT, public domain); maps from NGSIM and OpenStreetMap (ODbL); the
CommonRoad conversion by TU Munich.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import re
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dse import _polyline as pl
from dse.driver import Odometry, validate_odometry
from dse.scenarios import (
    FORMAT_NAME,
    FORMAT_VERSION,
    light_state_at,
    route_stop_lines,
    validate_scenario,
)

__all__ = [
    "LABEL_NAMES",
    "CommonRoadImportError",
    "ImportConfig",
    "ImportSummary",
    "MapData",
    "Skip",
    "TrackData",
    "collect_files",
    "convert_map",
    "file_split",
    "import_commonroad",
    "import_file",
    "label_situations",
    "light_schedule",
    "match_route",
    "read_commonroad",
    "read_tracks",
    "situation_segments",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

logger = logging.getLogger(__name__)

#: Names of the situation ids this importer assigns (the project's ids 1..4).
LABEL_NAMES: dict[int, str] = {
    1: "turn",
    2: "stop/start+turn",
    3: "stop/start",
    4: "lane following",
}

#: Obstacle types that can be the ego (recorded *vehicles*); the others only become road users.
_VEHICLE_TYPES = frozenset(
    {"car", "truck", "bus", "motorcycle", "priorityVehicle", "taxi", "train", "unknown"}
)
_DECIMALS = 4  # coordinates in the JSON: 0.1 mm
_CREDITS = "NGSIM (US DOT); maps NGSIM + OpenStreetMap (ODbL); CommonRoad conversion, TU Munich"
_WINDOW_RE = re.compile(r"^(?P<map>.+?)_(?P<window>\d+)_[A-Z]+-\d+$")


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
    accel_smoothing_s: float = 0.5  #: v is smoothed by a centred moving mean this long before d/dt.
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

    def __post_init__(self) -> None:
        for name in (
            "min_track_s",
            "resample_m",
            "simplify_m",
            "min_lane_width_m",
            "min_bound_length_m",
            "default_speed_limit_mps",
            "accel_smoothing_s",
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
def _quiet_commonroad() -> Iterator[None]:
    """commonroad-io logs a warning per deprecated tag (hundreds per NGSIM file): silence it."""
    log = logging.getLogger("commonroad")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


def read_commonroad(path: str | os.PathLike[str]) -> tuple[Any, str]:
    """Read a CommonRoad file with commonroad-io. Returns (the ``Scenario``, the format version,
    e.g. "2018b", or "" where the reader does not say). Raises :class:`CommonRoadImportError`
    naming the file when it is not a readable CommonRoad file."""
    from commonroad.common.file_reader import CommonRoadFileReader

    p = Path(path)
    if not p.is_file():
        raise CommonRoadImportError(f"{p}: not a file")
    try:
        with _quiet_commonroad():
            reader = CommonRoadFileReader(str(p))
            scenario, _ = reader.open()
    except Exception as e:  # the reader raises anything from XML errors to AttributeError
        detail = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CommonRoadImportError(
            f"{p}: not a readable CommonRoad file ({type(e).__name__}: {detail[:160]})"
        ) from e
    version = str(getattr(getattr(reader, "file_reader", None), "_commonroad_version", "") or "")
    dt = scenario.dt
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise CommonRoadImportError(f"{p}: time step size must be positive, got {scenario.dt!r}")
    return scenario, version


# --------------------------------------------------------------------------------------------
# Map
# --------------------------------------------------------------------------------------------


@dataclass
class _LaneGeom:
    """A converted lanelet: the dse lane dict plus what route matching needs."""

    lane: dict[str, Any]
    centerline: FloatArray  # (N, 2)
    s_cum: FloatArray  # (N,)
    polygon: Any  # shapely Polygon
    adj_left: int | None
    adj_right: int | None
    left: FloatArray
    right: FloatArray


@dataclass
class _StopCandidate:
    lane: int
    s_m: float
    lights: list[tuple[str, dict[str, Any] | None]]  # (direction, schedule); None: always green


@dataclass
class MapData:
    """A converted lanelet network. ``lanes``, ``boundaries`` are dse scenario entries;
    ``stop_candidates`` the stop lines with every light that controls them (a vehicle's scenario
    gets the light for the direction its route takes); ``skipped`` the lanelets left out."""

    lanes: list[dict[str, Any]]
    boundaries: list[dict[str, Any]]
    stop_candidates: list[_StopCandidate]
    geoms: dict[int, _LaneGeom]
    predecessors: dict[int, list[int]]
    skipped: list[Skip]
    approximate_lights: int = 0

    @property
    def lane_ids(self) -> list[int]:
        return [lane["id"] for lane in self.lanes]


def _resample(points: FloatArray, n: int) -> FloatArray:
    """`points` (M, 2) resampled at `n` equal fractions of its arc length, (n, 2)."""
    s = pl.arc_length(points)
    u = np.linspace(0.0, float(s[-1]), n)
    return np.column_stack([np.interp(u, s, points[:, 0]), np.interp(u, s, points[:, 1])])


def _simplify(points: FloatArray, tol: float) -> FloatArray:
    """Douglas-Peucker simplification keeping the end points; consecutive duplicates removed."""
    import shapely

    line = shapely.LineString(points)
    out = np.asarray(line.simplify(tol, preserve_topology=False).coords, dtype=np.float64)
    if out.shape[0] < 2:
        out = points[[0, -1]]
    keep = np.concatenate(([True], np.hypot(*np.diff(out, axis=0).T) > 1e-6))
    return np.ascontiguousarray(out[keep])


def _speed_limit(network: Any, lanelet: Any, default: float) -> float:
    """Smallest MAX_SPEED sign (m/s) on the lanelet, else `default`."""
    limits: list[float] = []
    for sign_id in sorted(lanelet.traffic_signs or ()):
        sign = network.find_traffic_sign_by_id(sign_id)
        if sign is None:
            continue
        for el in sign.traffic_sign_elements:
            name = getattr(el.traffic_sign_element_id, "name", str(el.traffic_sign_element_id))
            if name != "MAX_SPEED" or not el.additional_values:
                continue
            try:
                value = float(el.additional_values[0])
            except (TypeError, ValueError):
                continue
            if math.isfinite(value) and value > 0.0:
                limits.append(value)
    return min(limits) if limits else default


def _lane_geometry(
    lanelet: Any, config: ImportConfig, where: str
) -> tuple[FloatArray, float, FloatArray, FloatArray]:
    """Centreline (N, 2), width (m) and the resampled left / right bounds (M, 2) of a lanelet.
    Raises CommonRoadImportError naming the lanelet when its bounds are degenerate."""
    lid = lanelet.lanelet_id
    bounds = []
    for side in ("left", "right"):
        raw = np.asarray(getattr(lanelet, f"{side}_vertices"), dtype=np.float64)
        if raw.ndim != 2 or raw.shape[0] < 2 or raw.shape[1] != 2:
            raise CommonRoadImportError(
                f"{where}: lanelet {lid}: degenerate bounds: the {side} bound must hold >= 2 "
                f"points (x, y), got shape {raw.shape}"
            )
        if not np.isfinite(raw).all():
            raise CommonRoadImportError(
                f"{where}: lanelet {lid}: degenerate bounds: the {side} bound has non-finite points"
            )
        length = float(pl.arc_length(raw)[-1])
        if not length >= config.min_bound_length_m:
            raise CommonRoadImportError(
                f"{where}: lanelet {lid}: degenerate bounds: the {side} bound must be at least "
                f"{config.min_bound_length_m} m long, got {length:.4g} m"
            )
        bounds.append((raw, length))
    (left_raw, l_len), (right_raw, r_len) = bounds
    n = max(2, math.ceil(0.5 * (l_len + r_len) / config.resample_m) + 1)
    left, right = _resample(left_raw, n), _resample(right_raw, n)
    centre = 0.5 * (left + right)
    widths = np.hypot(*(left - right).T)
    width = float(np.median(widths))
    if not width >= config.min_lane_width_m:
        raise CommonRoadImportError(
            f"{where}: lanelet {lid}: degenerate bounds: the median distance between the left "
            f"and right bound must be >= {config.min_lane_width_m} m, got {width:.4g} m"
        )
    # The left bound must lie left of the direction of travel (else the lanelet is reversed or
    # its bounds cross): the sign of the cross product, at the majority of the points.
    tangent = np.gradient(centre, axis=0)
    cross = tangent[:, 0] * (left - centre)[:, 1] - tangent[:, 1] * (left - centre)[:, 0]
    if not np.count_nonzero(cross > 0.0) > 0.5 * n:
        raise CommonRoadImportError(
            f"{where}: lanelet {lid}: degenerate bounds: the left bound must lie left of the "
            f"right bound, got it on the right at {np.count_nonzero(cross <= 0.0)} of {n} points"
        )
    line = _simplify(centre, config.simplify_m)
    if line.shape[0] < 2 or float(pl.arc_length(line)[-1]) < config.min_bound_length_m:
        raise CommonRoadImportError(
            f"{where}: lanelet {lid}: degenerate bounds: the centreline is shorter than "
            f"{config.min_bound_length_m} m"
        )
    return line, width, left, right


_TL_DIRECTIONS = {
    "right": {"right"},
    "straight": {"straight"},
    "left": {"left"},
    "leftStraight": {"left", "straight"},
    "straightRight": {"straight", "right"},
    "leftRight": {"left", "right"},
    "all": {"left", "straight", "right"},
}


def light_schedule(traffic_light: Any, dt: float) -> tuple[dict[str, float] | None, bool]:
    """A CommonRoad traffic light as a dse light ``{cycle_s, offset_s, green_s, yellow_s}``.

    CommonRoad's state at time step k is the cycle element at ``(k - time_offset) mod L``
    (L the cycle length in steps). dse is green for ``(t + offset_s) mod cycle_s`` in
    ``[0, green_s)``, then yellow, then red; so the cycle is rotated to start at its (longest)
    green run. Red-yellow counts as red, inactive as green. Returns (schedule or None when the
    light never stops anyone, exact): ``exact`` is false when the cycle is not one green run, one
    yellow run and one red run (then the green and yellow totals are kept).
    """
    cycle = getattr(traffic_light, "traffic_light_cycle", None)
    if cycle is None or not getattr(traffic_light, "active", True) or not cycle.active:
        return None, True
    seq: list[int] = []
    for el in cycle.cycle_elements or ():
        state = getattr(el.state, "value", str(el.state))
        code = {"green": 0, "inactive": 0, "yellow": 1}.get(state, 2)
        seq.extend([code] * int(el.duration))
    if not seq or all(c == 0 for c in seq):
        return None, True
    arr = np.asarray(seq)
    length = len(seq)
    starts = [i for i in range(length) if arr[i] == 0 and arr[i - 1] != 0]
    if not starts:  # no green at all: green_s = 0 from the yellow (or red) start
        starts = [i for i in range(length) if arr[i] != 2 and arr[i - 1] == 2] or [0]

    def run(i: int) -> int:
        k = 0
        while k < length and arr[(i + k) % length] == arr[i]:
            k += 1
        return k

    start = max(starts, key=run)
    rot = np.roll(arr, -start)
    green = int(np.count_nonzero(rot == 0))
    yellow = int(np.count_nonzero(rot == 1))
    expected = np.concatenate(
        [np.zeros(green, int), np.ones(yellow, int), np.full(length - green - yellow, 2)]
    )
    exact = bool(np.array_equal(rot, expected))
    offset_steps = (-(int(cycle.time_offset) + start)) % length
    return (
        {
            "cycle_s": round(length * dt, 9),
            "offset_s": round(offset_steps * dt, 9),
            "green_s": round(green * dt, 9),
            "yellow_s": round(yellow * dt, 9),
        },
        exact,
    )


def _boundaries(geoms: dict[int, _LaneGeom], config: ImportConfig) -> list[dict[str, Any]]:
    """Curbs: the outline of the union of the lanelets, where it runs along a lanelet bound that
    has no adjacent lanelet (so neither the map's open ends nor bounds inside intersections)."""
    import shapely
    from shapely.ops import linemerge, unary_union

    if not geoms:
        return []
    eps = 0.05  # closes floating-point slivers between adjacent lanelets
    polys = [g.polygon.buffer(eps, join_style="mitre") for g in geoms.values()]
    union = unary_union([p for p in polys if not p.is_empty]).buffer(-eps, join_style="mitre")
    candidates = []
    for g in geoms.values():
        if g.adj_left is None:
            candidates.append(shapely.LineString(g.left))
        if g.adj_right is None:
            candidates.append(shapely.LineString(g.right))
    if not candidates or union.is_empty:
        return []
    near = unary_union([c.buffer(0.25, cap_style="flat") for c in candidates])
    parts = union.boundary.intersection(near)
    lines: list[Any] = []
    if parts.geom_type == "LineString":
        lines = [parts]
    elif hasattr(parts, "geoms"):
        lines = [p for p in parts.geoms if p.geom_type == "LineString"]
    if not lines:
        return []
    merged = linemerge(lines)
    pieces = list(merged.geoms) if hasattr(merged, "geoms") else [merged]
    on_bounds = shapely.MultiLineString(candidates)
    out: list[dict[str, Any]] = []
    for piece in pieces:
        coords = np.asarray(piece.coords, dtype=np.float64)
        # The buffer also catches the first 25 cm of the map's open ends (lanelet start / end
        # edges) at each corner: keep only vertices on a candidate bound.
        keep = shapely.distance(shapely.points(coords), on_bounds) <= 2.0 * eps
        breaks = np.flatnonzero(np.diff(keep.astype(np.int8)) != 0) + 1
        for run in np.split(np.arange(len(coords)), breaks):
            if not keep[run[0]] or len(run) < 2:
                continue
            pts = coords[run]
            if float(pl.arc_length(pts)[-1]) < 1.0:
                continue
            pts = _simplify(pts, config.simplify_m)
            if pts.shape[0] >= 2:
                out.append({"id": len(out) + 1, "points": _round(pts)})
    return out


def _round(points: FloatArray) -> list[list[float]]:
    return [[round(float(x), _DECIMALS), round(float(y), _DECIMALS)] for x, y in points]


def convert_map(network: Any, dt: float, config: ImportConfig, where: str) -> MapData:
    """Convert a CommonRoad ``LaneletNetwork`` (see the module docstring for the rules).
    Degenerate lanelets are skipped (listed in ``skipped``) and links to them dropped."""
    import shapely

    skipped: list[Skip] = []
    geoms: dict[int, _LaneGeom] = {}
    for lanelet in sorted(network.lanelets, key=lambda ll: ll.lanelet_id):
        lid = int(lanelet.lanelet_id)
        try:
            line, width, left, right = _lane_geometry(lanelet, config, where)
        except CommonRoadImportError as e:
            skipped.append(Skip(where, "lanelet", lid, "degenerate_lanelet", str(e)))
            continue
        polygon = shapely.Polygon(np.vstack([left, right[::-1]]))
        if not polygon.is_valid:
            polygon = polygon.buffer(0)
        lane = {
            "id": lid,
            "centerline": _round(line),
            "width_m": round(width, 4),
            "speed_limit_mps": round(
                _speed_limit(network, lanelet, config.default_speed_limit_mps), 4
            ),
            "successors": [int(s) for s in (lanelet.successor or [])],
            "left": int(lanelet.adj_left)
            if lanelet.adj_left is not None and lanelet.adj_left_same_direction
            else None,
            "right": int(lanelet.adj_right)
            if lanelet.adj_right is not None and lanelet.adj_right_same_direction
            else None,
        }
        # JSON rounding may merge points: the lane must keep distinct consecutive points.
        pts = np.asarray(lane["centerline"])
        keep = np.concatenate(([True], np.hypot(*np.diff(pts, axis=0).T) > 0.0))
        lane["centerline"] = pts[keep].tolist()
        geoms[lid] = _LaneGeom(
            lane=lane,
            centerline=pts[keep],
            s_cum=pl.arc_length(pts[keep]),
            polygon=polygon,
            adj_left=lanelet.adj_left,
            adj_right=lanelet.adj_right,
            left=left,
            right=right,
        )
    known = set(geoms)
    for g in geoms.values():
        g.lane["successors"] = [s for s in g.lane["successors"] if s in known and s != g.lane["id"]]
        for side in ("left", "right"):
            if g.lane[side] not in known:
                g.lane[side] = None
        # Adjacency to a skipped lanelet: its bound is no longer shared with a kept lanelet.
        if g.adj_left is not None and g.adj_left not in known:
            g.adj_left = None
        if g.adj_right is not None and g.adj_right not in known:
            g.adj_right = None
    predecessors: dict[int, list[int]] = {lid: [] for lid in geoms}
    for lid, g in geoms.items():
        for s in g.lane["successors"]:
            predecessors[s].append(lid)

    stops: list[_StopCandidate] = []
    approximate = 0
    for lanelet in sorted(network.lanelets, key=lambda ll: ll.lanelet_id):
        lid = int(lanelet.lanelet_id)
        stop = getattr(lanelet, "stop_line", None)
        if stop is None or lid not in geoms or stop.start is None or stop.end is None:
            continue
        mid = 0.5 * (np.asarray(stop.start, float) + np.asarray(stop.end, float))
        if not np.isfinite(mid).all():
            continue
        g = geoms[lid]
        s_m = float(np.clip(pl.project_many(g.centerline, mid[None, :])[0][0], 0.0, g.s_cum[-1]))
        refs = set(stop.traffic_light_ref or ()) | set(lanelet.traffic_lights or ())
        lights: list[tuple[str, dict[str, Any] | None]] = []
        for ref in sorted(refs):
            tl = network.find_traffic_light_by_id(ref)
            if tl is None:
                continue
            schedule, exact = light_schedule(tl, dt)
            approximate += int(not exact)
            direction = getattr(tl.direction, "value", "all")
            lights.append((direction, schedule))
        stops.append(_StopCandidate(lane=lid, s_m=math.floor(s_m * 1e4) / 1e4, lights=lights))
    lanes = [geoms[lid].lane for lid in sorted(geoms)]
    return MapData(
        lanes=lanes,
        boundaries=_boundaries(geoms, config),
        stop_candidates=stops,
        geoms=geoms,
        predecessors=predecessors,
        skipped=skipped,
        approximate_lights=approximate,
    )


# --------------------------------------------------------------------------------------------
# Tracks
# --------------------------------------------------------------------------------------------


@dataclass
class TrackData:
    """A recorded obstacle: N samples at the file's dt. ``x``, ``y`` the shape centre (m), ``yaw``
    (rad), ``v`` (m/s), ``t`` = time_step * dt (s), all (N,) float64."""

    obstacle_id: int
    obstacle_type: str
    length_m: float
    width_m: float
    t: FloatArray
    x: FloatArray
    y: FloatArray
    yaw: FloatArray
    v: FloatArray

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0


def _shape_size(shape: Any) -> tuple[float, float, float]:
    """(length, width, origin_x_shift) in m of a CommonRoad obstacle shape."""
    length = getattr(shape, "length", None)
    width = getattr(shape, "width", None)
    if isinstance(length, (int, float)) and isinstance(width, (int, float)):
        return float(length), float(width), float(getattr(shape, "origin_x_shift", 0.0) or 0.0)
    radius = getattr(shape, "radius", None)
    if isinstance(radius, (int, float)):
        return 2.0 * float(radius), 2.0 * float(radius), 0.0
    vertices = getattr(shape, "vertices", None)
    if vertices is not None:
        v = np.asarray(vertices, dtype=np.float64)
        if v.ndim == 2 and v.shape[0] >= 3:
            return float(np.ptp(v[:, 0])), float(np.ptp(v[:, 1])), 0.0
    return 4.5, 1.8, 0.0


def read_tracks(scenario: Any, where: str) -> tuple[list[TrackData], list[Skip]]:
    """Every dynamic obstacle with a trajectory, as :class:`TrackData` (centre of its shape).
    Obstacles without a trajectory (set-based or no prediction) are skipped; tracks with gaps
    or non-finite values are returned, :func:`check_track` reports them."""
    from commonroad.prediction.prediction import TrajectoryPrediction

    dt = float(scenario.dt)
    tracks: list[TrackData] = []
    skipped: list[Skip] = []
    for ob in sorted(scenario.dynamic_obstacles, key=lambda o: o.obstacle_id):
        oid = int(ob.obstacle_id)
        otype = str(getattr(ob.obstacle_type, "value", ob.obstacle_type))
        if not isinstance(ob.prediction, TrajectoryPrediction):
            kind = type(ob.prediction).__name__ if ob.prediction is not None else "no"
            skipped.append(
                Skip(
                    where,
                    "track",
                    oid,
                    "no_trajectory",
                    f"{where}: obstacle {oid}: {kind} prediction, not a recorded trajectory",
                )
            )
            continue
        states = [ob.initial_state, *ob.prediction.trajectory.state_list]
        length, width, shift = _shape_size(ob.obstacle_shape)
        n = len(states)
        steps: FloatArray = np.empty(n)
        pos: FloatArray = np.full((n, 2), np.nan)
        yaw: FloatArray = np.full(n, np.nan)
        v: FloatArray = np.full(n, np.nan)
        try:
            for i, st in enumerate(states):
                steps[i] = float(getattr(st, "time_step", np.nan))
                p = getattr(st, "position", None)
                if p is not None and np.shape(p) == (2,):
                    pos[i] = np.asarray(p, dtype=np.float64)
                yaw[i] = float(getattr(st, "orientation", np.nan))
                v[i] = float(getattr(st, "velocity", np.nan))
        except (TypeError, ValueError) as e:  # e.g. an interval instead of an exact value
            skipped.append(
                Skip(
                    where,
                    "track",
                    oid,
                    "bad_state",
                    f"{where}: obstacle {oid}: state {i} is not exact ({type(e).__name__}: {e})",
                )
            )
            continue
        if shift:  # the position is not the rectangle centre
            pos = pos + (-shift) * np.column_stack([np.cos(yaw), np.sin(yaw)])
        tracks.append(
            TrackData(
                obstacle_id=oid,
                obstacle_type=otype,
                length_m=length if length > 0 else 4.5,
                width_m=width if width > 0 else 1.8,
                t=steps * dt,
                x=pos[:, 0],
                y=pos[:, 1],
                yaw=yaw,
                v=v,
            )
        )
    return tracks, skipped


def check_track(track: TrackData, dt: float, where: str) -> None:
    """Raise CommonRoadImportError naming the file, the obstacle and the time step when the track
    has a non-finite value or a gap (consecutive time steps must differ by one)."""
    oid = track.obstacle_id
    steps = track.t / dt
    for name in ("t", "x", "y", "yaw", "v"):
        arr = getattr(track, name)
        bad = np.flatnonzero(~np.isfinite(arr))
        if len(bad):
            i = int(bad[0])
            at = f"time step {round(steps[i])}" if np.isfinite(steps[i]) else f"sample {i}"
            what = {"t": "time_step", "x": "position", "y": "position", "yaw": "orientation"}
            raise CommonRoadImportError(
                f"{where}: obstacle {oid}: {what.get(name, 'velocity')} is not finite at {at} "
                f"(NaN or missing)"
            )
    gaps = np.flatnonzero(np.abs(np.diff(steps) - 1.0) > 1e-6)
    if len(gaps):
        i = int(gaps[0])
        raise CommonRoadImportError(
            f"{where}: obstacle {oid}: track has a gap: time step {round(steps[i + 1])} follows "
            f"time step {round(steps[i])}"
        )


# --------------------------------------------------------------------------------------------
# Route
# --------------------------------------------------------------------------------------------


def _reachable(start: int, succ: dict[int, list[int]], max_hops: int) -> dict[int, tuple[int, ...]]:
    """Lanes reachable from `start` in 1..max_hops successor steps, each with its path (the
    lanes after `start`, ending at it), the shortest path first found."""
    out: dict[int, tuple[int, ...]] = {}
    frontier: list[tuple[int, tuple[int, ...]]] = [(start, ())]
    for _ in range(max_hops):
        nxt: list[tuple[int, tuple[int, ...]]] = []
        for lane, path in frontier:
            for s in succ.get(lane, []):
                if s == start or s in out:
                    continue
                out[s] = (*path, s)
                nxt.append((s, (*path, s)))
        frontier = nxt
    return out


def match_route(
    map_data: MapData, x: FloatArray, y: FloatArray, yaw: FloatArray, config: ImportConfig
) -> list[int]:
    """The successor chain of lanes that best covers a track (N,) of centre positions (m) and
    headings (rad): dynamic programming over the samples, each sample costing 1 outside the
    route's current lane (or when its heading is more than 60 deg off the lane's) plus a small
    tie-break on the distance to the centreline; between two samples the route stays or moves
    up to ``max_route_hops`` successors on. Returns the lane ids in order ([] when no lanelet
    contains any sample)."""
    import shapely

    n = len(x)
    geoms = map_data.geoms
    ids = sorted(geoms)
    hit: dict[int, np.ndarray] = {}
    dist: dict[int, np.ndarray] = {}
    for lid in ids:
        g = geoms[lid]
        inside = shapely.contains_xy(g.polygon, x, y)
        if not inside.any():
            continue
        s, d = pl.project_many(g.centerline, np.column_stack([x, y]))
        seg = np.clip(np.searchsorted(g.s_cum, s, side="right") - 1, 0, len(g.s_cum) - 2)
        heading = pl.headings(g.centerline)[seg]
        ok = inside & (np.abs(pl.wrap_angle(yaw - heading)) < math.radians(60.0))
        if ok.any():
            hit[lid] = ok
            dist[lid] = np.minimum(np.abs(d), 5.0) / 5.0
    if not hit:
        return []
    states = sorted(hit)
    succ = {lid: geoms[lid].lane["successors"] for lid in geoms}
    reach = {lid: _reachable(lid, succ, config.max_route_hops) for lid in states}
    cost = np.array([[0.0 if hit[lid][k] else 1.0 for lid in states] for k in range(n)])
    cost += 0.05 * np.array([dist[lid] for lid in states]).T
    m = len(states)
    index = {lid: j for j, lid in enumerate(states)}
    # moves[j] = [(i, hops, path)]: the route may come to state j from state i.
    moves: list[list[tuple[int, tuple[int, ...]]]] = [[] for _ in range(m)]
    for i, lid in enumerate(states):
        for target, path in reach[lid].items():
            if target in index:
                moves[index[target]].append((i, path))
    total = cost[0].copy()
    back = np.full((n, m), -1, dtype=np.int64)
    for k in range(1, n):
        new = total.copy()  # staying in the lane
        arg = np.arange(m)
        for j in range(m):
            for i, path in moves[j]:
                c = total[i] + 1e-3 * len(path)
                if c < new[j]:
                    new[j] = c
                    arg[j] = i
        total = new + cost[k]
        back[k] = arg
    j = int(np.argmin(total))
    chain = [j]
    for k in range(n - 1, 0, -1):
        j = int(back[k, j])
        chain.append(j)
    chain.reverse()
    route: list[int] = [states[chain[0]]]
    for j in chain[1:]:
        lid = states[j]
        if lid != route[-1]:
            route.extend(reach[route[-1]][lid])
    return route


def _lane_heading(geom: _LaneGeom, at_end: bool) -> float:
    h = pl.headings(geom.centerline)
    return float(h[-1] if at_end else h[0])


def _extend_route(route: list[int], map_data: MapData, ahead_m: float) -> list[int]:
    """Append the straightest successors until `ahead_m` of lane lies beyond the route's last
    lane; no lane twice."""
    geoms = map_data.geoms
    out = list(route)
    extra = 0.0
    while extra < ahead_m:
        last = geoms[out[-1]]
        options = [s for s in last.lane["successors"] if s not in out]
        if not options:
            break
        h = _lane_heading(last, at_end=True)
        best = min(
            options,
            key=lambda s: abs(float(pl.wrap_angle(_lane_heading(geoms[s], False) - h))),
        )
        out.append(best)
        extra += float(geoms[best].s_cum[-1])
    return out


def _route_turn(route: list[int], lane: int, map_data: MapData) -> str:
    """Direction the route takes after `lane`: heading change over the next 30 m of route."""
    geoms = map_data.geoms
    i = route.index(lane)
    h0 = _lane_heading(geoms[lane], at_end=True)
    h1, travelled = h0, 0.0
    for lid in route[i + 1 :]:
        h1 = _lane_heading(geoms[lid], at_end=True)
        travelled += float(geoms[lid].s_cum[-1])
        if travelled >= 30.0:
            break
    turn = math.degrees(float(pl.wrap_angle(h1 - h0)))
    return "left" if turn > 30.0 else "right" if turn < -30.0 else "straight"


def _stop_lines(map_data: MapData, route: list[int]) -> list[dict[str, Any]]:
    """The dse stop lines of a vehicle's scenario: on a route lane the light for the direction
    the route takes, elsewhere the light for all directions (else the first)."""
    out: list[dict[str, Any]] = []
    for cand in map_data.stop_candidates:
        stop: dict[str, Any] = {"id": len(out) + 1, "lane": cand.lane, "s_m": cand.s_m}
        if cand.lights:
            want = _route_turn(route, cand.lane, map_data) if cand.lane in route else "all"
            chosen = next(
                (s for d, s in cand.lights if want in _TL_DIRECTIONS.get(d, set()) or d == want),
                None,
            )
            if chosen is None:
                chosen = next((s for d, s in cand.lights if d == "all"), cand.lights[0][1])
            if chosen is not None:
                stop["light"] = chosen
        out.append(stop)
    return out


# --------------------------------------------------------------------------------------------
# Situations
# --------------------------------------------------------------------------------------------


def label_situations(
    t: FloatArray, yaw: FloatArray, v: FloatArray, config: ImportConfig
) -> tuple[IntArray, dict[str, int]]:
    """Situation id (N,) int64 of each sample (cycle) from the kinematics of its window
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


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def file_split(path: str | os.PathLike[str], test_every: int = 3) -> str:
    """ "test" for a file named ``<map>_<window>_<X>-<n>`` with ``window % test_every == 0``, else
    "train" (also for names without a window index): a split by file, so every recording is in
    one split only (on Lankershim-2 the files are time windows of one map)."""
    m = _WINDOW_RE.match(Path(path).stem)
    if m is None:
        return "train"
    return "test" if int(m.group("window")) % test_every == 0 else "train"


def collect_files(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """Files as given, and every ``*.xml`` / ``*.pb`` below a given folder (sorted)."""
    out: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            out.extend(sorted(q for q in p.rglob("*") if q.suffix in (".xml", ".pb")))
        else:
            out.append(p)
    return out


def _smooth(v: FloatArray, window: int) -> FloatArray:
    if window <= 1 or len(v) < 3:
        return v
    window = min(window, len(v) if len(v) % 2 else len(v) - 1)
    half = window // 2
    padded = np.pad(v, half, mode="edge")
    return np.asarray(np.convolve(padded, np.ones(window) / window, mode="valid"), np.float64)


def _odometry(
    track: TrackData, route_points: FloatArray, config: ImportConfig, dt: float, split: str
) -> tuple[Odometry, list[dict[str, Any]], dict[str, Any]]:
    """The rear-axle odometry of a track on its route, the route's segments and stats."""
    c, sn = np.cos(track.yaw), np.sin(track.yaw)
    x = track.x - config.center_offset_m * c
    y = track.y - config.center_offset_m * sn
    v = np.maximum(track.v, 0.0)
    window = max(1, round(config.accel_smoothing_s / dt))
    window += 1 - window % 2  # odd, centred
    a = np.gradient(_smooth(v, window), track.t) if len(v) > 1 else np.zeros_like(v)
    s, _ = pl.project_many(route_points, np.column_stack([x, y]))
    situation, extra = label_situations(track.t, track.yaw, v, config)
    segments, seg_id = situation_segments(s, situation, split)
    odo = Odometry(
        t=track.t, x=x, y=y, yaw=track.yaw, v=v, a=a, s=s, segment_id=seg_id, situation=situation
    )
    return odo, segments, extra


def _user_rows(track: TrackData) -> FloatArray:
    """Finite rows ``[t, x, y, yaw, v]`` (M, 5) of a road user, rounded as written, t increasing."""
    rows = np.column_stack([track.t, track.x, track.y, track.yaw, np.maximum(track.v, 0.0)])
    rows = rows[np.isfinite(rows).all(axis=1)]
    for col, decimals in enumerate((6, _DECIMALS, _DECIMALS, 5, 4)):
        rows[:, col] = np.round(rows[:, col], decimals)
    if rows.shape[0] >= 2:
        rows = rows[np.concatenate(([True], np.diff(rows[:, 0]) > 0))]
    return rows


def _road_users(
    tracks: Sequence[TrackData],
    rows_by_id: dict[int, FloatArray],
    ego: TrackData,
    config: ImportConfig,
) -> list[dict[str, Any]]:
    """Other recorded obstacles during the ego's track, as dse road users (centre, rows within the
    ego's time window, at least 2 finite rows, once within ``road_user_range_m`` of the ego)."""
    t0, t1 = float(ego.t[0]), float(ego.t[-1])
    out: list[dict[str, Any]] = []
    for other in tracks:
        if other.obstacle_id == ego.obstacle_id:
            continue
        rows = rows_by_id[other.obstacle_id]
        rows = rows[(rows[:, 0] >= t0 - 1e-6) & (rows[:, 0] <= t1 + 1e-6)]
        if rows.shape[0] < 2:
            continue
        ex = np.interp(rows[:, 0], ego.t, ego.x)
        ey = np.interp(rows[:, 0], ego.t, ego.y)
        if float(np.min(np.hypot(rows[:, 1] - ex, rows[:, 2] - ey))) > config.road_user_range_m:
            continue
        out.append(
            {
                "id": other.obstacle_id,
                "type": other.obstacle_type,
                "length_m": round(other.length_m, 4),
                "width_m": round(other.width_m, 4),
                "trajectory": rows.tolist(),
            }
        )
    return out


def _write_scenario(sc: dict[str, Any], path: Path) -> None:
    """Validate and write a scenario like :func:`dse.scenarios.write_scenario`, but validate the
    road users' rows with numpy (they are most of the file: finite by construction, time
    strictly increasing) and the rest with :func:`validate_scenario`."""
    for i, user in enumerate(sc["road_users"]):
        rows = np.asarray(user["trajectory"], dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != 5 or not np.isfinite(rows).all():
            raise ValueError(f"road_users[{i}].trajectory must hold finite rows [t, x, y, yaw, v]")
        if (np.diff(rows[:, 0]) <= 0).any():
            raise ValueError(f"road_users[{i}].trajectory time must increase strictly")
    light = {
        **sc,
        "road_users": [{**u, "trajectory": u["trajectory"][:2]} for u in sc["road_users"]],
    }
    validate_scenario(light, where=f"write_scenario({path.name})")
    text = json.dumps(sc, separators=(",", ":"), allow_nan=False)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text + "\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


@dataclass
class FileResult:
    """What :func:`import_file` made of one file."""

    file: str
    folder: str
    split: str
    commonroad_version: str = ""
    scenario_id: str = ""
    lanes: int = 0
    boundaries: int = 0
    stop_lines: int = 0
    lights: int = 0
    tracks_total: int = 0
    tracks: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[Skip] = field(default_factory=list)
    situations: Counter[str] = field(default_factory=Counter)
    cycles_at_horizon: Counter[str] = field(default_factory=Counter)
    standing: int = 0
    lights_dropped: int = 0
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["skipped"] = [asdict(s) for s in self.skipped]
        d["situations"] = dict(self.situations)
        d["cycles_at_horizon"] = dict(self.cycles_at_horizon)
        return d


def _drop_lights_run_at_red(
    sc: dict[str, Any], odo: Odometry, track: TrackData, config: ImportConfig
) -> int:
    """Remove the light of every route stop line the recorded vehicle's front bumper crosses at
    red: the light schedule then does not match the recording (the ``with-traffic-lights``
    schedules come from commonroad-io's reader tests), and a red stop line would make the
    human's own path invalid for the planner. Returns how many lights were removed."""
    front = odo.s + config.center_offset_m + 0.5 * track.length_m
    dropped = 0
    for s_stop, stop in route_stop_lines(sc):
        if "light" not in stop:
            continue
        cross = np.flatnonzero((front[:-1] < s_stop) & (front[1:] >= s_stop))
        if any(light_state_at(stop, float(odo.t[i + 1])) == 2 for i in cross):
            del stop["light"]
            dropped += 1
    return dropped


def import_file(
    path: str | os.PathLike[str], out_dir: str | os.PathLike[str], config: ImportConfig
) -> FileResult:
    """Import one CommonRoad file into ``out_dir/<folder>/<file stem>/``: per drivable vehicle
    ``<id>.json`` (dse scenario) and ``<id>.csv`` (odometry). Never raises for bad input: what is
    left out is in ``result.skipped``, a file-level skip when nothing could be imported."""
    start = time.perf_counter()
    p = Path(path)
    where = p.name
    folder = p.parent.name or "."
    result = FileResult(file=str(p), folder=folder, split=file_split(p, config.test_every))
    try:
        scenario, version = read_commonroad(p)
    except CommonRoadImportError as e:
        result.skipped.append(Skip(where, "file", None, "not_commonroad", str(e)))
        result.seconds = time.perf_counter() - start
        return result
    result.commonroad_version = version
    result.scenario_id = str(scenario.scenario_id)
    dt = float(scenario.dt)
    map_data = convert_map(scenario.lanelet_network, dt, config, where)
    result.skipped.extend(map_data.skipped)
    result.lanes = len(map_data.lanes)
    result.boundaries = len(map_data.boundaries)
    result.stop_lines = len(map_data.stop_candidates)
    result.lights = sum(len(c.lights) for c in map_data.stop_candidates)
    tracks, skipped = read_tracks(scenario, where)
    result.skipped.extend(skipped)
    result.tracks_total = len(tracks) + len(skipped)
    if not map_data.lanes:
        result.skipped.append(
            Skip(where, "file", None, "no_lanes", f"{where}: no usable lanelet in the map")
        )
        result.seconds = time.perf_counter() - start
        return result

    target = Path(out_dir) / folder / p.stem
    rows_by_id = {tr.obstacle_id: _user_rows(tr) for tr in tracks}
    for track in tracks:
        oid = track.obstacle_id
        if track.obstacle_type not in _VEHICLE_TYPES:
            result.skipped.append(
                Skip(
                    where,
                    "track",
                    oid,
                    "not_a_vehicle",
                    f"{where}: obstacle {oid}: a {track.obstacle_type}, not a vehicle (kept as "
                    f"a road user)",
                )
            )
            continue
        try:
            check_track(track, dt, where)
        except CommonRoadImportError as e:
            reason = "track_gap" if "gap" in str(e) else "track_nan"
            result.skipped.append(Skip(where, "track", oid, reason, str(e)))
            continue
        if track.duration_s + 1e-9 < config.min_track_s:
            result.skipped.append(
                Skip(
                    where,
                    "track",
                    oid,
                    "too_short",
                    f"{where}: obstacle {oid}: track lasts {track.duration_s:.1f} s, shorter "
                    f"than min_track_s = {config.min_track_s} s",
                )
            )
            continue
        route = match_route(map_data, track.x, track.y, track.yaw, config)
        if not route:
            result.skipped.append(
                Skip(
                    where,
                    "track",
                    oid,
                    "off_map",
                    f"{where}: obstacle {oid}: no lanelet contains the track in its direction",
                )
            )
            continue
        route = _extend_route(route, map_data, config.route_extension_m)
        points = pl.chain([map_data.geoms[lid].centerline for lid in route])
        _, d_centre = pl.project_many(points, np.column_stack([track.x, track.y]))
        median_off = float(np.median(np.abs(d_centre)))
        max_off = float(np.max(np.abs(d_centre)))
        if median_off > config.max_median_offset_m or max_off > config.max_offset_m:
            result.skipped.append(
                Skip(
                    where,
                    "track",
                    oid,
                    "off_route",
                    f"{where}: obstacle {oid}: the track is off its best route {route} "
                    f"(median {median_off:.2f} m, max {max_off:.2f} m from the centreline; "
                    f"limits {config.max_median_offset_m} / {config.max_offset_m} m)",
                )
            )
            continue
        odo, segments, extra = _odometry(track, points, config, dt, result.split)
        try:
            validate_odometry(odo, where=f"{where}: obstacle {oid}")
        except ValueError as e:
            result.skipped.append(Skip(where, "track", oid, "bad_odometry", str(e)))
            continue
        sc: dict[str, Any] = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "name": f"{result.scenario_id} vehicle {oid}",
            "lanes": map_data.lanes,
            "boundaries": map_data.boundaries,
            "stop_lines": _stop_lines(map_data, route),
            "objects": [],
            "road_users": _road_users(tracks, rows_by_id, track, config),
            "route": route,
            "ego": {
                "x": round(float(odo.x[0]), _DECIMALS),
                "y": round(float(odo.y[0]), _DECIMALS),
                "yaw": float(odo.yaw[0]),
                "v": float(odo.v[0]),
            },
            "segments": segments,
            "split": result.split,
            "source": {
                "format": "commonroad",
                "file": str(p),
                "commonroad_version": version,
                "scenario_id": result.scenario_id,
                "obstacle_id": oid,
                "obstacle_type": track.obstacle_type,
                "length_m": track.length_m,
                "width_m": track.width_m,
                "dt_s": dt,
                "credits": _CREDITS,
            },
        }
        dropped = _drop_lights_run_at_red(sc, odo, track, config)
        result.lights_dropped += dropped
        target.mkdir(parents=True, exist_ok=True)
        try:
            _write_scenario(sc, target / f"{oid}.json")
        except ValueError as e:
            result.skipped.append(Skip(where, "track", oid, "bad_scenario", f"{where}: {e}"))
            continue
        odo.to_csv(target / f"{oid}.csv")
        labels = Counter(LABEL_NAMES[int(k)] for k in odo.situation)
        t_end = float(odo.t[-1])
        at_h = odo.t + config.label_horizon_s <= t_end + 1e-9
        horizon_labels = Counter(LABEL_NAMES[int(k)] for k in odo.situation[at_h])
        result.situations.update(labels)
        result.cycles_at_horizon.update(horizon_labels)
        result.standing += int(extra["standing"])
        result.tracks.append(
            {
                "obstacle_id": oid,
                "scenario": str(target / f"{oid}.json"),
                "odometry": str(target / f"{oid}.csv"),
                "samples": len(odo),
                "duration_s": round(odo.duration_s, 3),
                "route": route,
                "median_route_offset_m": round(median_off, 3),
                "max_route_offset_m": round(max_off, 3),
                "situations": dict(labels),
                "road_users": len(sc["road_users"]),
                "lights_dropped": dropped,
            }
        )
    if not result.tracks:
        counts = Counter(s.reason for s in result.skipped if s.kind == "track")
        why = ", ".join(f"{k}: {v}" for k, v in sorted(counts.items())) or "no obstacles"
        result.skipped.append(
            Skip(
                where,
                "file",
                None,
                "no_drivable_vehicle",
                f"{where}: no drivable vehicle among {result.tracks_total} obstacles ({why})",
            )
        )
    result.seconds = time.perf_counter() - start
    return result


# --------------------------------------------------------------------------------------------
# Batch
# --------------------------------------------------------------------------------------------


@dataclass
class ImportSummary:
    """What a batch import made: per file results plus totals (see :meth:`to_dict`)."""

    results: list[FileResult]
    seconds: float

    @property
    def skipped(self) -> list[Skip]:
        return [s for r in self.results for s in r.skipped]

    @property
    def imported_files(self) -> int:
        return sum(1 for r in self.results if r.tracks)

    @property
    def tracks(self) -> int:
        return sum(len(r.tracks) for r in self.results)

    def to_dict(self) -> dict[str, Any]:
        skipped = self.skipped
        counts: dict[str, Counter[str]] = {}
        for s in skipped:
            counts.setdefault(s.kind, Counter())[s.reason] += 1
        per_folder: dict[str, dict[str, Any]] = {}
        for r in self.results:
            f = per_folder.setdefault(
                r.folder,
                {
                    "files": 0,
                    "imported_files": 0,
                    "test_files": 0,
                    "tracks": 0,
                    "samples": 0,
                    "cycles_at_horizon": 0,
                    "skipped_tracks": Counter(),
                    "situations": Counter(),
                },
            )
            f["files"] += 1
            f["imported_files"] += int(bool(r.tracks))
            f["test_files"] += int(r.split == "test")
            f["tracks"] += len(r.tracks)
            f["samples"] += sum(t["samples"] for t in r.tracks)
            f["cycles_at_horizon"] += sum(r.cycles_at_horizon.values())
            f["skipped_tracks"].update(s.reason for s in r.skipped if s.kind == "track")
            f["situations"].update(r.cycles_at_horizon)
        for f in per_folder.values():
            f["skipped_tracks"] = dict(f["skipped_tracks"])
            f["situations"] = dict(f["situations"])
        situations: Counter[str] = Counter()
        at_h: Counter[str] = Counter()
        for r in self.results:
            situations.update(r.situations)
            at_h.update(r.cycles_at_horizon)
        return {
            "files": len(self.results),
            "imported_files": self.imported_files,
            "tracks": self.tracks,
            "seconds": round(self.seconds, 3),
            "files_per_s": round(len(self.results) / self.seconds, 3) if self.seconds else 0.0,
            "situation_ids": {str(k): v for k, v in LABEL_NAMES.items()},
            "situations_all_samples": dict(situations),
            "situations_cycles_at_horizon": dict(at_h),
            "standing_samples": sum(r.standing for r in self.results),
            "lights_dropped_run_at_red": sum(r.lights_dropped for r in self.results),
            "skipped_counts": {k: dict(v) for k, v in counts.items()},
            "per_folder": per_folder,
            "skipped": [asdict(s) for s in skipped],
            "scenarios": [r.to_dict() for r in self.results],
        }


def import_commonroad(
    files: Iterable[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    config: ImportConfig | None = None,
    *,
    progress: bool = False,
    report: Callable[[Skip], None] | None = None,
) -> ImportSummary:
    """Import CommonRoad files (folders: every ``*.xml`` / ``*.pb`` below) into ``out_dir`` (see
    :func:`import_file`) and write ``out_dir/summary.json``. Each skip is passed to `report`
    (default: a ``logging`` warning) as it happens; bad input never stops the batch."""
    from tqdm import tqdm

    config = config or ImportConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = collect_files(files)
    emit = report or (lambda s: logger.warning("%s", s.message))
    start = time.perf_counter()
    results: list[FileResult] = []
    bar = tqdm(paths, unit="file", desc="import commonroad", disable=not progress)
    for p in bar:
        r = import_file(p, out, config)
        for s in r.skipped:
            if s.reason not in ("too_short", "not_a_vehicle"):
                emit(s)
        results.append(r)
        bar.set_postfix(tracks=sum(len(x.tracks) for x in results))
    bar.close()
    summary = ImportSummary(results=results, seconds=time.perf_counter() - start)
    text = json.dumps(summary.to_dict(), indent=1, default=str)
    (out / "summary.json").write_text(text + "\n", encoding="utf-8")
    return summary
