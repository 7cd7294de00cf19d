"""The expert demonstrator: the planner under a hidden, situation-dependent theta*."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dse import _core
from dse.data.buffer import Buffer
from dse.data.odometry import validate_odometry
from dse.data.scenario import write_scenario
from dse.irl import PIIRL, FeatureScale, load_cycles
from dse.irl.maths import nll, optimal_index
from dse.irl.piirl import PIIRLSituation
from dse.irl.train import fit
from dse.sim.course import default_course
from dse.sim.expert import drive_expert, hidden_theta, theta_star_from_manifest
from dse.sim.playback import PlaybackConfig, build_buffer

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_hidden_theta_differs_per_situation():
    th = hidden_theta()
    assert sorted(th) == [1, 2, 3, 4]
    assert all((t > 0).all() and t.shape == (15,) for t in th.values())
    assert not np.allclose(th[1], th[4])


def test_expert_drives_forward_with_valid_odometry(tmp_path):
    course = default_course()
    path = tmp_path / "course.json"
    write_scenario(course, path)
    odo = drive_expert(course, str(path), max_cycles=40, policies=256, seed=3)
    assert len(odo.t) == 40
    validate_odometry(odo)
    assert np.all(np.diff(odo.s) >= -1e-3), "it follows the route forward"
    assert odo.s[-1] - odo.s[0] > 10.0
    assert set(np.unique(odo.situation)) <= {0, 1, 2, 3, 4}
    again = drive_expert(course, str(path), max_cycles=40, policies=256, seed=3)
    np.testing.assert_array_equal(odo.x, again.x)  # seeded: reproducible
    with pytest.raises(ValueError, match="beta must be positive"):
        drive_expert(course, str(path), beta=0.0)


# --- expert demonstrations: the expert's own choice from the buffered set ----------------------


def test_expert_demonstration_optimal_and_boltzmann():
    from dse.sim.playback import expert_demonstration

    rng = np.random.default_rng(0)
    f = rng.random((6, 15)).astype(np.float32)
    valid = np.array([True, False, True, True, False, True])
    theta = np.ones(15)
    value = -(f.astype(np.float64) @ theta)
    best = int(np.flatnonzero(valid)[np.argmax(value[valid])])
    assert expert_demonstration(f, valid, theta, "optimal") == best
    draws = [expert_demonstration(f, valid, theta, "boltzmann", 2.0, rng) for _ in range(4000)]
    assert set(draws) <= set(np.flatnonzero(valid).tolist())
    p = np.exp(2.0 * (value - value[valid].max())) * valid
    freq = np.bincount(draws, minlength=6) / len(draws)
    np.testing.assert_allclose(freq, p / p.sum(), atol=0.03)  # ~4 sigma at n = 4000
    assert expert_demonstration(f, np.zeros(6, bool), theta, "optimal") == -1
    with pytest.raises(ValueError, match="demonstrations must be one of"):
        PlaybackConfig(demonstrations="closest")
    with pytest.raises(ValueError, match="demonstration_beta must be positive"):
        PlaybackConfig(demonstrations="boltzmann", demonstration_beta=0.0)


def _expert_buffer(root, truth, mode: str):
    """Two expert drives (seeds 0, 1; 34 s each: lane following, then the stop at a light)
    under ``truth``, played back at 256 policies every second cycle with ``mode``
    demonstrations. Train on drive 0, test on drive 1 (another drive, same course)."""
    course = default_course()
    path = root / "course.json"
    write_scenario(course, path)
    drives = [
        drive_expert(course, str(path), theta_star=truth, max_cycles=340, policies=256, seed=s)
        for s in (0, 1)
    ]
    config = PlaybackConfig(policies=256, cycle_stride=2, demonstrations=mode)
    out = root / "buffer"
    build_buffer(path, course, drives, out, config, workers=1, progress=False, theta_star=truth)
    data = load_cycles(out, "train")
    train = dataclasses.replace(data, target=data.target & (data.drive_id == 0))
    test = (data.target & (data.drive_id == 1)).numpy()
    # The expert drives each course piece under that piece's theta*: the hindsight label.
    th = torch.tensor(
        np.stack([truth[int(s)] for s in data.situation_hindsight]), dtype=torch.float32
    )
    return out, data, train, test, th


def _agreement(model, data, th_star, cycles) -> float:
    with torch.no_grad():
        theta = model.theta_raw(model.infer_log_theta(data))
    star = optimal_index(th_star, data.features, data.valid)
    return float((optimal_index(theta, data.features, data.valid) == star).numpy()[cycles].mean())


def test_piirl_recovers_a_global_theta_star_from_boltzmann_expert_demonstrations(tmp_path):
    """Boltzmann demonstrations (beta = 1, the expert's own rule) identify theta*: PIIRL reaches
    the truth's likelihood on the other drive and agrees with theta*'s argmax.

    Thresholds, measured on this buffer for seeds 0-3 (drives 2s, 2s+1): argmax agreement on
    the held-out drive 0.87-0.93 (theta0, theta* with two weights halved, 0.75-0.79; the random
    initialisation 0.10-0.25), NLL above the truth's 0.001-0.058 nats (theta0: 0.19-0.27)."""
    from dse.eval.open_loop import expert_metrics

    star = hidden_theta()[4]
    truth = {s: star for s in (1, 2, 3, 4)}
    out, data, train, test, th = _expert_buffer(tmp_path, truth, "boltzmann")
    manifest = Buffer(out).manifest
    assert manifest["expert"]["demonstrations"] == "boltzmann"
    assert theta_star_from_manifest(manifest) is not None
    # Filtered only where no policy is valid: every other cycle has a demonstration.
    assert data.target.numpy()[data.valid.any(1).numpy()].all()
    scale = FeatureScale.from_features(data.features, data.valid)
    model = PIIRL(scale, init_std=0.5, seed=0)
    fit(model, train, epochs=80, lr=0.05)
    agree = _agreement(model, data, th, test)
    theta0 = torch.tensor(_core.default_theta(), dtype=torch.float32).expand(len(data), -1)
    star_opt = optimal_index(th, data.features, data.valid)
    base_opt = optimal_index(theta0, data.features, data.valid)
    base = float((base_opt == star_opt).numpy()[test].mean())
    assert agree >= 0.85 and agree >= base + 0.05, (agree, base)
    with torch.no_grad():
        learned = model.theta_raw(model.infer_log_theta(data))
    gap = nll(learned, data.features, data.valid, data.demo_index) - nll(
        th, data.features, data.valid, data.demo_index
    )
    assert float(gap.numpy()[test].mean()) <= 0.1
    # dse evaluate --expert scores against the manifest's (global) theta*, not hidden_theta().
    e = expert_metrics(data, star_opt, 0.5)
    assert e["agree"][data.target.numpy()].all()


def test_piirl_situation_recovers_a_per_situation_theta_star_from_optimal_demonstrations(
    tmp_path,
):
    """Optimal demonstrations are theta*(situation)'s argmax in the buffered set itself; the
    per-situation PIIRL recovers that choice on the other drive, the global PIIRL cannot.

    The expert switches theta* at the course pieces; the models read the online label, which
    agrees with the pieces on 89 % of the test cycles here. Measured for model seeds 0-3 with
    the planner's sampler since it spreads a clamped parent's children over the open side:
    per-situation PIIRL 0.86-0.88 of all 143 test cycles, global PIIRL 0.86; on the 83 cycles
    whose argmax depends on the situation's theta* (where one global theta cannot match every
    situation) 0.78-0.82 against 0.76. (Before that sampler change: 0.83-0.89 against 0.75-0.76
    overall.) Thresholds: 0.8 overall, and a margin of 0.02 over the global model on the
    situation-dependent cycles."""
    truth = hidden_theta()
    _out, data, train, test, th = _expert_buffer(tmp_path, truth, "optimal")
    t = data.target.numpy()
    star = optimal_index(th, data.features, data.valid).numpy()
    assert np.mean(data.demo_index.numpy()[t] == star[t]) >= 0.99  # float64 vs float32 ties
    assert len(np.unique(data.situation.numpy()[test])) >= 2
    scale = FeatureScale.from_features(data.features, data.valid)
    per = PIIRLSituation(scale, init_std=0.5, seed=0)
    fit(per, train, epochs=80, lr=0.05)
    one = PIIRL(scale, init_std=0.5, seed=0)
    fit(one, train, epochs=80, lr=0.05)
    a_per, a_one = _agreement(per, data, th, test), _agreement(one, data, th, test)
    assert a_per >= 0.8 and a_per >= a_one, (a_per, a_one)
    # The cycles where the situation decides the expert's choice.
    sets = (data.features, data.valid)
    stars = np.stack(
        [
            optimal_index(
                torch.tensor(truth[s], dtype=torch.float32).expand(len(th), -1), *sets
            ).numpy()
            for s in sorted(truth)
        ]
    )
    dependent = test & (stars != stars[0]).any(axis=0)
    assert dependent.sum() >= 40
    d_per, d_one = _agreement(per, data, th, dependent), _agreement(one, data, th, dependent)
    assert d_per >= d_one + 0.02, (d_per, d_one)


def test_expert_buffer_options_are_checked(tmp_path):
    course = default_course()
    path = tmp_path / "course.json"
    write_scenario(course, path)
    odo = drive_expert(course, str(path), max_cycles=60, policies=64, seed=0)
    with pytest.raises(ValueError, match="theta_star is only used"):
        build_buffer(
            path, course, [odo], tmp_path / "b", PlaybackConfig(policies=64), theta_star={}
        )
    # Without theta_star an expert buffer uses (and records) dse.sim.expert.hidden_theta().
    config = PlaybackConfig(policies=64, demonstrations="optimal", min_future_s=1.0)
    build_buffer(path, course, [odo], tmp_path / "c", config, workers=1, progress=False)
    truth = theta_star_from_manifest(Buffer(tmp_path / "c").manifest)
    assert truth is not None and np.allclose(truth[1], hidden_theta()[1])
