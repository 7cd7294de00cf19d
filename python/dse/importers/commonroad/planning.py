"""Planning problems without a recorded drive (issue 15): a CommonRoad file with a map and a
planning problem but no drivable recorded vehicle becomes, per planning problem, a dse scenario
``planning_<id>.json`` to drive closed loop (``dse-plan``). There is no demonstration, so no
odometry CSV and nothing to train on; ``dse buffer build --imported`` does not pick it up.

* the ego starts from the problem's initial state (position = the shape's centre in CommonRoad,
  moved to the rear axle as for recorded vehicles; orientation; velocity; acceleration where the
  state has one);
* the route: the lanelets that contain the initial position in its heading (the recorded-drive
  route matcher on a probe 10 m ahead along the heading), continued along the straightest
  successors for :data:`PLANNING_ROUTE_M`. The goal region does not choose the route;
* one segment over the route, situation 4 (lane following): the situations of the recorded
  imports come from the drive, which a planning problem lacks;
* road users: every recorded obstacle (the skipped ones: pedestrians, short tracks) that comes
  within ``road_user_range_m`` of the route.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from dse.data.scenario import (
    FORMAT_NAME,
    FORMAT_VERSION,
    BoundaryDoc,
    LaneDoc,
    RoadUserDoc,
    ScenarioDoc,
    SegmentDoc,
    StopLineDoc,
)
from dse.importers.commonroad.map import MapData
from dse.importers.commonroad.outputs import write_scenario_checked
from dse.importers.commonroad.reader import CREDITS, DECIMALS, ImportConfig, Skip
from dse.importers.commonroad.route import extend_route, match_route, route_stop_lines_of
from dse.importers.commonroad.tracks import TrackData
from dse.util import polyline as pl

__all__ = [
    "PLANNING_ROUTE_M",
    "import_planning_problems",
]

FloatArray = NDArray[np.float64]

#: How far the route of a planning problem continues past its first lanelet (m).
PLANNING_ROUTE_M = 200.0


def _initial(problem: Any, config: ImportConfig) -> tuple[float, float, float, float, float]:
    """(x, y) of the rear axle, yaw, v, a of a planning problem's initial state."""
    st = problem.initial_state
    cx, cy = (float(c) for c in np.asarray(st.position, dtype=np.float64)[:2])
    yaw = float(getattr(st, "orientation", 0.0))
    v = float(getattr(st, "velocity", 0.0) or 0.0)
    a = float(getattr(st, "acceleration", 0.0) or 0.0)
    off = config.center_offset_m
    return cx - off * math.cos(yaw), cy - off * math.sin(yaw), yaw, max(v, 0.0), a


def _users_near(
    tracks: list[TrackData], rows_by_id: dict[int, FloatArray], points: FloatArray, rng: float
) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    for tr in tracks:
        rows = rows_by_id[tr.obstacle_id]
        if rows.shape[0] < 2:
            continue
        _, d = pl.project_many(points, rows[:, 1:3])
        if float(np.min(np.abs(d))) > rng:
            continue
        out.append(
            {
                "id": tr.obstacle_id,
                "type": tr.obstacle_type,
                "length_m": round(tr.length_m, 4),
                "width_m": round(tr.width_m, 4),
                "trajectory": rows.tolist(),
            }
        )
    return out


def _scenario(
    name: str,
    source: dict[str, Any],
    map_data: MapData,
    route: list[int],
    ego: tuple[float, float, float, float, float],
    users: list[dict[str, Any]],
    length: float,
) -> ScenarioDoc:
    x, y, yaw, v, a = ego
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "name": name,
        "lanes": cast(list[LaneDoc], map_data.lanes),
        "boundaries": cast(list[BoundaryDoc], map_data.boundaries),
        "stop_lines": cast(list[StopLineDoc], route_stop_lines_of(map_data, route)),
        "objects": [],
        "road_users": cast(list[RoadUserDoc], users),
        "route": route,
        "ego": {"x": round(x, DECIMALS), "y": round(y, DECIMALS), "yaw": yaw, "v": v, "a": a},
        "segments": cast(
            list[SegmentDoc], [{"id": 0, "s_start_m": 0.0, "s_end_m": length, "situation": 4}]
        ),
        "source": source,
    }


def import_planning_problems(
    p: Path,
    target: Path,
    problems: Any,
    map_data: MapData,
    tracks: list[TrackData],
    rows_by_id: dict[int, FloatArray],
    config: ImportConfig,
    scenario_id: str,
    dt: float,
) -> tuple[list[dict[str, Any]], list[Skip]]:
    """Writes ``target/planning_<id>.json`` per planning problem of file ``p``; returns what was
    written (scenario path, problem id, route length) and what was left out (:class:`Skip`,
    kind "planning_problem", naming the problem)."""
    where = p.name
    written: list[dict[str, Any]] = []
    skipped: list[Skip] = []
    table = getattr(problems, "planning_problem_dict", None) or {}
    for pid, problem in sorted(table.items()):
        try:
            ego = _initial(problem, config)
        except (AttributeError, TypeError, ValueError) as e:
            skipped.append(
                Skip(
                    where,
                    "planning_problem",
                    int(pid),
                    "bad_initial_state",
                    f"{where}: planning problem {pid}: unusable initial state ({e})",
                )
            )
            continue
        x, y, yaw = ego[0], ego[1], ego[2]
        ahead: FloatArray = np.linspace(0.0, 10.0, 11, dtype=np.float64)
        probe_x: FloatArray = x + ahead * math.cos(yaw)
        probe_y: FloatArray = y + ahead * math.sin(yaw)
        route = match_route(map_data, probe_x, probe_y, np.full(11, yaw, dtype=np.float64), config)
        if not route:
            skipped.append(
                Skip(
                    where,
                    "planning_problem",
                    int(pid),
                    "off_map",
                    f"{where}: planning problem {pid}: no lanelet contains its "
                    "initial state in its heading",
                )
            )
            continue
        route = extend_route(route, map_data, PLANNING_ROUTE_M)
        points = pl.chain([map_data.geoms[lid].centerline for lid in route])
        length = float(pl.arc_length(points)[-1])
        users = _users_near(tracks, rows_by_id, points, config.road_user_range_m)
        source = {
            "format": "commonroad",
            "file": str(p),
            "scenario_id": scenario_id,
            "planning_problem_id": int(pid),
            "dt_s": dt,
            "credits": CREDITS,
        }
        sc = _scenario(
            f"{scenario_id} planning problem {pid}", source, map_data, route, ego, users, length
        )
        path = target / f"planning_{pid}.json"
        target.mkdir(parents=True, exist_ok=True)
        try:
            write_scenario_checked(sc, path)
        except ValueError as e:
            skipped.append(
                Skip(
                    where,
                    "planning_problem",
                    int(pid),
                    "bad_scenario",
                    f"{where}: planning problem {pid}: {e}",
                )
            )
            continue
        written.append(
            {
                "scenario": str(path),
                "planning_problem_id": int(pid),
                "route_length_m": round(length, 1),
                "road_users": len(users),
            }
        )
    return written, skipped
