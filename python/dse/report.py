"""The evaluation report (``dse report DIR``): one Markdown file with PNG plots comparing every
trained method in ``DIR`` (a run folder, or a folder of run folders) against each other, the
buffer's hand-tuned baseline theta0, and the figures of the paper (Rosbach et al. 2020, Sec. VII).

Runs without an evaluation are evaluated first (:func:`dse.evaluate.evaluate_run`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch

from dse.buffer import SITUATIONS, Buffer
from dse.evaluate import (
    EVAL_DIR,
    EvaluateConfig,
    evaluate_baseline,
    evaluate_run,
    load_evaluation,
)
from dse.irl.base import score_cycles
from dse.irl.data import load_cycles

PAPER_ED_REDUCTION = {"pidirl": 78.0, "pilirl": 74.0, "piirl": 60.0}
# Rows of the paper comparison: ED reductions (label, method), and mean d(zeta, pi*) of method a
# relative to method b in a situation (label, the paper's figure, a, b, situation).
PAPER_ED_ROWS = (
    ("PIDIRL", "pidirl"),
    ("PIDIRL set encoder", "pidirl-set"),
    ("PILIRL", "pilirl"),
    ("PIIRL", "piirl"),
)
PAPER_DISTANCE_ROWS = (
    ("PIDIRL vs PILIRL, sit. 1 sharp turn", "−21 %", "pidirl", "pilirl", 1),
    ("PIDIRL vs PILIRL, sit. 2 light stop/start/turn", "−21 %", "pidirl", "pilirl", 2),
    ("PIDIRL vs PILIRL, sit. 3 light stop/start", "comparable", "pidirl", "pilirl", 3),
    ("PIDIRL vs situation PIIRL, sit. 3", "−13 %", "pidirl", "piirl-situation", 3),
    ("PIDIRL vs PIIRL, sit. 4 lane following", "higher (> 0)", "pidirl", "piirl", 4),
    ("PIDIRL vs PILIRL, sit. 4", "higher (> 0)", "pidirl", "pilirl", 4),
    ("set encoder vs PIDIRL, sit. 4", "— (future work)", "pidirl-set", "pidirl", 4),
)
PAPER_TEST_CYCLES = {1: 187, 2: 232, 3: 217, 4: 224}
PAPER_BIN_M = 0.0025  # the paper's histogram: 200 bins of 0.0025
NUM_BINS = 200
ORDER = ("piirl", "piirl-situation", "pilirl", "pidirl", "pidirl-set")
COLORS = {
    "baseline": "0.5",
    "piirl": "tab:blue",
    "piirl-situation": "tab:cyan",
    "pilirl": "tab:green",
    "pidirl": "tab:red",
    "pidirl-set": "tab:orange",
}


@dataclass(frozen=True)
class ReportConfig:
    """Options of ``dse report``."""

    out: Path | None = None  # Markdown file; default DIR/report.md (plots in DIR/report/)
    expert: bool = False  # the buffer holds expert drives (adds the theta* comparison)
    match_threshold_m: float = 0.5
    reevaluate: bool = False  # evaluate every run again even if it has an evaluation
    real: Path | None = None  # a `dse real` output folder: append the real-data section

    def __post_init__(self) -> None:
        if not (math.isfinite(self.match_threshold_m) and self.match_threshold_m > 0):
            raise ValueError(
                f"ReportConfig.match_threshold_m must be positive, got {self.match_threshold_m}"
            )


def find_runs(root: Path) -> list[Path]:
    """``root`` itself when it is a run folder (holds model.pt), else its sub-folders that are."""
    if (root / "model.pt").exists():
        return [root]
    runs = sorted(p for p in root.iterdir() if (p / "model.pt").exists()) if root.is_dir() else []
    if not runs:
        raise ValueError(
            f"report: {root} is neither a run folder nor a folder of runs (no model.pt found); "
            "train with `dse train BUFFER --method M --out DIR/M` first"
        )
    return runs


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


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}f}"


def _pct(x: float | None) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:+.0f} %"


def _reduction(curve: dict[str, float], split: str) -> str:
    """ "R % (R1 %)": the ED reduction from epoch 0 and from epoch 1."""
    r0 = _fmt(curve.get(f"{split}_reduction_pct"), 0)
    r1 = _fmt(curve.get(f"{split}_reduction_from_epoch1_pct"), 0)
    return f"{r0} % ({r1} %)"


def distance_cell(group: dict[str, Any] | None) -> str:
    """``mean ± std`` of a per-segment / per-situation group's optimal-policy distance (m)."""
    if group is None:
        return "n/a"
    d = group["optimal_distance"]
    return f"{d['mean']:.3f} ± {d['std']:.3f}"


