"""The planning-cycle buffer: chunked, compressed, append-only, resumable, lazily readable.

Layout (a directory; Zarr format 3 stores, zstd-compressed chunks)::

    BUFFER/
      manifest.json               schema version, planner / demonstration parameters, code version
      shards/d<drive>-s<segment>.zarr/   one drive segment: the unit of work
        features (n, P, 15) float32     actions (n, P, 8) float32
        valid (n, P) bool               distance (n, P) float32   d(zeta, pi), m
        demo_index, demo_distance, filtered, situation, situation_hindsight, segment_id,
        drive_id, split, ego_state (n, 6) float64, time_s, route_s, status, optimal_index   (n,)

``situation`` is the online label (``dse._core.SituationRule``: the map ahead, the other road
users now and the ego's past; what every model and per-situation switch reads);
``situation_hindsight`` the label of the drive segment, which for imported drives is read off the
recorded future (analysis only, never a model input).

Integrity: every chunk is zstd-compressed with a content checksum (a changed byte fails its
decode, reported as :class:`BufferError` naming the shard and field) and written even when it
holds only fill values, so a missing or empty chunk file is an error at open naming the shard,
field and chunk (:mod:`dse.data.chunks`). A finished shard records the SHA-256 of its files
(``sha256``) and a finished build lists every shard with its cycles and digest in the manifest
(``"shards"``, :func:`seal`): a missing or extra shard, or one with other cycles, is refused at
open; :func:`dse.data.buffer_verify.verify_buffer` (``dse buffer verify``) decodes every chunk and
compares every digest.

The sealed index: :func:`seal` also writes ``index.npz``, the :data:`INDEXED` per-cycle fields of
every shard in one file, with its SHA-256 and the shards and cycles it covers in the manifest
(``"index"``). :class:`Buffer` reads it instead of decoding those fields shard by shard (a
734-shard buffer opened in 20 s, most of it per-array overhead, and every export, evaluation and
training run opens it); an index that does not match its digest or the listed shards is not
used (a warning names it) and the fields are decoded from the shards.

Why Zarr and not HDF5: every chunk is its own file and the shard's progress (`committed`) is a
tiny JSON attribute written after the chunks it covers, so a run killed at any instant leaves a
store whose first `committed` cycles are intact; HDF5 keeps one file with internal metadata that a
kill in mid-write can corrupt as a whole. Zarr also reads lazily chunk by chunk and lets every
worker write its own shard without locks, which is the same unit a distributed engine would use.
"""

from __future__ import annotations

import errno
import json
import threading
import warnings
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import ZstdCodec

from dse.data.buffer_index import INDEX_FILE, read_index, write_index
from dse.data.chunks import ChunkError, check_chunks, shard_digest
from dse.util.io import atomic_write_json

__all__ = [
    "BUFFER_FORMAT",
    "BUFFER_SCHEMA_VERSION",
    "CHUNK_CYCLES",
    "FIELDS",
    "INDEXED",
    "INDEX_FILE",
    "PER_CYCLE",
    "PER_POLICY",
    "SITUATIONS",
    "SPLITS",
    "Buffer",
    "BufferError",
    "ShardWriter",
    "create_or_check_manifest",
    "field_dims",
    "read_manifest",
    "seal",
    "shard_name",
]

#: 3: checksummed chunks, every chunk written, shard digests (``sha256``) and the manifest's
#: ``"shards"`` list. 2: per-cycle online situation labels (``situation``) and
#: ``situation_hindsight``; in schema 1 ``situation`` was the segment's label (for imported drives
#: read from the recorded future).
BUFFER_SCHEMA_VERSION = 3
BUFFER_FORMAT = "dse-buffer"
CHUNK_CYCLES = 8  # cycles per chunk: the unit of durable progress and of lazy reads
SPLITS = {"train": 0, "test": 1}
#: Names of the situation ids of the online rule (``dse._core.SituationRule``) and of the
#: course pieces / imported segments (``situation_hindsight``).
SITUATIONS = {
    1: "turn",
    2: "stop/start + turn",
    3: "stop/start",
    4: "lane following",
}

