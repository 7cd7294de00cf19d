"""Tests of the procedural scenario suite (dse.sim.course)."""

from __future__ import annotations

import copy
import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dse.data.scenario import (
    light_state,
    light_state_at,
    read_scenario,
    route_centerline,
    route_lane_starts,
    route_stop_lines,
    validate_scenario,
    write_scenario,
)
from dse.sim.course import default_course, generate_course
from dse.sim.course_params import CURB_MARGIN_M, PARKING_STRIP_M, CourseParams
from dse.util import polyline as pl
from dse.viz.course import plot_course


@pytest.fixture(scope="module")
def course() -> dict[str, Any]:
    return default_course()


def _lanes(scenario: dict[str, Any]) -> dict[int, dict[str, Any]]:
    return {lane["id"]: lane for lane in scenario["lanes"]}


def _route_length(scenario: dict[str, Any]) -> float:
    return float(pl.arc_length(route_centerline(scenario))[-1])


# ---------------------------------------------------------------------------------------------
# The default course
# ---------------------------------------------------------------------------------------------


def test_default_course_is_valid_and_sized_for_a_few_thousand_cycles(
    course: dict[str, Any],
) -> None:
    validate_scenario(course)
    assert course["format"] == "dse-scenario"
    assert course["version"] == 2
    length = _route_length(course)
    assert 1500.0 <= length <= 3000.0
    assert course["ego"]["v"] >= 0.0
    start = course["lanes"][0]["centerline"][0]
    assert (course["ego"]["x"], course["ego"]["y"]) == (start[0], start[1])


def test_every_situation_present_and_segments_tile_the_route(course: dict[str, Any]) -> None:
    segs = course["segments"]
    counts = {k: sum(1 for s in segs if s["situation"] == k) for k in (1, 2, 3, 4)}
    assert all(c >= CourseParams().min_per_situation for c in counts.values()), counts
    assert segs[0]["s_start_m"] == 0.0
    for a, b in itertools.pairwise(segs):
        assert b["s_start_m"] == pytest.approx(a["s_end_m"], abs=1e-3)
    assert segs[-1]["s_end_m"] == pytest.approx(_route_length(course), abs=1e-2)
    assert len({s["id"] for s in segs}) == len(segs)


def test_segments_match_their_situation(course: dict[str, Any]) -> None:
    """Sharp-turn segments turn tightly, light segments hold a stop line, turns at lights
    change heading by about 90 deg, straight crossings keep it."""
    pts = route_centerline(course)
    s_cum = pl.arc_length(pts)
    kappa = np.abs(pl.curvature(pts))
    heads = np.unwrap(pl.headings(pts))
    stop_s = np.array([s for s, _ in route_stop_lines(course)])
    for seg in course["segments"]:
        inside = (s_cum > seg["s_start_m"] + 0.5) & (s_cum < seg["s_end_m"] - 0.5)
        h = heads[np.flatnonzero(inside[:-1])]
        turn = abs(h[-1] - h[0])
        n_stops = int(np.sum((stop_s > seg["s_start_m"]) & (stop_s < seg["s_end_m"])))
        if seg["situation"] == 1:
            assert kappa[inside].max() >= 1.0 / 25.5
            assert n_stops == 0
        elif seg["situation"] == 2:
            assert n_stops == 1
            assert turn == pytest.approx(math.pi / 2, abs=0.02)
        elif seg["situation"] == 3:
            assert n_stops == 1
            assert turn < 0.01
        else:
            assert n_stops == 0
            assert kappa[inside].max() <= 1.0 / 79.0


def test_parameters_are_respected_by_the_geometry(course: dict[str, Any]) -> None:
    p = CourseParams()
    pts = route_centerline(course)
    s_cum = pl.arc_length(pts)
    kappa = np.abs(pl.curvature(pts))
    radii = []
    for seg in course["segments"]:
        if seg["situation"] == 1:
            inside = (s_cum > seg["s_start_m"]) & (s_cum < seg["s_end_m"])
            radii.append(1.0 / kappa[inside].max())
    assert min(radii) >= p.sharp_radius_m[0] * 0.99
    assert max(radii) <= p.sharp_radius_m[1] * 1.01
    for lane in course["lanes"]:
        assert p.lane_width_m[0] - 1e-9 <= lane["width_m"] <= p.lane_width_m[1] + 1e-9
        kph = lane["speed_limit_mps"] * 3.6
        assert p.speed_limit_kph[0] - 1e-3 <= kph <= p.speed_limit_kph[1] + 1e-3
    widths = {lane["width_m"] for lane in course["lanes"]}
    assert len(widths) > 1  # the width varies between stretches
    has_left = [
        lane["left"] is not None for lane in course["lanes"] if lane["id"] in course["route"]
    ]
    assert any(has_left) and not all(has_left)  # 1 and 2 lanes per direction both occur


