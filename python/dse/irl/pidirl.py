"""PIDIRL: path-integral deep maximum-entropy IRL (Section V): an encoder
``g(Theta, f_k, a_k) -> log theta_{k+1}`` trained through the max-ent loss of cycle k+1 (Eq. 9).

**Input.** A policy set has P policies (P varies between buffers); the encoder sees a fixed,
deterministic subset of K policies (:func:`dse.irl.data.subset_indices`, the model's
``subset_rule``): "stratified" holds every child index of every tree level ``K/b_k`` times;
"stride" (every (P / K)-th policy from 0, the default) never sees more than child 0 of the
deepest levels (P = 1024, K = 256: of the last control point). The rule and
the P it was trained at are recorded in the model file. Per policy, 24 channels: the 15 PI
features as ``log1p(f / feature_scale)`` (the training buffer's scale; heavy-tailed costs become
O(1)), the 8 actions divided by their training standard deviation, and the valid mask; invalid
policies are zero in all but the mask. The encoder's ``forward`` takes the *raw* features and
actions, so an exported encoder applies the same normalisation itself.

**Pairing.** Within a drive, the encoder's input for cycle k+1 is the policy set of cycle k (the
paper's ``theta_{k+1} = g(f_k, a_k)``); a cycle without a predecessor (the first of a drive, or
after a gap) uses its own policy set. At inference the planner uses the mean of the last ``h``
predicted ``theta`` (history smoothing, Section V-C).

**Architectures.** ``pidirl``: the paper's network, five blocks of two 1-D convolutions (over
the policy axis, kernel ``kernel``: 3 as in the paper, mixing each policy with its neighbours in
subset order; 1: per policy, the pooling alone mixes) + average pooling (2), then eight fully
connected layers (seven hidden + the linear output of 15), ReLU everywhere but the output.
``pidirl-set``: a permutation-invariant set encoder, a per-policy MLP and masked mean + max
pooling over the valid policies, then an MLP head; it does not depend on the sampler order.
"""

from collections.abc import Sequence
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from dse.irl.base import EVAL_CHUNK, LOG_THETA_CLAMP, RewardModel
from dse.irl.data import SUBSET_RULES, CycleData, subset_indices
from dse.irl.maths import NUM_ACTIONS, NUM_FEATURES, FeatureScale

IN_CHANNELS = NUM_FEATURES + NUM_ACTIONS + 1
NUM_BLOCKS = 5


def encoder_inputs(
    features: torch.Tensor,
    actions: torch.Tensor,
    valid: torch.Tensor,
    feature_scale: torch.Tensor,
    action_scale: torch.Tensor,
) -> torch.Tensor:
    """Per-policy input channels (B, K, 24) from raw ``features`` (B, K, 15), ``actions``
    (B, K, 8) and ``valid`` (B, K) bool."""
    m = valid.unsqueeze(-1)
    f = torch.log1p((features / feature_scale).clamp(min=0.0))
    a = actions / action_scale
    x = torch.cat([f, a], dim=-1)
    x = torch.where(m, x, torch.zeros_like(x))  # where, not *: invalid rows may hold anything
    return torch.cat([x, m.to(x.dtype)], dim=-1)


def _kaiming(net: nn.Module) -> None:
    """He initialisation of every convolution and linear layer (zero biases): keeps the signal
    alive through the deep ReLU stack, so that a fresh encoder's output depends on its input
    (PyTorch's default init shrinks it ~2.4x per layer, to a constant after 18 layers)."""
    for m in net.modules():
        if isinstance(m, (nn.Conv1d, nn.Linear)):
            nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)


def _mlp(c_in: int, widths: Sequence[int], out: int | None = None) -> tuple[list[nn.Module], int]:
    """Linear + ReLU per width, then a plain Linear to ``out`` if given; returns the layers
    and the output width."""
    layers: list[nn.Module] = []
    c = c_in
    for w in widths:
        layers += [nn.Linear(c, w), nn.ReLU()]
        c = w
    if out is not None:
        layers.append(nn.Linear(c, out))
        c = out
    return layers, c


