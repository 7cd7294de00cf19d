"""The wheel round trip (issue 15): `pip wheel .` with build isolation (no torch in the build
environment), installed into a fresh virtual environment with no extras, plans: the Python API,
dse-plan, the data commands, and the CMake package inside the wheel through find_package(dse).
The learning commands name the extra they need. Slow (a full build of the planner and the
extension, unoptimised: wheel_build.py); `make test` runs it, and builds the wheel in the
background beside the `.venv` so that this test finds it built."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
import time
import venv
from pathlib import Path
from types import ModuleType

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[3]
STRAIGHT = ROOT / "tests" / "data" / "straight.json"
DIST = "driving-style-encoder"


def _load_wheel_build() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "wheel_build", Path(__file__).with_name("wheel_build.py")
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


wheel_build = _load_wheel_build()


def _run(cmd: list[str | Path], cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(c) for c in cmd],
        capture_output=True,
        text=True,
        env=wheel_build.clean_env(),
        cwd=cwd,
        check=False,
    )


def _ok(cmd: list[str | Path], cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    run = _run(cmd, cwd)
    assert run.returncode == 0, (
        f"{' '.join(map(str, cmd))} exited {run.returncode}:\n"
        f"{run.stdout[-4000:]}\n{run.stderr[-4000:]}"
    )
    return run


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel, built by `pip wheel .` with build isolation from a fresh venv: the one `make
    test` built of this tree in the background (tests/python/package/wheel_build.py), or here."""
    built = wheel_build.wait_for_prebuilt(ROOT, ROOT / "build" / "wheel-test")
    where = "by make test, in the background"
    if built is None:
        built = wheel_build.build(ROOT, tmp_path_factory.mktemp("wheel"))
        where = "here"
    assert built.returncode == 0, (
        f"isolated pip wheel exited {built.returncode}:\n{built.log[-8000:]}"
    )
    print(f"isolated pip wheel, built {where}: {built.seconds:.0f} s")
    assert built.wheel is not None and built.wheel.is_file(), built
    return built.wheel


@pytest.fixture(scope="module")
def user(wheel: Path) -> Path:
    """A fresh venv with the wheel installed and no extras."""
    env = wheel.parent.parent / "user"
    venv.create(env, with_pip=True)
    start = time.perf_counter()
    _ok([env / "bin" / "python", "-m", "pip", "install", "-q", wheel])
    print(f"pip install of the wheel into a fresh venv: {time.perf_counter() - start:.0f} s")
    return env


def test_the_wheel_carries_no_path_of_the_builder(wheel: Path) -> None:
    import zipfile

    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        assert any(n.startswith("dse/_core") and n.endswith(".so") for n in names)
        assert any(n.endswith("dse/lib/cmake/dse/dseConfig.cmake") for n in names)
        assert any(n.endswith("/scripts/dse-plan") for n in names), names
        for name in names:
            if name.endswith((".so", "dse-plan", "dse-infer", ".cmake")):
                data = zf.read(name)
                assert str(wheel.parent.parent).encode() not in data, (
                    f"{name} names the build folder {wheel.parent.parent}"
                )


def test_the_wheel_plans_without_torch(user: Path, tmp_path: Path) -> None:
    py = user / "bin" / "python"
    code = (
        "import sys, numpy as np, dse\n"
        "assert 'torch' not in sys.modules\n"
        f"scenario = dse.Scenario.load({str(STRAIGHT)!r})\n"
        "planner = dse.Planner(scenario, dse.PlannerParams())\n"
        "result = planner.plan(scenario.ego, np.asarray(dse.default_theta()), 0.0)\n"
        "print(result.status, result.num_valid, planner.num_policies)\n"
        "assert result.status == dse.PlanStatus.OK and result.num_valid > 0\n"
    )
    _ok([py, "-c", code], cwd=tmp_path)
    # dse-plan drives the scenario closed loop; the data commands run.
    _ok([user / "bin" / "dse-plan", STRAIGHT, "--cycles", "20", "--policies", "1024",
         "--out", tmp_path / "plan"])  # fmt: skip
    summary = json.loads((tmp_path / "plan" / "summary.json").read_text())
    assert summary["cycles"] == 20, summary
    _ok([user / "bin" / "dse", "scenario", "generate", "--out", tmp_path / "course.json"])
    _ok([user / "bin" / "dse", "drive", tmp_path / "course.json", "--out", tmp_path / "d.csv"])


