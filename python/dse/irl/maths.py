"""Batched maximum-entropy IRL maths over policy sets (the paper's Eqs. 1-2), in torch.

Shapes: ``B`` cycles, ``P`` policies per cycle, ``F = 15`` PI features. Every function works on
whole batches with masks; invalid policies (``valid == False``) are left out of the softmax, of
the expectation and of the argmax. Nothing loops over policies.

Sign convention: the reward of a policy is ``-theta . f`` with ``theta >= 0`` (features are
costs), so ``p(pi | theta) = softmax(-theta . f)`` over the valid policies (Eq. 1). The
log-likelihood of the demonstration ``log p(pi^D | theta)`` has the gradient
``E_p[f] - f_D`` (Eq. 2); the loss ``-log p(pi^D | theta)`` has its negative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

NUM_FEATURES = 15
NUM_ACTIONS = 8


def _check(features: torch.Tensor, valid: torch.Tensor, where: str) -> None:
    if features.ndim != 3 or features.shape[-1] != NUM_FEATURES:
        raise ValueError(
            f"{where}: features must have shape (B, P, 15), got {tuple(features.shape)}"
        )
    if valid.shape != features.shape[:2] or valid.dtype != torch.bool:
        raise ValueError(
            f"{where}: valid must be a bool tensor of shape {tuple(features.shape[:2])}, "
            f"got {valid.dtype} {tuple(valid.shape)}"
        )


def _theta_rows(theta: torch.Tensor, batch: int, where: str) -> torch.Tensor:
    """theta (15,) or (B, 15) -> (B, 15)."""
    if theta.ndim == 1:
        theta = theta.expand(batch, -1)
    if theta.shape != (batch, NUM_FEATURES):
        raise ValueError(
            f"{where}: theta must have shape (15,) or ({batch}, 15), got {tuple(theta.shape)}"
        )
    return theta


def masked_logits(theta: torch.Tensor, features: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Logits ``-theta . f`` (B, P), ``-inf`` at invalid policies.

    ``theta``: (15,) or (B, 15); ``features``: (B, P, 15), zero (or finite) at invalid policies
    (a NaN there would poison the gradient through ``torch.where``); ``valid``: (B, P) bool.
    """
    _check(features, valid, "masked_logits()")
    th = _theta_rows(theta, features.shape[0], "masked_logits()")
    logits = -torch.einsum("bpf,bf->bp", features, th.to(features.dtype))
    return logits.masked_fill(~valid, float("-inf"))


