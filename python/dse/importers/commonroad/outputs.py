"""Where the CommonRoad import writes each input file: ``<out>/<folder>/<file stem>/``, unique
per file and always below ``<out>``.

The name is the file's folder and stem (``us101/USA_US101-1_1_T-1.xml`` →
``us101/USA_US101-1_1_T-1``). Files whose names clash get the names of more folders above as a
prefix (the same folder and stem under two input folders: ``colA/x/f.xml``, ``colB/x/f.xml`` →
``colA_x/f``, ``colB_x/f``) or the suffix (``x/f.xml`` and ``x/f.pb`` → ``x/f_xml``,
``x/f_pb``); the same file given twice is refused. A path with ``..`` takes the folder's real
name, never ``..``.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from pathlib import Path

import numpy as np

from dse.data.scenario import ScenarioDoc, validate_scenario
from dse.util.io import atomic_write_text

__all__ = ["output_names", "safe_target", "write_scenario_checked"]


def _part(name: str, default: str) -> str:
    """A path component that stays where it is put: ``""``, ``.`` and ``..`` become `default`
    (``..`` / ``.`` as a file stem: dots replaced)."""
    if name in ("", "."):
        return default
    if name == "..":
        return "__"
    return name


def _default_name(p: Path) -> Path:
    """``<folder>/<stem>`` as before (``.`` for a file given without a folder); a ``..`` folder
    becomes the real folder's name."""
    folder = p.parent.name
    if folder == "..":
        folder = p.resolve().parent.name
    return Path(_part(folder, ".")) / _part(p.stem, "_")


def _longer_name(p: Path, k: int, with_suffix: bool) -> Path:
    """``<k folders above, joined by _>/<stem>[_<suffix>]`` from the file's real path."""
    r = p.resolve()
    parts = [x for x in r.parent.parts[-k:] if x not in ("/", "\\")] or ["."]
    stem = _part(r.stem, "_")
    if with_suffix and r.suffix:
        stem = f"{stem}_{r.suffix.lstrip('.')}"
    return Path("_".join(parts)) / stem


def _disambiguate(group: list[Path], taken: set[Path]) -> dict[Path, Path]:
    """Distinct names for files whose default names clash, or ValueError naming two of them
    when no distinct names exist (the same file twice)."""
    resolved = [p.resolve() for p in group]
    for i, a in enumerate(resolved):
        for b in resolved[i + 1 :]:
            if a == b:
                raise ValueError(
                    f"import_commonroad(): {group[i]} and {group[resolved.index(b, i + 1)]} "
                    "are the same file given twice"
                )
    with_suffix = len({(r.parent, r.stem) for r in resolved}) < len(resolved)
    depth = max(len(r.parent.parts) for r in resolved)
    for k in range(1 if with_suffix else 2, depth + 1):
        names = [_longer_name(p, k, with_suffix) for p in group]
        if len(set(names)) == len(names) and not set(names) & taken:
            return dict(zip(group, names, strict=True))
    raise ValueError(
        f"import_commonroad(): {group[0]} and {group[1]} would both be written to "
        f"{_default_name(group[0])}; rename one of them"
    )


def output_names(paths: list[Path]) -> dict[Path, Path]:
    """The output folder of each input file, relative to the output folder (see the module
    docstring): unique per file; ValueError for the same file given twice."""
    groups: dict[Path, list[Path]] = defaultdict(list)
    for p in paths:
        groups[_default_name(p)].append(p)
    names = {p: name for name, g in groups.items() if len(g) == 1 for p in g}
    taken = set(names.values())
    for g in groups.values():
        if len(g) > 1:
            more = _disambiguate(g, taken)
            names.update(more)
            taken.update(more.values())
    return names


def safe_target(out_dir: str | os.PathLike[str], name: Path, source: Path) -> Path:
    """``out_dir/name``, checked to resolve below ``out_dir`` (ValueError naming the input file
    and both paths otherwise)."""
    out = Path(out_dir)
    target = out / name
    root = out.resolve()
    if not target.resolve().is_relative_to(root) or target.resolve() == root:
        raise ValueError(
            f"import_commonroad(): the output folder of {source} ({target.resolve()}) would lie "
            f"outside --out {root}"
        )
    return target


def write_scenario_checked(sc: ScenarioDoc, path: Path) -> None:
    """Validate and write a scenario like :func:`dse.data.scenario.write_scenario`, but validate the
    road users' rows with numpy (they are most of the file: finite by construction, time
    strictly increasing) and the rest with :func:`validate_scenario`."""
    for i, user in enumerate(sc["road_users"]):
        rows = np.asarray(user["trajectory"], dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != 5 or not np.isfinite(rows).all():
            raise ValueError(f"road_users[{i}].trajectory must hold finite rows [t, x, y, yaw, v]")
        if (np.diff(rows[:, 0]) <= 0).any():
            raise ValueError(f"road_users[{i}].trajectory time must increase strictly")
    light = {
        **sc,
        "road_users": [{**u, "trajectory": u["trajectory"][:2]} for u in sc["road_users"]],
    }
    validate_scenario(light, where=f"write_scenario({path.name})")
    atomic_write_text(path, json.dumps(sc, separators=(",", ":"), allow_nan=False) + "\n")
