"""Tests of the human driver model (dse.sim.driver)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dse.data.odometry import MAX_STEP_M, Odometry, validate_odometry
from dse.data.scenario import light_state, route_centerline, route_lane_starts, route_stop_lines
from dse.sim.course import default_course, generate_course
from dse.sim.course_params import CourseParams
from dse.sim.driver import DriverStyle, HumanVehicle, drive
from dse.util import polyline as pl

FRONT_M = HumanVehicle().front_offset_m


@pytest.fixture(scope="module")
def course() -> dict[str, Any]:
    return default_course()


@pytest.fixture(scope="module")
def drives(course: dict[str, Any]) -> dict[str, Odometry]:
    return {
        "calm": drive(course, DriverStyle.calm(), seed=0),
        "sporty": drive(course, DriverStyle.sporty(), seed=0),
    }


@pytest.fixture(scope="module")
def offsets(course: dict[str, Any], drives: dict[str, Odometry]) -> dict[str, np.ndarray]:
    """Lateral offset of every sample from the route centreline, per style."""
    return {name: _offsets(course, odom)[1] for name, odom in drives.items()}


@pytest.fixture(scope="module")
def short_course() -> dict[str, Any]:
    return generate_course(CourseParams(seed=3, num_pieces=6, min_per_situation=1))


def _straight(
    length_m: float = 200.0,
    width_m: float = 3.5,
    light: dict[str, float] | None = None,
    stop_s_m: float = 120.0,
    objects: list[dict[str, float]] | None = None,
    v0: float = 10.0,
) -> dict[str, Any]:
    """A one-lane straight road along +x with an optional traffic light and objects."""
    n = int(length_m) + 1
    sc: dict[str, Any] = {
        "format": "dse-scenario",
        "version": 1,
        "lanes": [
            {
                "id": 1,
                "centerline": [[float(x), 0.0] for x in np.linspace(0.0, length_m, n)],
                "width_m": width_m,
                "speed_limit_mps": 13.89,
                "successors": [],
                "left": None,
                "right": None,
            }
        ],
        "stop_lines": [],
        "objects": [{"id": i + 1, **o} for i, o in enumerate(objects or [])],
        "route": [1],
        "ego": {"x": 0.0, "y": 0.0, "yaw": 0.0, "v": v0},
        "segments": [{"id": 0, "s_start_m": 0.0, "s_end_m": length_m, "situation": 3}],
    }
    if light is not None:
        sc["stop_lines"].append({"id": 1, "lane": 1, "s_m": stop_s_m, "light": light})
    return sc


def _offsets(scenario: dict[str, Any], odom: Odometry) -> tuple[np.ndarray, np.ndarray]:
    """Route arc length and lateral offset of every sample (global projection, independent of
    the driver's own tracking)."""
    return pl.project_many(route_centerline(scenario), np.column_stack([odom.x, odom.y]))


# ---------------------------------------------------------------------------------------------
# The drive as a whole
# ---------------------------------------------------------------------------------------------


def test_odometry_is_10hz_float64_and_valid(drives: dict[str, Odometry]) -> None:
    for odom in drives.values():
        validate_odometry(odom)
        assert len(odom) > 2000
        np.testing.assert_allclose(np.diff(odom.t), 0.1, atol=1e-9)
        for name in ("t", "x", "y", "yaw", "v", "a", "s"):
            arr = getattr(odom, name)
            assert arr.dtype == np.float64 and arr.shape == (len(odom),)
        assert odom.segment_id.dtype == np.int64 and odom.situation.dtype == np.int64
        assert not odom.x.flags.writeable


def test_drive_covers_the_route_and_stops_at_its_end(
    course: dict[str, Any], drives: dict[str, Odometry]
) -> None:
    length = float(pl.arc_length(route_centerline(course))[-1])
    for name, odom in drives.items():
        style = getattr(DriverStyle, name)()
        assert odom.v[-1] < 0.05
        front_end = odom.s[-1] + FRONT_M
        assert length - style.stop_gap_m - 1.5 <= front_end <= length
        assert np.all(np.diff(odom.s) > -0.05)  # never backwards
        assert set(np.unique(odom.situation)) == {1, 2, 3, 4}


def test_segment_labels_match_the_scenario(
    course: dict[str, Any], drives: dict[str, Odometry]
) -> None:
    segs = {s["id"]: s for s in course["segments"]}
    odom = drives["calm"]
    for sid, sit, s in zip(odom.segment_id, odom.situation, odom.s, strict=True):
        seg = segs[int(sid)]
        assert seg["situation"] == sit
        assert seg["s_start_m"] - 1e-6 <= s <= seg["s_end_m"] + 1e-6


def test_stays_in_lane_on_the_whole_course(
    course: dict[str, Any], drives: dict[str, Odometry], offsets: dict[str, np.ndarray]
) -> None:
    lanes = {lane["id"]: lane for lane in course["lanes"]}
    starts = route_lane_starts(course)
    route = course["route"]
    lane_start = np.array([starts[lid] for lid in route])
    half_width = np.array([0.5 * lanes[lid]["width_m"] for lid in route])
    margin_m = 0.5
    for name, odom in drives.items():
        d = offsets[name]
        idx = np.clip(np.searchsorted(lane_start, odom.s, side="right") - 1, 0, len(route) - 1)
        worst = float(np.max(np.abs(d) - (half_width[idx] - margin_m)))
        assert worst < 0.0, f"{name} leaves its lane by {worst + margin_m:.2f} m"


def test_sporty_cuts_curves_more_than_calm(
    drives: dict[str, Odometry], offsets: dict[str, np.ndarray]
) -> None:
    cut = {}
    for name, odom in drives.items():
        cut[name] = float(np.max(np.abs(offsets[name][odom.situation == 1])))
    assert cut["sporty"] > cut["calm"] + 0.1


def test_never_crosses_a_stop_line_at_red_and_stops_there(
    course: dict[str, Any], drives: dict[str, Odometry]
) -> None:
    for name, odom in drives.items():
        front = odom.s + FRONT_M
        red_stops = 0
        for s_line, stop in route_stop_lines(course):
            state = light_state(stop, odom.t)
            crossing = np.flatnonzero((front[:-1] < s_line) & (front[1:] >= s_line))
            assert len(crossing) == 1, (
                f"{name} crosses stop line {stop['id']} {len(crossing)} times"
            )
            i = int(crossing[0])
            # Red neither at the last sample before the line nor at the first one past it.
            assert state[i] != 2 and state[i + 1] != 2, (name, stop["id"], odom.t[i])
            waiting = (front < s_line) & (front > s_line - 8.0) & (odom.v < 0.1) & (state == 2)
            if waiting.any():
                red_stops += 1
                assert np.all(front[waiting] <= s_line)
        assert red_stops >= 1, f"{name} never stopped at a red light"


def test_respects_its_comfort_limits(drives: dict[str, Odometry]) -> None:
    for name, odom in drives.items():
        style = getattr(DriverStyle, name)()
        a_lat = np.abs(odom.lateral_acceleration())
        assert a_lat.max() <= style.max_lat_accel_mps2 + 0.3, (name, a_lat.max())
        assert odom.a.max() <= style.max_accel_mps2 + 0.05
        assert odom.a.min() >= -style.max_decel_mps2 - 0.05
        # Accelerations from the recorded speeds agree with the recorded `a`.
        dv = np.diff(odom.v) / np.diff(odom.t)
        assert np.max(np.abs(dv)) <= max(style.max_accel_mps2, style.max_decel_mps2) + 0.1
        assert np.max(odom.v) <= style.desired_speed_factor * 50.0 / 3.6 + 1.0


def test_sporty_is_faster_than_calm(drives: dict[str, Odometry]) -> None:
    calm, sporty = drives["calm"], drives["sporty"]
    moving = {k: float(np.mean(o.v[o.v > 1.0])) for k, o in drives.items()}
    assert moving["sporty"] > 1.1 * moving["calm"]
    for situation in (1, 4):
        assert np.mean(sporty.v[sporty.situation == situation]) > np.mean(
            calm.v[calm.situation == situation]
        )
    assert np.mean(sporty.v) > np.mean(calm.v)


def test_same_seed_same_drive_other_seed_similar_drive(short_course: dict[str, Any]) -> None:
    style = DriverStyle.calm()
    a = drive(short_course, style, seed=1)
    b = drive(short_course, style, seed=1)
    c = drive(short_course, style, seed=2)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v)
    n = min(len(a), len(c))
    assert np.max(np.abs(a.x[:n] - c.x[:n])) > 1e-3  # different noise
    assert abs(a.duration_s - c.duration_s) < 0.1 * a.duration_s
    assert abs(np.mean(a.v) - np.mean(c.v)) < 0.1 * np.mean(a.v)
    _, da = _offsets(short_course, a)
    _, dc = _offsets(short_course, c)
    assert abs(np.max(np.abs(da)) - np.max(np.abs(dc))) < 0.3


