"""Atomic file writes: a file is written to a temporary sibling and renamed into place
(``os.replace``), so a reader (or a killed run that resumes) sees the old file or the new one,
never a torn one. The one home of this pattern: every writer of the package calls these.

And the one JSON file reader (:func:`read_json`), the twin of the C++ ``read_json_file``
(cpp/include/dse/json_file.hpp): a bad file is a ValueError naming the file and the problem."""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from itertools import accumulate
from pathlib import Path
from typing import IO, Any

__all__ = [
    "MAX_JSON_DEPTH",
    "atomic_open",
    "atomic_path",
    "atomic_write_json",
    "atomic_write_text",
    "decode_utf8",
    "file_digest",
    "parse_json_text",
    "read_json",
    "temporary_path",
    "tree_digest",
]

#: Deepest nesting of arrays and objects a JSON file may have (the C++ ``kMaxJsonDepth``):
#: deeper input is refused before ``json.loads`` recurses into it (RecursionError).
MAX_JSON_DEPTH = 64

# A JSON string (its escapes included) and the brackets outside strings: the depth check.
_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"')
_NOT_BRACKET = re.compile(r"[^\[\]{}]+")
_NESTING = {"[": 1, "{": 1, "]": -1, "}": -1}


def temporary_path(path: str | os.PathLike[str], suffix: str = "") -> Path:
    """The temporary sibling ``FILE.tmp`` that :func:`atomic_open` writes before the rename
    (``FILE.tmp<suffix>`` for a reader that goes by the suffix)."""
    p = Path(path)
    return p.with_name(p.name + ".tmp" + suffix)


@contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str = "") -> Iterator[Path]:
    """Yields the temporary sibling ``FILE.tmp`` (``FILE.tmp<suffix>``) for a writer that takes
    a path (``torch.save``, a library's own writer); on a clean exit it is renamed to ``path``,
    on an exception it is removed and ``path`` is left as it was."""
    target = Path(path)
    tmp = temporary_path(target, suffix)
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO[Any]]:
    """Opens ``FILE.tmp`` for writing (``mode`` "w" or "wb"); on a clean exit the file is
    flushed, synced and renamed to ``path`` (:func:`atomic_path`); on an exception it is removed
    and ``path`` is left as it was."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open(): mode must be 'w' or 'wb', got {mode!r}")
    text = "b" not in mode
    with (
        atomic_path(path) as tmp,
        open(tmp, mode, encoding="utf-8" if text else None, newline="" if text else None) as fh,
    ):
        yield fh
        fh.flush()
        os.fsync(fh.fileno())


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Writes ``text`` (UTF-8) to ``path`` atomically. Returns the path."""
    with atomic_open(path, "w") as fh:
        fh.write(text)
    return Path(path)


def atomic_write_json(
    path: str | os.PathLike[str], payload: Any, *, indent: int | None = 2, **dump: Any
) -> Path:
    """Writes ``payload`` as JSON (``indent``, a trailing newline) to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(payload, indent=indent, **dump) + "\n")


def read_json(path: str | os.PathLike[str], *, where: str | None = None) -> Any:
    """The JSON document in ``path``. ValueError ``"<where>: <problem>"`` (``where``: the path
    unless given) when the file is missing or unreadable, a directory, empty, or not what
    :func:`parse_json_text` accepts."""
    p = Path(path)
    name = str(p) if where is None else where
    if p.is_dir():
        raise ValueError(f"{name}: is a directory, not a file")
    try:
        data = p.read_bytes()
    except OSError as e:
        raise ValueError(f"{name}: cannot read the file: {e.strerror or e}") from None
    if not data:
        raise ValueError(f"{name}: is empty (0 bytes)")
    return parse_json_text(data, name)


def decode_utf8(data: bytes, where: str) -> str:
    """``data`` as UTF-8 text; ValueError ``"<where>: is not UTF-8 text: byte 0x.. at line L,
    column C"`` otherwise."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        column = e.start - (data.rfind(b"\n", 0, e.start) + 1) + 1
        raise ValueError(
            f"{where}: is not UTF-8 text: byte 0x{data[e.start]:02x} at line {line}, "
            f"column {column}"
        ) from None


def parse_json_text(data: bytes | str, where: str) -> Any:
    """Parses ``data``; ValueError ``"<where>: <problem>"`` when it is not UTF-8, nests arrays
    and objects deeper than :data:`MAX_JSON_DEPTH`, is malformed, or repeats a key in an
    object (``json.loads`` keeps the last one silently)."""
    text = decode_utf8(data, where) if isinstance(data, bytes) else data
    # The nesting depth after each bracket outside strings (running sums in C: a scenario's
    # trajectories hold thousands of brackets).
    brackets = _NOT_BRACKET.sub("", _STRING.sub("", text))
    if max(accumulate(map(_NESTING.__getitem__, brackets)), default=0) > MAX_JSON_DEPTH:
        raise ValueError(f"{where}: arrays and objects nest deeper than {MAX_JSON_DEPTH} levels")

    def unique(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in pairs:
            if key in out:
                raise ValueError(
                    f"{where}: duplicate key {json.dumps(key)} in an object (each key may "
                    "appear once)"
                )
            out[key] = value
        return out

    try:
        return json.loads(text, object_pairs_hook=unique)
    except json.JSONDecodeError as e:
        raise ValueError(f"{where}: malformed JSON: {e}") from None


def file_digest(path: Path) -> str:
    """The first 16 hex digits of the SHA-256 of the file ``path``'s bytes (a stamp of what a
    cached output was made from)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def tree_digest(root: Path, skip: Sequence[str] = (), suffixes: Sequence[str] = ()) -> str:
    """The first 16 hex digits of the SHA-256 of every file below ``root`` (by relative path and
    bytes): a stamp of a folder an output was made from. ``skip``: names of folders and files
    left out wherever they occur; ``suffixes``: only files ending so (all where empty).
    ``__pycache__`` folders are always left out."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root)
        if any(part in skip or part == "__pycache__" for part in rel.parts):
            continue
        if not path.is_file() or (suffixes and not path.name.endswith(tuple(suffixes))):
            continue
        data = path.read_bytes()
        h.update(f"{rel.as_posix()}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()[:16]
