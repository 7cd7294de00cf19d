"""Tests of the pictures of closed-loop drives among recorded traffic (dse.viz.traffic_loop)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from dse import _core
from dse.data.scenario import ScenarioDoc
from dse.data.trajectory import Drive
from dse.viz.traffic_loop import (
    _ego_track,
    animate_traffic_drive,
    plot_traffic_drive,
    road_user_boxes_at,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _scenario() -> ScenarioDoc:
    """Two lanes along x (0..120 m) with curbs, and two road users: a car driving along the
    right lane for t in [0, 10] s, and a crossing pedestrian-sized box facing +y recorded only
    for t in [4, 6] s."""
    car = [[0.1 * k, 20.0 + 1.0 * k, 0.0, 0.0, 10.0] for k in range(101)]
    crossing = [[4.0, 60.0, -2.0, math.pi / 2, 1.0], [6.0, 60.0, 2.0, math.pi / 2, 1.0]]
    return {
        "format": "dse-scenario",
        "version": 1,
        "name": "two-lanes-two-users",
        "lanes": [
            {
                "id": 1,
                "centerline": [[0.0, 0.0], [60.0, 0.0], [120.0, 0.0]],
                "width_m": 3.5,
                "speed_limit_mps": 13.89,
                "successors": [],
                "left": 2,
                "right": None,
            },
            {
                "id": 2,
                "centerline": [[0.0, 3.5], [60.0, 3.5], [120.0, 3.5]],
                "width_m": 3.5,
                "speed_limit_mps": 13.89,
                "successors": [],
                "left": None,
                "right": 1,
            },
        ],
        "boundaries": [
            {"id": 1, "points": [[0.0, -1.75], [120.0, -1.75]]},
            {"id": 2, "points": [[0.0, 5.25], [120.0, 5.25]]},
        ],
        "road_users": [
            {"id": 7, "type": "car", "length_m": 4.0, "width_m": 2.0, "trajectory": car},
            {
                "id": 8,
                "type": "pedestrian",
                "length_m": 1.0,
                "width_m": 0.6,
                "trajectory": crossing,
            },
        ],
        "route": [1],
        "ego": {"x": 0.0, "y": 0.0, "yaw": 0.0, "v": 10.0},
    }


def _drive(n: int, y_m: float = 0.0, dt_s: float = 0.1) -> Drive:
    """A straight drive along x at 10 m/s, n cycles of ``dt_s`` from t = 0, rear axle at y_m."""
    t = dt_s * np.arange(n)
    zeros = np.zeros(n)
    return Drive(t=t, x=10.0 * t, y=zeros + y_m, yaw=zeros, v=zeros + 10.0, a=zeros, steer=zeros)


@pytest.fixture
def scenario() -> ScenarioDoc:
    return _scenario()


# ---------------------------------------------------------------------------------------------
# The road users' boxes
# ---------------------------------------------------------------------------------------------


def test_a_rotated_box_has_the_corners_worked_out_by_hand(scenario: ScenarioDoc) -> None:
    """The crossing box at t = 5 s: centre (60, 0), yaw pi/2, 1 m x 0.6 m; counter-clockwise
    from the front right, (+-0.5 along, +-0.3 across) rotated by 90 deg."""
    boxes = road_user_boxes_at(scenario, 5.0)
    assert boxes.shape == (2, 4, 2)
    expected = [[60.3, 0.5], [59.7, 0.5], [59.7, -0.5], [60.3, -0.5]]
    np.testing.assert_allclose(boxes[1], expected, atol=1e-12)
    # The car at t = 5 s: centre (70, 0), heading +x, 4 m x 2 m.
    np.testing.assert_allclose(boxes[0], [[72, -1], [72, 1], [68, 1], [68, -1]], atol=1e-9)


@pytest.mark.parametrize(
    ("time_s", "count"),
    [(0.0, 1), (3.99, 1), (4.0, 2), (6.0, 2), (6.01, 1), (10.0, 1), (10.01, 0), (-0.5, 0)],
)
def test_a_road_user_is_drawn_only_between_its_first_and_last_sample(
    scenario: ScenarioDoc, time_s: float, count: int
) -> None:
    boxes = road_user_boxes_at(scenario, time_s)
    assert boxes.shape == (count, 4, 2)


def test_the_yaw_interpolates_the_short_way_across_pi(scenario: ScenarioDoc) -> None:
    """Heading 3.1 rad then -3.1 rad (0.08 rad apart across pi): halfway, the box faces -x (not
    +x, the long way round), so its front corners lie at x < the centre."""
    scenario["road_users"] = [
        {
            "id": 1,
            "length_m": 4.0,
            "width_m": 2.0,
            "trajectory": [[0.0, 0.0, 0.0, 3.1, 1.0], [1.0, 0.0, 0.0, -3.1, 1.0]],
        }
    ]
    (box,) = road_user_boxes_at(scenario, 0.5)
    np.testing.assert_allclose(box[:2, 0], [-2.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(box[2:, 0], [2.0, 2.0], atol=1e-12)


def test_the_ego_box_sits_half_a_wheelbase_ahead_of_the_rear_axle() -> None:
    """A drive's (x, y) is the rear axle: heading +y from (10, 5), the planner's 4.5 m x 1.8 m
    box with a 2.7 m wheelbase is centred at (10, 6.35)."""
    vehicle = _core.PlannerParams().vehicle
    assert (vehicle.length_m, vehicle.width_m, vehicle.wheelbase_m) == (4.5, 1.8, 2.7)
    one = np.ones(1)
    drive = Drive(t=0 * one, x=10 * one, y=5 * one, yaw=one * math.pi / 2, v=one, a=one, steer=one)
    box = _ego_track(drive, vehicle).box_at(0.0)
    np.testing.assert_allclose(box.mean(axis=0), [10.0, 6.35], atol=1e-12)
    np.testing.assert_allclose(box[0], [10.9, 6.35 + 2.25], atol=1e-12)


# ---------------------------------------------------------------------------------------------
# The picture and the animation
# ---------------------------------------------------------------------------------------------


def test_the_picture_is_a_png(tmp_path: Path, scenario: ScenarioDoc) -> None:
    human = _drive(60)
    out = plot_traffic_drive(
        scenario,
        human,
        {"pidirl": _drive(60, y_m=1.0), "baseline": _drive(40, y_m=-1.0)},
        tmp_path / "drive.png",
        title="two methods",
        collisions={"pidirl": [2.5, 3.0]},
    )
    assert out == tmp_path / "drive.png"
    data = out.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > 10_000


def test_the_animation_has_one_frame_per_human_time_stamp(
    tmp_path: Path, scenario: ScenarioDoc
) -> None:
    out = animate_traffic_drive(
        scenario, _drive(12), {"pidirl": _drive(8, y_m=1.0)}, tmp_path / "drive.gif", fps=5
    )
    assert out.read_bytes()[:6] == b"GIF89a"
    with Image.open(out) as gif:
        assert gif.n_frames == 12
        assert gif.info["duration"] == 200


def test_a_blitted_frame_is_the_frame_a_full_redraw_gives(scenario: ScenarioDoc) -> None:
    """The animation draws the map once and only the moving artists per frame: each frame must
    look as the whole figure redrawn at that time does (the GIF's palette aside)."""
    from io import BytesIO

    from dse.viz import traffic_loop as tl

    human, drives = _drive(12), {"pidirl": _drive(10, y_m=1.0), "piirl": _drive(12, y_m=-1.0)}
    scene = tl._scene(scenario, human, drives, None, "test")
    fig, ax = tl._map_axes(scene, long_in=8.0, dpi=100, title="t")
    frame = tl._frame_artists(ax, scene)
    tl._lay_out(fig, ax, scene)
    times = np.asarray(human.t)[[0, 5, 11]]
    blitted = tl._blitted_frames(fig, ax, scene, frame, times)
    for artist in frame.artists():
        artist.set_animated(False)
    for time_s, image in zip(times, blitted, strict=True):
        frame.update(scene, float(time_s))
        buf = BytesIO()
        fig.savefig(buf, format="rgba", dpi=fig.dpi)
        w, h = fig.canvas.get_width_height()
        full = np.frombuffer(buf.getvalue(), np.uint8).reshape(h, w, 4)[..., :3].astype(int)
        got = np.asarray(image.convert("RGB")).astype(int)
        assert got.shape == full.shape
        off = np.abs(got - full).max(axis=2)
        assert (off > 40).mean() < 1e-3, (time_s, (off > 40).mean())  # palette rounding only
    frame.update(scene, float(times[-1]))
    assert any(box.get_visible() for _, box, _, _ in frame.egos)


def test_the_animation_honours_max_frames(tmp_path: Path, scenario: ScenarioDoc) -> None:
    out = animate_traffic_drive(
        scenario, _drive(30), {"pidirl": _drive(30, y_m=1.0)}, tmp_path / "d.gif", max_frames=7
    )
    with Image.open(out) as gif:
        assert gif.n_frames == 7


def test_an_other_vehicle_size_is_checked(tmp_path: Path, scenario: ScenarioDoc) -> None:
    vehicle = _core.PlannerParams().vehicle
    vehicle.length_m = 5.0
    plot_traffic_drive(scenario, _drive(5), {}, tmp_path / "ok.png", vehicle=vehicle)

    class Flat:
        length_m, width_m, wheelbase_m = 4.5, 0.0, 2.7

    with pytest.raises(ValueError, match=r"vehicle\.width_m must be a positive number, got 0"):
        plot_traffic_drive(scenario, _drive(5), {}, tmp_path / "bad.png", vehicle=Flat())


# ---------------------------------------------------------------------------------------------
# Wrong inputs
# ---------------------------------------------------------------------------------------------


def _plot(scenario: ScenarioDoc, human: Drive, drives: dict[str, Drive], path: Path) -> Any:
    return plot_traffic_drive(scenario, human, drives, path)


def _animate(scenario: ScenarioDoc, human: Drive, drives: dict[str, Drive], path: Path) -> Any:
    return animate_traffic_drive(scenario, human, drives, path, max_frames=2)


DRAW = [pytest.param(_plot, id="plot"), pytest.param(_animate, id="animate")]


@pytest.mark.parametrize("draw", DRAW)
def test_a_method_drive_with_mismatched_arrays_is_refused(
    tmp_path: Path, scenario: ScenarioDoc, draw: Callable[..., Any]
) -> None:
    bad = _drive(10, y_m=1.0)
    bad.x = bad.x[:7]
    with pytest.raises(ValueError, match=r"drive 'pidirl'.*as many samples as t \(10\), got x"):
        draw(scenario, _drive(10), {"pidirl": bad}, tmp_path / "out")


@pytest.mark.parametrize("draw", DRAW)
def test_an_empty_human_drive_is_refused(
    tmp_path: Path, scenario: ScenarioDoc, draw: Callable[..., Any]
) -> None:
    with pytest.raises(ValueError, match=r"\(\): drive 'human' is empty"):
        draw(scenario, _drive(0), {}, tmp_path / "out")


def test_times_that_do_not_increase_are_refused(tmp_path: Path, scenario: ScenarioDoc) -> None:
    bad = _drive(5)
    bad.t = np.array([0.0, 0.1, 0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match=r"t must increase strictly, got t\[2\] = 0.1"):
        plot_traffic_drive(scenario, bad, {}, tmp_path / "out.png")


def test_a_collision_off_its_drive_or_of_an_unknown_method_is_refused(
    tmp_path: Path, scenario: ScenarioDoc
) -> None:
    drives = {"pidirl": _drive(10, y_m=1.0)}
    with pytest.raises(ValueError, match=r"collisions names method 'piirl'"):
        plot_traffic_drive(
            scenario, _drive(10), drives, tmp_path / "a.png", collisions={"piirl": [0.5]}
        )
    with pytest.raises(ValueError, match=r"collision time of 'pidirl' must lie in its drive"):
        plot_traffic_drive(
            scenario, _drive(10), drives, tmp_path / "b.png", collisions={"pidirl": [5.0]}
        )


@pytest.mark.parametrize(("key", "value"), [("fps", 0), ("max_frames", 0), ("max_frames", 2.5)])
def test_bad_animation_settings_are_refused(
    tmp_path: Path, scenario: ScenarioDoc, key: str, value: Any
) -> None:
    with pytest.raises(ValueError, match=rf"{key} must be an integer >= 1"):
        animate_traffic_drive(scenario, _drive(5), {}, tmp_path / "x.gif", **{key: value})
