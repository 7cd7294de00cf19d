"""The baselines every open-loop evaluation scores beside a method, on the same buffer and split
(DESIGN.md, "Evaluation"; issue 12): the buffer's hand-tuned theta0, a uniform choice among the
valid policies (theta = 0), the demonstration floor (the closest valid policy) and the best
single fixed theta found by direct search on the *training* split of the buffer the run was
trained on (:mod:`dse.irl.direct_search`). Every table reports standing and moving cycles apart
(:func:`standing_cycles`), per situation, with counts, and relates the method to the baselines:
ratios to theta0 and to direct search, and the normalised ED
``(ED - floor) / (ED_uniform - floor)`` (0: the floor, 1: no better than uniform).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dse.data.buffer import Buffer, BufferError
from dse.irl.base import score_cycles
from dse.irl.data import CycleData
from dse.irl.direct_search import (
    RESULT_FILE,
    DirectSearchConfig,
    DirectSearchResult,
    buffer_fingerprint,
    fit_direct_search,
    load_direct_search,
    theta0_of,
)
from dse.irl.registry import BASELINES, DIRECT_SEARCH
from dse.util.io import atomic_write_json

__all__ = [
    "MOTIONS",
    "MOTION_RULE",
    "PLANNER_FIELDS",
    "STANDING_PATH_M",
    "STANDING_SPEED_MPS",
    "DirectSearchCache",
    "baseline_cycles",
    "check_same_planner",
    "motion_table",
    "standing_cycles",
]

#: A cycle is *standing* when the ego speed at the cycle (``ego_state[3]``) is below this...
STANDING_SPEED_MPS = 0.5
#: ...and the human's recorded path over the horizon stays within this of its start.
STANDING_PATH_M = 1.0
MOTIONS = ("moving", "standing")
MOTION_RULE = (
    f"standing: ego speed < {STANDING_SPEED_MPS:g} m/s at the cycle and the human's recorded path "
    f"within {STANDING_PATH_M:g} m of its start over the horizon (an evaluation grouping, never a "
    "model input); moving: every other cycle"
)
#: Manifest entries two buffers must share for a model trained on one to be scored on the other
#: (``"playback.x"``: the entry ``x`` of the manifest's ``playback`` table).
PLANNER_FIELDS = (
    "policies",
    "steps",
    "demonstration",
    "feature_names",
    "playback.horizon_s",
    "playback.dt_s",
)


def standing_cycles(buffer: Buffer, positions: np.ndarray) -> np.ndarray:
    """Which of the cycles ``positions`` (n,) are standing (:data:`MOTION_RULE`) (n,) bool."""
    block = buffer.read(np.asarray(positions, dtype=np.int64), ["ego_state", "human_path"])
    speed = block["ego_state"][:, 3]
    path = block["human_path"].astype(np.float64)  # (n, steps + 1, 2), NaN past its end
    reach = np.linalg.norm(path - path[:, :1], axis=-1)
    reach = np.where(np.isfinite(reach), reach, 0.0).max(axis=1)
    return (speed < STANDING_SPEED_MPS) & (reach < STANDING_PATH_M)


def _entry(manifest: dict[str, Any], field: str) -> Any:
    if field.startswith("playback."):
        return (manifest.get("playback") or {}).get(field.split(".", 1)[1])
    return manifest.get(field)


def check_same_planner(trained_on: Buffer, evaluated: Buffer) -> None:
    """Raises ValueError naming the first :data:`PLANNER_FIELDS` entry in which the buffer
    ``evaluated`` differs from the run's training buffer ``trained_on``."""
    for field in PLANNER_FIELDS:
        a, b = _entry(trained_on.manifest, field), _entry(evaluated.manifest, field)
        if a != b:
            raise ValueError(
                f"evaluate_run(): --buffer {evaluated.root} was built with other planner "
                f"parameters than the run's training buffer {trained_on.root}: {field} is "
                f"{b!r}, expected {a!r}; evaluate on a buffer built with the same planner "
                "parameters"
            )