def test_stops_before_a_red_light_and_goes_on_green() -> None:
    # Red from t = 0 to t = 30 s, then green (cycle 60, green 30, yellow 0, offset 30).
    light = {"cycle_s": 60.0, "offset_s": 30.0, "green_s": 30.0, "yellow_s": 0.0}
    sc = _straight(length_m=250.0, light=light, stop_s_m=100.0)
    for style in (DriverStyle.calm(), DriverStyle.sporty()):
        odom = drive(sc, style, seed=4)
        front = odom.s + FRONT_M
        red = odom.t < 30.0
        assert np.max(front[red]) <= 100.0
        waiting = red & (odom.v < 0.05)
        assert waiting.any()
        assert np.all(front[waiting] >= 100.0 - style.stop_gap_m - 1.5)
        start = odom.t[np.flatnonzero((odom.t > 30.0) & (odom.v > 0.5))[0]]
        assert 30.0 + style.reaction_time_s - 0.05 <= start <= 33.0
        assert odom.v[-1] < 0.05 and front[-1] > 240.0


def test_goes_through_at_yellow_only_when_it_cannot_stop() -> None:
    # Green for the first 6.5 s then 3.5 s yellow: a car at 13 m/s is ~20 m before the line.
    light = {"cycle_s": 100.0, "offset_s": 0.0, "green_s": 6.5, "yellow_s": 3.5}
    sc = _straight(length_m=250.0, light=light, stop_s_m=110.0, v0=13.0)
    odom = drive(sc, DriverStyle.calm(), seed=0)
    front = odom.s + FRONT_M
    i = int(np.flatnonzero((front[:-1] < 110.0) & (front[1:] >= 110.0))[0])
    assert odom.t[i + 1] < 10.0  # crossed during yellow, before red
    # Far from the line at yellow onset, it stops instead.
    sc_far = _straight(length_m=400.0, light=light, stop_s_m=200.0, v0=13.0)
    far = drive(sc_far, DriverStyle.calm(), seed=0, max_time_s=60.0)
    assert np.max(far.s[far.t < 100.0] + FRONT_M) <= 200.0


