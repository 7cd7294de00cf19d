"""The options of ``dse train`` (:class:`TrainConfig`, validated on construction) and the
model each method starts from (:func:`build_model`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import torch

from dse.data.buffer import SPLITS
from dse.irl.base import RewardModel
from dse.irl.data import SUBSET_RULES
from dse.irl.maths import NUM_ACTIONS, FeatureScale
from dse.irl.pidirl import KERNELS, PIDIRL, PIDIRLSet
from dse.irl.piirl import PIIRL, PIIRLSituation
from dse.irl.pilirl import ONLINE_RULES, PILIRL, SPLIT_EPOCH, SPLIT_STD
from dse.irl.registry import METHODS
from dse.irl.selection import LR_SCHEDULES, SELECT_METRICS

DEFAULT_LR = {"piirl": 0.05, "piirl-situation": 0.05, "pilirl": 0.05, "pidirl": 1e-3}
DEFAULT_LR["pidirl-set"] = DEFAULT_LR["pidirl"]
# PILIRL grows its clusters from PIIRL's start (dse.irl.pilirl), so it shares PIIRL's spread.
DEFAULT_INIT_STD = {"piirl": 0.5, "piirl-situation": 0.5, "pilirl": 0.5}
# Fields that may differ between a checkpoint and a resumed run.
RESUMABLE_CHANGES = ("epochs", "patience", "progress", "refit", "tensorboard", "threads")
# Fields only some methods read (a resume compares a field only for a method that reads it).
METHOD_FIELDS: dict[str, tuple[str, ...]] = {
    **{k: ("pilirl",) for k in ("clusters", "online_rule", "split_epoch", "split_std")},
    **{k: ("pidirl", "pidirl-set") for k in ("subset", "subset_rule", "kernel", "history")},
}
# What a checkpoint written before a field existed meant by it (it fitted the whole train split,
# its encoder read the stride subset through kernel-3 convolutions).
LEGACY_FIELDS: dict[str, Any] = {
    "validation": 0.0,
    "subset_rule": "stride",
    "kernel": 3,
    "online_rule": "paper",
    "split_epoch": 0,
}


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
    # pilirl: how the cluster mixture of a cycle is inferred while driving (ONLINE_RULES;
    # dse.irl.pilirl): "situation", the training posterior of the cycle's online label, or
    # "paper", the paper's rule from the previous optimal policy (both are reported).
    online_rule: str = "situation"
    # pilirl: the clusters start as one (PIIRL) and are split by noise of split_std in log theta
    # before epoch split_epoch + 1 (dse.irl.pilirl); 0: each cluster starts apart at random.
    split_epoch: int = SPLIT_EPOCH
    split_std: float = SPLIT_STD
    init_std: float | None = None  # linear methods: spread of the random log theta init
    subset: int = 256  # pidirl: K policies of the encoder input (a multiple of 32)
    # pidirl: which K policies (dse.irl.data.subset_indices): "stride" (every P/K-th) sees only
    # child 0 of the deepest tree levels, "stratified" every child of every level. Stride and
    # kernel 3 stay the defaults: on the demo buffer's validation segments (3 seeds, docs/irl.md)
    # they gave the lowest mean d(zeta, pi*); the other variants were within seed noise.
    subset_rule: str = "stride"
    kernel: int = 3  # pidirl: conv width along the policy axis (3: the paper's; 1: per policy)
    history: int = 5  # pidirl: h, mean of the last h predicted theta at inference
    test_split: str | None = "test"  # evaluated every epoch for curves only; None: no test
    validation: float = 0.2  # share of train groups held out for selection; 0: keep last epoch
    # The validation metric the kept epoch minimises (SELECT_METRICS). The mean optimal-policy
    # distance d(zeta, pi*) (m), not the NLL: on the demo buffer the validation NLL's mean is
    # ruled by a few cycles the model is confidently wrong on (up to 1e6 nats for
    # piirl-situation), so its argmin kept the initialisation where d(zeta, pi*) had improved.
    select: str = "val_optimal_distance"
    patience: int = 0  # stop after this many epochs without a better select metric; 0: off
    # After selection, retrain on the whole train split (validation groups included) for the
    # selected number of epochs and keep that model (RUN_DIR/refit/); the held-out groups then
    # also serve the fit. Needs validation > 0; the test split still never chooses.
    refit: bool = False
    lr_schedule: str = "constant"  # "constant", "cosine" or "step" over the epochs (LR_SCHEDULES)
    keep_checkpoints: int = 2  # newest epoch checkpoints kept on disk
    threads: int = 2  # torch intra-op threads
    # Stream every split from the buffer in windows of whole drives of at most this many MB
    # (dse.irl.stream: bounded memory, the same numbers as in memory with one window); 0: load
    # each split into memory.
    stream_mb: float = 0.0
    # With stream_mb: read the next window on a background thread while the current one trains
    # (windows cut at half the cap, so the two stay under it).
    stream_read_ahead: bool = False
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
        if self.online_rule not in ONLINE_RULES:
            raise ValueError(
                f"TrainConfig.online_rule must be one of {list(ONLINE_RULES)}, "
                f"got {self.online_rule!r}"
            )
        e = self.split_epoch
        if isinstance(e, bool) or not isinstance(e, int) or e < 0:
            raise ValueError(f"TrainConfig.split_epoch must be an integer >= 0, got {e!r}")
        sd = self.split_std
        if isinstance(sd, bool) or not (
            isinstance(sd, (int, float)) and math.isfinite(sd) and sd > 0
        ):
            raise ValueError(f"TrainConfig.split_std must be a number > 0, got {sd!r}")
        if self.subset_rule not in SUBSET_RULES:
            raise ValueError(
                f"TrainConfig.subset_rule must be one of {list(SUBSET_RULES)}, "
                f"got {self.subset_rule!r}"
            )
        if self.kernel not in KERNELS:
            raise ValueError(
                f"TrainConfig.kernel must be one of {list(KERNELS)}, got {self.kernel}"
            )
        for name in ("lr", "init_std"):
            value = getattr(self, name)
            if value is not None and not (
                isinstance(value, (int, float)) and math.isfinite(value) and value > 0
            ):
                raise ValueError(f"TrainConfig.{name} must be positive or None, got {value!r}")
        m = self.stream_mb
        if isinstance(m, bool) or not (isinstance(m, (int, float)) and math.isfinite(m) and m >= 0):
            raise ValueError(f"TrainConfig.stream_mb must be >= 0 (MB; 0: in memory), got {m!r}")
        ahead = self.stream_read_ahead
        if not isinstance(ahead, bool):
            raise ValueError(f"TrainConfig.stream_read_ahead must be true or false, got {ahead!r}")
        if self.stream_read_ahead and m == 0:
            raise ValueError("TrainConfig.stream_read_ahead needs stream_mb > 0 (a streamed split)")
        if not (isinstance(self.weight_decay, (int, float)) and self.weight_decay >= 0):
            raise ValueError(f"TrainConfig.weight_decay must be >= 0, got {self.weight_decay!r}")
        self._check_selection()
        if self.test_split is not None and self.test_split not in SPLITS:
            raise ValueError(
                f"TrainConfig.test_split must be one of {sorted(SPLITS)} or None, "
                f"got {self.test_split!r}"
            )

    def _check_selection(self) -> None:
        """Raises ValueError for a bad validation share, select metric, patience or schedule."""
        v = self.validation
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v < 1.0:
            raise ValueError(
                "TrainConfig.validation must be in [0, 1) (a share of the train groups; 0: no "
                f"validation split), got {v!r}"
            )
        if self.select not in SELECT_METRICS:
            raise ValueError(
                f"TrainConfig.select must be one of {list(SELECT_METRICS)}, got {self.select!r}"
            )
        p = self.patience
        if isinstance(p, bool) or not isinstance(p, int) or p < 0:
            raise ValueError(f"TrainConfig.patience must be an integer >= 0, got {p!r}")
        if p and not v:
            raise ValueError("TrainConfig.patience needs a validation split (validation > 0)")
        if self.refit and not v:
            raise ValueError("TrainConfig.refit needs a validation split (validation > 0)")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(
                f"TrainConfig.lr_schedule must be one of {list(LR_SCHEDULES)}, "
                f"got {self.lr_schedule!r}"
            )

    def resolved(self) -> TrainConfig:
        """The config with method defaults filled in (what config.json records)."""
        lr = self.lr if self.lr is not None else DEFAULT_LR[self.method]
        init = self.init_std if self.init_std is not None else DEFAULT_INIT_STD.get(self.method)
        return dataclasses.replace(self, lr=lr, init_std=init)

    def reads(self, name: str) -> bool:
        """Whether this config's method reads the field ``name`` (:data:`METHOD_FIELDS`)."""
        return self.method in METHOD_FIELDS.get(name, (self.method,))

    @property
    def deep(self) -> bool:
        return self.method.startswith("pidirl")