class DirectSearchCache:
    """The direct-search theta of each training buffer, found once per command invocation.

    :meth:`add_run` takes the theta of a direct-search run passed in the same command; otherwise
    :meth:`get` reuses ``RUN/evaluation/direct_search.json`` when it was fitted with the same
    options on the same buffer, else fits on the training split now and writes that file."""

    def __init__(
        self,
        config: DirectSearchConfig | None = None,
        found: dict[str, tuple[DirectSearchResult, str]] | None = None,
    ):
        self.config = config or DirectSearchConfig()
        self._found: dict[str, tuple[DirectSearchResult, str]] = dict(found or {})

    def found(self) -> dict[str, tuple[DirectSearchResult, str]]:
        """The results found so far (training buffer: result and source), to hand to a cache
        in another process (``DirectSearchCache(config, found)``)."""
        return dict(self._found)

    def add_run(self, run: Path) -> bool:
        """Remembers the theta of ``run`` if it is a direct-search run; returns whether it is."""
        try:
            result = load_direct_search(run)
        except (ValueError, FileNotFoundError):
            return False
        self._found.setdefault(result.buffer, (result, f"direct-search run {run}"))
        return True

    def get(self, train_buffer: Path, eval_dir: Path) -> tuple[DirectSearchResult, str]:
        """The result for the training buffer ``train_buffer`` and where it came from."""
        key = str(train_buffer.resolve())
        if key in self._found:
            return self._found[key]
        cache = eval_dir / RESULT_FILE
        if cache.exists():
            try:
                result = DirectSearchResult.from_json(json.loads(cache.read_text()))
            except (ValueError, json.JSONDecodeError):
                result = None
            if (
                result is not None
                and result.buffer == key
                and result.buffer_fingerprint == buffer_fingerprint(Buffer(train_buffer))
                and result.config.same_search(self.config)
            ):
                self._found[key] = (result, f"cache {cache}")
                return self._found[key]
        print(f"dse evaluate: direct search on the train split of {key}", file=sys.stderr)
        result, _, _ = fit_direct_search(train_buffer, self.config)
        eval_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(cache, result.to_json(), indent=1)
        self._found[key] = (result, f"fitted now (cached in {cache})")
        return self._found[key]


def baseline_cycles(
    data: CycleData, theta0: np.ndarray, direct_search: np.ndarray | None
) -> dict[str, dict[str, np.ndarray]]:
    """Per target cycle of ``data`` and baseline (:data:`BASELINES`): ``ed``, ``nll`` and
    ``optimal_distance`` (m; NaN where undefined: the uniform choice has no optimal policy, the
    floor no likelihood). ``direct_search`` None: that baseline is left out."""
    t = data.target
    out: dict[str, dict[str, np.ndarray]] = {}
    thetas = {"theta0": theta0, "uniform": np.zeros(15), "direct_search": direct_search}
    for name, th in thetas.items():
        if th is None:
            continue
        rows = torch.as_tensor(np.asarray(th), dtype=torch.float32).expand(len(data), -1)
        s = score_cycles(rows, data)
        out[name] = {k: s[k][t].numpy().astype(np.float64) for k in ("ed", "nll")}
        out[name]["optimal_distance"] = s["optimal_distance"][t].numpy().astype(np.float64)
    out["uniform"]["optimal_distance"] = np.full(int(t.sum()), math.nan)
    floor = torch.where(data.valid, data.distance, torch.full_like(data.distance, math.inf))
    d = floor.min(1).values[t].numpy().astype(np.float64)
    out["floor"] = {"ed": d, "nll": np.full(len(d), math.nan), "optimal_distance": d}
    return {k: out[k] for k in BASELINES if k in out}


def _mean(x: np.ndarray) -> float | None:
    return float(np.mean(x)) if len(x) and np.all(np.isfinite(x)) else None


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b <= 0 else a / b


