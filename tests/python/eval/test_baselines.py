"""The baselines of every evaluation (theta0, uniform, floor, direct search), the direct-search
method, and the per situation x moving / standing table, on a tiny synthetic buffer whose
demonstrations follow a hidden theta* far from theta0 (so a search has something to find)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from dse import _core
from dse.apps.cli import main
from dse.data.buffer import Buffer, ShardWriter, create_or_check_manifest
from dse.eval.baselines import (
    STANDING_PATH_M,
    STANDING_SPEED_MPS,
    check_same_planner,
    standing_cycles,
)
from dse.eval.open_loop import INPUTS_FILE, EvaluateConfig, evaluate_baseline, evaluate_run
from dse.irl import load_cycles, load_model
from dse.irl.direct_search import (
    DirectSearchConfig,
    fit_direct_search,
    load_direct_search,
    mean_optimal_distance,
)
from dse.irl.maths import optimal_index
from dse.irl.registry import BASELINES, DIRECT_SEARCH, sort_methods
from dse.sim.playback import feature_definition

pytestmark = pytest.mark.usefixtures("one_torch_thread")

P, STEPS, PER_SEGMENT = 32, 10, 24
SEGMENTS = {0: "train", 1: "train", 2: "train", 3: "train", 4: "test", 5: "test"}
THETA0 = np.asarray(_core.default_theta(), dtype=np.float64)
# The demonstrations' hidden weights: theta0 with a few features up- and down-weighted 20x.
THETA_STAR = THETA0 * np.exp(3.0 * np.array([1, -1, 1, 0, 0, -1, 1, 0, 0, -1, 0, 0, 1, 0, -1]))


def _cycle(rng: np.random.Generator, seg: int, k: int, split: str) -> dict[str, object]:
    f = rng.gamma(1.0, 1.0, size=(P, 15)).astype(np.float32) / THETA0.astype(np.float32)
    valid = rng.random(P) > 0.15
    valid[0] = True
    cost = f.astype(np.float64) @ THETA_STAR
    d = (cost - cost[valid].min()) / max(np.std(cost[valid]), 1e-9) + 0.05 * rng.random(P)
    demo = int(np.flatnonzero(valid)[np.argmin(d[valid])])
    standing = k % 3 == 0  # a third of the cycles stand still
    v = 0.2 if standing else 6.0
    step = 0.0 if standing else v * 0.1
    path = np.stack([np.arange(STEPS + 1) * step, np.zeros(STEPS + 1)], 1)
    path[-2:] = np.nan  # the recorded drive ends before the horizon does
    return {
        "features": f,
        "actions": np.zeros((P, 8), np.float32),
        "valid": valid,
        "distance": d.astype(np.float32),
        "demo_index": demo,
        "demo_distance": d[demo],
        "filtered": False,
        "situation": seg % 4 + 1,
        "situation_hindsight": seg % 4 + 1,
        "segment_id": seg,
        "drive_id": 0,
        "split": 0 if split == "train" else 1,
        "ego_state": np.array([0.0, 0.0, 0.0, v, 0.0, 0.0]),
        "time_s": 100.0 * seg + 0.1 * k,
        "route_s": 0.0,
        "status": 0,
        "optimal_index": int(np.argmin(np.where(valid, f @ THETA0, np.inf))),
        "human_path": path.astype(np.float32),
    }


def _write_buffer(root: Path, horizon_s: float = 1.0, seed: int = 0) -> Path:
    manifest: dict[str, object] = {
        "inputs": {"drives_sha256": [f"seed {seed}"]},  # as a playback build records them
        "policies": P,
        "steps": STEPS,
        "planner": f"PlannerParams(policies={P}, horizon_s={horizon_s:g}, dt_s=0.1)",
        "demonstration": "DemonstrationParams(weight_lon=1, weight_lat=1, weight_yaw=1)",
        "playback": {"policies": P, "horizon_s": horizon_s, "dt_s": 0.1},
        "theta0": THETA0.tolist(),
        "feature_names": list(_core.FEATURE_NAMES),
        "features": feature_definition(_core.FeatureParams()),
    }
    create_or_check_manifest(root, manifest)
    rng = np.random.default_rng(seed)
    for seg, split in SEGMENTS.items():
        writer = ShardWriter(root, 0, seg, P, STEPS, attrs={"split": split, "situation": seg})
        for k in range(PER_SEGMENT):
            writer.append(_cycle(rng, seg, k, split))
        writer.finish()
    return root


@pytest.fixture(scope="module")
def buffer(tmp_path_factory) -> Path:
    return _write_buffer(tmp_path_factory.mktemp("baselines") / "buffer")


SMALL = DirectSearchConfig(budget=97, popsize=8, progress=False, threads=1)


def test_mean_optimal_distance_is_the_argmax_distance_of_each_candidate(buffer: Path) -> None:
    data = load_cycles(buffer, "train")
    thetas = torch.from_numpy(np.stack([THETA0, THETA_STAR, np.ones(15)])).float()
    got = mean_optimal_distance(thetas, data, chunk=7)  # chunks that do not divide the split
    t = data.target
    for i, th in enumerate(thetas):
        opt = optimal_index(th, data.features, data.valid)
        want = data.distance.gather(1, opt.view(-1, 1)).squeeze(1)[t].double().mean()
        assert float(got[i]) == pytest.approx(float(want), rel=1e-6)
    assert float(got[1]) < 0.2 * float(got[0])  # theta* explains the demonstrations


def test_direct_search_beats_theta0_on_train_and_is_seeded(buffer: Path) -> None:
    result, rows, data = fit_direct_search(buffer, SMALL)
    assert result.split == "train" and result.train_cycles == int(data.target.sum())
    assert result.evaluations == 1 + 8 * 12 and result.generations == len(rows) - 1 == 12
    assert result.theta0_train_optimal_distance == pytest.approx(rows[0]["generation_best"])
    assert result.train_optimal_distance <= 0.8 * result.theta0_train_optimal_distance
    # The reported distance is that of the returned theta (the temperature keeps the argmax).
    again = mean_optimal_distance(torch.tensor([result.theta]), data)
    assert float(again[0]) == pytest.approx(result.train_optimal_distance, rel=1e-6)
    best = [r["train_optimal_distance"] for r in rows]
    assert all(b <= a for a, b in itertools.pairwise(best))
    assert fit_direct_search(buffer, SMALL)[0].theta == result.theta  # seeded


def test_standing_rule(buffer: Path) -> None:
    buf = Buffer(buffer)
    positions = np.arange(len(buf))
    standing = standing_cycles(buf, positions)
    rows = buf.index["row"][positions]
    np.testing.assert_array_equal(standing, rows % 3 == 0)
    assert STANDING_SPEED_MPS == 0.5 and STANDING_PATH_M == 1.0


def test_evaluate_carries_the_baselines_and_the_motion_table(
    buffer: Path, tmp_path: Path, capsys
) -> None:
    runs = tmp_path / "runs"
    base = ["train", str(buffer), "--no-progress", "--threads", "1"]
    assert main([*base, "--method", "piirl", "--out", str(runs / "piirl"), "--epochs", "2"]) == 0
    ds_args = ["--method", DIRECT_SEARCH, "--out", str(runs / DIRECT_SEARCH), "--budget", "97"]
    assert main([*base, *ds_args, "--popsize", "8"]) == 0, capsys.readouterr().err
    ds_run = runs / DIRECT_SEARCH
    model, meta = load_model(ds_run)
    assert meta["method"] == DIRECT_SEARCH and meta["split"] == "train"
    found = load_direct_search(ds_run)
    torch.testing.assert_close(
        model.theta_raw(model.log_theta.detach())[0], torch.tensor(found.theta)
    )
    rows = json.loads((ds_run / "metrics.json").read_text())
    assert [r["epoch"] for r in rows] == list(range(13))
    assert json.loads((ds_run / "config.json").read_text())["config"]["budget"] == 97

    assert main(["evaluate", str(runs / "piirl"), str(ds_run), "--split", "test"]) == 0
    summary = json.loads((runs / "piirl" / "evaluation" / "summary.json").read_text())
    block = summary["baselines"]
    assert list(block) == list(BASELINES)
    ds = block["direct_search"]
    assert ds["source"] == f"direct-search run {ds_run}"
    assert ds["fitted_on"]["split"] == "train" and ds["theta"] == list(found.theta)
    assert ds["fitted_on"]["buffer"] == str(buffer.resolve())
    assert block["uniform"]["optimal_distance"] is None and block["uniform"]["ed"] > 0
    base_ev = evaluate_baseline(buffer, EvaluateConfig())
    assert block["theta0"]["optimal_distance"] == pytest.approx(
        base_ev["summary"]["optimal_distance"]["mean"]
    )
    with np.load(runs / "piirl" / "evaluation" / "cycles.npz") as z:
        standing, situation = z["standing"], z["situation"]
        assert standing.dtype == bool and len(standing) == summary["cycles"]
        assert z["floor_ed"].max() <= z["optimal_distance"].max()
    table = summary["per_situation_motion"]
    assert table["all"]["all"]["cycles"] == summary["cycles"]
    assert table["all"]["standing"]["cycles"] == int(standing.sum()) > 0
    for sit, row in table.items():
        assert row["moving"]["cycles"] + row["standing"]["cycles"] == row["all"]["cycles"]
        if sit != "all":
            assert row["all"]["cycles"] == int((situation == int(sit)).sum())
            assert row["all"]["cycles"] == summary["per_situation"][sit]["ed"]["cycles"]
    for motion in ("all", "moving", "standing"):
        for sit in table:
            u = block["uniform"]["per_situation_motion"][sit][motion]["normalised_ed"]
            f = block["floor"]["per_situation_motion"][sit][motion]["normalised_ed"]
            assert u == pytest.approx(1.0) and f == pytest.approx(0.0, abs=1e-12)
    rel = summary["relative"]
    assert rel["ed_vs_theta0"] == pytest.approx(summary["ed"]["mean"] / block["theta0"]["ed"])
    ds_summary = json.loads((ds_run / "evaluation" / "summary.json").read_text())
    assert ds_summary["relative"]["optimal_distance_vs_direct_search"] == pytest.approx(1.0)
    assert "test_normalised_ed_last" in summary["curve"]
    assert "train_ed_last_vs_direct_search" in summary["curve"]

    assert main(["export", str(ds_run)]) == 0
    exported = json.loads((ds_run / "reward_model.json").read_text())
    assert exported["model"] == "linear" and exported["method"] == DIRECT_SEARCH
    np.testing.assert_allclose(exported["theta"], found.theta, rtol=1e-6)
    assert sort_methods([DIRECT_SEARCH, "pidirl", "piirl"]) == ["piirl", "pidirl", DIRECT_SEARCH]


def test_direct_search_baseline_is_fitted_on_train_of_the_training_buffer(
    buffer: Path, tmp_path: Path
) -> None:
    run = tmp_path / "piirl"
    args = ["train", str(buffer), "--method", "piirl", "--out", str(run), "--epochs", "1"]
    assert main([*args, "--no-progress", "--threads", "1"]) == 0
    # Another buffer of the same planner parameters (other drives): evaluated, never fitted on.
    other = _write_buffer(tmp_path / "other", seed=7)
    evaluate = ["evaluate", str(run), "--buffer", str(other), "--split", "test"]
    assert main([*evaluate, "--direct-search-budget", "97", "--no-progress"]) == 0
    summary = json.loads((run / "evaluation" / "summary.json").read_text())
    ds = summary["baselines"]["direct_search"]
    assert summary["buffer"] == str(other) and ds["fitted_on"]["buffer"] == str(buffer.resolve())
    assert ds["fitted_on"]["split"] == "train"
    assert ds["fitted_on"]["cycles"] == int(load_cycles(buffer, "train").target.sum())
    want = fit_direct_search(buffer, DirectSearchConfig(budget=97, progress=False, threads=1))
    assert ds["theta"] == list(want[0].theta)
    assert ds["source"].startswith("fitted now")
    # A second evaluation reuses the cache beside the evaluation.
    assert main([*evaluate, "--direct-search-budget", "97", "--no-progress"]) == 0
    again = json.loads((run / "evaluation" / "summary.json").read_text())
    assert again["baselines"]["direct_search"]["source"].startswith("cache ")
    assert again["baselines"]["direct_search"]["theta"] == ds["theta"]


def test_a_cached_direct_search_is_not_reused_for_a_rebuilt_buffer(tmp_path: Path) -> None:
    """The cache matches the buffer (its manifest, with the digests of its drives, and its
    index), not its path: rebuilt from other drives at the same path, it gets a new search."""
    train_buffer = _write_buffer(tmp_path / "train", seed=1)
    run = tmp_path / "piirl"
    args = ["train", str(train_buffer), "--method", "piirl", "--out", str(run), "--epochs", "1"]
    assert main([*args, "--no-progress", "--threads", "1"]) == 0
    evaluate = ["evaluate", str(run), "--direct-search-budget", "49", "--no-progress"]
    assert main(evaluate) == 0
    shutil.rmtree(train_buffer)
    _write_buffer(train_buffer, seed=2)
    assert main(evaluate) == 0
    summary = json.loads((run / "evaluation" / "summary.json").read_text())
    assert summary["baselines"]["direct_search"]["source"].startswith("fitted now")


def test_bad_input_names_the_field(buffer: Path, tmp_path: Path, capsys) -> None:
    other = _write_buffer(tmp_path / "horizon2", horizon_s=2.0)
    with pytest.raises(ValueError, match=r"playback\.horizon_s is 2\.0, expected 1\.0"):
        check_same_planner(Buffer(buffer), Buffer(other))
    run = tmp_path / "piirl"
    train = ["train", str(buffer), "--out", str(run), "--no-progress", "--threads", "1"]
    assert main([*train, "--method", "piirl", "--epochs", "1"]) == 0
    assert main(["evaluate", str(run), "--buffer", str(other)]) == 2
    assert "other planner parameters" in capsys.readouterr().err
    ds = ["train", str(buffer), "--method", DIRECT_SEARCH, "--out", str(tmp_path / "ds")]
    assert main([*ds, "--budget", "0"]) == 2
    assert "DirectSearchConfig.budget must be a positive integer, got 0" in capsys.readouterr().err
    assert main([*train, "--method", "piirl", "--budget", "5", "--resume"]) == 2
    assert "--budget only apply to --method direct-search" in capsys.readouterr().err
    assert main(["evaluate", str(run), "--direct-search-budget", "0"]) == 2
    assert "EvaluateConfig.direct_search_budget" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"DirectSearchConfig\.popsize"):
        DirectSearchConfig(popsize=1)


def test_an_evaluation_is_reused_only_for_the_same_inputs(tmp_path: Path) -> None:
    """``reuse`` (dse real's resume) reads an evaluation back while its inputs are unchanged:
    the run's files, the buffer, the direct-search theta, the options; any change computes it."""
    buffer = _write_buffer(tmp_path / "buffer", seed=3)
    run = tmp_path / "piirl"
    args = ["train", str(buffer), "--method", "piirl", "--out", str(run), "--epochs", "1"]
    assert main([*args, "--no-progress", "--threads", "1"]) == 0
    config = EvaluateConfig(direct_search_budget=49, progress=False)
    summary_file = run / "evaluation" / "summary.json"

    def evaluate(c: EvaluateConfig = config, reuse: bool = True) -> tuple[bool, int]:
        got = evaluate_run(run, c, reuse=reuse)
        assert got["arrays"]["ed"].shape == (got["cycles"],)
        return bool(got.get("reused")), summary_file.stat().st_mtime_ns

    first = evaluate()
    assert not first[0]
    again = evaluate()
    assert again == (True, first[1])
    assert evaluate(reuse=False)[0] is False  # without reuse: computed again
    stamp = run / "evaluation" / INPUTS_FILE
    assert evaluate(dataclasses.replace(config, match_threshold_m=0.7))[0] is False
    # The run changed (trained on): computed again.
    assert main([*args, "--no-progress", "--threads", "1", "--epochs", "2", "--resume"]) == 0
    assert evaluate()[0] is False
    # A damaged stamp or summary: computed again, never read back.
    stamp.write_text("not a digest")
    assert evaluate()[0] is False
    summary_file.write_text("{")
    assert evaluate()[0] is False
    # The buffer rebuilt from other drives at the same path: computed again.
    shutil.rmtree(buffer)
    _write_buffer(buffer, seed=4)
    assert evaluate()[0] is False