def test_lanes_chain_along_the_route_and_join_geometrically(course: dict[str, Any]) -> None:
    lanes = _lanes(course)
    route = course["route"]
    assert len(set(route)) == len(route)
    for a, b in itertools.pairwise(route):
        assert lanes[a]["successors"] == [b]
    assert lanes[route[-1]]["successors"] == []
    for lane in course["lanes"]:
        pts = np.asarray(lane["centerline"])
        steps = np.hypot(*np.diff(pts, axis=0).T)
        assert steps.min() > 0.05
        assert steps.max() <= 1.1
        for succ in lane["successors"]:
            nxt = np.asarray(lanes[succ]["centerline"][0])
            assert np.hypot(*(nxt - pts[-1])) < 1e-3, (lane["id"], succ)
        for side, back in (("left", "right"), ("right", "left")):
            if lane[side] is not None:
                assert lanes[lane[side]][back] == lane["id"]


def test_tight_arcs_are_sampled_more_densely(course: dict[str, Any]) -> None:
    pts = route_centerline(course)
    kappa = np.abs(pl.curvature(pts))
    steps = np.hypot(*np.diff(pts, axis=0).T)
    tight = kappa[1:] > 1.0 / 12.0
    assert tight.any()
    assert steps[tight].max() < 0.7
    assert np.median(steps[kappa[1:] < 1e-4]) > 0.9


def test_route_lane_is_bounded_by_curbs_on_both_sides(course: dict[str, Any]) -> None:
    curbs = np.concatenate([np.asarray(b["points"]) for b in course["boundaries"]])
    lanes = _lanes(course)
    starts = route_lane_starts(course)
    route_pts = route_centerline(course)
    s_cum = pl.arc_length(route_pts)
    # No curb comes into the route lane anywhere.
    s_c, d = pl.project_many(route_pts, curbs)
    for lid in course["route"]:
        lane = lanes[lid]
        s0 = starts[lid]
        s1 = s0 + pl.arc_length(np.asarray(lane["centerline"]))[-1]
        near = (s_c > s0) & (s_c < s1)
        assert np.abs(d[near]).min() >= 0.5 * lane["width_m"] + CURB_MARGIN_M - 0.01
    # On lane-following pieces there is a curb left and right of every point.
    for seg in course["segments"]:
        if seg["situation"] != 4:
            continue
        for s in np.arange(seg["s_start_m"] + 2.0, seg["s_end_m"] - 2.0, 10.0):
            x, y, h = pl.interpolate(route_pts, s_cum, float(s))
            rel = curbs - np.array([x, y])
            along = rel @ np.array([math.cos(h), math.sin(h)])
            lateral = rel @ np.array([-math.sin(h), math.cos(h)])
            band = np.abs(along) < 1.5
            assert np.any(band & (lateral > 0.0) & (lateral < 20.0)), s
            assert np.any(band & (lateral < 0.0) & (lateral > -(2.0 + PARKING_STRIP_M + 2.0))), s


def test_parked_cars_stand_beside_the_route_lane_at_the_curb(course: dict[str, Any]) -> None:
    assert len(course["objects"]) >= 3
    route_pts = route_centerline(course)
    width = min(lane["width_m"] for lane in course["lanes"])
    for ob in course["objects"]:
        c, s = math.cos(ob["yaw"]), math.sin(ob["yaw"])
        hl, hw = 0.5 * ob["length_m"], 0.5 * ob["width_m"]
        corners = np.array(
            [
                (ob["x"] + c * dx - s * dy, ob["y"] + s * dx + c * dy)
                for dx, dy in ((hl, -hw), (hl, hw), (-hl, hw), (-hl, -hw))
            ]
        )
        _, d = pl.project_many(route_pts, corners)
        assert np.all(d < 0.0)  # right of the route (right-hand traffic)
        assert np.abs(d).min() >= 0.5 * width + 0.1  # not in the lane
        assert np.abs(d).max() <= 0.5 * 3.75 + PARKING_STRIP_M  # inside the parking strip


