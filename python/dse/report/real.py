"""The report's real-data section: inverse RL on recorded human driving (NGSIM via CommonRoad),
from the folder ``dse real`` writes (:mod:`dse.apps.real`): the import summary, the multi-scenario
buffer, one run per method with its evaluation on the held-out recordings.

:func:`real_section` returns the Markdown (and draws its plots); :func:`write_real_report`
writes it as ``REAL_DIR/report.md``; ``dse report DIR --real REAL_DIR`` appends it to the
synthetic report.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch

from dse.data.buffer import Buffer
from dse.eval.baselines import DirectSearchCache
from dse.eval.closed_loop import CLOSED_LOOP_DIR
from dse.eval.open_loop import (
    EVAL_DIR,
    EvaluateConfig,
    evaluate_baseline,
    evaluate_run,
    load_evaluation,
)
from dse.irl.base import score_cycles
from dse.irl.data import load_cycles
from dse.irl.registry import find_runs, sort_methods
from dse.report.baselines import baseline_lines, learned, motion_section
from dse.report.html import write_html_page
from dse.report.tables import distance_cell
from dse.report.traffic_loop import traffic_section
from dse.util.fmt import fmt
from dse.viz.buffer_cycle import plot_buffer_cycle
from dse.viz.evaluation import plot_ed_curves, plot_histograms, plot_weights_per_cycle

__all__ = [
    "CREDITS",
    "real_section",
    "write_real_report",
]

CREDITS = (
    "Data: NGSIM trajectories (US Department of Transportation, public domain); maps from NGSIM "
    "and OpenStreetMap (© OpenStreetMap contributors, ODbL); CommonRoad conversion by TU Munich."
)


def _evaluations(real_dir: Path) -> tuple[dict[str, dict[str, Any]], dict[str, Path]]:
    """Every run's test evaluation (evaluated now where missing, older than the model or
    without the baselines; one direct search for all, a direct-search run's where there is
    one)."""
    evals: dict[str, dict[str, Any]] = {}
    runs: dict[str, Path] = {}
    config = EvaluateConfig()
    cache = DirectSearchCache(config.direct_search_config())
    found = find_runs(real_dir / "runs")
    for run in found:
        cache.add_run(run)
    for run in found:
        summary = run / EVAL_DIR / "summary.json"
        fresh = (
            summary.exists()
            and summary.stat().st_mtime >= (run / "model.pt").stat().st_mtime
            and "baselines" in json.loads(summary.read_text())
        )
        ev = load_evaluation(run) if fresh else evaluate_run(run, config, cache)
        evals[str(ev["method"])] = ev
        runs[str(ev["method"])] = run
    order = sort_methods(evals)
    return {n: evals[n] for n in order}, runs


def _plot_weight_means(
    evals: dict[str, dict[str, Any]],
    situations: list[int],
    names: dict[int, str],
    features: list[str],
    path: Path,
) -> None:
    """Per method: mean log10 θ per feature (rows) and situation (columns)."""
    methods = list(evals)
    fig, axes = plt.subplots(
        1,
        len(methods),
        figsize=(2.0 + 1.5 * len(methods) * max(1, len(situations)) / 2, 5.0),
        squeeze=False,
        sharey=True,
    )
    grids = []
    for m in methods:
        c = evals[m]["arrays"]
        lg = np.log10(np.maximum(c["theta_raw"], 1e-12))
        grid = np.full((len(features), len(situations)), np.nan)
        for j, sit in enumerate(situations):
            sel = c["situation"] == sit
            if sel.any():
                grid[:, j] = lg[sel].mean(0)
        grids.append(grid)
    finite = np.concatenate([g[np.isfinite(g)] for g in grids])
    lo, hi = np.quantile(finite, [0.02, 0.98]) if len(finite) else (0.0, 1.0)
    image = None
    for ax, m, grid in zip(axes[0], methods, grids, strict=True):
        image = ax.imshow(grid, aspect="auto", cmap="viridis", vmin=lo, vmax=hi)
        ax.set_xticks(range(len(situations)), [str(s) for s in situations])
        ax.set_xlabel("situation")
        ax.set_title(m, fontsize=9)
    axes[0][0].set_yticks(range(len(features)), features, fontsize=6)
    if image is not None:
        fig.colorbar(image, ax=axes[0].tolist(), label="mean log10 θ (raw features)")
    legend = ", ".join(f"{s} {names.get(s, '')}" for s in situations)
    fig.suptitle(f"reward weights on the held-out cycles by situation ({legend})", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _pick_cycles(ev: dict[str, Any], situations: list[int], count: int) -> list[int]:
    """Indices (into the evaluation arrays) of ``count`` held-out cycles: per situation in turn,
    the cycle whose optimal-policy distance is that situation's median (typical, not best)."""
    c = ev["arrays"]
    picks: list[int] = []
    rounds = 0
    while len(picks) < count and rounds < count:
        for sit in situations:
            sel = np.flatnonzero(c["situation"] == sit)
            sel = np.setdiff1d(sel, picks)
            if len(sel) == 0:
                continue
            d = c["optimal_distance"][sel]
            q = (0.5 + 0.2 * rounds) % 1.0
            picks.append(int(sel[np.argsort(d)[int(q * (len(sel) - 1))]]))
            if len(picks) == count:
                break
        rounds += 1
    return picks