def test_keeps_distance_to_a_car_in_its_lane_only() -> None:
    car = {"x": 120.0, "y": 0.3, "yaw": 0.0, "length_m": 4.5, "width_m": 1.8}
    blocked = drive(_straight(objects=[car]), DriverStyle.calm(), seed=0, max_time_s=40.0)
    rear_of_car = 120.0 - 2.25
    assert np.max(blocked.s + FRONT_M) <= rear_of_car - 0.5
    assert blocked.v[-1] < 0.05
    beside = dict(car, y=-(1.75 + 0.25 + 0.9))
    free = drive(_straight(objects=[beside]), DriverStyle.calm(), seed=0)
    clear = drive(_straight(), DriverStyle.calm(), seed=0)
    assert np.array_equal(free.x, clear.x)


def test_drive_rejects_bad_input(short_course: dict[str, Any]) -> None:
    with pytest.raises(ValueError, match=r"drive\(\): seed"):
        drive(short_course, DriverStyle.calm(), seed=-1)
    with pytest.raises(ValueError, match=r"drive\(\): dt_s"):
        drive(short_course, DriverStyle.calm(), seed=0, dt_s=0.0)
    with pytest.raises(ValueError, match=r"drive\(\): max_time_s"):
        drive(short_course, DriverStyle.calm(), seed=0, max_time_s=-5.0)
    with pytest.raises(ValueError, match=r"drive\(\): style"):
        drive(short_course, "calm", seed=0)  # type: ignore[arg-type]
    bad = dict(short_course, ego={"x": 0.0, "y": 0.0, "yaw": 0.0, "v": -1.0})
    with pytest.raises(ValueError, match=r"drive\(\): ego\.v must be >= 0"):
        drive(bad, DriverStyle.calm(), seed=0)


