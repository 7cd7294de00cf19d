"""The planning-cycle buffer: playback, splits, resume after a real kill, bad input."""

from __future__ import annotations

import errno
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import dse
from dse.data.buffer import (
    BUFFER_SCHEMA_VERSION,
    FIELDS,
    Buffer,
    BufferError,
    ShardWriter,
    first_difference,
)
from dse.data.odometry import ODOMETRY_COLUMNS, Odometry
from dse.data.scenario import write_scenario
from dse.sim.course import default_course
from dse.sim.driver import DriverStyle, drive
from dse.sim.playback import (
    PlaybackConfig,
    build_buffer,
    drive_digest,
    online_situations,
    plan_units,
    scenario_digest,
    segment_splits,
)

CONFIG = PlaybackConfig(policies=256)


@pytest.fixture(scope="module")
def course(tmp_path_factory):
    root = tmp_path_factory.mktemp("course")
    scenario = default_course()
    path = root / "course.json"
    write_scenario(scenario, path)
    drives = [drive(scenario, DriverStyle.calm(), seed=s, max_time_s=45.0) for s in (0, 1)]
    return path, scenario, drives


@pytest.fixture(scope="module")
def reference(course, tmp_path_factory):
    path, scenario, drives = course
    out = tmp_path_factory.mktemp("ref") / "buffer"
    build_buffer(path, scenario, drives, out, CONFIG, workers=1, progress=False)
    return out


def test_buffer_holds_every_planned_cycle_with_documented_shapes(course, reference):
    _, scenario, drives = course
    buf = Buffer(reference)
    units = plan_units(scenario, drives, CONFIG)
    assert len(buf) == sum(len(u.samples) for u in units) > 0
    pos = buf.select(None, include_filtered=True)
    data = buf.read(pos[:5], list(FIELDS))
    assert data["features"].shape == (5, 256, 15) and data["features"].dtype == np.float32
    assert data["actions"].shape == (5, 256, 8)
    assert data["valid"].dtype == np.bool_
    assert data["human_path"].shape == (5, 51, 2)
    # The demonstration index is the closest valid policy.
    for k in range(5):
        d = np.where(data["valid"][k], data["distance"][k], np.inf)
        assert data["demo_index"][k] == int(np.argmin(d))
        assert data["demo_distance"][k] == pytest.approx(d.min())
    info = buf.info()
    assert info["schema_version"] == BUFFER_SCHEMA_VERSION
    assert info["cycles"] == len(buf)
    # 256 policies match the human coarsely: about half the cycles are flagged at 1 m.
    assert 0.0 < info["filtered_rate"] < 0.9
    assert info["incomplete_shards"] == []
    manifest = json.loads((reference / "manifest.json").read_text())
    assert manifest["policies"] == 256 and "code_version" in manifest


def test_splits_are_by_segment_and_cover_every_situation(course):
    _, scenario, _ = course
    splits = segment_splits(scenario)
    by_situation: dict[int, set[str]] = {}
    for seg in scenario["segments"]:
        by_situation.setdefault(seg["situation"], set()).add(splits[seg["id"]])
    assert all(v == {"train", "test"} for v in by_situation.values()), by_situation


def test_no_segment_in_both_splits(reference):
    buf = Buffer(reference)
    idx = buf.index
    for seg in np.unique(idx["segment_id"]):
        assert len(np.unique(idx["split"][idx["segment_id"] == seg])) == 1


def test_rebuild_is_idempotent(course, reference, tmp_path):
    path, scenario, drives = course
    summary = build_buffer(path, scenario, drives, reference, CONFIG, workers=1, progress=False)
    assert summary["cycles"] == 0  # every shard complete: nothing replanned


def test_the_map_prefetch_thread_runs_only_on_a_spare_core_and_changes_no_cycle(
    course, reference, tmp_path, monkeypatch
):
    import dse.sim.playback as playback

    monkeypatch.setattr(playback.os, "cpu_count", lambda: 3)
    assert playback.worker_threads(1) == (3, False)  # its threads fill the cores
    assert playback.worker_threads(2) == (1, True)  # one core left over
    assert playback.worker_threads(3) == (1, False)
    assert playback.worker_threads(4) == (1, False)
    monkeypatch.undo()
    assert not CONFIG.planner_params(prefetch=False).prefetch_maps
    assert "--no-map-prefetch" in CONFIG.dse_plan_flags(prefetch=False)
    assert "--no-map-prefetch" not in CONFIG.dse_plan_flags()
    # The reference was built by one worker whose threads fill the cores (no prefetch thread);
    # the same build with one gives the same cycles.
    monkeypatch.setattr(playback, "worker_threads", lambda workers: (1, True))
    path, scenario, drives = course
    out = tmp_path / "prefetched"
    build_buffer(path, scenario, drives, out, CONFIG, workers=1, progress=False)
    _assert_same_buffers(reference, out)


