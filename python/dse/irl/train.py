"""Training of every reward model on a cycle buffer: one loop, checkpoints, metrics, resume.

A run folder holds::

    RUN_DIR/
      config.json                the resolved TrainConfig, buffer path, feature scale
      metrics.csv, metrics.json  one row per epoch (epoch 0 = the initialisation): train (the
                                 fitted cycles) / val / test expected distance ED (m),
                                 -log p(pi^D) (nats) and optimal-policy distance (m), mean
                                 training loss, seconds, method extras (PILIRL: mixture log-lik.)
      checkpoints/epoch_NNNN.pt  model, optimiser, metrics, best epoch so far (last few kept)
      model.pt                   the kept model (schema version, method, config, state dict, the
                                 kept epoch and how it was selected)
      selection.json             the kept epoch, the metric and value it was selected by, the
                                 validation groups
      tensorboard/               only with --tensorboard and the tensorboard package installed

Model selection (:mod:`dse.irl.selection`): with ``validation`` > 0, whole groups of the train
split (course segments, recording files; :mod:`dse.irl.validation`) are held out of the fit and
the kept epoch is the one with the lowest ``select`` metric on them (epoch 0, the
initialisation, included). The test split is evaluated for the curves only and never chooses.
With ``validation`` = 0 every train cycle is fitted and the last epoch is kept.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from dse import _core
from dse.data.buffer import Buffer
from dse.irl import distributed
from dse.irl.base import RewardModel
from dse.irl.checkpoint_files import (
    CHECKPOINT_KIND,
    MODEL_KIND,
    MODEL_SCHEMA_VERSION,
    load_payload,
    newest_intact,
    save_torch_file,
    set_aside,
)
from dse.irl.data import CycleData, action_scale, load_cycles
from dse.irl.epochs import fit, make_optimizer, run_epoch
from dse.irl.maths import FeatureScale
from dse.irl.pidirl import PIDIRL
from dse.irl.selection import (
    Best,
    evaluate_split,
    log_row,
    lr_factor,
    metrics_row,
    set_lr,
    should_stop,
)
from dse.irl.stream import CycleStream, open_stream
from dse.irl.train_config import (
    LEGACY_FIELDS,
    RESUMABLE_CHANGES,
    TrainConfig,
    build_model,
)
from dse.irl.validation import ValidationSplit, validation_split
from dse.util.config import write_config
from dse.util.io import atomic_write_json

__all__ = [
    "MODEL_SCHEMA_VERSION",
    "TrainConfig",
    "TrainResult",
    "build_model",
    "evaluate_split",
    "fit",
    "load_model",
    "make_optimizer",
    "run_epoch",
    "save_model",
    "train",
]


def _model_from_payload(payload: dict[str, Any], path: Path) -> RewardModel:
    try:
        config = _saved_config(payload)
    except TypeError as err:
        raise ValueError(f"{path}: config does not match this dse's TrainConfig: {err}") from None
    model = build_model(config, FeatureScale.ones(), policies=int(payload.get("policies", 0)))
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as err:
        raise ValueError(
            f"{path}: state dict does not fit a {config.method} model: {err}"
        ) from None
    model.eval()
    return model


def load_model(path: str | Path) -> tuple[RewardModel, dict[str, Any]]:
    """Loads ``model.pt`` (or the one in a run folder); returns the model (in eval mode) and the
    file's metadata (method, config, buffer, epoch, feature names, scales). Raises ValueError for
    a file of another schema version or kind, and DamagedFileError (a ValueError) for a damaged
    one or one whose weights are not finite and bounded (:mod:`dse.irl.checkpoint_files`)."""
    p = Path(path)
    if p.is_dir():
        p = p / "model.pt"
    payload = load_payload(p, MODEL_KIND)
    model = _model_from_payload(payload, p)
    meta = {k: v for k, v in payload.items() if k != "state_dict"}
    return model, meta


def saved_config(run_dir: str | Path) -> dict[str, Any]:
    """The resolved TrainConfig fields of a run folder's config.json ({} when there is none)."""
    path = Path(run_dir) / "config.json"
    if not path.exists():
        return {}
    try:
        fields = json.loads(path.read_text())["config"]
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise ValueError(f"{path} is not a dse train config: {err}") from None
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    # A run written before a field existed ran with its legacy meaning (LEGACY_FIELDS).
    return {**LEGACY_FIELDS, **{k: v for k, v in fields.items() if k in names}}


