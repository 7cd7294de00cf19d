"""dse-plan --serve through PlanServer: each drive is that of its own dse-plan call, a failed
drive names the command and the reason, and a server that died is started again."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest

from dse.data.trajectory import planner_drive
from dse.util.executables import PlanServer, dse_plan_executable

DATA = Path(__file__).resolve().parents[2] / "data"


def _args(out: Path, scenario: Path = DATA / "straight.json") -> list[str]:
    return [str(scenario), "--out", str(out), "--cycles", "4", "--policies", "256", "--seed", "3"]


def test_a_served_drive_is_the_drive_of_its_own_call(tmp_path: Path) -> None:
    exe = dse_plan_executable()
    subprocess.run([str(exe), *_args(tmp_path / "alone")], check=True, capture_output=True)
    server = PlanServer(exe)
    try:
        for name in ("first", "second"):
            server.drive(_args(tmp_path / name))
            alone = planner_drive(tmp_path / "alone", 0.0)
            served = planner_drive(tmp_path / name, 0.0)
            for field in ("t", "x", "y", "yaw", "v", "a", "steer"):
                assert (getattr(served, field) == getattr(alone, field)).all(), (name, field)
        # A bad drive is an error naming the command and why; the server serves on.
        with pytest.raises(RuntimeError, match=r"--serve: .*missing\.json.* failed: .*missing"):
            server.drive(_args(tmp_path / "bad", tmp_path / "missing.json"))
        with pytest.raises(RuntimeError, match="bad arguments: --cycles"):
            server.drive([*_args(tmp_path / "bad"), "--cycles", "0"])
        # A server that died is started again for the next drive.
        assert server._proc is not None
        server._proc.kill()
        server._proc.wait()
        server.drive(_args(tmp_path / "after"))
        assert (tmp_path / "after" / "trajectory.csv").exists()
    finally:
        server.close()
    assert server._proc is None


@pytest.mark.parametrize(
    ("reads", "wait"),
    [
        (False, False),  # it dies before reading the request (maybe a broken pipe)
        # The broken pipe made certain: the server has exited before drive() writes to it.
        (False, True),
        (True, False),  # ... after reading it
        # The race made certain: the server has written its stderr before drive() goes on;
        # what it wrote while starting belongs to the request it was started for.
        (True, True),
    ],
)
def test_a_server_that_cannot_start_serving_names_its_stderr(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, reads: bool, wait: bool
) -> None:
    fake = tmp_path / "dse-plan"
    fake.write_text(
        f"#!/bin/sh\necho 'no libtorch here' >&2\n{'read line' if reads else ''}\nexit 3\n"
    )
    fake.chmod(0o755)
    start = PlanServer._start

    def slow_start(self: PlanServer) -> subprocess.Popen[str]:
        proc = start(self)
        if not reads:
            proc.wait(timeout=10)
        deadline = time.monotonic() + 10.0
        while self._stderr_size() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        return proc

    if wait:
        monkeypatch.setattr(PlanServer, "_start", slow_start)
    server = PlanServer(fake)
    try:
        # Twice: the second request starts the server again, past the dead one's pipe.
        for _ in range(2):
            with pytest.raises(RuntimeError, match=r"the server exited \(3\): no libtorch here"):
                server.drive(_args(tmp_path / "out"))
    finally:
        server.close()
    assert server._proc is None


def test_a_failed_drive_reports_only_its_own_stderr(tmp_path: Path) -> None:
    fake = tmp_path / "dse-plan"
    fake.write_text(
        '#!/bin/sh\nn=0\nwhile read line; do n=$((n+1)); echo "warning $n" >&2;'
        ' echo \'{"ok": false, "error": "no"}\'; done\n'
    )
    fake.chmod(0o755)
    server = PlanServer(fake)
    try:
        with pytest.raises(RuntimeError, match=r"failed: no warning 1$"):
            server.drive(["a"])
        with pytest.raises(RuntimeError, match=r"failed: no warning 2$"):
            server.drive(["b"])  # not the first drive's warning
    finally:
        server.close()
