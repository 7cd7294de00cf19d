"""Export of trained reward models to the files the C++ planner loads without Python
(``dse export RUN_DIR --out FILE``; the file contract is docs/reward-models.md).

* ``pidirl`` / ``pidirl-set`` -> a TorchScript archive (``.pt``, ``--format torchscript``, the
  default) or an AOTInductor package (``.pt2``, ``--format aoti``, :mod:`dse.irl.export_aoti`)
  of :class:`ExportedEncoder`,
  whose ``forward(features, actions, valid)`` maps the raw encoder subset of one or more policy
  sets, (B, K, 15) / (B, K, 8) / (B, K) bool, to the raw weights ``theta_raw`` (B, 15) of the
  next cycle (feature / action normalisation and ``/ feature_scale`` folded in); the metadata is
  the archive's extra file (the package's metadata key) ``dse_meta.json``;
* ``piirl`` -> JSON ``"model": "linear"``, ``piirl-situation`` -> ``"situation"``, ``pilirl`` ->
  ``"mixture"`` (raw ``theta_c`` and ``psi``).

Every export is checked before it is put in place: the file is written to ``FILE.tmp`` plus
its suffix (``m.pt2.tmp.pt2``), read back (``torch.jit.load`` / ``aoti_load_package`` /
``json``) and run on cycles of the training buffer with the online semantics of
docs/reward-models.md
(:func:`online_theta`); the result must equal the model's own online weights to ``rtol``. Only
then is it renamed to ``FILE`` (``os.replace``). The resolved export configuration goes to
``<stem>.config.json`` beside ``FILE``.

(No ``from __future__ import annotations`` here: TorchScript reads the wrapper's annotations.)
"""

import contextlib
import json
import math
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from dse import _core
from dse.data.buffer import BufferError, read_manifest
from dse.irl import export_aoti
from dse.irl.base import RewardModel
from dse.irl.checkpoint_files import check_container, check_tensors
from dse.irl.export_check import (
    contiguous_cycles,
    online_theta,
    synthetic_data,
    verification_data,
    verify_export,
)
from dse.irl.pidirl import PIDIRL, PIDIRLSet
from dse.irl.piirl import NUM_SITUATIONS, PIIRL, PIIRLSituation
from dse.irl.pilirl import PILIRL
from dse.irl.train import load_model
from dse.util.config import write_config
from dse.util.io import atomic_path, parse_json_text, read_json

REWARD_MODEL_KIND = "dse-reward-model"
REWARD_SCHEMA_VERSION = 1
META_FILE = "dse_meta.json"
MODEL_OF_METHOD = {
    "piirl": "linear",
    "piirl-situation": "situation",
    "pilirl": "mixture",
    "pidirl": "encoder",
    "pidirl-set": "encoder",
    # The direct-search baseline (dse.irl.direct_search) is saved as a global PIIRL model.
    "direct-search": "linear",
}
SUFFIX_OF_MODEL = {"linear": ".json", "situation": ".json", "mixture": ".json", "encoder": ".pt"}
# The runtimes an encoder is exported for (`dse export --format`) and their file suffixes.
ENCODER_FORMATS = {"torchscript": ".pt", "aoti": ".pt2"}


@dataclass(frozen=True)
class ExportConfig:
    """Options of ``dse export``."""

    verify_cycles: int = 32  # consecutive training-buffer cycles run through the written file
    rtol: float = 1e-5  # relative tolerance of that check against the model's own weights
    threads: int = 1  # torch intra-op threads
    format: str = "torchscript"  # an encoder's runtime: torchscript (.pt) or aoti (.pt2)

    def __post_init__(self) -> None:
        if self.format not in ENCODER_FORMATS:
            raise ValueError(
                f"ExportConfig.format must be one of {sorted(ENCODER_FORMATS)}, got {self.format!r}"
            )
        if isinstance(self.verify_cycles, bool) or self.verify_cycles < 1:
            raise ValueError(
                f"ExportConfig.verify_cycles must be a positive integer, got {self.verify_cycles}"
            )
        if not (math.isfinite(self.rtol) and 0 < self.rtol < 1):
            raise ValueError(f"ExportConfig.rtol must be in (0, 1), got {self.rtol}")
        if self.threads < 1:
            raise ValueError(f"ExportConfig.threads must be >= 1, got {self.threads}")