# Per-cycle arrays: name -> (dtype, trailing shape given P).
PER_POLICY = {
    "features": ("float32", (15,)),
    "actions": ("float32", (8,)),
    "valid": ("bool", ()),
    "distance": ("float32", ()),
}
PER_CYCLE = {
    "demo_index": ("int32", ()),
    "demo_distance": ("float32", ()),
    "filtered": ("bool", ()),
    "situation": ("int8", ()),
    "situation_hindsight": ("int8", ()),
    "segment_id": ("int32", ()),
    "drive_id": ("int16", ()),
    "split": ("int8", ()),
    "ego_state": ("float64", (6,)),
    "time_s": ("float64", ()),
    "route_s": ("float32", ()),
    "status": ("int8", ()),
    "optimal_index": ("int32", ()),
    "human_path": ("float32", ("steps+1", 2)),  # the human's (x, y) at the step times, NaN past ζ
}
FIELDS: dict[str, tuple[str, tuple[int | str, ...]]] = {**PER_POLICY, **PER_CYCLE}
#: The per-cycle fields every Buffer keeps in memory (its ``index``).
INDEXED = ("split", "situation", "situation_hindsight", "segment_id", "drive_id", "filtered")
#: Chunks are written even when they hold only fill values (zarr skips those by default), so
#: that a missing chunk file is damage, never a block of zeros.
_WRITE_EVERY_CHUNK = {"array.write_empty_chunks": True}


def field_dims() -> list[tuple[str, int]]:
    """(name, number of axes) of every field, in :data:`FIELDS` order."""
    return [(n, (2 if n in PER_POLICY else 1) + len(spec)) for n, (_, spec) in FIELDS.items()]


class BufferError(ValueError):
    """A buffer that cannot be used: wrong schema, other parameters, damaged, or a failed write."""


# Open arrays a Buffer keeps (Buffer._array): about 1.5 KB each; every field of 900 shards.
ARRAY_CACHE = 16_384


def _arr(group: zarr.Group, name: str) -> zarr.Array:
    arr = group[name]
    if not isinstance(arr, zarr.Array):
        raise BufferError(f"{group.store_path}: {name} is not an array")
    return arr


def _int_attr_of(attrs: Any, key: str) -> int:
    value = attrs.get(key, 0)
    return int(value) if isinstance(value, (int, float)) else 0


def _int_attr(group: zarr.Group, key: str) -> int:
    return _int_attr_of(group.attrs, key)


def shard_name(drive_id: int, segment_id: int) -> str:
    return f"d{drive_id:02d}-s{segment_id:04d}.zarr"


def create_or_check_manifest(
    root: Path, manifest: dict[str, Any], defaults: dict[str, dict[str, Any]] | None = None
) -> dict[str, Any]:
    """Creates ``root/manifest.json``, or checks that an existing buffer was written with the same
    schema, parameters and inputs (``"inputs"``: content digests of the scenario and the drives),
    so that resuming appends compatible cycles of the same drives.

    ``defaults``: per dict-valued key (e.g. ``"playback"``), the values of entries that were added
    after a buffer was written; an existing manifest without them counts as holding these
    defaults (so a buffer written before the entry existed still resumes)."""
    root.mkdir(parents=True, exist_ok=True)
    path = root / "manifest.json"
    full = {"format": BUFFER_FORMAT, "schema_version": BUFFER_SCHEMA_VERSION, **manifest}
    if path.exists():
        existing = read_manifest(root)
        keys = (
            "planner",
            "demonstration",
            "playback",
            "policies",
            "steps",
            "scenarios",
            "expert",
            "inputs",
            "situation_rule",
            "features",
        )
        for key in keys:
            have = existing.get(key)
            if key == "inputs" and have is None and full.get(key) is not None:
                raise BufferError(
                    f"buffer {root} records no digests of its scenario and drives (written before "
                    "dse recorded them), so a resume cannot check that they are the same; write "
                    "to a new directory"
                )
            if key == "features" and have is None and full.get(key) is not None:
                raise BufferError(
                    f"buffer {root} records no feature definitions (written before dse recorded "
                    "them, with definition version 1, whose lon_velocity reference ignored what "
                    "is ahead), so its cycles cannot be resumed by this planner; write to a new "
                    "directory"
                )
            if defaults and key in defaults and isinstance(have, dict):
                have = {**defaults[key], **have}
            if have != full.get(key):
                where, old, new = first_difference(have, full.get(key), key)
                raise BufferError(
                    f"buffer {root} was written with other {key} (first difference at {where}: "
                    f"{_short(old)} != {_short(new)}); write to a new directory"
                )
        return existing
    (root / "shards").mkdir(exist_ok=True)
    atomic_write_json(path, full)
    return full


