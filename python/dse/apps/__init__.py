"""Layer 5, the commands: the ``dse`` CLI, ``dse demo`` and ``dse real`` (orchestration only).

The names below load on first use (PEP 562): the ``dse`` entry point imports :mod:`dse.apps.cli`
through this package, and the commands behind it import torch, matplotlib and zarr, which take
seconds; ``dse --help`` should not wait for them.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Public name -> the module of this package that defines it.
_HOMES = {
    "build_parser": "cli",
    "main": "cli",
    "demo_closed_loop": "closed_loop",
    "main_closed_loop": "closed_loop",
    "DemoConfig": "demo",
    "run_demo": "demo",
    "DEFAULT_DATA": "real",
    "DEFAULT_FOLDERS": "real",
    "RealConfig": "real",
    "config_from_args": "real",
    "run_real": "real",
}

__all__ = sorted(_HOMES)


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module 'dse.apps' has no attribute {name!r}")
    return getattr(importlib.import_module(f"dse.apps.{_HOMES[name]}"), name)
