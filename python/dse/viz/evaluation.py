"""Pictures of evaluation results: ED over epochs, histograms of the optimal policy's distance to
the human per situation (the paper's Fig. 4), per-segment bars and the weights per cycle (the
paper's Fig. 3h-k).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from dse.data.buffer import SITUATIONS
from dse.viz.style import METHOD_COLORS

__all__ = [
    "NUM_BINS",
    "PAPER_BIN_M",
    "bin_edges",
    "plot_ed_curves",
    "plot_grouped_bars",
    "plot_histograms",
    "plot_segment_bars",
    "plot_weights_per_cycle",
]


PAPER_BIN_M = 0.0025  # the paper's histogram: 200 bins of 0.0025


NUM_BINS = 200


def bin_edges(values: np.ndarray) -> tuple[np.ndarray, float]:
    """200 bins of 0.0025 m (the paper) when 99 % of the values fit in 0.5 m; otherwise 200
    bins of the smallest 1-2-5 width that holds 99 % of them. Returns (edges, width)."""
    q = float(np.quantile(values, 0.99)) if len(values) else 0.0
    width = PAPER_BIN_M
    if q > NUM_BINS * PAPER_BIN_M:
        raw = q / NUM_BINS
        exp = 10.0 ** math.floor(math.log10(raw))
        width = next(m * exp for m in (1.0, 2.0, 5.0, 10.0) if m * exp >= raw)
    return np.arange(NUM_BINS + 1) * width, width


def plot_ed_curves(
    runs: dict[str, Path],
    path: Path,
    title: str = "ED over epochs (solid: test, dashed: train)",
    legend_size: float | None = None,
) -> None:
    """Train (dashed) and test (solid) ED per epoch of every run, from its metrics.json."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, run in runs.items():
        rows = json.loads((run / "metrics.json").read_text())
        ep = [r["epoch"] for r in rows]
        c = METHOD_COLORS.get(name)
        ax.plot(ep, [r["train_ed"] for r in rows], "--", color=c, alpha=0.7)
        if "test_ed" in rows[0]:
            ax.plot(ep, [r["test_ed"] for r in rows], "-", color=c, label=name)
    ax.set_xlabel("epoch")
    ax.set_ylabel("expected distance ED (m)")
    ax.set_title(title)
    ax.legend(fontsize=legend_size)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_histograms(
    evals: dict[str, dict[str, Any]],
    situations: Sequence[int],
    path: Path,
    names: dict[int, str] = SITUATIONS,
) -> float:
    """Histograms of d(zeta, pi*) per situation (one panel each) for every method, with their
    Gaussian fits; returns the bin width."""
    allv = np.concatenate([e["arrays"]["optimal_distance"] for e in evals.values()])
    edges, width = bin_edges(allv)
    fig, axes = plt.subplots(
        1, len(situations), figsize=(4.2 * len(situations), 3.6), squeeze=False
    )
    for ax, sit in zip(axes[0], situations, strict=True):
        for name, ev in evals.items():
            c = ev["arrays"]
            x = c["optimal_distance"][c["situation"] == sit]
            if len(x) == 0:
                continue
            color = METHOD_COLORS.get(name)
            ax.hist(x, bins=edges, histtype="step", color=color, alpha=0.5, lw=0.7)
            mu, sd = float(x.mean()), float(x.std())
            if sd > 0:
                g = np.linspace(edges[0], edges[-1], 400)
                pdf = np.exp(-0.5 * ((g - mu) / sd) ** 2) / (sd * math.sqrt(2 * math.pi))
                ax.plot(g, pdf * len(x) * width, color=color, label=f"{name} μ={mu:.2f}")
        ax.set_title(f"situation {sit}: {names.get(sit, '')}", fontsize=9)
        ax.set_xlabel("d(ζ, π*) (m)")
        ax.legend(fontsize=6)
    axes[0][0].set_ylabel("cycles")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return width


