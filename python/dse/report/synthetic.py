"""The evaluation report (``dse report DIR``): one Markdown file with PNG plots comparing every
trained method in ``DIR`` (a run folder, or a folder of run folders) against each other, the
baselines (the buffer's hand-tuned theta0, a uniform choice, the demonstration floor and the
direct-search theta), per situation and moving / standing, and the figures of the paper
(Rosbach et al. 2020, Sec. VII).

Runs without a current evaluation are evaluated first (:func:`dse.eval.open_loop.evaluate_run`,
one direct search for all of them: a direct-search run in ``DIR`` where there is one).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import numpy as np

from dse.data.buffer import SITUATIONS, Buffer
from dse.eval.baselines import DirectSearchCache
from dse.eval.open_loop import (
    EVAL_DIR,
    EvaluateConfig,
    evaluate_baseline,
    evaluate_run,
    load_evaluation,
)
from dse.irl.data import load_cycles
from dse.irl.registry import find_runs, sort_methods
from dse.report.baselines import baseline_lines, learned, motion_section
from dse.report.closed_loop import report_section
from dse.report.html import write_html_page
from dse.report.real import real_section
from dse.report.tables import distance_cell, reduction_cell, relative_pct, situation_mean
from dse.util.fmt import fmt, pct
from dse.viz.evaluation import (
    PAPER_BIN_M,
    plot_ed_curves,
    plot_histograms,
    plot_segment_bars,
    plot_weights_per_cycle,
)
from dse.viz.interactive import theta_along_drive

__all__ = [
    "PAPER_DISTANCE_ROWS",
    "PAPER_ED_REDUCTION",
    "PAPER_ED_ROWS",
    "PAPER_TEST_CYCLES",
    "ReportConfig",
    "write_report",
]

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


def _evaluation_is_current(run: Path, config: ReportConfig) -> bool:
    """Whether ``run``'s stored evaluation can be used: it exists, no re-evaluation is asked
    for, it is not older than the model, it has the baselines, and the expert comparison iff
    the report does."""
    path = run / EVAL_DIR / "summary.json"
    if not path.exists() or config.reevaluate:
        return False
    summary = json.loads(path.read_text())
    return (
        path.stat().st_mtime >= (run / "model.pt").stat().st_mtime
        and "baselines" in summary
        and ("expert" in summary) == config.expert
    )


def _run_evaluations(
    run_paths: list[Path], config: ReportConfig, eval_cfg: EvaluateConfig
) -> tuple[dict[str, dict[str, Any]], dict[str, Path]]:
    """Every run's evaluation (evaluated now unless current) and folder, keyed by method name
    (``"name (folder)"`` for a second run of a method), in the order of ``run_paths``."""
    evals: dict[str, dict[str, Any]] = {}
    runs: dict[str, Path] = {}
    cache = DirectSearchCache(eval_cfg.direct_search_config())
    for run in run_paths:
        cache.add_run(run)
    for run in run_paths:
        ev = (
            load_evaluation(run)
            if _evaluation_is_current(run, config)
            else evaluate_run(run, eval_cfg, cache)
        )
        name = str(ev["method"])
        if name in evals:
            name = f"{name} ({run.name})"
        evals[name] = ev
        runs[name] = run
    return evals, runs


def _draw_plots(
    ordered: dict[str, dict[str, Any]],
    with_base: dict[str, dict[str, Any]],
    runs: dict[str, Path],
    situations: list[int],
    segments: list[int],
    names: list[str],
    fig_dir: Path,
) -> float:
    """Draws the report's plots into ``fig_dir``: ED curves, distance histograms, per-segment
    bars and the weights of every test segment; returns the histograms' bin width in m."""
    plot_ed_curves({n: runs[n] for n in learned(ordered)}, fig_dir / "ed_curves.png")
    width = plot_histograms(with_base, situations, fig_dir / "optimal_distance_hist.png")
    plot_segment_bars(with_base, fig_dir / "optimal_distance_segments.png")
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
    return width


def _overview_lines(
    buffer: str,
    buffers: set[str],
    info: dict[str, Any],
    ordered: dict[str, dict[str, Any]],
    runs: dict[str, Path],
) -> list[str]:
    """The title, the buffer's description, the runs and the table of baselines and methods."""
    L = ["# dse inverse-RL report\n"]
    L.append(
        f"Buffer `{buffer}`: {info['policies']} policies per cycle, "
        f"{info['splits']['train']['cycles']} train / {info['splits']['test']['cycles']} test "
        f"cycles ({100 * info['filtered_rate']:.0f} % filtered: demonstration farther than the "
        "filter distance from every valid policy; left out of losses and metrics), "
        f"{info['splits']['test']['segments']} test segments."
        + (f" Runs on other buffers: {sorted(buffers - {buffer})}." if len(buffers) > 1 else "")
        + " Runs: "
        + ", ".join(
            f"{n} (`{runs[n].name}`, epoch {e.get('epoch', '-')})" for n, e in ordered.items()
        )
        + ".\n"
    )
    L += baseline_lines(ordered)
    return L


