"""Where the package's executables are installed."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

__all__ = [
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
