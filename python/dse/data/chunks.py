"""The files of a buffer shard's arrays: where every chunk lives, that none is missing or empty,
and the shard's content digest.

A shard (``shards/d<drive>-s<segment>.zarr``) holds one Zarr format 3 array per field; the
chunk of rows ``[8 k, 8 k + 8)`` of array ``name`` is the file ``<name>/c/<k>/0[/0...]`` (the
default chunk key encoding, one chunk across every trailing axis). Every chunk is zstd-compressed
with a content checksum, so a changed byte fails its decode; the digest (SHA-256 over every
array's metadata and chunk files, in a fixed order) lets ``dse buffer verify`` compare a whole
shard with what the build wrote, including a chunk replaced by another valid one.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable
from pathlib import Path

__all__ = ["ChunkError", "check_chunks", "chunk_files", "shard_digest"]


class ChunkError(ValueError):
    """A chunk file of a shard is missing or empty (the message names shard, field and chunk)."""


def chunk_files(shard: Path, name: str, rows: int, ndim: int, chunk_rows: int) -> list[Path]:
    """The chunk files array ``name`` of ``shard`` must have for its first ``rows`` rows."""
    tail = "/".join("0" for _ in range(ndim - 1))
    base = shard / name / "c"
    count = math.ceil(rows / chunk_rows)
    return [base / (f"{k}/{tail}" if tail else str(k)) for k in range(count)]


def check_chunks(
    shard: Path, fields: Iterable[tuple[str, int]], rows: int, chunk_rows: int
) -> None:
    """Raises ChunkError naming the shard, the field and the chunk when a chunk file that the
    first ``rows`` rows need is missing or 0 bytes long. ``fields``: (name, number of axes)."""
    for name, ndim in fields:
        for k, path in enumerate(chunk_files(shard, name, rows, ndim, chunk_rows)):
            try:
                size = path.stat().st_size
            except FileNotFoundError:
                raise ChunkError(
                    f"buffer shard {shard}: field {name!r}, chunk {k} (rows {k * chunk_rows}.."
                    f"{min(rows, (k + 1) * chunk_rows) - 1} of {rows}): file {path} is missing; "
                    "the buffer is damaged (delete the shard and rerun the build to rewrite it)"
                ) from None
            if size == 0:
                raise ChunkError(
                    f"buffer shard {shard}: field {name!r}, chunk {k}: file {path} is empty "
                    "(0 bytes); the buffer is damaged (delete the shard and rerun the build "
                    "to rewrite it)"
                )


def shard_digest(shard: Path, fields: Iterable[tuple[str, int]], rows: int, chunk_rows: int) -> str:
    """SHA-256 (hex) over every field's array metadata (``<name>/zarr.json``) and its chunk
    files for the first ``rows`` rows, fields in the given order. Raises ChunkError for a
    missing chunk."""
    h = hashlib.sha256()
    for name, ndim in fields:
        h.update(name.encode() + b"\0")
        h.update((shard / name / "zarr.json").read_bytes())
        for path in chunk_files(shard, name, rows, ndim, chunk_rows):
            try:
                data = path.read_bytes()
            except FileNotFoundError:
                raise ChunkError(
                    f"buffer shard {shard}: field {name!r}: {path} is missing"
                ) from None
            h.update(len(data).to_bytes(8, "little"))
            h.update(data)
    return h.hexdigest()
