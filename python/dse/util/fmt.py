"""Number formatting for tables (reports, summaries, printed results): one home for how a
missing or non-finite value reads ("n/a")."""

from __future__ import annotations

import math
import re
from typing import Any

__all__ = [
    "cell",
    "fmt",
    "pct",
    "slug",
]


def _missing(x: Any) -> bool:
    return x is None or x == "" or (isinstance(x, float) and not math.isfinite(x))


def fmt(x: Any, digits: int = 3) -> str:
    """``x`` with ``digits`` decimals; "n/a" for None or a non-finite float."""
    return "n/a" if _missing(x) else f"{x:.{digits}f}"


def cell(x: Any, digits: int = 2) -> str:
    """A table cell: floats with ``digits`` decimals, anything else as ``str``; "n/a" for None,
    "" or a non-finite float."""
    if _missing(x):
        return "n/a"
    return f"{x:.{digits}f}" if isinstance(x, float) else str(x)


def pct(x: float | None) -> str:
    """A signed percentage ("+12 %"); "n/a" for None or a non-finite value."""
    return "n/a" if _missing(x) else f"{x:+.0f} %"


def slug(name: str) -> str:
    """``name`` as a file name: each run of characters other than letters, digits and ``_.-``
    becomes one ``_``, none at either end."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")