def log_probs(theta: torch.Tensor, features: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """``log p(pi | theta)`` (B, P): log-softmax over the valid policies, ``-inf`` elsewhere.

    A cycle without any valid policy gives NaN rows; callers evaluate only cycles with a valid
    demonstration (which have at least one valid policy)."""
    return torch.log_softmax(masked_logits(theta, features, valid), dim=-1)


def probs(theta: torch.Tensor, features: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """``p(pi | theta)`` (B, P), zero at invalid policies (Eq. 1)."""
    return log_probs(theta, features, valid).exp()


def demo_log_likelihood(
    theta: torch.Tensor, features: torch.Tensor, valid: torch.Tensor, demo_index: torch.Tensor
) -> torch.Tensor:
    """``log p(pi^D | theta)`` (B,) of the demonstrations ``demo_index`` (B,) int64."""
    lp = log_probs(theta, features, valid)
    return lp.gather(1, demo_index.long().view(-1, 1)).squeeze(1)


def nll(
    theta: torch.Tensor, features: torch.Tensor, valid: torch.Tensor, demo_index: torch.Tensor
) -> torch.Tensor:
    """The max-ent loss ``-log p(pi^D | theta)`` (B,), nats."""
    return -demo_log_likelihood(theta, features, valid, demo_index)


def expected_distance(
    theta: torch.Tensor, features: torch.Tensor, valid: torch.Tensor, distance: torch.Tensor
) -> torch.Tensor:
    """``ED = sum_pi p(pi | theta) d(zeta, pi)`` (B,), metres; ``distance`` (B, P) is ignored
    (may be inf) at invalid policies."""
    p = probs(theta, features, valid)
    d = torch.where(valid, distance, torch.zeros_like(distance))
    return (p * d).sum(-1)


def expected_features(
    theta: torch.Tensor, features: torch.Tensor, valid: torch.Tensor
) -> torch.Tensor:
    """``E_p[f]`` (B, 15)."""
    p = probs(theta, features, valid)
    return torch.einsum("bp,bpf->bf", p, features)


def log_likelihood_gradient(
    theta: torch.Tensor, features: torch.Tensor, valid: torch.Tensor, demo_index: torch.Tensor
) -> torch.Tensor:
    """Closed-form ``d log p(pi^D | theta) / d theta = E_p[f] - f_D`` (B, 15), the paper's Eq. 2
    per cycle (the gradient of the loss ``nll`` is its negative)."""
    f_demo = features.gather(
        1, demo_index.long().view(-1, 1, 1).expand(-1, 1, features.shape[-1])
    ).squeeze(1)
    return expected_features(theta, features, valid) - f_demo


def optimal_index(theta: torch.Tensor, features: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """The planner's choice: argmax of ``-theta . f`` over the valid policies (B,) int64 (index 0
    for a cycle without any valid policy)."""
    return masked_logits(theta, features, valid).argmax(-1)


@dataclass(frozen=True)
class FeatureScale:
    """Per-feature normalisation ``f_norm = f / scale`` from training-buffer statistics.

    Because it is a pure per-feature scale, a reward learned on normalised features converts
    exactly to the planner's raw features: ``theta_norm . f_norm = (theta_norm / scale) . f``,
    so ``theta_raw = theta_norm / scale``. ``scale`` (15,) float64, positive.

    The statistic is the mean over training cycles of the within-cycle standard deviation of
    each feature over the valid policies: the softmax is shift-invariant per cycle, so the
    within-cycle spread is what a weight acts on. Features that never vary get scale 1.
    """

    scale: tuple[float, ...]

    def __post_init__(self) -> None:
        s = np.asarray(self.scale, dtype=np.float64)
        if s.shape != (NUM_FEATURES,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ValueError(f"FeatureScale.scale must be 15 positive finite values, got {s}")

    @classmethod
    def ones(cls) -> FeatureScale:
        return cls(tuple([1.0] * NUM_FEATURES))

    @classmethod
    def from_features(
        cls, features: torch.Tensor, valid: torch.Tensor, chunk: int = 256
    ) -> FeatureScale:
        """Computes the statistic from ``features`` (n, P, 15) and ``valid`` (n, P), in chunks of
        cycles (features must be finite at valid policies)."""
        return cls.from_sums(*cls.std_sums(features, valid, chunk))

    @staticmethod
    def std_sums(
        features: torch.Tensor, valid: torch.Tensor, chunk: int = 256
    ) -> tuple[torch.Tensor, int]:
        """The statistic's sums over ``features`` (n, P, 15) / ``valid`` (n, P): the per-cycle
        standard deviations summed (15,) float64 and the number of cycles with >= 2 valid
        policies. Sums of several selections add up (:meth:`from_sums`)."""
        _check(features, valid, "FeatureScale.from_features()")
        total = torch.zeros(NUM_FEATURES, dtype=torch.float64)
        count = 0
        for lo in range(0, features.shape[0], chunk):
            f = features[lo : lo + chunk].double()
            m = valid[lo : lo + chunk].unsqueeze(-1).double()
            cnt = m.sum(1)  # (c, 1)
            use = cnt.squeeze(-1) >= 2
            if not bool(use.any()):
                continue
            mean = (f * m).sum(1) / cnt.clamp(min=1)
            var = (((f - mean.unsqueeze(1)) ** 2) * m).sum(1) / cnt.clamp(min=1)
            total += var.sqrt()[use].sum(0)
            count += int(use.sum())
        return total, count

    @classmethod
    def from_sums(cls, total: torch.Tensor, count: int) -> FeatureScale:
        """The scale from :meth:`std_sums` (added over selections); ones without a cycle."""
        if count == 0:
            return cls.ones()
        s = (total / count).numpy()
        s = np.where(s > 1e-9, s, 1.0)
        return cls(tuple(float(x) for x in s))

    def tensor(self) -> torch.Tensor:
        """The scale as a (15,) float32 tensor."""
        return torch.tensor(self.scale, dtype=torch.float32)

    def theta_raw(self, theta_norm: torch.Tensor) -> torch.Tensor:
        """``theta_norm / scale`` (..., 15): the weights for the planner's raw features."""
        return theta_norm / self.tensor().to(theta_norm)

    def theta_norm(self, theta_raw: torch.Tensor) -> torch.Tensor:
        """``theta_raw * scale`` (..., 15)."""
        return theta_raw * self.tensor().to(theta_raw)