def test_the_wheel_refuses_what_needs_an_extra_by_name(user: Path, tmp_path: Path) -> None:
    run = _run([user / "bin" / "dse", "train", tmp_path, "--out", tmp_path / "t"])
    assert run.returncode == 2, run.stderr
    assert f"pip install '{DIST}[train]'" in run.stderr
    encoder = tmp_path / "model.pt"
    encoder.write_bytes(b"PK\x03\x04 not really an encoder")
    run = _run([user / "bin" / "dse-plan", STRAIGHT, "--reward", encoder, "--out", tmp_path / "p"])
    assert run.returncode != 0
    assert "without libtorch" in run.stderr, run.stderr


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not installed")
def test_the_wheels_cmake_package_builds_a_consumer(user: Path, tmp_path: Path) -> None:
    py = user / "bin" / "python"
    cmake_dir = _ok([py, "-c", "import dse; print(dse.cmake_dir())"], cwd=tmp_path).stdout.strip()
    build = tmp_path / "consumer"
    _ok(["cmake", "-S", ROOT / "tests" / "cmake_consumer", "-B", build, "-G", "Ninja",
         "-DCMAKE_BUILD_TYPE=Release", f"-Ddse_DIR={cmake_dir}"])  # fmt: skip
    _ok(["cmake", "--build", build])
    run = _ok([build / "plan_one_cycle", STRAIGHT])
    assert " ok," in run.stdout, run.stdout


def _git_tree(root: Path) -> Path:
    subprocess.run(["git", "init", "-q", str(root)], check=True)
    (root / ".gitignore").write_text("/build/\n")
    (root / "a.txt").write_text("one")
    return root


def test_the_background_build_is_named_by_the_tree_it_builds(tmp_path: Path) -> None:
    root = _git_tree(tmp_path / "tree")
    first = wheel_build.source_digest(root)
    (root / "build").mkdir()
    (root / "build" / "out.o").write_text("ignored")
    assert wheel_build.source_digest(root) == first  # ignored files are not the tree
    (root / "a.txt").write_text("two")
    assert wheel_build.source_digest(root) != first
    (root / "b.txt").write_text("one")  # untracked, not ignored: pip builds it
    assert wheel_build.source_digest(root) not in (first, None)
    assert wheel_build.source_digest(tmp_path / "not-a-tree") is None


def test_the_wheel_test_takes_only_a_finished_build_of_its_tree(tmp_path: Path) -> None:
    root, out = _git_tree(tmp_path / "tree"), tmp_path / "out"
    assert wheel_build.wait_for_prebuilt(root, out) is None  # none started: the test builds
    here = out / wheel_build.source_digest(root)
    here.mkdir(parents=True)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout  # fmt: skip
    (here / wheel_build.PID).write_text(dead)
    assert wheel_build.wait_for_prebuilt(root, out) is None  # its builder died: the test builds
    status = {"returncode": 1, "wheel": None, "seconds": 3.0, "log": "CMake Error at x"}
    (here / wheel_build.STATUS).write_text(json.dumps(status))
    failed = wheel_build.wait_for_prebuilt(root, out)
    assert failed is not None and failed.returncode == 1 and "CMake Error" in failed.log
    (root / "a.txt").write_text("changed")  # another tree: that build is not its wheel
    assert wheel_build.wait_for_prebuilt(root, out) is None


def test_a_failed_background_build_is_redone_and_a_finished_one_kept(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root, out = _git_tree(tmp_path / "tree"), tmp_path / "out"
    calls: list[Path] = []

    def fake_build(tree: Path, work: Path) -> object:
        calls.append(work)
        (work / "dist").mkdir()
        wheel = work / "dist" / "driving_style_encoder-0-py3-none-any.whl"
        wheel.write_bytes(b"")
        return wheel_build.Built(0, wheel, 1.0, "built")

    monkeypatch.setattr(wheel_build, "build", fake_build)
    here = out / wheel_build.source_digest(root)
    here.mkdir(parents=True)
    failed = {"returncode": 1, "wheel": None, "seconds": 1.0, "log": "the index did not answer"}
    (here / wheel_build.STATUS).write_text(json.dumps(failed))
    (out / "another-tree").mkdir()
    assert wheel_build.prebuild(root, out) == here and calls == [here]  # redone
    assert not (out / "another-tree").exists()
    built = wheel_build.wait_for_prebuilt(root, out)
    assert built is not None and built.returncode == 0 and built.wheel is not None
    assert built.wheel.is_file() and not (here / wheel_build.PID).exists()
    assert wheel_build.prebuild(root, out) == here and calls == [here]  # kept
