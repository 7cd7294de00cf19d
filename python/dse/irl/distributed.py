"""Data-parallel training with ``torch.distributed`` (issue 16).

Launch any ``dse train`` under ``torchrun``, e.g. two processes on this machine::

    torchrun --standalone --nproc-per-node 2 -m dse train BUFFER --method pidirl --out RUN

Every process loads the same split and builds the same model (seeded), and every mini-batch of
the single-process run is split across the processes (rank r takes every ``world``-th cycle
of it). A process's loss is its cycles' mean weighted by their share of the batch, and the
gradients are summed over the processes (one ``all_reduce``), so each step is the step of the
single process on the whole batch: the same global batch gives the same model, up to the
order of floating-point sums. Everything else (PILIRL's E-step, the metrics, model selection,
early stopping) is computed on every process from the same numbers, so all stay in step; only
rank 0 writes files (metrics, checkpoints, the model) and shows progress.

The backend is gloo on CPU and NCCL where the processes train on CUDA devices. Without
``torchrun`` (no ``WORLD_SIZE`` above 1 in the environment) nothing here starts a group and
training is the single-process loop.
"""

from __future__ import annotations

import atexit
import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Group:
    """This process's place in the training group: ``rank`` of ``world`` processes."""

    rank: int = 0
    world: int = 1

    @property
    def writes(self) -> bool:
        """True on the one process that writes files and shows progress (rank 0)."""
        return self.rank == 0


def group() -> Group:
    """The current group (a single process when no process group is initialised)."""
    if dist.is_available() and dist.is_initialized():
        return Group(dist.get_rank(), dist.get_world_size())
    return Group()


def init_from_env(device: str = "cpu") -> Group:
    """Joins the group that ``torchrun`` describes in the environment (``WORLD_SIZE``, ``RANK``,
    ``MASTER_ADDR``, ``MASTER_PORT``): gloo for ``device`` "cpu", NCCL for "cuda". The group
    lives until the process exits (several trainings may run in it). A no-op (a
    single-process group) without ``WORLD_SIZE`` > 1, or when the group exists. Raises
    ValueError for a malformed ``WORLD_SIZE`` or ``RANK``."""
    world = _env_int("WORLD_SIZE", 1)
    if world <= 1 or (dist.is_available() and dist.is_initialized()):
        return group()
    rank = _env_int("RANK", 0)
    if not 0 <= rank < world:
        raise ValueError(f"torch.distributed: RANK must be in [0, {world}), got {rank}")
    if not dist.is_available():
        raise ValueError("torch.distributed: this torch build has no distributed support")
    backend = "nccl" if device.startswith("cuda") else "gloo"
    dist.init_process_group(backend=backend)
    atexit.register(shutdown)
    return group()


def _env_int(name: str, default: int) -> int:
    raw = os.environ.get(name)
    if raw is None or raw == "":
        return default
    try:
        return int(raw)
    except ValueError:
        raise ValueError(f"torch.distributed: {name} must be an integer, got {raw!r}") from None


def shard(idx: torch.Tensor, g: Group) -> torch.Tensor:
    """This process's cycles of the mini-batch ``idx``: every ``world``-th from ``rank``."""
    return idx[g.rank :: g.world] if g.world > 1 else idx


def reduce_gradients(model: torch.nn.Module, g: Group) -> None:
    """Sums the gradients of ``model``'s parameters over the group (one flat ``all_reduce``;
    a parameter without a gradient on some process counts as zero there)."""
    if g.world <= 1:
        return
    params = [p for p in model.parameters() if p.requires_grad]
    flat = torch.cat(
        [(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in params]
    )
    dist.all_reduce(flat, op=dist.ReduceOp.SUM)
    offset = 0
    for p in params:
        n = p.numel()
        p.grad = flat[offset : offset + n].view_as(p).clone()
        offset += n


def reduce_sum(value: torch.Tensor, g: Group) -> torch.Tensor:
    """``value`` summed over the group (``value`` itself in a single process)."""
    if g.world <= 1:
        return value
    out = value.detach().clone()
    dist.all_reduce(out, op=dist.ReduceOp.SUM)
    return out


def barrier(g: Group) -> None:
    """Waits for every process of the group (a no-op in a single process)."""
    if g.world > 1:
        dist.barrier()


def broadcast_parameters(model: torch.nn.Module, g: Group) -> None:
    """Makes every process start from rank 0's parameters and buffers."""
    if g.world <= 1:
        return
    for t in [*model.parameters(), *model.buffers()]:
        dist.broadcast(t.data, src=0)


def shutdown() -> None:
    """Leaves the process group (a no-op without one)."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()
