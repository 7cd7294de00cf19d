"""A validation split carved from a buffer's train split at load time, by group, for model
selection that never looks at the test split.

Cycles of one group are correlated (consecutive cycles of one segment share the road and the
driver's intent), so the split holds out whole groups, never single cycles:

* a synthetic course buffer: whole **course segments** (``segment_id``, every drive's cycles
  of the segment together, as :func:`dse.sim.playback.segment_splits` holds out test segments),
  chosen per situation (the segment's ``situation_hindsight`` label, else the label most of
  its cycles carry);
* an imported multi-scenario buffer: whole **recording files** (the shards' ``group``
  attribute, e.g. ``us101/USA_US101-3_1_T-1``), chosen per location folder (the part of the
  group before the first ``/``);
* either, when the train split holds a single segment or file: whole **drives**.

Per stratum (situation or folder) with ``n >= 2`` groups, ``max(1, round(share * n))`` groups are
held out, drawn by a seeded permutation of the sorted group names; a stratum of one group stays
in the fitted set. When no stratum has two groups, the groups are drawn from all strata pooled.
The split needs no change to the buffer: it is a function of the buffer's index and shard
attributes, the share and the seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dse.data.buffer import Buffer

VALIDATION_SEED = 0  # the split's permutation seed: fixed, so runs of any seed share one split


@dataclass(frozen=True)
class ValidationSplit:
    """Buffer positions of the train split's cycles, parted into the fitted ones and the
    validation ones (filtered cycles included in both, like :func:`dse.irl.data.load_cycles`).

    fit, val (n_fit,), (n_val,) int64 ascending and disjoint; ``unit``: "segment", "file" or
    "drive"; ``groups``: the held-out group names; ``fit_groups``: the fitted ones; ``share``:
    the requested share of groups (the held-out share can be larger: at least one a stratum).
    """

    fit: np.ndarray
    val: np.ndarray
    unit: str
    groups: tuple[str, ...]
    fit_groups: tuple[str, ...]
    share: float

    def meta(self) -> dict[str, object]:
        """What a run records about the split (config.json, model.pt)."""
        return {
            "share": self.share,
            "unit": self.unit,
            "groups": list(self.groups),
            "fit_groups": len(self.fit_groups),
            "val_cycles": len(self.val),
            "fit_cycles": len(self.fit),
        }


def _shard_attr(buf: Buffer, positions: np.ndarray, key: str) -> np.ndarray:
    """The shard attribute ``key`` of every cycle at ``positions`` (n,) object (str)."""
    shard = buf.index["shard"][positions]
    names = {int(s): str(buf.shards[int(s)].attrs.get(key, "")) for s in np.unique(shard)}
    return np.array([names[int(s)] for s in shard], dtype=object)


def _majority(labels: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """Per cycle, the most frequent of ``labels`` (n,) among the cycles of its group ``keys``
    (n,) (ties: the smallest label): a group's one stratum even where labels vary inside it."""
    out = np.empty(len(keys), dtype=object)
    for k in np.unique(keys):
        m = keys == k
        values, counts = np.unique(labels[m], return_counts=True)
        out[m] = str(values[np.argmax(counts)])
    return out


def group_keys(buf: Buffer, positions: np.ndarray, unit: str) -> tuple[np.ndarray, np.ndarray]:
    """The group name and the stratum of every cycle at ``positions`` (n,), both (n,) object,
    for ``unit`` "segment" (stratum: situation), "file" (stratum: location folder) or "drive"
    (one stratum)."""
    idx = buf.index
    if unit == "segment":
        keys = np.array([f"segment {int(s)}" for s in idx["segment_id"][positions]], dtype=object)
        # The segment's own label where the buffer has one (schema 2: the course piece's, an
        # offline split may read it), else the online labels' majority.
        labels = idx.get("situation_hindsight", idx["situation"])
        return keys, _majority(labels[positions].astype(np.int64), keys)
    if unit == "file":
        keys = _shard_attr(buf, positions, "group")
        return keys, np.array([k.split("/", 1)[0] for k in keys], dtype=object)
    if unit == "drive":
        keys = np.array([f"drive {int(d)}" for d in idx["drive_id"][positions]], dtype=object)
        return keys, np.full(len(positions), "all", dtype=object)
    raise ValueError(f"group_keys(): unit must be segment, file or drive, got {unit!r}")


def _held_out_count(share: float, n: int, stratum: str, unit: str, field: str) -> int:
    """Groups held out of a stratum of ``n``: 0 below two, else ``max(1, round(share * n))``;
    raises ValueError when that leaves no fitted group."""
    if n < 2:
        return 0
    k = max(1, int(np.floor(share * n + 0.5)))
    if k >= n:
        raise ValueError(
            f"{field}={share} would hold out all {n} {unit}s of {stratum!r} in the train split "
            f"and leave none to fit; choose {field} < {(n - 0.5) / n:.3g}"
        )
    return k


def _draw(
    keys: np.ndarray, strata: np.ndarray, share: float, seed: int, unit: str, field: str
) -> list[str]:
    """The held-out group names: per stratum, or pooled when no stratum has two groups."""
    rng = np.random.default_rng(seed)
    per = {s: sorted(set(keys[strata == s])) for s in sorted(set(strata))}
    if all(len(g) < 2 for g in per.values()):
        per = {"all strata": sorted(set(keys))}
    out: list[str] = []
    for stratum, groups in per.items():
        k = _held_out_count(share, len(groups), stratum, unit, field)
        out += [groups[i] for i in sorted(rng.permutation(len(groups))[:k])]
    return out


def validation_split(
    buffer: Buffer,
    share: float,
    seed: int = VALIDATION_SEED,
    field: str = "share",
) -> ValidationSplit:
    """Parts the train split of ``buffer`` into fitted and validation cycles (module doc).

    ``share`` in (0, 1): the share of groups held out in each stratum. ``field`` names the
    option in error messages. Raises ValueError for a share outside (0, 1), a share that would
    leave a stratum without a fitted group, or a train split of a single segment / file and a
    single drive (nothing to hold out)."""
    if not (isinstance(share, (int, float)) and 0.0 < share < 1.0):
        raise ValueError(f"{field} must be in (0, 1) to carve a validation split, got {share!r}")
    positions = buffer.select("train", include_filtered=True)
    if len(positions) == 0:
        raise ValueError(f"{field}: buffer {buffer.root} has no cycles in split 'train'")
    units = ["file", "drive"] if buffer.multi_scenario else ["segment", "drive"]
    for unit in units:
        keys, strata = group_keys(buffer, positions, unit)
        if len(set(keys)) >= 2:
            break
    else:
        raise ValueError(
            f"{field}={share}: the train split of {buffer.root} is a single "
            f"{units[0]} of a single drive, so no group can be held out for validation; "
            f"use {field}=0 (fit all of it and keep the last epoch)"
        )
    held = set(_draw(keys, strata, float(share), seed, unit, field))
    is_val = np.isin(keys, list(held))
    return ValidationSplit(
        fit=positions[~is_val].astype(np.int64),
        val=positions[is_val].astype(np.int64),
        unit=unit,
        groups=tuple(sorted(held)),
        fit_groups=tuple(sorted(set(keys[~is_val]))),
        share=float(share),
    )
