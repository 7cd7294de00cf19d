"""The installed package as a user meets it (issue 15): dse-plan finds libtorch relative to
itself, the data commands need no torch, and a command whose extra is missing says which one."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import dse
from dse.apps import cli


def _runpath(binary: Path) -> list[str]:
    out = subprocess.run(
        ["readelf", "-d", str(binary)], check=True, capture_output=True, text=True
    ).stdout
    paths: list[str] = []
    for line in out.splitlines():
        if "(RUNPATH)" in line or "(RPATH)" in line:
            paths += line.split("[", 1)[1].rsplit("]", 1)[0].split(":")
    return paths


@pytest.mark.skipif(shutil.which("readelf") is None, reason="readelf (binutils) not installed")
def test_installed_dse_plan_finds_libtorch_relative_to_itself() -> None:
    exe = shutil.which("dse-plan", path=str(Path(sys.executable).parent))
    assert exe is not None, "dse-plan is not installed beside this Python"
    paths = _runpath(Path(exe))
    assert paths, f"{exe} has no RUNPATH, but this build has the TorchScript runtime"
    assert all(p.startswith("$ORIGIN") for p in paths), f"absolute RUNPATH in {exe}: {paths}"
    resolved = [Path(p.replace("$ORIGIN", str(Path(exe).parent))).resolve() for p in paths]
    assert any((d / "libtorch_cpu.so").is_file() for d in resolved), resolved


def test_cmake_dir_names_the_installed_package() -> None:
    found = Path(dse.cmake_dir())
    assert (found / "dseConfig.cmake").is_file()
    assert (found / "dseConfigVersion.cmake").is_file()
    assert (found / "dseTargets.cmake").is_file()
    assert f'PACKAGE_VERSION "{dse.__version__}"' in (found / "dseConfigVersion.cmake").read_text()


def test_data_commands_import_neither_torch_nor_commonroad() -> None:
    code = (
        "import sys, dse.apps.data_commands; "
        "extras = ('torch', 'commonroad', 'cma', 'ray'); "
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in extras); "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, f"data commands import {run.stdout.strip()}"


@pytest.mark.parametrize(
    ("argv", "missing", "extra"),
    [
        (["train", "b", "--out", "o"], "torch", "train"),
        (["import", "commonroad", "f.xml", "--out", "o"], "commonroad", "commonroad"),
        (["buffer", "build", "s.json", "--out", "o", "--executor", "ray"], "ray", "ray"),
    ],
)
def test_missing_extra_is_named_with_its_install_command(
    argv: list[str],
    missing: str,
    extra: str,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    def import_module(name: str) -> object:
        raise ModuleNotFoundError(f"No module named '{missing}'", name=missing)

    monkeypatch.setattr(cli.importlib, "import_module", import_module)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert f"needs {missing}" in err
    assert f"pip install 'driving-style-encoder[{extra}]'" in err


def test_a_missing_module_that_is_no_extra_is_not_hidden(monkeypatch: pytest.MonkeyPatch) -> None:
    def import_module(name: str) -> object:
        raise ModuleNotFoundError("No module named 'numpy'", name="numpy")

    monkeypatch.setattr(cli.importlib, "import_module", import_module)
    with pytest.raises(ModuleNotFoundError):
        cli.main(["buffer", "info", "b"])


def test_the_environment_has_no_stale_distribution_named_dse() -> None:
    from importlib import metadata

    names = {d.metadata["Name"] for d in metadata.distributions()}
    assert "driving-style-encoder" in names
    assert "dse" not in names, "the old distribution `dse` is still installed beside the new one"


def test_the_lazy_irl_facade_has_every_name_it_lists() -> None:
    import dse.irl

    missing = [name for name in dse.irl.__all__ if not hasattr(dse.irl, name)]
    assert not missing
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        _ = dse.irl.nothing  # type: ignore[attr-defined]
