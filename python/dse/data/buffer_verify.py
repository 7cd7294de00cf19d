"""``dse buffer verify``: every chunk of every shard decoded (its zstd checksum checked) and every
shard's digest compared with the one its build recorded (shard ``sha256`` and the manifest's
``"shards"`` list), and the sealed index (``index.npz``) compared with the fields it copies."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from tqdm import tqdm

from dse.data.buffer import (
    CHUNK_CYCLES,
    FIELDS,
    INDEX_FILE,
    INDEXED,
    Buffer,
    BufferError,
    field_dims,
    read_manifest,
)
from dse.data.chunks import ChunkError, check_chunks, shard_digest

__all__ = ["verify_buffer"]


#: Cycles verify decodes per read: 32 chunks (a 2,048-policy features block is about 31 MB),
#: so memory stays bounded however large a shard is, and zarr's per-read cost is paid 32 times
#: less often than chunk by chunk.
_BLOCK = 32 * CHUNK_CYCLES


def _committed(group: zarr.Group) -> int:
    value = group.attrs.get("committed", 0)
    return int(value) if isinstance(value, (int, float)) else 0


def _shard_problems(path: Path, listed: dict[str, Any] | None) -> list[str]:
    """What is wrong with one shard ([] when it is intact)."""
    try:
        group = zarr.open_group(str(path), mode="r")
    except Exception as err:  # zarr raises several types for damaged metadata
        return [f"its metadata cannot be read ({err})"]
    n = _committed(group)
    problems: list[str] = []
    if not group.attrs.get("complete"):
        problems.append(f"incomplete ({n} cycles committed): rerun the build to finish it")
    if listed is not None and int(listed.get("cycles", -1)) != n:
        problems.append(f"commits {n} cycles, the manifest lists {listed.get('cycles')}")
    try:
        check_chunks(path, field_dims(), n, CHUNK_CYCLES)
    except ChunkError as err:
        return [*problems, str(err)]
    for name in FIELDS:
        lo = 0
        try:
            arr = group[name]
            assert isinstance(arr, zarr.Array)
            if arr.shape[0] < n:
                problems.append(f"field {name!r} holds {arr.shape[0]} rows, {n} committed")
                continue
            for start in range(0, n, _BLOCK):
                end = min(n, start + _BLOCK)
                try:  # a block of chunks in one read (zarr decodes them concurrently) ...
                    np.asarray(arr[start:end])
                except Exception as block:  # ... one by one only to name the one that fails
                    for lo in range(start, end, CHUNK_CYCLES):
                        np.asarray(arr[lo : min(end, lo + CHUNK_CYCLES)])
                    lo = start
                    raise RuntimeError(f"decodes by chunk, not as a block ({block})") from block
        except Exception as err:  # a checksum mismatch is a RuntimeError, bad metadata others
            problems.append(f"field {name!r}: chunk at cycle {lo} fails to decode ({err})")
    if problems:
        return problems
    digest = shard_digest(path, field_dims(), n, CHUNK_CYCLES)
    recorded = group.attrs.get("sha256")
    if recorded is None:
        problems.append("no digest recorded (the build did not finish this shard)")
    elif digest != recorded:
        problems.append("its files differ from the digest recorded when it was written")
    if listed is not None and digest != listed.get("sha256"):
        problems.append("its files differ from the digest the manifest lists")
    return problems


def _index_problems(root: Path, manifest: dict[str, Any]) -> list[str]:
    """What is wrong with the sealed index of the buffer at ``root``: not readable as listed
    (the reason Buffer would warn with), or fields that differ from the shards' own."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sealed = Buffer(root, manifest=manifest)
    if caught:
        return [str(w.message) for w in caught]
    decoded = Buffer(root, manifest={k: v for k, v in manifest.items() if k != "index"})
    return [
        f"field {k!r} differs from the shards' ({int(np.sum(sealed.index[k] != decoded.index[k]))}"
        " cycles)"
        for k in INDEXED
        if not np.array_equal(sealed.index[k], decoded.index[k])
    ]


def verify_buffer(
    root: str | Path, progress: bool = True, report: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Checks every shard of the buffer at ``root``; returns ``{"buffer", "shards", "intact",
    "damaged": {shard name: [problems]}, "sealed"}`` (``sealed``: the manifest lists the build's
    shards, so a missing shard is detected). Raises BufferError when ``root`` is no buffer."""
    root = Path(root)
    manifest = read_manifest(root)
    listed_all = manifest.get("shards")
    shard_dir = root / "shards"
    paths = sorted(shard_dir.glob("*.zarr")) if shard_dir.exists() else []
    damaged: dict[str, list[str]] = {}
    if listed_all is not None:
        for name in sorted(set(listed_all) - {p.name for p in paths}):
            damaged[name] = ["listed in the manifest, missing on disk"]
    for path in tqdm(paths, desc="buffer verify", unit="shard", disable=not progress):
        listed = listed_all.get(path.name) if listed_all is not None else None
        if listed_all is not None and listed is None:
            damaged[path.name] = ["on disk, not in the manifest's list of the build's shards"]
            continue
        problems = _shard_problems(path, listed)
        if problems:
            damaged[path.name] = problems
            if report is not None:
                report(f"{path.name}: {'; '.join(problems)}")
    if not paths and listed_all is None:
        raise BufferError(f"{root}: the buffer holds no shards")
    if isinstance(manifest.get("index"), dict) and not damaged:
        problems = _index_problems(root, manifest)
        if problems:
            damaged[INDEX_FILE] = problems
            if report is not None:
                report(f"{INDEX_FILE}: {'; '.join(problems)}")
    return {
        "buffer": str(root),
        "shards": len(paths),
        "intact": len(paths) - sum(1 for n in damaged if (shard_dir / n).exists()),
        "damaged": damaged,
        "sealed": listed_all is not None,
    }
