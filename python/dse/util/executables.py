"""Where the package's executables are installed, and a long-lived ``dse-plan --serve``."""

from __future__ import annotations

import contextlib
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import IO

__all__ = [
    "PlanServer",
    "dse_plan_executable",
]


def dse_plan_executable() -> Path:
    """The dse-plan installed beside this interpreter (the package's scripts dir), else PATH."""
    local = Path(sys.executable).parent / "dse-plan"
    if local.exists():
        return local
    found = shutil.which("dse-plan")
    if found is None:
        raise FileNotFoundError("dse-plan executable not found: install the package (make install)")
    return Path(found)


class PlanServer:
    """One ``dse-plan --serve`` process that drives scenario after scenario (each request the
    arguments of one ``dse-plan`` call, each drive exactly that call's): a batch job's worker
    keeps one, so the libtorch runtime loads once, not once per drive. Its stderr (warnings) goes
    to a temporary file, read back when a drive fails. Started on the first :meth:`drive`; a
    server that died is started again for the next request."""

    def __init__(self, exe: Path):
        self.exe = Path(exe)
        self._proc: subprocess.Popen[str] | None = None
        self._stderr: IO[str] | None = None

    def _start(self) -> subprocess.Popen[str]:
        self.close()
        self._stderr = tempfile.TemporaryFile("w+", encoding="utf-8")
        self._proc = subprocess.Popen(
            [str(self.exe), "--serve"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
            bufsize=1,
        )
        return self._proc

    def _stderr_size(self) -> int:
        return os.fstat(self._stderr.fileno()).st_size if self._stderr is not None else 0

    def _stderr_since(self, mark: int) -> str:
        """What the server wrote to stderr since it was ``mark`` bytes long (this request's
        warnings and errors, not those of the drives before), cut to its last 2,000 characters."""
        if self._stderr is None:
            return ""
        self._stderr.seek(mark)
        return self._stderr.read()[-2000:].strip()

    def drive(self, args: list[str]) -> None:
        """Drives ``dse-plan ARGS`` in the server; RuntimeError naming the command and the
        server's message (or its stderr, when it died) when the drive fails."""
        proc = self._proc if self._proc is not None and self._proc.poll() is None else None
        # A server started for this request: all of its stderr is this request's (what it
        # wrote while starting, maybe before this line runs, included).
        mark = self._stderr_size() if proc is not None else 0
        proc = proc or self._start()
        assert proc.stdin is not None and proc.stdout is not None
        where = f"{self.exe} --serve: request {shlex.join(args)}"
        try:
            proc.stdin.write(json.dumps(args) + "\n")
            proc.stdin.flush()
            line = proc.stdout.readline()
        except OSError:  # a broken pipe: it died before or while reading the request
            line = ""
        if not line:
            status = proc.wait()
            raise RuntimeError(
                f"{where} failed: the server exited ({status}): {self._stderr_since(mark)}"
            )
        reply = json.loads(line)
        if not reply.get("ok"):
            raise RuntimeError(
                f"{where} failed: {reply.get('error')} {self._stderr_since(mark)}".strip()
            )

    def close(self) -> None:
        """Ends the server (end of its input) and drops its stderr file."""
        if self._proc is not None:
            if self._proc.stdin is not None:
                # A server that died leaves the request it did not read in the pipe's buffer.
                with contextlib.suppress(BrokenPipeError):
                    self._proc.stdin.close()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            if self._proc.stdout is not None:
                self._proc.stdout.close()
            self._proc = None
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None