def checkpoints(run_dir: Path) -> list[Path]:
    return sorted((run_dir / "checkpoints").glob("epoch_*.pt"))


def load_checkpoint(path: Path) -> dict[str, Any]:
    """A checkpoint's payload (container, schema and tensors checked: ``load_payload``)."""
    return load_payload(path, CHECKPOINT_KIND)


@dataclass
class TrainResult:
    """A finished run: its folder, the kept model (the selected epoch's state, in eval mode),
    every epoch's metric row and what the kept epoch was selected by (:func:`_selection`)."""

    run_dir: Path
    model: RewardModel
    metrics: list[dict[str, float]]
    selection: dict[str, Any] = dataclasses.field(default_factory=dict)


def _tensorboard(run_dir: Path, enabled: bool) -> Any:
    if not enabled:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        print("dse train: tensorboard is not installed; logging to CSV/JSON only", file=sys.stderr)
        return None
    return SummaryWriter(str(run_dir / "tensorboard"))


def _existing_checkpoints(out: Path, resume: bool) -> list[Path]:
    """The checkpoints already in the run folder ``out``, oldest first; raises ValueError when
    there are some and ``resume`` is off."""
    existing = checkpoints(out) if out.exists() else []
    if existing and not resume:
        raise ValueError(
            f"train(): {out} already holds a run ({existing[-1].name}); pass --resume to continue "
            "it or choose another --out"
        )
    return existing


@dataclass
class _Splits:
    """The data of a run: the fitted cycles, the validation cycles (None without a validation
    split) and the test split (None without ``test_split``)."""

    train: CycleData | CycleStream
    val: CycleData | CycleStream | None
    test: CycleData | CycleStream | None
    validation: ValidationSplit | None

    def named(self) -> dict[str, CycleData | CycleStream | None]:
        return {"train": self.train, "val": self.val, "test": self.test}

    def stream_meta(self) -> dict[str, Any] | None:
        """The windows, window cap, largest window read, read-ahead and most windows alive at
        once of each streamed split (None in memory)."""
        streams = {k: d for k, d in self.named().items() if isinstance(d, CycleStream)}
        if not streams:
            return None
        return {k: d.meta() for k, d in streams.items()}


def _targets(data: CycleData | CycleStream | None) -> int:
    """The target cycles of a split (0: none)."""
    if data is None:
        return 0
    return data.targets if isinstance(data, CycleStream) else int(data.target.sum())


def _load_split_data(buf: Buffer, config: TrainConfig) -> _Splits:
    """The fitted train cycles of ``buf``, the validation cycles carved from the train split
    (``config.validation`` > 0) and ``config.test_split``; the deep models read
    ``config.subset`` cycles of each."""
    subset = config.subset if config.deep else None
    kw: dict[str, Any] = {
        "subset": subset,
        "subset_rule": config.subset_rule,
        "progress": config.progress,
    }

    def load(name: str, positions: Any = None) -> CycleData | CycleStream:
        if config.stream_mb > 0:
            cap = int(config.stream_mb * 1e6)
            return open_stream(
                buf, name, cap, positions=positions, read_ahead=config.stream_read_ahead, **kw
            ).checked()
        return load_cycles(buf, name, positions=positions, **kw)

    split = None
    if config.validation > 0:
        split = validation_split(buf, config.validation, field="TrainConfig.validation")
        train_data = load("train", split.fit)
        val_data: CycleData | CycleStream | None = load("val", split.val)
    else:
        train_data, val_data = load("train"), None
    test_data = load(config.test_split) if config.test_split else None
    return _Splits(train_data, val_data, test_data, split)


def _saved_config(payload: dict[str, Any]) -> TrainConfig:
    """The TrainConfig of a checkpoint or model payload (fields it predates: their old meaning)."""
    return TrainConfig(**{**LEGACY_FIELDS, **payload["config"]})


def _check_resumable(
    payload: dict[str, Any], config: TrainConfig, buffer: str | Path, out: Path
) -> None:
    """Raises ValueError unless the checkpoint ``payload`` of ``out`` was made with the same
    options as ``config`` (but for :data:`RESUMABLE_CHANGES` and the fields its method does not
    read) on the same buffer."""
    saved = _saved_config(payload)
    diff = [
        f.name
        for f in dataclasses.fields(TrainConfig)
        if f.name not in RESUMABLE_CHANGES
        and config.reads(f.name)
        and getattr(saved, f.name) != getattr(config, f.name)
    ]
    if diff:
        raise ValueError(
            f"train(): cannot resume {out}: the options {diff} differ from its checkpoint "
            f"(saved {[getattr(saved, k) for k in diff]}, given "
            f"{[getattr(config, k) for k in diff]})"
        )
    if payload.get("buffer") != str(Path(buffer).resolve()):
        raise ValueError(
            f"train(): cannot resume {out}: it was trained on {payload.get('buffer')}, "
            f"not {Path(buffer).resolve()}"
        )


