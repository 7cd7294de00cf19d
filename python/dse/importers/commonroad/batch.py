"""A batch of CommonRoad files imported on an executor (``dse import commonroad --workers N
--executor {local,ray}``), resumable file by file, and its summary.

One file is the unit of work (:func:`dse.importers.commonroad.convert.import_file`): it writes
its own output folder and returns its :class:`FileResult`, in this process (``workers=1``), in
local worker processes, or as Ray tasks (:class:`dse.util.workers.Executor`). The parent takes
the results in file order whatever order they finish in, then drops duplicate tracks over the
whole batch (:mod:`.duplicates`: that needs every file) and writes ``summary.json``, so every
executor and worker count gives the same outputs and summary (but the timings).

**Resume.** As each file's result comes back, the parent seals it in
``OUT/.import-progress/<digest>.json`` (atomically) with what it was made from: the input's
path, size and modification time, the output folder and the :class:`ImportConfig`. A rerun into
the same ``OUT`` after a killed import takes a sealed file's result instead of importing it
again when all of these match and the files it lists are still there; any other file is
imported afresh. The folder goes once ``summary.json`` is written; an earlier summary is
deleted when a batch starts, so a folder with a summary is a finished import.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from dse.data.buffer import SITUATIONS
from dse.importers.commonroad.convert import (
    FileResult,
    collect_files,
    import_file,
    no_vehicle_skip,
)
from dse.importers.commonroad.duplicates import drop_duplicate_tracks
from dse.importers.commonroad.outputs import output_names, safe_target
from dse.importers.commonroad.reader import ImportConfig, Skip
from dse.util.config import to_jsonable
from dse.util.io import atomic_write_json
from dse.util.workers import Executor

__all__ = ["PROGRESS_DIR", "ImportSummary", "import_commonroad"]

logger = logging.getLogger(__name__)

#: Below the output folder: the sealed results of a batch still running (or killed).
PROGRESS_DIR = ".import-progress"


@dataclass
class ImportSummary:
    """What a batch import made: per file results plus totals (see :meth:`to_dict`)."""

    results: list[FileResult]
    seconds: float

    @property
    def skipped(self) -> list[Skip]:
        return [s for r in self.results for s in r.skipped]

    @property
    def imported_files(self) -> int:
        return sum(1 for r in self.results if r.tracks)

    @property
    def tracks(self) -> int:
        return sum(len(r.tracks) for r in self.results)

    def to_dict(self) -> dict[str, Any]:
        skipped = self.skipped
        counts: dict[str, Counter[str]] = {}
        for s in skipped:
            counts.setdefault(s.kind, Counter())[s.reason] += 1
        per_folder: dict[str, dict[str, Any]] = {}
        for r in self.results:
            f = per_folder.setdefault(
                r.folder,
                {
                    "files": 0,
                    "imported_files": 0,
                    "test_files": 0,
                    "tracks": 0,
                    "samples": 0,
                    "cycles_at_horizon": 0,
                    "skipped_tracks": Counter(),
                    "situations": Counter(),
                },
            )
            f["files"] += 1
            f["imported_files"] += int(bool(r.tracks))
            f["test_files"] += int(r.split == "test")
            f["tracks"] += len(r.tracks)
            f["samples"] += sum(t["samples"] for t in r.tracks)
            f["cycles_at_horizon"] += sum(r.cycles_at_horizon.values())
            f["skipped_tracks"].update(s.reason for s in r.skipped if s.kind == "track")
            f["situations"].update(r.cycles_at_horizon)
        for f in per_folder.values():
            f["skipped_tracks"] = dict(f["skipped_tracks"])
            f["situations"] = dict(f["situations"])
        situations: Counter[str] = Counter()
        at_h: Counter[str] = Counter()
        for r in self.results:
            situations.update(r.situations)
            at_h.update(r.cycles_at_horizon)
        return {
            "files": len(self.results),
            "imported_files": self.imported_files,
            "tracks": self.tracks,
            "planning_scenarios": [pl for r in self.results for pl in r.planning],
            "seconds": round(self.seconds, 3),
            "files_per_s": round(len(self.results) / self.seconds, 3) if self.seconds else 0.0,
            "situation_ids": {str(k): v for k, v in SITUATIONS.items()},
            "situations_all_samples": dict(situations),
            "situations_cycles_at_horizon": dict(at_h),
            "standing_samples": sum(r.standing for r in self.results),
            "lights_dropped_run_at_red": sum(r.lights_dropped for r in self.results),
            "skipped_counts": {k: dict(v) for k, v in counts.items()},
            "per_folder": per_folder,
            "skipped": [asdict(s) for s in skipped],
            "scenarios": [r.to_dict() for r in self.results],
        }


def _import_job(job: tuple[str, str, ImportConfig, str]) -> tuple[str, FileResult]:
    """One file of the batch (a module-level function: it runs in worker processes and Ray
    tasks); returns the file's path with its result."""
    path, out, config, name = job
    target = safe_target(out, Path(name), Path(path))
    if target.is_dir():  # a killed or earlier run's outputs of this file: none may linger
        for stale in [*target.glob("*.json"), *target.glob("*.csv")]:
            stale.unlink()
    return path, import_file(path, out, config, Path(name))


