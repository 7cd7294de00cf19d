"""The report's baseline tables (issue 12, DESIGN.md "Evaluation"): every learned method beside
the buffer's hand-tuned theta0, a uniform choice, the demonstration floor and the direct-search
theta, pooled and per situation x {moving, standing} with counts, from the ``baselines`` and
``per_situation_motion`` blocks of the evaluations (:mod:`dse.eval.baselines`)."""

from __future__ import annotations

from typing import Any

from dse.irl.registry import BASELINES, DIRECT_SEARCH
from dse.util.fmt import fmt

__all__ = [
    "BASELINE_LABELS",
    "baseline_lines",
    "learned",
    "motion_lines",
    "motion_section",
]

#: Column / row labels of the baselines, in :data:`dse.irl.registry.BASELINES` order.
BASELINE_LABELS = {
    "theta0": "θ0",
    "uniform": "uniform",
    "floor": "floor",
    "direct_search": "direct search",
}
MOTION_KEYS = ("all", "moving", "standing")


def learned(evals: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The evaluations of learned methods (a direct-search run is the baseline column)."""
    return {n: e for n, e in evals.items() if e.get("method") != DIRECT_SEARCH}


def _reference(evals: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The baselines block of the first evaluation that has one ({} for none)."""
    return next((e["baselines"] for e in evals.values() if "baselines" in e), {})


def _columns(evals: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Label -> motion table (``per_situation_motion``) of every baseline, then every learned
    method."""
    ref = _reference(evals)
    cols = {
        BASELINE_LABELS[k]: ref[k].get("per_situation_motion", {}) for k in BASELINES if k in ref
    }
    cols.update({n: e.get("per_situation_motion", {}) for n, e in learned(evals).items()})
    return cols


def _ratio(x: float | None) -> str:
    return fmt(x, 2) + " ×" if x is not None else "n/a"


def baseline_lines(evals: dict[str, dict[str, Any]]) -> list[str]:
    """The table of baselines and methods pooled over the evaluated split: cycles, ED, NLL,
    mean d(ζ,π*), ratios to θ0 and to direct search, normalised ED; and where the direct-search
    θ came from."""
    ref = _reference(evals)
    if not ref:
        return []
    L = [
        "Baselines beside every method, on the same cycles: θ0, the buffer's hand-tuned weights; "
        "uniform, θ = 0 (every valid policy alike: no optimal policy, its ED stands in "
        "brackets); floor, the closest valid policy (the least distance any reward can reach); "
        "direct search, the best single fixed θ found by CMA-ES on the *training* split's mean "
        "d(ζ, π*). Ratios < 1: better than that baseline; normalised ED = (ED − floor) / "
        "(ED_uniform − floor): 0 at the floor, 1 no better than uniform.\n"
    ]
    L.append(
        "| | cycles | ED (m) | NLL | mean d(ζ,π*) (m) | ED / θ0 | d / θ0 | ED / direct search "
        "| d / direct search | normalised ED |"
    )
    L.append("|---|---|---|---|---|---|---|---|---|---|")
    rows = [(BASELINE_LABELS[k], ref[k]) for k in BASELINES if k in ref]
    rows += [(n, e) for n, e in learned(evals).items()]
    for name, e in rows:
        pooled = e.get("per_situation_motion", {}).get("all", {}).get("all", {})
        ed = e["ed"]["mean"] if isinstance(e.get("ed"), dict) else e.get("ed")
        nll = e["nll"]["mean"] if isinstance(e.get("nll"), dict) else e.get("nll")
        d = pooled.get("optimal_distance")
        L.append(
            f"| {name} | {pooled.get('cycles', e.get('cycles', 'n/a'))} | {fmt(ed)} | "
            f"{fmt(nll, 2)} | {fmt(d) if d is not None else f'({fmt(ed)})'} | "
            f"{_ratio(pooled.get('ed_vs_theta0'))} | "
            f"{_ratio(pooled.get('optimal_distance_vs_theta0'))} | "
            f"{_ratio(pooled.get('ed_vs_direct_search'))} | "
            f"{_ratio(pooled.get('optimal_distance_vs_direct_search'))} | "
            f"{fmt(pooled.get('normalised_ed'), 2)} |"
        )
    ds = ref.get("direct_search", {})
    if ds:
        fitted = ds.get("fitted_on", {})
        L.append(
            f"\nDirect search: {ds.get('source', 'n/a')}; fitted on the {fitted.get('split', '?')} "
            f"split of `{fitted.get('buffer', '?')}` ({fitted.get('cycles', '?')} cycles, "
            f"{ds.get('evaluations', '?')} evaluations, {fmt(ds.get('seconds'), 0)} s): train "
            f"d(ζ,π*) {fmt(ds.get('train_optimal_distance'))} m against θ0's "
            f"{fmt(ds.get('theta0_train_optimal_distance'))} m.\n"
        )
    return L


def _cell(group: dict[str, Any], key: str) -> str:
    value = group.get(key)
    if value is None and key == "optimal_distance" and group.get("ed") is not None:
        return f"({fmt(group['ed'])})"  # uniform: no optimal policy, its ED
    return fmt(value, 2 if key == "normalised_ed" else 3)


def motion_lines(
    evals: dict[str, dict[str, Any]], names: dict[int, str], key: str = "optimal_distance"
) -> list[str]:
    """Per situation x {all, moving, standing}: the cycle count and ``key`` (mean d(ζ,π*), or
    ``"normalised_ed"``) of every baseline and learned method."""
    cols = _columns(evals)
    if not cols:
        return []
    sits = sorted({k for table in cols.values() for k in table if k != "all"}, key=int)
    L = ["| situation | cycles | " + " | ".join(cols) + " |"]
    L.append("|" + "---|" * (2 + len(cols)))
    for sit in [*sits, "all"]:
        label = "all situations" if sit == "all" else f"{sit} {names.get(int(sit), '')}"
        for motion in MOTION_KEYS:
            groups = [table.get(sit, {}).get(motion, {}) for table in cols.values()]
            count = next((g["cycles"] for g in groups if "cycles" in g), 0)
            if not count:
                continue
            cells = [_cell(g, key) if g.get("cycles") else "n/a" for g in groups]
            L.append(f"| {label}, {motion} | {count} | " + " | ".join(cells) + " |")
    return L


def motion_section(
    evals: dict[str, dict[str, Any]], names: dict[int, str], cycles: str
) -> list[str]:
    """The per situation x moving / standing tables with counts (mean d(ζ,π*), normalised ED)
    of every baseline and method; ``cycles`` names the cycles (e.g. "Test cycles")."""
    rule = next((e["motion_rule"] for e in evals.values() if "motion_rule" in e), "")
    L = [
        f"\n{cycles} per situation, split by motion ({rule}). Mean d(ζ, π*) in m (uniform: its "
        "ED in brackets):\n"
    ]
    L += motion_lines(evals, names)
    L.append("\nNormalised ED, (ED − floor) / (ED_uniform − floor):\n")
    L += motion_lines(evals, names, "normalised_ed")
    return L