class ExportedEncoder(nn.Module):
    """The TorchScript-exported PIDIRL encoder: raw policies in, raw theta out.

    ``forward(features (B, N, 15) float32, actions (B, N, 8) float32, valid (B, N) bool)``
    returns ``exp(log theta_norm) / feature_scale`` (B, 15) float32, the planner's weights for
    the raw features. A "stride" model takes its subset, N = K (the C++ runtime gathers every
    P/K-th policy); any other rule takes the whole set, N = ``policies`` (the training P), and
    gathers its K policies ``input_index`` itself, so that the C++ runtime, which only knows
    the stride gather, hands it all P (``encoder.subset`` = P) and runs the same inputs as
    Python. Input shapes are checked, so that a wrong input fails with a message rather than
    inside a convolution."""

    feature_scale: torch.Tensor
    input_index: torch.Tensor

    def __init__(self, model: PIDIRL, policies: int = 0):
        super().__init__()
        self.model = model
        self.subset = int(model.subset)
        self.fixed_subset = not isinstance(model, PIDIRLSet)  # the conv net needs exactly K
        self.register_buffer("feature_scale", model.feature_scale.clone())
        self.gather = model.subset_rule != "stride"
        self.policies = int(policies) if self.gather else self.subset
        if self.gather and self.policies < self.subset:
            raise ValueError(
                f"export: a {model.subset_rule!r} encoder needs its training P, got {policies}"
            )
        index = model.input_indices(self.policies) if self.gather else np.arange(self.subset)
        self.register_buffer("input_index", torch.from_numpy(np.asarray(index, dtype=np.int64)))

    def forward(
        self, features: torch.Tensor, actions: torch.Tensor, valid: torch.Tensor
    ) -> torch.Tensor:
        if features.dim() != 3 or features.size(2) != 15:
            raise ValueError("dse encoder: features must have shape (B, K, 15)")
        if actions.dim() != 3 or actions.size(2) != 8:
            raise ValueError("dse encoder: actions must have shape (B, K, 8)")
        if valid.dim() != 2:
            raise ValueError("dse encoder: valid must have shape (B, K)")
        if actions.size(0) != features.size(0) or actions.size(1) != features.size(1):
            raise ValueError("dse encoder: actions and features must have the same B and K")
        if valid.size(0) != features.size(0) or valid.size(1) != features.size(1):
            raise ValueError("dse encoder: valid and features must have the same B and K")
        if self.gather:
            if features.size(1) != self.policies:
                raise ValueError("dse encoder: this encoder takes the whole set of its P policies")
            features = features.index_select(1, self.input_index)
            actions = actions.index_select(1, self.input_index)
            valid = valid.index_select(1, self.input_index)
        elif self.fixed_subset and features.size(1) != self.subset:
            raise ValueError("dse encoder: the conv encoder takes exactly its subset K policies")
        log_theta = self.model(features, actions, valid.to(torch.bool))
        return torch.exp(log_theta) / self.feature_scale


@contextlib.contextmanager
def _jit_deprecation_ignored(name: str) -> Iterator[None]:
    """torch 2.13 deprecates ``torch.jit.<name>`` in favour of torch.export; the C++ runtime
    loads TorchScript, so exactly that warning is silenced around the call (pytest runs with
    warnings as errors)."""
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore", message=rf"`torch\.jit\.{name}` is deprecated", category=DeprecationWarning
        )
        yield


def script_encoder(model: PIDIRL, policies: int = 0) -> torch.jit.ScriptModule:
    """``torch.jit.script`` of :class:`ExportedEncoder` (eval mode); ``policies``: the
    training P (needed by every rule but "stride")."""
    wrapper = ExportedEncoder(model, policies).eval()
    with _jit_deprecation_ignored("script"):
        return torch.jit.script(wrapper)


def save_scripted(module: torch.jit.ScriptModule, path: Path, meta: dict[str, Any]) -> None:
    """``torch.jit.save`` with the metadata as the extra file ``dse_meta.json``."""
    with _jit_deprecation_ignored("save"):
        torch.jit.save(module, str(path), _extra_files={META_FILE: json.dumps(meta)})


