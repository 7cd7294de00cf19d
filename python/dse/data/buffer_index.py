"""The sealed index of a buffer (``BUFFER/index.npz``): the per-cycle fields every
:class:`dse.data.buffer.Buffer` keeps in memory (``INDEXED``), of every shard in one file, written
when a build is sealed (:func:`dse.data.buffer.seal`) and listed in the manifest (``"index"``:
the file, its SHA-256, the shards in order and their cycles). Opening a buffer reads it instead of
decoding six small arrays per shard (20 s for a 734-shard buffer, most of it per-array overhead).
An index that does not match its digest, or lists other shards or cycles than the buffer holds,
is not used: :func:`read_index` says why and the fields are decoded from the shards.
"""

from __future__ import annotations

import hashlib
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dse.util.io import atomic_open

__all__ = ["INDEX_FILE", "read_index", "write_index"]

INDEX_FILE = "index.npz"


def write_index(
    root: Path, arrays: dict[str, np.ndarray], shards: Sequence[str], cycles: Sequence[int]
) -> dict[str, Any]:
    """Writes ``root/INDEX_FILE`` holding ``arrays`` (the fields of ``shards``, which hold
    ``cycles`` cycles each, concatenated in that order) atomically; returns its manifest entry."""
    data = io.BytesIO()
    np.savez(data, allow_pickle=False, **{k: np.asarray(v) for k, v in arrays.items()})
    payload = data.getvalue()
    with atomic_open(Path(root) / INDEX_FILE, "wb") as fh:
        fh.write(payload)
    return {
        "file": INDEX_FILE,
        "sha256": hashlib.sha256(payload).hexdigest(),
        "shards": list(shards),
        "cycles": [int(n) for n in cycles],
    }


def read_index(
    root: Path,
    entry: Any,
    shards: Sequence[str],
    cycles: Sequence[int],
    fields: Sequence[str],
) -> tuple[dict[str, np.ndarray] | None, str]:
    """The ``fields`` of the index that the manifest's ``entry`` lists, for a buffer whose
    ``shards`` hold ``cycles``: (arrays, "") when it can be used, (None, "") when the manifest
    lists no index (a buffer sealed before there was one), (None, why) when it cannot be."""
    if not isinstance(entry, dict):
        return None, ""
    path = Path(root) / INDEX_FILE
    if entry.get("shards") != list(shards) or entry.get("cycles") != list(cycles):
        return None, "it lists other shards or cycles than the buffer holds"
    if not path.is_file():
        return None, "the file is missing"
    payload = path.read_bytes()
    if hashlib.sha256(payload).hexdigest() != entry.get("sha256"):
        return None, "its SHA-256 differs from the manifest's"
    try:
        with np.load(io.BytesIO(payload), allow_pickle=False) as npz:
            arrays = {k: np.asarray(npz[k]) for k in fields if k in npz.files}
    except (OSError, ValueError) as err:
        return None, f"it cannot be read ({err})"
    total = sum(cycles)
    if set(arrays) != set(fields) or any(len(a) != total for a in arrays.values()):
        return None, f"it does not hold the fields {list(fields)} of {total} cycles"
    return arrays, ""