def test_max_time_truncates_the_drive(short_course: dict[str, Any]) -> None:
    odom = drive(short_course, DriverStyle.sporty(), seed=0, max_time_s=20.0)
    assert odom.t[-1] == pytest.approx(20.0)
    assert len(odom) == 201


# ---------------------------------------------------------------------------------------------
# Styles
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("desired_speed_factor", 0.0),
        ("desired_speed_factor", 2.0),
        ("max_accel_mps2", -1.0),
        ("max_decel_mps2", 1.0),  # below comfort_decel_mps2
        ("max_lat_accel_mps2", float("inf")),
        ("preview_time_s", 0.0),
        ("curve_cut_m", 2.0),
        ("reaction_time_s", -0.1),
        ("steer_noise_rad", float("nan")),
        ("name", ""),
    ],
)
def test_bad_styles_raise_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=rf"DriverStyle: {field} must"):
        DriverStyle(**{field: value})  # type: ignore[arg-type]


def test_styles_differ_as_named() -> None:
    calm, sporty = DriverStyle.calm(), DriverStyle.sporty()
    assert sporty.desired_speed_factor > calm.desired_speed_factor
    assert sporty.max_lat_accel_mps2 > calm.max_lat_accel_mps2
    assert sporty.reaction_time_s < calm.reaction_time_s
    with pytest.raises(ValueError, match="HumanVehicle: wheelbase_m"):
        HumanVehicle(wheelbase_m=0.0)


# ---------------------------------------------------------------------------------------------
# Odometry I/O and validation
# ---------------------------------------------------------------------------------------------


def _odom(n: int = 20, **override: Any) -> Odometry:
    t = np.arange(n) * 0.1
    fields: dict[str, Any] = {
        "t": t,
        "x": 8.0 * t,
        "y": np.zeros(n),
        "yaw": np.zeros(n),
        "v": np.full(n, 8.0),
        "a": np.zeros(n),
        "s": 8.0 * t,
        "segment_id": np.zeros(n, dtype=np.int64),
        "situation": np.full(n, 4, dtype=np.int64),
    }
    fields.update(override)
    return Odometry(**fields)


def test_csv_round_trip(tmp_path: Path, short_course: dict[str, Any]) -> None:
    odom = drive(short_course, DriverStyle.calm(), seed=0, max_time_s=30.0)
    path = odom.to_csv(tmp_path / "drive.csv")
    assert path.read_text().splitlines()[0] == "t,x,y,yaw,v,a,s,segment_id,situation"
    back = Odometry.from_csv(path)
    for name in ("t", "x", "y", "yaw", "v", "a", "s", "segment_id", "situation"):
        assert np.array_equal(getattr(back, name), getattr(odom, name)), name


def test_from_csv_rejects_bad_files(tmp_path: Path) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("t,x,y,yaw,v,a,s\n0,0,0,0,1,0,0\n0.1,0.1,0,0,1,zero,0.1\n")
    with pytest.raises(ValueError, match=r"bad\.csv\): line 3 column a must be a number"):
        Odometry.from_csv(path)
    path.write_text("t,x,y\n0,0,0\n")
    with pytest.raises(ValueError, match=r"header must name columns"):
        Odometry.from_csv(path)
    path.write_text("t,x,y,yaw,v,a,s\n0,0,0,0,1,0,0\n0,0.1,0,0,1,0,0.1\n")
    with pytest.raises(ValueError, match=r"t must increase strictly, t\[1\]"):
        Odometry.from_csv(path)