@dataclass
class _State:
    """Where a run stands: the model, the optimiser state to restore (None: fresh), the last
    finished epoch, the metric rows so far, the best epoch so far (None: no selection) and the
    damaged checkpoints a resume skipped."""

    model: RewardModel
    optimizer_state: Any
    epoch: int
    rows: list[dict[str, float]]
    best: Best | None
    damaged: list[tuple[Path, str]] = dataclasses.field(default_factory=list)  # (file, why)


def _resume(existing: list[Path], config: TrainConfig, buffer: str | Path, out: Path) -> _State:
    """The state saved in the newest intact checkpoint of ``existing`` (oldest first; checked
    against ``config`` and ``buffer``). Newer damaged ones (DamagedFileError: truncated, a CRC
    mismatch, a tensor not finite or beyond the limit) are listed in ``_State.damaged``, with
    the checkpoint used, for :func:`_set_aside_damaged`; ValueError when none is intact."""
    what = f"train(): cannot resume {out}"
    checkpoint, payload, damaged = newest_intact(existing, load_checkpoint, what)
    _check_resumable(payload, config, buffer, out)
    model = _model_from_payload(payload, checkpoint)
    best = payload.get("best")
    return _State(
        model,
        payload["optimizer"],
        int(payload["epoch"]),
        list(payload["metrics"]),
        Best.from_payload(best) if best is not None else None,
        [(path, f"{err}; resuming from {checkpoint} instead") for path, err in damaged],
    )


def _set_aside_damaged(state: _State, g: distributed.Group) -> None:
    """Renames the damaged checkpoints the resume skipped (``.damaged``), on the writing
    process once every process has read the checkpoints (a barrier), with a warning each."""
    distributed.barrier(g)
    if not g.writes:
        return
    for path, why in state.damaged:
        print(
            f"dse train: warning: {why} (the damaged file is kept as {set_aside(path)})",
            file=sys.stderr,
        )


def _initial_state(config: TrainConfig, data: _Splits) -> _State:
    """A fresh model (feature scale from the fitted cycles) before its epoch 0 row."""
    t = data.train
    if isinstance(t, CycleStream):
        scale, actions = t.feature_scale(), t.action_scale() if config.deep else None
    else:
        scale = FeatureScale.from_features(t.features, t.valid)
        actions = action_scale(t) if config.deep else None
    model = build_model(config, scale, actions, t.policies)
    best = Best(config.select) if data.val is not None else None
    return _State(model, None, 0, [], best)


def _write_run_config(
    config: TrainConfig, out: Path, buffer: str | Path, model: RewardModel, data: _Splits
) -> None:
    """Writes the run's config.json: the resolved config, the buffer, the feature scale, the
    numbers of fitted, validation and test cycles and the validation groups."""
    write_config(
        config,
        out,
        command="train",
        buffer=str(Path(buffer).resolve()),
        feature_scale=list(model.scale().scale),
        train_cycles=_targets(data.train),
        val_cycles=_targets(data.val),
        test_cycles=_targets(data.test),
        validation=data.validation.meta() if data.validation is not None else None,
        model_schema_version=MODEL_SCHEMA_VERSION,
    )


def _policies(model: RewardModel) -> int:
    """The policies per set of an encoder's training buffer (0: another method)."""
    return int(model.policies) if isinstance(model, PIDIRL) else 0


def _save_checkpoint(
    optimizer: torch.optim.Optimizer,
    config: TrainConfig,
    state: _State,
    buffer: str | Path,
    out: Path,
) -> None:
    """Writes ``out/checkpoints/epoch_NNNN.pt`` (model, optimiser, metrics, the best epoch so
    far with its state) and deletes all but the newest ``config.keep_checkpoints``."""
    save_torch_file(
        {
            "kind": CHECKPOINT_KIND,
            "schema_version": MODEL_SCHEMA_VERSION,
            "method": config.method,
            "config": dataclasses.asdict(config),
            "epoch": state.epoch,
            "state_dict": state.model.state_dict(),
            "optimizer": optimizer.state_dict(),
            "metrics": state.rows,
            "best": state.best.payload() if state.best is not None else None,
            "buffer": str(Path(buffer).resolve()),
            "policies": _policies(state.model),
        },
        out / "checkpoints" / f"epoch_{state.epoch:04d}.pt",
    )
    for old in checkpoints(out)[: -config.keep_checkpoints]:
        old.unlink()


