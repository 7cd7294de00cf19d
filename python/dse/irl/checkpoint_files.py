"""The torch files dse writes (``model.pt``, ``checkpoints/epoch_NNNN.pt``, the direct-search
``model.pt``), checked on the way in and out, so that a damaged file is refused by name instead
of being read as a model.

On load (:func:`load_torch_file`), before torch reads a byte of it, the zip container
``torch.save`` writes is checked with :mod:`zipfile`: a file that is empty, truncated (no end
record), not a zip archive at all, or whose members fail their CRC-32 raises
:class:`DamagedFileError`. After it is read, every tensor of the payload
(:func:`check_tensors`: the state dict, the best epoch's state, the optimiser's moments) must be
finite and within :data:`WEIGHT_LIMIT`. On save (:func:`save_torch_file`) the same bound is
checked first (a file dse writes is one it can read) and the file is synced before it is renamed
into place, so a crash leaves the old file, never an empty one.

The limits sit far above what training produces. Over the 762 model and checkpoint files on
the development machine (every method; real, synthetic and expert buffers) the largest |value|
of a state dict was 225 (a log theta of a test run at lr 50, 1000 times the default; ordinary
runs: at most 26 in log theta, 73 in a feature scale, 2.5 in an action scale and 1.2 in network
weights); of the optimiser, 329 in a first moment (a mean gradient) and 3.4e5 in a second moment
(a mean squared gradient). So |value| <= 1e6 (second moments <= 1e12) leaves a margin of over
4000 for weights and gradients and 3e6 for squared gradients, while the 1e30 of a flipped
exponent bit, an overflow or a diverged run is refused.
"""

from __future__ import annotations

import pickle
import re
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import torch

from dse.util.io import atomic_open

__all__ = [
    "CHECKPOINT_KIND",
    "MODEL_KIND",
    "MODEL_SCHEMA_VERSION",
    "MOMENT_SQ_LIMIT",
    "WEIGHT_LIMIT",
    "DamagedFileError",
    "check_container",
    "check_tensors",
    "load_payload",
    "load_torch_file",
    "newest_intact",
    "same_payload",
    "save_torch_file",
    "set_aside",
    "tensor_problem",
]

MODEL_SCHEMA_VERSION = 1
MODEL_KIND = "dse-irl-model"
CHECKPOINT_KIND = "dse-irl-checkpoint"

WEIGHT_LIMIT = 1e6
"""Largest |value| of a model tensor (parameters, buffers) or an optimiser first moment."""
MOMENT_SQ_LIMIT = WEIGHT_LIMIT**2
"""Largest value of an optimiser second moment (``exp_avg_sq``: a mean squared gradient)."""

T = TypeVar("T")

_ZIP_MAGIC = b"PK\x03\x04"
_DOS_DIRECTORY = 0x10  # the external attribute bit miniz (torch's reader) takes for a folder


class DamagedFileError(ValueError):
    """A torch file that is empty, truncated, not a zip archive, fails a CRC, cannot be read by
    torch or holds a non-finite or out-of-bound tensor: what a resume skips for an older
    checkpoint (:func:`dse.irl.train.train`)."""


def check_container(path: Path, kind: str) -> None:
    """Raises :class:`DamagedFileError` unless ``path`` is a whole zip archive whose every
    member matches its CRC-32 (``zipfile.ZipFile.testzip``). ``kind`` names the file in the
    message (``"dse-irl-model"``)."""
    size = path.stat().st_size
    if size == 0:
        raise DamagedFileError(
            f"{path} is damaged: it is empty (0 bytes; a write that never ended)"
        )
    with open(path, "rb") as fh:
        head = fh.read(len(_ZIP_MAGIC))
    try:
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                if info.external_attr & _DOS_DIRECTORY:
                    raise DamagedFileError(
                        f"{path} is damaged: member {info.filename!r} is marked as a folder"
                    )
            bad = archive.testzip()
    except DamagedFileError:
        raise
    except zipfile.BadZipFile as err:
        if head != _ZIP_MAGIC:
            raise DamagedFileError(
                f"{path} is not a {kind} file (not a zip archive, which torch writes: "
                f"{size} bytes beginning {head!r})"
            ) from None
        if str(err) == "File is not a zip file":  # zipfile found no end of central directory
            raise DamagedFileError(
                f"{path} is damaged: truncated (a zip archive of {size} bytes without its end "
                "record)"
            ) from None
        raise DamagedFileError(f"{path} is damaged: its zip structure is corrupt ({err})") from None
    except Exception as err:  # zipfile raises several types on a corrupt directory
        raise DamagedFileError(
            f"{path} is damaged: its zip structure is corrupt ({type(err).__name__}: {err})"
        ) from None
    if bad is not None:
        raise DamagedFileError(f"{path} is damaged: CRC mismatch in member {bad!r}")