class PairMean(nn.Module):
    """``AvgPool1d(2)`` over the last axis as ``(even + odd) * 0.5``: bit-identical results (the
    sum of the same two values, halved exactly), without avg_pool's or a size-2 ``mean``'s slow
    CPU reductions (profiled, one thread: a training step 29 -> 25 ms, an evaluation forward of
    256 cycles 105 -> 73 ms against ``reshape(..., 2).mean(-1)``). No parameters, so the
    state_dict is unchanged."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x[..., 0::2] + x[..., 1::2]) * 0.5


KERNELS = (1, 3)  # ConvEncoder kernel sizes along the policy axis


class ConvEncoder(nn.Module):
    """The paper's network: (B, K, 24) -> (B, 15). K must be a multiple of 2**5 = 32;
    ``kernel`` (policies, odd) is the convolutions' width along the policy axis (zero padded,
    so the length is kept)."""

    def __init__(
        self,
        subset: int = 256,
        channels: Sequence[int] = (32, 32, 64, 64, 64),
        hidden: Sequence[int] = (256, 256, 128, 128, 64, 64, 32),
        kernel: int = 3,
    ):
        super().__init__()
        if len(channels) != NUM_BLOCKS:
            raise ValueError(f"ConvEncoder: channels must list {NUM_BLOCKS} blocks, got {channels}")
        if subset % 2**NUM_BLOCKS:
            raise ValueError(f"ConvEncoder: subset must be a multiple of 32, got {subset}")
        if kernel not in KERNELS:
            raise ValueError(f"ConvEncoder: kernel must be one of {list(KERNELS)}, got {kernel}")
        pad = kernel // 2
        layers: list[nn.Module] = []
        c_in = IN_CHANNELS
        for c in channels:
            layers += [
                nn.Conv1d(c_in, c, kernel_size=kernel, padding=pad),
                nn.ReLU(),
                nn.Conv1d(c, c, kernel_size=kernel, padding=pad),
                nn.ReLU(),
                PairMean(),
            ]
            c_in = c
        self.conv = nn.Sequential(*layers)
        fc, _ = _mlp(c_in * (subset // 2**NUM_BLOCKS), hidden, NUM_FEATURES)
        self.fc = nn.Sequential(nn.Flatten(), *fc)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.conv(x.transpose(1, 2)))


class SetEncoder(nn.Module):
    """Permutation-invariant variant: per-policy MLP, masked mean and max over valid policies,
    MLP head. (B, K, 24) -> (B, 15); any K."""

    def __init__(self, width: Sequence[int] = (64, 128, 128), head: Sequence[int] = (128, 64)):
        super().__init__()
        phi, c = _mlp(IN_CHANNELS, width)
        self.phi = nn.Sequential(*phi)
        rho, _ = _mlp(2 * c, head, NUM_FEATURES)  # input: masked mean and max, concatenated
        self.rho = nn.Sequential(*rho)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        m = x[..., -1] > 0.5  # (B, K) the valid-mask channel
        b = m.shape[0]
        # phi only on the valid policies (about half of a set): the pooling leaves the invalid
        # ones out anyway, so packing them away gives the same output at ~2.5x the speed.
        rows = m.nonzero()[:, 0]  # the batch row of every valid policy, (N,)
        h = self.phi(x[m])  # (N, C)
        c = h.shape[-1]
        count = m.sum(1, keepdim=True).clamp(min=1).to(h.dtype)
        mean = torch.zeros((b, c), dtype=h.dtype, device=h.device).index_add(0, rows, h) / count
        mx = torch.full((b, c), -1e4, dtype=h.dtype, device=h.device).scatter_reduce(
            0, rows.unsqueeze(1).expand(-1, c), h, "amax", include_self=True
        )
        mx = torch.where(m.any(1, keepdim=True), mx, torch.zeros_like(mx))
        return self.rho(torch.cat([mean, mx], dim=-1))


class PIDIRL(RewardModel):
    """The PIDIRL reward model: ``net`` (ConvEncoder or SetEncoder) plus the input
    normalisation buffers ``feature_scale`` (15,) and ``action_scale`` (8,); ``subset_rule``
    picks the K input policies of a set (:func:`dse.irl.data.subset_indices`), ``policies`` is
    the P of the training buffer (0: unknown, a model file from before it was recorded), and
    ``kernel`` the ConvEncoder's width (ignored by the set encoder). ``forward`` is
    TorchScript-compatible (``torch.jit.script(model)``) for the C++ RewardEncoder export.
    (No ``from __future__ import annotations`` in this file: TorchScript reads the annotations.)"""

    method: ClassVar[str] = "pidirl"
    action_scale: torch.Tensor

    def __init__(
        self,
        feature_scale: FeatureScale,
        action_scale: torch.Tensor,
        subset: int = 256,
        history: int = 1,
        set_encoder: bool = False,
        seed: int = 0,
        subset_rule: str = "stride",
        kernel: int = 3,
        policies: int = 0,
    ):
        super().__init__(feature_scale)
        if subset_rule not in SUBSET_RULES:
            raise ValueError(
                f"PIDIRL: subset_rule must be one of {list(SUBSET_RULES)}, got {subset_rule!r}"
            )
        if history < 1:
            raise ValueError(f"PIDIRL: history must be >= 1, got {history}")
        if action_scale.shape != (NUM_ACTIONS,):
            raise ValueError(f"PIDIRL: action_scale must have shape (8,), got {action_scale.shape}")
        self.register_buffer("action_scale", action_scale.float().clone())
        self.log_theta_clamp = LOG_THETA_CLAMP  # an attribute, so that TorchScript sees it
        self.subset = subset
        self.history = history
        self.subset_rule = subset_rule
        self.kernel = kernel
        self.policies = policies
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            self.net: nn.Module = (
                SetEncoder() if set_encoder else ConvEncoder(subset, kernel=kernel)
            )
            _kaiming(self.net)

    def input_indices(self, policies: int) -> np.ndarray:
        """The K policies (K,) int64 this model reads of a set of ``policies``."""
        return subset_indices(policies, self.subset, self.subset_rule)

    def forward(
        self, features: torch.Tensor, actions: torch.Tensor, valid: torch.Tensor
    ) -> torch.Tensor:
        """``log theta_norm`` (B, 15) for the next cycle from the raw subset of a policy set:
        ``features`` (B, K, 15), ``actions`` (B, K, 8), ``valid`` (B, K) bool."""
        x = encoder_inputs(features, actions, valid, self.feature_scale, self.action_scale)
        bound = self.log_theta_clamp
        return self.net(x).clamp(-bound, bound)

    def _predict(self, data: CycleData, src: torch.Tensor) -> torch.Tensor:
        if data.enc_features is None or data.enc_actions is None or data.enc_valid is None:
            raise ValueError("PIDIRL: the data was loaded without the encoder subset")
        if data.enc_features.shape[1] != self.subset:
            raise ValueError(
                f"PIDIRL: the model takes K={self.subset} policies, the data holds "
                f"{data.enc_features.shape[1]}"
            )
        if data.enc_index is not None and not torch.equal(
            data.enc_index, torch.from_numpy(self.input_indices(data.policies))
        ):
            raise ValueError(
                f"PIDIRL: the data holds another subset than the model's {self.subset_rule!r} "
                f"rule; load it with load_cycles(subset_rule={self.subset_rule!r})"
            )
        return self(data.enc_features[src], data.enc_actions[src], data.enc_valid[src])

    def batch_log_theta(self, data: CycleData, idx: torch.Tensor) -> torch.Tensor:
        return self._predict(data, data.input_index(idx))

    @torch.no_grad()
    def infer_log_theta(self, data: CycleData, history: int | None = None) -> torch.Tensor:
        """Online weights (n, 15): the mean ``theta`` of the last ``history`` predictions
        (default: the model's ``history``) made from the preceding cycles of the same drive."""
        h = self.history if history is None else history
        n = len(data)
        preds = torch.cat(
            [
                self._predict(data, torch.arange(lo, min(lo + EVAL_CHUNK, n)))
                for lo in range(0, n, EVAL_CHUNK)
            ]
        ).exp()  # preds[j]: theta predicted from cycle j's policy set, for cycle j+1
        src = data.input_index(torch.arange(n))
        total = preds[src].clone()
        count = torch.ones(n)
        cur = src
        alive = data.prev[torch.arange(n)] >= 0  # history only where cycle k-1 exists
        for _ in range(h - 1):
            nxt = data.prev[cur]
            alive = alive & (nxt >= 0)
            cur = torch.where(alive, nxt, cur)
            total += torch.where(alive.unsqueeze(1), preds[cur], torch.zeros_like(total))
            count += alive.float()
        return (total / count.unsqueeze(1)).log()


class PIDIRLSet(PIDIRL):
    """PIDIRL with the permutation-invariant set encoder."""

    method: ClassVar[str] = "pidirl-set"

    def __init__(
        self,
        feature_scale: FeatureScale,
        action_scale: torch.Tensor,
        subset: int = 256,
        history: int = 1,
        seed: int = 0,
        subset_rule: str = "stride",
        kernel: int = 3,
        policies: int = 0,
    ):
        super().__init__(
            feature_scale,
            action_scale,
            subset,
            history,
            set_encoder=True,
            seed=seed,
            subset_rule=subset_rule,
            kernel=kernel,
            policies=policies,
        )
