"""PIIRL: path-integral linear maximum-entropy IRL (the paper's Section III-A).

One reward ``theta`` for all data, or, with ``per_situation``, one ``theta`` per situation label
1..4 chosen by the cycle's online label (``dse._core.SituationRule``, known at the cycle's time;
the paper's "segment specific PIIRL"). ``theta > 0`` is parameterised as ``exp(log theta)``; the
gradient of the loss in ``theta`` is ``f_D - E_p[f]`` (Eq. 2), here obtained by autograd
through the exp.
"""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import nn

from dse.irl.base import RewardModel
from dse.irl.data import CycleData
from dse.irl.maths import NUM_FEATURES, FeatureScale

NUM_SITUATIONS = 4


class PIIRL(RewardModel):
    """``log_theta`` (G, 15): G = 1, or 4 with ``per_situation`` (row s-1 for situation s;
    cycles with a label outside 1..4 use row 0). Initialised at ``init_log_theta`` (15,) plus
    Gaussian noise of ``init_std`` (the paper initialises randomly)."""

    method: ClassVar[str] = "piirl"

    def __init__(
        self,
        feature_scale: FeatureScale,
        per_situation: bool = False,
        init_std: float = 0.5,
        seed: int = 0,
    ):
        super().__init__(feature_scale)
        self.per_situation = per_situation
        groups = NUM_SITUATIONS if per_situation else 1
        gen = torch.Generator().manual_seed(seed)
        init = init_std * torch.randn((groups, NUM_FEATURES), generator=gen)
        self.log_theta = nn.Parameter(init)

    def group(self, situation: torch.Tensor) -> torch.Tensor:
        if not self.per_situation:
            return torch.zeros_like(situation)
        g = situation - 1
        return torch.where((g >= 0) & (g < NUM_SITUATIONS), g, torch.zeros_like(g))

    def batch_log_theta(self, data: CycleData, idx: torch.Tensor) -> torch.Tensor:
        return self.log_theta[self.group(data.situation[idx])]


class PIIRLSituation(PIIRL):
    """PIIRL with one reward per online situation label."""

    method: ClassVar[str] = "piirl-situation"

    def __init__(self, feature_scale: FeatureScale, init_std: float = 0.5, seed: int = 0):
        super().__init__(feature_scale, per_situation=True, init_std=init_std, seed=seed)
