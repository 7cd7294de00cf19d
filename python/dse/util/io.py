"""Atomic file writes: a file is written to a temporary sibling and renamed into place
(``os.replace``), so a reader (or a killed run that resumes) sees the old file or the new one,
never a torn one. The one home of this pattern: every writer of the package calls these."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

__all__ = [
    "atomic_open",
    "atomic_path",
    "atomic_write_json",
    "atomic_write_text",
    "temporary_path",
]


def temporary_path(path: str | os.PathLike[str]) -> Path:
    """The temporary sibling ``FILE.tmp`` that :func:`atomic_open` writes before the rename."""
    p = Path(path)
    return p.with_name(p.name + ".tmp")


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yields the temporary sibling ``FILE.tmp`` for a writer that takes a path (``torch.save``,
    a library's own writer); on a clean exit it is renamed to ``path``, on an exception it is
    removed and ``path`` is left as it was."""
    target = Path(path)
    tmp = temporary_path(target)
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