def _motion_section(ordered: dict[str, dict[str, Any]], names: dict[int, str]) -> list[str]:
    """Per situation x moving / standing with counts: mean d(ζ,π*) and normalised ED of every
    baseline and method (test split)."""
    return [
        "\n## Per situation, moving and standing",
        *motion_section(ordered, names, "Test cycles"),
    ]


def _convergence_lines(
    rel: str, ordered: dict[str, dict[str, Any]], runs: dict[str, Path]
) -> list[str]:
    """Section 1: the ED curves and the table of ED reductions and seconds per epoch, plus the
    posterior-cluster figures of the runs that log them."""
    ordered = learned(ordered)
    L = ["\n## 1. Training convergence: expected distance (paper Fig. 2)\n"]
    L.append(
        "ED = Σ p(π|θ) d(ζ, π) over the valid policies, mean over cycles with a demonstration. "
        "Epoch 0 is the random initialisation (the first point of the paper's curve); the "
        "reduction is from epoch 0 to the last epoch (in brackets: from epoch 1). PILIRL and "
        "PIDIRL are scored with their online weights (PILIRL: mixture inferred from the previous "
        "cycle's optimal policy; PIDIRL: from the previous cycle's policy set, history mean h).\n"
    )
    L.append(f"![ED curves]({rel}/ed_curves.png)\n")
    L.append(
        "Beside the reduction from the initialisation, the last epoch's test ED relative to θ0 "
        "and to the direct-search θ (ratios) and normalised, (ED − floor) / (ED_uniform − "
        "floor): an initialisation far from the data inflates the reduction, not these.\n"
    )
    L.append(
        "| method | train ED first → last (m) | train reduction | test ED first → last (m) "
        "| test reduction | test ED / θ0 | test ED / direct search | normalised test ED "
        "| s / epoch |"
    )
    L.append("|---|---|---|---|---|---|---|---|---|")
    for n, e in ordered.items():
        c = e.get("curve", {})
        rows = json.loads((runs[n] / "metrics.json").read_text())
        sec = np.mean([r["seconds"] for r in rows[1:]]) if len(rows) > 1 else math.nan
        L.append(
            f"| {n} | {fmt(c.get('train_ed_first'))} → {fmt(c.get('train_ed_last'))} | "
            f"{reduction_cell(c, 'train')} | "
            f"{fmt(c.get('test_ed_first'))} → {fmt(c.get('test_ed_last'))} | "
            f"{reduction_cell(c, 'test')} | {fmt(c.get('test_ed_last_vs_theta0'), 2)} | "
            f"{fmt(c.get('test_ed_last_vs_direct_search'), 2)} | "
            f"{fmt(c.get('test_normalised_ed_last'), 2)} | {fmt(sec, 2)} |"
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
    return L


def _style_lines(
    rel: str,
    width: float,
    ordered: dict[str, dict[str, Any]],
    with_base: dict[str, dict[str, Any]],
    segments: list[int],
    situations: list[int],
) -> list[str]:
    """Section 2: the optimal-policy distance to the human (histograms with bins ``width`` m
    wide, per-segment bars) and its tables per test segment and per situation."""
    paper_bins = abs(width - PAPER_BIN_M) < 1e-12
    L = ["\n## 2. Driving style: distance of the optimal policy to the human (paper Fig. 3b-f)\n"]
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
        cells = [fmt(situation_mean(e, sit)) for e in with_base.values()]
        L.append(
            f"| {sit} {SITUATIONS.get(sit, '')} | "
            f"{first['per_situation'][str(sit)]['optimal_distance']['cycles']} | "
            + " | ".join(cells)
            + " |"
        )
    return L


def _weight_lines(
    rel: str, ordered: dict[str, dict[str, Any]], segments: list[int], situations: list[int]
) -> list[str]:
    """Section 3: the weight plots per test segment and the variability table per situation."""
    L = ["\n## 3. Reward weights per cycle (paper Fig. 3h-k)\n"]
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
            fmt(e["per_situation"].get(str(sit), {}).get("log10_theta_std"))
            for e in ordered.values()
        ]
        L.append(f"| {sit} {SITUATIONS.get(sit, '')} | " + " | ".join(cells) + " |")
    return L