def plot_grouped_bars(
    values: Mapping[str, Sequence[float]],
    groups: Sequence[str],
    path: Path,
    ylabel: str,
    title: str,
    figsize: tuple[float, float] = (9.0, 4.5),
    legend_below: int = 0,
) -> None:
    """One bar per series of ``values`` (label -> one value per group, NaN: no bar) in each of
    the ``groups`` (x tick labels); a method's series in its :data:`METHOD_COLORS` colour.
    ``legend_below``: the legend in that many columns under the axes (0: inside them)."""
    fig, ax = plt.subplots(figsize=figsize)
    w = 0.8 / max(len(values), 1)
    x = np.arange(len(groups))
    for k, (name, y) in enumerate(values.items()):
        ax.bar(x + k * w, list(y), w, label=name, color=METHOD_COLORS.get(name))
    ax.set_xticks(x + 0.4 - w / 2, list(groups), fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if legend_below:
        ax.legend(fontsize=8, ncol=legend_below, loc="upper center", bbox_to_anchor=(0.5, -0.18))
    else:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_segment_bars(evals: dict[str, dict[str, Any]], path: Path) -> None:
    segs = sorted({int(s) for e in evals.values() for s in e["per_segment"]})
    values = {
        name: [
            ev["per_segment"].get(str(s), {}).get("optimal_distance", {}).get("mean", np.nan)
            for s in segs
        ]
        for name, ev in evals.items()
    }
    labels = []
    for s in segs:
        sit = next(
            e["per_segment"][str(s)]["situation"]
            for e in evals.values()
            if str(s) in e["per_segment"]
        )
        labels.append(f"seg {s}\n(sit. {sit})")
    plot_grouped_bars(
        values,
        labels,
        path,
        "mean d(ζ, π*) (m)",
        "distance of the optimal policy to the human per test segment",
        figsize=(max(6, 1.2 * len(segs)), 3.8),
    )


def plot_weights_per_cycle(
    evals: dict[str, dict[str, Any]],
    methods: Sequence[str],
    where: tuple[str, int],
    names: Sequence[str],
    path: Path,
    xlabel: str,
    title: str,
) -> None:
    """log10 θ per cycle (the paper's Fig. 3h-k), one row per method, of the evaluated cycles
    whose array ``where[0]`` (``segment_id``, ``drive_id``) equals ``where[1]``, in the arrays'
    (drive, time) order; one colour scale (2-98 % quantiles over all methods)."""
    fig, axes = plt.subplots(
        len(methods), 1, figsize=(8, 1.9 * len(methods) + 0.6), squeeze=False, sharex=True
    )
    logs = [np.log10(np.maximum(evals[m]["arrays"]["theta_raw"], 1e-12)) for m in methods]
    finite = np.concatenate([x[np.isfinite(x)] for x in logs]) if logs else np.zeros(1)
    lo, hi = np.quantile(finite, [0.02, 0.98]) if len(finite) else (0.0, 1.0)
    image = None
    key, value = where
    for ax, m, lg in zip(axes[:, 0], methods, logs, strict=True):
        c = evals[m]["arrays"]
        sel = np.flatnonzero(c[key] == value)
        if len(sel) == 0:
            continue
        t = c["time_s"][sel] - c["time_s"][sel][0]
        image = ax.imshow(
            lg[sel].T,
            aspect="auto",
            interpolation="nearest",
            vmin=lo,
            vmax=hi,
            cmap="viridis",
            extent=(0.0, float(t[-1]) + 0.1, 14.5, -0.5),
        )
        ax.set_yticks(range(len(names)), names, fontsize=5)
        ax.set_ylabel(m, fontsize=8)
    axes[-1, 0].set_xlabel(xlabel)
    fig.suptitle(title, fontsize=10)
    if image is not None:
        fig.colorbar(image, ax=axes[:, 0].tolist(), label="log10 θ")
    fig.savefig(path, dpi=110)
    plt.close(fig)
