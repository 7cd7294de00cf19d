"""One training epoch of any reward model (mini-batch Adam over the target cycles, shared
across the processes of a data-parallel group), the optimiser, and an in-memory fit."""

from __future__ import annotations

from typing import Any

import torch
from tqdm import tqdm

from dse.irl import distributed
from dse.irl.base import RewardModel
from dse.irl.data import CycleData
from dse.irl.stream import CycleStream

__all__ = ["fit", "make_optimizer", "run_epoch"]


def run_epoch(
    model: RewardModel,
    optimizer: torch.optim.Optimizer,
    data: CycleData | CycleStream,
    batch_size: int,
    seed: int,
    progress: bool = False,
    desc: str = "epoch",
) -> tuple[dict[str, float], float]:
    """One epoch: ``model.begin_epoch`` (PILIRL's E-step), then mini-batch steps over the target
    cycles in an order shuffled by ``seed``. A :class:`~dse.irl.stream.CycleStream` is read
    window by window in an order shuffled by ``seed``, its cycles shuffled within each window
    (one window: the in-memory epoch). Returns (the epoch's extra metrics, mean loss)."""

    model.train()
    g = distributed.group()
    if isinstance(data, CycleStream):
        extra = model.begin_epoch(data)
        order, counts = data.order(seed), data.target_counts
    else:
        extra = model.begin_epoch([data])
        order, counts = [0], [len(data.target_indices)]
    if model.fresh_optimizer():
        optimizer.state.clear()  # Adam's moments of the parameters before the jump
    bar = tqdm(
        total=sum(-(-c // batch_size) for c in counts),
        desc=desc,
        unit="batch",
        leave=False,
        disable=not progress,
    )
    total, batches = 0.0, 0
    windows = data.read(order) if isinstance(data, CycleStream) else [(0, data)]
    for k, window in windows:
        wseed = data.window_seed(seed, k) if isinstance(data, CycleStream) else seed
        model.begin_window(k, window)
        t, b = _window_steps(model, optimizer, window, batch_size, wseed, g, bar)
        total, batches = total + t, batches + b
        del window  # before the next is read: one window alive (CycleStream.read)
    bar.close()
    return extra, total / max(batches, 1)


def _window_steps(
    model: RewardModel,
    optimizer: torch.optim.Optimizer,
    data: CycleData,
    batch_size: int,
    seed: int,
    g: distributed.Group,
    bar: Any,
) -> tuple[float, int]:
    """The mini-batch steps over the target cycles of ``data`` shuffled by ``seed``: (the sum of
    the batch losses, the number of batches)."""
    targets = data.target_indices
    gen = torch.Generator().manual_seed(seed)
    perm = targets[torch.randperm(len(targets), generator=gen)]
    total, batches = 0.0, 0
    for lo in range(0, len(perm), batch_size):
        idx = perm[lo : lo + batch_size]
        optimizer.zero_grad(set_to_none=True)
        # Under torchrun each process takes its share of the batch (distributed.py): its mean
        # weighted by that share, summed over the processes, is the batch's mean.
        mine = distributed.shard(idx, g)
        if len(mine) == len(idx):
            loss = model.batch_loss(data, idx)
        elif len(mine) > 0:
            loss = model.batch_loss(data, mine) * (len(mine) / len(idx))
        else:
            loss = sum((p.sum() * 0.0 for p in model.parameters()), torch.zeros(()))
        loss.backward()
        loss = distributed.reduce_sum(loss.detach(), g)
        if not torch.isfinite(loss):
            raise ValueError(f"train(): non-finite loss {float(loss)}; lower the lr")
        distributed.reduce_gradients(model, g)
        optimizer.step()
        total += float(loss)
        batches += 1
        bar.update()
    return total, batches


def make_optimizer(
    model: RewardModel, lr: float, weight_decay: float = 0.0, decoupled: bool = False
) -> torch.optim.Optimizer:
    """Adam over the model's parameters, ``weight_decay`` as an L2 term of the gradient (a
    Gaussian prior on log theta for the linear methods), or AdamW with ``decoupled`` (the
    decay of network weights apart from the adaptive step, as networks want it); the fused
    kernel (the same update, one kernel for all parameter tensors instead of several per
    tensor: profiled 20 % faster PIDIRL steps)."""
    cls = torch.optim.AdamW if decoupled else torch.optim.Adam
    return cls(model.parameters(), lr=lr, weight_decay=weight_decay, fused=True)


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