def _selection(
    config: TrainConfig, state: _State, data: _Splits, stopped_at: int | None
) -> dict[str, Any]:
    """What the run records about its kept epoch: ``epoch`` (kept), ``selected_by`` (the
    validation metric, or "last epoch" without a validation split), ``best_value`` (that
    metric at the kept epoch; None for the last epoch), ``last_epoch``, ``stopped_early_at``
    (the epoch early stopping ended the run after; None) and the ``validation`` groups."""
    last = int(state.rows[-1]["epoch"])
    best = state.best
    return {
        "epoch": best.epoch if best is not None else last,
        "selected_by": best.metric if best is not None else "last epoch (validation = 0)",
        "best_value": best.value if best is not None and math.isfinite(best.value) else None,
        "last_epoch": last,
        "stopped_early_at": stopped_at,
        "candidates": "epochs 0 (the initialisation) to last_epoch",
        "validation": data.validation.meta() if data.validation is not None else None,
        "lr_schedule": config.lr_schedule,
        "weight_decay": config.weight_decay,
        "stream": data.stream_meta(),
    }


def _train_epochs(
    config: TrainConfig, state: _State, optimizer: Any, data: _Splits, out: Path, **kw: Any
) -> int | None:
    """Runs the epochs after ``state.epoch`` up to ``config.epochs`` (or until early stopping):
    each a pass over the fitted cycles, a metrics row, the best-epoch update and a checkpoint.
    ``kw``: ``buffer``, ``writer``, ``started``. Returns the epoch early stopping stopped
    after, or None."""
    bar = tqdm(
        range(state.epoch + 1, config.epochs + 1),
        desc=f"train {config.method}",
        unit="epoch",
        disable=not (config.progress and distributed.group().writes),
        initial=state.epoch,
        total=config.epochs,
    )
    stopped_at = None
    g = distributed.group()
    for epoch in bar:
        if state.best is not None and should_stop(state.best, epoch - 1, config.patience):
            stopped_at = epoch - 1
            break
        set_lr(
            optimizer, float(config.lr or 0.0) * lr_factor(config.lr_schedule, epoch, config.epochs)
        )
        t0 = time.perf_counter()
        extra, loss = run_epoch(
            state.model,
            optimizer,
            data.train,
            config.batch_size,
            config.seed * 100_003 + epoch,
            progress=config.progress and g.writes,
            desc=f"epoch {epoch}",
        )
        seconds = time.perf_counter() - t0
        extra = {"train_loss": loss, "lr": optimizer.param_groups[0]["lr"], **extra}
        row = metrics_row(state.model, data.named(), epoch, seconds, extra, kw["started"])
        log_row(row, state.rows, out, kw["writer"], g.writes)
        state.epoch = epoch
        if state.best is not None:
            state.best.update(row, state.model)
        if g.writes:
            _save_checkpoint(optimizer, config, state, kw["buffer"], out)
        shown = ("train_ed", "val_ed", config.select)
        bar.set_postfix({k: f"{row[k]:.3f}" for k in shown if k in row}, refresh=False)
    bar.close()
    return stopped_at


