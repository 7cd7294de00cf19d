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
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from dse import _core
from dse.data.buffer import SPLITS, Buffer
from dse.irl.maths import NUM_ACTIONS, NUM_FEATURES

READ_CHUNK = 256  # cycles per Buffer.read call: bounds the transient memory of a load (P = 1024:
# 26 MB); smaller calls cost zarr overhead (64 cycles: 1.6 s for the demo train features, 256: 1.2)


SUBSET_RULES = ("stride", "stratified")  # the rules of subset_indices(), by name


def _digits(leaf: np.ndarray, branching: Sequence[int]) -> np.ndarray:
    """Mixed-radix digits (K, L) of leaf indices ``leaf`` (K,): digit k is the child index at
    tree level k (level 0 most significant), the policy tree's depth-first leaf order."""
    out = np.empty((len(leaf), len(branching)), dtype=np.int64)
    rest = leaf.copy()
    for k in range(len(branching) - 1, -1, -1):
        out[:, k] = rest % branching[k]
        rest //= branching[k]
    return out


def stratified_indices(policies: int, subset: int, branching: Sequence[int]) -> np.ndarray:
    """The stratified subset (K,) int64 of a tree with ``branching`` (b_0, ..., b_3) children a
    level (product ``policies``): the stride subset with the child index of every level it does
    not cover shifted, so that every child index of every level appears ``K / b_k`` times.

    The stride leaf ``i * (P / K)`` has digits ``d_k`` (child index at level k); a level is
    covered when its ``d_k`` takes all ``b_k`` values over the subset (at P = 1024 = 8*8*4*4,
    K = 256: levels 0-2; level 3 is always child 0). Covered levels keep ``d_k``; the others
    get ``d_k' = (d_k + d_0 + sum_{0<j<k} (k - j) d_j) mod b_k`` (stride digits). The shift is
    a function of the levels above, so the K leaves stay distinct and keep the stride subset's
    order (position i, not sorted). Level 0 is covered whenever K >= b_0 and b_0 >= b_k, so
    its weight 1 makes the shift uniform at every level; the weights (k - j) keep two uncovered
    levels from always taking equal child indices (P = 4096, K = 256: d_3' - d_2' = d_1 mod 8,
    every pair of children appears; P = 1024, K = 256: d_3' = d_0 + 2 d_1 + d_2 mod 4, every
    (level j, level 3) pair appears)."""
    b = [int(x) for x in branching]
    if int(np.prod(b)) != policies:
        raise ValueError(f"stratified_indices(): branching {b} does not multiply to {policies}")
    if subset < b[0]:
        raise ValueError(f"stratified_indices(): K={subset} must be >= b_0={b[0]}, got {b}")
    d = _digits(np.arange(subset, dtype=np.int64) * (policies // subset), b)
    out = d.copy()
    for k in range(1, len(b)):
        if len(np.unique(d[:, k])) == b[k]:
            continue  # covered: the stride subset already holds every child index here
        shift = d[:, 0] + sum((k - j) * d[:, j] for j in range(1, k))
        out[:, k] = (d[:, k] + shift) % b[k]
    leaf = np.zeros(subset, dtype=np.int64)
    for k in range(len(b)):
        leaf = leaf * b[k] + out[:, k]
    return leaf


def subset_indices(policies: int, subset: int, rule: str = "stride") -> np.ndarray:
    """The fixed, deterministic subset of the encoder's input (K,) int64 policy indices into a
    set of ``policies`` (sampler order = the policy tree's depth-first leaf order, the tree of
    ``PolicyTreeParams.branching_for(policies)``). Both counts are powers of two.

    ``rule`` "stride": every ``policies // subset``-th policy from policy 0: one leaf under each
    of ``subset`` equal blocks of sibling subtrees; the deepest levels the blocks do not reach
    are always child 0 (P = 1024, K = 256: the last control point's first child only).
    "stratified": :func:`stratified_indices`, every child index of every level."""
    if subset < 1 or policies < 1:
        raise ValueError(f"subset_indices(): counts must be positive, got {policies}, {subset}")
    if subset > policies:
        raise ValueError(
            f"subset_indices(): the encoder subset K={subset} exceeds the buffer's {policies} "
            f"policies per cycle; choose a subset <= {policies}"
        )
    if policies % subset:
        raise ValueError(f"subset_indices(): {policies} policies are not divisible by K={subset}")
    if rule == "stride":
        return np.arange(subset, dtype=np.int64) * (policies // subset)
    if rule == "stratified":
        branching = _core.PolicyTreeParams.branching_for(policies)
        return stratified_indices(policies, subset, branching)
    raise ValueError(f"subset_indices(): rule must be one of {list(SUBSET_RULES)}, got {rule!r}")


@dataclass
class CycleData:
    """Cycles of one split, in (drive, time) order. ``n`` cycles, ``P`` policies, ``K`` subset.

    features (n, P, 15) float32 raw PI features, zero at invalid policies;
    valid (n, P) bool; distance (n, P) float32 d(zeta, pi) in m, zero at invalid policies;
    demo_index (n,) int64 (0 where there is no demonstration); target (n,) bool;
    situation (the online label: every model input), segment_id, drive_id (n,) int64;
    situation_hindsight (n,) int64 the segment's label (the expert's truth on a course; read
    off the recorded future on imported drives: analysis only, never a model input);
    time_s (n,) float64; position (n,) int64 into the buffer's index; baseline_optimal (n,)
    int64, the buffered planner's optimal policy under the buffer's theta0; prev (n,) int64
    (-1: none);
    enc_features (n, K, 15), enc_actions (n, K, 8), enc_valid (n, K): the encoder's input
    subset of each cycle's own policy set, the policies ``enc_index`` (K,) int64 (its
    :func:`subset_indices`; all None unless requested).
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
    situation_hindsight: torch.Tensor | None = None
    enc_index: torch.Tensor | None = None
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


def _split_positions(
    buf: Buffer,
    split: str,
    situations: Sequence[int] | None,
    positions: np.ndarray | None = None,
) -> np.ndarray:
    """Buffer positions (n,) int64 of the cycles of ``split`` (filtered ones included, only
    ``situations`` if given), or of the given ``positions`` (then ``split`` only names them);
    raises ValueError for a bad split name or position, an empty buffer or an empty
    selection."""
    if len(buf) == 0:
        raise ValueError(f"load_cycles(): buffer {buf.root} is empty (no cycles)")
    if positions is not None:
        positions = np.unique(np.asarray(positions, dtype=np.int64))
        if len(positions) and (positions[0] < 0 or positions[-1] >= len(buf)):
            raise ValueError(
                f"load_cycles(): positions must be in [0, {len(buf)}), got "
                f"{int(positions[0])}..{int(positions[-1])}"
            )
        if situations is not None:
            positions = positions[np.isin(buf.index["situation"][positions], list(situations))]
    elif split not in SPLITS:
        raise ValueError(f"load_cycles(): split must be one of {sorted(SPLITS)}, got {split!r}")
    else:
        positions = buf.select(split, situations, include_filtered=True)
    if len(positions) == 0:
        raise ValueError(
            f"load_cycles(): buffer {buf.root} has no cycles in split {split!r}"
            + (f" for situations {list(situations)}" if situations is not None else "")
            + f" (it holds {len(buf)} cycles in all)"
        )
    return positions


def _check_finite(
    buf: Buffer,
    split: str,
    positions: np.ndarray,
    time_s: np.ndarray,
    lo: int,
    f: np.ndarray,
    d: np.ndarray,
    v: np.ndarray,
) -> None:
    """Raises ValueError naming the first cycle of the chunk starting at ``lo`` with non-finite
    features ``f`` (c, P, 15) or distances ``d`` (c, P) at a valid policy (``v`` (c, P) bool)."""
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


@dataclass
class _PolicyArrays:
    """The per-policy tensors :func:`load_cycles` fills chunk by chunk (shapes as in
    :class:`CycleData`; the ``enc_*`` ones None without an encoder subset ``sub`` (K,))."""

    features: torch.Tensor
    valid: torch.Tensor
    distance: torch.Tensor
    sub: np.ndarray | None = None
    enc_features: torch.Tensor | None = None
    enc_actions: torch.Tensor | None = None
    enc_valid: torch.Tensor | None = None

    @classmethod
    def empty(cls, n: int, num_policies: int, sub: np.ndarray | None) -> _PolicyArrays:
        """Uninitialised tensors for ``n`` cycles of ``num_policies`` policies."""
        out = cls(
            features=torch.empty((n, num_policies, NUM_FEATURES), dtype=torch.float32),
            valid=torch.empty((n, num_policies), dtype=torch.bool),
            distance=torch.empty((n, num_policies), dtype=torch.float32),
            sub=sub,
        )
        if sub is not None:
            out.enc_features = torch.empty((n, len(sub), NUM_FEATURES), dtype=torch.float32)
            out.enc_actions = torch.empty((n, len(sub), NUM_ACTIONS), dtype=torch.float32)
            out.enc_valid = torch.empty((n, len(sub)), dtype=torch.bool)
        return out

    def fill(
        self, lo: int, hi: int, f: np.ndarray, v: np.ndarray, d: np.ndarray, actions: Any
    ) -> None:
        """Stores cycles ``lo:hi`` (features ``f`` (c, P, 15), validity ``v`` (c, P), distances
        ``d`` (c, P) in m, ``actions`` (c, P, 8) when there is a subset), zero at invalid
        policies."""
        f = np.where(v[..., None], f, 0.0).astype(np.float32)
        self.features[lo:hi] = torch.from_numpy(f)
        self.valid[lo:hi] = torch.from_numpy(v)
        self.distance[lo:hi] = torch.from_numpy(np.where(v, d, 0.0).astype(np.float32))
        sub = self.sub
        enc_f, enc_a, enc_v = self.enc_features, self.enc_actions, self.enc_valid
        if sub is not None and enc_f is not None and enc_a is not None and enc_v is not None:
            enc_f[lo:hi] = torch.from_numpy(np.ascontiguousarray(f[:, sub]))
            a = np.where(v[..., None], actions, 0.0).astype(np.float32)
            enc_a[lo:hi] = torch.from_numpy(np.ascontiguousarray(a[:, sub]))
            enc_v[lo:hi] = torch.from_numpy(np.ascontiguousarray(v[:, sub]))


def _demonstration_targets(
    buf: Buffer,
    split: str,
    meta: dict[str, np.ndarray],
    valid: torch.Tensor,
    require_targets: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """The demonstration index of every cycle (n,) int64 (0 where there is none) and which
    cycles are targets (n,) bool: an unfiltered demonstration at a valid policy. Raises
    ValueError when there is none (unless not ``require_targets``)."""
    n = len(meta["demo_index"])
    demo = meta["demo_index"].astype(np.int64)
    has_demo = (demo >= 0) & ~meta["filtered"].astype(bool)
    demo_safe = np.where(has_demo, demo, 0)
    rows = np.arange(n)
    has_demo &= valid.numpy()[rows, demo_safe]
    if require_targets and not has_demo.any():
        raise no_demonstration_error(buf, split, n)
    return demo_safe, has_demo


def no_demonstration_error(buf: Buffer, split: str, n: int) -> ValueError:
    """The error for a selection ``split`` of ``n`` cycles of ``buf`` without any valid
    demonstration (in memory, or a whole streamed split: :mod:`dse.irl.stream`)."""
    return ValueError(
        f"load_cycles(): buffer {buf.root}, split {split!r} has {n} cycles but no valid "
        "demonstration (all filtered: the human is farther than filter_distance_m from every "
        "valid policy); build the buffer with more policies or drives"
    )


def load_cycles(
    buffer: str | Path | Buffer,
    split: str = "train",
    situations: Sequence[int] | None = None,
    subset: int | None = None,
    progress: bool = False,
    positions: np.ndarray | None = None,
    subset_rule: str = "stride",
    require_targets: bool = True,
) -> CycleData:
    """Loads a split of a buffer into memory (see :class:`CycleData`).

    ``subset``: K, also keep the encoder's input subset (:func:`subset_indices` by
    ``subset_rule``, "stride" or "stratified").
    ``positions``: load these buffer positions instead of a whole split (e.g. the fitted or
    validation cycles of :func:`dse.irl.validation.validation_split`); ``split`` then only
    names them (``CycleData.split``, messages), e.g. "fit" or "val".
    ``require_targets`` off: a selection without any valid demonstration is no error (a
    window of a streamed split, :mod:`dse.irl.stream`, which checks the whole split).
    Raises ValueError for an empty buffer or split, a split without any valid demonstration,
    or non-finite features / distances at valid policies (naming the cycle)."""
    buf = buffer if isinstance(buffer, Buffer) else Buffer(buffer)
    positions = _split_positions(buf, split, situations, positions)
    positions, time_s = _order(buf, positions)
    n, num_policies = len(positions), buf.policies
    sub = subset_indices(num_policies, subset, subset_rule) if subset is not None else None
    arrays = _PolicyArrays.empty(n, num_policies, sub)
    # The per-cycle labels the buffer's index already holds are taken from it; only the rest is
    # read from the shards (every per-cycle field read costs one zarr call per 8-cycle chunk).
    indexed = ("situation", "situation_hindsight", "segment_id", "drive_id", "filtered")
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
        _check_finite(buf, split, positions, time_s, lo, block["features"], block["distance"], v)
        arrays.fill(lo, hi, block["features"], v, block["distance"], block.get("actions"))
        for k in per_cycle:
            per_cycle[k].append(block[k])
    meta = {k: np.concatenate(v) for k, v in per_cycle.items()}
    meta.update({k: buf.index[k][positions] for k in indexed})
    demo_safe, has_demo = _demonstration_targets(buf, split, meta, arrays.valid, require_targets)
    drive = meta["drive_id"].astype(np.int64)
    return CycleData(
        features=arrays.features,
        valid=arrays.valid,
        distance=arrays.distance,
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
        enc_features=arrays.enc_features,
        enc_actions=arrays.enc_actions,
        enc_valid=arrays.enc_valid,
        situation_hindsight=torch.from_numpy(meta["situation_hindsight"].astype(np.int64)),
        enc_index=torch.from_numpy(sub) if sub is not None else None,
    )


def action_sums(
    data: CycleData, shift: torch.Tensor | None = None
) -> tuple[int, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Sums for :func:`action_scale_from_sums` over the valid policies of the encoder subset:
    (count, shift (8,), sum of a - shift, sum of (a - shift)^2), float64; ``shift`` (default: the
    first valid action) keeps the sums' difference well conditioned. Sums of several
    selections with the same shift add up."""
    if data.enc_actions is None or data.enc_valid is None:
        raise ValueError("action_scale(): the data was loaded without the encoder subset")
    a = data.enc_actions[data.enc_valid].double()
    if shift is None:
        shift = a[0] if len(a) else torch.zeros(NUM_ACTIONS, dtype=torch.float64)
    d = a - shift
    return len(a), shift, d.sum(0), (d * d).sum(0)


def action_scale_from_sums(count: int, s1: torch.Tensor, s2: torch.Tensor) -> torch.Tensor:
    """The (8,) float32 standard deviation (n - 1 in the denominator) from the sums of
    :func:`action_sums`; 1 where an action never varies or there are fewer than 2 actions."""
    if count < 2:
        return torch.ones(NUM_ACTIONS)
    var = ((s2 - s1 * s1 / count) / (count - 1)).clamp(min=0.0)
    s = var.sqrt().float()
    return torch.where(s > 1e-9, s, torch.ones_like(s))


def action_scale(data: CycleData) -> torch.Tensor:
    """Per-channel standard deviation of the actions over valid policies of the encoder subset
    (8,) float32 (1 where an action never varies)."""
    count, _, s1, s2 = action_sums(data)
    return action_scale_from_sums(count, s1, s2)