def _origin(path: Path, name: Path, config: ImportConfig) -> dict[str, Any]:
    """What a file's result is made from: a sealed result is reused only where this matches."""
    st = path.stat() if path.is_file() else None
    return {
        "file": str(path),
        "size": st.st_size if st else None,
        "mtime_ns": st.st_mtime_ns if st else None,
        "name": str(name),
        "config": to_jsonable(config),
    }


def _seal_path(progress: Path, name: Path) -> Path:
    return progress / f"{hashlib.sha1(str(name).encode()).hexdigest()[:16]}.json"


def _sealed(seal: Path, origin: dict[str, Any]) -> FileResult | None:
    """The sealed result of a killed run's file, if it was made from ``origin`` and the files it
    lists are all there; None otherwise (a damaged seal too: that file is imported again)."""
    if not seal.is_file():
        return None
    try:
        doc = json.loads(seal.read_text(encoding="utf-8"))
        if doc["origin"] != origin:
            return None
        result = FileResult.from_dict(doc["result"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        logger.warning(
            "%s: unreadable sealed result (%s): importing %s again", seal, err, origin["file"]
        )
        return None
    written = [Path(t[k]) for t in result.tracks for k in ("scenario", "odometry")]
    written += [Path(pl["scenario"]) for pl in result.planning]
    return result if all(p.is_file() for p in written) else None


def import_commonroad(
    files: Iterable[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    config: ImportConfig | None = None,
    *,
    progress: bool = False,
    report: Callable[[Skip], None] | None = None,
    workers: int = 1,
    executor: Executor | None = None,
) -> ImportSummary:
    """Import CommonRoad files (folders: every ``*.xml`` / ``*.pb`` below) into ``out_dir`` (see
    :func:`import_file`; one output folder per file, unique and below ``out_dir``, see
    :mod:`.outputs`) and write ``out_dir/summary.json``. ``workers``: files imported at once (1:
    in this process; 0: one per CPU), on ``executor`` (default: local processes); a killed
    batch resumes from the files it finished (module docstring). Each skip is passed to `report`
    (default: a ``logging`` warning) as its file comes back, except the routine ones
    (``too_short``, ``not_a_vehicle``, and the ``duplicate`` copies dropped after the batch,
    logged as one count): all are in the summary. Bad input never stops the batch. ValueError
    before anything is written for the same file given twice."""

    config = config or ImportConfig()
    executor = executor or Executor()
    if workers < 0:
        raise ValueError(f"import_commonroad(): workers must be >= 0, got {workers}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = collect_files(files)
    names = output_names(paths)
    for p in paths:
        safe_target(out, names[p], p)
    emit = report or (lambda s: logger.warning("%s", s.message))
    progress_dir = out / PROGRESS_DIR
    start = time.perf_counter()
    by_file: dict[str, FileResult] = {}
    origins = {str(p): _origin(p, names[p], config) for p in paths}
    seals = {str(p): _seal_path(progress_dir, names[p]) for p in paths}
    for p in paths:
        sealed = _sealed(seals[str(p)], origins[str(p)])
        if sealed is not None:
            by_file[str(p)] = sealed
    if by_file:
        logger.info("%s: %d of %d files already imported (resumed)", out, len(by_file), len(paths))
    todo = [p for p in paths if str(p) not in by_file]
    jobs = [(str(p), str(out), config, str(names[p])) for p in todo]
    bar = tqdm(
        total=len(paths),
        initial=len(by_file),
        unit="file",
        desc="import commonroad",
        disable=not progress,
    )
    tracks = sum(len(r.tracks) for r in by_file.values())  # before duplicates are dropped
    progress_dir.mkdir(exist_ok=True)
    # An earlier batch's summary would describe a folder this batch is rewriting.
    (out / "summary.json").unlink(missing_ok=True)
    results = executor.imap_unordered(
        _import_job, jobs, workers, [str(p) for p in todo], "import commonroad"
    )
    for path, r in results:
        for s in r.skipped:
            if s.reason not in ("too_short", "not_a_vehicle"):
                emit(s)
        atomic_write_json(
            seals[path], {"origin": origins[path], "result": r.to_dict()}, indent=None
        )
        by_file[path] = r
        tracks += len(r.tracks)
        bar.update(1)
        bar.set_postfix(tracks=tracks)
    bar.close()
    ordered = [by_file[str(p)] for p in paths]
    if config.drop_duplicates:
        copies = drop_duplicate_tracks(ordered)
        if copies:
            logger.info("%d recorded tracks were copies of others: kept once", copies)
        for r in ordered:
            if not r.tracks and not any(s.kind == "file" for s in r.skipped):
                r.skipped.append(no_vehicle_skip(r, Path(r.file).name))
    summary = ImportSummary(results=ordered, seconds=time.perf_counter() - start)
    atomic_write_json(out / "summary.json", summary.to_dict(), indent=1, default=str)
    shutil.rmtree(progress_dir, ignore_errors=True)
    return summary
