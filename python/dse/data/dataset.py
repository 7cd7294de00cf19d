"""The cycle buffer as a PyTorch ``Dataset``: one item per planning cycle, read lazily from its
shard (only the chunk holding the cycle is decompressed)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from dse.data.buffer import Buffer

__all__ = [
    "DEFAULT_FIELDS",
    "CycleDataset",
]

DEFAULT_FIELDS = ("features", "actions", "valid", "distance", "demo_index", "situation")


class CycleDataset(Dataset[dict[str, torch.Tensor]]):
    """Cycles of a split (and optionally some situations) of a buffer; filtered demonstrations
    are left out unless ``include_filtered``. Items are dicts of tensors: ``features`` (P, 15),
    ``actions`` (P, 8), ``valid`` (P,) bool, ``distance`` (P,), ``demo_index`` (), ...

    Raises ValueError for an empty selection (an empty buffer or split)."""

    def __init__(
        self,
        buffer: str | Path | Buffer,
        split: str | None = "train",
        situations: Sequence[int] | None = None,
        fields: Sequence[str] = DEFAULT_FIELDS,
        include_filtered: bool = False,
    ):
        self.buffer = buffer if isinstance(buffer, Buffer) else Buffer(buffer)
        self.fields = tuple(fields)
        self.positions = self.buffer.select(split, situations, include_filtered)
        if len(self.positions) == 0:
            raise ValueError(
                f"CycleDataset: no cycles in buffer {self.buffer.root} for split={split!r}, "
                f"situations={situations!r} (filtered excluded: {not include_filtered})"
            )

    def __len__(self) -> int:
        return len(self.positions)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        data = self.buffer.read(np.asarray([self.positions[i]]), self.fields)
        return {k: torch.from_numpy(np.ascontiguousarray(v[0])) for k, v in data.items()}
