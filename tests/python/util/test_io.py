"""Atomic writes (dse.util.io): a failed write leaves the old file and no temporary behind."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dse.util.io import (
    atomic_open,
    atomic_path,
    atomic_write_json,
    atomic_write_text,
    temporary_path,
)


def test_write_text_and_json_replace_the_file(tmp_path: Path) -> None:
    path = tmp_path / "a.json"
    atomic_write_text(path, "old\n")
    atomic_write_json(path, {"x": [1, 2]})
    assert json.loads(path.read_text()) == {"x": [1, 2]}
    assert path.read_text().endswith("\n")
    assert not temporary_path(path).exists()


@pytest.mark.parametrize("mode", ["w", "wb"])
def test_a_failed_write_keeps_the_old_file(tmp_path: Path, mode: str) -> None:
    path = tmp_path / "keep.txt"
    path.write_text("old")
    with pytest.raises(RuntimeError, match="disk full"), atomic_open(path, mode) as fh:
        fh.write("new" if mode == "w" else b"new")
        raise RuntimeError("disk full")
    assert path.read_text() == "old"
    assert not temporary_path(path).exists()


def test_atomic_path_renames_only_on_success(tmp_path: Path) -> None:
    path = tmp_path / "model.bin"
    with atomic_path(path) as tmp:
        assert tmp == temporary_path(path)
        tmp.write_bytes(b"1")
        assert not path.exists()  # nothing is published before the block ends
    assert path.read_bytes() == b"1"
    with pytest.raises(ValueError, match="bad"), atomic_path(path) as tmp:
        tmp.write_bytes(b"2")
        raise ValueError("bad")
    assert path.read_bytes() == b"1"
    assert not temporary_path(path).exists()


def test_atomic_open_refuses_other_modes(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="mode must be 'w' or 'wb', got 'a'"):
        with atomic_open(tmp_path / "x", "a"):
            pass
