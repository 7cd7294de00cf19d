"""A CommonRoad file with a map and a planning problem but no drivable recorded vehicle
(issue 15): the import writes a scenario per planning problem, and dse-plan drives it."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
from commonroad.common.file_writer import CommonRoadFileWriter, FileFormat, OverwriteExistingFile
from commonroad.common.util import Interval
from commonroad.geometry.obstacle_shapes.rect_obstacle_shape import RectObstacleShape
from commonroad.planning.goal import GoalRegion
from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
from commonroad.prediction.prediction import TrajectoryPrediction
from commonroad.scenario.lanelet import Lanelet, LaneletType
from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
from commonroad.scenario.scenario import Scenario, ScenarioID
from commonroad.scenario.state import CustomState, InitialState
from commonroad.scenario.trajectory import Trajectory

from dse.data.scenario import read_scenario
from dse.importers.commonroad import ImportConfig, import_commonroad

WIDTH = 3.5


def _road() -> Scenario:
    sc = Scenario(dt=0.1, scenario_id=ScenarioID(country_id="ZAM", map_name="Plan", map_id=1))
    for lid, (x0, x1) in ((1, (0.0, 80.0)), (2, (80.0, 160.0))):
        x = np.linspace(x0, x1, 11)
        left, right = np.c_[x, np.full(11, WIDTH)], np.c_[x, np.zeros(11)]
        kw = {"successor": [2]} if lid == 1 else {"predecessor": [1]}
        sc.add_objects(
            Lanelet(left, 0.5 * (left + right), right, lid, lanelet_type={LaneletType.URBAN}, **kw)
        )
    return sc


def _pedestrian(oid: int) -> DynamicObstacle:
    """A pedestrian walking along the road's edge: not a drivable vehicle, kept as a road user."""
    shape = RectObstacleShape(width=0.6, length=0.6)
    n = 50
    states = [
        CustomState(time_step=k, position=np.array([40.0 + 0.12 * k, -1.0]), orientation=0.0,
                    velocity=1.2)
        for k in range(n)
    ]  # fmt: skip
    init = InitialState(time_step=0, position=states[0].position, orientation=0.0, velocity=1.2,
                        acceleration=0.0, yaw_rate=0.0, slip_angle=0.0)  # fmt: skip
    trajectory = Trajectory(1, states[1:])
    return DynamicObstacle(
        oid, ObstacleType.PEDESTRIAN, shape, init, TrajectoryPrediction(trajectory, shape)
    )


def _file(path: Path) -> Path:
    sc = _road()
    sc.add_objects(_pedestrian(50))
    start = InitialState(time_step=0, position=np.array([10.0, 1.75]), orientation=0.0,
                         velocity=8.0, acceleration=0.5, yaw_rate=0.0, slip_angle=0.0)  # fmt: skip
    goal = GoalRegion([CustomState(time_step=Interval(50, 200))])
    problems = PlanningProblemSet([PlanningProblem(7, start, goal)])
    CommonRoadFileWriter(sc, problems, author="dse tests", affiliation="dse", source="synthetic",
                         tags=set(), file_format=FileFormat.XML).write_to_file(
        str(path), OverwriteExistingFile.ALWAYS)  # fmt: skip
    return path


def test_a_planning_problem_without_recorded_vehicles_is_driven_closed_loop(
    tmp_path: Path,
) -> None:
    src = _file(tmp_path / "ZAM_Plan-1_1_T-1.xml")
    out = tmp_path / "out"
    summary = import_commonroad([src], out, ImportConfig())
    (result,) = summary.results
    assert result.tracks == []  # nothing to learn from
    assert [s.reason for s in result.skipped if s.kind == "file"] == ["no_drivable_vehicle"]
    (planned,) = result.planning
    assert planned["planning_problem_id"] == 7 and planned["road_users"] == 1
    path = Path(planned["scenario"])
    assert path.name == "planning_7.json" and not path.with_suffix(".csv").exists()
    sc = read_scenario(path)
    assert sc["route"] == [1, 2]
    ego = sc["ego"]
    # CommonRoad's centre moved to the rear axle (1.35 m behind it), speed and acceleration kept.
    assert abs(ego["x"] - (10.0 - ImportConfig().center_offset_m)) < 1e-6 and ego["y"] == 1.75
    assert ego["v"] == 8.0 and ego["a"] == 0.5
    assert sc["road_users"][0]["type"] == "pedestrian"
    written = json.loads((out / "summary.json").read_text())
    assert written["files"] == 1 and written["planning_scenarios"] == [planned]
    dse_plan = shutil.which("dse-plan", path=str(Path(sys.executable).parent))
    assert dse_plan is not None
    run = subprocess.run(
        [dse_plan, str(path), "--cycles", "60", "--policies", "1024", "--out", str(tmp_path / "p")],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    drove = json.loads((tmp_path / "p" / "summary.json").read_text())
    assert drove["cycles"] == 60 and drove["cycles_ok"] == 60
    assert drove["final_route_s_m"] > 30.0  # it drove on along the route
