"""Training data streamed from the buffer (dse.irl.stream, issue 16): windows of whole drives
under a memory cap, the split-wide statistics and metrics summed over them, one window training
the in-memory model number for number, small windows training under the cap and resuming, and
an evaluation in windows giving the in-memory one."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from dse.data.buffer import Buffer
from dse.data.scenario import write_scenario
from dse.eval.open_loop import EvaluateConfig, evaluate_run
from dse.irl import FeatureScale, load_cycles, load_model
from dse.irl.data import action_scale
from dse.irl.selection import evaluate_split
from dse.irl.stream import data_bytes, open_stream
from dse.irl.train import TrainConfig, build_model, train
from dse.sim.course import default_course
from dse.sim.driver import DriverStyle, drive
from dse.sim.playback import PlaybackConfig, build_buffer

pytestmark = pytest.mark.usefixtures("one_torch_thread")
SUBSET = 64


@pytest.fixture(scope="module")
def buffer(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four 12 s drives on the default course at 128 policies (about 1 MB a drive in memory
    with the encoder subset), all in the train split."""
    root = tmp_path_factory.mktemp("stream")
    scenario = default_course()
    write_scenario(scenario, root / "course.json")
    drives = [drive(scenario, DriverStyle.calm(), seed=k, max_time_s=12.0) for k in range(4)]
    out = root / "buffer"
    build_buffer(
        root / "course.json", scenario, drives, out, PlaybackConfig(policies=128), 1, False
    )
    return out


def _whole_bytes(buffer: Path) -> int:
    return data_bytes(load_cycles(buffer, "train", subset=SUBSET))


def test_windows_hold_whole_drives_under_the_cap(buffer: Path) -> None:
    whole = load_cycles(buffer, "train", subset=SUBSET)
    cap = int(data_bytes(whole) / 2.5)  # two drives do not fit, one does
    stream = open_stream(buffer, "train", cap, subset=SUBSET)
    assert len(stream.windows) == 4 and len(stream) == len(whole)
    # The windows in order are the in-memory order; no drive is split.
    np.testing.assert_array_equal(np.concatenate(stream.windows), whole.position.numpy())
    drives = [set(Buffer(buffer).index["drive_id"][w].tolist()) for w in stream.windows]
    assert all(len(d) == 1 for d in drives) and len(set.union(*drives)) == 4
    assert stream.targets == int(whole.target.sum())
    assert 0 < stream.peak_bytes <= cap < data_bytes(whole)
    # The split-wide statistics from the windows' sums.
    np.testing.assert_allclose(
        stream.feature_scale().scale,
        FeatureScale.from_features(whole.features, whole.valid).scale,
        rtol=1e-12,
    )
    torch.testing.assert_close(stream.action_scale(), action_scale(whole), rtol=1e-6, atol=0)
    # Metrics over the windows are those of the whole split, for every kind of model.
    for method in ("piirl", "pilirl", "pidirl-set"):
        config = TrainConfig(method=method, subset=SUBSET)
        model = build_model(config, stream.feature_scale(), stream.action_scale(), 128)
        if method == "pilirl":
            model.begin_epoch([whole])  # psi per situation from the E-step
        memory, streamed = evaluate_split(model, whole, "t"), evaluate_split(model, stream, "t")
        assert memory.keys() == streamed.keys()
        for k, v in memory.items():
            assert streamed[k] == pytest.approx(v, rel=1e-5), (method, k)


def test_a_drive_larger_than_the_cap_is_refused_by_name(buffer: Path) -> None:
    with pytest.raises(ValueError, match=r"stream_mb: drive 0 of split 'train' .* raise stream_mb"):
        open_stream(buffer, "train", 100_000, subset=SUBSET)
    # A selection without any demonstration fails on its first pass, as in memory.
    whole = load_cycles(buffer, "train")
    none = whole.position[~whole.target].numpy()
    stream = open_stream(buffer, "val", 10**9, positions=none)
    with pytest.raises(ValueError, match=r"split 'val' has \d+ cycles but no valid demonstration"):
        stream.checked()
    with pytest.raises(ValueError, match=r"max_bytes must be a positive integer"):
        open_stream(buffer, "train", 0)
    with pytest.raises(ValueError, match=r"TrainConfig.stream_mb must be >= 0"):
        TrainConfig(stream_mb=-1.0)


@pytest.mark.parametrize("method", ["piirl", "pilirl", "pidirl-set"])
def test_one_window_trains_the_in_memory_model(buffer: Path, tmp_path: Path, method: str) -> None:
    kw = {"method": method, "epochs": 2, "subset": SUBSET, "test_split": None, "progress": False}
    kw |= {"validation": 0.0, "threads": 1, "batch_size": 16}
    memory = train(buffer, TrainConfig(**kw), tmp_path / "memory")
    big = 2 * _whole_bytes(buffer) / 1e6
    streamed = train(buffer, TrainConfig(**kw, stream_mb=big), tmp_path / "stream")
    a, b = memory.model.state_dict(), streamed.model.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    for ra, rb in zip(memory.metrics, streamed.metrics, strict=True):
        assert rb["train_loss"] == ra["train_loss"] or np.isnan(ra["train_loss"])
        assert rb["train_optimal_distance"] == pytest.approx(ra["train_optimal_distance"])
    assert streamed.selection["stream"]["train"]["windows"] == 1
    assert memory.selection["stream"] is None