def _cell(
    c: dict[str, np.ndarray], refs: dict[str, dict[str, np.ndarray]], m: np.ndarray
) -> dict[str, Any]:
    """The group ``m`` (n,) bool of the per-cycle arrays ``c`` against the baselines ``refs``."""
    ed, dist = _mean(c["ed"][m]), _mean(c["optimal_distance"][m])
    floor, uniform = _mean(refs["floor"]["ed"][m]), _mean(refs["uniform"]["ed"][m])
    span = None if floor is None or uniform is None else uniform - floor
    out: dict[str, Any] = {
        "cycles": int(m.sum()),
        "ed": ed,
        "optimal_distance": dist,
        "normalised_ed": None
        if ed is None or floor is None or span is None or span <= 0
        else (ed - floor) / span,
    }
    for name in ("theta0", "direct_search"):
        if name in refs:
            out[f"ed_vs_{name}"] = _ratio(ed, _mean(refs[name]["ed"][m]))
            out[f"optimal_distance_vs_{name}"] = _ratio(
                dist, _mean(refs[name]["optimal_distance"][m])
            )
    return out


def motion_table(
    c: dict[str, np.ndarray],
    situation: np.ndarray,
    standing: np.ndarray,
    refs: dict[str, dict[str, np.ndarray]],
    names: dict[int, str],
) -> dict[str, Any]:
    """Per situation id (and ``"all"``), per ``all`` / ``moving`` / ``standing``: the cycle
    count, mean ED and d(zeta, pi*), normalised ED and ratios to theta0 / direct search of the
    per-target-cycle arrays ``c`` (``ed``, ``optimal_distance``)."""
    out: dict[str, Any] = {}
    groups = [("all", np.ones(len(situation), dtype=bool))]
    groups += [(str(int(s)), situation == s) for s in np.unique(situation)]
    for key, in_group in groups:
        row: dict[str, Any] = {"name": "all" if key == "all" else names.get(int(key), key)}
        row["all"] = _cell(c, refs, in_group)
        row["moving"] = _cell(c, refs, in_group & ~standing)
        row["standing"] = _cell(c, refs, in_group & standing)
        out[key] = row
    return out


def baselines_block(
    refs: dict[str, dict[str, np.ndarray]],
    situation: np.ndarray,
    standing: np.ndarray,
    names: dict[int, str],
    sources: dict[str, dict[str, Any]],
) -> dict[str, Any]:
    """The summary's ``baselines``: per baseline, its means pooled (``ed``, ``nll``,
    ``optimal_distance``; None where undefined), its motion table and where it came from."""
    out: dict[str, Any] = {}
    for name, c in refs.items():
        table = motion_table(c, situation, standing, refs, names)
        out[name] = {
            **sources.get(name, {}),
            "cycles": len(c["ed"]),
            "ed": _mean(c["ed"]),
            "nll": _mean(c["nll"]),
            "optimal_distance": _mean(c["optimal_distance"]),
            "per_situation_motion": table,
        }
    for name in BASELINES:  # e.g. direct search without the training buffer: say why
        if name not in out and name in sources:
            out[name] = {**sources[name], "ed": None, "optimal_distance": None}
    return {k: out[k] for k in BASELINES if k in out}


def direct_search_source(result: DirectSearchResult, source: str) -> dict[str, Any]:
    """How the direct-search baseline was made (the ``baselines.direct_search`` entries)."""
    return {
        "source": source,
        "method": DIRECT_SEARCH,
        "fitted_on": {
            "buffer": result.buffer,
            "split": result.split,
            "cycles": result.train_cycles,
        },
        "theta": list(result.theta),
        "train_optimal_distance": result.train_optimal_distance,
        "theta0_train_optimal_distance": result.theta0_train_optimal_distance,
        "evaluations": result.evaluations,
        "seconds": result.seconds,
    }


def training_buffer(meta: dict[str, Any]) -> Buffer | None:
    """The run's training buffer (``meta["buffer"]``), None where it no longer exists."""
    try:
        return Buffer(meta["buffer"])
    except (BufferError, KeyError):
        return None


def theta0_source(buffer: Buffer) -> tuple[np.ndarray, dict[str, Any]]:
    theta0 = theta0_of(buffer)
    where = "manifest" if "theta0" in buffer.manifest else "dse._core.default_theta()"
    return theta0, {"source": f"theta0 of {buffer.root} ({where})", "theta": theta0.tolist()}
