"""`make docs` (issue 15): the API reference renders every layer and the extension's API from
its type stub."""

from __future__ import annotations

from pathlib import Path

import pytest

from dse.apps.api_docs import main, write_api_docs


def test_api_reference_covers_the_extension_and_every_layer(tmp_path: Path) -> None:
    pages = write_api_docs(tmp_path / "docs")
    names = {p.relative_to(tmp_path / "docs").as_posix() for p in pages}
    assert "index.html" in names or "dse.html" in names
    for layer in ("apps", "report", "eval", "viz", "sim", "importers", "irl", "data", "util"):
        assert f"dse/{layer}.html" in names, sorted(names)[:20]
    facade = (tmp_path / "docs" / "dse.html").read_text()
    # The planner's API comes from the C++ extension's stub: class, method and its docstring.
    assert "Planner" in facade
    assert "Plans one cycle" in facade
    train = (tmp_path / "docs" / "dse" / "irl" / "train.html").read_text()
    assert "TrainConfig" in train


def test_api_docs_command_needs_its_output_folder(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "usage: python -m dse.apps.api_docs OUT" in capsys.readouterr().err
