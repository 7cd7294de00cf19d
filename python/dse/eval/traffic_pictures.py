"""The pictures of the closed loop among recorded traffic: per online situation, the drive
with the most samples of it, every method's driven path against the human among the replayed
vehicles (the drawing itself is a function handed in, e.g. :mod:`dse.viz.traffic_loop`), kept
across resumed runs while what it was drawn from is unchanged."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from dse.data.buffer import SITUATIONS
from dse.data.scenario import read_scenario
from dse.data.trajectory import Drive
from dse.irl.registry import HUMAN
from dse.util.fmt import slug
from dse.util.io import file_digest
from dse.util.workers import spawn_pool

__all__ = ["TrafficPictures", "draw_pictures"]

#: Draws one drive: (scenario doc, human, drives by method, collision start times by method,
#: picture path, animation path or None, title) -> the file names written.
TrafficPictures = Any


def _stored_drive(d: dict[str, list[float]]) -> Drive:
    arr = {k: np.asarray(v, float) for k, v in d.items()}
    zeros = np.zeros_like(arr["t"])
    return Drive(
        t=arr["t"], x=arr["x"], y=arr["y"], yaw=arr["yaw"], v=arr["v"], a=zeros, steer=zeros
    )


def _draw_one(job: tuple[Any, ...]) -> list[str]:
    """One drive's pictures in a worker: ``job`` = (pictures, its arguments...)."""
    pictures, *args = job
    return list(pictures(*args))


def draw_pictures(
    results: list[dict[str, Any]],
    out: Path,
    animations: bool,
    workers: int,
    pictures: TrafficPictures,
) -> list[str]:
    """Per online situation, the drive with the most human samples of it, every method drawn
    (in ``workers`` processes; ``pictures`` must be a module-level function; with
    ``animations`` a GIF too). A picture whose drive
    result, title and drawing code are those it was drawn from (``paths_<situation>.source``) is
    kept, so a resumed run does not draw it again."""
    jobs: list[tuple[Any, ...]] = []
    kept: list[str] = []
    stamps: list[tuple[Path, str]] = []
    code = _drawing_code_digest(pictures)
    order: list[str] = []
    for label, name in SITUATIONS.items():
        counts = [int(np.sum(np.asarray(r["labels"]) == label)) for r in results]
        if not counts or max(counts) == 0:
            continue
        r = results[int(np.argmax(counts))]
        drives = {m: _stored_drive(d) for m, d in r["drives"].items()}
        human = drives.pop(HUMAN)
        collisions = {
            m: [c["time_s"] for c in s["collisions"]] for m, s in r["scores"].items() if m != HUMAN
        }
        stem = slug(name.replace("/", "-"))
        gif = out / f"drive_{stem}.gif" if animations else None
        title = f"{name}: {r['name']} ({max(counts)} of {len(r['labels'])} samples)"
        png = out / f"paths_{stem}.png"
        files = [png] + ([gif] if gif is not None else [])
        order += [f.name for f in files]
        key = json.dumps([r, title, [f.name for f in files], code], sort_keys=True, default=str)
        digest = hashlib.sha256(key.encode()).hexdigest()[:16]
        stamp = out / f"paths_{stem}.source"
        if all(f.exists() for f in files) and stamp.exists() and stamp.read_text() == digest:
            kept += [f.name for f in files]
            continue
        stamp.unlink(missing_ok=True)  # drawn again below; a killed draw leaves no stale stamp
        stamps.append((stamp, digest))
        scenario = read_scenario(r["scenario"])
        jobs.append((pictures, scenario, human, drives, collisions, png, gif, title))
    drawn: list[str] = []
    if jobs:
        with spawn_pool(workers, len(jobs)) as pool:
            drawn = [name for files in pool.map(_draw_one, jobs) for name in files]
    for stamp, digest in stamps:
        stamp.write_text(digest)
    written = set(kept + drawn)
    return [n for n in order if n in written] + [n for n in drawn if n not in order]


def _drawing_code_digest(pictures: TrafficPictures) -> dict[str, str]:
    """Digests of the drawing code: the module of ``pictures`` and every loaded ``dse.viz``
    module (a changed plot is drawn again on resume)."""
    names = sorted(
        n
        for n in sys.modules
        if n == getattr(pictures, "__module__", "") or n.startswith("dse.viz")
    )
    files = {n: getattr(sys.modules[n], "__file__", None) for n in names}
    return {n: file_digest(Path(f)) for n, f in files.items() if f}