def _jit_load(path: Path) -> tuple[torch.jit.ScriptModule, dict[str, Any]]:
    extra = {META_FILE: ""}
    with _jit_deprecation_ignored("load"):
        module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    return module, parse_json_text(extra[META_FILE], META_FILE)


def load_exported(path: str | Path) -> tuple[Any, dict[str, Any]]:
    """Reads an exported file: (TorchScript module or None, metadata). Raises ValueError for a
    file that is not a dse reward model of this schema version, or is damaged."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p} does not exist")
    module: Any = None
    if p.suffix == ".pt2":
        module, meta = export_aoti.load_package(p)
    elif p.suffix == ".pt":
        check_container(p, "TorchScript reward model")  # torch.jit.load checks no CRC
        try:
            module, meta = _jit_load(p)
        except (RuntimeError, ValueError) as err:
            raise ValueError(f"{p} is not a readable TorchScript reward model: {err}") from None
        check_tensors(module.state_dict(), p)
    else:
        meta = read_json(p, where=f"{p} is not a JSON reward model")
    if not isinstance(meta, dict) or meta.get("kind") != REWARD_MODEL_KIND:
        raise ValueError(f"{p}: kind must be {REWARD_MODEL_KIND!r}")
    if meta.get("schema_version") != REWARD_SCHEMA_VERSION:
        raise ValueError(
            f"{p}: schema_version {meta.get('schema_version')} is not supported "
            f"(expects {REWARD_SCHEMA_VERSION})"
        )
    return module, meta


def _raw(model: RewardModel, log_theta: torch.Tensor) -> list[Any]:
    """Raw weights as plain floats (exact float32 values)."""
    return model.theta_raw(log_theta.detach()).double().tolist()


def _trained_on(buffer: str, manifest: dict[str, Any] | None) -> dict[str, Any]:
    """``trained_on``: the buffer path, the scenario names it was played back in, its P, its
    feature definition version and its acceleration sampling (where the manifest records
    them). Raises ValueError for a buffer of features this planner does not compute."""
    if manifest is None:
        return {"buffer": buffer, "scenarios": [], "policies": 0}
    names: list[str] = []
    table = manifest.get("scenarios")
    if isinstance(table, list):  # a multi-scenario buffer: one entry per drive
        for entry in table:
            name = entry.get("name") if isinstance(entry, dict) else entry
            if isinstance(name, str) and name not in names:
                names.append(name)
    elif manifest.get("scenario_name"):
        names.append(str(manifest["scenario_name"]))
    out = {"buffer": buffer, "scenarios": names, "policies": int(manifest.get("policies", 0))}
    # The features' definitions: a model of others would run in this planner on features it
    # does not compute. A buffer the planner built before the entry existed holds version 1;
    # one without a planner (written by hand, as the tests do) names none.
    if "features" in manifest or "planner" in manifest:
        version = int(manifest.get("features", {}).get("definition_version", 1))
        if version != _core.FEATURE_DEFINITION_VERSION:
            raise ValueError(
                f"export: buffer {buffer} holds features of definition version {version}, this "
                f"planner computes version {_core.FEATURE_DEFINITION_VERSION} (features.hpp's "
                "kFeatureDefinitionVersion says what changed); rebuild the buffer and retrain "
                "before exporting"
            )
        out["feature_definition_version"] = version
    # The set's acceleration sampling, where the manifest records it (buffers since stop 30):
    # a planner sampling another set is reported at load, as another policy count is.
    playback = manifest.get("playback", {})
    if "sample_jerk_mps3" in playback and "accel_concentration" in playback:
        out["sampling"] = {
            "sample_jerk_mps3": float(playback["sample_jerk_mps3"]),
            "accel_concentration": float(playback["accel_concentration"]),
        }
    return out


def model_metadata(model: RewardModel, meta: dict[str, Any], run_dir: Path) -> dict[str, Any]:
    """The metadata object of docs/reward-models.md for a loaded model (weights included for
    the JSON models, the ``encoder`` object for the TorchScript one)."""

    method = str(meta["method"])
    kind = MODEL_OF_METHOD.get(method)
    if kind is None:
        raise ValueError(f"export: method {method!r} has no export format")
    buffer = str(meta.get("buffer", ""))
    try:
        manifest: dict[str, Any] | None = read_manifest(Path(buffer))
    except BufferError:
        manifest = None
    out: dict[str, Any] = {
        "kind": REWARD_MODEL_KIND,
        "schema_version": REWARD_SCHEMA_VERSION,
        "model": kind,
        "method": method,
        "feature_names": list(_core.FEATURE_NAMES),
        "run_id": f"{run_dir.resolve().name}@epoch{int(meta.get('epoch', 0))}",
        "trained_on": _trained_on(buffer, manifest),
        "dse_version": str(_core.__version__),
    }
    if isinstance(model, PIDIRL):
        out["encoder"] = _encoder_metadata(model, out["trained_on"]["policies"])
    elif isinstance(model, PILIRL):
        out["theta_c"] = _raw(model, model.log_theta)
        out["psi"] = model.psi.double().tolist()
        out["online_rule"] = model.online_rule
        out["psi_by_situation"] = {
            str(s + 1): row.double().tolist() for s, row in enumerate(model.psi_by_situation)
        }
    elif isinstance(model, PIIRLSituation):
        out["theta_by_situation"] = {
            str(s + 1): _raw(model, model.log_theta[s]) for s in range(NUM_SITUATIONS)
        }
    elif isinstance(model, PIIRL):
        out["theta"] = _raw(model, model.log_theta[0])
    else:
        raise ValueError(f"export: no export for {type(model).__name__}")
    by_situation = out.get("theta_by_situation", {})
    for key in ("theta", "theta_c", "psi", "theta_by_situation"):
        got = list(by_situation.values()) if key == "theta_by_situation" else out.get(key, [])
        values = np.asarray(got, dtype=float)
        if not (np.isfinite(values).all() and (values >= 0).all()):
            raise ValueError(f"export: {key} holds non-finite or negative weights")
        if key != "psi" and values.size and values.max() > _core.THETA_MAX:
            raise ValueError(
                f"export: {key} holds a weight of {values.max():.6g}, above the planner's limit "
                f"THETA_MAX = {_core.THETA_MAX:g} (rewards are summed in float arithmetic)"
            )
    return out


def _encoder_metadata(model: PIDIRL, trained_policies: int) -> dict[str, Any]:
    """The ``encoder`` object: what the C++ runtime gathers (``subset`` policies, every
    P/subset-th: ``subset_rule`` stays "stride", the one rule it knows) and, under ``input``,
    the K policies the network reads (rule, K, the training P, the indices). A "stride" model
    gets K; any other rule gets subset = P and gathers ``input.indices`` inside the module."""
    policies = int(model.policies or trained_policies)
    gather = model.subset_rule != "stride"
    if gather and policies < model.subset:
        raise ValueError(
            f"export: a {model.subset_rule!r} encoder needs the P it was trained at; the model "
            "file predates it and the training buffer is gone"
        )
    index = model.input_indices(policies) if policies else None
    return {
        "architecture": "set" if isinstance(model, PIDIRLSet) else "conv",
        "subset": policies if gather else int(model.subset),
        "subset_rule": "stride",
        "history": int(model.history),
        "kernel": int(model.kernel),
        "input": {
            "rule": model.subset_rule,
            "k": int(model.subset),
            "policies": policies,
            "indices": index.tolist() if index is not None else None,
        },
    }


def model_suffix(model: str, fmt: str = "torchscript") -> str:
    """The file suffix of a model kind: ``.json``, or the encoder format's (``.pt`` / ``.pt2``)."""
    return ENCODER_FORMATS[fmt] if model == "encoder" else SUFFIX_OF_MODEL[model]


