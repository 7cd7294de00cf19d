"""CommonRoad import (dse.importers.commonroad): geometry, tracks, routes, situations, lights,
bad input, the CLI, and a short playback of an imported drive.

Most tests use small CommonRoad files written here with commonroad-io's own writer; the tests
marked ``needs_data`` read the NGSIM files in ../shared/data (outside the repository) and skip
where that folder is absent.
"""

from __future__ import annotations

import itertools
import json
import math
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from commonroad.common.common_lanelet import LineMarking, StopLine
from commonroad.common.file_writer import CommonRoadFileWriter, FileFormat, OverwriteExistingFile
from commonroad.geometry.obstacle_shapes.rect_obstacle_shape import RectObstacleShape
from commonroad.planning.planning_problem import PlanningProblemSet
from commonroad.prediction.prediction import TrajectoryPrediction
from commonroad.scenario.lanelet import Lanelet, LaneletType
from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
from commonroad.scenario.scenario import Scenario, ScenarioID
from commonroad.scenario.state import CustomState, InitialState
from commonroad.scenario.traffic_light import (
    TrafficLight,
    TrafficLightCycle,
    TrafficLightCycleElement,
    TrafficLightState,
)
from commonroad.scenario.traffic_sign import TrafficSign, TrafficSignElement, TrafficSignIDZamunda
from commonroad.scenario.trajectory import Trajectory

import dse
from dse.apps.cli import main
from dse.data.buffer import Buffer
from dse.data.odometry import Odometry
from dse.data.scenario import light_state_at, read_scenario, route_centerline
from dse.importers.commonroad import (
    ImportConfig,
    batch,
    file_split,
    hindsight_situations,
    import_commonroad,
    import_file,
    light_schedule,
    read_commonroad,
    situation_segments,
)
from dse.importers.commonroad.batch import PROGRESS_DIR
from dse.importers.commonroad.outputs import output_names, safe_target
from dse.sim.playback import PlaybackConfig, build_buffer, online_situations
from dse.util import polyline as pl

DATA = Path(__file__).parents[4] / "shared" / "data" / "ngsim-commonroad"
needs_data = pytest.mark.skipif(
    not DATA.is_dir(),
    reason=f"{DATA} is absent: the NGSIM CommonRoad files live in ../shared/data, outside the "
    "repository",
)

WIDTH = 3.5
ARC_RADIUS = 40.0  # of lanelet 3's centreline, which turns left by 90 deg ...
ARC_CENTRE = np.array([120.0, ARC_RADIUS + 0.5 * WIDTH])  # ... around this point
SPEED = 8.0
DT = 0.1


# --------------------------------------------------------------------------------------------
# Small CommonRoad files, written with commonroad-io's writer
# --------------------------------------------------------------------------------------------


def _lanelet(lid: int, left: np.ndarray, right: np.ndarray, **kw: Any) -> Lanelet:
    left, right = np.asarray(left, float), np.asarray(right, float)
    return Lanelet(left, 0.5 * (left + right), right, lid, lanelet_type={LaneletType.URBAN}, **kw)


def _straight(x0: float, x1: float, y_right: float, n: int = 11) -> tuple[np.ndarray, np.ndarray]:
    x = np.linspace(x0, x1, n)
    return np.c_[x, np.full(n, y_right + WIDTH)], np.c_[x, np.full(n, y_right)]


def _arc_bounds(n: int = 31) -> tuple[np.ndarray, np.ndarray]:
    """Left turn by 90 deg: (left, right) bound, each (n, 2)."""
    a = np.linspace(-0.5 * math.pi, 0.0, n)
    unit = np.c_[np.cos(a), np.sin(a)]
    return ARC_CENTRE + (ARC_RADIUS - 0.5 * WIDTH) * unit, ARC_CENTRE + (
        ARC_RADIUS + 0.5 * WIDTH
    ) * unit


