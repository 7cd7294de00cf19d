"""One recorded vehicle, one drive: the NGSIM scenes come as overlapping time windows of one
recording (``USA_Lanker-1_1_T-1`` and ``USA_Lanker-1_15_T-1`` share 22 vehicles, sample for
sample), and ``with-traffic-lights/`` repeats whole files of the other folders. Split by file,
a vehicle recorded in a training file and a test file was trained on and then scored as
held out: 141 of the 295 held-out drives were such copies before this check.

After a batch is imported, every written vehicle whose recorded track (times, positions,
headings, speeds, size) equals another's is kept once: in a test file if any copy is in one
(the held-out set keeps its drives and training loses the copies), else in a file whose map
carries traffic lights (they make red-light cycles), else in the first file. The other copies'
scenario and odometry files are deleted and each is reported as a ``duplicate`` skip naming
the copy that was kept. Pieces of one vehicle in disjoint time windows are not copies and stay.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from dse.importers.commonroad.reader import Skip
from dse.importers.commonroad.tracks import TrackData

__all__ = ["drop_duplicate_tracks", "recording_digest"]


def recording_digest(track: TrackData) -> str:
    """A digest of a recorded track: its type, size and samples (t, x, y, yaw, v) to 1e-4."""
    rows = np.column_stack([track.t, track.x, track.y, track.yaw, track.v])
    h = hashlib.sha256(f"{track.obstacle_type}:{track.length_m:.4f}:{track.width_m:.4f}".encode())
    h.update(np.ascontiguousarray(np.round(rows, 4)).tobytes())
    return h.hexdigest()[:20]


class _Result(Protocol):  # dse.importers.commonroad.convert.FileResult
    file: str
    split: str
    lights: int
    tracks: list[dict[str, Any]]
    skipped: list[Skip]
    situations: Counter[str]
    cycles_at_horizon: Counter[str]
    standing: int


def _remove(result: _Result, record: dict[str, Any], kept: tuple[_Result, dict[str, Any]]) -> None:
    for key in ("scenario", "odometry"):
        Path(record[key]).unlink(missing_ok=True)
    folder = Path(record["scenario"]).parent
    if folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()
    result.tracks.remove(record)
    result.situations.subtract(record["situations"])
    result.cycles_at_horizon.subtract(record["cycles_at_horizon"])
    result.situations = +result.situations  # drop the zero counts
    result.cycles_at_horizon = +result.cycles_at_horizon
    result.standing -= int(record["standing"])
    where = Path(result.file).name
    oid = record["obstacle_id"]
    other, rec = kept
    result.skipped.append(
        Skip(
            where,
            "track",
            oid,
            "duplicate",
            f"{where}: obstacle {oid}: the same recorded track as {Path(other.file).name}: "
            f"obstacle {rec['obstacle_id']} ({other.split} split), kept there only",
        )
    )


def drop_duplicate_tracks(results: Sequence[_Result]) -> int:
    """Keeps every recorded track once over ``results`` (in file order; see the module
    docstring): deletes the other copies' files, updates the results' counts and records a
    ``duplicate`` skip for each. Returns how many copies were dropped."""
    copies: dict[str, list[tuple[int, _Result, dict[str, Any]]]] = {}
    for order, r in enumerate(results):
        for rec in r.tracks:
            copies.setdefault(rec["recording"], []).append((order, r, rec))
    dropped = 0
    for group in copies.values():
        if len(group) < 2:
            continue
        keep = min(group, key=lambda g: (g[1].split != "test", g[1].lights == 0, g[0]))
        for entry in group:
            if entry is not keep:
                _remove(entry[1], entry[2], (keep[1], keep[2]))
                dropped += 1
    return dropped
