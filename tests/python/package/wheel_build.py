"""The isolated wheel build of the wheel round trip (test_wheel.py), also a script that `make test`
starts in the background while it builds the `.venv`: that step is pip's, mostly on one core, and
the wheel build fills the other, so the test finds its wheel built instead of building it inside
pytest (about 130 s of a 2-core machine).

    python3 tests/python/package/wheel_build.py OUT     # builds into OUT/<digest>/

A build is named by the digest of the source tree it builds (every file git tracks or would
track, by name and content) and records its exit status, time and log in
OUT/<digest>/status.json. The test takes a wheel only of the tree it tests, waits for one still
being built, and fails with the log of one that failed; without git (an unpacked sdist) or
without a build of this tree it builds its own. Python's standard library only: it runs before
the `.venv` exists."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
import venv
from dataclasses import dataclass
from pathlib import Path

DIST_GLOB = "driving_style_encoder-*.whl"
STATUS = "status.json"
PID = "pid"


@dataclass(frozen=True)
class Built:
    """One finished `pip wheel`: its exit status, the wheel (when it exited 0), time and log."""

    returncode: int
    wheel: Path | None
    seconds: float
    log: str


def clean_env() -> dict[str, str]:
    """This environment for a build or a fresh venv's commands: no PYTHONPATH, VIRTUAL_ENV or
    make's flags; pip quiet about its version; CMake on every core."""
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("PYTHONPATH", "VIRTUAL_ENV", "MAKEFLAGS", "MFLAGS", "MAKELEVEL")
    }
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    env["CMAKE_BUILD_PARALLEL_LEVEL"] = str(os.cpu_count() or 2)
    return env


def source_digest(root: Path) -> str | None:
    """The digest of the tree `pip wheel root` builds, or None where git cannot list it."""
    try:
        listed = subprocess.run(
            [
                "git",
                "-C",
                str(root),
                "ls-files",
                "-z",
                "--cached",
                "--others",
                "--exclude-standard",
            ],
            capture_output=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    digest = hashlib.sha256()
    for name in sorted(n for n in listed.split(b"\0") if n):
        path = root / os.fsdecode(name)
        if path.is_symlink():
            data = os.fsencode(os.readlink(path))
        elif path.is_file():
            data = path.read_bytes()
        else:  # tracked but deleted in the working tree: not in the build
            continue
        digest.update(b"%s\0%d\0" % (name, len(data)))
        digest.update(data)
    return digest.hexdigest()[:20]


def build(root: Path, work: Path) -> Built:
    """`pip wheel root` with build isolation from a fresh venv, into work/dist.

    Unoptimised (`cmake.build-type=Debug`, -O0, no -g): what the round trip tests is the
    packaging (isolation, extras, RPATHs, the CMake package), and -O3 would double its time; a
    user's `pip wheel .` builds Release."""
    builder = work / "builder"
    venv.create(builder, with_pip=True, clear=True)
    start = time.perf_counter()
    cmd = [
        str(builder / "bin" / "python"), "-m", "pip", "wheel", str(root), "--no-deps",
        "-w", str(work / "dist"), "-C", f"build-dir={work / 'build'}",
        "-C", "cmake.build-type=Debug", "-C", "cmake.define.CMAKE_CXX_FLAGS_DEBUG=-O0",
    ]  # fmt: skip
    run = subprocess.run(cmd, capture_output=True, text=True, env=clean_env(), check=False)
    seconds = time.perf_counter() - start
    log = f"$ {' '.join(cmd)}\n{run.stdout}\n{run.stderr}"
    wheels = sorted((work / "dist").glob(DIST_GLOB))
    if run.returncode == 0 and len(wheels) != 1:
        return Built(1, None, seconds, f"{log}\nexpected one {DIST_GLOB}, found {wheels}")
    return Built(run.returncode, wheels[0] if run.returncode == 0 else None, seconds, log)


def _alive(pid_file: Path) -> bool:
    try:
        pid = int(pid_file.read_text())
        os.kill(pid, 0)
    except (OSError, ValueError):
        return False
    return True


def _succeeded(here: Path) -> bool:
    try:
        return json.loads((here / STATUS).read_text())["returncode"] == 0
    except (OSError, ValueError, KeyError, TypeError):
        return False


def prebuild(root: Path, out: Path) -> Path | None:
    """Build the wheel of root's tree into out/<digest>/ unless one was built or is being built
    (a failed build is redone); removes the finished builds of other trees. Returns the folder,
    None without a digest."""
    digest = source_digest(root)
    if digest is None:
        return None
    out.mkdir(parents=True, exist_ok=True)
    for old in out.iterdir():
        if old.is_dir() and old.name != digest and not _alive(old / PID):
            shutil.rmtree(old, ignore_errors=True)
    here = out / digest
    if _alive(here / PID) or _succeeded(here):
        return here  # a failed build (a package index that did not answer) is tried again
    shutil.rmtree(here, ignore_errors=True)
    here.mkdir()
    (here / PID).write_text(str(os.getpid()))
    built = build(root, here)
    status = {
        "returncode": built.returncode,
        "wheel": built.wheel.name if built.wheel else None,
        "seconds": round(built.seconds, 1),
        "log": built.log[-20000:],
    }
    tmp = here / f"{STATUS}.tmp"
    tmp.write_text(json.dumps(status, indent=1))
    tmp.replace(here / STATUS)
    (here / PID).unlink()
    return here


def wait_for_prebuilt(root: Path, out: Path, timeout_s: float = 1800.0) -> Built | None:
    """The background build of root's tree, once it has finished; None where there is none (or
    its builder died without a status: the caller builds its own)."""
    digest = source_digest(root)
    if digest is None:
        return None
    here = out / digest
    deadline = time.monotonic() + timeout_s
    while not (here / STATUS).is_file():
        if not _alive(here / PID):
            return None
        if time.monotonic() > deadline:
            raise TimeoutError(f"{here}: the background wheel build ran past {timeout_s:.0f} s")
        time.sleep(2.0)
    status = json.loads((here / STATUS).read_text())
    wheel = here / "dist" / status["wheel"] if status["wheel"] else None
    return Built(int(status["returncode"]), wheel, float(status["seconds"]), str(status["log"]))


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(f"usage: {sys.argv[0]} OUT")
    folder = prebuild(Path(__file__).resolve().parents[3], Path(sys.argv[1]).resolve())
    print(f"wheel build: {folder if folder else 'no git tree, nothing built'}")