def test_a_refusal_names_the_first_difference_of_the_manifests():
    a = {"planner": {"policies": 512, "steps": 30}, "drives": [{"name": "a"}, {"name": "b"}]}
    b = {"planner": {"policies": 512, "steps": 30}, "drives": [{"name": "a"}, {"name": "c"}]}
    assert first_difference(a, b, "m") == ("m.drives[1].name", "b", "c")
    assert first_difference({"x": 1}, {"x": 1, "y": 2}, "m") == ("m.y", "<absent>", 2)
    assert first_difference([1, 2], [1, 2, 3], "d") == ("d (length)", "2 entries", "3 entries")


def test_other_parameters_are_refused(course, reference):
    path, scenario, drives = course
    with pytest.raises(BufferError, match="written with other planner"):
        build_buffer(path, scenario, drives, reference, PlaybackConfig(policies=512), workers=1)


def test_a_resume_with_other_drives_is_refused(course, tmp_path):
    """Issue 14: a build resumed with other drives used to keep the old cycles and exit 0."""
    path, scenario, drives = course
    out = tmp_path / "buffer"
    build_buffer(path, scenario, drives[:1], out, CONFIG, workers=1, progress=False)
    other = drive(scenario, DriverStyle.calm(), seed=7, max_time_s=45.0)
    with pytest.raises(BufferError, match="written with other inputs"):
        build_buffer(path, scenario, [other], out, CONFIG, workers=1, progress=False)
    with pytest.raises(BufferError, match="written with other inputs"):
        build_buffer(path, scenario, drives, out, CONFIG, workers=1, progress=False)
    moved = {**scenario, "name": "another course"}
    with pytest.raises(BufferError, match="written with other inputs"):
        build_buffer(path, moved, drives[:1], out, CONFIG, workers=1, progress=False)
    # The same inputs resume (nothing left to plan), and the manifest names their digests.
    again = build_buffer(path, scenario, drives[:1], out, CONFIG, workers=1, progress=False)
    assert again["cycles"] == 0
    inputs = Buffer(out).manifest["inputs"]
    assert inputs["drives_sha256"] == [drive_digest(drives[0])]
    assert inputs["scenario_sha256"] == scenario_digest(scenario)


def test_a_buffer_of_other_feature_definitions_is_not_resumed(course, tmp_path):
    """A buffer built before the features' definitions were recorded (version 1: lon_velocity's
    reference was the speed limit alone) or with other FeatureParams is not resumed by this
    planner: its cycles would mix features of two definitions."""
    path, scenario, drives = course
    out = tmp_path / "buffer"
    build_buffer(path, scenario, drives[:1], out, CONFIG, workers=1, progress=False)
    manifest = json.loads((out / "manifest.json").read_text())
    features = manifest["features"]
    assert features["definition_version"] == dse.FEATURE_DEFINITION_VERSION
    assert features["params"]["follow_decel_mps2"] == dse.FeatureParams().follow_decel_mps2
    del manifest["features"]
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BufferError, match=r"records no feature definitions \(.* version 1,"):
        build_buffer(path, scenario, drives[:1], out, CONFIG, workers=1, progress=False)
    other = {**features, "params": {**features["params"], "follow_decel_mps2": 0.0}}
    (out / "manifest.json").write_text(json.dumps({**manifest, "features": other}))
    with pytest.raises(BufferError, match="written with other features"):
        build_buffer(path, scenario, drives[:1], out, CONFIG, workers=1, progress=False)


def test_a_buffer_without_input_digests_is_not_resumed(course, tmp_path):
    path, scenario, drives = course
    out = tmp_path / "buffer"
    build_buffer(path, scenario, drives[:1], out, CONFIG, workers=1, progress=False)
    manifest = json.loads((out / "manifest.json").read_text())
    del manifest["inputs"]  # as written before the digests were recorded
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BufferError, match="records no digests of its scenario and drives"):
        build_buffer(path, scenario, drives[:1], out, CONFIG, workers=1, progress=False)