def _centre_path(d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (x, y) and heading at distances `d` along the centre of lanelets 1 -> 2 -> 3,
    starting at x = 5 m."""
    x = 5.0 + d
    y = np.full_like(d, 0.5 * WIDTH)
    yaw = np.zeros_like(d)
    on_arc = x > 120.0
    ang = (x[on_arc] - 120.0) / ARC_RADIUS - 0.5 * math.pi
    x[on_arc] = ARC_CENTRE[0] + ARC_RADIUS * np.cos(ang)
    y[on_arc] = ARC_CENTRE[1] + ARC_RADIUS * np.sin(ang)
    yaw[on_arc] = ang + 0.5 * math.pi
    return x, y, yaw


def _obstacle(
    oid: int,
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
    v: np.ndarray,
    steps: np.ndarray | None = None,
    kind: ObstacleType = ObstacleType.CAR,
) -> DynamicObstacle:
    steps = np.arange(len(x)) if steps is None else steps
    shape = RectObstacleShape(width=1.8, length=4.5)
    states = [
        CustomState(
            time_step=int(k),
            position=np.array([x[i], y[i]]),
            orientation=float(yaw[i]),
            velocity=float(v[i]),
        )
        for i, k in enumerate(steps)
    ]
    init = InitialState(
        time_step=int(steps[0]),
        position=np.array([x[0], y[0]]),
        orientation=float(yaw[0]),
        velocity=float(v[0]),
        acceleration=0.0,
        yaw_rate=0.0,
        slip_angle=0.0,
    )
    trajectory = Trajectory(int(steps[1]), states[1:])
    return DynamicObstacle(oid, kind, shape, init, TrajectoryPrediction(trajectory, shape))


def _write(scenario: Scenario, path: Path) -> Path:
    writer = CommonRoadFileWriter(
        scenario,
        PlanningProblemSet(),
        author="dse tests",
        affiliation="dse",
        source="synthetic",
        tags=set(),
        file_format=FileFormat.XML,
    )
    writer.write_to_file(str(path), OverwriteExistingFile.ALWAYS)
    return path


def _road_scenario() -> Scenario:
    sc = Scenario(dt=DT, scenario_id=ScenarioID(country_id="ZAM", map_name="Test", map_id=1))
    l1, r1 = _straight(0.0, 60.0, 0.0)
    l2, r2 = _straight(60.0, 120.0, 0.0)
    l3, r3 = _arc_bounds()
    l11, r11 = _straight(0.0, 60.0, WIDTH)
    l12, r12 = _straight(60.0, 120.0, WIDTH)
    # The opposite direction (towards -x): its left bound is the shared line y = 7.
    x = np.linspace(120.0, 0.0, 11)
    l21, r21 = np.c_[x, np.full(11, 2 * WIDTH)], np.c_[x, np.full(11, 3 * WIDTH)]
    bad = np.c_[np.linspace(200.0, 220.0, 5), np.full(5, 50.0)]
    stop = StopLine(
        np.array([118.0, 0.0]), np.array([118.0, WIDTH]), LineMarking.SOLID, None, {500}
    )
    sc.add_objects(
        [
            _lanelet(1, l1, r1, successor=[2], adjacent_left=11, adjacent_left_same_direction=True),
            _lanelet(
                2,
                l2,
                r2,
                predecessor=[1],
                successor=[3, 99],
                adjacent_left=12,
                adjacent_left_same_direction=True,
                stop_line=stop,
            ),
            _lanelet(3, l3, r3, predecessor=[2]),
            _lanelet(
                11,
                l11,
                r11,
                successor=[12],
                adjacent_right=1,
                adjacent_right_same_direction=True,
                adjacent_left=21,
                adjacent_left_same_direction=False,
            ),
            _lanelet(
                12, l12, r12, predecessor=[11], adjacent_right=2, adjacent_right_same_direction=True
            ),
            _lanelet(21, l21, r21, adjacent_left=11, adjacent_left_same_direction=False),
            _lanelet(99, bad, bad.copy(), predecessor=[2]),  # degenerate: zero width
        ]
    )
    sign = TrafficSign(
        700,
        [TrafficSignElement(TrafficSignIDZamunda.MAX_SPEED, ["13.9"])],
        {1},
        np.array([1.0, -1.0]),
    )
    sc.lanelet_network.add_traffic_sign(sign, {1})
    cycle = TrafficLightCycle(
        [
            TrafficLightCycleElement(TrafficLightState.GREEN, 300),
            TrafficLightCycleElement(TrafficLightState.YELLOW, 30),
            TrafficLightCycleElement(TrafficLightState.RED, 300),
        ],
        time_offset=0,
    )
    sc.lanelet_network.add_traffic_light(TrafficLight(500, np.array([118.0, -1.0]), cycle), {2})
    return sc


def _good_file(path: Path) -> Path:
    sc = _road_scenario()
    n = 180  # 18 s: straight, then the 90 deg left turn
    d = SPEED * DT * np.arange(n)
    x, y, yaw = _centre_path(d)
    sc.add_objects(_obstacle(100, x, y, yaw, np.full(n, SPEED)))
    m = 100  # 10 s in the left lane at 10 m/s
    x2 = 2.0 + 1.0 * np.arange(m)
    sc.add_objects(_obstacle(101, x2, np.full(m, 1.5 * WIDTH), np.zeros(m), np.full(m, 10.0)))
    steps = np.delete(np.arange(80), 30)  # a gap at time step 30
    x3 = 10.0 + 0.5 * steps
    sc.add_objects(_obstacle(102, x3, np.full(79, 1.75), np.zeros(79), np.full(79, 5.0), steps))
    v4 = np.full(80, 5.0)
    v4[5] = np.nan
    sc.add_objects(_obstacle(103, 20.0 + 0.5 * np.arange(80), np.full(80, 1.75), np.zeros(80), v4))
    sc.add_objects(
        _obstacle(104, 30.0 + np.arange(20.0), np.full(20, 1.75), np.zeros(20), np.full(20, 10.0))
    )
    return _write(sc, path)


def _short_only_file(path: Path) -> Path:
    sc = _road_scenario()
    sc.add_objects(
        _obstacle(7, 5.0 + np.arange(15.0), np.full(15, 1.75), np.zeros(15), np.full(15, 10.0))
    )
    return _write(sc, path)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("commonroad")
    src = root / "src"
    src.mkdir()
    good = _good_file(src / "ZAM_Test-1_3_T-1.xml")
    short = _short_only_file(src / "ZAM_Test-1_4_T-1.xml")
    junk = src / "junk.xml"
    junk.write_text("<html><body>not a CommonRoad file</body></html>\n")
    text = src / "notes.xml"
    text.write_text("hello\n")
    out = root / "out"
    reported: list[str] = []
    summary = import_commonroad(
        [junk, good, text, short], out, ImportConfig(), report=lambda s: reported.append(s.message)
    )
    return {
        "root": root,
        "good": good,
        "out": out,
        "summary": summary,
        "dict": json.loads((out / "summary.json").read_text()),
        "reported": reported,
        "dir": out / "src" / good.stem,
    }


# --------------------------------------------------------------------------------------------
# Synthetic files
# --------------------------------------------------------------------------------------------


def test_config_validates() -> None:
    with pytest.raises(ValueError, match=r"ImportConfig.min_track_s must be positive, got 0"):
        ImportConfig(min_track_s=0)
    with pytest.raises(ValueError, match=r"ImportConfig.test_every must be an integer >= 1"):
        ImportConfig(test_every=0)
    with pytest.raises(ValueError, match=r"ImportConfig.drop_duplicates must be true or false"):
        ImportConfig(drop_duplicates="yes")  # type: ignore[arg-type]


def test_geometry_of_imported_lanes(synthetic: dict[str, Any]) -> None:
    sc = read_scenario(synthetic["dir"] / "100.json")
    lanes = {lane["id"]: lane for lane in sc["lanes"]}
    assert sorted(lanes) == [1, 2, 3, 11, 12, 21]  # 99 is degenerate
    assert lanes[2]["successors"] == [3]  # the link to 99 is dropped
    source = {ll.lanelet_id: ll for ll in _road_scenario().lanelet_network.lanelets}
    for lid, lane in lanes.items():
        poly = shapely.Polygon(
            np.vstack([source[lid].left_vertices, source[lid].right_vertices[::-1]])
        )
        pts = np.asarray(lane["centerline"])
        assert shapely.contains_xy(poly.buffer(1e-6), pts[:, 0], pts[:, 1]).all(), lid
        assert lane["width_m"] == pytest.approx(WIDTH, abs=1e-3)
    radius = np.hypot(*(np.asarray(lanes[3]["centerline"]) - ARC_CENTRE).T)
    assert np.abs(radius - ARC_RADIUS).max() < 0.02  # the mean of the bounds
    assert lanes[1]["speed_limit_mps"] == pytest.approx(13.9)
    assert lanes[2]["speed_limit_mps"] == pytest.approx(ImportConfig().default_speed_limit_mps)
    assert (lanes[1]["left"], lanes[11]["right"], lanes[11]["left"]) == (11, 1, None)
    # Curbs: the right edge y = 0 and the far edge y = 10.5, never the lane lines y = 3.5, 7.
    curb_y = {round(p[1], 3) for b in sc["boundaries"] for p in b["points"] if p[0] < 115.0}
    assert curb_y == {0.0, 10.5}
    assert dse.Scenario.load(str(synthetic["dir"] / "100.json")).route_lanes == [1, 2, 3]


def test_recorded_vehicle_follows_its_route(synthetic: dict[str, Any]) -> None:
    sc = read_scenario(synthetic["dir"] / "100.json")
    odo = Odometry.from_csv(synthetic["dir"] / "100.csv")
    assert sc["route"] == [1, 2, 3]
    assert len(odo) == 180 and odo.t[1] - odo.t[0] == pytest.approx(DT)
    offset = ImportConfig().center_offset_m
    assert odo.x[0] == pytest.approx(5.0 - offset)  # rear axle behind the recorded centre
    centre = np.c_[odo.x + offset * np.cos(odo.yaw), odo.y + offset * np.sin(odo.yaw)]
    _, d = pl.project_many(route_centerline(sc), centre)
    assert np.abs(d).max() < 0.05
    assert np.all(np.diff(odo.s) > 0)
    assert np.abs(odo.a).max() < 1e-6  # constant speed
    assert sc["ego"]["x"] == pytest.approx(odo.x[0], abs=1e-4)
    assert [u["id"] for u in sc["road_users"]] == [101, 102, 103, 104]
    # Situations: lane following on the straight, a turn where the horizon reaches the arc.
    assert set(np.unique(odo.situation)) == {1, 4}
    assert odo.situation[0] == 4 and odo.situation[-1] == 1
    for seg in sc["segments"]:
        inside = odo.segment_id == seg["id"]
        assert set(odo.situation[inside]) == {seg["situation"]}
        assert seg["split"] == "test" == sc["split"]  # window 3 of map ZAM_Test-1
    # The stop line on lane 2 with its light, green when the vehicle passes.
    (stop,) = sc["stop_lines"]
    assert stop["lane"] == 2 and stop["s_m"] == pytest.approx(58.0, abs=1e-3)
    assert stop["light"] == {"cycle_s": 63.0, "offset_s": 0.0, "green_s": 30.0, "yellow_s": 3.0}


def test_bad_inputs_are_reported_and_the_batch_goes_on(synthetic: dict[str, Any]) -> None:
    d = synthetic["dict"]
    assert d["files"] == 4 and d["imported_files"] == 1 and d["tracks"] == 2
    by = {(s["file"], s["object_id"]): s for s in d["skipped"]}
    good = synthetic["good"].name
    assert by[("junk.xml", None)]["reason"] == "not_commonroad"
    assert "junk.xml: not a readable CommonRoad file" in by[("junk.xml", None)]["message"]
    assert by[("notes.xml", None)]["reason"] == "not_commonroad"
    assert by[(good, 99)]["reason"] == "degenerate_lanelet"
    assert "lanelet 99: degenerate bounds" in by[(good, 99)]["message"]
    assert by[(good, 102)]["reason"] == "track_gap"
    assert (
        "obstacle 102: track has a gap: time step 31 follows time step 29"
        in (by[(good, 102)]["message"])
    )
    assert by[(good, 103)]["reason"] == "track_nan"
    assert "obstacle 103: velocity is not finite at time step 5" in by[(good, 103)]["message"]
    assert by[(good, 104)]["reason"] == "too_short"
    short = "ZAM_Test-1_4_T-1.xml"
    assert by[(short, None)]["reason"] == "no_drivable_vehicle"
    assert (
        f"{short}: no drivable vehicle among 1 obstacles (too_short: 1)"
        in (by[(short, None)]["message"])
    )
    assert d["skipped_counts"]["file"] == {"not_commonroad": 2, "no_drivable_vehicle": 1}
    assert d["skipped_counts"]["track"] == {
        "track_gap": 1,
        "track_nan": 1,
        "too_short": 2,
    }
    assert d["skipped_counts"]["lanelet"] == {"degenerate_lanelet": 2}
    # Each reported message names its file; too_short skips are only counted.
    assert any("junk.xml" in m for m in synthetic["reported"])
    assert not any("shorter than min_track_s" in m for m in synthetic["reported"])
    assert sorted(p.name for p in synthetic["dir"].iterdir()) == [
        "100.csv",
        "100.json",
        "101.csv",
        "101.json",
    ]


def test_read_commonroad_names_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "broken.xml"
    bad.write_text("<commonRoad")
    with pytest.raises(ValueError, match=r"broken.xml: not a readable CommonRoad file"):
        read_commonroad(bad)
    with pytest.raises(ValueError, match=r"missing.xml: not a file"):
        read_commonroad(tmp_path / "missing.xml")


def test_light_schedule_matches_commonroad() -> None:
    elements = [
        (TrafficLightState.RED, 170),
        (TrafficLightState.RED_YELLOW, 20),
        (TrafficLightState.GREEN, 250),
        (TrafficLightState.YELLOW, 30),
    ]
    for offset in (0, 37, 455):
        cycle = TrafficLightCycle(
            [TrafficLightCycleElement(s, d) for s, d in elements], time_offset=offset
        )
        tl = TrafficLight(1, np.zeros(2), cycle)
        schedule, exact = light_schedule(tl, DT)
        assert exact and schedule is not None
        assert schedule["cycle_s"] == pytest.approx(47.0) and schedule["green_s"] == 25.0
        code = {"green": 0, "yellow": 1, "red": 2, "redYellow": 2}
        for k in range(0, 1200, 7):
            expected = code[tl.get_state_at_time_step(k).value]
            assert light_state_at({"light": schedule}, (k + 0.5) * DT) == expected, (offset, k)
    two_greens = TrafficLightCycle(
        [
            TrafficLightCycleElement(TrafficLightState.GREEN, 100),
            TrafficLightCycleElement(TrafficLightState.RED, 100),
            TrafficLightCycleElement(TrafficLightState.GREEN, 50),
            TrafficLightCycleElement(TrafficLightState.RED, 100),
        ]
    )
    schedule, exact = light_schedule(TrafficLight(2, np.zeros(2), two_greens), DT)
    assert not exact and schedule is not None and schedule["green_s"] == pytest.approx(15.0)
    inactive = TrafficLightCycle([TrafficLightCycleElement(TrafficLightState.RED, 10)], 0, False)
    assert light_schedule(TrafficLight(3, np.zeros(2), inactive), DT) == (None, True)


def test_situation_labels() -> None:
    config = ImportConfig()
    t = DT * np.arange(200)
    straight = hindsight_situations(t, np.zeros(200), np.full(200, 10.0), config)[0]
    assert set(straight) == {4}
    yaw = np.clip((t - 12.0) / 4.0, 0.0, 1.0) * 0.5 * math.pi  # 90 deg left from t = 12 s
    turn = hindsight_situations(t, yaw, np.full(200, 6.0), config)[0]
    assert turn[0] == 4 and turn[120] == 1 and turn[-1] == 4
    v = np.clip(np.abs(t - 10.0) * 1.5, 0.0, 10.0)  # down to a standstill at 10 s, away again
    stop, extra = hindsight_situations(t, np.zeros(200), v, config)
    assert stop[0] == 4 and stop[80] == 3 and stop[-1] == 4 and extra["standing"] == 0
    both = hindsight_situations(t, yaw, v, config)[0]
    assert 2 in set(both)
    # Standing still the whole window is a stop / start too.
    standing, extra = hindsight_situations(t, np.zeros(200), np.zeros(200), config)
    assert set(standing) == {3} and extra["standing"] == 200
    # Headings of slow samples are ignored: a standing car whose heading jitters is no turn.
    jitter = np.random.default_rng(0).normal(0.0, 0.5, 200)
    assert set(hindsight_situations(t, jitter, np.full(200, 1.0), config)[0]) == {4}


def test_situation_segments_cover_the_samples() -> None:
    s = np.array([0.0, 1.0, 2.0, 2.0, 2.0, 3.0, 2.9, 5.0])
    sit = np.array([4, 4, 3, 3, 3, 1, 1, 4])
    segments, seg_id = situation_segments(s, sit, "train")
    assert [g["situation"] for g in segments] == [4, 3, 1, 4]
    assert seg_id.tolist() == [0, 0, 1, 1, 1, 2, 2, 3]
    for a, b in itertools.pairwise(segments):
        assert a["s_end_m"] <= b["s_start_m"] + 1e-9
    assert all(g["s_end_m"] > g["s_start_m"] for g in segments)


def test_file_split() -> None:
    assert file_split("x/USA_Lanker-2_3_T-1.xml") == "test"
    assert file_split("USA_Lanker-2_10_T-1.xml") == "train"
    assert file_split("USA_US101-9_3_T-1.xml") == "test"
    assert file_split("USA_US101-1_1_S-1.xml") == "train"
    assert file_split("test_reading_complex_tl.xml") == "train"
    assert file_split("USA_Peach-4_8_T-1.xml", test_every=4) == "test"


def test_same_name_from_two_folders_gets_two_outputs(
    synthetic: dict[str, Any], tmp_path: Path
) -> None:
    for col in ("colA", "colB"):
        (tmp_path / col / "x").mkdir(parents=True)
        shutil.copy(synthetic["good"], tmp_path / col / "x" / "f.xml")
    out = tmp_path / "out"
    config = ImportConfig(drop_duplicates=False)  # the copies stay: this checks the names
    summary = import_commonroad([tmp_path / "colA", tmp_path / "colB"], out, config)
    written = [Path(t["scenario"]) for r in summary.results for t in r.tracks]
    assert summary.tracks == 4 and len(set(written)) == 4
    assert all(p.is_file() for p in written)
    assert sorted(p.relative_to(out).parent.as_posix() for p in written) == [
        "colA_x/f",
        "colA_x/f",
        "colB_x/f",
        "colB_x/f",
    ]


def test_a_vehicle_recorded_in_a_training_and_a_test_file_is_held_out_only(
    synthetic: dict[str, Any], tmp_path: Path
) -> None:
    # Overlapping windows of one recording: the same vehicles, sample for sample, in a training
    # file (window 1), a test file (window 3) and a second training file (window 2).
    src = tmp_path / "scene"
    src.mkdir()
    for window in (1, 2, 3):
        shutil.copy(synthetic["good"], src / f"ZAM_Test-1_{window}_T-1.xml")
    out = tmp_path / "out"
    summary = import_commonroad([src], out, ImportConfig())
    by_file = {Path(r.file).stem: r for r in summary.results}
    test, train = by_file["ZAM_Test-1_3_T-1"], by_file["ZAM_Test-1_1_T-1"]
    assert test.split == "test" and len(test.tracks) == 2
    assert summary.tracks == 2  # each vehicle once, in the test file
    for stem in ("ZAM_Test-1_1_T-1", "ZAM_Test-1_2_T-1"):
        r = by_file[stem]
        assert r.split == "train" and not r.tracks and not r.situations and r.standing == 0
        dups = [s for s in r.skipped if s.reason == "duplicate"]
        assert sorted(s.object_id for s in dups) == [100, 101]
        assert all("ZAM_Test-1_3_T-1.xml" in s.message and "test split" in s.message for s in dups)
        assert not (out / "scene" / stem).exists()  # the copies' files are gone
        assert any(s.kind == "file" and s.reason == "no_drivable_vehicle" for s in r.skipped)
    d = json.loads((out / "summary.json").read_text())
    assert d["skipped_counts"]["track"]["duplicate"] == 4 and d["tracks"] == 2
    assert all(Path(t["scenario"]).is_file() for t in test.tracks)
    assert sum(train.situations.values()) == 0 < sum(test.situations.values())
    # Copies within one split: the first file keeps them.
    only_train = tmp_path / "train_only"
    only_train.mkdir()
    for window in (1, 2):
        shutil.copy(synthetic["good"], only_train / f"ZAM_Test-1_{window}_T-1.xml")
    summary = import_commonroad([only_train], tmp_path / "out2", ImportConfig())
    kept = {Path(r.file).stem: len(r.tracks) for r in summary.results}
    assert kept == {"ZAM_Test-1_1_T-1": 2, "ZAM_Test-1_2_T-1": 0}


def test_input_path_with_dotdot_writes_below_out(synthetic: dict[str, Any], tmp_path: Path) -> None:
    (tmp_path / "src" / "sub").mkdir(parents=True)
    shutil.copy(synthetic["good"], tmp_path / "src" / "f.xml")
    out = tmp_path / "deep" / "out"
    summary = import_commonroad([tmp_path / "src" / "sub" / ".." / "f.xml"], out, ImportConfig())
    written = [Path(t["scenario"]) for r in summary.results for t in r.tracks]
    assert len(written) == 2
    for p in written:
        assert p.resolve().is_relative_to(out.resolve()) and p.is_file()
        assert p.parent.relative_to(out).as_posix() == "src/f"
    assert not (tmp_path / "deep" / "f").exists()


def test_output_names_are_unique_and_stay_below_out(tmp_path: Path) -> None:
    names = output_names([Path("a/x/f.xml"), Path("a/x/f.pb"), Path("g.xml"), Path("b/x/h.xml")])
    assert names[Path("a/x/f.xml")].as_posix() == "x/f_xml"
    assert names[Path("a/x/f.pb")].as_posix() == "x/f_pb"
    assert names[Path("g.xml")].as_posix() == "g" and names[Path("b/x/h.xml")].as_posix() == "x/h"
    with pytest.raises(ValueError, match=r"a/x/f.xml and a/x/f.xml are the same file given twice"):
        output_names([Path("a/x/f.xml"), Path("a/x/f.xml")])
    with pytest.raises(ValueError, match=r"the output folder of f.xml .* would lie outside --out"):
        safe_target(tmp_path / "out", Path("../f"), Path("f.xml"))


def test_imported_drive_plays_back_into_a_buffer(synthetic: dict[str, Any], tmp_path: Path) -> None:
    path = synthetic["dir"] / "100.json"
    core = dse.Scenario.load(str(path))
    assert core.route_lanes == [1, 2, 3]
    scenario = read_scenario(path)
    odo = Odometry.from_csv(synthetic["dir"] / "100.csv")
    config = PlaybackConfig(policies=256, horizon_s=2.0, min_future_s=2.0, cycle_stride=20)
    summary = build_buffer(path, scenario, [odo], tmp_path / "buf", config, 1, progress=False)
    assert summary["cycles"] == 8  # samples 0, 20, ..., 140 have 2 s of future
    buf = Buffer(tmp_path / "buf")
    assert len(buf) == 8
    fields = ["demo_distance", "situation", "situation_hindsight", "status", "time_s"]
    cycles = buf.read(np.arange(len(buf)), fields)
    # The segments' labels come from the kinematics (a turn, no stop); the cycle's own label
    # is the online rule's at its sample.
    assert set(cycles["situation_hindsight"].tolist()) <= {1, 4}
    sample = np.searchsorted(odo.t, np.sort(cycles["time_s"]) - 1e-9)
    online = online_situations(core, odo)[sample]
    order = np.argsort(cycles["time_s"])
    np.testing.assert_array_equal(cycles["situation"][order], online)
    # At the first sample vehicle 102 is 0.5 m ahead of the ego's bumper and 3 m/s slower:
    # every policy runs into its predicted box, so there is no valid policy (and no distance);
    # every later cycle has one.
    status, distance = cycles["status"][order], cycles["demo_distance"][order]
    assert status[0] == int(dse.PlanStatus.NO_VALID_POLICY)
    assert np.isfinite(distance[1:]).all()


def test_cli_import(synthetic: dict[str, Any], tmp_path: Path, capsys: Any) -> None:
    out = tmp_path / "cli"
    code = main(["import", "commonroad", str(synthetic["good"]), "--out", str(out)])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    config = json.loads((out / "import_config.json").read_text())
    assert summary["tracks"] == 2 and config["config"]["min_track_s"] == 5.0
    assert config["command"] == "import commonroad"
    assert '"tracks": 2' in capsys.readouterr().out
    assert (
        main(
            [
                "import",
                "commonroad",
                str(synthetic["good"]),
                "--out",
                str(out),
                "--min-track-s",
                "-1",
            ]
        )
        == 2
    )


# --------------------------------------------------------------------------------------------
# A batch on worker processes, and its resume
# --------------------------------------------------------------------------------------------

TIMINGS = ("seconds", "files_per_s")


def batch_folder(good: Path, root: Path) -> Path:
    """Windows 1-3 of one recording (its vehicles kept once, in the test file 3), a file of
    short tracks only and a junk file: every path of the batch (duplicates, skips)."""
    src = root / "batch"
    src.mkdir()
    for window in (1, 2, 3):
        shutil.copy(good, src / f"ZAM_Test-1_{window}_T-1.xml")
    _short_only_file(src / "ZAM_Test-1_4_T-1.xml")
    (src / "junk.xml").write_text("<html>not CommonRoad</html>\n")
    return src


def import_outputs(out: Path) -> dict[str, Any]:
    """``summary.json`` without its timings and with ``out`` as "OUT", and every file the batch
    wrote (path: bytes)."""
    summary = json.loads((out / "summary.json").read_text().replace(str(out), "OUT"))
    for k in TIMINGS:
        summary.pop(k)
    for sc in summary["scenarios"]:
        sc.pop("seconds")
    files = {
        str(f.relative_to(out)): f.read_bytes()
        for f in sorted(out.rglob("*"))
        if f.is_file() and f.name not in ("summary.json", "import_config.json")
    }
    return {"summary": summary, "files": files}


def test_a_batch_on_worker_processes_is_the_batch_in_one_process(
    synthetic: dict[str, Any], tmp_path: Path
) -> None:
    src = batch_folder(synthetic["good"], tmp_path)
    import_commonroad([src], tmp_path / "one", ImportConfig())
    import_commonroad([src], tmp_path / "two", ImportConfig(), workers=2)
    one, two = import_outputs(tmp_path / "one"), import_outputs(tmp_path / "two")
    assert one["summary"]["tracks"] == 2 and len(one["files"]) == 4
    assert one == two
    assert not (tmp_path / "two" / PROGRESS_DIR).exists()
    with pytest.raises(ValueError, match=r"workers must be >= 0, got -1"):
        import_commonroad([src], tmp_path / "bad", ImportConfig(), workers=-1)


class Spy:
    """``import_file`` counting its calls; with ``kill_at`` k, the batch is killed (an
    interrupt) when it starts its k-th file."""

    def __init__(self, kill_at: int | None = None) -> None:
        self.calls: list[str] = []
        self.kill_at = kill_at

    def __call__(self, path: Any, *args: Any, **kwargs: Any) -> Any:
        if self.kill_at is not None and len(self.calls) + 1 == self.kill_at:
            raise KeyboardInterrupt
        self.calls.append(Path(path).name)
        return import_file(path, *args, **kwargs)


def test_a_killed_import_resumes_from_the_files_it_finished(
    synthetic: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    src = batch_folder(synthetic["good"], tmp_path)
    fresh = tmp_path / "fresh"
    import_commonroad([src], fresh, ImportConfig())
    out = tmp_path / "resumed"

    def killed_then_rerun(config: ImportConfig, damage: Callable[[list[Path]], None]) -> int:
        """Kills a batch at its third file, damages its seals, reruns it: the files imported."""
        monkeypatch.setattr(batch, "import_file", Spy(kill_at=3))
        with pytest.raises(KeyboardInterrupt):
            import_commonroad([src], out, ImportConfig())
        seals = sorted((out / PROGRESS_DIR).glob("*.json"))
        assert len(seals) == 2 and not (out / "summary.json").exists()
        damage(seals)
        spy = Spy()
        monkeypatch.setattr(batch, "import_file", spy)
        import_commonroad([src], out, config)
        assert not (out / PROGRESS_DIR).exists()
        return len(spy.calls)

    # A stray file in the folder of a file the killed run was writing does not survive.
    stray = out / "batch" / "ZAM_Test-1_3_T-1" / "999.json"

    def leave_a_stray(seals: list[Path]) -> None:
        stray.parent.mkdir(parents=True, exist_ok=True)
        stray.write_text("{}")

    assert killed_then_rerun(ImportConfig(), leave_a_stray) == 3  # not the two sealed files
    assert import_outputs(out) == import_outputs(fresh) and not stray.exists()

    # A damaged seal, or one whose files are gone, is not taken: that file is imported again.
    def garble(seals: list[Path]) -> None:
        seals[0].write_text(seals[0].read_text()[:40])
        seals[1].write_text("[]")  # JSON, but not a seal

    def delete_its_files(seals: list[Path]) -> None:
        for rec in json.loads(seals[0].read_text())["result"]["tracks"]:
            Path(rec["odometry"]).unlink()

    for damage, imported in ((garble, 5), (delete_its_files, 4)):
        assert killed_then_rerun(ImportConfig(), damage) == imported, damage.__name__
        assert import_outputs(out) == import_outputs(fresh), damage.__name__
    # Nor a seal made with other options.
    assert killed_then_rerun(ImportConfig(min_track_s=5.5), lambda seals: None) == 5


# --------------------------------------------------------------------------------------------
# The NGSIM files in ../shared/data
# --------------------------------------------------------------------------------------------

REAL_FILES = (
    "lankershim-2/USA_Lanker-2_3_T-1.xml",  # 2018b
    "with-traffic-lights/USA_Peach-4_8_T-1.xml",  # 2020a, with stop lines and lights
    "us101/USA_US101-1_1_T-1.xml",  # 2018b, freeway
)


@pytest.fixture(scope="module")
def real(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("ngsim")
    summary = import_commonroad([DATA / f for f in REAL_FILES], out, ImportConfig())
    return {"out": out, "summary": summary}


@needs_data
def test_real_files_of_both_versions_import(real: dict[str, Any]) -> None:
    results = {Path(r.file).name: r for r in real["summary"].results}
    assert {r.commonroad_version for r in results.values()} == {"2018b", "2020a"}
    assert all(r.tracks for r in results.values())
    peach = results["USA_Peach-4_8_T-1.xml"]
    assert peach.stop_lines > 0 and peach.lights > 0
    with_light = [
        stop
        for track in peach.tracks
        for stop in read_scenario(track["scenario"])["stop_lines"]
        if "light" in stop
    ]
    assert with_light
    for r in results.values():
        for track in r.tracks:
            dse.Scenario.load(track["scenario"])


@needs_data
def test_real_centrelines_lie_inside_their_bounds(real: dict[str, Any]) -> None:
    for r in real["summary"].results:
        sc = read_scenario(r.tracks[0]["scenario"])
        network = read_commonroad(r.file)[0].lanelet_network
        for lane in sc["lanes"]:
            ll = network.find_lanelet_by_id(lane["id"])
            poly = shapely.Polygon(np.vstack([ll.left_vertices, ll.right_vertices[::-1]]))
            pts = np.asarray(lane["centerline"])
            inside = shapely.contains_xy(poly.buffer(0.05), pts[:, 0], pts[:, 1])
            assert inside.all(), (r.file, lane["id"])


@needs_data
def test_real_vehicles_stay_near_their_route(real: dict[str, Any]) -> None:
    offset = ImportConfig().center_offset_m
    medians = []
    for r in real["summary"].results:
        for track in r.tracks:
            sc = read_scenario(track["scenario"])
            odo = Odometry.from_csv(track["odometry"])
            centre = np.c_[odo.x + offset * np.cos(odo.yaw), odo.y + offset * np.sin(odo.yaw)]
            _, d = pl.project_many(route_centerline(sc), centre)
            assert np.median(np.abs(d)) < ImportConfig().max_median_offset_m
            medians.append(float(np.median(np.abs(d))))
            assert set(np.unique(odo.situation)) <= {1, 2, 3, 4}
    assert np.median(medians) < 0.6


@needs_data
def test_real_drive_plays_back_into_a_buffer(real: dict[str, Any], tmp_path: Path) -> None:
    (peach,) = [r for r in real["summary"].results if "Peach" in r.file]
    track = max(peach.tracks, key=lambda t: t["samples"])
    scenario = read_scenario(track["scenario"])
    odo = Odometry.from_csv(track["odometry"])
    config = PlaybackConfig(policies=256, horizon_s=3.0, min_future_s=3.0, cycle_stride=10)
    summary = build_buffer(
        track["scenario"], scenario, [odo], tmp_path / "buf", config, 1, progress=False
    )
    with_future = int(np.count_nonzero(odo.t + 3.0 <= odo.t[-1] + 1e-9))
    assert summary["cycles"] == math.ceil(with_future / 10) > 0
    assert len(Buffer(tmp_path / "buf")) == summary["cycles"]
