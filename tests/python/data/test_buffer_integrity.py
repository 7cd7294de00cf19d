"""A damaged buffer is never read as data: checksummed chunks, missing / empty chunk files,
shards missing from a sealed build, ``dse buffer verify``."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from dse.data.buffer import CHUNK_CYCLES, Buffer, BufferError, field_dims
from dse.data.buffer_verify import verify_buffer
from dse.data.chunks import chunk_files
from dse.data.scenario import write_scenario
from dse.sim.course import default_course
from dse.sim.driver import DriverStyle, drive
from dse.sim.playback import PlaybackConfig, build_buffer

CONFIG = PlaybackConfig(policies=64)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("integrity")
    scenario = default_course()
    path = root / "course.json"
    write_scenario(scenario, path)
    drives = [drive(scenario, DriverStyle.calm(), seed=0, max_time_s=30.0)]
    out = root / "buffer"
    build_buffer(path, scenario, drives, out, CONFIG, workers=1, progress=False)
    return path, scenario, drives, out


@pytest.fixture
def buffer(built, tmp_path):
    copy = tmp_path / "buffer"
    shutil.copytree(built[3], copy)
    return copy


def _feature_chunk(buffer):
    shard = sorted((buffer / "shards").glob("*.zarr"))[0]
    ndim = dict(field_dims())["features"]
    return shard, chunk_files(shard, "features", CHUNK_CYCLES, ndim, CHUNK_CYCLES)[0]


def test_the_build_seals_every_shard_with_its_cycles_and_digest(buffer):
    manifest = json.loads((buffer / "manifest.json").read_text())
    shards = sorted(p.name for p in (buffer / "shards").glob("*.zarr"))
    assert sorted(manifest["shards"]) == shards
    buf = Buffer(buffer)
    assert sum(s["cycles"] for s in manifest["shards"].values()) == len(buf)
    for g, p in zip(buf.shards, buf.shard_paths, strict=True):
        assert manifest["shards"][p.name]["sha256"] == g.attrs["sha256"]
    result = verify_buffer(buffer, progress=False)
    assert result == {**result, "damaged": {}, "intact": len(shards), "sealed": True}


def test_a_chunk_of_fill_values_is_written(buffer):
    # ``split`` of a drive's first chunk is all zeros (train), which zarr would not write.
    shard = sorted((buffer / "shards").glob("*.zarr"))[0]
    buf = Buffer(buffer)
    rows = int(buf.shards[0].attrs["committed"])
    for name, ndim in field_dims():
        for path in chunk_files(shard, name, rows, ndim, CHUNK_CYCLES):
            assert path.stat().st_size > 0, path


def test_every_flipped_bit_of_a_feature_chunk_is_detected(buffer):
    shard, chunk = _feature_chunk(buffer)
    original = chunk.read_bytes()
    rng = np.random.default_rng(0)
    read_errors = 0
    flips = rng.integers(0, len(original) * 8, size=24)  # each flip verifies the whole buffer
    for bit in flips:
        damaged = bytearray(original)
        damaged[bit // 8] ^= 1 << (bit % 8)
        chunk.write_bytes(bytes(damaged))
        try:
            Buffer(buffer).read(np.arange(CHUNK_CYCLES), ["features"])
        except BufferError as err:
            assert shard.name in str(err) and "'features'" in str(err)
            read_errors += 1
        result = verify_buffer(buffer, progress=False)
        assert list(result["damaged"]) == [shard.name], bit
    chunk.write_bytes(original)
    assert verify_buffer(buffer, progress=False)["damaged"] == {}
    # The zstd checksum catches a flip on read (a flip of the frame's checksum flag may not be).
    assert read_errors >= len(flips) - 2


def test_a_missing_chunk_is_an_error_naming_shard_field_and_chunk(buffer):
    shard, chunk = _feature_chunk(buffer)
    chunk.unlink()
    with pytest.raises(BufferError, match=rf"{shard.name}.*'features', chunk 0 .*missing"):
        Buffer(buffer)
    assert shard.name in verify_buffer(buffer, progress=False)["damaged"]


def test_an_empty_chunk_is_an_error_naming_the_shard(buffer):
    shard, chunk = _feature_chunk(buffer)
    chunk.write_bytes(b"")
    with pytest.raises(BufferError, match=rf"{shard.name}.*'features', chunk 0.*empty"):
        Buffer(buffer)


def test_a_missing_shard_is_refused_and_a_rerun_rewrites_it(built, buffer):
    path, scenario, drives, _ = built
    before = Buffer(buffer).read(np.arange(len(Buffer(buffer))), ["features", "demo_index"])
    shard = sorted((buffer / "shards").glob("*.zarr"))[-1]
    shutil.rmtree(shard)
    with pytest.raises(BufferError, match=rf"missing on disk: {shard.name}"):
        Buffer(buffer)
    assert verify_buffer(buffer, progress=False)["damaged"] == {
        shard.name: ["listed in the manifest, missing on disk"]
    }
    build_buffer(path, scenario, drives, buffer, CONFIG, workers=1, progress=False)
    after = Buffer(buffer).read(np.arange(len(Buffer(buffer))), ["features", "demo_index"])
    for k in before:
        np.testing.assert_array_equal(before[k], after[k])
    assert verify_buffer(buffer, progress=False)["damaged"] == {}


def test_a_shard_committing_other_cycles_than_listed_is_refused(buffer):
    manifest_path = buffer / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    name = sorted(manifest["shards"])[0]
    manifest["shards"][name]["cycles"] += 1
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(BufferError, match=rf"{name} is damaged: it commits"):
        Buffer(buffer)


def test_dse_buffer_verify_exits_1_naming_the_damaged_shard(buffer):
    cmd = [sys.executable, "-m", "dse.apps.cli", "buffer", "verify", str(buffer)]
    ok = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["damaged"] == {}
    shard, chunk = _feature_chunk(buffer)
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0x10
    chunk.write_bytes(bytes(data))
    bad = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1
    assert shard.name in bad.stderr and "1 of" in bad.stderr
    assert "Traceback" not in bad.stderr