def default_output(run_dir: str | Path, method: str, fmt: str = "torchscript") -> Path:
    """``RUN_DIR/reward_model.pt`` / ``.pt2`` (encoders) or ``RUN_DIR/reward_model.json``."""
    return Path(run_dir) / ("reward_model" + model_suffix(MODEL_OF_METHOD[method], fmt))


def export_run(
    run_dir: str | Path, out: str | Path | None = None, config: ExportConfig | None = None
) -> dict[str, Any]:
    """Exports the model of a run folder to ``out`` (default :func:`default_output`) and writes
    ``<stem>.config.json`` beside it. Returns ``{"path", "config", "metadata", "verified_cycles",
    "max_relative_difference"}``. Raises ValueError for a run that cannot be exported, a wrong
    suffix, or an export whose check fails (the target file is then left untouched)."""
    config = config or ExportConfig()
    run = Path(run_dir)
    model, saved = load_model(run)
    model.eval()
    meta = model_metadata(model, saved, run)
    path = (
        Path(out) if out is not None else default_output(run, str(saved["method"]), config.format)
    )
    want = model_suffix(meta["model"], config.format)
    if path.suffix != want:
        kind = {".pt": "TorchScript", ".pt2": "AOTInductor", ".json": "JSON"}[want]
        raise ValueError(
            f"export: a {meta['method']} model is written as {want} ({kind}"
            f"{', --format ' + config.format if meta['model'] == 'encoder' else ''}), "
            f"got --out {path}"
        )
    threads = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    try:
        data = verification_data(model, meta["trained_on"]["buffer"], config.verify_cycles)
        if data is None:
            policies = meta["trained_on"]["policies"] or (
                meta["encoder"]["input"]["policies"] or model.subset
                if isinstance(model, PIDIRL)
                else 64
            )
            data = synthetic_data(model, config.verify_cycles, policies)
        path.parent.mkdir(parents=True, exist_ok=True)
        # Published only once the file read back from FILE.tmp reproduces the model.
        with atomic_path(path, suffix=want) as tmp:
            if isinstance(model, PIDIRL):
                enc = meta["encoder"]
                if config.format == "aoti":
                    wrapper = ExportedEncoder(model, enc["input"]["policies"]).eval()
                    export_aoti.compile_package(wrapper, _example_inputs(data, enc), tmp, meta)
                else:
                    save_scripted(script_encoder(model, enc["input"]["policies"]), tmp, meta)
            else:
                tmp.write_text(json.dumps(meta, indent=1) + "\n")
            module, back = load_exported_tmp(tmp, want)
            if back != meta:
                raise ValueError(f"export check: the metadata read back from {tmp} differs")
            worst = verify_export(module, back, model, data, config.rtol, tmp)
    finally:
        torch.set_num_threads(threads)
    result = {
        "path": str(path),
        "run": str(run),
        "verified_cycles": len(data),
        "verified_on": data.split,
        "max_relative_difference": worst,
        "metadata": {k: v for k, v in meta.items() if k not in ("theta_c", "theta_by_situation")},
    }
    write_config(config, path.parent, name=path.stem + ".config.json", command="export", **result)
    return {**result, "config": config}


