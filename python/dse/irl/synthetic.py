"""Synthetic policy sets with known rewards, for tests and benchmarks: random non-negative
features and demonstrations drawn from the max-ent (Boltzmann) distribution of Eq. 1."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from dse.irl.data import CycleData, subset_indices
from dse.irl.maths import NUM_ACTIONS, NUM_FEATURES


def synthetic_cycles(
    rng: np.random.Generator,
    thetas: Sequence[np.ndarray],
    cycles: int = 200,
    policies: int = 64,
    invalid_rate: float = 0.1,
    subset: int | None = None,
    situations: Sequence[int] | None = None,
    feature_scales: np.ndarray | None = None,
    subset_rule: str = "stride",
) -> tuple[CycleData, np.ndarray]:
    """``cycles`` cycles of ``policies`` policies with features ~ |N(0, 1)| * ``feature_scales``
    (15,) (default: log-uniform over 3 decades, like the planner's raw features), a random
    ``invalid_rate`` of invalid policies (never all), and one demonstration per cycle drawn from
    ``softmax(-theta . f)`` with ``theta = thetas[style]``, the style (0..len(thetas)-1) drawn
    uniformly. ``distance`` is the Euclidean distance of each policy's normalised features to the
    demonstration's. Returns the data (situation = style + 1 unless ``situations`` maps styles
    to labels) and the styles (cycles,)."""
    scales = (
        10.0 ** rng.uniform(-1.5, 1.5, NUM_FEATURES)
        if feature_scales is None
        else np.asarray(feature_scales, dtype=np.float64)
    )
    f = np.abs(rng.normal(size=(cycles, policies, NUM_FEATURES))) * scales
    valid = rng.random((cycles, policies)) >= invalid_rate
    valid[:, 0] = True
    f = np.where(valid[..., None], f, 0.0).astype(np.float32)
    style = rng.integers(0, len(thetas), cycles)
    th = np.stack([np.asarray(thetas[s], dtype=np.float64) for s in style])
    logits = -np.einsum("cpf,cf->cp", f.astype(np.float64), th)
    logits = np.where(valid, logits, -np.inf)
    p = np.exp(logits - logits.max(1, keepdims=True))
    p /= p.sum(1, keepdims=True)
    u = rng.random((cycles, 1))
    demo = np.minimum((p.cumsum(1) < u).sum(1), policies - 1)
    demo = np.where(valid[np.arange(cycles), demo], demo, 0)
    fn = f / scales
    dist = np.linalg.norm(fn - fn[np.arange(cycles), demo][:, None], axis=-1)
    dist = np.where(valid, dist, 0.0).astype(np.float32)
    actions = rng.normal(size=(cycles, policies, NUM_ACTIONS)).astype(np.float32)
    labels = np.asarray(situations)[style] if situations is not None else style + 1
    prev = np.arange(cycles) - 1
    enc: dict[str, torch.Tensor | None] = {"f": None, "a": None, "v": None, "i": None}
    if subset is not None:
        sub = subset_indices(policies, subset, subset_rule)
        enc = {
            "f": torch.from_numpy(np.ascontiguousarray(f[:, sub])),
            "a": torch.from_numpy(np.ascontiguousarray(actions[:, sub])),
            "v": torch.from_numpy(np.ascontiguousarray(valid[:, sub])),
            "i": torch.from_numpy(sub),
        }
    data = CycleData(
        features=torch.from_numpy(f),
        valid=torch.from_numpy(valid),
        distance=torch.from_numpy(dist),
        demo_index=torch.from_numpy(demo.astype(np.int64)),
        target=torch.ones(cycles, dtype=torch.bool),
        situation=torch.from_numpy(labels.astype(np.int64)),
        segment_id=torch.zeros(cycles, dtype=torch.int64),
        drive_id=torch.zeros(cycles, dtype=torch.int64),
        time_s=torch.arange(cycles, dtype=torch.float64) * 0.1,
        position=torch.arange(cycles, dtype=torch.int64),
        baseline_optimal=torch.zeros(cycles, dtype=torch.int64),
        prev=torch.from_numpy(prev.astype(np.int64)),
        split="train",
        buffer="<synthetic>",
        enc_features=enc["f"],
        enc_actions=enc["a"],
        enc_valid=enc["v"],
        enc_index=enc["i"],
    )
    return data, style
