"""Pictures of closed-loop drives: the driven paths of every method over the map beside the
human's, per segment, and the weights theta per cycle along the drives (log scale).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from dse import _core
from dse.data.scenario import ScenarioDoc
from dse.data.trajectory import Drive
from dse.irl.registry import HUMAN
from dse.viz.course import plot_course
from dse.viz.style import METHOD_COLORS

__all__ = [
    "XY",
    "plot_closed_loop",
]


def plot_closed_loop(
    scenario: ScenarioDoc,
    drives: dict[str, dict[int, Drive]],
    samples: dict[str, dict[int, dict[str, Any]]],
    humans: dict[int, Drive],
    out: Path,
) -> list[str]:
    """Draws ``out/paths_segment_NN.png`` (every method's driven path through segment NN over the
    map, the human's ``humans[NN]`` in magenta; a drive is drawn up to its last evaluated cycle,
    ``samples[name][NN]["cycles"]``) and ``out/theta.png`` (theta per cycle of every method,
    segments one after another). Returns the file names."""
    segments = {int(s["id"]): s for s in scenario.get("segments", [])}
    files = _plot_paths(scenario, segments, drives, samples, humans, out)
    _plot_theta(drives, samples, humans, out / "theta.png")
    files.append("theta.png")
    return files


def _plot_paths(
    scenario: ScenarioDoc,
    segments: dict[int, Any],
    drives: dict[str, dict[int, Drive]],
    samples: dict[str, dict[int, dict[str, Any]]],
    humans: dict[int, Drive],
    out: Path,
) -> list[str]:
    files: list[str] = []
    palette = plt.get_cmap("tab10")
    for seg, human in humans.items():
        lo = np.array([human.x.min(), human.y.min()]) - 15.0
        hi = np.array([human.x.max(), human.y.max()]) + 15.0
        paths = {}
        for i, (name, per_seg) in enumerate(drives.items()):
            if name == HUMAN or seg not in per_seg:
                continue
            d = per_seg[seg]
            keep = samples[name][seg]["cycles"]
            paths[name] = (
                XY(d.x[: keep + 1], d.y[: keep + 1]),
                METHOD_COLORS.get(name, palette(i % 10)),
            )
        info = segments[seg]
        path = out / f"paths_segment_{seg:02d}.png"
        plot_course(
            scenario,
            path,
            odometry=human,
            extent=(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])),
            paths=paths,
            title=f"segment {seg} (situation {info['situation']}): driven paths, human in magenta",
        )
        files.append(path.name)
    return files


def _plot_theta(
    drives: dict[str, dict[int, Drive]],
    samples: dict[str, dict[int, dict[str, Any]]],
    humans: dict[int, Drive],
    path: Path,
) -> None:
    names = [n for n in drives if n != HUMAN]
    fig, axes = plt.subplots(
        len(names), 1, figsize=(10, 2.2 * len(names) + 0.8), squeeze=False, sharex=True
    )
    feature_colors = plt.get_cmap("tab20")
    for ax, name in zip(axes[:, 0], names, strict=True):
        offset = 0.0
        for seg in humans:
            smp = samples[name].get(seg)
            if smp is None or "theta" not in smp or not len(smp["t"]):
                continue
            x = offset + smp["t"] - smp["t"][0]
            th = np.maximum(smp["theta"], 1e-30)
            for j in range(th.shape[1]):
                ax.plot(x, th[:, j], color=feature_colors(j), lw=0.8)
            ax.axvline(offset, color="0.7", lw=0.5)
            ax.text(
                offset, 1.0, f" {seg}", transform=ax.get_xaxis_transform(), fontsize=6, va="top"
            )
            offset = float(x[-1]) + 1.0
        ax.set_yscale("log")
        ax.set_ylabel(name, fontsize=8)
    axes[-1, 0].set_xlabel("time (s), test segments one after another (segment id at the line)")
    handles = [
        plt.Line2D([], [], color=feature_colors(j), label=n)
        for j, n in enumerate(_core.FEATURE_NAMES)
    ]
    fig.suptitle("closed-loop θ per cycle (raw features, log scale)", fontsize=9)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=6)
    fig.savefig(path, dpi=110)
    plt.close(fig)


@dataclass
class XY:
    """A path as two arrays (what :func:`dse.viz.course.plot_course` draws)."""

    x: np.ndarray
    y: np.ndarray


# ------------------------------------------------------------------------------------------
# The report section
# ------------------------------------------------------------------------------------------
