"""How much could a reward that picks theta per cycle gain over one fixed theta? (issue 12)

For every cycle with a demonstration, the planner's choice pi* = argmax -theta . f is taken under
the direct-search theta and under ``--candidates`` random thetas around it (log-normal, spread
``--spread`` in natural log per feature, seeded). Three figures per situation, moving and
standing apart, with counts:

- ``fixed``: the direct-search theta (the best single theta on the buffer's train split);
- ``oracle``: the best candidate of each cycle chosen with the cycle's own demonstration, the
  headroom a per-cycle theta has within that candidate family (no model can read this: it is
  the answer);
- ``past``: the candidate that best explained the latest ``--past`` cycles of the same drive
  whose recorded future ended by the cycle's time (online evidence from the observed past
  motion), the fixed theta where no such cycle exists; ``with past`` is the share of cycles
  that have one;
- ``floor``: the closest valid policy.

Usage: python benchmarks/theta_headroom.py BUFFER DIRECT_SEARCH_RUN [--split train]
           [--candidates 500] [--spread 0.5 1 2] [--past 3] [--out runs/theta_headroom]
Not a test. The split defaults to ``train`` (never choose anything on the held-out files with
this); writes OUT/theta_headroom.{json,md,png} and the resolved configuration OUT/config.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import numpy as np
import torch
from tqdm import tqdm

from dse.data.buffer import SITUATIONS, Buffer
from dse.eval.baselines import standing_cycles
from dse.irl.data import CycleData, load_cycles
from dse.irl.direct_search import load_direct_search, optimal_distances
from dse.util.config import write_config
from dse.viz import plot_grouped_bars

CHUNK = 32  # cycles per pass: CHUNK x candidates x P logits in memory


def candidate_distances(data: CycleData, thetas: torch.Tensor) -> torch.Tensor:
    """d(zeta, pi*) (n, M) of every cycle under each of the candidate thetas (M, 15); NaN at
    cycles without a demonstration."""
    every = torch.arange(len(data))
    out = torch.empty(len(data), len(thetas))
    for lo in tqdm(range(0, len(data), CHUNK), desc="candidates", unit="chunk", leave=False):
        out[lo : lo + CHUNK] = optimal_distances(thetas, data, every[lo : lo + CHUNK], CHUNK)
    out[~data.target] = float("nan")
    return out


def past_choice(
    data: CycleData, dist: torch.Tensor, horizon_s: float, past: int
) -> tuple[np.ndarray, np.ndarray]:
    """The candidate index (n,) each cycle gets from the ``past`` latest cycles of its drive
    whose horizon ended by its time (0, the fixed theta, where there is none), and which
    cycles have such a past (n,) bool."""
    drive, t = data.drive_id.numpy(), data.time_s.numpy()
    pick = np.zeros(len(data), dtype=np.int64)
    has_past = np.zeros(len(data), dtype=bool)
    by_drive = {d: np.nonzero(drive == d)[0] for d in np.unique(drive)}
    for k in range(len(data)):
        same = by_drive[drive[k]]
        earlier = same[t[same] + horizon_s <= t[k] + 1e-6]
        earlier = earlier[np.argsort(t[earlier])][-past:]
        rows = dist[earlier]
        rows = rows[torch.isfinite(rows[:, 0])] if len(earlier) else rows
        if len(rows):
            pick[k] = int(rows.mean(0).argmin())
            has_past[k] = True
    return pick, has_past


def _groups(data: CycleData, standing: np.ndarray) -> list[tuple[str, np.ndarray]]:
    target = data.target.numpy()
    sit = data.situation.numpy()
    groups = []
    for s, name in sorted(SITUATIONS.items()):
        for motion, mask in (("moving", ~standing), ("standing", standing)):
            sel = target & (sit == s) & mask
            if sel.any():
                groups.append((f"{s} {name}, {motion}", sel))
    groups.append(("all, moving", target & ~standing))
    groups.append(("all, standing", target & standing))
    return groups


def headroom(
    buf: Buffer, data: CycleData, theta: torch.Tensor, spreads: list[float], m: int, past: int
) -> list[dict[str, Any]]:
    """The table rows (see the module docstring)."""
    if not spreads:
        raise ValueError("headroom(): give at least one spread")
    standing = standing_cycles(buf, data.position.numpy())
    horizon = float(buf.manifest["playback"]["horizon_s"])
    # The closest valid policy, as dse.eval.baselines' floor.
    floor = torch.where(data.valid, data.distance, torch.inf).min(1).values.numpy()
    gen = torch.Generator().manual_seed(0)
    per_spread = {}
    for spread in tqdm(spreads, desc="spreads", unit="spread"):
        noise = torch.exp(spread * torch.randn((m, 15), generator=gen))
        dist = candidate_distances(data, torch.cat([theta[None], theta * noise]))
        pick, has_past = past_choice(data, dist, horizon, past)
        chosen = dist[torch.arange(len(data)), torch.from_numpy(pick)].numpy()
        per_spread[spread] = (dist.nan_to_num(np.inf).min(1).values.numpy(), chosen, has_past)
    fixed = dist[:, 0].numpy()  # candidate 0 is the direct-search theta in every spread
    rows = []
    for name, sel in _groups(data, standing):
        row: dict[str, Any] = {"group": name, "cycles": int(sel.sum())}
        row["fixed"] = float(fixed[sel].mean())
        for spread, (oracle, chosen, has_past) in per_spread.items():
            row[f"oracle_{spread:g}"] = float(oracle[sel].mean())
            row[f"past_{spread:g}"] = float(chosen[sel].mean())
            row[f"with_past_{spread:g}"] = float(has_past[sel].mean())
        row["floor"] = float(floor[sel].mean())
        rows.append(row)
    return rows


def _markdown(rows: list[dict[str, Any]], spreads: list[float]) -> str:
    head = ["group", "cycles", "fixed (direct search)"]
    for s in spreads:
        head += [f"oracle, spread {s:g}", f"past, spread {s:g}", f"with past {s:g}"]
    head.append("floor")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["group"], str(r["cycles"]), f"{r['fixed']:.3f}"]
        for s in spreads:
            cells += [f"{r[f'oracle_{s:g}']:.3f}", f"{r[f'past_{s:g}']:.3f}"]
            cells.append(f"{100 * r[f'with_past_{s:g}']:.0f} %")
        cells.append(f"{r['floor']:.3f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _plot(rows: list[dict[str, Any]], spreads: list[float], path: Path) -> None:
    moving = [r for r in rows if r["group"].endswith("moving")]
    keys = ["fixed", *[f"oracle_{s:g}" for s in spreads], *[f"past_{s:g}" for s in spreads]]
    keys.append("floor")
    values = {k.replace("_", ", spread "): [r[k] for r in moving] for k in keys}
    labels = [r["group"].replace(", ", "\n") + f" ({r['cycles']})" for r in moving]
    title = "Moving cycles: one fixed θ, a per-cycle oracle θ, θ from the past, the floor"
    plot_grouped_bars(values, labels, path, "mean d(ζ, π*) (m)", title, (10.0, 5.5), 4)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("buffer", type=Path)
    parser.add_argument("direct_search_run", type=Path)
    parser.add_argument("--split", default="train", choices=["train", "test"])
    parser.add_argument("--candidates", type=int, default=500)
    parser.add_argument("--spread", type=float, nargs="+", default=[0.5, 1.0, 2.0])
    parser.add_argument("--past", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("runs/theta_headroom"))
    args = parser.parse_args()
    if args.candidates < 1 or args.past < 1 or any(s <= 0 for s in args.spread):
        parser.error("--candidates and --past must be >= 1 and every --spread > 0")
    torch.set_num_threads(args.threads)
    write_config(vars(args), args.out)
    buf = Buffer(args.buffer)
    theta = torch.tensor(load_direct_search(args.direct_search_run).theta)
    data = load_cycles(buf, args.split, progress=True)
    rows = headroom(buf, data, theta, args.spread, args.candidates, args.past)
    table = _markdown(rows, args.spread)
    (args.out / "theta_headroom.md").write_text(table)
    (args.out / "theta_headroom.json").write_text(json.dumps(rows, indent=1))
    _plot(rows, args.spread, args.out / "theta_headroom.png")
    print(table)
    print(f"wrote {args.out}/theta_headroom.{{md,json,png}} and config.json")


if __name__ == "__main__":
    main()