def _rel(a: float | None, b: float | None) -> float | None:
    """Relative difference of a against b in % (a lower: negative)."""
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return None
    return 100.0 * (a - b) / b


def _mean_sit(ev: dict[str, Any] | None, sit: int) -> float | None:
    if ev is None:
        return None
    s = ev["per_situation"].get(str(sit))
    return None if s is None else float(s["optimal_distance"]["mean"])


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
        c = COLORS.get(name)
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
            color = COLORS.get(name)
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


def _plot_segment_bars(evals: dict[str, dict[str, Any]], path: Path) -> None:
    segs = sorted({int(s) for e in evals.values() for s in e["per_segment"]})
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(segs)), 3.8))
    w = 0.8 / len(evals)
    for k, (name, ev) in enumerate(evals.items()):
        y = [
            ev["per_segment"].get(str(s), {}).get("optimal_distance", {}).get("mean", np.nan)
            for s in segs
        ]
        ax.bar(np.arange(len(segs)) + k * w, y, w, label=name, color=COLORS.get(name))
    labels = []
    for s in segs:
        sit = next(
            e["per_segment"][str(s)]["situation"]
            for e in evals.values()
            if str(s) in e["per_segment"]
        )
        labels.append(f"seg {s}\n(sit. {sit})")
    ax.set_xticks(np.arange(len(segs)) + 0.4 - w / 2, labels, fontsize=8)
    ax.set_ylabel("mean d(ζ, π*) (m)")
    ax.set_title("distance of the optimal policy to the human per test segment")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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


