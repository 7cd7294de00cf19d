"""The wheel round trip (issue 15): `pip wheel .` with build isolation (no torch in the build
environment), installed into a fresh virtual environment with no extras, plans: the Python API,
dse-plan, the data commands, and the CMake package inside the wheel through find_package(dse).
The learning commands name the extra they need. Slow (a full build of the planner and the
extension); `make test` runs it. The wheel is built unoptimised (`-C cmake.build-type=Debug`,
no -g): what is tested is the packaging (isolation, extras, RPATHs, the CMake package), and -O3
would double the test's time; a user's `pip wheel .` builds Release."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
import venv
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[3]
STRAIGHT = ROOT / "tests" / "data" / "straight.json"
DIST = "driving-style-encoder"


def _run(cmd: list[str | Path], cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    env["CMAKE_BUILD_PARALLEL_LEVEL"] = str(os.cpu_count() or 2)
    return subprocess.run(
        [str(c) for c in cmd], capture_output=True, text=True, env=env, cwd=cwd, check=False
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
    """The wheel, built by `pip wheel .` with build isolation from a fresh venv."""
    work = tmp_path_factory.mktemp("wheel")
    builder = work / "builder"
    venv.create(builder, with_pip=True)
    start = time.perf_counter()
    _ok(
        [
            builder / "bin" / "python", "-m", "pip", "wheel", ROOT, "--no-deps",
            "-w", work / "dist", "-C", f"build-dir={work / 'build'}",
            "-C", "cmake.build-type=Debug", "-C", "cmake.define.CMAKE_CXX_FLAGS_DEBUG=-O0",
        ]
    )  # fmt: skip
    print(f"isolated pip wheel: {time.perf_counter() - start:.0f} s")
    wheels = sorted((work / "dist").glob("driving_style_encoder-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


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
