"""Closed loop with a learned reward in process (drive_closed_loop with an OnlineReward over a
JSON model): linear, per-situation and mixture rewards drive the same trajectory, with the same
weights per cycle, as ``dse-plan --reward MODEL.json``."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dse

POLICIES = 256
CYCLES = 25
SEED = 3


def _model(kind: str, path: Path) -> Path:
    base = np.asarray(dse.default_theta())
    doc = {
        "kind": "dse-reward-model",
        "schema_version": dse.REWARD_SCHEMA_VERSION,
        "model": kind,
        "method": {"linear": "piirl", "situation": "piirl-situation", "mixture": "pilirl"}[kind],
        "feature_names": list(dse.FEATURE_NAMES),
        "run_id": f"test-{kind}",
    }
    if kind == "linear":
        doc["theta"] = (1.5 * base).tolist()
    elif kind == "situation":
        doc["theta_by_situation"] = {
            str(s): (scale * base).tolist() for s, scale in ((1, 1.0), (2, 2.0), (3, 0.5), (4, 1.5))
        }
    else:
        scales = np.array([0.2, 1.0, 5.0])[:, None] * np.ones(dse.NUM_FEATURES)
        scales[1, :3] = 10.0  # a cluster that weighs the accelerations much more
        doc["theta_c"] = (scales * base).tolist()
        doc["psi"] = [0.3, 0.3, 0.4]
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture
def scenario_file(data_dir: Path, tmp_path: Path) -> Path:
    """The straight road with a red light 70 m ahead of the ego (the online label turns from
    lane following to stop / start once it is within the 5 s reach, after about 2 s) and
    segments whose label changes every few metres along the first 25 m (analysis only)."""
    doc = json.loads((data_dir / "straight.json").read_text())
    doc["stop_lines"] = [
        {"id": 1, "lane": 1, "s_m": 75.0, "light": {"cycle_s": 40.0, "green_s": 0.0}}
    ]
    bounds = [(0.0, 9.0, 4), (9.0, 14.0, 2), (14.0, 19.0, 1), (19.0, 24.0, 3), (24.0, 300.0, 4)]
    doc["segments"] = [
        {"id": i, "s_start_m": lo, "s_end_m": hi, "situation": s}
        for i, (lo, hi, s) in enumerate(bounds)
    ]
    path = tmp_path / "straight-situations.json"
    path.write_text(json.dumps(doc))
    return path


def _dse_plan(scenario: Path, model: Path, out: Path) -> dict[str, np.ndarray]:
    exe = Path(sys.executable).parent / "dse-plan"
    cmd = [str(exe), str(scenario), "--reward", str(model), "--cycles", str(CYCLES)]
    cmd += ["--policies", str(POLICIES), "--seed", str(SEED), "--threads", "2", "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    with (out / "trajectory.csv").open() as f:
        rows = list(csv.DictReader(f))
    return {key: np.array([row[key] for row in rows]) for key in rows[0]}


@pytest.mark.parametrize("kind", ["linear", "situation", "mixture"])
def test_in_process_learned_closed_loop_equals_dse_plan(scenario_file, tmp_path, kind) -> None:
    model = _model(kind, tmp_path / f"{kind}.json")
    expected = _dse_plan(scenario_file, model, tmp_path / "plan")

    params = dse.PlannerParams()
    params.tree.branching = dse.PolicyTreeParams.branching_for(POLICIES)
    params.tree.seed = SEED
    params.num_threads = 2
    scenario = dse.Scenario.load(str(scenario_file))
    planner = dse.Planner(scenario, params)
    loop = dse.ClosedLoopParams()
    loop.cycles = CYCLES
    reward = dse.OnlineReward(str(model))
    log = dse.drive_closed_loop(planner, scenario.ego, reward, loop)

    assert len(log["time_s"]) == CYCLES == len(expected["x"])
    np.testing.assert_array_equal(log["optimal_index"], expected["optimal_index"].astype(int))
    np.testing.assert_array_equal(log["situation"], expected["situation"].astype(int))
    state = np.stack([expected[k].astype(float) for k in ("x", "y", "yaw", "v", "a", "steer")], 1)
    np.testing.assert_allclose(log["state"], state, rtol=1e-8, atol=1e-8)  # csv: 10 digits
    theta = np.stack([expected[f"theta_{name}"].astype(float) for name in dse.FEATURE_NAMES], 1)
    np.testing.assert_allclose(log["theta"], theta, rtol=1e-8)
    assert (expected["reward_status"] == "ok").all()
    assert (log["reward_status"] == int(dse.RewardStatus.OK)).all()
    assert reward.inferences == CYCLES and reward.failures == 0
    summary = json.loads((tmp_path / "plan" / "summary.json").read_text())
    assert summary["reward_inferences"] == reward.inferences
    if kind != "linear":
        assert np.ptp(log["theta"], axis=0).max() > 0  # the weights really change
    # Every cycle's label is the online rule's; the segments' labels are reported beside it.
    assert list(dict.fromkeys(log["situation"])) == [4, 3]
    assert set(log["segment_situation"]) == {1, 2, 3, 4}


def test_learned_closed_loop_with_a_linear_model_equals_fixed_theta(
    straight, small_params, tmp_path
) -> None:
    model = _model("linear", tmp_path / "linear.json")
    theta = json.loads(model.read_text())["theta"]
    loop = dse.ClosedLoopParams()
    loop.cycles = 10
    fixed = dse.drive_closed_loop(dse.Planner(straight, small_params), straight.ego, theta, loop)
    reward = dse.OnlineReward(str(model))
    learned = dse.drive_closed_loop(
        dse.Planner(straight, small_params), straight.ego, reward=reward, params=loop
    )
    np.testing.assert_array_equal(learned["state"], fixed["state"])
    np.testing.assert_array_equal(learned["theta"], np.tile(theta, (10, 1)))
    np.testing.assert_array_equal(fixed["theta"], learned["theta"])


def test_learned_closed_loop_rejects_nan_start(straight, small_params, tmp_path) -> None:
    reward = dse.OnlineReward(str(_model("mixture", tmp_path / "m.json")))
    with pytest.raises(ValueError, match=r"state\.x must be finite"):
        dse.drive_closed_loop(dse.Planner(straight, small_params), [np.nan, 0, 0, 1], reward)
