"""The learned-reward bindings (bindings/reward_model.cpp): the JSON models of ``dse export``
loaded in process, their weights per cycle against closed forms, the numpy reference
a numpy reference and the C++ ``dse-infer``; OnlineReward's fallback and counters; bad
input refused with a ValueError naming the field."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import dse

N_CYCLES = 12
P = 64


def _reference_theta(meta: dict, features, actions, valid, situation) -> np.ndarray:
    """The online semantics of docs/reward-models.md in numpy (float64): the test reference of
    the C++ recursion (linear: fixed; situation: the cycle's label's theta; mixture: theta of the
    cluster belief, updated from the previous cycle's optimal policy as evidence)."""
    n = len(valid)
    kind = meta["model"]
    if kind == "linear":
        return np.tile(np.asarray(meta["theta"], dtype=np.float64), (n, 1))
    if kind == "situation":
        table = {int(k): np.asarray(v, float) for k, v in meta["theta_by_situation"].items()}
        return np.stack([table.get(int(s), table[1]) for s in situation])
    theta_c = np.asarray(meta["theta_c"], dtype=np.float64)  # (N, 15)
    psi = np.asarray(meta["psi"], dtype=np.float64)
    log_psi = np.log(np.maximum(psi, 1e-12))
    out = np.empty((n, theta_c.shape[1]))
    beta = psi
    for k in range(n):
        theta = beta @ theta_c
        out[k] = theta
        f, v = features[k].astype(np.float64), valid[k].astype(bool)
        if not v.any():
            beta = psi
            continue
        opt = int(np.flatnonzero(v)[np.argmax(-(f[v] @ theta))])
        logits = np.where(v[None, :], -(theta_c @ np.where(v[:, None], f, 0.0).T), -np.inf)
        top = logits.max(axis=1, keepdims=True)
        lse = top[:, 0] + np.log(np.exp(logits - top).sum(axis=1))
        z = log_psi + logits[:, opt] - lse
        beta = np.exp(z - z.max())
        beta /= beta.sum()
    return out


def model_doc(kind: str, **weights: Any) -> dict[str, Any]:
    """A reward model file's object (docs/reward-models.md) with the given weights."""
    method = {"linear": "piirl", "situation": "piirl-situation", "mixture": "pilirl"}[kind]
    return {
        "kind": "dse-reward-model",
        "schema_version": dse.REWARD_SCHEMA_VERSION,
        "model": kind,
        "method": method,
        "feature_names": list(dse.FEATURE_NAMES),
        "run_id": f"test-{kind}",
        "trained_on": {"buffer": "", "scenarios": ["straight"], "policies": P},
        **{k: np.asarray(v).tolist() if not isinstance(v, dict) else v for k, v in weights.items()},
    }


def write_model(path: Path, doc: dict[str, Any]) -> Path:
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture
def weights(rng: np.random.Generator) -> dict[str, dict[str, Any]]:
    """Random positive weights of each model kind; the mixture's priors unnormalised."""
    by_situation = rng.uniform(0.1, 2.0, (4, dse.NUM_FEATURES))
    return {
        "linear": {"theta": rng.uniform(0.1, 2.0, dse.NUM_FEATURES)},
        "situation": {
            "theta_by_situation": {str(s + 1): by_situation[s].tolist() for s in range(4)}
        },
        "mixture": {
            "theta_c": rng.uniform(0.0, 3.0, (3, dse.NUM_FEATURES)),
            "psi": np.array([1.0, 2.0, 5.0]),
        },
    }


@pytest.fixture
def models(tmp_path: Path, weights: dict[str, dict[str, Any]]) -> dict[str, Path]:
    return {
        kind: write_model(tmp_path / f"{kind}.json", model_doc(kind, **w))
        for kind, w in weights.items()
    }


@pytest.fixture
def cycles(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """N_CYCLES recorded cycles of P policies: features, actions, valid (cycle 5 has no valid
    policy, invalid policies hold NaN features), situation labels through every value (0 and 7:
    none)."""
    features = rng.uniform(0.0, 2.0, (N_CYCLES, P, dse.NUM_FEATURES)).astype(np.float32)
    valid = rng.uniform(size=(N_CYCLES, P)) > 0.3
    valid[5] = False
    features[~valid] = np.nan
    actions = rng.normal(size=(N_CYCLES, P, dse.NUM_ACTIONS)).astype(np.float32)
    situation = np.array([4, 4, 3, 3, 1, 2, 0, 4, 2, 7, 1, 1])
    return {"features": features, "actions": actions, "valid": valid, "situation": situation}


def replay(path: Path, cycles: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    reward = dse.OnlineReward(str(path))
    out = dse.replay_online(
        reward, cycles["features"], cycles["actions"], cycles["valid"], cycles["situation"]
    )
    assert reward.failures == 0 and reward.inferences == N_CYCLES - 1
    assert (out["status"] == int(dse.RewardStatus.OK)).all()
    return out


def test_each_kind_loads_with_its_metadata(models: dict[str, Path]) -> None:
    types = {
        "linear": dse.LinearReward,
        "situation": dse.SituationReward,
        "mixture": dse.MixtureReward,
    }
    for kind, path in models.items():
        model = dse.load_json_reward_model(str(path))
        assert isinstance(model, types[kind]) and isinstance(model, dse.RewardModel)
        info = model.info
        assert (info.model, info.run_id, info.path) == (kind, f"test-{kind}", str(path))
        assert info.trained_scenarios == ["straight"] and info.trained_policies == P
        assert not model.bootstraps()
        model.check_planner(P)  # a JSON model runs with any planner


def test_initial_theta_has_its_closed_form(models, weights) -> None:
    linear = dse.load_json_reward_model(str(models["linear"]))
    np.testing.assert_array_equal(
        linear.initial_theta(dse.RewardContext(3)), weights["linear"]["theta"]
    )
    situation = dse.load_json_reward_model(str(models["situation"]))
    table = weights["situation"]["theta_by_situation"]
    for label, row in ((1, "1"), (2, "2"), (3, "3"), (4, "4"), (0, "1"), (9, "1")):
        theta = situation.initial_theta(dse.RewardContext(situation=label))
        np.testing.assert_array_equal(theta, table[row])
    mixture = dse.load_json_reward_model(str(models["mixture"]))
    assert isinstance(mixture, dse.MixtureReward)
    psi = weights["mixture"]["psi"] / weights["mixture"]["psi"].sum()
    np.testing.assert_allclose(
        mixture.initial_theta(dse.RewardContext()), psi @ weights["mixture"]["theta_c"], rtol=1e-14
    )
    np.testing.assert_allclose(mixture.beta, psi, rtol=1e-14)


def test_replay_of_linear_and_situation_models_is_their_closed_form(
    models, weights, cycles
) -> None:
    out = replay(models["linear"], cycles)
    np.testing.assert_array_equal(out["theta"], np.tile(weights["linear"]["theta"], (N_CYCLES, 1)))
    out = replay(models["situation"], cycles)
    table = weights["situation"]["theta_by_situation"]
    expected = [table.get(str(s), table["1"]) for s in cycles["situation"]]
    np.testing.assert_array_equal(out["theta"], expected)


def test_replay_picks_the_planners_optimal_policy(models, cycles) -> None:
    out = replay(models["mixture"], cycles)
    values = -np.einsum("kpf,kf->kp", cycles["features"].astype(np.float64), out["theta"])
    expected = np.where(cycles["valid"], values, -np.inf).argmax(axis=1)
    expected[~cycles["valid"].any(axis=1)] = -1
    np.testing.assert_array_equal(out["optimal_index"], expected)


@pytest.mark.parametrize("kind", ["linear", "situation", "mixture"])
def test_replay_equals_the_numpy_reference_and_dse_infer(models, cycles, kind, tmp_path) -> None:
    out = replay(models[kind], cycles)
    meta = json.loads(models[kind].read_text())
    if kind == "mixture":
        # The C++ loader normalises psi; the reference takes it as written (dse export writes
        # it normalised), so the reference gets the normalised priors.
        meta["psi"] = (np.asarray(meta["psi"]) / np.sum(meta["psi"])).tolist()
    reference = _reference_theta(meta, **cycles)
    np.testing.assert_allclose(out["theta"], reference, rtol=1e-10)
    # dse-infer reads NaN features as non-numbers: write zeros at the (masked) invalid policies.
    src = tmp_path / "cycles.json"
    features = np.where(cycles["valid"][..., None], cycles["features"], 0.0)
    src.write_text(
        json.dumps(
            {
                "cycles": [
                    {
                        "features": features[k].tolist(),
                        "actions": cycles["actions"][k].tolist(),
                        "valid": cycles["valid"][k].astype(int).tolist(),
                        "situation": int(cycles["situation"][k]),
                    }
                    for k in range(N_CYCLES)
                ]
            }
        )
    )
    theta_file = tmp_path / "theta.json"
    exe = Path(sys.executable).parent / "dse-infer"
    proc = subprocess.run(
        [str(exe), str(models[kind]), str(src), "--out", str(theta_file)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    np.testing.assert_allclose(
        out["theta"], json.loads(theta_file.read_text())["theta"], rtol=1e-10
    )
    if kind == "mixture":
        assert np.ptp(out["theta"], axis=0).max() > 0.01  # the weights really change
        # After the cycle without a valid policy the mixture is back at the priors.
        np.testing.assert_allclose(out["theta"][6], out["theta"][0], rtol=1e-12)


def test_online_reward_next_is_one_step_of_the_replay(models, straight, small_params) -> None:
    planner = dse.Planner(straight, small_params)
    reward = dse.OnlineReward(str(models["mixture"]))
    model = reward.model  # kept valid by the reward (reference_internal)
    assert isinstance(model, dse.MixtureReward)
    ctx = dse.RewardContext(situation=4)
    theta0 = reward.start(ctx)
    np.testing.assert_array_equal(theta0, reward.theta)
    policy_set = planner.plan(straight.ego, theta0)
    theta1 = reward.next(policy_set, ctx)
    assert reward.status == dse.RewardStatus.OK and reward.inferences == 1
    assert reward.inference_ms >= 0.0 and reward.last_error == ""
    assert not np.array_equal(theta1, theta0)
    # The same set twice through the batch call: cycle 1's weights are that inference.
    again = dse.OnlineReward(str(models["mixture"]))
    features = np.stack([policy_set.features] * 2)
    out = dse.replay_online(again, features, None, np.stack([policy_set.valid] * 2), [4, 4])
    assert out["optimal_index"][0] == policy_set.optimal_index
    np.testing.assert_array_equal(out["theta"], [theta0, theta1])
    np.testing.assert_array_equal(again.model.beta, model.beta)


def test_weights_finite_as_doubles_but_not_as_floats_are_refused_at_load(tmp_path) -> None:
    # theta_c[0] = 1e308 used to load and give NaN evidence (a fallback every cycle, after a
    # first theta of 5e307); 1e39 overflows float32. Both are refused naming file and entry.
    # (The fallback itself is tested over a failing encoder in tests/cpp/reward_model_test.cpp.)
    for value in (1e308, 1e39, 2e20):
        theta_c = np.ones((2, dse.NUM_FEATURES))
        theta_c[0, 5] = value
        path = write_model(
            tmp_path / "huge.json", model_doc("mixture", theta_c=theta_c, psi=[1, 1])
        )
        with pytest.raises(
            ValueError, match=r"huge\.json.*theta_c\[0\]\[5\] \(centerline\) must be <= 1e\+20"
        ):
            dse.OnlineReward(str(path))
    at_limit = np.full((2, dse.NUM_FEATURES), dse.THETA_MAX)
    path = write_model(tmp_path / "limit.json", model_doc("mixture", theta_c=at_limit, psi=[1, 1]))
    assert dse.OnlineReward(str(path)).status == dse.RewardStatus.OK


# ------------------------------------------------------------------------------------------
# Bad input
# ------------------------------------------------------------------------------------------


def test_bad_arrays_raise_value_errors_naming_the_field(models, cycles) -> None:
    reward = dse.OnlineReward(str(models["mixture"]))
    f, a, v, s = (cycles[k] for k in ("features", "actions", "valid", "situation"))
    with pytest.raises(
        ValueError, match=r"features must have shape \(N, N, 15\), got \(12, 64, 14\)"
    ):
        dse.replay_online(reward, f[..., :14], a, v, s)
    with pytest.raises(ValueError, match=r"valid must have shape \(12, 64\), got \(12, 63\)"):
        dse.replay_online(reward, f, a, v[:, :63], s)
    with pytest.raises(
        ValueError, match=r"actions must have shape \(12, 64, 8\), got \(12, 64, 7\)"
    ):
        dse.replay_online(reward, f, a[..., :7], v, s)
    with pytest.raises(ValueError, match=r"situation must have shape \(12,\), got \(11,\)"):
        dse.replay_online(reward, f, a, v, s[:11])
    with pytest.raises(
        ValueError, match="valid must be a bool or integer array, got dtype float64"
    ):
        dse.replay_online(reward, f, a, v.astype(float), s)
    with pytest.raises(ValueError, match="features must be a real numeric array, got dtype <U1"):
        dse.replay_online(reward, np.full((2, 3, 15), "x"), None, np.ones((2, 3), bool), None)
    bad = f.copy()
    p = int(np.flatnonzero(v[1])[0])
    bad[1, p, 3] = np.nan
    with pytest.raises(
        ValueError,
        match=rf"features of valid policies must be finite, got nan at \[1, {p}, 3\] "
        r"\(lat_acceleration\)",
    ):
        dse.replay_online(reward, bad, a, v, s)
    with pytest.raises(ValueError, match="needs at least one cycle"):
        dse.replay_online(reward, f[:0], a[:0], v[:0], s[:0])
    with pytest.raises(ValueError, match=r"fallback must be finite, got nan at flat index 2"):
        dse.OnlineReward(str(models["linear"]), fallback=[1, 1, np.nan, *[1] * 12])
    with pytest.raises(ValueError, match=r"fallback must have shape \(15,\), got \(14,\)"):
        dse.OnlineReward(str(models["linear"]), fallback=np.ones(14))


def _bad_file(tmp_path: Path, case: str, good: dict[str, Any]) -> tuple[Path, str]:
    """A broken model file and the message (regex) its error must contain."""
    path = tmp_path / f"{case}.json"
    if case == "missing":
        return tmp_path / "nothing.json", "cannot read the file"
    if case == "malformed":
        path.write_text('{"kind": "dse-reward-model", "schema_version": 1,')
        return path, "malformed JSON"
    if case == "encoder":
        path = tmp_path / "encoder.pt"
        with zipfile.ZipFile(path, "w") as archive:
            archive.writestr("encoder/extra/dse_meta.json", "{}")
        return (
            path,
            "a TorchScript encoder archive, not a JSON model.*dse-plan --reward and dse-infer",
        )
    theta = list(good["theta"])
    edits: dict[str, tuple[dict[str, Any], str]] = {
        "schema": ({**good, "schema_version": 2}, "schema_version 2 is not supported"),
        "negative": (
            {**good, "theta": [*theta[:3], -1.0, *theta[4:]]},
            r"theta\[3\] \(lat_acceleration\) must be finite and >= 0, got -1",
        ),
        "short": ({**good, "theta": theta[:14]}, "theta must be a list of 15 weights, got 14"),
        "no_psi": (
            {k: v for k, v in model_doc("mixture", theta_c=[theta]).items()},
            'missing field "psi"',
        ),
        "situation": (
            model_doc("situation", theta_by_situation={"1": theta, "2": theta, "3": theta}),
            'theta_by_situation has no situation "4"',
        ),
    }
    doc, message = edits[case]
    write_model(path, doc)
    return path, message


@pytest.mark.parametrize(
    "case",
    ["missing", "malformed", "encoder", "schema", "negative", "short", "no_psi", "situation"],
)
def test_bad_model_files_raise_value_errors_with_the_path(models, tmp_path, case) -> None:
    good = json.loads(models["linear"].read_text())
    path, message = _bad_file(tmp_path, case, good)
    for load in (dse.load_json_reward_model, dse.OnlineReward):
        with pytest.raises(ValueError, match=message) as err:
            load(str(path))
        assert f"reward model {path}: " in str(err.value)


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs Linux /proc")
def test_the_extension_does_not_load_libtorch() -> None:
    code = (
        "import dse, sys; r = dse.OnlineReward; "
        "print(any('libtorch' in line for line in open('/proc/self/maps')), 'torch' in sys.modules)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.split() == ["False", "False"]
