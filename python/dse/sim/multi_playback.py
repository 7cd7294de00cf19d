"""Playback of many scenarios into one buffer: the imported recordings (one scenario and one
odometry per recorded vehicle, as ``dse import commonroad`` writes them), found, selected per
recording and played back as one multi-scenario buffer with splits by recording.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dse.data.buffer import create_or_check_manifest, seal
from dse.data.odometry import Odometry
from dse.data.scenario import ScenarioDoc, read_scenario
from dse.sim.playback import (
    PLAYBACK_ADDED_FIELDS,
    SEGMENT_ID_STRIDE,
    PlaybackConfig,
    Unit,
    plan_units,
    playback_manifest,
    run_jobs,
    worker_threads,
)
from dse.util.workers import Executor

__all__ = [
    "DriveSource",
    "SelectionConfig",
    "build_multi_buffer",
    "find_drive_sources",
]


# Many scenarios: imported recordings (one scenario + one odometry per recorded vehicle)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DriveSource:
    """One recorded drive with its own scenario, as ``dse import commonroad`` writes them:
    ``scenario`` (JSON) and ``odometry`` (CSV) paths; ``name`` identifies it in the buffer
    (``<folder>/<file stem>/<obstacle id>``); ``group`` is the recording it belongs to (the
    CommonRoad file: the unit of the split and of ``max_cycles_per_group``)."""

    scenario: str
    odometry: str
    name: str
    group: str


def find_drive_sources(paths: Sequence[str | Path]) -> list[DriveSource]:
    """Drive sources from import output folders (every ``*.json`` below with a ``*.csv`` of the
    same stem beside it) or from scenario JSON files (CSV beside), sorted by name. Raises
    ValueError naming the path when a path does not exist or a folder holds no pair."""
    found: dict[str, DriveSource] = {}
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            pairs = [j for j in sorted(p.rglob("*.json")) if j.with_suffix(".csv").is_file()]
            if not pairs:
                raise ValueError(
                    f"find_drive_sources(): {p} holds no scenario JSON + odometry CSV pair "
                    "(run `dse import commonroad ... --out DIR` first)"
                )
            base = p
        elif p.is_file() and p.suffix == ".json":
            if not p.with_suffix(".csv").is_file():
                raise ValueError(
                    f"find_drive_sources(): {p} has no odometry "
                    f"{p.with_suffix('.csv').name} beside it"
                )
            pairs, base = [p], p.parent.parent.parent
        else:
            raise ValueError(f"find_drive_sources(): {p} is neither a folder nor a scenario JSON")
        for j in pairs:
            try:
                rel = j.relative_to(base)
            except ValueError:
                rel = Path(j.name)
            name = str(rel.with_suffix(""))
            found[name] = DriveSource(
                scenario=str(j.resolve()),
                odometry=str(j.with_suffix(".csv").resolve()),
                name=name,
                group=str(rel.parent) if str(rel.parent) != "." else j.parent.name,
            )
    return [found[k] for k in sorted(found)]


@dataclass(frozen=True)
class SelectionConfig:
    """Which drives of many enter a multi-scenario buffer (recorded in its manifest)."""

    min_track_s: float = 5.0  #: Drives shorter than this are skipped (counted ``too_short``).
    #: At most this many cycles per group (recording); whole drives are kept, in a seeded random
    #: order, until the next one would pass the cap (``over_cap``). 0: no cap.
    max_cycles_per_group: int = 0
    seed: int = 0  #: Order of the drives tried against the cap.

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_track_s) and self.min_track_s >= 0):
            raise ValueError(f"SelectionConfig.min_track_s must be >= 0, got {self.min_track_s!r}")
        if self.max_cycles_per_group < 0:
            raise ValueError(
                "SelectionConfig.max_cycles_per_group must be >= 0, "
                f"got {self.max_cycles_per_group}"
            )


def _group_seed(seed: int, group: str) -> int:
    return (seed * 1_000_003 + sum((i + 1) * ord(c) for i, c in enumerate(group))) % 2**32


_Loaded = tuple[DriveSource, ScenarioDoc, Odometry, int]


@dataclass
class _Skips:
    """The drives left out of a multi-scenario build: each as a summary entry, counted by
    reason; the unexpected ones (not short, over the cap or without cycles) also go to
    ``emit``."""

    emit: Callable[[str], Any]
    skipped: list[dict[str, Any]] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)

    def add(self, src: DriveSource, reason: str, message: str) -> None:
        """Records that ``src`` is left out for ``reason``."""
        self.counts[reason] = self.counts.get(reason, 0) + 1
        self.skipped.append({"name": src.name, "reason": reason, "message": message})
        if reason not in ("too_short", "over_cap", "no_cycles"):
            self.emit(message)


def _load_sources(
    sources: Sequence[DriveSource],
    config: PlaybackConfig,
    selection: SelectionConfig,
    skips: _Skips,
) -> list[_Loaded]:
    """Reads every source in name order: (source, scenario, odometry, number of cycles) of
    those that can be read, last at least ``min_track_s`` and have a cycle to play back."""
    loaded: list[_Loaded] = []
    for src in sorted(sources, key=lambda s: s.name):
        try:
            scenario = read_scenario(src.scenario)
            odo = Odometry.from_csv(src.odometry)
        except (ValueError, OSError, KeyError) as err:
            skips.add(src, "bad_input", f"{src.name}: cannot be read: {err}")
            continue
        if odo.duration_s < selection.min_track_s:
            skips.add(
                src,
                "too_short",
                f"{src.name}: track of {odo.duration_s:.1f} s is shorter than "
                f"min_track_s = {selection.min_track_s} s",
            )
            continue
        try:
            n_cycles = sum(len(u.samples) for u in plan_units(scenario, [odo], config, [src.name]))
        except ValueError as err:
            skips.add(src, "bad_labels", str(err))
            continue
        if n_cycles == 0:
            skips.add(
                src, "no_cycles", f"{src.name}: no cycle with {config.min_future_s} s of future"
            )
            continue
        loaded.append((src, scenario, odo, n_cycles))
    return loaded


def _cap_groups(loaded: list[_Loaded], selection: SelectionConfig, skips: _Skips) -> list[_Loaded]:
    """The drives kept under ``max_cycles_per_group``: per group, in an order drawn from the
    group's seed, every drive that still fits (the first always), in their original order."""
    by_group: dict[str, list[int]] = {}
    for k, (src, *_rest) in enumerate(loaded):
        by_group.setdefault(src.group, []).append(k)
    keep: set[int] = set()
    for group, members in by_group.items():
        order = np.random.default_rng(_group_seed(selection.seed, group)).permutation(members)
        total = 0
        for k in order:
            n = loaded[int(k)][3]
            if total + n <= selection.max_cycles_per_group or total == 0:
                keep.add(int(k))
                total += n
            else:
                skips.add(loaded[int(k)][0], "over_cap", f"{loaded[int(k)][0].name}: over the cap")
    return [x for k, x in enumerate(loaded) if k in keep]


