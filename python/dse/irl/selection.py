"""Per-epoch metrics and the choice of the kept epoch: validation metrics every epoch, the best
epoch on a validation metric (never on test), early stopping and the learning-rate schedule.

Every row of metrics.json holds ``{split}_ed`` (m), ``{split}_nll`` (nats) and
``{split}_optimal_distance`` (m, d(zeta, pi*) of the argmax policy) for split ``train`` (the
fitted cycles), ``val`` (with a validation split) and ``test`` (with a test split; for curves
only). Epoch 0 is the initialisation and a candidate like any other epoch.
"""

from __future__ import annotations

import copy
import csv
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from dse.irl.base import RewardModel
from dse.irl.data import CycleData
from dse.irl.stream import CycleStream
from dse.util.io import atomic_open, atomic_write_json

#: Validation metrics a run may be selected by (lower is better for all).
SELECT_METRICS = ("val_nll", "val_optimal_distance", "val_ed")
#: Learning-rate schedules over the run's epochs (see :func:`lr_factor`).
LR_SCHEDULES = ("constant", "cosine", "step")
STEP_MILESTONES = (0.5, 0.75)  # "step": x STEP_GAMMA after these shares of the epochs
STEP_GAMMA = 0.1


def lr_factor(schedule: str, epoch: int, epochs: int) -> float:
    """The multiplier of the base learning rate in epoch ``epoch`` (1-based) of ``epochs``.

    "constant": 1; "cosine": ``0.5 (1 + cos(pi (epoch - 1) / epochs))``, from 1 in the first
    epoch down towards 0 in the last; "step": ``STEP_GAMMA`` per milestone passed (after 50 %
    and 75 % of the epochs). A pure function of the epoch, so a resumed run follows it without
    any scheduler state (a resume with other ``epochs`` stretches the rest of the schedule)."""
    if schedule == "constant":
        return 1.0
    if schedule == "cosine":
        return 0.5 * (1.0 + math.cos(math.pi * (epoch - 1) / max(epochs, 1)))
    if schedule == "step":
        passed = sum(epoch > m * epochs for m in STEP_MILESTONES)
        return STEP_GAMMA**passed
    raise ValueError(f"lr_factor(): schedule must be one of {list(LR_SCHEDULES)}, got {schedule!r}")


def set_lr(optimizer: torch.optim.Optimizer, lr: float) -> None:
    """Sets the learning rate of every parameter group."""
    for group in optimizer.param_groups:
        group["lr"] = lr


def _value(row: dict[str, float], metric: str) -> float:
    v = float(row.get(metric, math.nan))
    return v if math.isfinite(v) else math.inf  # a NaN / inf epoch is never the best


def best_epoch(rows: list[dict[str, float]], metric: str) -> tuple[int, float]:
    """The epoch of ``rows`` with the lowest finite ``metric`` (the first of ties) and its
    value; (last epoch, nan) when no row has a finite value."""
    best: tuple[int, float] = (int(rows[-1]["epoch"]), math.nan)
    low = math.inf
    for r in rows:
        v = _value(r, metric)
        if v < low:
            low, best = v, (int(r["epoch"]), v)
    return best


@dataclass
class Best:
    """The best epoch so far on ``metric`` and a copy of the model's state dict there."""

    metric: str
    epoch: int = -1
    value: float = math.inf
    state: dict[str, torch.Tensor] = field(default_factory=dict)

    def update(self, row: dict[str, float], model: RewardModel) -> bool:
        """Keeps the model's state when ``row`` beats the best (strictly); True if it did."""
        v = _value(row, self.metric)
        if self.epoch >= 0 and not v < self.value:
            return False
        self.epoch, self.value = int(row["epoch"]), v
        self.state = copy.deepcopy(model.state_dict())
        return True

    def payload(self) -> dict[str, Any]:
        """What a checkpoint stores, so that a resumed run keeps the best so far."""
        return {
            "metric": self.metric,
            "epoch": self.epoch,
            "value": self.value,
            "state": self.state,
        }

    @classmethod
    def from_payload(cls, payload: dict[str, Any]) -> Best:
        return cls(
            str(payload["metric"]), int(payload["epoch"]), float(payload["value"]), payload["state"]
        )


def should_stop(best: Best, epoch: int, patience: int) -> bool:
    """Early stopping: ``patience`` > 0 epochs have passed since the best epoch."""
    return patience > 0 and best.epoch >= 0 and epoch - best.epoch >= patience


def evaluate_split(
    model: RewardModel, data: CycleData | CycleStream, prefix: str
) -> dict[str, float]:
    """Mean ED (m), NLL (nats) and optimal-policy distance d(zeta, pi*) (m) of the model's online
    weights over the target cycles, and of the method's own ``score_extras``; over every window
    of a :class:`~dse.irl.stream.CycleStream` (sums in float64)."""
    model.eval()
    keys = ("ed", "nll", "optimal_distance", *model.score_extras)
    if isinstance(data, CycleData):
        s = model.score(data)
        t = data.target
        return {f"{prefix}_{k}": float(s[k][t].float().mean()) for k in keys}
    sums, count = dict.fromkeys(keys, 0.0), 0
    for window in data:
        s, t = model.score(window), window.target
        for k in keys:
            sums[k] += float(s[k][t].double().sum())
        count += int(t.sum())
        del window, s, t  # before the next is read: one window alive (CycleStream.read)
    return {f"{prefix}_{k}": sums[k] / count for k in keys}


def metrics_row(
    model: RewardModel,
    splits: dict[str, CycleData | CycleStream | None],
    epoch: int,
    seconds: float,
    extra: dict[str, float],
    started: float,
) -> dict[str, float]:
    """One metrics row: the epoch, its training ``seconds`` and ``extra`` metrics, the metrics
    of every split in ``splits`` (prefix -> data; None: skipped), the evaluation's seconds and
    the wall time since ``started`` (``time.perf_counter()`` at the start of the run)."""
    row: dict[str, float] = {"epoch": float(epoch), "seconds": seconds, **extra}
    t0 = time.perf_counter()
    for prefix, data in splits.items():
        if data is not None:
            row.update(evaluate_split(model, data, prefix))
    row["eval_seconds"] = time.perf_counter() - t0
    # Wall time since this train() call began (data loading included), at the row's logging.
    row["elapsed_s"] = time.perf_counter() - started
    return row


def write_metrics(run_dir: Path, rows: list[dict[str, float]]) -> None:
    """Rewrites RUN_DIR/metrics.csv and metrics.json from ``rows`` (atomically)."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with atomic_open(run_dir / "metrics.csv") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    atomic_write_json(run_dir / "metrics.json", rows, indent=1)


def log_row(
    row: dict[str, float],
    rows: list[dict[str, float]],
    out: Path,
    writer: Any,
    writes: bool = True,
) -> None:
    """Appends ``row`` to ``rows``, rewrites the metrics files and logs the finite values to
    tensorboard (``writer``; None: off). ``writes`` off (a process of a training group other
    than the writing one): only appends."""
    rows.append(row)
    if not writes:
        return
    write_metrics(out, rows)
    if writer is not None:
        for k, v in row.items():
            if k != "epoch" and math.isfinite(v):
                writer.add_scalar(k, v, int(row["epoch"]))
