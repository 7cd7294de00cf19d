"""Atomic writes (dse.util.io): a failed write leaves the old file and no temporary behind.
The JSON reader: a bad file is a ValueError naming the file and the problem."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dse.util.io import (
    MAX_JSON_DEPTH,
    atomic_open,
    atomic_path,
    atomic_write_json,
    atomic_write_text,
    parse_json_text,
    read_json,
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


# --- the JSON file reader (dse.util.io.read_json), the twin of C++ read_json_file ---


def test_read_json_reads_a_good_file(tmp_path: Path) -> None:
    path = tmp_path / "good.json"
    path.write_text('{"a": [1, {"b": "é"}], "c": null}', encoding="utf-8")
    assert read_json(path) == {"a": [1, {"b": "é"}], "c": None}


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("missing.json", None, "cannot read the file: No such file or directory"),
        ("folder.json", "DIR", "is a directory, not a file"),
        ("empty.json", b"", r"is empty \(0 bytes\)"),
        (
            "latin1.json",
            b'{"name":\n "caf\xe9"}',
            "is not UTF-8 text: byte 0xe9 at line 2, column 6",
        ),
        ("malformed.json", b'{"a": ', "malformed JSON"),
        ("dup.json", b'{"v": 1, "w": {"id": 1}, "v": 2}', 'duplicate key "v" in an object'),
        ("deep.json", b"[" * 100_000 + b"]" * 100_000, "arrays and objects nest deeper than 64"),
    ],
    ids=lambda v: v if isinstance(v, str) and v.endswith(".json") else "",
)
def test_read_json_refuses_bad_files_naming_them(
    tmp_path: Path, name: str, content: bytes | str | None, message: str
) -> None:
    path = tmp_path / name
    if content == "DIR":
        path.mkdir()
    elif isinstance(content, bytes):
        path.write_bytes(content)
    with pytest.raises(ValueError, match=f"^{re.escape(str(path))}: {message}"):
        read_json(path)
    with pytest.raises(ValueError, match=f"^read_x: {message}"):
        read_json(path, where="read_x")


def test_the_depth_limit_is_the_nesting_outside_strings() -> None:
    assert parse_json_text("[" * MAX_JSON_DEPTH + "]" * MAX_JSON_DEPTH, "t") is not None
    with pytest.raises(ValueError, match="t: arrays and objects nest deeper than 64"):
        parse_json_text("[" * (MAX_JSON_DEPTH + 1) + "]" * (MAX_JSON_DEPTH + 1), "t")
    # Brackets and escaped quotes inside strings are text, not nesting.
    text = json.dumps({"s": '[{"\\' * 100, "t": ["]]]"]})
    assert parse_json_text(text, "t") == json.loads(text)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.text(alphabet='[]{}"\\ aé\n'),
    lambda inner: st.lists(inner, max_size=3)
    | st.dictionaries(st.text(alphabet='[]{}"\\ ab', max_size=3), inner, max_size=3),
    max_leaves=20,
)


@given(json_values)
def test_any_shallow_document_parses_as_json_loads_does(value: Any) -> None:
    text = json.dumps(value, ensure_ascii=False)
    assert parse_json_text(text.encode("utf-8"), "t") == value