@pytest.mark.parametrize("method", ["pilirl", "pidirl"])
def test_small_windows_train_under_the_cap_and_resume(
    buffer: Path, tmp_path: Path, method: str
) -> None:
    cap_mb = _whole_bytes(buffer) / 2.5 / 1e6
    kw = {"method": method, "subset": SUBSET, "test_split": None, "progress": False}
    kw |= {"validation": 0.25, "threads": 1, "batch_size": 16, "stream_mb": cap_mb}
    run = train(buffer, TrainConfig(**kw, epochs=2), tmp_path / "two")
    meta = json.loads((tmp_path / "two" / "selection.json").read_text())["stream"]
    assert meta["train"]["windows"] >= 2 and meta["val"]["windows"] >= 1
    for split in ("train", "val"):
        assert 0 < meta[split]["peak_bytes"] <= meta[split]["max_bytes"] == int(cap_mb * 1e6)
        # Every reader dropped a window before the next was read: the cap bounds the data.
        assert meta[split]["live_peak"] == 1 and not meta[split]["read_ahead"]
    assert all(np.isfinite(r["train_loss"]) for r in run.metrics[1:])
    assert all(np.isfinite(r["val_optimal_distance"]) for r in run.metrics)
    # Stopped after one epoch and resumed: the model of the uninterrupted run.
    train(buffer, TrainConfig(**kw, epochs=1), tmp_path / "resumed")
    resumed = train(buffer, TrainConfig(**kw, epochs=2), tmp_path / "resumed", resume=True)
    for k, v in run.model.state_dict().items():
        torch.testing.assert_close(resumed.model.state_dict()[k], v, rtol=0, atol=0)
    assert load_model(tmp_path / "resumed")[0] is not None


@pytest.mark.parametrize("method", ["pilirl", "pidirl-set"])
def test_read_ahead_trains_the_same_model_with_two_windows_under_the_cap(
    buffer: Path, tmp_path: Path, method: str
) -> None:
    """The next window read on a background thread: windows of half the cap, at most two of
    them alive, and the model of the same windows read one at a time, bit for bit."""
    window_mb = _whole_bytes(buffer) / 2.5 / 1e6
    kw = {"method": method, "subset": SUBSET, "test_split": None, "progress": False}
    kw |= {"validation": 0.25, "threads": 1, "batch_size": 16, "epochs": 2}
    plain = train(buffer, TrainConfig(**kw, stream_mb=window_mb), tmp_path / "plain")
    ahead = train(
        buffer,
        TrainConfig(**kw, stream_mb=2 * window_mb, stream_read_ahead=True),
        tmp_path / "ahead",
    )
    a, b = plain.model.state_dict(), ahead.model.state_dict()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    meta = json.loads((tmp_path / "ahead" / "selection.json").read_text())["stream"]
    for split in ("train", "val"):
        assert meta[split]["read_ahead"]
        assert meta[split]["max_bytes"] == int(2 * window_mb * 1e6) // 2
        assert 0 < meta[split]["peak_bytes"] <= meta[split]["max_bytes"]
        assert 1 <= meta[split]["live_peak"] <= 2
    assert meta["train"]["windows"] >= 2
    # Every window of a read-ahead pass is read on the background thread; whether two are alive
    # at once depends on which is slower, the read or the use (here the read: tiny windows).
    stream = open_stream(buffer, "train", int(2 * window_mb * 1e6), subset=SUBSET, read_ahead=True)
    plain_stream = open_stream(buffer, "train", int(window_mb * 1e6), subset=SUBSET)
    assert [w.tolist() for w in stream.windows] == [w.tolist() for w in plain_stream.windows]
    for (k, data), (j, ref) in zip(stream.read([1, 0]), plain_stream.read([1, 0]), strict=True):
        assert k == j and torch.equal(data.features, ref.features)
        del data, ref
    assert stream.background_reads == 2 and plain_stream.background_reads == 0
    with pytest.raises(ValueError, match=r"stream_read_ahead needs stream_mb > 0"):
        TrainConfig(stream_read_ahead=True)


@pytest.mark.parametrize("method", ["pilirl", "pidirl-set"])
def test_a_streamed_evaluation_is_the_in_memory_one(
    buffer: Path, tmp_path: Path, method: str
) -> None:
    """`dse evaluate --stream-mb`: the windows' scores concatenated in the in-memory order, so
    the summary and every per-cycle array are those of the split in memory (the baselines'
    too), with at most one window alive and none above the cap."""
    kw = {"method": method, "subset": SUBSET, "test_split": None, "progress": False}
    kw |= {"validation": 0.0, "threads": 1, "batch_size": 16, "epochs": 1}
    run = tmp_path / method
    train(buffer, TrainConfig(**kw), run)
    base = EvaluateConfig(split="train", progress=False, direct_search_budget=40)
    memory = evaluate_run(run, base)
    in_memory_cache = (run / "evaluation" / "direct_search.json").read_text()
    cap_mb = _whole_bytes(buffer) / 2.5 / 1e6
    streamed = evaluate_run(run, dataclasses.replace(base, stream_mb=cap_mb))
    assert (run / "evaluation" / "direct_search.json").read_text() == in_memory_cache
    a, b = memory.pop("arrays"), streamed.pop("arrays")
    assert a.keys() == b.keys() and len(a["ed"]) > 0
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    stream = streamed.pop("stream")
    assert memory.pop("stream") is None
    assert stream["windows"] >= 2 and stream["live_peak"] == 1
    assert 0 < stream["peak_bytes"] <= stream["max_bytes"] == int(cap_mb * 1e6)
    # The direct-search baseline came from the cache the first evaluation wrote.
    for s in (memory, streamed):
        s["baselines"]["direct_search"].pop("source")
    assert streamed == memory
    with pytest.raises(ValueError, match=r"EvaluateConfig.stream_mb must be >= 0, got -1"):
        EvaluateConfig(stream_mb=-1.0)
    with pytest.raises(ValueError, match=r"EvaluateConfig.stream_mb: drive 0 of split 'train'"):
        evaluate_run(run, dataclasses.replace(base, stream_mb=0.1))