def load_torch_file(path: Path, kind: str) -> Any:
    """The payload of the ``torch.save`` file ``path`` (weights only, on the CPU) once its
    container passes :func:`check_container`. Raises :class:`DamagedFileError` for a damaged
    file and ValueError for one that holds objects other than tensors and plain values."""
    check_container(path, kind)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for a file its reader rejects
        text = str(err).strip()
        found = re.search(r"Unsupported global: GLOBAL (\S+)", text)
        if isinstance(err, pickle.UnpicklingError) and found:
            raise ValueError(
                f"{path} is not a {kind} file: it holds a {found.group(1)}, and dse files hold "
                "only tensors and plain values"
            ) from None
        first = text.splitlines()[0] if text else ""
        raise DamagedFileError(
            f"{path} is damaged: its CRCs match but torch cannot read it "
            f"({type(err).__name__}: {first})"
        ) from None


def _check_schema(payload: Any, path: Path, kind: str) -> dict[str, Any]:
    if not isinstance(payload, dict) or payload.get("kind") != kind:
        raise ValueError(f"{path} is not a {kind} file")
    version = payload.get("schema_version")
    if version != MODEL_SCHEMA_VERSION:
        raise ValueError(
            f"{path}: {kind} schema version {version} is not supported by this dse "
            f"(expects {MODEL_SCHEMA_VERSION}); retrain the model"
        )
    return payload


def load_payload(path: Path, kind: str) -> dict[str, Any]:
    """The payload of the dse file ``path`` of ``kind`` (:data:`MODEL_KIND`,
    :data:`CHECKPOINT_KIND`): its container checked (:func:`load_torch_file`), then its kind and
    schema version (ValueError), then every tensor (:func:`check_tensors`)."""
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist")
    payload = _check_schema(load_torch_file(path, kind), path, kind)
    check_tensors(payload, path)
    return payload


def _limit(name: str) -> float | None:
    """The bound of the tensor at ``name`` (None: finite only). Optimiser state: ``step`` is a
    count, ``*_sq`` a mean squared gradient (the square of the bound), the rest a gradient."""
    if not name.startswith("optimizer."):
        return WEIGHT_LIMIT
    leaf = name.rsplit(".", 1)[-1]
    if leaf == "step":
        return None
    return MOMENT_SQ_LIMIT if leaf.endswith("_sq") else WEIGHT_LIMIT


def _tensors(obj: Any, name: str) -> Any:
    """(dotted name, tensor) of every tensor nested in dicts, lists and tuples of ``obj``."""
    if isinstance(obj, torch.Tensor):
        yield name, obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from _tensors(v, f"{name}.{k}" if name else str(k))
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from _tensors(v, f"{name}.{i}" if name else str(i))


