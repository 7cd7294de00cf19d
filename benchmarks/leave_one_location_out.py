"""Leave-one-location-out on a buffer of imported NGSIM drives (issue 12): train on two of
Lankershim, Peachtree and US-101, test on the third, whatever the buffer's own file split.

Per fold: the drives of the two training locations are the fitted cycles but for a validation
fifth of their recording files (seeded draw); the kept epoch of each learned method is the one
with the lowest mean d(zeta, pi*) over the validation files' moving cycles (epoch 0 included),
never the held-out location. Baselines on the same held-out cycles: the buffer's theta0 and the
direct-search theta fitted on the fitted cycles. The models are trained in memory with the
training loop of ``dse train`` (:func:`dse.irl.epochs.run_epoch`, the methods' default learning
rates, Adam / AdamW for the encoders), nothing is written but the results.

Usage: python benchmarks/leave_one_location_out.py BUFFER [--methods piirl pidirl-set]
           [--seeds 0 1] [--epochs 8] [--out runs/lolo]
A method may carry TrainConfig options of its own, ``METHOD:FIELD=VALUE[,FIELD=VALUE]`` (for
example ``pilirl:split_epoch=0``, the paper's random start); the column is named as given.
Not a test. Writes OUT/lolo.{json,md,png} and the resolved configuration OUT/config.json;
prints the table of moving cycles per situation, with counts.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import numpy as np
import torch
from tqdm import tqdm

from dse.data.buffer import SITUATIONS, Buffer
from dse.eval.baselines import standing_cycles
from dse.irl.base import RewardModel, score_cycles
from dse.irl.data import CycleData, action_scale, load_cycles
from dse.irl.direct_search import DirectSearchConfig, direct_search, theta0_of
from dse.irl.epochs import make_optimizer, run_epoch
from dse.irl.maths import FeatureScale
from dse.irl.train_config import TrainConfig, build_model
from dse.util.config import write_config
from dse.viz import plot_grouped_bars

#: The NGSIM location of a recording file, by its name (CommonRoad benchmark ids).
LOCATIONS = {"USA_Lanker": "lankershim", "USA_Peach": "peachtree", "USA_US101": "us101"}
VALIDATION_SHARE = 0.2


def location_of(group: str) -> str:
    """The location of a buffer drive group ``folder/file`` (ValueError for another one)."""
    name = group.rsplit("/", 1)[-1]
    for prefix, location in LOCATIONS.items():
        if name.startswith(prefix):
            return location
    raise ValueError(
        f"leave_one_location_out: drive group {group!r} is from none of the NGSIM locations "
        f"{sorted(LOCATIONS.values())} (file names starting {sorted(LOCATIONS)})"
    )


def _cycle_groups(buf: Buffer) -> tuple[np.ndarray, np.ndarray]:
    """The location and the recording file (n,) of every buffered cycle."""
    by_drive = {sc["drive_id"]: sc["group"] for sc in buf.manifest["scenarios"]}
    groups = np.array([by_drive[int(d)] for d in buf.index["drive_id"]])
    return np.array([location_of(g) for g in groups]), groups


def _scores(theta: torch.Tensor, data: CycleData, moving: torch.Tensor) -> dict[str, Any]:
    """Mean d(zeta, pi*) over the moving cycles, pooled and per situation, with counts."""
    theta = theta.expand(len(data), -1) if theta.ndim == 1 else theta
    d = score_cycles(theta, data)["optimal_distance"]
    row: dict[str, Any] = {"all moving": (float(d[moving].mean()), int(moving.sum()))}
    for s, name in sorted(SITUATIONS.items()):
        sel = moving & (data.situation == s)
        if sel.any():
            row[f"{s} {name}"] = (float(d[sel].mean()), int(sel.sum()))
    return row


def _fit(
    config: TrainConfig, fit: CycleData, val: CycleData, moving_val: torch.Tensor
) -> tuple[RewardModel, int]:
    """The model of ``config`` at its best validation epoch, and that epoch."""
    c = config.resolved()
    scale = FeatureScale.from_features(fit.features, fit.valid)
    model = build_model(c, scale, action_scale(fit) if c.deep else None, fit.policies)
    optimizer = make_optimizer(model, float(c.lr or 0.0), decoupled=c.deep)
    best: tuple[float, int, dict[str, torch.Tensor]] | None = None
    for epoch in range(c.epochs + 1):
        if epoch:
            run_epoch(model, optimizer, fit, c.batch_size, c.seed * 100_003 + epoch)
        model.eval()
        value = _scores(model.score(val)["theta_raw"], val, moving_val)["all moving"][0]
        if best is None or value < best[0]:
            state = {k: v.clone() for k, v in model.state_dict().items()}
            best = (value, epoch, state)
    assert best is not None
    model.load_state_dict(best[2])
    return model, best[1]


def fold(
    buf: Buffer,
    groups: tuple[np.ndarray, np.ndarray],
    held_out: str,
    methods: list[str],
    seeds: list[int],
    epochs: int,
) -> dict[str, Any]:
    """One fold: every column's scores on the moving cycles of ``held_out``; ``groups`` the
    location and recording file of every cycle (:func:`_cycle_groups`)."""
    location, group = groups
    pos = np.arange(len(location))
    train_pos, test_pos = pos[location != held_out], pos[location == held_out]
    files = np.unique(group[train_pos])
    rng = np.random.default_rng(0)
    val_files = rng.choice(files, max(1, round(VALIDATION_SHARE * len(files))), replace=False)
    is_val = np.isin(group[train_pos], val_files)
    kw: dict[str, Any] = {"subset": 256, "subset_rule": "stride"}
    fit = load_cycles(buf, "fit", positions=train_pos[~is_val], **kw)
    val = load_cycles(buf, "val", positions=train_pos[is_val], **kw)
    test = load_cycles(buf, "test", positions=test_pos, **kw)
    moving = {
        name: ~torch.from_numpy(standing_cycles(buf, d.position.numpy())) & d.target
        for name, d in (("val", val), ("test", test))
    }
    out: dict[str, Any] = {"cycles": {"fit": len(fit), "val": len(val), "test": len(test)}}
    out["theta0"] = _scores(torch.from_numpy(theta0_of(buf)).float(), test, moving["test"])
    ds, _ = direct_search(fit, theta0_of(buf), DirectSearchConfig(progress=False))
    out["direct-search"] = _scores(torch.tensor(ds.theta), test, moving["test"])
    for method in methods:
        for seed in seeds:
            config = method_config(method, epochs, seed)
            model, epoch = _fit(config, fit, val, moving["val"])
            scores = _scores(model.score(test)["theta_raw"], test, moving["test"])
            out[f"{method} seed {seed}"] = {**scores, "epoch": epoch}
    return out


def method_config(spec: str, epochs: int, seed: int) -> TrainConfig:
    """The TrainConfig of a ``--methods`` entry ``METHOD[:FIELD=VALUE,...]`` (values as JSON,
    else strings); ValueError naming the entry for a malformed one."""
    method, _, options = spec.partition(":")
    kw: dict[str, Any] = {}
    for item in filter(None, options.split(",")):
        key, eq, raw = item.partition("=")
        if not eq or not key:
            raise ValueError(f"--methods {spec!r}: expected METHOD:FIELD=VALUE, got {item!r}")
        try:
            kw[key] = json.loads(raw)
        except json.JSONDecodeError:
            kw[key] = raw
    try:
        return TrainConfig(method=method, epochs=epochs, seed=seed, progress=False, **kw)
    except TypeError as err:
        raise ValueError(f"--methods {spec!r}: {err}") from None


def _markdown(results: dict[str, dict[str, Any]]) -> str:
    columns = [k for k in next(iter(results.values())) if k != "cycles"]
    lines = [
        "| held out | moving cycles | count | " + " | ".join(columns) + " |",
        "|" + "---|" * (len(columns) + 3),
    ]
    for held_out, res in results.items():
        for group, (_, count) in res["theta0"].items():
            cells = [f"{res[c][group][0]:.3f}" if group in res[c] else "-" for c in columns]
            lines.append(f"| {held_out} | {group} | {count} | " + " | ".join(cells) + " |")
    epochs = {h: {c: r[c]["epoch"] for c in columns if "epoch" in r[c]} for h, r in results.items()}
    return "\n".join(lines) + f"\n\nKept epochs (validation files): {json.dumps(epochs)}\n"


def _plot(results: dict[str, dict[str, Any]], path: Path) -> None:
    columns = [k for k in next(iter(results.values())) if k != "cycles"]
    values = {c: [r[c]["all moving"][0] for r in results.values()] for c in columns}
    labels = [f"{h}\n({r['theta0']['all moving'][1]} moving)" for h, r in results.items()]
    title = "Leave one location out: trained on the other two locations"
    plot_grouped_bars(values, labels, path, "mean d(ζ, π*) (m), moving cycles", title,
                      legend_below=3)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("buffer", type=Path)
    parser.add_argument("--methods", nargs="+", default=["piirl", "pidirl-set"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--epochs", type=int, default=8)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("runs/lolo"))
    args = parser.parse_args()
    for method in args.methods:
        method_config(method, args.epochs, 0)  # refuses an unknown method or option by name
    torch.set_num_threads(args.threads)
    write_config(vars(args), args.out)
    buf = Buffer(args.buffer)
    groups = _cycle_groups(buf)
    results: dict[str, dict[str, Any]] = {}
    for held_out in tqdm(sorted(set(LOCATIONS.values())), desc="folds", unit="fold"):
        start = time.perf_counter()
        results[held_out] = fold(buf, groups, held_out, args.methods, args.seeds, args.epochs)
        results[held_out]["seconds"] = round(time.perf_counter() - start, 1)
    scores = {h: {k: v for k, v in r.items() if k != "seconds"} for h, r in results.items()}
    table = _markdown(scores)
    (args.out / "lolo.md").write_text(table)
    (args.out / "lolo.json").write_text(json.dumps(results, indent=1))
    _plot(scores, args.out / "lolo.png")
    print(table)
    print(f"wrote {args.out}/lolo.{{md,json,png}} and config.json")


if __name__ == "__main__":
    main()