def write_report(root: str | Path, config: ReportConfig | None = None) -> Path:
    """Writes the report of the runs in ``root``; returns the Markdown path."""
    config = config or ReportConfig()
    root = Path(root)
    run_paths = find_runs(root)
    eval_cfg = EvaluateConfig(expert=config.expert, match_threshold_m=config.match_threshold_m)
    evals: dict[str, dict[str, Any]] = {}
    runs: dict[str, Path] = {}
    for run in run_paths:
        ev = (
            load_evaluation(run)
            if (run / EVAL_DIR / "summary.json").exists()
            and not config.reevaluate
            and (run / EVAL_DIR / "summary.json").stat().st_mtime
            >= (run / "model.pt").stat().st_mtime
            and ("expert" in json.loads((run / EVAL_DIR / "summary.json").read_text()))
            == config.expert
            else evaluate_run(run, eval_cfg)
        )
        name = str(ev["method"])
        if name in evals:
            name = f"{name} ({run.name})"
        evals[name] = ev
        runs[name] = run
    buffers = {str(ev["buffer"]) for ev in evals.values()}
    buffer = sorted(buffers)[0]
    test_data = load_cycles(buffer, eval_cfg.split)
    base = evaluate_baseline(buffer, eval_cfg, test_data)
    zero = score_cycles(torch.zeros((len(test_data), 15)), test_data)
    uniform_ed = float(zero["ed"][test_data.target].mean())
    ordered = {n: evals[n] for n in sorted(evals, key=lambda n: (*ORDER, n).index(n))}
    with_base = {"baseline": {**base["summary"], "arrays": base["arrays"]}, **ordered}

    md_path = Path(config.out) if config.out is not None else root / "report.md"
    fig_dir = md_path.parent / (md_path.stem + "_files")
    fig_dir.mkdir(parents=True, exist_ok=True)
    rel = fig_dir.name
    buf = Buffer(buffer)
    names = list(buf.manifest.get("feature_names", [str(i) for i in range(15)]))
    info = buf.info()
    situations = sorted({int(s) for e in ordered.values() for s in e["per_situation"]})
    plot_ed_curves({n: runs[n] for n in ordered}, fig_dir / "ed_curves.png")
    width = plot_histograms(with_base, situations, fig_dir / "optimal_distance_hist.png")
    _plot_segment_bars(with_base, fig_dir / "optimal_distance_segments.png")
    segments = sorted({int(s) for e in ordered.values() for s in e["per_segment"]})
    for s in segments:
        plot_weights_per_cycle(
            ordered,
            [m for m in ordered if m != "baseline"],
            ("segment_id", s),
            names,
            fig_dir / f"weights_segment_{s}.png",
            "time in segment (s); cycles in order, filtered ones left out",
            f"log10 θ (raw features) per cycle, test segment {s}",
        )

    L: list[str] = []
    L.append("# dse inverse-RL report\n")
    L.append(
        f"Buffer `{buffer}`: {info['policies']} policies per cycle, "
        f"{info['splits']['train']['cycles']} train / {info['splits']['test']['cycles']} test "
        f"cycles ({100 * info['filtered_rate']:.0f} % filtered: demonstration farther than the "
        "filter distance from every valid policy; left out of losses and metrics), "
        f"{info['splits']['test']['segments']} test segments."
        + (f" Runs on other buffers: {sorted(buffers - {buffer})}." if len(buffers) > 1 else "")
        + "\n"
    )
    floor = float(np.mean(base["arrays"]["demo_distance"]))
    L.append(
        f"On the test split a uniform choice among the valid policies (θ = 0) has ED "
        f"{uniform_ed:.3f} m; the demonstration itself (the closest valid policy) lies "
        f"{floor:.3f} m from the human on average, the floor of every distance below.\n"
    )
    L.append("| method | run | epochs | test cycles | test ED (m) | test NLL | mean d(ζ,π*) (m) |")
    L.append("|---|---|---|---|---|---|---|")
    for n, e in with_base.items():
        L.append(
            f"| {n} | {runs[n].name if n in runs else '(buffer theta0)'} | "
            f"{e.get('epoch', '-')} | {e['cycles']} | {_fmt(e['ed']['mean'])} | "
            f"{_fmt(e['nll']['mean'], 2)} | {_fmt(e['optimal_distance']['mean'])} |"
        )
    L.append("\n## 1. Training convergence: expected distance (paper Fig. 2)\n")
    L.append(
        "ED = Σ p(π|θ) d(ζ, π) over the valid policies, mean over cycles with a demonstration. "
        "Epoch 0 is the random initialisation (the first point of the paper's curve); the "
        "reduction is from epoch 0 to the last epoch (in brackets: from epoch 1). PILIRL and "
        "PIDIRL are scored with their online weights (PILIRL: mixture inferred from the previous "
        "cycle's optimal policy; PIDIRL: from the previous cycle's policy set, history mean h).\n"
    )
    L.append(f"![ED curves]({rel}/ed_curves.png)\n")
    L.append(
        "| method | train ED first → last (m) | train reduction | test ED first → last (m) "
        "| test reduction | s / epoch |"
    )
    L.append("|---|---|---|---|---|---|")
    for n, e in ordered.items():
        c = e.get("curve", {})
        rows = json.loads((runs[n] / "metrics.json").read_text())
        sec = np.mean([r["seconds"] for r in rows[1:]]) if len(rows) > 1 else math.nan
        L.append(
            f"| {n} | {_fmt(c.get('train_ed_first'))} → {_fmt(c.get('train_ed_last'))} | "
            f"{_reduction(c, 'train')} | "
            f"{_fmt(c.get('test_ed_first'))} → {_fmt(c.get('test_ed_last'))} | "
            f"{_reduction(c, 'test')} | "
            f"{_fmt(sec, 2)} |"
        )
    for n in ordered:
        last = json.loads((runs[n] / "metrics.json").read_text())[-1]
        if "train_ed_posterior" in last:
            L.append(
                f"\n{n} with the cluster taken from the demonstration itself (training-time "
                "posterior β instead of the online rule): train ED "
                f"{last['train_ed_posterior']:.3f} m, test ED "
                f"{last.get('test_ed_posterior', math.nan):.3f} m, test NLL "
                f"{last.get('test_nll_posterior', math.nan):.2f}: the gap to the online figures "
                "above is the cost of inferring the cluster from the previous optimal policy.\n"
            )
    paper_bins = abs(width - PAPER_BIN_M) < 1e-12
    L.append(
        "\n## 2. Driving style: distance of the optimal policy to the human (paper Fig. 3b-f)\n"
    )
    L.append(
        "π* = argmax of −θ·f over the valid policies of the buffered set (reward-independent, so "
        "no replanning); d(ζ, π*) is its buffered distance to the human. Histograms with "
        + (
            "the paper's 200 bins of 0.0025 m"
            if paper_bins
            else f"200 bins of {width:g} m (the paper's 0.0025 m bins span only 0.5 m; "
            "99 % of these distances do not fit)"
        )
        + ", Gaussian fits (maximum likelihood) as lines; grey: the buffer's hand-tuned θ0.\n"
    )
    L.append(f"![histograms]({rel}/optimal_distance_hist.png)\n")
    L.append(f"![per segment]({rel}/optimal_distance_segments.png)\n")
    header = "| segment | situation | cycles | " + " | ".join(with_base) + " |"
    L.append("Mean d(ζ, π*) in m per test segment (± std):\n")
    L.append(header)
    L.append("|" + "---|" * (3 + len(with_base)))
    for s in segments:
        seg = next(e["per_segment"][str(s)] for e in ordered.values() if str(s) in e["per_segment"])
        cells = [distance_cell(e["per_segment"].get(str(s))) for e in with_base.values()]
        L.append(
            f"| {s} | {seg['situation']} | {seg['optimal_distance']['cycles']} | "
            + " | ".join(cells)
            + " |"
        )
    L.append("\nPer situation (all test segments of a situation):\n")
    L.append("| situation | cycles | " + " | ".join(with_base) + " |")
    L.append("|" + "---|" * (2 + len(with_base)))
    for sit in situations:
        first = next(e for e in ordered.values() if str(sit) in e["per_situation"])
        cells = [_fmt(_mean_sit(e, sit)) for e in with_base.values()]
        L.append(
            f"| {sit} {SITUATIONS.get(sit, '')} | "
            f"{first['per_situation'][str(sit)]['optimal_distance']['cycles']} | "
            + " | ".join(cells)
            + " |"
        )
    L.append("\n## 3. Reward weights per cycle (paper Fig. 3h-k)\n")
    L.append(
        "log10 of the raw weights θ the planner would use at every test cycle (features in the "
        "paper's table order 0-14). Variability: the mean over features of the standard "
        "deviation of log10 θ across the cycles of a situation (0 for the fixed linear rewards; "
        "the paper's conclusion asks for lower variance in simple situations).\n"
    )
    for s in segments:
        L.append(f"![weights segment {s}]({rel}/weights_segment_{s}.png)\n")
    L.append("| situation | " + " | ".join(ordered) + " |")
    L.append("|" + "---|" * (1 + len(ordered)))
    for sit in situations:
        cells = [
            _fmt(e["per_situation"].get(str(sit), {}).get("log10_theta_std"))
            for e in ordered.values()
        ]
        L.append(f"| {sit} {SITUATIONS.get(sit, '')} | " + " | ".join(cells) + " |")
    if config.expert:
        L.append("\n## 4. Expert demonstrator (known θ*)\n")
        L.append(
            "The buffer's drives come from `dse.expert.drive_expert` under the hidden θ*"
            "(situation). Match: the method's optimal policy lies within "
            f"{config.match_threshold_m:g} m (d(ζ, π)) of the expert's recorded trajectory; "
            "argmax agreement: it is the very policy θ* would choose; EVD = V*(π*_θ*) − "
            "V*(π*_method) ≥ 0 under θ* (raw features); cos: cosine similarity of the weights "
            "to θ*(situation), mean over cycles (raw features). "
            + _expert_demo_note(buf.manifest)
            + "\n"
        )
        L.append("| method | match rate | argmax agreement | EVD mean | EVD median | cos(θ, θ*) |")
        L.append("|---|---|---|---|---|---|")
        for n, e in with_base.items():
            x = e.get("expert")
            if x is None:
                continue
            L.append(
                f"| {n} | {100 * x['match_rate']:.1f} % | {100 * x['argmax_agreement']:.1f} % | "
                f"{_fmt(x['evd']['mean'])} | {_fmt(x['evd']['median'])} | "
                f"{_fmt(x.get('theta_cos'))} |"
            )
    L.append("\n## Beside the paper\n")
    L.append(_paper_table(ordered))
    L.append(
        "\nThe paper's numbers come from real drives in Hamburg with one test segment per "
        "situation; ours from the procedural course and the simulated human of this buffer, "
        "several test segments per situation (aggregated per situation above). Relative "
        "differences compare mean d(ζ, π*) (negative: the first method is closer to the human).\n"
    )
    if config.real is not None:
        from dse.report_real import real_section

        L.append("\n" + real_section(config.real, fig_dir, rel))
    from dse.closed_loop_eval import report_section

    L += report_section(root, md_path.parent)  # only when ROOT/closed_loop/ exists
    md_path.write_text("\n".join(L) + "\n")
    return md_path