def _plan_jobs(
    loaded: list[_Loaded], config: PlaybackConfig, out: Path, workers: int
) -> tuple[list[dict[str, Any]], list[Unit], list[tuple[Any, ...]]]:
    """The manifest's drive table, the playback units (drive ids in ``loaded`` order, segment
    ids ``drive_id * SEGMENT_ID_STRIDE + local id``) and one worker job per unit."""
    drives_table = []
    units: list[Unit] = []
    jobs: list[tuple[Any, ...]] = []
    threads, prefetch = worker_threads(workers)
    for drive_id, (src, scenario, odo, _n) in enumerate(loaded):
        drive_units = plan_units(scenario, [odo], config)
        drives_table.append(
            {
                "drive_id": drive_id,
                "name": src.name,
                "group": src.group,
                "scenario": src.scenario,
                "odometry": src.odometry,
                "split": scenario.get("split", ""),
                "scenario_name": scenario.get("name", ""),
                "cycles": sum(len(u.samples) for u in drive_units),
            }
        )
        for u in drive_units:
            if u.segment_id >= SEGMENT_ID_STRIDE:
                raise ValueError(
                    f"build_multi_buffer(): {src.name}: segment id {u.segment_id} must be below "
                    f"{SEGMENT_ID_STRIDE}"
                )
            unit = dataclasses.replace(
                u, drive_id=drive_id, segment_id=drive_id * SEGMENT_ID_STRIDE + u.segment_id
            )
            attrs = {
                "scenario": src.scenario,
                "source": src.name,
                "group": src.group,
                "local_segment_id": u.segment_id,
            }
            job = (len(units), src.scenario, odo, unit, str(out), config, threads, attrs)
            jobs.append((*job, None, prefetch))
            units.append(unit)
    return drives_table, units, jobs


def build_multi_buffer(
    sources: Sequence[DriveSource],
    out: str | Path,
    config: PlaybackConfig,
    selection: SelectionConfig | None = None,
    workers: int | None = None,
    progress: bool = True,
    report: Any = None,
    executor: Executor | None = None,
) -> dict[str, Any]:
    """Plays back many drives, each in its own scenario, into ONE buffer at ``out`` (on
    ``workers`` processes of ``executor``, default: local).

    Drive ids are unique across scenarios (their order in the sorted ``sources`` after the
    selection); segment ids are ``drive_id * SEGMENT_ID_STRIDE + the scenario's segment id``,
    unique too. The manifest lists every drive under ``"scenarios"`` (drive id, name, group,
    scenario, odometry, split); every shard carries ``scenario``, ``source`` (the name),
    ``group`` and ``local_segment_id``. Splits come from the scenarios' segments (the import
    splits by file). A source that cannot be read is
    skipped with a message (``report``: a callable taking it, default: ignored; all of them are
    in the summary's ``skipped``) and the batch goes on; short drives and drives over the
    per-group cap are counted. Idempotent and resumable like :func:`build_buffer`; resuming
    with another selection is refused."""

    if config.demonstrations != "projected":
        raise ValueError(
            "build_multi_buffer(): recorded drives have no hidden theta*; demonstrations must be "
            f"'projected', got {config.demonstrations!r}"
        )
    selection = selection or SelectionConfig()
    workers = workers or os.cpu_count() or 1
    out = Path(out)
    skips = _Skips(report or (lambda message: None))
    loaded = _load_sources(sources, config, selection, skips)
    if selection.max_cycles_per_group:
        loaded = _cap_groups(loaded, selection, skips)
    if len(loaded) > np.iinfo(np.int16).max:
        raise ValueError(
            f"build_multi_buffer(): {len(loaded)} drives exceed the buffer's int16 drive ids; "
            "lower max_cycles_per_group or split the sources"
        )
    drives_table, units, jobs = _plan_jobs(loaded, config, out, workers)
    manifest = create_or_check_manifest(
        out,
        playback_manifest(
            config,
            scenarios=drives_table,
            selection=dataclasses.asdict(selection),
        ),
        defaults={"playback": PLAYBACK_ADDED_FIELDS},
    )
    names = [f"{drives_table[u.drive_id]['name']} ({u.name})" for u in units]
    result = run_jobs(jobs, [len(u.samples) for u in units], workers, progress, executor, names)
    manifest = seal(out)
    return {
        **result,
        "drives": len(loaded),
        "sources": len(sources),
        "skipped_counts": skips.counts,
        "skipped": skips.skipped,
        "manifest": manifest.get("code_version"),
    }
