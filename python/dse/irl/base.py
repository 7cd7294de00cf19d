"""The interface every reward model implements, so that one training loop and one evaluation
serve PIIRL, PILIRL and PIDIRL.

A model learns ``log theta_norm`` for normalised features (:class:`~dse.irl.maths.FeatureScale`,
stored in the model as the buffer ``feature_scale``) and always hands out the planner's raw
weights ``theta_raw = exp(log theta_norm) / feature_scale``.
"""

from collections.abc import Iterable
from typing import ClassVar

import torch
from torch import nn

from dse.irl import maths
from dse.irl.data import CycleData
from dse.irl.maths import FeatureScale

LOG_THETA_CLAMP = 25.0  # |log theta_norm| bound: keeps exp() finite whatever a network emits
EVAL_CHUNK = 256  # cycles per forward pass in evaluation


class RewardModel(nn.Module):
    """Base class. Subclasses set ``method`` and implement ``batch_log_theta`` (training-time
    weights of the cycles ``idx``) and, where online inference differs from training (PILIRL,
    PIDIRL history), ``infer_log_theta``."""

    method: ClassVar[str] = ""
    # Method-specific per-cycle metrics :meth:`score` adds, logged every epoch (mean over the
    # target cycles, as ``{split}_{name}``).
    score_extras: ClassVar[tuple[str, ...]] = ()
    feature_scale: torch.Tensor

    def __init__(self, feature_scale: FeatureScale):
        super().__init__()
        self.register_buffer("feature_scale", feature_scale.tensor())

    def scale(self) -> FeatureScale:
        return FeatureScale(tuple(float(x) for x in self.feature_scale.tolist()))

    def theta_raw(self, log_theta_norm: torch.Tensor) -> torch.Tensor:
        """``exp(log theta_norm) / feature_scale`` (..., 15): weights for the raw features."""
        log_theta_norm = log_theta_norm.clamp(-LOG_THETA_CLAMP, LOG_THETA_CLAMP)
        return log_theta_norm.exp() / self.feature_scale

    def batch_log_theta(self, data: CycleData, idx: torch.Tensor) -> torch.Tensor:
        """``log theta_norm`` (B, 15) used for the cycles ``idx`` (B,) during training."""
        raise NotImplementedError

    def batch_loss(self, data: CycleData, idx: torch.Tensor) -> torch.Tensor:
        """Mean ``-log p(pi^D | theta)`` over the target cycles ``idx`` (a scalar)."""
        theta = self.theta_raw(self.batch_log_theta(data, idx))
        return maths.nll(theta, data.features[idx], data.valid[idx], data.demo_index[idx]).mean()

    def begin_epoch(self, windows: Iterable[CycleData]) -> dict[str, float]:
        """Called before every training epoch with the training data as its windows in order
        (one: the split in memory; several: a :class:`dse.irl.stream.CycleStream`'s, each read
        when iterated): PILIRL's E-step. Returns extra metrics for the epoch."""
        return {}

    def fresh_optimizer(self) -> bool:
        """Whether the optimiser's moments restart after :meth:`begin_epoch` (it moved the
        parameters: PILIRL's split); asked once per epoch."""
        return False

    def begin_window(self, k: int, data: CycleData) -> None:
        """Called before the mini-batches of window ``k`` (``data``) of the epoch."""

    @torch.no_grad()
    def infer_log_theta(self, data: CycleData, history: int | None = None) -> torch.Tensor:
        """``log theta_norm`` (n, 15) the model would give every cycle of ``data`` while driving
        (in order, without the demonstrations). ``history``: PIDIRL's h (ignored elsewhere)."""
        out = [
            self.batch_log_theta(data, torch.arange(lo, min(lo + EVAL_CHUNK, len(data))))
            for lo in range(0, len(data), EVAL_CHUNK)
        ]
        return torch.cat(out)

    @torch.no_grad()
    def score(self, data: CycleData, history: int | None = None) -> dict[str, torch.Tensor]:
        """Online per-cycle metrics (see :func:`score_cycles`) plus ``theta_raw`` (n, 15), the
        weights the planner would get at every cycle."""
        theta = self.theta_raw(self.infer_log_theta(data, history))
        return {**score_cycles(theta, data), "theta_raw": theta}


@torch.no_grad()
def score_cycles(theta_raw: torch.Tensor, data: CycleData) -> dict[str, torch.Tensor]:
    """Per-cycle metrics of the raw weights ``theta_raw`` (n, 15) on ``data`` (n cycles):
    ``ed`` expected distance (m), ``nll`` -log p(pi^D) (nats), ``optimal`` the argmax policy of
    ``-theta . f`` over the valid ones, ``optimal_distance`` d(zeta, pi*) (m). Values of cycles
    that are not targets are computed alike but carry no meaning where no policy is valid."""
    n = len(data)
    ed = torch.empty(n)
    nll = torch.empty(n)
    opt = torch.empty(n, dtype=torch.int64)
    for lo in range(0, n, EVAL_CHUNK):
        hi = min(lo + EVAL_CHUNK, n)
        f, v, d = data.features[lo:hi], data.valid[lo:hi], data.distance[lo:hi]
        logits = maths.masked_logits(theta_raw[lo:hi], f, v)  # once for all four metrics
        lp = torch.log_softmax(logits, dim=-1)  # maths.log_probs
        p = lp.exp().nan_to_num(0.0)
        ed[lo:hi] = (p * d).sum(-1)
        nll[lo:hi] = -lp.gather(1, data.demo_index[lo:hi].view(-1, 1)).squeeze(1)
        opt[lo:hi] = logits.argmax(-1)  # maths.optimal_index
    opt_d = data.distance.gather(1, opt.view(-1, 1)).squeeze(1)
    return {"ed": ed, "nll": nll, "optimal": opt, "optimal_distance": opt_d}
