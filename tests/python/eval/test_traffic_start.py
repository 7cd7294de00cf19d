"""The state a closed-loop drive among recorded traffic starts from: the human's, one second
into the recording, its acceleration and steering estimated from that past second only."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dse import _core
from dse.data.trajectory import Drive
from dse.eval.traffic_loop import (
    START_PAST_S,
    drive_start_scenario,
    select_drives,
    start_controls,
    start_index,
)
from dse.sim.multi_playback import DriveSource


def _human(v0: float, accel: float, yaw_rate: float, noise: float, seed: int = 0) -> Drive:
    """A recorded drive at 10 Hz: constant acceleration and yaw rate, heading noise."""
    t = 0.1 * np.arange(41)
    v = v0 + accel * t
    yaw = 1.1 + yaw_rate * t + np.random.default_rng(seed).normal(0.0, noise, t.shape)
    z = np.zeros_like(t)
    return Drive(t=t, x=z, y=z, yaw=yaw, v=v, a=z, steer=z)


def _controls(human: Drive, start: int) -> tuple[float, float]:
    vehicle = _core.PlannerParams().vehicle
    return start_controls(human, start, vehicle.wheelbase_m, vehicle.max_steer_rad)


def test_the_start_is_one_second_in_and_reads_that_second_not_one_noisy_step() -> None:
    L = _core.PlannerParams().vehicle.wheelbase_m
    human = _human(9.0, 2.0, 0.05, 0.01)
    start = start_index(human.t)
    assert human.t[start] == pytest.approx(START_PAST_S)
    # 9 m/s, accelerating at 2 m/s^2, turning gently: a one-step difference of the heading
    # (0.01 rad of noise) reads several times the true yaw rate.
    worst = 0.0
    for seed in range(20):
        human = _human(9.0, 2.0, 0.05, 0.01, seed)
        accel, steer = _controls(human, start)
        assert accel == pytest.approx(2.0, abs=1e-9)  # speed has no noise here
        v_mean = 9.0 + 2.0 * 0.5 * START_PAST_S
        assert steer == pytest.approx(math.atan(L * 0.05 / v_mean), abs=0.01)
        one_step = (human.yaw[start] - human.yaw[start - 1]) / 0.1
        worst = max(worst, abs(math.atan(L * one_step / 11.0)))
    assert worst > 0.03  # what a one-step difference reads


def test_the_start_reads_nothing_after_it() -> None:
    human = _human(9.0, 0.0, 0.0, 0.0)
    start = start_index(human.t)
    before = _controls(human, start)
    human.v[start + 1 :] += 5.0 * (human.t[start + 1 :] - human.t[start])  # a future surge
    human.yaw[start + 1 :] += 0.5
    assert _controls(human, start) == before == (0.0, 0.0)


def test_a_short_speed_dip_before_the_start_is_not_read_as_braking() -> None:
    human = _human(13.0, 0.0, 0.0, 0.0)
    human.v[6:10] = [11.5, 10.0, 11.0, 12.3]  # NGSIM's 0.4 s dip (peachtree 4_3, vehicle 17)
    accel, _ = _controls(human, start_index(human.t))
    assert abs(accel) < 0.3
    window = slice(0, start_index(human.t) + 1)
    assert np.polyfit(human.t[window], human.v[window], 1)[0] < -1.0  # a least-squares line


def test_a_standing_start_steers_straight_and_no_past_means_no_controls() -> None:
    vehicle = _core.PlannerParams().vehicle
    human = _human(0.1, 0.0, 0.4, 0.05)  # a yaw "rate" from noise while standing
    assert _controls(human, start_index(human.t))[1] == 0.0
    assert _controls(_human(9.0, 2.0, 0.1, 0.0), 0) == (0.0, 0.0)
    one = Drive(*(np.zeros(1) for _ in range(7)))
    assert start_index(one.t) == 0 and _controls(one, 0) == (0.0, 0.0)
    # The steering never exceeds the vehicle's lock.
    sharp = _human(0.6, 0.0, 3.0, 0.0)
    assert _controls(sharp, start_index(sharp.t))[1] == pytest.approx(vehicle.max_steer_rad)


def test_the_start_scenario_carries_the_state_and_controls_as_version_2() -> None:
    vehicle = _core.PlannerParams().vehicle
    human = _human(9.0, 2.0, 0.05, 0.01)
    start = start_index(human.t)
    doc = drive_start_scenario({"version": 1, "ego": {}}, human, start, vehicle)
    accel, steer = _controls(human, start)
    assert doc["version"] == 2
    assert doc["ego"] == {
        "x": 0.0,
        "y": 0.0,
        "yaw": pytest.approx(human.yaw[start]),
        "v": pytest.approx(9.0 + 2.0 * START_PAST_S),
        "a": accel,
        "steer": steer,
    }


def test_drive_selection_refuses_a_damaged_scenario_naming_the_file(tmp_path) -> None:
    bad = tmp_path / "drive.json"
    bad.write_bytes(b'{"format": "dse-scenario", "split": "test\xff"}')
    src = DriveSource(str(bad), str(tmp_path / "drive.csv"), "x/drive/1", "x/drive")
    with pytest.raises(ValueError, match=r"drive\.json: is not UTF-8 text: byte 0xff at line 1"):
        select_drives([src], "test", 0, 0.0)
    bad.write_text('{"split": "test", "split": "train"}')
    with pytest.raises(ValueError, match=r'drive\.json: duplicate key "split"'):
        select_drives([src], "test", 0, 0.0)
