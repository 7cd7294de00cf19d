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
  recorded road user near it as ``road_users`` with its recorded trajectory) and one odometry
  CSV (:class:`dse.data.odometry.Odometry`). One scenario per vehicle because a dse scenario has
  exactly one route, and :func:`dse.sim.playback.build_buffer` plays drives back on one
  scenario.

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
files when ``window % test_every == 0`` (Lankershim-2: windows 3, 12 and 15). Windows of one
recording overlap, so one vehicle can be recorded, sample for sample, in several files (and
``with-traffic-lights/`` repeats files of the other folders): each such track is kept once, in
a test file where it has one (:mod:`.duplicates`), so no held-out drive is also trained on.
Every segment and the scenario carry ``"split"``.

Bad input never stops the batch: a file that is not CommonRoad, a lanelet with degenerate bounds,
a track with gaps or NaN, a file with no drivable vehicle are reported (file and object id) and
counted in the summary.

Data credits: NGSIM (US DOT, public domain); maps from NGSIM and OpenStreetMap (ODbL); the
CommonRoad conversion by TU Munich.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from dse.data.buffer import SITUATIONS
from dse.data.odometry import Odometry, validate_odometry
from dse.data.scenario import (
    FORMAT_NAME,
    FORMAT_VERSION,
    BoundaryDoc,
    LaneDoc,
    RoadUserDoc,
    ScenarioDoc,
    SegmentDoc,
    StopLineDoc,
    light_state_at,
    route_stop_lines,
)
from dse.importers.commonroad.drives import road_users_near, track_odometry, user_rows
from dse.importers.commonroad.duplicates import recording_digest
from dse.importers.commonroad.map import MapData, convert_map
from dse.importers.commonroad.outputs import output_names, safe_target, write_scenario_checked
from dse.importers.commonroad.planning import import_planning_problems
from dse.importers.commonroad.reader import (
    CREDITS,
    DECIMALS,
    VEHICLE_TYPES,
    WINDOW_RE,
    CommonRoadImportError,
    ImportConfig,
    Skip,
    read_commonroad,
)
from dse.importers.commonroad.route import extend_route, match_route, route_stop_lines_of
from dse.importers.commonroad.tracks import TrackData, check_track, read_tracks
from dse.util import polyline as pl

__all__ = [
    "FileResult",
    "collect_files",
    "file_split",
    "import_file",
    "no_vehicle_skip",
]


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def file_split(path: str | os.PathLike[str], test_every: int = 3) -> str:
    """ "test" for a file named ``<map>_<window>_<X>-<n>`` with ``window % test_every == 0``, else
    "train" (also for names without a window index): a split by file, so every recording is in
    one split only (on Lankershim-2 the files are time windows of one map)."""
    m = WINDOW_RE.match(Path(path).stem)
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
    #: Scenarios of planning problems, written only when no vehicle was drivable (.planning).
    planning: list[dict[str, Any]] = field(default_factory=list)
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

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FileResult:
        """The result :meth:`to_dict` wrote (KeyError / TypeError for another document)."""
        fields = dict(d)
        fields["skipped"] = [Skip(**s) for s in d["skipped"]]
        fields["situations"] = Counter(d["situations"])
        fields["cycles_at_horizon"] = Counter(d["cycles_at_horizon"])
        return cls(**fields)