def test_drive_digest_sees_every_field(course):
    odo = course[2][0]
    fields = {name: np.array(getattr(odo, name)) for name in ODOMETRY_COLUMNS}
    base = drive_digest(odo)
    for name in ODOMETRY_COLUMNS:
        changed = dict(fields)
        changed[name] = fields[name].copy()
        changed[name][len(odo) // 2] += 1
        assert drive_digest(Odometry(**changed)) != base, name


def test_other_schema_version_is_refused(reference, tmp_path):
    manifest = json.loads((reference / "manifest.json").read_text())
    manifest["schema_version"] = 99
    fake = tmp_path / "old"
    fake.mkdir()
    (fake / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BufferError, match="schema version 99 is not supported"):
        Buffer(fake)
    with pytest.raises(BufferError, match="is not a dse buffer"):
        Buffer(tmp_path / "nothing")


def _assert_same_buffers(a: Path, b: Path) -> None:
    ba, bb = Buffer(a), Buffer(b)
    assert [p.name for p in ba.shard_paths] == [p.name for p in bb.shard_paths]
    assert len(ba) == len(bb)
    pos = ba.select(None, include_filtered=True)
    fa = ba.read(pos, ["features", "demo_index", "time_s", "drive_id"])
    fb = bb.read(pos, ["features", "demo_index", "time_s", "drive_id"])
    for k in fa:
        np.testing.assert_array_equal(fa[k], fb[k])
    assert len(np.unique(np.stack([fa["drive_id"], fa["time_s"]]), axis=1)[0]) == len(pos)


def test_resume_after_kill_loses_and_duplicates_nothing(course, reference, tmp_path):
    """Kills a real `dse buffer build` mid-shard (SIGKILL), restarts it, compares with the
    uninterrupted reference cycle by cycle."""
    path, _, drives = course
    csvs = []
    for k, odo in enumerate(drives):
        csvs.append(tmp_path / f"d{k}.csv")
        odo.to_csv(csvs[-1])
    out = tmp_path / "buffer"
    cmd = [
        sys.executable,
        "-m",
        "dse.apps.cli",
        "buffer",
        "build",
        str(path),
        "--drives",
        *map(str, csvs),
        "--out",
        str(out),
        "--policies",
        "256",
        "--workers",
        "1",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    killed_mid_shard = False
    try:
        while time.time() < deadline and proc.poll() is None:
            shards = sorted((out / "shards").glob("*.zarr")) if (out / "shards").exists() else []
            if len(shards) >= 2:
                try:
                    text = (shards[-1] / "zarr.json").read_text()
                    attrs = json.loads(text).get("attributes", {})
                except (FileNotFoundError, json.JSONDecodeError):
                    # The writer has made the shard's folder, not yet its metadata (or is
                    # writing it): look again.
                    attrs = {}
                if 0 < attrs.get("committed", 0) and not attrs.get("complete", False):
                    proc.send_signal(signal.SIGKILL)
                    killed_mid_shard = True
                    break
            time.sleep(0.02)
    finally:
        if proc.poll() is None and not killed_mid_shard:
            proc.kill()  # never leave the build running into the next test
    proc.wait(timeout=60)
    assert killed_mid_shard, "the build finished before it could be killed mid-shard"
    partial = Buffer(out)
    assert partial.info()["incomplete_shards"], "the killed shard is incomplete"
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    _assert_same_buffers(reference, out)


def test_full_disk_keeps_committed_cycles(tmp_path, monkeypatch):
    writer = ShardWriter(tmp_path, 0, 0, 16, 50, attrs={"split": "train"})
    row = {
        name: np.zeros(
            shape if name not in ("features", "actions", "valid", "distance") else (16, *shape),
            dtype=dt,
        )
        for name, (dt, shape) in [
            (n, (v[0], tuple(51 if d == "steps+1" else d for d in v[1]))) for n, v in FIELDS.items()
        ]
    }
    for _ in range(8):
        writer.append(row)
    assert writer.committed == 8

    def no_space(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(type(writer.group["features"]), "append", no_space)
    for _ in range(7):
        writer.append(row)
    with pytest.raises(BufferError, match=r"disk full.*first 8 cycles are intact"):
        writer.append(row)
    monkeypatch.undo()
    again = ShardWriter(tmp_path, 0, 0, 16, 50, attrs={})
    assert again.committed == 8
    assert again.group["features"].shape[0] == 8


def test_dataset_reads_lazily(reference):
    from dse.data.dataset import CycleDataset

    ds = CycleDataset(reference, split="train")
    item = ds[0]
    assert item["features"].shape == (256, 15)
    assert item["valid"].dtype == __import__("torch").bool
    assert len(ds) == len(Buffer(reference).select("train"))
    with pytest.raises(ValueError, match="no cycles"):
        CycleDataset(reference, split="test", situations=[9])


def test_buffer_show_and_info_cli(reference, tmp_path):
    from dse.apps.cli import main

    assert main(["buffer", "info", str(reference)]) == 0
    png = tmp_path / "cycle.png"
    assert main(["buffer", "show", str(reference), "--cycle", "3", "--out", str(png)]) == 0
    assert png.stat().st_size > 10_000
    assert main(["buffer", "show", str(reference), "--cycle", "99999", "--out", str(png)]) == 2


def test_playback_config_validation():
    with pytest.raises(ValueError, match="policies must be a power of two"):
        PlaybackConfig(policies=1000)
    with pytest.raises(ValueError, match="min_future_s must be <= horizon_s"):
        PlaybackConfig(min_future_s=9.0)
    assert dse.NUM_FEATURES == 15


def test_explicit_segment_split_wins():
    scenario = {
        "segments": [
            {"id": 0, "s_start_m": 0.0, "s_end_m": 10.0, "situation": 4, "split": "test"},
            {"id": 1, "s_start_m": 10.0, "s_end_m": 20.0, "situation": 4},
        ]
    }
    assert segment_splits(scenario) == {0: "test", 1: "train"}


def test_cycles_carry_the_online_label_and_the_segment_label_apart(course, reference):
    """``situation`` is the online rule's label at the cycle (what models read),
    ``situation_hindsight`` the segment's; an old schema-1 buffer is refused, saying why."""
    path, _scenario, drives = course
    buf = Buffer(reference)
    core = dse.Scenario.load(str(path))
    pos = buf.select(None, include_filtered=True)
    block = buf.read(pos, ["time_s", "situation", "situation_hindsight", "drive_id"])
    for d, odo in enumerate(drives):
        online = online_situations(core, odo)
        m = block["drive_id"] == d
        sample = np.searchsorted(odo.t, block["time_s"][m] - 1e-9)
        np.testing.assert_array_equal(block["situation"][m], online[sample])
        np.testing.assert_array_equal(block["situation_hindsight"][m], odo.situation[sample])
    assert np.array_equal(buf.index["situation"], buf.read(pos, ["situation"])["situation"])
    assert buf.manifest["situation_rule"] == repr(dse._core.SituationParams())
    manifest = json.loads((reference / "manifest.json").read_text())
    old = reference.parent / "schema1"
    old.mkdir()
    (old / "manifest.json").write_text(json.dumps({**manifest, "schema_version": 1}))
    with pytest.raises(BufferError, match="read off the recorded future"):
        Buffer(old)


def test_a_buffer_opens_each_array_once_in_a_bounded_cache(reference, monkeypatch):
    """Reading the same cycles again (a streamed epoch's next pass) opens no array again; the
    cache keeps at most ARRAY_CACHE arrays, and a pickled buffer starts with an empty one."""
    import pickle

    import dse.data.buffer as buffer_module

    opened = []
    real = buffer_module._arr
    monkeypatch.setattr(buffer_module, "_arr", lambda g, name: opened.append(name) or real(g, name))
    buf = Buffer(reference)
    positions = buf.select("train")
    first = buf.read(positions, ["features", "valid"])
    n = len(opened)
    again = buf.read(positions, ["features", "valid"])
    assert len(opened) == n, "the second pass opened arrays again"
    np.testing.assert_array_equal(again["features"], first["features"])
    monkeypatch.setattr(buffer_module, "ARRAY_CACHE", 2)
    small = Buffer(reference)
    np.testing.assert_array_equal(
        small.read(positions, ["features"])["features"], first["features"]
    )
    assert len(small._arrays) == 2
    copy = pickle.loads(pickle.dumps(small))
    assert len(copy._arrays) == 0
    np.testing.assert_array_equal(copy.read(positions, ["valid"])["valid"], first["valid"])