def _expert_demo_note(manifest: dict[str, Any]) -> str:
    """What the demonstrations of an expert buffer are (``PlaybackConfig.demonstrations``)."""
    mode = manifest.get("playback", {}).get("demonstrations", "projected")
    if mode == "optimal":
        return (
            "Demonstrations: the expert's own argmax under θ* in each buffered set "
            "(`--expert-demonstrations optimal`), so argmax agreement can reach 100 %; the "
            "scale of θ is not identifiable from argmax choices."
        )
    if mode == "boltzmann":
        beta = manifest.get("playback", {}).get("demonstration_beta", 1.0)
        return (
            "Demonstrations: seeded draws from p(π | θ*) ∝ exp(β · −θ*·f) in each buffered set "
            f"(`--expert-demonstrations boltzmann`, β = {beta:g}), the max-ent model's own "
            "assumption, so θ* itself maximises the expected likelihood and a learner that "
            "recovers it reaches 100 % argmax agreement. The match rate compares with the "
            "expert's recorded drive, itself a sequence of Boltzmann draws: it stays low for all."
        )
    return (
        "Demonstrations: the expert's recorded future projected into this buffer's set, not a "
        "choice from the set itself, so even a perfect learner need not reach θ* (build the "
        "buffer with `--expert-demonstrations boltzmann` or `optimal` for that)."
    )