def train(
    buffer: str | Path,
    config: TrainConfig,
    run_dir: str | Path,
    resume: bool = False,
) -> TrainResult:
    """Trains ``config.method`` on the train split of ``buffer`` into ``run_dir``.

    With ``config.validation`` > 0, whole groups of the train split are held out
    (:func:`dse.irl.validation.validation_split`) and the kept model is the epoch with the
    lowest ``config.select`` on them (epoch 0 included); else the last epoch. Every epoch:
    (PILIRL: E-step), a shuffled pass of mini-batch Adam over the fitted target cycles at the
    scheduled learning rate, train / val / test metrics, a checkpoint and the metrics files;
    early stopping after ``config.patience`` epochs without a better validation metric.
    ``resume`` continues from the newest intact checkpoint (the config must match but for
    :data:`RESUMABLE_CHANGES`), the best epoch so far included; a newer damaged one is set
    aside with a warning (:func:`_resume`). Without it a folder that already holds checkpoints
    is refused."""

    started = time.perf_counter()
    config = config.resolved()
    out = Path(run_dir)
    g = distributed.group()
    existing = _existing_checkpoints(out, resume)
    distributed.barrier(g)  # every process has looked before rank 0 writes into `out`
    torch.set_num_threads(config.threads)
    data = _load_split_data(Buffer(buffer), config)
    state = _resume(existing, config, buffer, out) if existing else _initial_state(config, data)
    _set_aside_damaged(state, g)
    distributed.broadcast_parameters(state.model, g)
    writer = None
    if g.writes:
        (out / "checkpoints").mkdir(parents=True, exist_ok=True)
        _write_run_config(config, out, buffer, state.model, data)
        writer = _tensorboard(out, config.tensorboard)
    optimizer = make_optimizer(
        state.model, float(config.lr or 0.0), config.weight_decay, decoupled=config.deep
    )
    if state.optimizer_state is not None:
        optimizer.load_state_dict(state.optimizer_state)

    if not state.rows:
        extra = {"train_loss": math.nan}
        row = metrics_row(state.model, data.named(), 0, 0.0, extra, started)
        log_row(row, state.rows, out, writer, g.writes)
        if state.best is not None:
            state.best.update(row, state.model)
    stopped_at = _train_epochs(
        config, state, optimizer, data, out, buffer=buffer, writer=writer, started=started
    )
    if writer is not None:
        writer.close()
    selection = _selection(config, state, data, stopped_at)
    if state.best is not None:
        state.model.load_state_dict(state.best.state)
    model = state.model
    if config.refit:
        model, selection["refit"] = _refit(buffer, config, out, selection["epoch"], model)
    model.eval()
    if g.writes:
        save_model(model, config, out / "model.pt", buffer, selection=selection)
        atomic_write_json(out / "selection.json", selection, indent=2)
    distributed.barrier(g)  # no process returns before the model is on disk
    return TrainResult(out, model, state.rows, selection)


def _refit(
    buffer: str | Path, config: TrainConfig, out: Path, epochs: int, selected: RewardModel
) -> tuple[RewardModel, dict[str, Any] | None]:
    """The model of ``config`` trained on the whole train split for the selected ``epochs``
    (a run of its own in ``out/refit``, resumed where an interrupted one of the same length
    lies, else redone), and what the run records about it; the selected model itself (and
    None) where the selection kept the initialisation."""
    run = out / "refit"
    if epochs < 1:
        return selected, None
    g = distributed.group()
    if g.writes and run.exists() and saved_config(run).get("epochs") != epochs:
        shutil.rmtree(run)  # a refit of another length (the selection moved on a resume)
    distributed.barrier(g)
    resume = run.exists()
    distributed.barrier(g)  # every process has looked before the refit writes into `run`
    whole = dataclasses.replace(config, validation=0.0, epochs=epochs, patience=0, refit=False)
    result = train(buffer, whole, run, resume=resume)
    return result.model, {
        "run": str(run),
        "epochs": epochs,
        "cycles": int(json.loads((run / "config.json").read_text())["train_cycles"]),
    }


def save_model(
    model: RewardModel,
    config: TrainConfig,
    path: Path,
    buffer: str | Path,
    epoch: int | None = None,
    selection: dict[str, Any] | None = None,
) -> Path:
    """Writes the model file: schema version, method, config, state dict, the scales, the
    ``epoch`` the state is from and how it was selected (``selection``: its keys, as
    :func:`train` records them, join the payload; its ``epoch`` wins over ``epoch``)."""

    payload: dict[str, Any] = {
        "kind": MODEL_KIND,
        "schema_version": MODEL_SCHEMA_VERSION,
        "method": config.method,
        "config": dataclasses.asdict(config),
        "epoch": epoch,
        **(selection or {}),
        "buffer": str(Path(buffer).resolve()),
        "feature_names": list(_core.FEATURE_NAMES),
        "feature_scale": list(model.scale().scale),
        "state_dict": model.state_dict(),
    }
    if isinstance(model, PIDIRL):
        payload["action_scale"] = [float(x) for x in model.action_scale]
        # The P its subset rule was applied to: with the rule, the exact input policies.
        payload["policies"] = _policies(model)
    save_torch_file(payload, path, keep_same=True)  # a resume of a finished run keeps it
    return path