def _expert_lines(
    match_threshold_m: float, manifest: dict[str, Any], with_base: dict[str, dict[str, Any]]
) -> list[str]:
    """Section 4 (expert buffers): match rate (within ``match_threshold_m`` m), argmax
    agreement, EVD and weight similarity to θ* per method."""
    L = ["\n## 4. Expert demonstrator (known θ*)\n"]
    L.append(
        "The buffer's drives come from `dse.sim.expert.drive_expert` under the hidden θ*"
        "(situation). Match: the method's optimal policy lies within "
        f"{match_threshold_m:g} m (d(ζ, π)) of the expert's recorded trajectory; "
        "argmax agreement: it is the very policy θ* would choose; EVD = V*(π*_θ*) − "
        "V*(π*_method) ≥ 0 under θ* (raw features); cos: cosine similarity of the weights "
        "to θ*(situation), mean over cycles (raw features). " + _expert_demo_note(manifest) + "\n"
    )
    L.append("| method | match rate | argmax agreement | EVD mean | EVD median | cos(θ, θ*) |")
    L.append("|---|---|---|---|---|---|")
    for n, e in with_base.items():
        x = e.get("expert")
        if x is None:
            continue
        L.append(
            f"| {n} | {100 * x['match_rate']:.1f} % | {100 * x['argmax_agreement']:.1f} % | "
            f"{fmt(x['evd']['mean'])} | {fmt(x['evd']['median'])} | "
            f"{fmt(x.get('theta_cos'))} |"
        )
    return L


def _beside_paper_lines(ordered: dict[str, dict[str, Any]]) -> list[str]:
    """The comparison with the paper's figures and the note on what differs."""
    return [
        "\n## Beside the paper\n",
        _paper_table(ordered),
        "\nThe paper's numbers come from real drives in Hamburg with one test segment per "
        "situation; ours from the procedural course and the simulated human of this buffer, "
        "several test segments per situation (aggregated per situation above). Relative "
        "differences compare mean d(ζ, π*) (negative: the first method is closer to the human).\n",
    ]


def write_report(root: str | Path, config: ReportConfig | None = None) -> Path:
    """Writes the report of the runs in ``root`` (Markdown, and the same as one self-contained
    page beside it, ``report.html``); returns the Markdown path."""
    config = config or ReportConfig()
    root = Path(root)
    run_paths = find_runs(root)
    eval_cfg = EvaluateConfig(expert=config.expert, match_threshold_m=config.match_threshold_m)
    evals, runs = _run_evaluations(run_paths, config, eval_cfg)
    buffers = {str(ev["buffer"]) for ev in evals.values()}
    buffer = sorted(buffers)[0]
    test_data = load_cycles(buffer, eval_cfg.split)
    base = evaluate_baseline(buffer, eval_cfg, test_data)
    ordered = {n: evals[n] for n in sort_methods(evals)}
    with_base = {"baseline": {**base["summary"], "arrays": base["arrays"]}, **ordered}

    md_path = Path(config.out) if config.out is not None else root / "report.md"
    fig_dir = md_path.parent / (md_path.stem + "_files")
    fig_dir.mkdir(parents=True, exist_ok=True)
    rel = fig_dir.name
    buf = Buffer(buffer)
    names = list(buf.manifest.get("feature_names", [str(i) for i in range(15)]))
    info = buf.info()
    situations = sorted({int(s) for e in ordered.values() for s in e["per_situation"]})
    segments = sorted({int(s) for e in ordered.values() for s in e["per_segment"]})
    width = _draw_plots(ordered, with_base, runs, situations, segments, names, fig_dir)

    L = _overview_lines(buffer, buffers, info, ordered, runs)
    L += _motion_section(ordered, buf.situation_names())
    L += _convergence_lines(rel, ordered, runs)
    L += _style_lines(rel, width, ordered, with_base, segments, situations)
    L += _weight_lines(rel, ordered, segments, situations)
    if config.expert:
        L += _expert_lines(config.match_threshold_m, buf.manifest, with_base)
    L += _beside_paper_lines(ordered)
    if config.real is not None:
        L.append("\n" + real_section(config.real, fig_dir, rel))

    L += report_section(root, md_path.parent)  # only when ROOT/closed_loop/ exists
    md_path.write_text("\n".join(L) + "\n")
    # The same report as one self-contained page, report.html, where θ along each test segment
    # can be explored (method menu, values on hover) below its static figure.
    methods = [m for m in ordered if m != "baseline"]
    explore = {
        f"weights_segment_{s}.png": theta_along_drive(
            ordered, methods, ("segment_id", s), names, f"log10 θ per cycle, test segment {s}"
        )
        for s in segments
    }
    write_html_page(md_path, interactive=explore)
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
        return relative_pct(situation_mean(ev.get(a), sit), situation_mean(ev.get(b), sit))

    def var(m: str, sit: int) -> str:
        e = ev.get(m)
        v = None if e is None else e["per_situation"].get(str(sit), {}).get("log10_theta_std")
        return fmt(v, 2)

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
            fmt(red(m), 0) + " %",
        )
        for label, m in PAPER_ED_ROWS
    ]
    rows += [
        (f"mean d(ζ,π*) {label}", paper, pct(rel(a, b, sit)))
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
