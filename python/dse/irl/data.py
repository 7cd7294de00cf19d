"""Planning cycles in memory for training and evaluation: one split of a buffer, in drive order,
with the checks that turn bad data into clear errors.

A :class:`CycleData` holds every cycle of the selection *including* filtered ones (their policy
sets still serve as encoder inputs and as the previous cycle of online inference), ordered by
(drive, time). ``target`` marks the cycles with a usable demonstration: only they enter losses
and metrics. ``prev`` links each cycle to the planning cycle just before it in the same drive
(or -1 at a drive start or a gap, e.g. where the preceding cycle lies in the other split).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from dse.data.buffer import SPLITS, Buffer
from dse.irl.maths import NUM_ACTIONS, NUM_FEATURES

READ_CHUNK = 256  # cycles per Buffer.read call: bounds the transient memory of a load (P = 1024:
# 26 MB); smaller calls cost zarr overhead (64 cycles: 1.6 s for the demo train features, 256: 1.2)


def subset_indices(policies: int, subset: int) -> np.ndarray:
    """The fixed, deterministic subset of the encoder's input: every ``policies // subset``-th
    policy in sampler order, starting at policy 0 (K,) int64. Sampler order is the policy tree's
    depth-first leaf order, so the subset takes one leaf under each of ``subset`` equal blocks
    of sibling subtrees and covers the whole tree evenly. Both counts are powers of two."""
    if subset < 1 or policies < 1:
        raise ValueError(f"subset_indices(): counts must be positive, got {policies}, {subset}")
    if subset > policies:
        raise ValueError(
            f"subset_indices(): the encoder subset K={subset} exceeds the buffer's {policies} "
            f"policies per cycle; choose a subset <= {policies}"
        )
    if policies % subset:
        raise ValueError(f"subset_indices(): {policies} policies are not divisible by K={subset}")
    return np.arange(subset, dtype=np.int64) * (policies // subset)


@dataclass
class CycleData:
    """Cycles of one split, in (drive, time) order. ``n`` cycles, ``P`` policies, ``K`` subset.

    features (n, P, 15) float32 raw PI features, zero at invalid policies;
    valid (n, P) bool; distance (n, P) float32 d(zeta, pi) in m, zero at invalid policies;
    demo_index (n,) int64 (0 where there is no demonstration); target (n,) bool;
    situation, segment_id, drive_id (n,) int64; time_s (n,) float64; position (n,) int64 into
    the buffer's index; baseline_optimal (n,) int64, the buffered planner's optimal policy under
    the buffer's theta0; prev (n,) int64 (-1: none);
    enc_features (n, K, 15), enc_actions (n, K, 8), enc_valid (n, K): the encoder's input
    subset of each cycle's own policy set (None unless requested).
    """

    features: torch.Tensor
    valid: torch.Tensor
    distance: torch.Tensor
    demo_index: torch.Tensor
    target: torch.Tensor
    situation: torch.Tensor
    segment_id: torch.Tensor
    drive_id: torch.Tensor
    time_s: torch.Tensor
    position: torch.Tensor
    baseline_optimal: torch.Tensor
    prev: torch.Tensor
    split: str
    buffer: str
    enc_features: torch.Tensor | None = None
    enc_actions: torch.Tensor | None = None
    enc_valid: torch.Tensor | None = None
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.features.shape[0])

    @property
    def policies(self) -> int:
        return int(self.features.shape[1])

    @property
    def target_indices(self) -> torch.Tensor:
        """Indices (into this data) of the cycles with a usable demonstration (T,) int64."""
        return torch.nonzero(self.target).squeeze(1)

    def input_index(self, idx: torch.Tensor) -> torch.Tensor:
        """The cycle whose policy set predicts the reward of cycle ``idx`` (the paper's k -> k+1):
        the previous cycle of the same drive, or the cycle itself where there is none."""
        p = self.prev[idx]
        return torch.where(p >= 0, p, idx)


def _order(buffer: Buffer, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    meta = buffer.read(positions, ["time_s"])
    drive = buffer.index["drive_id"][positions].astype(np.int64)
    order = np.lexsort((meta["time_s"], drive))
    return positions[order], meta["time_s"][order]


def _prev_links(drive: np.ndarray, time_s: np.ndarray) -> np.ndarray:
    """Index of the previous cycle in the same drive when it is exactly one cycle period back."""
    n = len(drive)
    prev = np.full(n, -1, dtype=np.int64)
    if n < 2:
        return prev
    same = drive[1:] == drive[:-1]
    dt = np.diff(time_s)
    period = float(np.median(dt[same & (dt > 0)])) if np.any(same & (dt > 0)) else 0.0
    ok = same & (dt > 0) & (dt <= 1.5 * period)
    prev[1:][ok] = np.arange(n - 1)[ok]
    return prev


def load_cycles(
    buffer: str | Path | Buffer,
    split: str = "train",
    situations: Sequence[int] | None = None,
    subset: int | None = None,
    progress: bool = False,
) -> CycleData:
    """Loads a split of a buffer into memory (see :class:`CycleData`).

    ``subset``: K, also keep the encoder's input subset (:func:`subset_indices`).
    Raises ValueError for an empty buffer or split, a split without any valid demonstration,
    or non-finite features / distances at valid policies (naming the cycle)."""
    buf = buffer if isinstance(buffer, Buffer) else Buffer(buffer)
    if split not in SPLITS:
        raise ValueError(f"load_cycles(): split must be one of {sorted(SPLITS)}, got {split!r}")
    if len(buf) == 0:
        raise ValueError(f"load_cycles(): buffer {buf.root} is empty (no cycles)")
    positions = buf.select(split, situations, include_filtered=True)
    if len(positions) == 0:
        raise ValueError(
            f"load_cycles(): buffer {buf.root} has no cycles in split {split!r}"
            + (f" for situations {list(situations)}" if situations is not None else "")
            + f" (it holds {len(buf)} cycles in all)"
        )
    positions, time_s = _order(buf, positions)
    n, num_policies = len(positions), buf.policies
    sub = subset_indices(num_policies, subset) if subset is not None else None
    features = torch.empty((n, num_policies, NUM_FEATURES), dtype=torch.float32)
    valid = torch.empty((n, num_policies), dtype=torch.bool)
    distance = torch.empty((n, num_policies), dtype=torch.float32)
    enc_f = enc_a = enc_v = None
    if sub is not None:
        enc_f = torch.empty((n, len(sub), NUM_FEATURES), dtype=torch.float32)
        enc_a = torch.empty((n, len(sub), NUM_ACTIONS), dtype=torch.float32)
        enc_v = torch.empty((n, len(sub)), dtype=torch.bool)
    # The per-cycle labels the buffer's index already holds are taken from it; only the rest is
    # read from the shards (every per-cycle field read costs one zarr call per 8-cycle chunk).
    indexed = ("situation", "segment_id", "drive_id", "filtered")
    per_cycle: dict[str, list[np.ndarray]] = {k: [] for k in ("demo_index", "optimal_index")}
    fields = ["features", "valid", "distance", *per_cycle]
    if sub is not None:
        fields.append("actions")
    chunks = range(0, n, READ_CHUNK)
    if progress:
        chunks = tqdm(chunks, desc=f"load {split}", unit="chunk", leave=False)
    for lo in chunks:
        hi = min(lo + READ_CHUNK, n)
        block = buf.read(positions[lo:hi], fields)
        v = block["valid"].astype(bool)
        f = block["features"]
        d = block["distance"]
        bad_f = ~np.isfinite(f).all(-1) & v
        bad_d = ~np.isfinite(d) & v
        for bad, what in ((bad_f, "features"), (bad_d, "distances")):
            if bad.any():
                k, pol = np.argwhere(bad)[0]
                at = int(positions[lo + k])
                raise ValueError(
                    f"load_cycles(): buffer {buf.root}, split {split!r}: non-finite {what} at a "
                    f"valid policy (cycle position {at}, drive {int(buf.index['drive_id'][at])}, "
                    f"segment {int(buf.index['segment_id'][at])}, t={time_s[lo + k]:.2f} s, "
                    f"policy {int(pol)}); rebuild the buffer"
                )
        f = np.where(v[..., None], f, 0.0).astype(np.float32)
        features[lo:hi] = torch.from_numpy(f)
        valid[lo:hi] = torch.from_numpy(v)
        distance[lo:hi] = torch.from_numpy(np.where(v, d, 0.0).astype(np.float32))
        if sub is not None and enc_f is not None and enc_a is not None and enc_v is not None:
            enc_f[lo:hi] = torch.from_numpy(np.ascontiguousarray(f[:, sub]))
            a = np.where(v[..., None], block["actions"], 0.0).astype(np.float32)
            enc_a[lo:hi] = torch.from_numpy(np.ascontiguousarray(a[:, sub]))
            enc_v[lo:hi] = torch.from_numpy(np.ascontiguousarray(v[:, sub]))
        for k in per_cycle:
            per_cycle[k].append(block[k])
    meta = {k: np.concatenate(v) for k, v in per_cycle.items()}
    meta.update({k: buf.index[k][positions] for k in indexed})
    demo = meta["demo_index"].astype(np.int64)
    has_demo = (demo >= 0) & ~meta["filtered"].astype(bool)
    demo_safe = np.where(has_demo, demo, 0)
    rows = np.arange(n)
    has_demo &= valid.numpy()[rows, demo_safe]
    if not has_demo.any():
        raise ValueError(
            f"load_cycles(): buffer {buf.root}, split {split!r} has {n} cycles but no valid "
            "demonstration (all filtered: the human is farther than filter_distance_m from every "
            "valid policy); build the buffer with more policies or drives"
        )
    drive = meta["drive_id"].astype(np.int64)
    return CycleData(
        features=features,
        valid=valid,
        distance=distance,
        demo_index=torch.from_numpy(demo_safe),
        target=torch.from_numpy(has_demo),
        situation=torch.from_numpy(meta["situation"].astype(np.int64)),
        segment_id=torch.from_numpy(meta["segment_id"].astype(np.int64)),
        drive_id=torch.from_numpy(drive),
        time_s=torch.from_numpy(time_s.astype(np.float64)),
        position=torch.from_numpy(positions.astype(np.int64)),
        baseline_optimal=torch.from_numpy(np.maximum(meta["optimal_index"], 0).astype(np.int64)),
        prev=torch.from_numpy(_prev_links(drive, time_s)),
        split=split,
        buffer=str(buf.root),
        enc_features=enc_f,
        enc_actions=enc_a,
        enc_valid=enc_v,
    )


def action_scale(data: CycleData) -> torch.Tensor:
    """Per-channel standard deviation of the actions over valid policies of the encoder subset
    (8,) float32 (1 where an action never varies)."""
    if data.enc_actions is None or data.enc_valid is None:
        raise ValueError("action_scale(): the data was loaded without the encoder subset")
    a = data.enc_actions[data.enc_valid]
    if a.shape[0] < 2:
        return torch.ones(NUM_ACTIONS)
    s = a.double().std(0).float()
    return torch.where(s > 1e-9, s, torch.ones_like(s))