def _drop_lights_run_at_red(
    sc: ScenarioDoc, odo: Odometry, track: TrackData, config: ImportConfig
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


def _track_skip(where: str, oid: int, reason: str, message: str) -> Skip:
    """The :class:`Skip` of one recorded obstacle of file ``where``."""
    return Skip(where, "track", oid, reason, message)


def _route_of_track(
    track: TrackData, map_data: MapData, config: ImportConfig, dt: float, where: str
) -> Skip | tuple[list[int], FloatArray, float, float]:
    """The checks a recorded vehicle must pass before it becomes a scenario: a vehicle type, a
    clean track of at least ``min_track_s``, a route on the map that it stays close to. Returns
    the :class:`Skip` of the first check it fails, else its route (lane ids, extended ahead),
    the route's chained centreline points (P, 2) and the median and maximum distance (m) of the
    track from it."""
    oid = track.obstacle_id
    if track.obstacle_type not in VEHICLE_TYPES:
        return _track_skip(
            where,
            oid,
            "not_a_vehicle",
            f"{where}: obstacle {oid}: a {track.obstacle_type}, not a vehicle (kept as "
            f"a road user)",
        )
    try:
        check_track(track, dt, where)
    except CommonRoadImportError as e:
        reason = "track_gap" if "gap" in str(e) else "track_nan"
        return _track_skip(where, oid, reason, str(e))
    if track.duration_s + 1e-9 < config.min_track_s:
        return _track_skip(
            where,
            oid,
            "too_short",
            f"{where}: obstacle {oid}: track lasts {track.duration_s:.1f} s, shorter "
            f"than min_track_s = {config.min_track_s} s",
        )
    route = match_route(map_data, track.x, track.y, track.yaw, config)
    if not route:
        return _track_skip(
            where,
            oid,
            "off_map",
            f"{where}: obstacle {oid}: no lanelet contains the track in its direction",
        )
    route = extend_route(route, map_data, config.route_extension_m)
    points = pl.chain([map_data.geoms[lid].centerline for lid in route])
    _, d_centre = pl.project_many(points, np.column_stack([track.x, track.y]))
    median_off = float(np.median(np.abs(d_centre)))
    max_off = float(np.max(np.abs(d_centre)))
    if median_off > config.max_median_offset_m or max_off > config.max_offset_m:
        return _track_skip(
            where,
            oid,
            "off_route",
            f"{where}: obstacle {oid}: the track is off its best route {route} "
            f"(median {median_off:.2f} m, max {max_off:.2f} m from the centreline; "
            f"limits {config.max_median_offset_m} / {config.max_offset_m} m)",
        )
    return route, points, median_off, max_off


def _vehicle_scenario(
    p: Path,
    result: FileResult,
    map_data: MapData,
    route: list[int],
    road_users: list[dict[str, Any]],
    track: TrackData,
    odo: Odometry,
    segments: list[dict[str, Any]],
    dt: float,
) -> ScenarioDoc:
    """The dse scenario of one recorded vehicle of file ``p``: the file's map, the vehicle's
    route and first state, its situation segments, the other road users and the source."""
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "name": f"{result.scenario_id} vehicle {track.obstacle_id}",
        # Built as plain dicts; _write_scenario validates the assembled document.
        "lanes": cast(list[LaneDoc], map_data.lanes),
        "boundaries": cast(list[BoundaryDoc], map_data.boundaries),
        "stop_lines": cast(list[StopLineDoc], route_stop_lines_of(map_data, route)),
        "objects": [],
        "road_users": cast(list[RoadUserDoc], road_users),
        "route": route,
        "ego": {
            "x": round(float(odo.x[0]), DECIMALS),
            "y": round(float(odo.y[0]), DECIMALS),
            "yaw": float(odo.yaw[0]),
            "v": float(odo.v[0]),
        },
        "segments": cast(list[SegmentDoc], segments),
        "split": result.split,
        "source": {
            "format": "commonroad",
            "file": str(p),
            "commonroad_version": result.commonroad_version,
            "scenario_id": result.scenario_id,
            "obstacle_id": track.obstacle_id,
            "obstacle_type": track.obstacle_type,
            "length_m": track.length_m,
            "width_m": track.width_m,
            "dt_s": dt,
            "credits": CREDITS,
        },
    }


def _record_track(
    result: FileResult,
    target: Path,
    odo: Odometry,
    sc: ScenarioDoc,
    offsets: tuple[float, float],
    standing: int,
    dropped: int,
    config: ImportConfig,
    recording: str,
) -> None:
    """Counts a written vehicle (scenario and odometry in ``target``) into ``result``: its
    situation labels (all samples, and those with a full label horizon ahead), standing
    samples, and its entry in ``result.tracks`` (``offsets``: median and maximum distance of the
    track from its route, m; ``recording``: :func:`.duplicates.recording_digest`)."""
    oid = sc["source"]["obstacle_id"]
    labels = Counter(SITUATIONS[int(k)] for k in odo.situation)
    t_end = float(odo.t[-1])
    at_h = odo.t + config.label_horizon_s <= t_end + 1e-9
    horizon_labels = Counter(SITUATIONS[int(k)] for k in odo.situation[at_h])
    result.situations.update(labels)
    result.cycles_at_horizon.update(horizon_labels)
    result.standing += standing
    result.tracks.append(
        {
            "obstacle_id": oid,
            "recording": recording,
            "scenario": str(target / f"{oid}.json"),
            "odometry": str(target / f"{oid}.csv"),
            "samples": len(odo),
            "duration_s": round(odo.duration_s, 3),
            "route": sc["route"],
            "median_route_offset_m": round(offsets[0], 3),
            "max_route_offset_m": round(offsets[1], 3),
            "situations": dict(labels),
            "cycles_at_horizon": dict(horizon_labels),
            "standing": standing,
            "road_users": len(sc["road_users"]),
            "lights_dropped": dropped,
        }
    )


