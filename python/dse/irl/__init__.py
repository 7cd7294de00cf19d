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

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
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

# The facade loads its modules when a name is first used (PEP 562): the method registry
# (dse.irl.registry) and the other torch-free modules import without torch, so the data
# commands, the drivers and the plots run from an install without the [train] extra.
_MODULE_OF = {
    "RewardModel": "dse.irl.base",
    "score_cycles": "dse.irl.base",
    "CycleData": "dse.irl.data",
    "load_cycles": "dse.irl.data",
    "subset_indices": "dse.irl.data",
    "FeatureScale": "dse.irl.maths",
    "demo_log_likelihood": "dse.irl.maths",
    "expected_distance": "dse.irl.maths",
    "expected_features": "dse.irl.maths",
    "log_likelihood_gradient": "dse.irl.maths",
    "log_probs": "dse.irl.maths",
    "masked_logits": "dse.irl.maths",
    "nll": "dse.irl.maths",
    "optimal_index": "dse.irl.maths",
    "probs": "dse.irl.maths",
    "PIDIRL": "dse.irl.pidirl",
    "ConvEncoder": "dse.irl.pidirl",
    "PIDIRLSet": "dse.irl.pidirl",
    "SetEncoder": "dse.irl.pidirl",
    "PIIRL": "dse.irl.piirl",
    "PIIRLSituation": "dse.irl.piirl",
    "PILIRL": "dse.irl.pilirl",
    "METHODS": "dse.irl.registry",
    "MODEL_SCHEMA_VERSION": "dse.irl.train",
    "TrainConfig": "dse.irl.train",
    "TrainResult": "dse.irl.train",
    "build_model": "dse.irl.train",
    "load_model": "dse.irl.train",
    "train": "dse.irl.train",
    "ValidationSplit": "dse.irl.validation",
    "validation_split": "dse.irl.validation",
}


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'dse.irl' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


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
