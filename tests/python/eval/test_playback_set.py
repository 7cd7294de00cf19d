"""A buffer's policy set travels with it: the closed loops drive the set the buffer was built
with, whether through the bound loop or through ``dse-plan`` (the encoders' path)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from dse import _core
from dse.data.trajectory import Drive, planner_drive
from dse.sim.playback import PLAYBACK_ADDED_FIELDS, PlaybackConfig
from dse.util.executables import dse_plan_executable

DATA = Path(__file__).resolve().parents[2] / "data"
CYCLES = 30


def _bound(scenario: Path, playback: PlaybackConfig) -> np.ndarray:
    core = _core.Scenario.load(str(scenario))
    planner = _core.Planner(core, playback.planner_params(threads=1))
    loop = _core.ClosedLoopParams()
    loop.cycles = CYCLES
    rec = _core.drive_closed_loop(planner, core.ego, _core.default_theta(), loop)
    return np.asarray(rec["state"])[:, :4]


def _dse_plan(scenario: Path, out: Path, flags: list[str]) -> np.ndarray:
    cmd = [str(dse_plan_executable()), str(scenario), "--out", str(out)]
    cmd += ["--cycles", str(CYCLES), *flags, "--seed", "0", "--threads", "1"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    d: Drive = planner_drive(out, 0.0)
    return np.column_stack([d.x, d.y, d.yaw, d.v])


def test_dse_plan_drives_the_buffers_set_as_the_bound_loop_does(tmp_path: Path) -> None:
    scenario = DATA / "straight.json"
    wide = PlaybackConfig(
        policies=256, horizon_s=3.0, min_future_s=3.0, sample_jerk_mps3=4.0, accel_concentration=1
    )
    bound = _bound(scenario, wide)
    planned = _dse_plan(scenario, tmp_path / "wide", wide.dse_plan_flags())
    n = min(len(bound), len(planned))
    assert n >= CYCLES
    np.testing.assert_allclose(planned[:n], bound[:n], atol=1e-4)
    # Without the sampling flags dse-plan samples the planner's default set: another drive, so
    # the comparison above is one the flags decide.
    default = PlaybackConfig(policies=256, horizon_s=3.0, min_future_s=3.0)
    plain = _dse_plan(scenario, tmp_path / "plain", default.dse_plan_flags()[:6])
    assert np.abs(plain[:n] - bound[:n]).max() > 1e-3


def test_the_sampling_is_validated_set_and_read_back_from_old_manifests() -> None:
    params = PlaybackConfig(sample_jerk_mps3=3.0, accel_concentration=1.5).planner_params()
    assert params.vehicle.sample_jerk_mps3 == 3.0
    assert params.tree.accel_concentration == 1.5
    defaults = _core.PlannerParams()
    assert PlaybackConfig().sample_jerk_mps3 == defaults.vehicle.sample_jerk_mps3
    assert PlaybackConfig().accel_concentration == defaults.tree.accel_concentration
    with pytest.raises(ValueError, match=r"sample_jerk_mps3 must be in \(0, 4\.0\]"):
        PlaybackConfig(sample_jerk_mps3=5.0)
    with pytest.raises(ValueError, match="accel_concentration must be >= 1"):
        PlaybackConfig(accel_concentration=0.5)
    # A manifest written before the fields existed: the set those builds sampled.
    old = {"playback": {"policies": 512, "horizon_s": 3.0, "min_future_s": 3.0}}
    config = PlaybackConfig.from_manifest(old)
    assert config.sample_jerk_mps3 == PLAYBACK_ADDED_FIELDS["sample_jerk_mps3"] == 2.0
    assert config.accel_concentration == PLAYBACK_ADDED_FIELDS["accel_concentration"] == 2.0
    assert PlaybackConfig.from_manifest(
        {"playback": PlaybackConfig(sample_jerk_mps3=4.0).__dict__}
    ) == PlaybackConfig(sample_jerk_mps3=4.0)


def _linear_model(path: Path, sampling: dict[str, float] | None, **trained: object) -> Path:
    trained_on: dict[str, object] = {"buffer": "b", "scenarios": [], "policies": 256, **trained}
    if sampling is not None:
        trained_on["sampling"] = sampling
    doc = {
        "kind": "dse-reward-model",
        "schema_version": 1,
        "model": "linear",
        "method": "piirl",
        "feature_names": list(_core.FEATURE_NAMES),
        "run_id": "piirl@epoch1",
        "trained_on": trained_on,
        "dse_version": "test",
        "theta": list(_core.default_theta()),
    }
    path.write_text(json.dumps(doc))
    return path


def test_a_model_names_the_set_it_was_trained_on_and_dse_plan_warns_of_another(
    tmp_path: Path,
) -> None:
    wide = {"sample_jerk_mps3": 4.0, "accel_concentration": 1.0}
    model = _linear_model(tmp_path / "wide.json", wide)
    info = _core.OnlineReward(str(model)).model.info
    assert (info.trained_sample_jerk_mps3, info.trained_accel_concentration) == (4.0, 1.0)
    unknown = _core.OnlineReward(str(_linear_model(tmp_path / "old.json", None))).model.info
    assert unknown.trained_sample_jerk_mps3 == 0.0  # an older model: not known, not checked
    scenario = DATA / "straight.json"
    base = [str(dse_plan_executable()), str(scenario), "--cycles", "2", "--policies", "256"]

    def warnings(flags: list[str], reward: Path) -> str:
        cmd = [*base, "--out", str(tmp_path / "out"), "--reward", str(reward), *flags]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
        return proc.stderr

    assert "--sample-jerk 4 --accel-concentration 1" in warnings([], model)
    assert "sample" not in warnings(["--sample-jerk", "4", "--accel-concentration", "1"], model)
    assert "sample" not in warnings([], tmp_path / "old.json")
    bad = _linear_model(tmp_path / "bad.json", {"sample_jerk_mps3": -1.0})
    with pytest.raises(ValueError, match=r"trained_on\.sampling\.sample_jerk_mps3 must be a"):
        _core.OnlineReward(str(bad))


def test_the_loader_refuses_a_model_of_other_feature_definitions(tmp_path: Path) -> None:
    version = _core.FEATURE_DEFINITION_VERSION
    same = _linear_model(tmp_path / "same.json", None, feature_definition_version=version)
    _core.OnlineReward(str(same))  # loads
    old = _linear_model(tmp_path / "old.json", None, feature_definition_version=version - 1)
    with pytest.raises(
        ValueError, match=rf"trained_on\.feature_definition_version {version - 1} is not this "
    ):
        _core.OnlineReward(str(old))


@pytest.mark.parametrize(
    ("trained", "message"),
    [
        ({"policies": -1}, r"trained_on\.policies must be an integer >= 0, got -1"),
        ({"policies": 1.5}, r"trained_on\.policies must be an integer >= 0, got 1\.5"),
        (
            {"feature_definition_version": "2"},
            r'trained_on\.feature_definition_version must be an integer >= 1, got "2"',
        ),
    ],
)
def test_a_bad_trained_on_field_is_named_with_its_object(
    tmp_path: Path, trained: dict[str, object], message: str
) -> None:
    bad = _linear_model(tmp_path / "bad.json", None, **trained)
    with pytest.raises(ValueError, match=rf"bad\.json: {message}"):
        _core.OnlineReward(str(bad))


def _braking_leader_scenario(path: Path) -> Path:
    """straight.json with a car ahead in the ego's lane braking at 3 m/s^2 from t = 0 (12 m/s)
    to a stop: from t = 1 s its recorded past says it brakes; constant velocity says it does
    not."""
    doc = json.loads((DATA / "straight.json").read_text())
    t = np.round(np.arange(0.0, 10.01, 0.1), 1)
    v = np.maximum(0.0, 12.0 - 3.0 * t)
    x = 30.0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.1)])
    rows = np.column_stack([t, x, np.zeros_like(t), np.zeros_like(t), v]).round(6)
    doc["road_users"] = [
        {"id": 9, "type": "car", "length_m": 4.5, "width_m": 1.9, "trajectory": rows.tolist()}
    ]
    path.write_text(json.dumps(doc))
    return path


def test_the_constant_acceleration_predictor_drives_the_same_in_dse_plan_and_the_bound_loop(
    tmp_path: Path,
) -> None:
    scenario = _braking_leader_scenario(tmp_path / "leader.json")
    user = _core.Scenario.load(str(scenario)).road_users[0]
    assert user.past_acceleration(1.0) == pytest.approx(-3.0)
    assert user.past_acceleration(0.0) == 0.0  # no past at the first sample
    drives = {}
    for predictor in ("constant_velocity", "constant_acceleration"):
        playback = PlaybackConfig(
            policies=256, horizon_s=3.0, min_future_s=3.0, predictor=predictor
        )
        assert playback.dse_plan_flags()[-2:] == ["--predictor", predictor]
        core = _core.Scenario.load(str(scenario))
        planner = _core.Planner(core, playback.planner_params(threads=1))
        loop = _core.ClosedLoopParams()
        loop.cycles, loop.start_time_s = CYCLES, 1.0
        rec = _core.drive_closed_loop(planner, core.ego, _core.default_theta(), loop)
        bound = np.asarray(rec["state"])[:, :4]
        out = tmp_path / predictor
        flags = [*playback.dse_plan_flags(), "--start-time", "1.0"]
        planned = _dse_plan(scenario, out, flags)
        n = min(len(bound), len(planned))
        assert n >= CYCLES - 1
        np.testing.assert_allclose(planned[:n], bound[:n], atol=1e-4)
        assert json.loads((out / "config.json").read_text())["predictor"] == predictor
        drives[predictor] = bound[:n]
    # The prediction decides: seeing the leader brake, the car slows down earlier.
    cv, ca = drives["constant_velocity"], drives["constant_acceleration"]
    assert ca[10, 3] < cv[10, 3] - 0.1


def test_the_predictor_choices_agree_and_the_closed_loop_refuses_the_oracle() -> None:
    from dse.apps.cli import PREDICTOR_CHOICES
    from dse.eval.traffic_loop import ONLINE_PREDICTORS, TrafficLoopConfig
    from dse.sim.playback import PREDICTORS

    assert set(PREDICTOR_CHOICES) == set(PREDICTORS)
    assert set(ONLINE_PREDICTORS) == set(PREDICTORS) - {"oracle"}
    assert TrafficLoopConfig(predictor="constant_acceleration").predictor
    with pytest.raises(ValueError, match=r"TrafficLoopConfig\.predictor must be '' \(the buff"):
        TrafficLoopConfig(predictor="oracle")


def test_the_synthetic_closed_loop_never_drives_with_the_oracle() -> None:
    from dse.eval.closed_loop import drive_playback

    for predictor, driven in (
        ("constant_velocity", "constant_velocity"),
        ("constant_acceleration", "constant_acceleration"),
        ("oracle", "constant_velocity"),
    ):
        playback = drive_playback(PlaybackConfig(policies=256, predictor=predictor), 64)
        assert (playback.predictor, playback.policies) == (driven, 64)
        assert playback.dse_plan_flags()[-1] == driven