def _example_inputs(data: Any, enc: dict[str, Any]) -> tuple[torch.Tensor, ...]:
    """One policy set of the encoder's input width (``subset``: what the C++ runtime hands it)
    for tracing: the first verification cycle's features, zero actions, its valid mask."""
    k, policies = int(enc["subset"]), data.policies
    sub = np.arange(k) * (policies // k)
    return (
        data.features[:1, sub].float().contiguous(),
        torch.zeros(1, k, 8),
        data.valid[:1, sub].contiguous(),
    )


def load_exported_tmp(tmp: Path, suffix: str) -> tuple[Any, dict[str, Any]]:
    """:func:`load_exported` of a file written under a temporary name."""
    if suffix == ".pt2":
        return export_aoti.load_package(tmp)
    if suffix == ".pt":
        try:
            return _jit_load(tmp)
        except (RuntimeError, ValueError) as err:
            raise ValueError(f"export check: {tmp} cannot be read back: {err}") from None
    return None, json.loads(tmp.read_text())


__all__ = [
    "ENCODER_FORMATS",
    "META_FILE",
    "MODEL_OF_METHOD",
    "REWARD_MODEL_KIND",
    "REWARD_SCHEMA_VERSION",
    "ExportConfig",
    "ExportedEncoder",
    "contiguous_cycles",
    "default_output",
    "export_run",
    "load_exported",
    "model_metadata",
    "model_suffix",
    "online_theta",
    "save_scripted",
    "script_encoder",
    "verify_export",
]