def test_validate_odometry_accepts_a_good_one() -> None:
    validate_odometry(_odom())


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"t": np.array([0.0, 0.1, 0.2, 0.2, 0.4])}, r"t must increase strictly, t\[3\] = 0\.2"),
        ({"t": np.array([0.0, 0.1, 0.05, 0.3, 0.4])}, r"t\[2\] = 0\.05"),
        ({"x": np.array([0.0, 0.8, np.nan, 2.4, 3.2])}, r"x\[2\] must be finite, got nan"),
        ({"v": np.array([8.0, 8.0, 8.0, np.inf, 8.0])}, r"v\[3\] must be finite, got inf"),
        ({"yaw": np.array([0.0, 0.0, 0.0, 0.0, -np.inf])}, r"yaw\[4\] must be finite"),
        (
            {"x": np.array([0.0, 0.8, 1.6, 12.0, 12.8])},
            r"position jumps 10\.400 m from sample 2 to sample 3",
        ),
        ({"v": np.array([8.0, 8.0, -0.5, 8.0, 8.0])}, r"v\[2\] must be >= 0, got -0\.5"),
        (
            {"x": 1e7 + np.arange(5) * 0.8},
            r"\(x, y\)\[0\] = \(10000000\.0, 0\.0\) must lie within 100000 m of the origin",
        ),
    ],
)
def test_validate_odometry_names_index_and_value(override: dict[str, Any], message: str) -> None:
    n = 5
    base = {"t": np.arange(n) * 0.1, "x": np.arange(n) * 0.8}
    base.update(override)
    odom = _odom(n, **base)
    with pytest.raises(ValueError, match=message):
        validate_odometry(odom)


def test_odometry_checks_shapes() -> None:
    with pytest.raises(ValueError, match=r"Odometry: y must have the length of t \(20\), got 3"):
        _odom(20, y=np.zeros(3))
    with pytest.raises(ValueError, match=r"Odometry: x must be 1-D"):
        _odom(4, x=np.zeros((4, 2)))
    with pytest.raises(ValueError, match="at least one sample"):
        validate_odometry(_odom(0))
    with pytest.raises(ValueError, match="expected an Odometry"):
        validate_odometry({"t": [0.0]})  # type: ignore[arg-type]


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(min_value=2, max_value=60),
    data=st.data(),
)
def test_validate_odometry_finds_the_first_bad_sample(n: int, data: st.DataObject) -> None:
    """A NaN, a time step back or a jump inserted at a random index is reported at that index."""
    i = data.draw(st.integers(min_value=1, max_value=n - 1))
    kind = data.draw(st.sampled_from(["nan", "time", "jump"]))
    t = np.arange(n) * 0.1
    x = np.cumsum(np.full(n, 0.5)) - 0.5
    if kind == "nan":
        x[i] = np.nan
        message = rf"x\[{i}\] must be finite"
    elif kind == "time":
        t[i] = t[i - 1]
        message = rf"t\[{i}\] = "
    else:
        x[i:] += MAX_STEP_M + 1.0
        message = rf"from sample {i - 1} to sample {i}"
    odom = _odom(n, t=t, x=x, s=np.zeros(n))
    with pytest.raises(ValueError, match=message):
        validate_odometry(odom)


def test_lateral_acceleration_of_a_circle() -> None:
    """v * yaw_rate on a circle of radius 20 m at 10 m/s is v^2 / r = 5 m/s^2."""
    t = np.arange(50) * 0.1
    yaw = (10.0 / 20.0) * t
    odom = _odom(
        50, t=t, x=20.0 * np.sin(yaw), y=20.0 * (1 - np.cos(yaw)), yaw=yaw, v=np.full(50, 10.0)
    )
    np.testing.assert_allclose(odom.lateral_acceleration(), 5.0, rtol=1e-6)
    assert math.isclose(odom.duration_s, 4.9)
