"""The export check: the weights an exported reward model gives consecutive cycles from the file
alone (the online semantics of docs/reward-models.md, :func:`online_theta`) must equal the trained
model's own (:func:`verify_export`), on cycles of the training buffer or synthetic ones."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dse import _core
from dse.data.buffer import SPLITS, Buffer, BufferError
from dse.irl.base import RewardModel
from dse.irl.data import CycleData
from dse.irl.maths import NUM_ACTIONS, NUM_FEATURES
from dse.irl.pidirl import PIDIRL
from dse.irl.piirl import NUM_SITUATIONS

__all__ = [
    "contiguous_cycles",
    "online_theta",
    "synthetic_data",
    "verification_data",
    "verify_export",
]


def online_theta(
    module: Any,
    meta: dict[str, Any],
    features: np.ndarray,
    actions: np.ndarray,
    valid: np.ndarray,
    situation: np.ndarray,
    path: str | Path | None = None,
) -> np.ndarray:
    """The raw weights (n, 15) an exported model gives each of ``n`` consecutive cycles of one
    drive (docs/reward-models.md, "Online semantics"): ``features`` (n, P, 15), ``actions``
    (n, P, 8), ``valid`` (n, P) bool, ``situation`` (n,) the label of each cycle.

    JSON models (linear, per situation, PILIRL mixture) run in the C++ core through the
    bindings (``OnlineReward`` over the model file ``path``, :func:`dse.replay_online`): the
    online recursion has one home, the one ``dse-plan`` drives with. An encoder runs its
    TorchScript ``module`` here (libtorch is not in the extension) with the history mean of
    ``dse-plan``."""
    kind = meta["model"]
    if kind in ("linear", "situation", "mixture"):
        if path is None:
            raise ValueError(f"online_theta(): a {kind} model needs its file (path)")
        replay = _core.replay_online(
            _core.OnlineReward(str(path)),
            np.ascontiguousarray(features, dtype=np.float32),
            np.ascontiguousarray(actions, dtype=np.float32),
            np.ascontiguousarray(valid, dtype=bool),
            np.ascontiguousarray(situation, dtype=np.int32),
        )
        return np.asarray(replay["theta"], dtype=np.float64)
    if kind == "encoder":
        n, num_policies = valid.shape
        enc = meta["encoder"]
        sub = np.arange(int(enc["subset"])) * (num_policies // int(enc["subset"]))
        with torch.no_grad():
            preds = module(
                torch.from_numpy(np.ascontiguousarray(features[:, sub], dtype=np.float32)),
                torch.from_numpy(np.ascontiguousarray(actions[:, sub], dtype=np.float32)),
                torch.from_numpy(np.ascontiguousarray(valid[:, sub], dtype=bool)),
            ).double()
        preds_np = preds.numpy()
        h = int(enc["history"])
        out = np.empty((n, NUM_FEATURES))
        out[0] = preds_np[0]  # the first cycle is re-valued with its own prediction
        for k in range(1, n):
            out[k] = preds_np[max(0, k - h) : k].mean(axis=0)
        return out
    raise ValueError(f"online_theta(): unknown model {kind!r}")


def contiguous_cycles(data: CycleData, start: int, count: int) -> CycleData:
    """Cycles ``start .. start + count - 1`` of ``data`` as a drive of their own: ``prev`` links
    each to the one before, the first has none (what a closed loop starting there sees)."""
    idx = torch.arange(start, start + count)
    if start < 0 or start + count > len(data) or count < 1:
        raise ValueError(f"contiguous_cycles(): [{start}, {start + count}) is outside the data")
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(data):
        value = getattr(data, f.name)
        per_cycle = f.name != "enc_index"  # (K,): the subset's policies, not one per cycle
        if (
            per_cycle
            and isinstance(value, torch.Tensor)
            and value.dim() > 0
            and value.shape[0] == len(data)
        ):
            value = value[idx].clone()
        fields[f.name] = value
    fields["prev"] = torch.arange(-1, count - 1)
    fields["extras"] = {}
    return CycleData(**fields)


def _full_actions(data: CycleData, model: RewardModel) -> np.ndarray:
    """(n, P, 8) actions where the encoder reads them (its subset), zero elsewhere: the
    buffer split in memory keeps only the subset's actions."""
    n, num_policies = len(data), data.policies
    actions = np.zeros((n, num_policies, NUM_ACTIONS), dtype=np.float32)
    if isinstance(model, PIDIRL) and data.enc_actions is not None:
        actions[:, model.input_indices(num_policies)] = data.enc_actions.numpy()
    return actions