def first_difference(a: Any, b: Any, path: str) -> tuple[str, Any, Any]:
    """The first place where the JSON values ``a`` (the manifest's) and ``b`` (this build's)
    differ: (its path, as ``key.field[3].field``, a's value there, b's value there)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b or a[k] != b[k]:
                return first_difference(a.get(k, "<absent>"), b.get(k, "<absent>"), f"{path}.{k}")
    if isinstance(a, list) and isinstance(b, list):
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            if x != y:
                return first_difference(x, y, f"{path}[{i}]")
        if len(a) != len(b):
            return f"{path} (length)", f"{len(a)} entries", f"{len(b)} entries"
    return path, a, b


def _short(value: Any, limit: int = 160) -> str:
    """``repr(value)``, cut to ``limit`` characters (a manifest entry can be a list of drives)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


#: Why a buffer of an old schema version cannot be read.
_OLD_SCHEMAS = {
    1: " (schema 1 labelled every cycle with its segment's situation, which for imported "
    "drives was read off the recorded future; schema 2 labels it online)",
    2: " (schema 2 chunks carry no checksums, so damage to them could not be detected)",
}


def read_manifest(root: Path) -> dict[str, Any]:
    path = Path(root) / "manifest.json"
    if not path.exists():
        raise BufferError(f"{root} is not a dse buffer: {path} is missing")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise BufferError(f"{path} is not valid JSON: {err}") from None
    if manifest.get("format") != BUFFER_FORMAT:
        raise BufferError(
            f"{path}: format must be {BUFFER_FORMAT!r}, got {manifest.get('format')!r}"
        )
    version = manifest.get("schema_version")
    if version != BUFFER_SCHEMA_VERSION:
        why = _OLD_SCHEMAS.get(version, "") if isinstance(version, int) else ""
        raise BufferError(
            f"{path}: buffer schema version {version} is not supported by this dse "
            f"(expects {BUFFER_SCHEMA_VERSION}){why}; rebuild the buffer"
        )
    return manifest


class ShardWriter:
    """Appends cycles of one drive segment. Cycles are buffered in memory and written a chunk
    at a time; ``committed`` (a group attribute) advances only after the chunk's data is on disk.
    Reopening a partly written shard truncates to ``committed`` and resumes there."""

    def __init__(
        self,
        root: Path,
        drive_id: int,
        segment_id: int,
        policies: int,
        steps: int,
        attrs: dict[str, Any],
    ):
        self.path = Path(root) / "shards" / shard_name(drive_id, segment_id)
        self.policies = policies
        self._pending: list[dict[str, np.ndarray]] = []
        if self.path.exists():
            self.group = zarr.open_group(str(self.path), mode="r+")
            self.committed = _int_attr(self.group, "committed")
            for name in FIELDS:
                arr = _arr(self.group, name)
                if arr.shape[0] != self.committed:
                    # A kill between a chunk write and the commit: drop the uncommitted rows.
                    arr.resize((self.committed, *arr.shape[1:]))
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.group = zarr.open_group(str(self.path), mode="w")
            for name, (dtype, spec) in FIELDS.items():
                tail = tuple(steps + 1 if d == "steps+1" else int(d) for d in spec)
                shape: tuple[int, ...] = (0, policies, *tail) if name in PER_POLICY else (0, *tail)
                chunks = (CHUNK_CYCLES, *shape[1:])
                self.group.create_array(
                    name,
                    shape=shape,
                    chunks=chunks,
                    dtype=dtype,
                    compressors=ZstdCodec(level=0, checksum=True),
                )
            self.committed = 0
            self.group.attrs.update({**attrs, "committed": 0, "complete": False})

    @property
    def complete(self) -> bool:
        return bool(self.group.attrs.get("complete", False))

    def append(self, cycle: dict[str, Any]) -> None:
        """Queues one cycle (a dict with every name of FIELDS); writes when a chunk is full."""
        self._pending.append(cycle)
        if len(self._pending) >= CHUNK_CYCLES:
            self.flush()

    def flush(self) -> None:
        if not self._pending:
            return
        n = len(self._pending)
        try:
            with zarr.config.set(_WRITE_EVERY_CHUNK):
                for name, (dtype, _) in FIELDS.items():
                    batch = np.stack([np.asarray(c[name], dtype=dtype) for c in self._pending])
                    _arr(self.group, name).append(batch)
            self.group.attrs["committed"] = self.committed + n
        except OSError as err:
            disk = " (disk full)" if err.errno == errno.ENOSPC else ""
            raise BufferError(
                f"writing shard {self.path} failed{disk}: {err}; its first {self.committed} cycles "
                "are intact and a rerun resumes after them"
            ) from err
        self.committed += n
        self._pending.clear()

    def finish(self) -> None:
        """Writes the last cycles, the shard's digest (``sha256``) and marks it complete."""
        self.flush()
        digest = shard_digest(self.path, field_dims(), self.committed, CHUNK_CYCLES)
        self.group.attrs.update({"sha256": digest, "complete": True})


