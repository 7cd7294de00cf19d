"""Inverse reinforcement learning of the planner's reward from buffered planning cycles.

* :mod:`dse.irl.maths`: batched max-ent maths (Eqs. 1-2), feature normalisation;
* :mod:`dse.irl.data`: a buffer split in memory (:func:`load_cycles`);
* :mod:`dse.irl.piirl`, :mod:`dse.irl.pilirl`, :mod:`dse.irl.pidirl`: the three methods;
* :mod:`dse.irl.validation`: the validation split carved from the train split, by group;
* :mod:`dse.irl.selection`: per-epoch metrics, the kept epoch, early stopping, lr schedules;
* :mod:`dse.irl.train`: the training loop, checkpoints and model files (``dse train``).
* :mod:`dse.irl.checkpoint_files`: the checks of those files on load and save (zip CRCs,
  finite weights within a bound).
"""

from __future__ import annotations

from dse.irl.base import RewardModel, score_cycles
from dse.irl.data import CycleData, load_cycles, subset_indices
from dse.irl.maths import (
    FeatureScale,
    demo_log_likelihood,
    expected_distance,
    expected_features,
    log_likelihood_gradient,
    log_probs,
    masked_logits,
    nll,
    optimal_index,
    probs,
)
from dse.irl.pidirl import PIDIRL, ConvEncoder, PIDIRLSet, SetEncoder
from dse.irl.piirl import PIIRL, PIIRLSituation
from dse.irl.pilirl import PILIRL
from dse.irl.registry import METHODS
from dse.irl.train import (
    MODEL_SCHEMA_VERSION,
    TrainConfig,
    TrainResult,
    build_model,
    load_model,
    train,
)
from dse.irl.validation import ValidationSplit, validation_split

__all__ = [
    "METHODS",
    "MODEL_SCHEMA_VERSION",
    "PIDIRL",
    "PIIRL",
    "PILIRL",
    "ConvEncoder",
    "CycleData",
    "FeatureScale",
    "PIDIRLSet",
    "PIIRLSituation",
    "RewardModel",
    "SetEncoder",
    "TrainConfig",
    "TrainResult",
    "ValidationSplit",
    "build_model",
    "demo_log_likelihood",
    "expected_distance",
    "expected_features",
    "load_cycles",
    "load_model",
    "log_likelihood_gradient",
    "log_probs",
    "masked_logits",
    "nll",
    "optimal_index",
    "probs",
    "score_cycles",
    "subset_indices",
    "train",
    "validation_split",
]