def verify_export(
    module: Any,
    meta: dict[str, Any],
    model: RewardModel,
    data: CycleData,
    rtol: float,
    path: str | Path | None = None,
) -> float:
    """Runs ``data`` (consecutive cycles, one drive) through the exported ``module`` / ``meta``
    and through ``model``; raises ValueError unless they agree to ``rtol``. Returns the largest
    relative difference."""
    expected = model.score(data)["theta_raw"].double().numpy()
    got = online_theta(
        module,
        meta,
        data.features.numpy(),
        _full_actions(data, model),
        data.valid.numpy(),
        data.situation.numpy(),
        path,
    )
    if got.shape != expected.shape:
        raise ValueError(f"export check: shape {got.shape} != the model's {expected.shape}")
    rel = np.abs(got - expected) / np.maximum(np.abs(expected), 1e-30)
    worst = float(rel.max())
    if not np.isfinite(got).all() or worst > rtol:
        k, i = np.unravel_index(int(np.nanargmax(rel)), rel.shape)
        raise ValueError(
            f"export check: the exported {meta['model']} model gives theta[{k}][{i}] = "
            f"{got[k, i]:.9g}, the trained model {expected[k, i]:.9g} (relative difference "
            f"{worst:.3g} > {rtol:g})"
        )
    return worst


def verification_data(model: RewardModel, buffer: str, cycles: int) -> CycleData | None:
    """Up to ``cycles`` consecutive cycles of one drive segment of the training buffer (a test
    segment if there is one), read directly (not the whole split); None if the buffer is gone."""

    try:
        buf = Buffer(buffer)
    except (BufferError, FileNotFoundError):
        return None
    if len(buf) == 0:
        return None
    idx = buf.index
    test = np.flatnonzero(idx["split"] == SPLITS["test"])
    first = int(test[0]) if len(test) else 0
    same = np.flatnonzero(idx["shard"] == idx["shard"][first])
    fields = ["features", "valid", "actions", "situation", "time_s", "segment_id", "drive_id"]
    block = buf.read(same, ["time_s"])
    positions = same[np.argsort(block["time_s"], kind="stable")][:cycles]
    block = buf.read(positions, fields)
    valid = torch.from_numpy(block["valid"].astype(bool))
    features = torch.from_numpy(
        np.where(block["valid"][..., None], block["features"], 0.0).astype(np.float32)
    )
    actions = torch.from_numpy(
        np.where(block["valid"][..., None], block["actions"], 0.0).astype(np.float32)
    )
    if not torch.isfinite(features).all():
        raise ValueError(f"export check: buffer {buffer} holds non-finite features")
    n = len(positions)
    enc_f = enc_a = enc_v = None
    sub = None
    if isinstance(model, PIDIRL):
        sub = torch.from_numpy(model.input_indices(buf.policies))
        enc_f, enc_a = features[:, sub].contiguous(), actions[:, sub].contiguous()
        enc_v = valid[:, sub].contiguous()
    zeros = torch.zeros(n, dtype=torch.int64)
    return CycleData(
        features=features,
        valid=valid,
        distance=torch.zeros(features.shape[:2]),
        demo_index=zeros,
        target=torch.ones(n, dtype=torch.bool),
        situation=torch.from_numpy(block["situation"].astype(np.int64)),
        segment_id=torch.from_numpy(block["segment_id"].astype(np.int64)),
        drive_id=torch.from_numpy(block["drive_id"].astype(np.int64)),
        time_s=torch.from_numpy(block["time_s"].astype(np.float64)),
        position=torch.from_numpy(positions.astype(np.int64)),
        baseline_optimal=zeros,
        prev=torch.arange(-1, n - 1),
        split="test" if len(test) else "train",
        buffer=str(buf.root),
        enc_features=enc_f,
        enc_actions=enc_a,
        enc_valid=enc_v,
        enc_index=sub,
    )


def synthetic_data(model: RewardModel, cycles: int, policies: int) -> CycleData:
    """Random cycles at the model's feature scale (the check when the buffer is gone)."""
    gen = torch.Generator().manual_seed(0)
    n, p = cycles, policies
    features = torch.rand((n, p, NUM_FEATURES), generator=gen) * 3.0 * model.feature_scale
    valid = torch.rand((n, p), generator=gen) > 0.2
    valid[:, 0] = True
    features = torch.where(valid.unsqueeze(-1), features, torch.zeros_like(features))
    ints = torch.zeros(n, dtype=torch.int64)
    enc_f = enc_a = enc_v = None
    sub = None
    if isinstance(model, PIDIRL):
        sub = torch.from_numpy(model.input_indices(p))
        enc_f, enc_v = features[:, sub].clone(), valid[:, sub].clone()
        enc_a = torch.randn((n, model.subset, NUM_ACTIONS), generator=gen) * model.action_scale
    return CycleData(
        features=features,
        valid=valid,
        distance=torch.zeros((n, p)),
        demo_index=ints,
        target=torch.ones(n, dtype=torch.bool),
        situation=torch.arange(n) % NUM_SITUATIONS + 1,
        segment_id=ints,
        drive_id=ints,
        time_s=torch.arange(n, dtype=torch.float64) * 0.1,
        position=torch.arange(n),
        baseline_optimal=ints,
        prev=torch.arange(-1, n - 1),
        split="synthetic",
        buffer="",
        enc_features=enc_f,
        enc_actions=enc_a,
        enc_valid=enc_v,
        enc_index=sub,
    )