def test_lights_are_on_route_lanes_and_some_meet_a_nominal_car_at_red(
    course: dict[str, Any],
) -> None:
    lanes = _lanes(course)
    stops = route_stop_lines(course)
    assert len(stops) == sum(1 for s in course["segments"] if s["situation"] in (2, 3))
    for _, stop in stops:
        assert stop["lane"] in course["route"]
        light = stop["light"]
        assert light["green_s"] + light["yellow_s"] < light["cycle_s"]
        assert 3.0 <= light["yellow_s"] <= 4.0
        assert 0.0 < stop["s_m"] < pl.arc_length(np.asarray(lanes[stop["lane"]]["centerline"]))[-1]
    # The schedule has red phases (state 2) and is periodic.
    light0 = stops[0][1]
    t = np.linspace(0.0, 200.0, 2001)
    states = light_state(light0, t)
    assert set(np.unique(states)) == {0, 1, 2}
    assert np.array_equal(states, light_state(light0, t + light0["light"]["cycle_s"]))
    assert all(
        light_state_at(light0, float(ti)) == si
        for ti, si in zip(t[::50], states[::50], strict=True)
    )


def test_light_state_follows_the_schema() -> None:
    stop = {"light": {"cycle_s": 60.0, "offset_s": 10.0, "green_s": 30.0, "yellow_s": 3.0}}
    # t + offset mod cycle: green in [0, 30), yellow in [30, 33), red in [33, 60).
    assert light_state_at(stop, 0.0) == 0
    assert light_state_at(stop, 19.99) == 0
    assert light_state_at(stop, 20.0) == 1
    assert light_state_at(stop, 23.0) == 2
    assert light_state_at(stop, 49.99) == 2
    assert light_state_at(stop, 50.0) == 0
    assert light_state_at({"light": None}, 5.0) == 0
    assert list(light_state(stop, np.array([0.0, 20.0, 23.0]))) == [0, 1, 2]


# ---------------------------------------------------------------------------------------------
# Reproducibility, parameters, I/O
# ---------------------------------------------------------------------------------------------


def test_generation_is_reproducible_for_a_seed_and_differs_for_another() -> None:
    p = CourseParams(seed=11, num_pieces=12)
    a = json.dumps(generate_course(p))
    b = json.dumps(generate_course(CourseParams(seed=11, num_pieces=12)))
    c = json.dumps(generate_course(CourseParams(seed=12, num_pieces=12)))
    assert a == b
    assert a != c
    assert json.dumps(default_course()) == json.dumps(default_course())


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(min_value=0, max_value=2**31 - 1))
def test_any_seed_gives_a_valid_connected_course(seed: int) -> None:
    sc = generate_course(CourseParams(seed=seed, num_pieces=10))
    validate_scenario(sc)
    assert {s["situation"] for s in sc["segments"]} == {1, 2, 3, 4}
    lanes = _lanes(sc)
    for a, b in itertools.pairwise(sc["route"]):
        end = np.asarray(lanes[a]["centerline"][-1])
        assert np.hypot(*(np.asarray(lanes[b]["centerline"][0]) - end)) < 1e-3


def test_num_pieces_and_ranges_are_honoured() -> None:
    p = CourseParams(
        seed=5,
        num_pieces=14,
        lanes_per_direction=(2, 2),
        lane_width_m=(3.5, 3.5),
        speed_limit_kph=(50.0, 50.0),
        sharp_radius_m=(15.0, 20.0),
    )
    sc = generate_course(p)
    assert len(sc["segments"]) == 14
    assert len(sc["route"]) == 14
    for lid in sc["route"]:
        lane = _lanes(sc)[lid]
        assert lane["width_m"] == pytest.approx(3.5)
        assert lane["speed_limit_mps"] == pytest.approx(50.0 / 3.6, abs=1e-3)
        assert lane["left"] is not None  # two lanes per direction everywhere
    pts = route_centerline(sc)
    s_cum = pl.arc_length(pts)
    kappa = np.abs(pl.curvature(pts))
    for seg in sc["segments"]:
        if seg["situation"] == 1:
            inside = (s_cum > seg["s_start_m"]) & (s_cum < seg["s_end_m"])
            assert 15.0 * 0.99 <= 1.0 / kappa[inside].max() <= 20.0 * 1.01