def _import_track(
    p: Path,
    target: Path,
    result: FileResult,
    map_data: MapData,
    tracks: list[TrackData],
    rows_by_id: dict[int, FloatArray],
    track: TrackData,
    config: ImportConfig,
    dt: float,
) -> None:
    """Imports one recorded obstacle of file ``p`` as ``target/<id>.json`` and ``<id>.csv`` and
    records it in ``result``, or records in ``result.skipped`` why it is left out."""
    where = p.name
    oid = track.obstacle_id
    got = _route_of_track(track, map_data, config, dt, where)
    if isinstance(got, Skip):
        result.skipped.append(got)
        return
    route, points, median_off, max_off = got
    odo, segments, extra = track_odometry(track, points, config, dt, result.split)
    try:
        validate_odometry(odo, where=f"{where}: obstacle {oid}")
    except ValueError as e:
        result.skipped.append(_track_skip(where, oid, "bad_odometry", str(e)))
        return
    road_users = road_users_near(tracks, rows_by_id, track, config)
    sc = _vehicle_scenario(p, result, map_data, route, road_users, track, odo, segments, dt)
    dropped = _drop_lights_run_at_red(sc, odo, track, config)
    result.lights_dropped += dropped
    target.mkdir(parents=True, exist_ok=True)
    try:
        write_scenario_checked(sc, target / f"{oid}.json")
    except ValueError as e:
        result.skipped.append(_track_skip(where, oid, "bad_scenario", f"{where}: {e}"))
        return
    odo.to_csv(target / f"{oid}.csv")
    _record_track(
        result,
        target,
        odo,
        sc,
        (median_off, max_off),
        int(extra["standing"]),
        dropped,
        config,
        recording_digest(track),
    )


def no_vehicle_skip(result: FileResult, where: str) -> Skip:
    """The file-level skip of a file none of whose obstacles became a scenario, with the
    reasons counted."""
    counts = Counter(s.reason for s in result.skipped if s.kind == "track")
    why = ", ".join(f"{k}: {v}" for k, v in sorted(counts.items())) or "no obstacles"
    return Skip(
        where,
        "file",
        None,
        "no_drivable_vehicle",
        f"{where}: no drivable vehicle among {result.tracks_total} obstacles ({why})",
    )


def import_file(
    path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    config: ImportConfig,
    name: Path | None = None,
) -> FileResult:
    """Import one CommonRoad file into ``out_dir/<name>/`` (default ``<folder>/<file stem>``, see
    :mod:`.outputs`): per drivable vehicle ``<id>.json`` (dse scenario) and ``<id>.csv``
    (odometry). Never raises for bad input: what is left out is in ``result.skipped``, a
    file-level skip when nothing could be imported (ValueError only for an output folder that
    would lie outside ``out_dir``)."""
    start = time.perf_counter()
    p = Path(path)
    where = p.name
    default = output_names([p])[p]
    folder = str(default.parent)
    target = safe_target(out_dir, name or default, p)
    result = FileResult(file=str(p), folder=folder, split=file_split(p, config.test_every))
    try:
        scenario, version, problems = read_commonroad(p)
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

    rows_by_id = {tr.obstacle_id: user_rows(tr) for tr in tracks}
    for track in tracks:
        _import_track(p, target, result, map_data, tracks, rows_by_id, track, config, dt)
    if not result.tracks:
        result.skipped.append(no_vehicle_skip(result, where))
        result.planning, skips = import_planning_problems(
            p, target, problems, map_data, tracks, rows_by_id, config, result.scenario_id, dt
        )
        result.skipped.extend(skips)
    result.seconds = time.perf_counter() - start
    return result