def _paper_table(ev: dict[str, dict[str, Any]]) -> str:
    def red(m: str) -> float | None:
        e = ev.get(m)
        return None if e is None else e.get("curve", {}).get("train_reduction_pct")

    def rel(a: str, b: str, sit: int) -> float | None:
        return _rel(_mean_sit(ev.get(a), sit), _mean_sit(ev.get(b), sit))

    def var(m: str, sit: int) -> str:
        e = ev.get(m)
        v = None if e is None else e["per_situation"].get(str(sit), {}).get("log10_theta_std")
        return _fmt(v, 2)

    cycles = {
        sit: next(
            (
                e["per_situation"][str(sit)]["optimal_distance"]["cycles"]
                for e in ev.values()
                if str(sit) in e["per_situation"]
            ),
            None,
        )
        for sit in PAPER_TEST_CYCLES
    }
    rows = [
        (
            f"ED reduction, {label} (train)",
            f"{PAPER_ED_REDUCTION[m]:.0f} %" if m in PAPER_ED_REDUCTION else "—",
            _fmt(red(m), 0) + " %",
        )
        for label, m in PAPER_ED_ROWS
    ]
    rows += [
        (f"mean d(ζ,π*) {label}", paper, _pct(rel(a, b, sit)))
        for label, paper, a, b, sit in PAPER_DISTANCE_ROWS
    ]
    rows += [
        (
            "std log10 θ of PIDIRL, sit. 1 / 2 / 3 / 4",
            "grows with complexity",
            " / ".join(var("pidirl", s) for s in (1, 2, 3, 4)),
        ),
        (
            "std log10 θ of the set encoder, sit. 1 / 2 / 3 / 4",
            "—",
            " / ".join(var("pidirl-set", s) for s in (1, 2, 3, 4)),
        ),
        (
            "test cycles, sit. 1 / 2 / 3 / 4",
            " / ".join(str(v) for v in PAPER_TEST_CYCLES.values()),
            " / ".join("n/a" if v is None else str(v) for v in cycles.values()),
        ),
    ]
    out = ["| figure | paper | this report |", "|---|---|---|"]
    out += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(out)
