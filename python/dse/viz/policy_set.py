"""Pictures a person can open: the policy set over the feature map (the paper's Fig. 1, top view),
closed-loop drives, timing histograms. Every function writes a PNG and returns its path."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from dse._core import Planner, PolicySet

__all__ = [
    "plot_policy_set",
    "plot_timing",
]

_MAX_DRAWN = 3000  # policies drawn per picture: enough to see the distribution, still readable


def _map_background(ax: plt.Axes, planner: Planner) -> tuple[float, float, float, float]:
    maps = planner.feature_maps()
    res = maps.resolution_m
    x0, y0 = maps.origin
    extent = (x0, x0 + maps.cells * res, y0, y0 + maps.cells * res)
    lateral = np.abs(maps.channel("lateral"))
    curb = maps.channel("curb")
    drivable = maps.channel("drivable")
    # Distance-transformed route centreline (shade) with road boundaries and the drivable area.
    ax.imshow(
        np.clip(lateral, 0, 6),
        origin="lower",
        extent=extent,
        cmap="Greys",
        alpha=0.55,
        interpolation="nearest",
    )
    ax.contour(
        curb, levels=[0.3], colors="saddlebrown", linewidths=1.2, origin="lower", extent=extent
    )
    ax.contour(
        drivable, levels=[0.5], colors="steelblue", linewidths=0.6, origin="lower", extent=extent
    )
    objects = maps.channel("object")
    if objects.min() < 1.0:
        ax.contourf(objects, levels=[-1, 0.05], colors=["dimgray"], origin="lower", extent=extent)
    return extent


def _shown_policies(policy_set: PolicySet, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the valid (at most ``_MAX_DRAWN``) and invalid (at most a third of that)
    policies to draw, drawn at random with ``seed``."""
    rng = np.random.default_rng(seed)
    valid = np.flatnonzero(policy_set.valid)
    invalid = np.flatnonzero(~policy_set.valid & (policy_set.invalid_reason < 32))
    shown_valid = (
        rng.choice(valid, min(len(valid), _MAX_DRAWN), replace=False) if len(valid) else valid
    )
    shown_invalid = (
        rng.choice(invalid, min(len(invalid), _MAX_DRAWN // 3), replace=False)
        if len(invalid)
        else invalid
    )
    return shown_valid, shown_invalid


def _draw_policies(
    fig: Figure,
    ax: plt.Axes,
    planner: Planner,
    policy_set: PolicySet,
    shown_valid: np.ndarray,
    shown_invalid: np.ndarray,
) -> None:
    """The invalid policies in light grey, the valid ones coloured by value (best on top) with
    a colour bar."""
    if len(shown_invalid):
        states = planner.policy_states(shown_invalid.tolist())
        ax.add_collection(
            LineCollection(list(states[:, :, :2]), colors="lightgray", linewidths=0.3, alpha=0.5)
        )
    if len(shown_valid):
        # Draw the best last so they are on top.
        order = shown_valid[np.argsort(policy_set.value[shown_valid])]
        states = planner.policy_states(order.tolist())
        values = policy_set.value[order]
        lc = LineCollection(list(states[:, :, :2]), cmap="viridis", linewidths=0.5, alpha=0.8)
        lc.set_array(values)
        ax.add_collection(lc)
        fig.colorbar(lc, ax=ax, label="value  -θ·f", shrink=0.8)


def _draw_markers(
    ax: plt.Axes,
    planner: Planner,
    policy_set: PolicySet,
    human: np.ndarray | None,
    demo_index: int | None,
    others: np.ndarray | None,
) -> None:
    """The optimal policy, the human's path (rows t, x, y, ...), the demonstration's
    projection, the other road users (U, 2) and the ego."""
    opt = policy_set.optimal_index
    if opt >= 0:
        s = planner.policy_states([opt])[0]
        ax.plot(s[:, 0], s[:, 1], color="black", lw=2.2, label="optimal policy")
    if human is not None:
        ax.plot(human[:, 1], human[:, 2], color="limegreen", lw=2.2, label="human demonstration")
    if demo_index is not None and demo_index >= 0:
        s = planner.policy_states([demo_index])[0]
        ax.plot(s[:, 0], s[:, 1], color="red", lw=1.8, ls="--", label="projection into the set")
    if others is not None and len(others):
        ax.plot(others[:, 0], others[:, 1], "s", color="0.35", ms=5, label="other road users")
    st = policy_set.state
    ax.plot(st.x, st.y, "o", color="orange", ms=6, label="ego")


def _frame_policies(ax: plt.Axes, planner: Planner, shown_valid: np.ndarray, opt: int) -> None:
    """Limits 8 m around the drawn valid policies and the optimal one (not the whole map)."""
    all_states = planner.policy_states(np.concatenate([shown_valid, [max(opt, 0)]]).tolist())
    xs, ys = all_states[:, :, 0], all_states[:, :, 1]
    pad = 8.0
    ax.set_xlim(xs.min() - pad, xs.max() + pad)
    ax.set_ylim(ys.min() - pad, ys.max() + pad)


def plot_policy_set(
    planner: Planner,
    policy_set: PolicySet,
    path: str | Path,
    *,
    human: np.ndarray | None = None,
    demo_index: int | None = None,
    title: str | None = None,
    seed: int = 0,
    others: np.ndarray | None = None,
) -> Path:
    """Top view of the planner's last policy set over its feature map, coloured by value.

    ``human``: optional (M, >=3) odometry rows (t, x, y, ...) drawn green; ``demo_index``: the
    demonstration policy (its projection) drawn red. The optimal policy is black, invalid
    policies light grey. ``others``: optional (U, 2) positions of other road users at the
    cycle's time, drawn as grey squares. ``policy_set`` must be the planner's last plan (its
    states are read from the planner).
    """
    path = Path(path)
    shown_valid, shown_invalid = _shown_policies(policy_set, seed)
    fig, ax = plt.subplots(figsize=(9, 8), dpi=110)
    _map_background(ax, planner)
    _draw_policies(fig, ax, planner, policy_set, shown_valid, shown_invalid)
    _draw_markers(ax, planner, policy_set, human, demo_index, others)
    _frame_policies(ax, planner, shown_valid, policy_set.optimal_index)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(
        title
        or f"policy set at t = {policy_set.time_s:.1f} s: {policy_set.num_valid} of "
        f"{policy_set.num_policies} valid ({policy_set.status.name})",
        fontsize=10,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_timing(total_ms: np.ndarray, path: str | Path, *, title: str = "cycle time") -> Path:
    """Histogram of per-cycle wall times with the median and 99th percentile marked."""
    path = Path(path)
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    ax.hist(total_ms, bins=40, color="steelblue")
    med, p99 = np.median(total_ms), np.percentile(total_ms, 99)
    ax.axvline(med, color="black", label=f"median {med:.1f} ms")
    ax.axvline(p99, color="red", ls="--", label=f"p99 {p99:.1f} ms")
    ax.set_xlabel("ms per cycle")
    ax.set_ylabel("cycles")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