def test_json_round_trip(tmp_path: Path, course: dict[str, Any]) -> None:
    path = write_scenario(course, tmp_path / "course.json")
    back = read_scenario(path)
    assert back == course
    assert json.loads(path.read_text()) == course


def test_plot_course_writes_a_png(tmp_path: Path, course: dict[str, Any]) -> None:
    pytest.importorskip("matplotlib")

    class Path2:
        x = np.asarray(route_centerline(course))[:, 0]
        y = np.asarray(route_centerline(course))[:, 1]

    out = plot_course(course, tmp_path / "course.png", odometry=Path2())
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 20_000


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("seed", -1),
        ("seed", 1.5),
        ("target_length_m", 0.0),
        ("target_length_m", float("nan")),
        ("num_pieces", 3),
        ("sharp_radius_m", (25.0, 8.0)),
        ("sharp_radius_m", (1.0, 8.0)),
        ("lane_width_m", (3.0, 9.0)),
        ("lanes_per_direction", (1, 3)),
        ("lanes_per_direction", (1.0, 2.0)),
        ("speed_limit_kph", (30.0, 90.0)),
        ("parking_probability", 1.5),
        ("parked_cars_per_100m", -1.0),
        ("red_arrival_probability", -0.1),
        ("light_cycle_s", (5.0, 60.0)),
        ("green_fraction", (0.5, 0.95)),
        ("initial_speed_mps", -1.0),
        ("situation_weights", (0.0, 0.0, 0.0, 0.0)),
        ("situation_weights", (1.0, 1.0, 1.0)),
        ("min_per_situation", 0),
        ("name", 3),
    ],
)
def test_bad_params_raise_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=rf"CourseParams: {field} must be .*got"):
        CourseParams(**{field: value})  # type: ignore[arg-type]


def test_generate_course_rejects_non_params() -> None:
    with pytest.raises(ValueError, match="CourseParams"):
        generate_course({"seed": 1})  # type: ignore[arg-type]


