"""dse train / evaluate / report end to end on a tiny real buffer, PIDIRL over-fitting it, and
bad input (empty buffer or split, no valid demonstration, NaN features, other schema)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import zarr

from dse.apps.cli import main
from dse.data.buffer import Buffer, create_or_check_manifest, seal
from dse.data.scenario import write_scenario
from dse.eval.open_loop import EvaluateConfig, expert_metrics
from dse.irl import PIDIRL, PIIRL, FeatureScale, load_cycles, load_model
from dse.irl.data import action_scale
from dse.irl.maths import optimal_index
from dse.irl.train import TrainConfig, fit, train
from dse.sim.course import default_course
from dse.sim.driver import DriverStyle, drive
from dse.sim.playback import PlaybackConfig, build_buffer

METHODS = ("piirl", "piirl-situation", "pilirl", "pidirl", "pidirl-set")


# In-place edits of a shard's arrays below write every chunk, as the buffer does: zarr by
# default deletes a chunk of fill values, which the buffer reports as damage (a missing chunk).
def every_chunk() -> Any:
    return zarr.config.set({"array.write_empty_chunks": True})


@pytest.fixture(scope="module")
def buffer(tmp_path_factory) -> Path:
    """30 s of calm driving on the default course at 256 policies (segments 0-2, all train in
    the course's split); segment 1 is relabelled as a test segment so both splits exist."""
    root = tmp_path_factory.mktemp("irl")
    scenario = default_course()
    path = root / "course.json"
    write_scenario(scenario, path)
    drives = [drive(scenario, DriverStyle.calm(), seed=0, max_time_s=30.0)]
    out = root / "buffer"
    config = PlaybackConfig(policies=256)
    build_buffer(path, scenario, drives, out, config, workers=1, progress=False)
    for shard in Buffer(out).shard_paths:
        group = zarr.open_group(str(shard), mode="r+")
        if int(np.asarray(group["segment_id"][:1])[0]) == 1:
            with every_chunk():
                split = group["split"]
                split[:] = 1
    seal(out)  # the sealed index copies the split: an edit after sealing is sealed again
    return out


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _copy(buffer: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "copy"
    shutil.copytree(buffer, dst)
    return dst


def test_load_cycles_orders_links_and_masks(buffer: Path) -> None:
    data = load_cycles(buffer, "train", subset=64)
    buf = Buffer(buffer)
    assert len(data) == len(buf.select("train", include_filtered=True))
    assert 0 < int(data.target.sum()) < len(data)
    # Drive order, predecessor links one cycle back, the demonstration a valid policy.
    key = data.drive_id.double() * 1e6 + data.time_s
    assert torch.all(key[1:] > key[:-1])
    linked = data.prev >= 0
    torch.testing.assert_close(
        data.time_s[linked] - data.time_s[data.prev[linked]],
        torch.full((int(linked.sum()),), 0.1, dtype=torch.float64),
    )
    t = data.target_indices
    assert torch.all(data.valid[t, data.demo_index[t]])
    assert torch.all(data.features[~data.valid] == 0)
    assert data.enc_features is not None and data.enc_features.shape == (len(data), 64, 15)
    torch.testing.assert_close(data.enc_features[:, 1], data.features[:, 4])  # every 4th


def test_pidirl_overfits_a_tiny_buffer(buffer: Path) -> None:
    data = load_cycles(buffer, "train", subset=32)
    keep = data.target_indices[:32]
    data.target[:] = False
    data.target[keep] = True
    scale = FeatureScale.from_features(data.features, data.valid)
    model = PIDIRL(scale, action_scale(data), subset=32, seed=0)
    losses = fit(model, data, epochs=150, lr=1e-3, batch_size=32)
    linear = PIIRL(scale, seed=0)
    linear_loss = fit(linear, data, epochs=150, lr=0.05, batch_size=32)[-1]
    best = min(losses[-20:])
    assert best < 0.5 * losses[0], np.round(losses[::10], 2)
    assert best < linear_loss  # one linear reward cannot fit every cycle; the encoder can


def _check_synthetic_closed_loop(runs: Path) -> None:
    """The course's test segment driven by theta0, a linear and an encoder run, every drive in
    one ``dse-plan --serve``: each is the drive of its own ``dse-plan`` call."""
    from dse.data.trajectory import planner_drive
    from dse.eval.closed_loop import ClosedLoopConfig, evaluate_closed_loop, run_dse_plan
    from dse.sim.playback_config import PlaybackConfig
    from dse.util.executables import dse_plan_executable

    config = ClosedLoopConfig(plots=False, progress=False, segments=(1,), threads=1)
    chosen = [runs / "piirl", runs / "pidirl"]
    summary = evaluate_closed_loop(runs, config, runs=chosen)
    assert set(summary["methods"]) >= {"baseline", "piirl", "pidirl"}, summary["methods"].keys()
    out = runs / "closed_loop"
    manifest = json.loads(
        (Path(load_model(runs / "pidirl")[1]["buffer"]) / "manifest.json").read_text()
    )
    playback = PlaybackConfig.from_manifest(manifest)
    for method, model in (("baseline", None), ("pidirl", out / "models" / "pidirl.pt")):
        served = out / "drives" / method / "segment_01"
        cycles = json.loads((served / "config.json").read_text())["cycles"]
        alone = runs / "alone" / method
        scenario = out / "scenarios" / "segment_01.json"
        run_dse_plan(dse_plan_executable(), scenario, alone, cycles, playback, config, model)
        a, b = planner_drive(served, 0.0), planner_drive(alone, 0.0)
        for field in ("t", "x", "y", "yaw", "v", "a", "steer"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=method)


def test_commands_run_end_to_end(buffer: Path, tmp_path: Path, capsys) -> None:
    runs = tmp_path / "runs"
    for method in METHODS:
        args = ["train", str(buffer), "--method", method, "--out", str(runs / method)]
        args += ["--epochs", "2", "--subset", "64", "--batch-size", "16", "--no-progress"]
        assert main(args) == 0, capsys.readouterr().err
    for method in METHODS:
        run = runs / method
        rows = json.loads((run / "metrics.json").read_text())
        assert [r["epoch"] for r in rows] == [0, 1, 2]
        assert all(np.isfinite([r["train_ed"], r["test_ed"], r["test_nll"]]).all() for r in rows)
        assert (run / "metrics.csv").read_text().startswith("epoch,")
        config = json.loads((run / "config.json").read_text())
        assert config["config"]["method"] == method and config["config"]["lr"] > 0
        assert len(config["feature_scale"]) == 15
        assert sorted(p.name for p in (run / "checkpoints").iterdir()) == [
            "epoch_0001.pt",
            "epoch_0002.pt",
        ]
        _, meta = load_model(run)
        assert meta["method"] == method and meta["schema_version"] == 1
    # Resume continues from the last checkpoint; a second plain run is refused.
    resume = ["train", str(buffer), "--method", "piirl", "--out", str(runs / "piirl")]
    assert main([*resume, "--epochs", "3", "--resume", "--no-progress"]) == 0
    rows = json.loads((runs / "piirl" / "metrics.json").read_text())
    assert [r["epoch"] for r in rows] == [0, 1, 2, 3]
    assert main([*resume, "--epochs", "3", "--no-progress"]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert main([*resume, "--epochs", "4", "--resume", "--lr", "0.5", "--no-progress"]) == 2
    assert "options ['lr'] differ" in capsys.readouterr().err

    assert main(["evaluate", *(str(runs / m) for m in METHODS), "--expert"]) == 0
    first = {m: (runs / m / "evaluation" / "summary.json").read_text() for m in METHODS}
    # On worker processes, a run each at a time, the same evaluations (the direct search now
    # from the cache the first evaluation wrote).
    evaluate = ["evaluate", *(str(runs / m) for m in METHODS), "--expert", "--workers", "2"]
    assert main(evaluate) == 0
    again = {m: (runs / m / "evaluation" / "summary.json").read_text() for m in METHODS}
    fitted = r'"source": "fitted now \(cached in (.*)\)"'
    assert {m: re.sub(fitted, r'"source": "cache \1"', t) for m, t in first.items()} == again
    assert main([*evaluate, "--closed-loop"]) == 2
    assert (
        "--workers, --executor and --ray-address are for the open-loop" in capsys.readouterr().err
    )
    _check_synthetic_closed_loop(runs)
    summary = json.loads((runs / "pidirl" / "evaluation" / "summary.json").read_text())
    assert summary["cycles"] == int(load_cycles(buffer, "test").target.sum())
    assert summary["per_segment"]["1"]["situation"] == 4
    assert summary["curve"]["epochs"] == 2 and "train_reduction_pct" in summary["curve"]
    assert 0.0 <= summary["expert"]["match_rate"] <= 1.0 and summary["expert"]["evd"]["mean"] >= 0
    with np.load(runs / "pilirl" / "evaluation" / "cycles.npz") as z:
        assert z["theta_raw"].shape == (summary["cycles"], 15) and np.all(z["theta_raw"] > 0)

    assert main(["report", str(runs), "--expert"]) == 0
    report = (runs / "report.md").read_text()
    for method in ("baseline", *METHODS, "θ0", "uniform", "floor", "direct search"):
        assert f"| {method} |" in report
    assert "| 1 sharp turn, moving |" in report or "| 4 lane following, moving |" in report
    assert "Per situation, moving and standing" in report
    assert "| ED reduction, PIDIRL (train) | 78 % |" in report
    assert "Expert demonstrator" in report
    pngs = {p.name for p in (runs / "report_files").glob("*.png")}
    assert {"ed_curves.png", "optimal_distance_hist.png", "weights_segment_1.png"} <= pngs
    for name in pngs:
        assert f"report_files/{name}" in report
    # The same report as one self-contained page: its tables, every figure embedded.
    page = (runs / "report.html").read_text(encoding="utf-8")
    assert "<td>direct search</td>" in page and "Expert demonstrator" in page
    assert page.count('src="data:image/png;base64,') >= len(pngs)
    assert 'src="report_files/' not in page
    # θ along every test segment, explorable (plotly) below its static figure.
    segments = sorted(int(n.split("_")[-1][:-4]) for n in pngs if n.startswith("weights_segment_"))
    assert page.count('class="plotly-graph-div"') == len(segments) > 0


def test_resumed_training_equals_an_uninterrupted_run(buffer: Path, tmp_path: Path) -> None:
    config = TrainConfig(method="pilirl", epochs=3, clusters=2, progress=False)
    whole = train(buffer, config, tmp_path / "whole").metrics
    train(
        buffer, TrainConfig(method="pilirl", epochs=1, clusters=2, progress=False), tmp_path / "cut"
    )
    resumed = train(buffer, config, tmp_path / "cut", resume=True).metrics
    for a, b in zip(whole, resumed, strict=True):
        assert a["epoch"] == b["epoch"]
        np.testing.assert_allclose(a["train_loss"], b["train_loss"], rtol=1e-6)
        np.testing.assert_allclose(a["test_ed"], b["test_ed"], rtol=1e-6)


def test_two_processes_train_the_model_of_one_with_the_same_global_batch(
    buffer: Path, tmp_path: Path
) -> None:
    """A 2-process gloo group (torchrun) trains the model a single process trains on the same
    global batch, and a run of the group stopped after one epoch resumes in it to that model,
    past a damaged newer checkpoint that one process sets aside once both have read it."""
    common = ["train", str(buffer), "--method", "pidirl", "--batch-size", "12", "--no-progress"]
    common += ["--threads", "1", "--validation", "0", "--out"]
    assert main([*common, str(tmp_path / "one"), "--epochs", "2"]) == 0
    two = [*common, str(tmp_path / "two")]
    damaged = tmp_path / "two" / "checkpoints" / "epoch_0002.pt"
    script = tmp_path / "two_runs.py"  # one launch (process start-up is most of its time)
    script.write_text(
        "from dse.apps.cli import main\n"
        f"assert main({[*two, '--epochs', '1']!r}) == 0\n"
        "import torch.distributed as dist\n"
        "if dist.get_rank() == 0:\n"
        f"    open({str(damaged)!r}, 'wb').write(b'PK not a checkpoint')\n"
        "dist.barrier()\n"
        f"assert main({[*two, '--epochs', '2', '--resume']!r}) == 0\n"
    )
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([*cmd, str(script)], capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert proc.stdout.count('"processes": 2') == 2, "rank 0 reports each run, alone"
    assert proc.stderr.count("the damaged file is kept as") == 1, proc.stderr[-4000:]
    aside = damaged.with_name("epoch_0002.pt.damaged")  # epoch_0002.pt is the resumed run's
    assert aside.read_bytes() == b"PK not a checkpoint"
    assert not damaged.with_name("epoch_0002.pt.damaged.1").exists()
    one = load_model(tmp_path / "one")[0].state_dict()
    got = load_model(tmp_path / "two")[0].state_dict()
    assert one.keys() == got.keys()
    for k in one:
        # Adam divides each step by the gradient's running RMS, which turns the float noise of
        # a differently ordered sum into up to ~1e-3 of the lr-sized steps; a group that did not
        # sum its gradients (each process stepping on half a batch) is 2e-2 away.
        torch.testing.assert_close(got[k], one[k], rtol=0.0, atol=2e-3, msg=k)
    rows = {n: json.loads((tmp_path / n / "metrics.json").read_text()) for n in ("one", "two")}
    assert [r["epoch"] for r in rows["one"]] == [r["epoch"] for r in rows["two"]] == [0, 1, 2]
    for a, b in zip(rows["one"], rows["two"], strict=True):
        # The loss is the batch mean however the batch is split (a sum would double it).
        np.testing.assert_allclose(b["train_loss"], a["train_loss"], rtol=1e-4)
        np.testing.assert_allclose(b["train_ed"], a["train_ed"], rtol=1e-4)
    assert rows["one"][2]["train_loss"] != rows["one"][1]["train_loss"]


def test_expert_metrics_are_zero_for_the_expert_choice(buffer: Path) -> None:
    from dse.sim.expert import hidden_theta

    data = load_cycles(buffer, "test")
    theta = torch.tensor(np.stack([hidden_theta()[int(s)] for s in data.situation]))
    best = optimal_index(theta.float(), data.features, data.valid)
    e = expert_metrics(data, best, EvaluateConfig().match_threshold_m)
    t = data.target.numpy()
    assert np.all(e["agree"][t]) and np.allclose(e["evd"][t], 0.0, atol=1e-3)
    e0 = expert_metrics(data, torch.zeros_like(best), 0.5)  # policy 0: rarely the best
    assert np.all(e0["evd"][t & data.valid[:, 0].numpy()] >= -1e-3)


def test_bad_input_raises_clear_errors(buffer: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    create_or_check_manifest(empty, {"policies": 256, "steps": 50})
    with pytest.raises(ValueError, match="is empty"):
        load_cycles(empty, "train")
    with pytest.raises(ValueError, match="split must be one of"):
        load_cycles(buffer, "validation")

    broken = _copy(buffer, tmp_path)
    shards = Buffer(broken).shard_paths
    for shard in shards:
        group = zarr.open_group(str(shard), mode="r+")
        with every_chunk():
            split = group["split"]
            split[:] = 0
    seal(broken)
    with pytest.raises(ValueError, match="no cycles in split 'test'"):
        train(broken, TrainConfig(epochs=1, progress=False), tmp_path / "run0")
    for shard in shards:
        group = zarr.open_group(str(shard), mode="r+")
        with every_chunk():
            filtered = group["filtered"]
            filtered[:] = True
    seal(broken)
    with pytest.raises(ValueError, match="no valid demonstration"):
        load_cycles(broken, "train")

    nan = _copy(buffer, tmp_path / "nan")
    shard = Buffer(nan).shard_paths[0]
    group = zarr.open_group(str(shard), mode="r+")
    valid = np.asarray(group["valid"][:])
    k, p = np.argwhere(valid)[0]
    features = group["features"]
    row = np.asarray(features[k])
    row[p, 3] = np.nan
    features[k] = row
    with pytest.raises(ValueError, match="non-finite features at a valid policy"):
        load_cycles(nan, "train")

    with pytest.raises(ValueError, match="exceeds the buffer's 256 policies"):
        load_cycles(buffer, "train", subset=512)
    with pytest.raises(ValueError, match=r"TrainConfig\.method must be one of"):
        TrainConfig(method="gail")
    with pytest.raises(ValueError, match=r"TrainConfig\.subset must be a multiple of 32"):
        TrainConfig(method="pidirl", subset=48)
    with pytest.raises(ValueError, match=r"TrainConfig\.split_epoch must be an integer >= 0"):
        TrainConfig(method="pilirl", split_epoch=-2)
    with pytest.raises(ValueError, match=r"TrainConfig\.split_std must be a number > 0, got nan"):
        TrainConfig(method="pilirl", split_std=float("nan"))

    run = tmp_path / "run"
    train(buffer, TrainConfig(epochs=1, progress=False), run)
    payload = torch.load(run / "model.pt", weights_only=True)
    payload["schema_version"] = 0
    torch.save(payload, run / "model.pt")
    with pytest.raises(ValueError, match="schema version 0 is not supported"):
        load_model(run)
    ckpt = run / "checkpoints" / "epoch_0001.pt"
    payload = torch.load(ckpt, weights_only=True)
    payload["schema_version"] = 99
    torch.save(payload, ckpt)
    with pytest.raises(ValueError, match="schema version 99 is not supported"):
        train(buffer, TrainConfig(epochs=2, progress=False), run, resume=True)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=r"is not a dse-irl-model file \(not a zip archive"):
        load_model(tmp_path / "junk.pt")