def tensor_problem(payload: Any) -> str | None:
    """What is wrong with the first tensor of ``payload`` that is not finite or not within its
    bound (:data:`WEIGHT_LIMIT`; optimiser second moments :data:`MOMENT_SQ_LIMIT`, step counts
    finite only), naming it, the value and the limit; None when every tensor is fine."""
    for name, t in _tensors(payload, ""):
        if t.dtype == torch.bool or t.numel() == 0:
            continue
        x = t.detach().to("cpu", torch.float64)
        limit = _limit(name)
        bad = ~torch.isfinite(x) if limit is None else ~(x.abs() <= limit)  # NaN fails `<=`
        if not bool(bad.any()):
            continue
        where = tuple(int(i) for i in bad.nonzero()[0])
        value = float(x[where])
        bound = "must be finite" if limit is None else f"must be finite with |value| <= {limit:g}"
        count = int(bad.sum())
        index = f"[{', '.join(map(str, where))}]" if where else ""
        return (
            f"tensor {name}{index} = {value:g} ({count} of {x.numel()} values out of bounds; "
            f"{bound})"
        )
    return None


def check_tensors(payload: Any, path: Path) -> None:
    """Raises :class:`DamagedFileError` naming ``path``, the tensor, the value and the limit
    unless every tensor of ``payload`` is finite and bounded (:func:`tensor_problem`)."""
    problem = tensor_problem(payload)
    if problem is not None:
        raise DamagedFileError(f"{path} is damaged or from a diverged run: {problem}")


def same_payload(a: Any, b: Any) -> bool:
    """Whether two ``torch.save`` payloads hold the same values: tensors of one dtype, shape and
    value, the same keys in the same order, the same plain values (a NaN is never the same)."""
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        return (
            isinstance(a, torch.Tensor)
            and isinstance(b, torch.Tensor)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and bool(torch.equal(a, b))
        )
    if isinstance(a, dict):
        return (
            isinstance(b, dict) and list(a) == list(b) and all(same_payload(a[k], b[k]) for k in a)
        )
    if isinstance(a, list | tuple):
        return (
            type(a) is type(b)
            and len(a) == len(b)
            and all(same_payload(x, y) for x, y in zip(a, b, strict=True))
        )
    return type(a) is type(b) and bool(a == b)


def save_torch_file(payload: Any, path: Path, keep_same: bool = False) -> None:
    """``torch.save`` to ``path`` atomically and synced (:func:`dse.util.io.atomic_open`).
    Raises ValueError, writing nothing, when a tensor is not finite or not bounded
    (:func:`tensor_problem`): such a file would be refused on load. ``keep_same``: leave an
    intact file at ``path`` that holds the same values (:func:`same_payload`) as it is (its
    bytes and time: torch.save of equal values is not always byte-identical, and what was made
    from the file is stamped with its digest)."""
    problem = tensor_problem(payload)
    if problem is not None:
        raise ValueError(f"{path} not written: {problem}; the training diverged (lower the lr)")
    if keep_same and path.is_file():
        try:
            existing = torch.load(path, map_location="cpu", weights_only=True)
        except Exception:  # damaged or of another kind: written anew
            existing = None
        if existing is not None and same_payload(payload, existing):
            return
    with atomic_open(path, "wb") as fh:
        torch.save(payload, fh)


def newest_intact(
    paths: list[Path], load: Callable[[Path], T], what: str
) -> tuple[Path, T, list[tuple[Path, DamagedFileError]]]:
    """The newest of ``paths`` (oldest first) that ``load`` reads without
    :class:`DamagedFileError`, its payload, and the newer damaged ones with their errors
    (newest first). Raises ValueError (beginning ``what``) when every one is damaged; other
    errors of ``load`` propagate."""
    damaged: list[tuple[Path, DamagedFileError]] = []
    for path in reversed(paths):
        try:
            return path, load(path), damaged
        except DamagedFileError as err:
            damaged.append((path, err))
    raise ValueError(
        f"{what}: none of its {len(paths)} checkpoints is intact "
        f"({'; '.join(str(err) for _, err in damaged)}); they are left as they are"
    )


def set_aside(path: Path) -> Path:
    """Renames the damaged ``path`` to ``path.damaged`` (``.damaged.N`` where that is taken) and
    returns the new name: the file is kept for inspection but leaves the checkpoint glob, and a
    rewrite of its epoch neither overwrites nor prunes it."""
    aside, n = path.with_name(path.name + ".damaged"), 0
    while aside.exists():
        n += 1
        aside = path.with_name(f"{path.name}.damaged.{n}")
    path.rename(aside)
    return aside