def _mutations() -> list[tuple[str, Any, str]]:
    """(description, mutator, expected message fragment)."""

    def set_(path: list[Any], value: Any) -> Any:
        def f(sc: dict[str, Any]) -> None:
            obj: Any = sc
            for key in path[:-1]:
                obj = obj[key]
            obj[path[-1]] = value

        return f

    def delete(path: list[Any]) -> Any:
        def f(sc: dict[str, Any]) -> None:
            obj: Any = sc
            for key in path[:-1]:
                obj = obj[key]
            del obj[path[-1]]

        return f

    def dup_point(sc: dict[str, Any]) -> None:
        c = sc["lanes"][1]["centerline"]
        c.insert(3, list(c[2]))

    def dup_lane_id(sc: dict[str, Any]) -> None:
        sc["lanes"][2]["id"] = sc["lanes"][1]["id"]

    def bad_route(sc: dict[str, Any]) -> None:
        sc["route"] = [sc["route"][0], sc["route"][2]]

    def users(sc: dict[str, Any]) -> None:
        sc["road_users"] = [
            {
                "id": 1,
                "length_m": 4.5,
                "width_m": 1.8,
                "trajectory": [[0.0, 0, 0, 0, 1.0], [0.0, 1, 0, 0, 1.0]],
            }
        ]

    return [
        ("format", set_(["format"], "other"), r"format must be \"dse-scenario\""),
        ("version", set_(["version"], 3), r"version must be in \[1, 2\] .*got 3"),
        ("missing route", delete(["route"]), r"route is missing"),
        ("no lanes", set_(["lanes"], []), r"lanes must hold at least one lane"),
        (
            "width",
            set_(["lanes", 0, "width_m"], -1.0),
            r"lanes\[0\]\.width_m must be positive, got -1",
        ),
        (
            "limit",
            set_(["lanes", 0, "speed_limit_mps"], "fast"),
            r"lanes\[0\]\.speed_limit_mps must be a number",
        ),
        (
            "nan",
            set_(["lanes", 0, "centerline", 1, 0], float("nan")),
            r"lanes\[0\]\.centerline\[1\]\[0\] must be finite",
        ),
        (
            "one point",
            set_(["lanes", 0, "centerline"], [[0.0, 0.0]]),
            r"lanes\[0\]\.centerline must hold at least 2 points",
        ),
        ("dup point", dup_point, r"lanes\[1\]\.centerline\[3\] must differ from point 2"),
        ("dup id", dup_lane_id, r"lanes\[2\]\.id must be unique"),
        (
            "successor",
            set_(["lanes", 0, "successors"], [99999]),
            r"lanes\[0\]\.successors\[0\] must be a known lane id, got 99999",
        ),
        ("left", set_(["lanes", 0, "left"], 424242), r"lanes\[0\]\.left must be a known lane id"),
        ("route chain", bad_route, r"route\[1\] must be a successor of lane"),
        (
            "stop lane",
            set_(["stop_lines", 0, "lane"], 99999),
            r"stop_lines\[0\]\.lane must be a known lane id",
        ),
        ("stop s", set_(["stop_lines", 0, "s_m"], 1e6), r"stop_lines\[0\]\.s_m must be in"),
        (
            "green",
            set_(["stop_lines", 0, "light", "green_s"], 1000.0),
            r"stop_lines\[0\]\.light\.green_s must be in",
        ),
        (
            "cycle",
            set_(["stop_lines", 0, "light", "cycle_s"], 0.0),
            r"stop_lines\[0\]\.light\.cycle_s must be positive",
        ),
        (
            "object",
            set_(["objects", 0, "length_m"], 0.0),
            r"objects\[0\]\.length_m must be positive",
        ),
        (
            "boundary",
            set_(["boundaries", 0, "points"], []),
            r"boundaries\[0\]\.points must hold at least 2",
        ),
        ("ego v", set_(["ego", "v"], -2.0), r"ego\.v must be >= 0, got -2"),
        ("ego x", delete(["ego", "x"]), r"ego\.x is missing"),
        (
            "situation",
            set_(["segments", 0, "situation"], 5),
            r"segments\[0\]\.situation must be in 1\.\.4, got 5",
        ),
        (
            "segment range",
            set_(["segments", 0, "s_end_m"], -1.0),
            r"segments\[0\]\.s_end_m must exceed s_start_m",
        ),
        ("bool id", set_(["lanes", 0, "id"], True), r"lanes\[0\]\.id must be an integer"),
        ("users", users, r"road_users\[0\]\.trajectory\[1\]\[0\] time must increase strictly"),
        (
            "doubles back",
            set_(["lanes", 0, "centerline"], [[0.0, 0.0], [100.0, 0.0], [20.0, 0.0]]),
            r"lanes\[0\]\.centerline\[2\] \(s = 180\.0 m\) lies 0\.00 m from s = 20\.0 m, within "
            r"the lane width .* doubles back or loops",
        ),
        (
            "far lane",
            set_(["lanes", 0, "centerline", 0], [2e5, 0.0]),
            r"lanes\[0\]\.centerline\[0\] must lie within 100000 m of the origin .*recentre",
        ),
        ("far ego", set_(["ego", "x"], 1e7), r"ego \(x, y\) must lie within 100000 m"),
        ("far object", set_(["objects", 0, "y"], -3e5), r"objects\[0\] \(x, y\) must lie within"),
    ]


@pytest.mark.parametrize(
    ("what", "mutate", "message"), _mutations(), ids=[m[0] for m in _mutations()]
)
def test_malformed_scenarios_raise_naming_the_field(
    course: dict[str, Any], what: str, mutate: Any, message: str
) -> None:
    bad = copy.deepcopy(course)
    mutate(bad)
    with pytest.raises(ValueError, match=message):
        validate_scenario(bad)


def test_read_scenario_names_the_file(tmp_path: Path, course: dict[str, Any]) -> None:
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(ValueError, match=r"read_scenario\(.*broken\.json\): malformed JSON"):
        read_scenario(broken)
    bad = copy.deepcopy(course)
    bad["lanes"][3]["width_m"] = 0
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    with pytest.raises(
        ValueError, match=r"bad\.json\): lanes\[3\]\.width_m must be positive, got 0"
    ):
        read_scenario(path)
    with pytest.raises(ValueError, match="cannot read"):
        read_scenario(tmp_path / "missing.json")
    with pytest.raises(ValueError, match=r"write_scenario\(\): lanes\[3\]\.width_m"):
        write_scenario(bad, tmp_path / "out.json")
    assert not (tmp_path / "out.json").exists()