def seal(root: str | Path) -> dict[str, Any]:
    """Records every shard of the finished build at ``root`` with its cycles and digest in the
    manifest (``"shards"``), which :class:`Buffer` checks at open. Raises BufferError when a
    shard is incomplete. Returns the manifest."""
    root = Path(root)
    manifest = read_manifest(root)
    listed: dict[str, dict[str, Any]] = {}
    for path in sorted((root / "shards").glob("*.zarr")):
        attrs = zarr.open_group(str(path), mode="r").attrs
        if not attrs.get("complete") or not isinstance(attrs.get("sha256"), str):
            raise BufferError(f"buffer {root}: shard {path.name} is not complete; rerun the build")
        listed[path.name] = {"cycles": _int_attr_of(attrs, "committed"), "sha256": attrs["sha256"]}
    manifest["shards"] = listed
    manifest.pop("index", None)
    buffer = Buffer(root, manifest=manifest)  # no index listed: the fields from the shards
    counts = np.bincount(buffer.index["shard"], minlength=len(buffer.shards)).tolist()
    names = [p.name for p in buffer.shard_paths]
    manifest["index"] = write_index(root, {k: buffer.index[k] for k in INDEXED}, names, counts)
    atomic_write_json(root / "manifest.json", manifest)
    return manifest


