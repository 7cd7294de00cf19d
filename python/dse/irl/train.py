"""Training of every reward model on a cycle buffer: one loop, checkpoints, metrics, resume.

A run folder holds::

    RUN_DIR/
      config.json                the resolved TrainConfig, buffer path, feature scale
      metrics.csv, metrics.json  one row per epoch (epoch 0 = the initialisation): train / test
                                 expected distance ED (m) and -log p(pi^D) (nats), mean training
                                 loss, seconds, method extras (PILIRL: mixture log-lik., psi)
      checkpoints/epoch_NNNN.pt  model, optimiser, metrics after every epoch (last few kept)
      model.pt                   the final model (schema version, method, config, state dict)
      tensorboard/               only with --tensorboard and the tensorboard package installed
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from dse import _core
from dse.data.buffer import SPLITS, Buffer
from dse.irl.base import RewardModel
from dse.irl.data import CycleData, action_scale, load_cycles
from dse.irl.maths import NUM_ACTIONS, FeatureScale
from dse.irl.pidirl import PIDIRL, PIDIRLSet
from dse.irl.piirl import PIIRL, PIIRLSituation
from dse.irl.pilirl import PILIRL
from dse.irl.registry import METHODS
from dse.util.config import write_config
from dse.util.io import atomic_open, atomic_path, atomic_write_json

MODEL_SCHEMA_VERSION = 1
MODEL_KIND = "dse-irl-model"
CHECKPOINT_KIND = "dse-irl-checkpoint"
DEFAULT_LR = {"piirl": 0.05, "piirl-situation": 0.05, "pilirl": 0.05, "pidirl": 1e-3}
DEFAULT_LR["pidirl-set"] = DEFAULT_LR["pidirl"]
DEFAULT_INIT_STD = {"piirl": 0.5, "piirl-situation": 0.5, "pilirl": 1.0}
# Fields that may differ between a checkpoint and a resumed run.
RESUMABLE_CHANGES = ("epochs", "progress", "tensorboard", "threads")


@dataclass(frozen=True)
class TrainConfig:
    """Options of ``dse train`` (all written to the run's config.json)."""

    method: str = "piirl"  # one of METHODS
    epochs: int = 20  # EM iterations for pilirl
    batch_size: int = 32  # cycles per mini-batch
    lr: float | None = None  # Adam step; None: DEFAULT_LR[method]
    weight_decay: float = 0.0  # Adam L2 on the parameters (log theta / network weights)
    seed: int = 0  # initialisation and shuffling
    clusters: int = 4  # pilirl: number of reward functions N
    init_std: float | None = None  # linear methods: spread of the random log theta init
    subset: int = 256  # pidirl: K policies of the encoder input (a multiple of 32)
    history: int = 5  # pidirl: h, mean of the last h predicted theta at inference
    test_split: str | None = "test"  # evaluated every epoch; None: no test metrics
    keep_checkpoints: int = 2  # newest epoch checkpoints kept on disk
    threads: int = 2  # torch intra-op threads
    tensorboard: bool = False  # also log to RUN_DIR/tensorboard (needs the package)
    progress: bool = True  # tqdm progress bars

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(
                f"TrainConfig.method must be one of {list(METHODS)}, got {self.method!r}"
            )
        positive_ints = ("epochs", "batch_size", "clusters", "subset", "history")
        for name in (*positive_ints, "keep_checkpoints", "threads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"TrainConfig.{name} must be a positive integer, got {value!r}")
        if self.method.startswith("pidirl") and self.subset % 32:
            raise ValueError(f"TrainConfig.subset must be a multiple of 32, got {self.subset}")
        for name in ("lr", "init_std"):
            value = getattr(self, name)
            if value is not None and not (
                isinstance(value, (int, float)) and math.isfinite(value) and value > 0
            ):
                raise ValueError(f"TrainConfig.{name} must be positive or None, got {value!r}")
        if not (isinstance(self.weight_decay, (int, float)) and self.weight_decay >= 0):
            raise ValueError(f"TrainConfig.weight_decay must be >= 0, got {self.weight_decay!r}")
        if self.test_split is not None and self.test_split not in SPLITS:
            raise ValueError(
                f"TrainConfig.test_split must be one of {sorted(SPLITS)} or None, "
                f"got {self.test_split!r}"
            )

    def resolved(self) -> TrainConfig:
        """The config with method defaults filled in (what config.json records)."""
        lr = self.lr if self.lr is not None else DEFAULT_LR[self.method]
        init = self.init_std if self.init_std is not None else DEFAULT_INIT_STD.get(self.method)
        return dataclasses.replace(self, lr=lr, init_std=init)

    @property
    def deep(self) -> bool:
        return self.method.startswith("pidirl")


def build_model(
    config: TrainConfig, feature_scale: FeatureScale, actions: torch.Tensor | None = None
) -> RewardModel:
    """A fresh model of ``config.method`` (``actions``: the (8,) action scale of pidirl)."""
    c = config.resolved()
    init = float(c.init_std) if c.init_std is not None else 0.5
    if c.method == "piirl":
        return PIIRL(feature_scale, init_std=init, seed=c.seed)
    if c.method == "piirl-situation":
        return PIIRLSituation(feature_scale, init_std=init, seed=c.seed)
    if c.method == "pilirl":
        return PILIRL(feature_scale, clusters=c.clusters, init_std=init, seed=c.seed)
    scale_a = actions if actions is not None else torch.ones(NUM_ACTIONS)
    cls = PIDIRLSet if c.method == "pidirl-set" else PIDIRL
    return cls(feature_scale, scale_a, subset=c.subset, history=c.history, seed=c.seed)


def _atomic_save(obj: Any, path: Path) -> None:
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def _check_schema(payload: Any, path: Path, kind: str) -> dict[str, Any]:
    if not isinstance(payload, dict) or payload.get("kind") != kind:
        raise ValueError(f"{path} is not a {kind} file")
    version = payload.get("schema_version")
    if version != MODEL_SCHEMA_VERSION:
        raise ValueError(
            f"{path}: {kind} schema version {version} is not supported by this dse "
            f"(expects {MODEL_SCHEMA_VERSION}); retrain the model"
        )
    return payload


def _load(path: Path, kind: str) -> dict[str, Any]:
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for damaged files
        raise ValueError(f"{path} is not a readable {kind} file: {err}") from None
    return _check_schema(payload, path, kind)


def _model_from_payload(payload: dict[str, Any], path: Path) -> RewardModel:
    try:
        config = TrainConfig(**payload["config"])
    except TypeError as err:
        raise ValueError(f"{path}: config does not match this dse's TrainConfig: {err}") from None
    model = build_model(config, FeatureScale.ones())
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
    a file of another schema version or kind."""
    p = Path(path)
    if p.is_dir():
        p = p / "model.pt"
    payload = _load(p, MODEL_KIND)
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
    return {k: v for k, v in fields.items() if k in names}


def checkpoints(run_dir: Path) -> list[Path]:
    return sorted((run_dir / "checkpoints").glob("epoch_*.pt"))


def load_checkpoint(path: Path) -> dict[str, Any]:
    """A checkpoint's payload (schema-checked)."""
    return _load(path, CHECKPOINT_KIND)


def _write_metrics(run_dir: Path, rows: list[dict[str, float]]) -> None:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with atomic_open(run_dir / "metrics.csv") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    atomic_write_json(run_dir / "metrics.json", rows, indent=1)


def evaluate_split(model: RewardModel, data: CycleData, prefix: str) -> dict[str, float]:
    """Mean ED (m) and NLL (nats) of the model's online weights over the target cycles, and of
    the method's own ``score_extras``."""
    model.eval()
    s = model.score(data)
    t = data.target
    return {f"{prefix}_{k}": float(s[k][t].mean()) for k in ("ed", "nll", *model.score_extras)}


def run_epoch(
    model: RewardModel,
    optimizer: torch.optim.Optimizer,
    data: CycleData,
    batch_size: int,
    seed: int,
    progress: bool = False,
    desc: str = "epoch",
) -> tuple[dict[str, float], float]:
    """One epoch: ``model.begin_epoch`` (PILIRL's E-step), then mini-batch steps over the target
    cycles in an order shuffled by ``seed``. Returns (the epoch's extra metrics, mean loss)."""

    model.train()
    extra = model.begin_epoch(data)
    targets = data.target_indices
    gen = torch.Generator().manual_seed(seed)
    perm = targets[torch.randperm(len(targets), generator=gen)]
    total, batches = 0.0, 0
    starts = range(0, len(perm), batch_size)
    for lo in tqdm(starts, desc=desc, unit="batch", leave=False, disable=not progress):
        idx = perm[lo : lo + batch_size]
        optimizer.zero_grad(set_to_none=True)
        loss = model.batch_loss(data, idx)
        if not torch.isfinite(loss):
            raise ValueError(f"train(): non-finite loss {float(loss.detach())}; lower the lr")
        loss.backward()
        optimizer.step()
        total += float(loss.detach())
        batches += 1
    return extra, total / max(batches, 1)


def make_optimizer(model: RewardModel, lr: float, weight_decay: float = 0.0) -> torch.optim.Adam:
    """Adam over the model's parameters; the fused kernel (the same update, one kernel for all
    parameter tensors instead of several per tensor: profiled 20 % faster PIDIRL steps)."""
    return torch.optim.Adam(model.parameters(), lr=lr, weight_decay=weight_decay, fused=True)


def fit(
    model: RewardModel,
    data: CycleData,
    epochs: int,
    lr: float,
    batch_size: int = 32,
    seed: int = 0,
) -> list[float]:
    """Trains ``model`` in memory on ``data`` (no files): Adam, ``epochs`` shuffled passes.
    Returns the mean training loss of every epoch."""
    optimizer = make_optimizer(model, lr)
    return [run_epoch(model, optimizer, data, batch_size, seed + e)[1] for e in range(epochs)]


@dataclass
class TrainResult:
    run_dir: Path
    model: RewardModel
    metrics: list[dict[str, float]]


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


def _load_split_data(buf: Buffer, config: TrainConfig) -> tuple[CycleData, CycleData | None]:
    """The train split of ``buf`` and ``config.test_split`` (None without one); the deep models
    read ``config.subset`` cycles of each."""
    subset = config.subset if config.deep else None
    train_data = load_cycles(buf, "train", subset=subset, progress=config.progress)
    test_data = (
        load_cycles(buf, config.test_split, subset=subset, progress=config.progress)
        if config.test_split is not None
        else None
    )
    return train_data, test_data


def _check_resumable(
    payload: dict[str, Any], config: TrainConfig, buffer: str | Path, out: Path
) -> None:
    """Raises ValueError unless the checkpoint ``payload`` of ``out`` was made with the same
    options as ``config`` (but for :data:`RESUMABLE_CHANGES`) on the same buffer."""
    saved = TrainConfig(**payload["config"])
    diff = [
        f.name
        for f in dataclasses.fields(TrainConfig)
        if f.name not in RESUMABLE_CHANGES and getattr(saved, f.name) != getattr(config, f.name)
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


def _resume(
    checkpoint: Path, config: TrainConfig, buffer: str | Path, out: Path
) -> tuple[RewardModel, Any, int, list[dict[str, float]]]:
    """The state saved in ``checkpoint`` (checked against ``config`` and ``buffer``): the model,
    the optimiser state, the epoch and the metric rows so far."""
    payload = load_checkpoint(checkpoint)
    _check_resumable(payload, config, buffer, out)
    model = _model_from_payload(payload, checkpoint)
    return model, payload["optimizer"], int(payload["epoch"]), list(payload["metrics"])


def _write_run_config(
    config: TrainConfig,
    out: Path,
    buffer: str | Path,
    model: RewardModel,
    train_data: CycleData,
    test_data: CycleData | None,
) -> None:
    """Writes the run's config.json: the resolved config, the buffer, the feature scale and
    the numbers of train and test cycles."""
    write_config(
        config,
        out,
        command="train",
        buffer=str(Path(buffer).resolve()),
        feature_scale=list(model.scale().scale),
        train_cycles=int(train_data.target.sum()),
        test_cycles=int(test_data.target.sum()) if test_data is not None else 0,
        model_schema_version=MODEL_SCHEMA_VERSION,
    )


def _metrics_row(
    model: RewardModel,
    train_data: CycleData,
    test_data: CycleData | None,
    epoch: int,
    seconds: float,
    extra: dict[str, float],
    started: float,
) -> dict[str, float]:
    """One metrics row: the epoch, its training ``seconds`` and ``extra`` metrics, train (and
    test) ED and NLL, the evaluation's seconds and the wall time since ``started``
    (``time.perf_counter()`` at the start of :func:`train`)."""
    row: dict[str, float] = {"epoch": float(epoch), "seconds": seconds, **extra}
    t0 = time.perf_counter()
    row.update(evaluate_split(model, train_data, "train"))
    if test_data is not None:
        row.update(evaluate_split(model, test_data, "test"))
    row["eval_seconds"] = time.perf_counter() - t0
    # Wall time since this train() call began (data loading included), at the row's logging.
    row["elapsed_s"] = time.perf_counter() - started
    return row


def _log_row(row: dict[str, float], rows: list[dict[str, float]], out: Path, writer: Any) -> None:
    """Appends ``row`` to ``rows``, rewrites the metrics files and logs the finite values to
    tensorboard (``writer``; None: off)."""
    rows.append(row)
    _write_metrics(out, rows)
    if writer is not None:
        for k, v in row.items():
            if k != "epoch" and math.isfinite(v):
                writer.add_scalar(k, v, int(row["epoch"]))


def _save_checkpoint(
    model: RewardModel,
    optimizer: torch.optim.Optimizer,
    config: TrainConfig,
    epoch: int,
    rows: list[dict[str, float]],
    buffer: str | Path,
    out: Path,
) -> None:
    """Writes ``out/checkpoints/epoch_NNNN.pt`` (model, optimiser, metrics) and deletes all
    but the newest ``config.keep_checkpoints``."""
    _atomic_save(
        {
            "kind": CHECKPOINT_KIND,
            "schema_version": MODEL_SCHEMA_VERSION,
            "method": config.method,
            "config": dataclasses.asdict(config),
            "epoch": epoch,
            "state_dict": model.state_dict(),
            "optimizer": optimizer.state_dict(),
            "metrics": rows,
            "buffer": str(Path(buffer).resolve()),
        },
        out / "checkpoints" / f"epoch_{epoch:04d}.pt",
    )
    for old in checkpoints(out)[: -config.keep_checkpoints]:
        old.unlink()


def train(
    buffer: str | Path,
    config: TrainConfig,
    run_dir: str | Path,
    resume: bool = False,
) -> TrainResult:
    """Trains ``config.method`` on the train split of ``buffer`` into ``run_dir``.

    Every epoch: (PILIRL: E-step), a shuffled pass of mini-batch Adam over the target cycles,
    train / test ED and NLL, a checkpoint and the metrics files. ``resume`` continues from the
    newest checkpoint (the config must match but for ``epochs`` and display options); without
    it a folder that already holds checkpoints is refused."""

    started = time.perf_counter()
    config = config.resolved()
    out = Path(run_dir)
    ckpt_dir = out / "checkpoints"
    existing = _existing_checkpoints(out, resume)
    torch.set_num_threads(config.threads)
    buf = Buffer(buffer)
    train_data, test_data = _load_split_data(buf, config)
    start_epoch = 0
    rows: list[dict[str, float]] = []
    opt_state = None
    if existing:
        model, opt_state, start_epoch, rows = _resume(existing[-1], config, buffer, out)
    else:
        scale = FeatureScale.from_features(train_data.features, train_data.valid)
        model = build_model(config, scale, action_scale(train_data) if config.deep else None)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_dir.mkdir(exist_ok=True)
    _write_run_config(config, out, buffer, model, train_data, test_data)
    optimizer = make_optimizer(model, float(config.lr or 0.0), config.weight_decay)
    if opt_state is not None:
        optimizer.load_state_dict(opt_state)
    writer = _tensorboard(out, config.tensorboard)

    if start_epoch == 0 and not rows:
        row = _metrics_row(model, train_data, test_data, 0, 0.0, {"train_loss": math.nan}, started)
        _log_row(row, rows, out, writer)
    bar = tqdm(
        range(start_epoch + 1, config.epochs + 1),
        desc=f"train {config.method}",
        unit="epoch",
        disable=not config.progress,
        initial=start_epoch,
        total=config.epochs,
    )
    for epoch in bar:
        t0 = time.perf_counter()
        extra, loss = run_epoch(
            model,
            optimizer,
            train_data,
            config.batch_size,
            config.seed * 100_003 + epoch,
            progress=config.progress,
            desc=f"epoch {epoch}",
        )
        seconds = time.perf_counter() - t0
        extra = {"train_loss": loss, **extra}
        row = _metrics_row(model, train_data, test_data, epoch, seconds, extra, started)
        _log_row(row, rows, out, writer)
        _save_checkpoint(model, optimizer, config, epoch, rows, buffer, out)
        bar.set_postfix(
            {k: f"{row[k]:.3f}" for k in ("train_ed", "test_ed") if k in row}, refresh=False
        )
    bar.close()
    if writer is not None:
        writer.close()
    save_model(model, config, out / "model.pt", buffer, epoch=int(rows[-1]["epoch"]))
    return TrainResult(out, model, rows)


def save_model(
    model: RewardModel, config: TrainConfig, path: Path, buffer: str | Path, epoch: int
) -> Path:
    """Writes the model file: schema version, method, config, state dict and the scales."""

    payload: dict[str, Any] = {
        "kind": MODEL_KIND,
        "schema_version": MODEL_SCHEMA_VERSION,
        "method": config.method,
        "config": dataclasses.asdict(config),
        "epoch": epoch,
        "buffer": str(Path(buffer).resolve()),
        "feature_names": list(_core.FEATURE_NAMES),
        "feature_scale": list(model.scale().scale),
        "state_dict": model.state_dict(),
    }
    if isinstance(model, PIDIRL):
        payload["action_scale"] = [float(x) for x in model.action_scale]
    _atomic_save(payload, path)
    return path
