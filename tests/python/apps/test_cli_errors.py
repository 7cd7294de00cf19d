"""Bad input files given to the ``dse`` command: exit status 2 and one line naming the file and
the problem, never a traceback (issue 14)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from dse.apps.cli import main

DATA = Path(__file__).resolve().parents[2] / "data"


def _scenario_text() -> bytes:
    return (DATA / "straight.json").read_bytes()


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("folder.json", None, "is a directory, not a file"),
        ("empty.json", b"", r"is empty (0 bytes)"),
        (
            "latin1.json",
            b'{"name": "caf\xe9"}',
            "is not UTF-8 text: byte 0xe9 at line 1, column 14",
        ),
        ("dup.json", b'{"version": 1, ' + _scenario_text()[1:], 'duplicate key "version"'),
        ("deep.json", b"[" * 100_000 + b"]" * 100_000, "arrays and objects nest deeper than 64"),
    ],
    ids=lambda v: v if isinstance(v, str) and v.endswith(".json") else "",
)
def test_dse_drive_names_a_bad_scenario_file(
    tmp_path: Path, capsys: Any, name: str, content: bytes | None, message: str
) -> None:
    path = tmp_path / name
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    assert main(["drive", str(path), "--out", str(tmp_path / "drive.csv")]) == 2
    err = capsys.readouterr().err
    assert f"dse drive: error: read_scenario({path}): {message}" in err
    assert "Traceback" not in err
    assert not (tmp_path / "drive.csv").exists()