def _scenario_folders(scenarios: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per first path component of the scenario names: the number of drives, the set of files
    (groups) and the set of held-out files."""
    by_folder: dict[str, dict[str, Any]] = {}
    for d in scenarios:
        f = by_folder.setdefault(
            d["name"].split("/")[0], {"drives": 0, "files": set(), "test_files": set()}
        )
        f["drives"] += 1
        f["files"].add(d["group"])
        if d["split"] == "test":
            f["test_files"].add(d["group"])
    return by_folder


def _import_lines(buf: Buffer, info: dict[str, Any], imported: dict[str, Any]) -> list[str]:
    """The import and playback paragraph and the table of files per folder."""
    playback = buf.manifest["playback"]
    by_folder = _scenario_folders(buf.manifest.get("scenarios", []))
    L = [
        f"Imported {imported['imported_files']} of {imported['files']} CommonRoad files "
        f"({imported['tracks']} recorded vehicles with a track of at least the minimum length; "
        f"skipped: {json.dumps(imported.get('skipped_counts', {}))}). Played back at "
        f"{info['policies']} policies per cycle, a {playback['horizon_s']:g} s horizon, every "
        f"{playback['cycle_stride']} samples of the 10 Hz recording, other road users predicted "
        f"{playback.get('predictor', 'constant_velocity').replace('_', ' ')}: "
        f"{info['cycles']} cycles from {info['drives']} drives in {info['scenarios']} scenarios "
        f"({100 * info['filtered_rate']:.0f} % filtered: the human is farther than "
        f"{playback['filter_distance_m']:g} m from every valid policy). Split by file "
        "(Lankershim-2 by time window).\n"
    ]
    L.append("| folder | files in the buffer | of them held out | drives |")
    L.append("|---|---|---|---|")
    for folder, f in sorted(by_folder.items()):
        L.append(f"| {folder} | {len(f['files'])} | {len(f['test_files'])} | {f['drives']} |")
    return L


def _situation_count_lines(
    names: dict[int, str],
    info: dict[str, Any],
    imported: dict[str, Any],
    test_targets: dict[int, int],
) -> list[str]:
    """The table of cycles per situation: the import's hindsight labels, the buffer's online
    labels in both splits and the held-out cycles with a demonstration."""
    L = [
        "\nSituation labels (cycles). The import's column counts every sample with a full "
        "horizon of future by its hindsight label (read off the recorded next seconds: it cuts "
        "segments, no model reads it); the buffer's columns count the played-back cycles by "
        "their online label (the map ahead, the road users now and the past: what every model "
        "and table reads):\n"
    ]
    L.append(
        "| situation | import (hindsight), all samples at horizon | buffer train (online) "
        "| buffer test (online) | test with a demonstration |"
    )
    L.append("|---|---|---|---|---|")
    at_h = imported.get("situations_cycles_at_horizon", {})
    for sit, name in sorted(names.items()):
        L.append(
            f"| {sit} {name} | {at_h.get(name, 0)} | "
            f"{info['splits']['train']['by_situation'].get(name, 0)} | "
            f"{info['splits']['test']['by_situation'].get(name, 0)} | "
            f"{test_targets.get(sit, 0)} |"
        )
    return L


def _ed_lines(
    h: str,
    rel: str,
    with_base: dict[str, dict[str, Any]],
    uniform_ed: float,
    demo_distance: float,
) -> list[str]:
    """The ED-reduction subsection: its text, the curves' link and the per-method table
    (``uniform_ed`` and ``demo_distance`` in m)."""
    L = [f"\n{h}# ED reduction and distance to the human\n"]
    L.append(
        "ED = Σ p(π|θ) d(ζ, π) over the valid policies, mean over the cycles with a "
        "demonstration; reduction from epoch 0 (random initialisation) to the last epoch. "
        f"Held-out files: θ = 0 (uniform choice) has ED {uniform_ed:.3f} m; the demonstration "
        f"(closest valid policy) lies {demo_distance:.3f} m "
        "from the human on average, the floor of d(ζ, π*).\n"
    )
    L.append(f"![ED curves]({rel}/real_ed_curves.png)\n")
    L.append(
        "| method | epochs | train ED first → last (m) | train reduction | test ED first → "
        "last (m) | test reduction | test mean d(ζ,π*) (m) |"
    )
    L.append("|---|---|---|---|---|---|---|")
    for n, e in with_base.items():
        c = e.get("curve", {})
        if "train_ed_first" not in c:  # theta0, direct search: no training curve
            L.append(
                f"| {n} | - | - | - | {fmt(e['ed']['mean'])} | - | "
                f"{fmt(e['optimal_distance']['mean'])} |"
            )
            continue
        L.append(
            f"| {n} | {int(c['epochs'])} | {fmt(c.get('train_ed_first'))} → "
            f"{fmt(c.get('train_ed_last'))} | {fmt(c.get('train_reduction_pct'), 0)} % | "
            f"{fmt(c.get('test_ed_first'))} → {fmt(c.get('test_ed_last'))} | "
            f"{fmt(c.get('test_reduction_pct'), 0)} % | {fmt(e['optimal_distance']['mean'])} |"
        )
    return L


def _distance_lines(
    h: str,
    rel: str,
    with_base: dict[str, dict[str, Any]],
    situations: list[int],
    names: dict[int, str],
    test_targets: dict[int, int],
    width: float,
) -> list[str]:
    """The optimal-policy-distance subsection: text, histogram link (bins ``width`` m wide) and
    the table of mean d(ζ, π*) per situation and method."""
    L = [f"\n{h}# Optimal-policy distance per situation\n"]
    L.append(
        "π* = argmax −θ·f over the valid policies of the buffered set; mean d(ζ, π*) in m on the "
        f"held-out files (± std). Histograms: 200 bins of {width:g} m, Gaussian fits as lines.\n"
    )
    L.append(f"![histograms]({rel}/real_optimal_hist.png)\n")
    L.append("| situation | cycles | " + " | ".join(with_base) + " |")
    L.append("|" + "---|" * (2 + len(with_base)))
    for sit in situations:
        cells = [distance_cell(e["per_situation"].get(str(sit))) for e in with_base.values()]
        L.append(
            f"| {sit} {names.get(sit, '')} | {test_targets.get(sit, 0)} | "
            + " | ".join(cells)
            + " |"
        )
    return L


def _baseline_section(h: str, evals: dict[str, dict[str, Any]], names: dict[int, str]) -> list[str]:
    """The baselines subsection: the pooled table and the per situation x moving / standing
    tables (mean d(ζ,π*), normalised ED) with counts, held-out files."""
    L = [f"\n{h}# Baselines, moving and standing\n"]
    L += baseline_lines(evals)
    return L + motion_section(evals, names, "Held-out cycles")


def _weights_drive_lines(
    rel: str,
    evals: dict[str, dict[str, Any]],
    buf: Buffer,
    drives: np.ndarray,
    features: list[str],
    fig_dir: Path,
) -> list[str]:
    """Plots the weights per cycle along the held-out drive with most cycles (``drives``: the
    drive id of each held-out cycle, shape (cycles,)) and returns its caption and link; nothing
    without held-out cycles."""
    if not len(drives):
        return []
    ids, counts = np.unique(drives, return_counts=True)
    longest = int(ids[np.argmax(counts)])
    plot_weights_per_cycle(
        evals,
        list(evals),
        ("drive_id", longest),
        features,
        fig_dir / "real_weights_drive.png",
        "time in the drive (s); filtered cycles left out",
        f"log10 θ per cycle, held-out drive {longest}",
    )
    attrs = [d for d in buf.manifest.get("scenarios", []) if int(d["drive_id"]) == longest]
    what = attrs[0]["name"] if attrs else str(longest)
    return [
        f"Weights per cycle along the held-out drive with most cycles ({what}):\n",
        f"![weights along a drive]({rel}/real_weights_drive.png)\n",
    ]


def _weight_table_lines(
    evals: dict[str, dict[str, Any]],
    situations: list[int],
    names: dict[int, str],
    features: list[str],
) -> list[str]:
    """The tables of median log10 θ per feature and of its variability per situation."""
    L = ["| feature | " + " | ".join(evals) + " |"]
    L.append("|" + "---|" * (1 + len(evals)))
    for i, fname in enumerate(features):
        cells = [
            fmt(float(np.median(np.log10(np.maximum(e["arrays"]["theta_raw"][:, i], 1e-12)))), 2)
            for e in evals.values()
        ]
        L.append(f"| {i} {fname} | " + " | ".join(cells) + " |")
    L.append(
        "\n(median log10 θ over the held-out cycles.) Variability, the mean over features of "
        "the std of log10 θ across a situation's cycles:\n"
    )
    L.append("| situation | " + " | ".join(evals) + " |")
    L.append("|" + "---|" * (1 + len(evals)))
    for sit in situations:
        cells = [
            fmt(e["per_situation"].get(str(sit), {}).get("log10_theta_std"), 2)
            for e in evals.values()
        ]
        L.append(f"| {sit} {names.get(sit, '')} | " + " | ".join(cells) + " |")
    return L


def _picture_count(real_dir: Path) -> int:
    """How many real cycles to draw: ``pictures`` of the run's ``config.json`` (default 4)."""
    return (
        int(json.loads((real_dir / "config.json").read_text())["config"].get("pictures", 4))
        if (real_dir / "config.json").exists()
        else 4
    )


def _cycle_lines(
    h: str,
    rel: str,
    real_dir: Path,
    evals: dict[str, dict[str, Any]],
    situations: list[int],
    names: dict[int, str],
    buf: Buffer,
    fig_dir: Path,
) -> list[str]:
    """The real-cycles subsection: a few held-out cycles of the method with the lowest test
    ED, each drawn in its scenario, with their captions."""
    count = _picture_count(real_dir)
    best = min(evals, key=lambda n: evals[n]["ed"]["mean"])
    picks = _pick_cycles(evals[best], situations, count)
    L: list[str] = []
    if picks:
        L.append(f"\n{h}# Real cycles\n")
        L.append(
            f"Held-out cycles re-planned in their own scenario (map: drivable area in blue, curbs "
            f"and static objects), the policy set coloured by value −θ·f under {best} (the method "
            "with the lowest test ED; its θ at that cycle), the human's next seconds in green, "
            "its projection into the set dashed red, the optimal policy black, the other recorded "
            "road users at that time as grey squares. Per situation, the cycle with the median "
            f"d(ζ, π*) of {best}.\n"
        )
    c = evals[best]["arrays"]
    for k, i in enumerate(picks):
        name = f"real_cycle_{k}.png"
        plot_buffer_cycle(
            buf, int(c["position"][i]), fig_dir / name, theta=c["theta_raw"][i], label=best
        )
        L.append(
            f"![real cycle {k}]({rel}/{name})\n\nSituation {int(c['situation'][i])} "
            f"({names.get(int(c['situation'][i]), '')}), d(ζ, π*) = "
            f"{float(c['optimal_distance'][i]):.2f} m.\n"
        )
    return L


def _run_time_lines(h: str, run_summary: dict[str, Any], buf: Buffer, methods: int) -> list[str]:
    """The run-time subsection from ``real_summary.json`` (``buf``: the buffer, whose cycles are
    counted when it was reused; ``methods``: how many were trained); nothing without timings."""
    t = run_summary.get("timings")
    if not t:
        return []
    L = [f"\n{h}# Run time\n"]
    build = run_summary.get("buffer", {})
    imported_s = float(run_summary.get("import", {}).get("seconds") or math.nan)
    import_s = float(t.get("import_s", math.nan))
    # A rerun reuses finished stages: say so rather than report their near-zero times.
    import_txt = (
        f"reused from an earlier run (it took {imported_s:.0f} s)"
        if import_s < 0.5 * imported_s
        else f"{import_s:.0f} s"
    )
    buffer_txt = (
        f"reused from an earlier run ({len(buf)} cycles)"
        if not build.get("cycles")
        else f"{t.get('buffer_s', math.nan):.0f} s ({build.get('cycles', 0)} cycles, "
        f"{build.get('cycles_per_s', math.nan):.1f} cycles/s with {build.get('workers')} "
        "workers)"
    )
    L.append(
        f"Import {import_txt}, buffer build {buffer_txt}, training and evaluation of "
        f"{methods} methods {t.get('train_evaluate_s', math.nan):.0f} s"
        + (
            f", closed loop among recorded traffic {t['closed_loop_s']:.0f} s"
            if "closed_loop_s" in t
            else ""
        )
        + (
            " (a finished training run is reused too)"
            if "reused" in import_txt + buffer_txt
            else ""
        )
        + ".\n"
    )
    return L


def real_section(real_dir: str | Path, fig_dir: Path, rel: str, level: int = 2) -> str:
    """The Markdown of the real-data section for ``real_dir`` (``dse real``'s output); plots go
    to ``fig_dir``, linked as ``rel/<name>.png``. ``level``: heading level of the section."""

    real_dir = Path(real_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    h = "#" * level
    evals, runs = _evaluations(real_dir)
    buffer = real_dir / "buffer"
    buf = Buffer(buffer)
    info = buf.info()
    names = buf.situation_names()
    features = list(buf.manifest.get("feature_names", [str(i) for i in range(15)]))
    test = load_cycles(buf, "test")
    base = evaluate_baseline(buffer, EvaluateConfig(), test)
    zero = score_cycles(torch.zeros((len(test), 15)), test)
    uniform_ed = float(zero["ed"][test.target].mean())
    with_base = {"baseline θ0": {**base["summary"], "arrays": base["arrays"]}, **evals}
    situations = sorted({int(s) for e in with_base.values() for s in e["per_situation"]})
    imported = json.loads((real_dir / "import" / "summary.json").read_text())
    summary_path = real_dir / "real_summary.json"
    run_summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}

    L: list[str] = [f"{h} Real human driving: NGSIM recordings (CommonRoad)\n"]
    L.append(CREDITS + "\n")
    L += _import_lines(buf, info, imported)
    test_targets = {s: int((base["arrays"]["situation"] == s).sum()) for s in situations}
    L += _situation_count_lines(names, info, imported, test_targets)

    plot_ed_curves(
        {n: runs[n] for n in learned(evals)},
        fig_dir / "real_ed_curves.png",
        "real drives: ED over epochs (solid: held-out files, dashed: train)",
        legend_size=8,
    )
    demo_distance = float(np.mean(base["arrays"]["demo_distance"]))
    L += _ed_lines(h, rel, with_base, uniform_ed, demo_distance)
    width = plot_histograms(with_base, situations, fig_dir / "real_optimal_hist.png", names)
    L += _distance_lines(h, rel, with_base, situations, names, test_targets, width)
    L += _baseline_section(h, evals, names)

    L.append(f"\n{h}# Reward weights\n")
    _plot_weight_means(evals, situations, names, features, fig_dir / "real_weights.png")
    L.append(
        "Mean log10 θ (raw features) over the held-out cycles of each situation, per method; the "
        "linear methods give one θ (per situation for piirl-situation, per inferred cluster for "
        "pilirl), the encoders one per cycle.\n"
    )
    L.append(f"![weights]({rel}/real_weights.png)\n")
    L += _weights_drive_lines(rel, evals, buf, base["arrays"]["drive_id"], features, fig_dir)
    L += _weight_table_lines(evals, situations, names, features)
    L += _cycle_lines(h, rel, real_dir, evals, situations, names, buf, fig_dir)
    L += traffic_section(real_dir / CLOSED_LOOP_DIR, fig_dir.parent, level + 1)
    L += _run_time_lines(h, run_summary, buf, len(evals))
    return "\n".join(L) + "\n"


def write_real_report(real_dir: str | Path, out: str | Path | None = None) -> Path:
    """Writes the real-data section as its own Markdown file (default ``REAL_DIR/report.md``,
    plots in ``REAL_DIR/report_files/``) and the same as one self-contained page
    (``report.html``, :func:`dse.report.html.write_html_page`); returns the Markdown path."""
    real_dir = Path(real_dir)
    md = Path(out) if out is not None else real_dir / "report.md"
    fig_dir = md.parent / (md.stem + "_files")
    text = real_section(real_dir, fig_dir, fig_dir.name, level=1)
    md.write_text(text)
    write_html_page(md)
    return md
