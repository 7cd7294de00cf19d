"""The state a closed-loop drive among recorded traffic starts from."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dse import _core
from dse.data.trajectory import Drive
from dse.eval.traffic_loop import START_WINDOW_S, drive_start_scenario, start_controls


def _human(v0: float, accel: float, yaw_rate: float, noise: float, seed: int = 0) -> Drive:
    """A recorded drive at 10 Hz: constant acceleration and yaw rate, heading noise."""
    t = 0.1 * np.arange(41)
    v = v0 + accel * t
    yaw = 1.1 + yaw_rate * t + np.random.default_rng(seed).normal(0.0, noise, t.shape)
    z = np.zeros_like(t)
    return Drive(t=t, x=z, y=z, yaw=yaw, v=v, a=z, steer=z)


def test_the_start_reads_the_first_second_not_one_noisy_step() -> None:
    vehicle = _core.PlannerParams().vehicle
    L = vehicle.wheelbase_m
    # 9 m/s, accelerating at 2 m/s^2, turning gently: a one-step difference of the heading
    # (0.01 rad of noise) reads several times the true yaw rate at the first sample.
    worst = 0.0
    for seed in range(20):
        human = _human(9.0, 2.0, 0.05, 0.01, seed)
        accel, steer = start_controls(human, L, vehicle.max_steer_rad)
        assert accel == pytest.approx(2.0, abs=1e-9)  # speed has no noise here
        v_mean = 9.0 + 2.0 * 0.5 * START_WINDOW_S
        assert steer == pytest.approx(math.atan(L * 0.05 / v_mean), abs=0.01)
        one_step = (human.yaw[1] - human.yaw[0]) / 0.1
        worst = max(worst, abs(math.atan(L * one_step / 9.0)))
    assert worst > 0.04  # what the start used to read from one step


def test_a_short_speed_dip_at_the_start_is_not_read_as_braking() -> None:
    vehicle = _core.PlannerParams().vehicle
    human = _human(13.0, 0.0, 0.0, 0.0)
    human.v[6:10] = [11.5, 10.0, 11.0, 12.3]  # NGSIM's 0.4 s dip (peachtree 4_3, vehicle 17)
    accel, _ = start_controls(human, vehicle.wheelbase_m, vehicle.max_steer_rad)
    assert abs(accel) < 0.3


def test_a_standing_start_steers_straight_and_short_drives_start_at_rest() -> None:
    vehicle = _core.PlannerParams().vehicle
    human = _human(0.1, 0.0, 0.4, 0.05)  # a yaw "rate" from noise while standing
    assert start_controls(human, vehicle.wheelbase_m, vehicle.max_steer_rad)[1] == 0.0
    one = Drive(*(np.zeros(1) for _ in range(7)))
    assert start_controls(one, vehicle.wheelbase_m, vehicle.max_steer_rad) == (0.0, 0.0)
    # The steering never exceeds the vehicle's lock.
    sharp = _human(0.6, 0.0, 3.0, 0.0)
    steer = start_controls(sharp, vehicle.wheelbase_m, vehicle.max_steer_rad)[1]
    assert steer == pytest.approx(vehicle.max_steer_rad)


def test_the_start_scenario_carries_the_fitted_controls_as_version_2() -> None:
    vehicle = _core.PlannerParams().vehicle
    human = _human(9.0, 2.0, 0.05, 0.01)
    doc = drive_start_scenario({"version": 1, "ego": {}}, human, vehicle)
    accel, steer = start_controls(human, vehicle.wheelbase_m, vehicle.max_steer_rad)
    assert doc["version"] == 2
    assert doc["ego"] == {
        "x": 0.0,
        "y": 0.0,
        "yaw": pytest.approx(human.yaw[0]),
        "v": pytest.approx(9.0),
        "a": accel,
        "steer": steer,
    }
