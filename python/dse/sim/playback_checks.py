"""The checks of a buffer build (:func:`dse.sim.playback.build_buffer`): the labels of every
buffered sample, a build with nothing to buffer, and the share of filtered cycles."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dse.data.buffer import Buffer
from dse.data.odometry import Odometry
from dse.data.scenario import SITUATION_NAMES, ScenarioDoc

__all__ = ["FILTER_WARN_RATE", "check_unit_labels", "filter_check", "no_units_message"]

logger = logging.getLogger("dse.sim.playback")

#: Share of filtered cycles above which a build warns (see :func:`build_buffer`).
FILTER_WARN_RATE = 0.5


def check_unit_labels(
    odo: Odometry, samples: np.ndarray, segment_id: int, known: set[int], where: str
) -> None:
    """ValueError naming the drive, the column, the sample (its CSV line) and the allowed
    values when a buffered sample's segment id is not one of the scenario's segments or its
    situation is not in 1..4."""
    if segment_id not in known:
        i = int(samples[0])
        raise ValueError(
            f"{where}: column segment_id, sample {i} (CSV line {i + 2}): must be -1 (no segment) "
            f"or a segment id of the scenario {sorted(known)}, got {segment_id}"
        )
    situation = np.asarray(odo.situation)[samples]
    bad = np.flatnonzero(~np.isin(situation, sorted(SITUATION_NAMES)))
    if len(bad):
        i = int(samples[bad[0]])
        raise ValueError(
            f"{where}: column situation, sample {i} (CSV line {i + 2}): must be one of "
            f"{sorted(SITUATION_NAMES)} where a cycle is buffered (segment {segment_id}), "
            f"got {int(situation[bad[0]])}"
        )


def no_units_message(scenario: ScenarioDoc, drives: Sequence[Odometry], min_future_s: float) -> str:
    """Why :func:`plan_units` found nothing to buffer: the drives' and the scenario's segment
    ids side by side."""
    in_drives = sorted({int(k) for odo in drives for k in np.unique(odo.segment_id)})
    in_scenario = sorted(int(seg["id"]) for seg in scenario.get("segments", []))
    return (
        f"build_buffer(): no odometry sample lies in a scenario segment with "
        f"{min_future_s} s of recorded future ({len(drives)} drive(s), "
        f"{sum(len(o) for o in drives)} samples; segment ids in the drives {in_drives[:20]}, "
        f"in the scenario {in_scenario[:20]}): the buffer would hold zero cycles"
    )


def filter_check(out: Path, filter_distance_m: float) -> dict[str, Any]:
    """The buffer's filtered share and its warnings; ValueError when every cycle is filtered."""
    filtered_flags = Buffer(out).index["filtered"].astype(bool)
    total, filtered = len(filtered_flags), int(filtered_flags.sum())
    rate = filtered / total if total else 0.0
    why = (
        f"demonstration farther than filter_distance_m = {filter_distance_m} m from "
        "every valid policy, or no valid policy"
    )
    if total and filtered == total:
        raise ValueError(
            f"build_buffer(): every one of the {total} cycles in {out} is filtered ({why}): "
            "no usable cycle; do the drives belong to this scenario, is their time in seconds?"
        )
    warnings = []
    if rate > FILTER_WARN_RATE:
        warnings.append(
            f"{filtered} of {total} cycles ({100 * rate:.1f} %) are filtered ({why}), more than "
            f"{100 * FILTER_WARN_RATE:.0f} %: do the drives belong to this scenario, is their "
            "time in seconds?"
        )
        logger.warning("build_buffer(): %s", warnings[-1])
    return {"filtered_rate": round(rate, 4), "warnings": warnings}
