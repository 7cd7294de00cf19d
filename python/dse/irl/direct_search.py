"""Direct search: the best single fixed theta a hand tuner could reach with one set of weights.

A derivative-free search (CMA-ES, PyPI ``cma``) on ``log theta`` minimises the training split's
mean optimal-policy distance ``d(zeta, pi*)`` over the target cycles, ``pi* = argmax`` of
``-theta . f`` over the valid policies (:func:`dse.irl.maths.optimal_index`). It starts from the
buffer's hand-tuned theta0 and is a *baseline*: a learned reward is worth adopting only where it
beats this (issue 12).

Search space: ``log theta = log theta0 + z - mean(z)``, ``z`` (15,) bounded by ``+-bound``. The
argmax is invariant to the scale of theta, so the mean of ``z`` is projected out (no flat
direction). The objective does not fix the scale; afterwards one factor ``temperature`` is fitted
on the training split's ``-log p(pi^D)`` (a 1-D golden-section search; ``NLL(c theta)`` is convex
in ``c``), which leaves every argmax unchanged and makes the expected distance ED of the found
theta meaningful.

Every candidate theta is scored over all target cycles at once: a population (L, 15) against the
features of a chunk of cycles, one matrix product ``(c * P, 15) @ (15, L)``, an argmax over the
policy axis; Python never loops over policies or cycles one at a time, and memory stays at one
chunk (``chunk * P * L`` floats).

``dse train BUFFER --method direct-search --out DIR`` writes a run folder in the model format of
a global PIIRL (``model.pt``: ``method`` ``"direct-search"``, a one-row ``log_theta``), so that
:func:`dse.irl.train.load_model`, ``dse evaluate`` and ``dse export`` (a JSON linear model) take
it like any run; plus ``config.json``, ``metrics.csv`` / ``metrics.json`` (one row per
generation, row 0 = theta0) and ``direct_search.json`` (:class:`DirectSearchResult`).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cma
import numpy as np
import torch
from tqdm import tqdm

from dse import _core
from dse.data.buffer import Buffer
from dse.irl.checkpoint_files import save_torch_file
from dse.irl.data import CycleData, load_cycles
from dse.irl.maths import NUM_FEATURES, FeatureScale
from dse.irl.piirl import PIIRL
from dse.irl.registry import DIRECT_SEARCH
from dse.irl.train import MODEL_KIND, MODEL_SCHEMA_VERSION, TrainConfig, load_model
from dse.util.config import write_config
from dse.util.io import atomic_open, atomic_write_json

__all__ = [
    "RESULT_FILE",
    "DirectSearchConfig",
    "DirectSearchResult",
    "buffer_fingerprint",
    "direct_search",
    "fit_direct_search",
    "load_direct_search",
    "mean_optimal_distance",
    "optimal_distances",
    "theta0_of",
    "train_direct_search",
]

RESULT_FILE = "direct_search.json"
TEMPERATURE_LOG_RANGE = 10.0  # the fitted factor lies in [e^-10, e^10]
TEMPERATURE_STEPS = 16  # golden-section steps: the log bracket shrinks to 20 * 0.618^16 ~ 0.01
TEMPERATURE_CYCLES = 1024  # target cycles the temperature is fitted on


@dataclass(frozen=True)
class DirectSearchConfig:
    """Options of ``dse train --method direct-search`` (all written to the run's config.json)."""

    method: str = DIRECT_SEARCH  # fixed: what config.json records, as for the learned methods
    budget: int = 400  # objective evaluations (candidate thetas scored), theta0's included
    popsize: int = 12  # CMA-ES population lambda (candidates per generation)
    sigma0: float = 1.0  # initial CMA-ES step in log theta (natural log: a factor e)
    bound: float = 8.0  # |z| <= bound per feature: theta within e^+-bound of theta0
    seed: int = 0  # the search's random numbers (numpy Generator; the global state is untouched)
    fit_temperature: bool = True  # fit the scale of theta on the training NLL afterwards
    chunk: int = 256  # cycles per vectorised pass
    threads: int = 2  # torch intra-op threads
    progress: bool = True  # tqdm progress bar

    def __post_init__(self) -> None:
        if self.method != DIRECT_SEARCH:
            raise ValueError(
                f"DirectSearchConfig.method must be {DIRECT_SEARCH!r}, got {self.method!r}"
            )
        for name in ("budget", "chunk", "threads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(
                    f"DirectSearchConfig.{name} must be a positive integer, got {value!r}"
                )
        if isinstance(self.popsize, bool) or not isinstance(self.popsize, int) or self.popsize < 2:
            raise ValueError(
                f"DirectSearchConfig.popsize must be an integer >= 2, got {self.popsize!r}"
            )
        for name in ("sigma0", "bound"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"DirectSearchConfig.{name} must be positive, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(
                f"DirectSearchConfig.seed must be a non-negative integer, got {self.seed!r}"
            )

    def same_search(self, other: DirectSearchConfig) -> bool:
        """Whether ``other`` finds the same theta (it may differ in threads, chunk, progress)."""
        keys = ("budget", "popsize", "sigma0", "bound", "seed", "fit_temperature")
        return all(getattr(self, k) == getattr(other, k) for k in keys)


@dataclass(frozen=True)
class DirectSearchResult:
    """What a search found, on the training split of ``buffer``.

    ``theta``: (15,) raw weights (temperature included); ``train_optimal_distance``: its mean
    d(zeta, pi*) over the ``train_cycles`` target cycles (m); ``train_reference``: mean train ED /
    d(zeta, pi*) of theta0, uniform (theta = 0), the floor (closest valid policy) and the found
    theta, the references of a learning curve on the training split."""

    theta: tuple[float, ...]
    theta0: tuple[float, ...]
    train_optimal_distance: float
    theta0_train_optimal_distance: float
    train_reference: dict[str, float]
    train_cycles: int
    evaluations: int
    generations: int
    temperature: float
    stop: str
    seconds: float
    buffer: str
    config: DirectSearchConfig
    split: str = "train"
    #: :func:`buffer_fingerprint` of the buffer it was fitted on ("" in results written before):
    #: a cached result is reused only for the same buffer contents, not just the same path.
    buffer_fingerprint: str = ""

    def to_json(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["config"] = dataclasses.asdict(self.config)
        return out

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> DirectSearchResult:
        try:
            values = {**d, "config": DirectSearchConfig(**d["config"])}
            values["theta"] = tuple(float(x) for x in d["theta"])
            values["theta0"] = tuple(float(x) for x in d["theta0"])
            return cls(**values)
        except (KeyError, TypeError) as err:
            raise ValueError(f"not a direct-search result: {err}") from None


def buffer_fingerprint(buffer: Buffer) -> str:
    """SHA-256 of the buffer's manifest (parameters, the content digests of its scenario and
    drives, code version) and of its index (every cycle's split, labels, segment, drive,
    filtered flag): what a cached search result must match to be reused. Cheap (no shard data
    is read); a build from other drives or with other parameters changes the manifest."""
    h = hashlib.sha256((buffer.root / "manifest.json").read_bytes())
    for name in sorted(buffer.index):
        h.update(name.encode())
        h.update(np.ascontiguousarray(buffer.index[name]).tobytes())
    return h.hexdigest()


def theta0_of(buffer: Buffer) -> np.ndarray:
    """The buffer manifest's theta0 (15,) float64, else ``dse._core.default_theta()``."""
    theta0 = np.asarray(buffer.manifest.get("theta0", _core.default_theta()), dtype=np.float64)
    if theta0.shape != (NUM_FEATURES,) or not np.all(np.isfinite(theta0)) or np.any(theta0 < 0):
        raise ValueError(
            f"direct search: buffer {buffer.root}: theta0 must be 15 finite non-negative weights, "
            f"got {theta0.tolist()}"
        )
    return theta0


@torch.no_grad()
def optimal_distances(
    theta: torch.Tensor, data: CycleData, idx: torch.Tensor | None = None, chunk: int = 256
) -> torch.Tensor:
    """d(zeta, pi*) (len(idx), L) of each cycle ``idx`` of ``data`` (default: its target
    cycles) under each of ``theta`` (L, 15) raw weights; ``pi*`` the argmax of ``-theta . f``
    over the valid policies (a cycle without a demonstration gets its buffered zero distances'
    value: mask it with ``data.target``). Chunked over cycles: one ``(c * P, 15) @ (15, L)``
    product per chunk."""
    if theta.ndim != 2 or theta.shape[1] != NUM_FEATURES:
        raise ValueError(f"optimal_distances(): theta must be (L, 15), got {tuple(theta.shape)}")
    idx = data.target_indices if idx is None else idx
    th = theta.to(torch.float32).T.contiguous()  # (15, L)
    out = torch.empty(len(idx), theta.shape[0])
    for lo in range(0, len(idx), chunk):
        rows = idx[lo : lo + chunk]
        f, v, d = data.features[rows], data.valid[rows], data.distance[rows]
        c, p = v.shape
        logits = -(f.reshape(c * p, NUM_FEATURES) @ th).reshape(c, p, -1)
        logits = logits.masked_fill(~v.unsqueeze(-1), float("-inf"))
        best = logits.argmax(1)  # (c, L), maths.optimal_index per candidate
        out[lo : lo + len(rows)] = d.gather(1, best)
    return out


def mean_optimal_distance(theta: torch.Tensor, data: CycleData, chunk: int = 256) -> torch.Tensor:
    """Mean d(zeta, pi*) (L,) over the target cycles of ``data`` of each of ``theta`` (L, 15)
    raw weights (:func:`optimal_distances`; summed in float64 chunk by chunk)."""
    if theta.ndim != 2 or theta.shape[1] != NUM_FEATURES:
        raise ValueError(
            f"mean_optimal_distance(): theta must be (L, 15), got {tuple(theta.shape)}"
        )
    targets = data.target_indices
    if len(targets) == 0:
        raise ValueError("mean_optimal_distance(): the data has no target cycle")
    dist = optimal_distances(theta, data, targets, chunk)
    total = torch.zeros(theta.shape[0], dtype=torch.float64)
    for lo in range(0, len(targets), chunk):
        total += dist[lo : lo + chunk].double().sum(0)
    return total / len(targets)


def _target_scores(
    theta: torch.Tensor, data: CycleData, targets: torch.Tensor, chunk: int = 256
) -> dict[str, torch.Tensor]:
    """Per target cycle ``targets`` (T,): ED, NLL and d(zeta, pi*) of the raw weights ``theta``
    (15,), from one ``(c * P, 15) @ (15,)`` product per chunk (no per-row weights)."""
    th = theta.to(torch.float32)
    ed, nll, opt = (torch.empty(len(targets)) for _ in range(3))
    for lo in range(0, len(targets), chunk):
        idx = targets[lo : lo + chunk]
        f, v, d = data.features[idx], data.valid[idx], data.distance[idx]
        c, p = v.shape
        logits = (-(f.reshape(c * p, NUM_FEATURES) @ th)).reshape(c, p)
        logits = logits.masked_fill(~v, float("-inf"))
        lp = torch.log_softmax(logits, -1)
        hi = lo + len(idx)
        ed[lo:hi] = (lp.exp() * d).sum(-1)
        nll[lo:hi] = -lp.gather(1, data.demo_index[idx].view(-1, 1)).squeeze(1)
        opt[lo:hi] = d.gather(1, logits.argmax(-1, keepdim=True)).squeeze(1)
    return {"ed": ed, "nll": nll, "optimal_distance": opt}


def _fit_temperature(theta: torch.Tensor, data: CycleData) -> float:
    """The factor ``c`` in ``[e^-R, e^R]`` minimising the mean training NLL of ``c * theta``
    (golden section on ``log c``; NLL is convex in ``c``, so unimodal in ``log c``), on at most
    :data:`TEMPERATURE_CYCLES` target cycles evenly spread over the split (one scalar needs no
    more)."""
    targets = data.target_indices
    targets = targets[:: max(1, math.ceil(len(targets) / TEMPERATURE_CYCLES))]

    def nll(log_c: float) -> float:
        return float(_target_scores(math.exp(log_c) * theta, data, targets)["nll"].mean())

    g = (math.sqrt(5.0) - 1.0) / 2.0
    lo, hi = -TEMPERATURE_LOG_RANGE, TEMPERATURE_LOG_RANGE
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = nll(a), nll(b)
    for _ in range(TEMPERATURE_STEPS):
        if fa <= fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = nll(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = nll(b)
    return math.exp((lo + hi) / 2.0)


def _thetas(log_theta0: np.ndarray, zs: np.ndarray) -> torch.Tensor:
    """Raw weights (L, 15) of the search points ``zs`` (L, 15)."""
    z = zs - zs.mean(axis=1, keepdims=True)
    return torch.from_numpy(np.exp(log_theta0 + z)).float()


def _references(theta0: torch.Tensor, theta: torch.Tensor, data: CycleData) -> dict[str, float]:
    """Mean train ED and d(zeta, pi*) of theta0 and the found theta, ED of the uniform choice
    (the mean distance of the valid policies) and the floor (the closest valid policy)."""
    t = data.target_indices
    out: dict[str, float] = {}
    for name, th in (("theta0", theta0), ("direct_search", theta)):
        s = _target_scores(th, data, t)
        out[f"{name}_ed"] = float(s["ed"].double().mean())
        out[f"{name}_optimal_distance"] = float(s["optimal_distance"].double().mean())
    v, d = data.valid[t], data.distance[t].double()
    out["uniform_ed"] = float(((d * v).sum(1) / v.sum(1)).mean())
    out["floor_distance"] = float(d.masked_fill(~v, math.inf).min(1).values.mean())
    return out


def _strategy(x0: np.ndarray, config: DirectSearchConfig) -> cma.CMAEvolutionStrategy:
    """CMA-ES from ``x0`` drawing from its own numpy Generator (seeded by ``config.seed``)."""
    rng = np.random.default_rng(config.seed)
    return cma.CMAEvolutionStrategy(
        x0,
        config.sigma0,
        {
            "popsize": config.popsize,
            "bounds": [-config.bound, config.bound],
            "seed": np.nan,  # cma would seed numpy's global state; it draws from rng instead
            "randn": lambda *shape: rng.standard_normal(shape),
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
        },
    )


def direct_search(
    data: CycleData, theta0: np.ndarray, config: DirectSearchConfig | None = None
) -> tuple[DirectSearchResult, list[dict[str, float]]]:
    """Searches on ``data`` (the training split); returns the result and one metrics row per
    generation (row 0: theta0): ``train_optimal_distance`` (best so far), the generation's
    best and mean, CMA-ES's step ``sigma``, evaluations so far, seconds.

    Evaluations: theta0, then whole generations of ``popsize`` while they fit in ``budget``
    (``1 + popsize * floor((budget - 1) / popsize)`` in all, fewer if CMA-ES stops early). The
    result is the best point evaluated, so its train distance is never above theta0's."""
    config = config or DirectSearchConfig()
    started = time.perf_counter()
    log_theta0 = np.log(np.maximum(np.asarray(theta0, dtype=np.float64), 1e-6))
    x0 = np.zeros(NUM_FEATURES)
    best_z, best_f = x0, float(mean_optimal_distance(_thetas(log_theta0, x0[None]), data)[0])
    f0, evaluations = best_f, 1
    rows = [_row(0, evaluations, best_f, best_f, best_f, config.sigma0, 0.0, started)]
    es = _strategy(x0, config)
    generations = (config.budget - 1) // config.popsize
    bar = tqdm(
        total=config.budget, initial=1, desc="direct search", unit="θ", disable=not config.progress
    )
    stop = "budget"
    for gen in range(1, generations + 1):
        if es.stop():
            stop = ", ".join(sorted(es.stop()))
            break
        t0 = time.perf_counter()
        zs = np.asarray(es.ask())
        fs = mean_optimal_distance(_thetas(log_theta0, zs), data, config.chunk).numpy()
        es.tell(list(zs), fs.tolist())
        evaluations += len(zs)
        k = int(np.argmin(fs))
        if fs[k] < best_f:
            best_z, best_f = zs[k], float(fs[k])
        rows.append(
            _row(
                gen,
                evaluations,
                best_f,
                float(fs[k]),
                float(fs.mean()),
                float(es.sigma),
                time.perf_counter() - t0,
                started,
            )
        )
        bar.update(len(zs))
        bar.set_postfix({"train d(ζ,π*)": f"{best_f:.3f}"}, refresh=False)
    bar.close()
    theta = _thetas(log_theta0, best_z[None])[0]
    th0 = torch.from_numpy(np.asarray(theta0, dtype=np.float64)).float()
    temperature = _fit_temperature(theta, data) if config.fit_temperature else 1.0
    theta = (temperature * theta).float()
    result = DirectSearchResult(
        theta=tuple(float(x) for x in theta.tolist()),
        theta0=tuple(float(x) for x in th0.tolist()),
        train_optimal_distance=best_f,
        theta0_train_optimal_distance=f0,
        train_reference=_references(th0, theta, data),
        train_cycles=int(data.target.sum()),
        evaluations=evaluations,
        generations=len(rows) - 1,
        temperature=temperature,
        stop=stop,
        seconds=time.perf_counter() - started,
        buffer=str(Path(data.buffer).resolve()),
        config=config,
        buffer_fingerprint=buffer_fingerprint(Buffer(data.buffer)),
    )
    return result, rows


def _row(
    gen: int,
    evals: int,
    best: float,
    gen_best: float,
    gen_mean: float,
    sigma: float,
    seconds: float,
    started: float,
) -> dict[str, float]:
    return {
        "epoch": float(gen),
        "evaluations": float(evals),
        "train_optimal_distance": best,
        "generation_best": gen_best,
        "generation_mean": gen_mean,
        "sigma": sigma,
        "seconds": seconds,
        "elapsed_s": time.perf_counter() - started,
    }


def fit_direct_search(
    buffer: str | Path | Buffer, config: DirectSearchConfig | None = None
) -> tuple[DirectSearchResult, list[dict[str, float]], CycleData]:
    """Loads the *training* split of ``buffer`` and searches on it (:func:`direct_search`);
    returns the result, the metrics rows and the training data."""
    config = config or DirectSearchConfig()
    torch.set_num_threads(config.threads)
    buf = buffer if isinstance(buffer, Buffer) else Buffer(buffer)
    data = load_cycles(buf, "train", progress=config.progress)
    result, rows = direct_search(data, theta0_of(buf), config)
    return result, rows, data


def _save_model(result: DirectSearchResult, data: CycleData, path: Path) -> DirectSearchResult:
    """Writes ``model.pt`` in the format of a global PIIRL model (``method`` direct-search);
    returns the result with ``theta`` read back from the saved model (float32 exact)."""
    scale = FeatureScale.from_features(data.features, data.valid)
    model = PIIRL(scale, init_std=0.0)
    theta = torch.tensor(result.theta, dtype=torch.float32).clamp(min=1e-30)
    with torch.no_grad():
        model.log_theta.copy_(torch.log(scale.theta_norm(theta)).view(1, -1))
    # The model format is PIIRL's, so load_model and export need no case of their own.
    fmt = TrainConfig(method="piirl", epochs=1, seed=result.config.seed, test_split=None)
    payload: dict[str, Any] = {
        "kind": MODEL_KIND,
        "schema_version": MODEL_SCHEMA_VERSION,
        "method": DIRECT_SEARCH,
        "config": dataclasses.asdict(fmt),
        "direct_search": dataclasses.asdict(result.config),
        "epoch": result.generations,
        "buffer": result.buffer,
        "split": result.split,
        "feature_names": list(_core.FEATURE_NAMES),
        "feature_scale": list(scale.scale),
        "state_dict": model.state_dict(),
    }
    save_torch_file(payload, path)
    back = model.theta_raw(model.log_theta.detach())[0]
    return dataclasses.replace(result, theta=tuple(float(x) for x in back.tolist()))


def _write_metrics(run_dir: Path, rows: list[dict[str, float]]) -> None:
    with atomic_open(run_dir / "metrics.csv") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    atomic_write_json(run_dir / "metrics.json", rows, indent=1)


def train_direct_search(
    buffer: str | Path, config: DirectSearchConfig, run_dir: str | Path, resume: bool = False
) -> DirectSearchResult:
    """``dse train BUFFER --method direct-search --out RUN_DIR``: searches on the training split
    and writes the run folder (module docstring). A folder that already holds a model is refused
    unless ``resume``; a resumed run with the same config and buffer is reused as it is."""
    out = Path(run_dir)
    if (out / "model.pt").exists():
        if not resume:
            raise ValueError(
                f"train(): {out} already holds a run (model.pt); pass --resume to reuse it or "
                "choose another --out"
            )
        if (out / RESULT_FILE).exists():
            done = load_direct_search(out)
            if done.config.same_search(config) and done.buffer == str(Path(buffer).resolve()):
                return done
    result, rows, data = fit_direct_search(buffer, config)
    out.mkdir(parents=True, exist_ok=True)
    write_config(
        config,
        out,
        command="train",
        buffer=result.buffer,
        split=result.split,
        train_cycles=result.train_cycles,
        model_schema_version=MODEL_SCHEMA_VERSION,
    )
    _write_metrics(out, rows)
    result = _save_model(result, data, out / "model.pt")
    atomic_write_json(out / RESULT_FILE, result.to_json(), indent=1)
    return result


def load_direct_search(run_dir: str | Path) -> DirectSearchResult:
    """The result of a direct-search run folder (its ``direct_search.json``, checked against
    its ``model.pt``); raises ValueError for a folder of another method."""
    run = Path(run_dir)
    _, meta = load_model(run)
    if meta.get("method") != DIRECT_SEARCH:
        raise ValueError(f"{run} is a {meta.get('method')} run, not a {DIRECT_SEARCH} run")
    path = run / RESULT_FILE
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist; train the run again")
    try:
        return DirectSearchResult.from_json(json.loads(path.read_text()))
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not valid JSON: {err}") from None
