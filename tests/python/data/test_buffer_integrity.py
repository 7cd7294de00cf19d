"""A damaged buffer is never read as data: checksummed chunks, missing / empty chunk files,
shards missing from a sealed build, ``dse buffer verify``."""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from dse.data.buffer import CHUNK_CYCLES, INDEX_FILE, INDEXED, Buffer, BufferError, field_dims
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


def _feature_chunk(buffer, k=0):
    """The first shard and the file of its features chunk ``k``."""
    shard = sorted((buffer / "shards").glob("*.zarr"))[0]
    ndim = dict(field_dims())["features"]
    return shard, chunk_files(shard, "features", (k + 1) * CHUNK_CYCLES, ndim, CHUNK_CYCLES)[k]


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


def _decoded_index(buffer):
    """The per-cycle index decoded from the shards (the manifest's sealed index left out)."""
    manifest = json.loads((buffer / "manifest.json").read_text())
    return Buffer(buffer, manifest={k: v for k, v in manifest.items() if k != "index"}).index


def test_the_sealed_index_holds_the_shards_fields_and_is_what_a_buffer_reads(buffer, monkeypatch):
    manifest = json.loads((buffer / "manifest.json").read_text())
    assert manifest["index"]["file"] == INDEX_FILE and (buffer / INDEX_FILE).is_file()
    assert manifest["index"]["shards"] == sorted(manifest["shards"])
    decoded = _decoded_index(buffer)
    # Opening a sealed buffer decodes none of the indexed fields shard by shard.
    decodes = []
    real = Buffer._decode
    monkeypatch.setattr(
        Buffer, "_decode", lambda self, i, k, rows: decodes.append(k) or real(self, i, k, rows)
    )
    sealed = Buffer(buffer)
    assert decodes == []
    assert set(sealed.index) == set(decoded)
    for k in decoded:
        np.testing.assert_array_equal(sealed.index[k], decoded[k])
        assert sealed.index[k].dtype == decoded[k].dtype, k


@pytest.mark.parametrize("damage", ["bytes", "missing", "cycles"])
def test_a_damaged_sealed_index_is_not_used_and_verify_names_it(buffer, damage):
    manifest_path = buffer / "manifest.json"
    if damage == "bytes":
        data = bytearray((buffer / INDEX_FILE).read_bytes())
        data[len(data) // 2] ^= 0x01
        (buffer / INDEX_FILE).write_bytes(bytes(data))
        why = "SHA-256 differs"
    elif damage == "missing":
        (buffer / INDEX_FILE).unlink()
        why = "file is missing"
    else:  # an index of another build's cycles
        manifest = json.loads(manifest_path.read_text())
        manifest["index"]["cycles"][0] += 1
        manifest_path.write_text(json.dumps(manifest))
        why = "other shards or cycles"
    with pytest.warns(UserWarning, match=rf"{INDEX_FILE} is not used \(.*{why}"):
        opened = Buffer(buffer)
    decoded = _decoded_index(buffer)
    for k in INDEXED:  # the fields come from the shards instead: nothing silently wrong
        np.testing.assert_array_equal(opened.index[k], decoded[k])
    result = verify_buffer(buffer, progress=False)
    assert list(result["damaged"]) == [INDEX_FILE]
    assert why in result["damaged"][INDEX_FILE][0]
    if damage == "bytes":
        cmd = [sys.executable, "-m", "dse.apps.cli", "buffer", "verify", str(buffer)]
        bad = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert bad.returncode == 1
        assert f"the sealed index {INDEX_FILE} damaged" in bad.stderr and "0 of" not in bad.stderr


def test_verify_finds_a_sealed_index_that_disagrees_with_the_shards(buffer):
    """An index rewritten with a consistent digest but other labels (the digest only proves the
    file is the one sealed): verify compares it with the shards' own fields."""
    with np.load(buffer / INDEX_FILE) as npz:
        arrays = {k: np.array(npz[k]) for k in npz.files}
    arrays["situation"][0] = (arrays["situation"][0] % 4) + 1
    data = io.BytesIO()
    np.savez(data, **arrays)
    (buffer / INDEX_FILE).write_bytes(data.getvalue())
    manifest = json.loads((buffer / "manifest.json").read_text())
    manifest["index"]["sha256"] = hashlib.sha256(data.getvalue()).hexdigest()
    (buffer / "manifest.json").write_text(json.dumps(manifest))
    result = verify_buffer(buffer, progress=False)
    why = "field 'situation' differs from the shards' (1 cycles)"
    assert result["damaged"] == {INDEX_FILE: [why]}


def test_verify_names_a_damaged_chunk_inside_a_later_block(buffer, monkeypatch):
    # verify decodes blocks of chunks; a damaged chunk in the second block is still named.
    import dse.data.buffer_verify as bv

    monkeypatch.setattr(bv, "_BLOCK", 2 * CHUNK_CYCLES)
    shard, chunk = _feature_chunk(buffer, 3)
    damaged = bytearray(chunk.read_bytes())
    damaged[len(damaged) // 2] ^= 0xFF
    chunk.write_bytes(bytes(damaged))
    problems = verify_buffer(buffer, progress=False)["damaged"][shard.name]
    assert any(f"'features': chunk at cycle {3 * CHUNK_CYCLES} fails" in p for p in problems)