class Buffer:
    """Read side: the manifest, the shards, and a small in-memory index of every cycle
    (:data:`INDEXED`: split, situation, situation_hindsight, segment, drive, filtered). Big
    arrays stay on disk until asked for."""

    def __init__(self, root: str | Path, manifest: dict[str, Any] | None = None):
        """Opens the buffer at ``root`` (``manifest``: the one to check it against, default the
        one on disk; :func:`seal` passes the listing it is about to write, with no index)."""
        self.root = Path(root)
        self.manifest = read_manifest(self.root) if manifest is None else manifest
        shard_dir = self.root / "shards"
        self.shard_paths = sorted(p for p in shard_dir.glob("*.zarr")) if shard_dir.exists() else []
        self._check_listed()
        self.shards = [zarr.open_group(str(p), mode="r") for p in self.shard_paths]
        self._arrays: OrderedDict[tuple[int, str], zarr.Array] = OrderedDict()
        self._arrays_lock = threading.Lock()
        counts = []
        for i, g in enumerate(self.shards):
            counts.append(_int_attr(g, "committed"))
            self._check_shard(i, counts[-1])
        sealed = self._sealed_index(counts)
        index: dict[str, list[np.ndarray]] = {"shard": [], "row": []}
        for i, n in enumerate(counts):
            index["shard"].append(np.full(n, i, dtype=np.int32))
            index["row"].append(np.arange(n, dtype=np.int32))
            for k in INDEXED if sealed is None else ():
                index.setdefault(k, []).append(self._decode(i, k, slice(0, n)))
        self.index = {
            k: (np.concatenate(v) if v else np.zeros(0, dtype=np.int32)) for k, v in index.items()
        }
        for k in INDEXED:
            self.index.setdefault(k, np.zeros(0, dtype=np.int32))
        self.index.update(sealed or {})

    def _sealed_index(self, counts: list[int]) -> dict[str, np.ndarray] | None:
        """The INDEXED fields from the sealed index (:func:`seal`), or None when the manifest
        lists none, or (with a warning naming the file) when it cannot be used."""
        names = [p.name for p in self.shard_paths]
        arrays, why = read_index(self.root, self.manifest.get("index"), names, counts, INDEXED)
        if why:
            warnings.warn(
                f"buffer {self.root}: the sealed index {self.root / INDEX_FILE} is not used "
                f"({why}); reading the per-cycle fields from the shards (slower; `dse buffer "
                "verify` checks the shards)",
                stacklevel=3,
            )
        return arrays

    def _check_listed(self) -> None:
        """A sealed build's shards (manifest ``"shards"``) are exactly the ones on disk."""
        listed = self.manifest.get("shards")
        if listed is None:
            return  # a build that has not finished yet (or was killed): nothing to compare
        have = {p.name for p in self.shard_paths}
        missing = sorted(set(listed) - have)
        extra = sorted(have - set(listed))
        if missing or extra:
            raise BufferError(
                f"buffer {self.root} is damaged: the manifest lists {len(listed)} shards, "
                + (f"missing on disk: {', '.join(missing[:5])}; " if missing else "")
                + (f"not in the manifest: {', '.join(extra[:5])}; " if extra else "")
                + "rerun the build into it (it rewrites missing shards) or rebuild"
            )

    def _check_shard(self, i: int, n: int) -> None:
        """Cycles as the manifest lists them, and every chunk file present and non-empty."""
        path = self.shard_paths[i]
        listed = self.manifest.get("shards")
        if listed is not None and int(listed[path.name].get("cycles", -1)) != n:
            raise BufferError(
                f"buffer shard {path} is damaged: it commits {n} cycles, the manifest lists "
                f"{listed[path.name].get('cycles')}"
            )
        try:
            check_chunks(path, field_dims(), n, CHUNK_CYCLES)
        except ChunkError as err:
            raise BufferError(str(err)) from None

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        del state["_arrays"], state["_arrays_lock"]  # a lock does not pickle; a cache need not
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._arrays = OrderedDict()
        self._arrays_lock = threading.Lock()

    def _array(self, shard: int, field: str) -> zarr.Array:
        """The open array ``field`` of shard ``shard``, from a bounded cache (ARRAY_CACHE):
        opening one reads its metadata, which every pass of a streamed epoch would otherwise
        pay again per shard and field. Safe from the stream's read-ahead thread."""
        key = (shard, field)
        with self._arrays_lock:
            arr = self._arrays.get(key)
            if arr is not None:
                self._arrays.move_to_end(key)
                return arr
        arr = _arr(self.shards[shard], field)
        with self._arrays_lock:
            self._arrays[key] = arr
            if len(self._arrays) > ARRAY_CACHE:
                self._arrays.popitem(last=False)
        return arr

    def _decode(self, shard: int, field: str, rows: slice) -> np.ndarray:
        """``field[rows]`` of shard ``shard``; a chunk that fails its checksum or decode is a
        BufferError naming the shard, the field and the rows."""
        try:
            return np.asarray(self._array(shard, field)[rows])
        except (RuntimeError, ValueError, OSError) as err:
            raise BufferError(
                f"buffer shard {self.shard_paths[shard]}: field {field!r}, cycles "
                f"{rows.start}..{rows.stop - 1}: a chunk cannot be read ({err}); the buffer is "
                "damaged (`dse buffer verify` checks every chunk)"
            ) from None

    @property
    def policies(self) -> int:
        return int(self.manifest["policies"])

    @property
    def multi_scenario(self) -> bool:
        """True for a buffer over many scenarios (``manifest["scenarios"]``, one per drive)."""
        return "scenarios" in self.manifest

    def situation_names(self) -> dict[int, str]:
        """Names of the situation ids (:data:`SITUATIONS`: one rule labels every buffer)."""
        return dict(SITUATIONS)

    def shard_attrs(self, position: int) -> dict[str, Any]:
        """The attributes of the shard holding cycle ``position`` (drive, segment, situation,
        split; in a multi-scenario buffer also ``scenario``, ``source``, ``group`` and
        ``local_segment_id``)."""
        if not 0 <= position < len(self):
            raise ValueError(f"cycle position must be in [0, {len(self)}), got {position}")
        return dict(self.shards[int(self.index["shard"][position])].attrs)

    def scenario_path(self, position: int) -> str:
        """The scenario JSON cycle ``position`` was planned in: the shard's ``scenario``
        attribute (multi-scenario buffers), else the manifest's single ``scenario``."""
        attrs = self.shard_attrs(position)
        path = attrs.get("scenario", self.manifest.get("scenario"))
        if not isinstance(path, str):
            raise BufferError(f"buffer {self.root}: no scenario recorded for cycle {position}")
        return path

    def __len__(self) -> int:
        return len(self.index["shard"])

    def select(
        self,
        split: str | None = None,
        situations: Sequence[int] | None = None,
        include_filtered: bool = False,
    ) -> np.ndarray:
        """Positions (into the index) of the cycles of a split / situations."""
        mask = np.ones(len(self), dtype=bool)
        if split is not None:
            if split not in SPLITS:
                raise ValueError(f"split must be one of {sorted(SPLITS)}, got {split!r}")
            mask &= self.index["split"] == SPLITS[split]
        if situations is not None:
            mask &= np.isin(self.index["situation"], list(situations))
        if not include_filtered:
            mask &= ~self.index["filtered"].astype(bool)
        return np.flatnonzero(mask)

    def read(self, positions: np.ndarray, fields: Sequence[str]) -> dict[str, np.ndarray]:
        """Loads ``fields`` of the cycles at ``positions`` (shard by shard, contiguous reads)."""
        for f in fields:
            if f not in FIELDS:
                raise ValueError(f"unknown buffer field {f!r}, expected one of {sorted(FIELDS)}")
        positions = np.asarray(positions, dtype=np.int64)
        out: dict[str, np.ndarray] = {}
        shard_of = self.index["shard"][positions]
        row_of = self.index["row"][positions]
        for f in fields:
            tail = self._array(0, f).shape[1:] if self.shards else ()
            out[f] = np.empty((len(positions), *tail), dtype=FIELDS[f][0])
        for s in np.unique(shard_of):
            sel = np.flatnonzero(shard_of == s)
            rows = row_of[sel]
            lo, hi = int(rows.min()), int(rows.max()) + 1
            for f in fields:
                block = self._decode(int(s), f, slice(lo, hi))
                out[f][sel] = block[rows - lo]
        return out

    def info(self) -> dict[str, Any]:
        """Counts per split and situation, filtered demonstrations, size on disk."""
        idx = self.index
        names = self.situation_names()
        per: dict[str, Any] = {}
        for split_name, split_id in SPLITS.items():
            m = idx["split"] == split_id
            per[split_name] = {
                "cycles": int(m.sum()),
                "filtered": int((idx["filtered"].astype(bool) & m).sum()),
                "segments": len(np.unique(idx["segment_id"][m])),
                "by_situation": {
                    names.get(int(s), str(s)): int(((idx["situation"] == s) & m).sum())
                    for s in sorted(np.unique(idx["situation"]))
                },
            }
        size = sum(f.stat().st_size for f in self.root.rglob("*") if f.is_file())
        total = len(self)
        filtered = int(idx["filtered"].astype(bool).sum())
        pairs = zip(self.shard_paths, self.shards, strict=True)
        incomplete = [p.name for p, g in pairs if not g.attrs.get("complete")]
        return {
            "buffer": str(self.root),
            "schema_version": self.manifest["schema_version"],
            "policies": self.policies,
            "cycles": total,
            "filtered": filtered,
            "filtered_rate": filtered / total if total else 0.0,
            "drives": len(np.unique(idx["drive_id"])) if total else 0,
            "scenarios": len(self.manifest["scenarios"]) if self.multi_scenario else 1,
            "shards": len(self.shards),
            "incomplete_shards": incomplete,
            "splits": per,
            "size_on_disk_mb": size / 1e6,
            "code_version": self.manifest.get("code_version"),
        }
