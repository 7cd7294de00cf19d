"""Evaluation of trained reward models on a buffer split (``dse evaluate``), the paper's
Section VII: expected distance, distance of each method's optimal policy to the human per test
segment and situation, the weights predicted per cycle, and, for a buffer of expert drives,
agreement with the hidden reward theta*.

The optimal policy of a method at a cycle is the argmax of ``-theta . f`` over the valid
policies of the *buffered* policy set (the set does not depend on theta, so no replanning is
needed); its distance to the human is the buffer's ``d(zeta, pi)`` of that policy.

Beside the method, every summary scores the baselines of :mod:`dse.eval.baselines` on the same
buffer and split (theta0, uniform, floor, and direct search fitted on the training split of the
run's training buffer) and reports standing and moving cycles apart, per situation, with counts.

Outputs in ``RUN_DIR/evaluation/``: ``summary.json`` and ``cycles.npz`` (per target cycle:
position, segment_id, situation, drive_id, time_s, theta_raw (n, 15), ed, nll, optimal,
optimal_distance, demo_distance, standing; per baseline ``<name>_ed`` and
``<name>_optimal_distance``; with ``expert``: expert_optimal, evd, match), and
``direct_search.json`` where the direct-search theta was fitted here; ``inputs.sha256``, the
digest of what the evaluation was computed from (the run folder's files, the evaluated buffer's
manifest and index, the direct-search theta, the options, the installed package's code): with
``reuse`` (``dse real``'s resume) an evaluation whose inputs match is read back, not computed.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dse.data.buffer import SITUATIONS, SPLITS, Buffer
from dse.eval.baselines import (
    MOTION_RULE,
    DirectSearchCache,
    baseline_cycles,
    baselines_block,
    check_same_planner,
    direct_search_source,
    motion_table,
    standing_cycles,
    theta0_source,
    training_buffer,
)
from dse.irl.base import score_cycles
from dse.irl.data import CycleData, load_cycles, no_demonstration_error
from dse.irl.direct_search import DirectSearchConfig, DirectSearchResult, buffer_fingerprint
from dse.irl.maths import NUM_FEATURES, optimal_index
from dse.irl.pidirl import PIDIRL
from dse.irl.registry import DIRECT_SEARCH
from dse.irl.stream import open_stream
from dse.irl.train import load_model
from dse.sim.expert import hidden_theta, theta_for, theta_star_from_manifest
from dse.util.config import write_config
from dse.util.io import read_json, tree_digest
from dse.util.workers import Executor

__all__ = [
    "EVAL_DIR",
    "INPUTS_FILE",
    "EvaluateConfig",
    "ed_reduction",
    "evaluate_baseline",
    "evaluate_run",
    "evaluate_runs",
    "evaluate_scores",
    "expert_metrics",
    "load_evaluation",
    "summarize",
]

EVAL_DIR = "evaluation"
#: The digest of an evaluation's inputs, written last (beside summary.json and cycles.npz).
INPUTS_FILE = "inputs.sha256"


@dataclass(frozen=True)
class EvaluateConfig:
    """Options of ``dse evaluate``."""

    split: str = "test"
    buffer: Path | None = None  # None: the buffer the run was trained on
    expert: bool = False  # the buffer holds expert drives under dse.sim.expert.hidden_theta()
    match_threshold_m: float = 0.5  # an optimal policy "matches" the expert within this d(zeta,pi)
    history: int | None = None  # pidirl: override the model's history h
    threads: int = 1
    #: 0: the split in memory; MB: read in windows of whole drives of at most MB megabytes
    #: (dse.irl.stream), the same summary. The direct-search baseline, where it is fitted
    #: during the evaluation, still loads the training split whole.
    stream_mb: float = 0.0
    # Objective evaluations of the direct-search baseline where it is fitted during evaluation.
    direct_search_budget: int = DirectSearchConfig.budget
    progress: bool = True  # progress bar of a direct search fitted here

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise ValueError(
                f"EvaluateConfig.split must be one of {sorted(SPLITS)}, got {self.split!r}"
            )
        if not (math.isfinite(self.match_threshold_m) and self.match_threshold_m > 0):
            raise ValueError(
                f"EvaluateConfig.match_threshold_m must be positive, got {self.match_threshold_m}"
            )
        if self.history is not None and self.history < 1:
            raise ValueError(f"EvaluateConfig.history must be >= 1, got {self.history}")
        if self.threads < 1:
            raise ValueError(f"EvaluateConfig.threads must be >= 1, got {self.threads}")
        if not (math.isfinite(self.stream_mb) and self.stream_mb >= 0):
            raise ValueError(f"EvaluateConfig.stream_mb must be >= 0, got {self.stream_mb}")
        b = self.direct_search_budget
        if isinstance(b, bool) or not isinstance(b, int) or b < 1:
            raise ValueError(
                f"EvaluateConfig.direct_search_budget must be a positive integer, got {b!r}"
            )

    def direct_search_config(self) -> DirectSearchConfig:
        """The options of a direct search fitted during this evaluation."""
        return DirectSearchConfig(
            budget=self.direct_search_budget, threads=self.threads, progress=self.progress
        )


def _stats(x: np.ndarray) -> dict[str, float]:
    return {
        "cycles": len(x),
        "mean": float(np.mean(x)) if len(x) else math.nan,
        "std": float(np.std(x)) if len(x) else math.nan,
        "median": float(np.median(x)) if len(x) else math.nan,
    }


def expert_metrics(
    data: CycleData,
    optimal: torch.Tensor,
    threshold_m: float,
    theta_raw: torch.Tensor | None = None,
) -> dict[str, np.ndarray]:
    """Per cycle: the optimal policy under the hidden theta*(situation) (raw features), the
    expected value difference ``EVD = V*(pi*_E) - V*(pi*_method) >= 0`` under theta* (the
    buffer manifest's ``expert.theta_star`` where it has one, else ``hidden_theta()``),
    ``match``: the method's optimal policy lies within ``threshold_m`` of the expert's recorded
    trajectory (the buffer's d(zeta, pi), zeta being the expert's drive), ``agree``: it is
    theta*'s choice, and with ``theta_raw`` (n, 15) ``theta_cos``, the cosine similarity of the
    method's weights to theta* (raw features; the scale of theta is not identifiable)."""

    # The truth the buffer's demonstrations were chosen with (its manifest), else the one the
    # expert drives under by default.
    truth = theta_star_from_manifest(Buffer(data.buffer).manifest) or hidden_theta()
    # The expert drove each course piece under that piece's theta*: its (hindsight) label, not
    # the online one the models read.
    truth_situation = (
        data.situation if data.situation_hindsight is None else data.situation_hindsight
    )
    th = np.stack([theta_for(truth, int(s)) for s in truth_situation.numpy()])
    theta_star = torch.from_numpy(th.astype(np.float32))
    expert_opt = torch.cat(
        [
            optimal_index(theta_star[lo:hi], data.features[lo:hi], data.valid[lo:hi])
            for lo, hi in ((lo, min(lo + 256, len(data))) for lo in range(0, len(data), 256))
        ]
    )

    def value(idx: torch.Tensor) -> torch.Tensor:
        """V*(pi) = -theta* . f(pi) of the policies ``idx`` (n,)."""
        f = data.features.gather(1, idx.view(-1, 1, 1).expand(-1, 1, NUM_FEATURES)).squeeze(1)
        return -(f * theta_star).sum(1)

    evd = (value(expert_opt) - value(optimal)).numpy()
    opt_d = data.distance.gather(1, optimal.view(-1, 1)).squeeze(1).numpy()
    out = {
        "expert_optimal": expert_opt.numpy(),
        "evd": evd,
        "match": opt_d <= threshold_m,
        "agree": (expert_opt == optimal).numpy(),
    }
    if theta_raw is not None:
        out["theta_cos"] = torch.cosine_similarity(theta_raw.double(), theta_star.double()).numpy()
    return out


def summarize(
    name: str,
    cycles: dict[str, np.ndarray],
    metrics: list[dict[str, float]] | None = None,
    extras: Sequence[str] = (),
) -> dict[str, Any]:
    """The summary of per-target-cycle arrays ``cycles``: means overall, per segment and per
    situation, the ED curve reduction (from ``metrics`` rows), the expert block and, under
    ``extra_scores``, the method's own ``extras`` (``RewardModel.score_extras``)."""
    seg, sit = cycles["segment_id"], cycles["situation"]
    out: dict[str, Any] = {
        "method": name,
        "cycles": len(seg),
        "ed": _stats(cycles["ed"]),
        "nll": _stats(cycles["nll"]),
        "optimal_distance": _stats(cycles["optimal_distance"]),
        "demo_distance": _stats(cycles["demo_distance"]),
        "per_segment": {},
        "per_situation": {},
    }
    if extras:
        out["extra_scores"] = {k: _stats(cycles[k]) for k in extras}
    for s in np.unique(seg):
        m = seg == s
        out["per_segment"][str(int(s))] = {
            "situation": int(sit[m][0]),
            "optimal_distance": _stats(cycles["optimal_distance"][m]),
            "ed": _stats(cycles["ed"][m]),
            "log10_theta_std": float(np.log10(cycles["theta_raw"][m]).std(0).mean()),
        }
    for s in np.unique(sit):
        m = sit == s
        out["per_situation"][str(int(s))] = {
            "name": SITUATIONS.get(int(s), str(s)),
            "optimal_distance": _stats(cycles["optimal_distance"][m]),
            "ed": _stats(cycles["ed"][m]),
            "log10_theta_std": float(np.log10(cycles["theta_raw"][m]).std(0).mean()),
        }
    if "evd" in cycles:
        out["expert"] = {
            "match_rate": float(np.mean(cycles["match"])),
            "argmax_agreement": float(np.mean(cycles["agree"])),
            "evd": _stats(cycles["evd"]),
            "theta_cos": float(np.mean(cycles["theta_cos"])),
            "per_situation": {
                str(int(s)): {
                    "match_rate": float(np.mean(cycles["match"][sit == s])),
                    "evd_mean": float(np.mean(cycles["evd"][sit == s])),
                    "theta_cos": float(np.mean(cycles["theta_cos"][sit == s])),
                }
                for s in np.unique(sit)
            },
        }
    if metrics:
        out["curve"] = ed_reduction(metrics)
    return out


def ed_reduction(metrics: list[dict[str, float]]) -> dict[str, float]:
    """ED reduction in % of the training curve, for train and test: from epoch 0 (the random
    initialisation, the first point of the paper's curve) and from epoch 1, to the last epoch."""
    out: dict[str, float] = {"epochs": float(metrics[-1]["epoch"])}
    for split in ("train", "test"):
        key = f"{split}_ed"
        if key not in metrics[0]:
            continue
        first, last = metrics[0][key], metrics[-1][key]
        out[f"{split}_ed_first"] = first
        out[f"{split}_ed_last"] = last
        out[f"{split}_reduction_pct"] = 100.0 * (first - last) / first if first > 0 else math.nan
        if len(metrics) > 1:
            e1 = metrics[1][key]
            out[f"{split}_reduction_from_epoch1_pct"] = (
                100.0 * (e1 - last) / e1 if e1 > 0 else math.nan
            )
    return out


def evaluate_scores(
    data: CycleData,
    s: dict[str, torch.Tensor],
    config: EvaluateConfig,
    extras: Sequence[str] = (),
) -> dict[str, np.ndarray]:
    """Per-target-cycle arrays from a model's online scores ``s`` (``RewardModel.score``), the
    method's ``extras`` (``RewardModel.score_extras``) among them."""
    t = data.target
    theta_raw = s["theta_raw"]
    rows = torch.arange(len(data))
    demo_d = data.distance[rows, data.demo_index]
    cycles = {
        "position": data.position[t].numpy(),
        "segment_id": data.segment_id[t].numpy(),
        "situation": data.situation[t].numpy(),
        "drive_id": data.drive_id[t].numpy(),
        "time_s": data.time_s[t].numpy(),
        "theta_raw": theta_raw[t].numpy(),
        "ed": s["ed"][t].numpy(),
        "nll": s["nll"][t].numpy(),
        "optimal": s["optimal"][t].numpy(),
        "optimal_distance": s["optimal_distance"][t].numpy(),
        "demo_distance": demo_d[t].numpy(),
        # The method's own extra scores (PILIRL: its posterior and paper-rule figures).
        **{k: s[k][t].numpy() for k in extras},
    }
    if config.expert:
        e = expert_metrics(data, s["optimal"], config.match_threshold_m, theta_raw)
        cycles.update({k: v[t.numpy()] for k, v in e.items()})
    return cycles


def evaluate_baseline(
    buffer: str | Path, config: EvaluateConfig, data: CycleData | None = None
) -> dict[str, Any]:
    """The buffer's hand-tuned theta0 (the planner that recorded it) as a reference method."""
    buf = Buffer(buffer)
    data = data if data is not None else load_cycles(buf, config.split)
    theta0 = torch.tensor(buf.manifest["theta0"], dtype=torch.float32).expand(len(data), -1)
    s = {**score_cycles(theta0, data), "theta_raw": theta0}
    cycles = evaluate_scores(data, s, config)
    return {"summary": summarize("baseline", cycles), "arrays": cycles}


def _eval_buffer(config: EvaluateConfig, meta: dict[str, Any]) -> tuple[Buffer, Buffer | None]:
    """The buffer to evaluate on and the run's training buffer (None where it is gone); raises
    ValueError when the two were built with other planner parameters."""
    trained_on = training_buffer(meta)
    path = Path(config.buffer if config.buffer is not None else meta["buffer"])
    if trained_on is not None and path.resolve() == trained_on.root.resolve():
        return trained_on, trained_on  # one buffer: opened once (reading its index takes s)
    buffer = Buffer(path)
    if trained_on is not None:
        check_same_planner(trained_on, buffer)
    return buffer, trained_on


def _direct_search(
    run: Path, meta: dict[str, Any], trained_on: Buffer | None, cache: DirectSearchCache
) -> tuple[DirectSearchResult | None, dict[str, Any]]:
    """The direct-search theta of the run's training buffer and its summary entries."""
    if meta.get("method") == DIRECT_SEARCH:
        cache.add_run(run)
    if trained_on is None:
        return None, {"source": f"unavailable: training buffer {meta.get('buffer')} not found"}
    result, source = cache.get(trained_on.root, run / EVAL_DIR)
    return result, direct_search_source(result, source)


def _curve_relative(
    curve: dict[str, float], train_ref: dict[str, float] | None, test_ref: dict[str, Any] | None
) -> dict[str, float | None]:
    """The last epoch's ED of the training curve relative to theta0 and to direct search, and
    normalised, on the training split (references of the direct search) and the test split
    (this evaluation's baselines, when it is the test split of the training buffer)."""
    out: dict[str, float | None] = {}
    refs = {"train": train_ref, "test": test_ref}
    for split, ref in refs.items():
        last = curve.get(f"{split}_ed_last")
        if last is None or ref is None:
            continue
        for name in ("theta0", "direct_search"):
            base = ref.get(f"{name}_ed")
            out[f"{split}_ed_last_vs_{name}"] = last / base if base else None
        span = ref["uniform_ed"] - ref["floor_distance"]
        out[f"{split}_normalised_ed_last"] = (
            (last - ref["floor_distance"]) / span if span > 0 else None
        )
    return out


def _score_split(
    model: Any,
    buffer: Buffer,
    config: EvaluateConfig,
    thetas: tuple[np.ndarray, np.ndarray | None],
) -> tuple[dict[str, np.ndarray], dict[str, dict[str, np.ndarray]], dict[str, Any] | None]:
    """The model's per-target-cycle arrays on ``config.split``, the baselines' (``thetas``:
    theta0 and the direct-search theta or None) and the stream's record (None in memory). In
    windows of whole drives with ``config.stream_mb`` (a model reads across cycles only within
    a drive), concatenated in the in-memory order; else the split in memory as one window."""
    subset = model.subset if isinstance(model, PIDIRL) else None
    rule = model.subset_rule if isinstance(model, PIDIRL) else "stride"
    stream = None
    windows: Iterable[tuple[int, CycleData]]
    if config.stream_mb:
        cap = int(config.stream_mb * 1e6)
        where = "EvaluateConfig.stream_mb"
        stream = open_stream(
            buffer, config.split, cap, subset=subset, subset_rule=rule, where=where
        )
        windows = stream.read()  # one window alive at a time
    else:
        windows = [(0, load_cycles(buffer, config.split, subset=subset, subset_rule=rule))]
    parts: list[dict[str, np.ndarray]] = []
    ref_parts: list[dict[str, dict[str, np.ndarray]]] = []
    for _, data in windows:
        s = model.score(data, config.history)
        parts.append(evaluate_scores(data, s, config, model.score_extras))
        ref_parts.append(baseline_cycles(data, *thetas))
        del data, s
    if stream is not None and sum(len(p["ed"]) for p in parts) == 0:
        raise no_demonstration_error(buffer, config.split, len(stream))
    cycles = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    refs = {
        name: {k: np.concatenate([r[name][k] for r in ref_parts]) for k in ref_parts[0][name]}
        for name in ref_parts[0]
    }
    return cycles, refs, None if stream is None else stream.meta()


def _with_baselines(
    summary: dict[str, Any],
    cycles: dict[str, np.ndarray],
    refs: dict[str, dict[str, np.ndarray]],
    buffer: Buffer,
    ds: tuple[DirectSearchResult | None, dict[str, Any]],
    same_test_split: bool,
    theta0_src: dict[str, Any],
) -> None:
    """Adds the baselines (``refs``: their per-cycle arrays; ``theta0_src``: where theta0 came
    from), the per situation x moving / standing table and the ratios to ``summary``, and the
    per-cycle baseline arrays and standing flags to ``cycles``."""
    cycles["standing"] = standing_cycles(buffer, cycles["position"])
    result, ds_src = ds
    for name, arrays in refs.items():
        cycles[f"{name}_ed"] = arrays["ed"]
        cycles[f"{name}_optimal_distance"] = arrays["optimal_distance"]
    names = buffer.situation_names()
    sit, standing = cycles["situation"], cycles["standing"]
    table = motion_table(cycles, sit, standing, refs, names)
    sources = {"theta0": theta0_src, "direct_search": ds_src}
    sources["uniform"] = {"source": "theta = 0: every valid policy alike; d(ζ,π*) undefined"}
    sources["floor"] = {"source": "the closest valid policy of every cycle"}
    block = baselines_block(refs, sit, standing, names, sources)
    summary["motion_rule"] = MOTION_RULE
    summary["per_situation_motion"] = table
    summary["relative"] = table["all"]["all"]
    summary["baselines"] = block
    if "curve" in summary:
        pooled = {f"{k}_ed": v["ed"] for k, v in block.items()}
        test_ref = {**pooled, "floor_distance": block["floor"]["ed"]} if same_test_split else None
        train_ref = None if result is None else result.train_reference
        summary["curve"].update(_curve_relative(summary["curve"], train_ref, test_ref))


def _inputs_digest(
    run: Path,
    config: EvaluateConfig,
    buffer: Buffer,
    trained_on: Buffer | None,
    ds: tuple[DirectSearchResult | None, dict[str, Any]],
) -> str:
    """What an evaluation's summary and per-cycle arrays are computed from: the direct-search
    theta by value, not where it was found (fitted now, or read from a cache or a run)."""
    result = ds[0]
    key = {
        "run": tree_digest(run, skip=(EVAL_DIR,)),
        "buffer": [str(buffer.root.resolve()), buffer_fingerprint(buffer)],
        "trained_on": None if trained_on is None else str(trained_on.root.resolve()),
        "direct_search": None if result is None else result.to_json(),
        "config": {k: v for k, v in asdict(config).items() if k != "progress"},
        "code": _package_digest(),
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()


@functools.cache
def _package_digest() -> str:
    """The installed package's Python files and extension (once per process)."""
    root = Path(__file__).resolve().parents[1]
    return tree_digest(root, skip=("include", "lib"), suffixes=(".py", ".so"))


def _stored_evaluation(out: Path, digest: str) -> dict[str, Any] | None:
    """The evaluation in ``out`` when it was computed from the inputs ``digest``, else None."""
    stamp = out / INPUTS_FILE
    try:
        if stamp.read_text().strip() != digest:
            return None
        summary = read_json(out / "summary.json")
        with np.load(out / "cycles.npz") as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, KeyError):
        return None
    return {**summary, "arrays": arrays}


def evaluate_run(
    run_dir: str | Path,
    config: EvaluateConfig | None = None,
    direct_search: DirectSearchCache | None = None,
    *,
    reuse: bool = False,
) -> dict[str, Any]:
    """Evaluates the model of a run folder on ``config.split``, with the baselines; writes and
    returns the summary (plus the per-cycle arrays under ``"arrays"`` in the return value).

    ``direct_search``: the direct-search thetas of this command invocation (one search per
    training buffer; a new cache where None). ``reuse``: read back the evaluation already in
    ``RUN/evaluation`` when its ``inputs.sha256`` matches (the summary says ``"reused": true``
    in the return value only)."""
    config = config or EvaluateConfig()
    torch.set_num_threads(config.threads)
    run = Path(run_dir)
    model, meta = load_model(run)
    buffer, trained_on = _eval_buffer(config, meta)
    cache = (
        direct_search
        if direct_search is not None
        else DirectSearchCache(config.direct_search_config())
    )
    ds = _direct_search(run, meta, trained_on, cache)
    out = run / EVAL_DIR
    digest = _inputs_digest(run, config, buffer, trained_on, ds)
    stored = _stored_evaluation(out, digest) if reuse else None
    if stored is not None:
        return {**stored, "reused": True}
    ds_theta = None if ds[0] is None else np.asarray(ds[0].theta)
    theta0, theta0_src = theta0_source(buffer)
    cycles, refs, stream = _score_split(model, buffer, config, (theta0, ds_theta))
    metrics_path = run / "metrics.json"
    metrics = read_json(metrics_path) if metrics_path.exists() else None
    summary = summarize(str(meta["method"]), cycles, metrics, model.score_extras)
    same = (
        config.split == "test"
        and trained_on is not None
        and trained_on.root.resolve() == buffer.root.resolve()
    )
    _with_baselines(summary, cycles, refs, buffer, ds, same, theta0_src)
    summary.update(
        {
            "run": str(run),
            "buffer": str(buffer.root),
            "split": config.split,
            "stream": stream,
            "epoch": int(meta.get("epoch", 0)),
            "history": getattr(model, "history", None)
            if config.history is None
            else config.history,
            "config": meta.get("direct_search", meta.get("config", {})),
        }
    )
    out.mkdir(exist_ok=True)
    (out / INPUTS_FILE).unlink(missing_ok=True)  # written again once the outputs are
    savez: Any = np.savez_compressed  # its stub types **kwds as allow_pickle
    savez(out / "cycles.npz", **cycles)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_config(config, out, name="evaluate_config.json", command="evaluate", run=str(run))
    (out / INPUTS_FILE).write_text(digest + "\n")
    return {**summary, "arrays": cycles}


def _evaluate_job(
    job: tuple[str, EvaluateConfig, DirectSearchConfig, dict[str, tuple[DirectSearchResult, str]]],
) -> tuple[str, dict[str, Any]]:
    """One run of :func:`evaluate_runs` (module-level: it runs in worker processes and Ray
    tasks); its summary without the per-cycle arrays (they are in its cycles.npz)."""
    run, config, search, found = job
    summary = evaluate_run(run, config, DirectSearchCache(search, found))
    summary.pop("arrays")
    return run, summary


def evaluate_runs(
    runs: Sequence[str | Path],
    config: EvaluateConfig | None = None,
    *,
    workers: int = 1,
    executor: Executor | None = None,
) -> list[dict[str, Any]]:
    """:func:`evaluate_run` of every run, one run per unit of work on ``executor`` (default:
    local processes; ``workers`` 1: in this process, 0: one per CPU), each with
    ``config.threads`` torch threads; the summaries (without the arrays) in the order of
    ``runs``. The direct-search baseline of each training buffer is found first, here (a
    direct-search run among ``runs`` is it, else the cache or one search), and handed to every
    unit, so the summaries are those of one process whatever the executor."""
    config = config or EvaluateConfig()
    executor = executor or Executor()
    cache = DirectSearchCache(config.direct_search_config())
    for run in runs:
        cache.add_run(Path(run))
    checked: set[tuple[str, str]] = set()  # (training buffer, evaluated buffer) pairs
    for run in runs:
        _, meta = load_model(Path(run))
        trained = meta.get("buffer")
        evaluated = config.buffer if config.buffer is not None else meta["buffer"]
        pair = (str(Path(trained).resolve()) if trained else "", str(Path(evaluated).resolve()))
        if pair in checked:  # opening a buffer reads its whole index: once per pair
            continue
        checked.add(pair)
        # Refuses a buffer of other planner parameters before any unit starts.
        _, trained_on = _eval_buffer(config, meta)
        if trained_on is not None:
            cache.get(trained_on.root, Path(run) / EVAL_DIR)
    jobs = [(str(r), config, cache.config, cache.found()) for r in runs]
    done = dict(
        executor.imap_unordered(_evaluate_job, jobs, workers, [str(r) for r in runs], "evaluate")
    )
    return [done[str(r)] for r in runs]


def load_evaluation(run_dir: str | Path) -> dict[str, Any]:
    """A run's written evaluation: the summary plus ``"arrays"`` (the arrays of cycles.npz)."""
    out = Path(run_dir) / EVAL_DIR
    if not (out / "summary.json").exists():
        raise FileNotFoundError(f"{run_dir} has no evaluation; run `dse evaluate {run_dir}` first")
    summary = json.loads((out / "summary.json").read_text())
    with np.load(out / "cycles.npz") as z:
        summary["arrays"] = {k: z[k] for k in z.files}
    return summary