def build_model(
    config: TrainConfig,
    feature_scale: FeatureScale,
    actions: torch.Tensor | None = None,
    policies: int = 0,
) -> RewardModel:
    """A fresh model of ``config.method`` (``actions``: the (8,) action scale of pidirl;
    ``policies``: the P of its training buffer, 0 if unknown)."""
    c = config.resolved()
    init = float(c.init_std) if c.init_std is not None else 0.5
    if c.method == "piirl":
        return PIIRL(feature_scale, init_std=init, seed=c.seed)
    if c.method == "piirl-situation":
        return PIIRLSituation(feature_scale, init_std=init, seed=c.seed)
    if c.method == "pilirl":
        return PILIRL(
            feature_scale,
            clusters=c.clusters,
            init_std=init,
            seed=c.seed,
            online_rule=c.online_rule,
            split_epoch=c.split_epoch,
            split_std=float(c.split_std),
        )
    scale_a = actions if actions is not None else torch.ones(NUM_ACTIONS)
    cls = PIDIRLSet if c.method == "pidirl-set" else PIDIRL
    return cls(
        feature_scale,
        scale_a,
        subset=c.subset,
        history=c.history,
        seed=c.seed,
        subset_rule=c.subset_rule,
        kernel=c.kernel,
        policies=policies,
    )
