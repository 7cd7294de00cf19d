"""The torch.export / AOTInductor format of an exported encoder (``dse export --format aoti``,
``FILE.pt2``), the second runtime beside TorchScript (docs/reward-models.md).

:class:`~dse.irl.export.ExportedEncoder` is traced by ``torch.export.export`` for the planner's
input, one policy set of K policies (batch 1, all shapes static), compiled ahead of time by
``torch._inductor.aoti_compile_and_package`` into a package that holds the kernels as a shared
library for this CPU, and the dse metadata under the package metadata key ``dse_meta.json``. The
C++ planner loads it with ``torch::inductor::AOTIModelPackageLoader`` (cpp/src/aoti_runtime.cpp);
Python reads it back with ``torch._inductor.aoti_load_package`` for the export check.

Compiling needs a C++ compiler (g++) at export time, never at planning time. The kernels are
built for the exporting machine's instruction set (``AOTI_CPU_ISA`` in the metadata, e.g.
AVX2); a machine without it refuses the file by name rather than crash on it."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from dse.irl.checkpoint_files import check_container
from dse.util.io import parse_json_text

META_KEY = "dse_meta.json"
# A compiled package checks the shapes of its inputs only when this is set (else a wrong shape
# reads out of bounds); dse sets it to 1 before loading one, unless it is set already.
CHECK_INPUTS_ENV = "AOTI_RUNTIME_CHECK_INPUTS"


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """torch.export / inductor warn about their own internals (deprecated pytree classes in
    copyreg, an outdated-package log line on a non-.pt2 name); pytest runs with warnings as
    errors, and none of them is about the model."""
    loggers = [logging.getLogger(n) for n in ("torch.export", "torch._inductor", "torch._dynamo")]
    levels = [lg.level for lg in loggers]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        warnings.simplefilter("ignore", UserWarning)
        # torch.export goes through torch.jit internals that warn of their own deprecation.
        warnings.filterwarnings("ignore", r"`torch\.jit\.", DeprecationWarning)
        for lg in loggers:
            lg.setLevel(logging.ERROR)
        try:
            yield
        finally:
            for lg, level in zip(loggers, levels, strict=True):
                lg.setLevel(level)


class PackagedEncoder:
    """A loaded package called like the exported module: ``(features (B, K, 15), actions
    (B, K, 8), valid (B, K))`` -> (B, 15), one policy set at a time (the compiled shape; a
    Python loop over cycles, for the export check and the tests, never over policies)."""

    def __init__(self, compiled: Any):
        self.compiled = compiled

    def __call__(
        self, features: torch.Tensor, actions: torch.Tensor, valid: torch.Tensor
    ) -> torch.Tensor:
        rows = [
            self.compiled(
                features[i : i + 1].contiguous(),
                actions[i : i + 1].contiguous(),
                valid[i : i + 1].contiguous(),
            )
            for i in range(features.shape[0])
        ]
        return torch.cat(rows) if rows else torch.empty((0, 15))

    def metadata(self) -> dict[str, str]:
        """The package metadata (``dse_meta.json``, ``AOTI_CPU_ISA``, ...)."""
        return dict(self.compiled.get_metadata())


def compile_package(
    wrapper: torch.nn.Module, example: tuple[torch.Tensor, ...], path: Path, meta: dict[str, Any]
) -> None:
    """Exports ``wrapper`` (eval mode) on ``example`` inputs (features (1, K, 15), actions
    (1, K, 8), valid (1, K): static shapes) and writes the compiled AOTInductor package to
    ``path`` (any name: compiled in a temporary folder, then copied). A dynamic batch is not
    offered: the planner runs one set per cycle, and inductor bounded the conv encoder's batch
    at 15 when it was dynamic."""
    with _quiet(), torch.no_grad(), tempfile.TemporaryDirectory(prefix="dse-aoti-") as tmp:
        program = torch.export.export(wrapper, example, strict=False)
        package = torch._inductor.aoti_compile_and_package(
            program,
            package_path=str(Path(tmp) / "encoder.pt2"),
            inductor_configs={
                "aot_inductor.metadata": {META_KEY: json.dumps(meta)},
            },
        )
        shutil.copyfile(package, path)


def load_package(path: Path) -> tuple[PackagedEncoder, dict[str, Any]]:
    """(:class:`PackagedEncoder`, dse metadata) of a ``.pt2`` package; ValueError naming the file
    for a damaged zip (CRCs checked before anything is loaded: the package holds machine code),
    a package that does not load, or one without dse metadata."""
    check_container(path, "AOTInductor reward model")
    os.environ.setdefault(CHECK_INPUTS_ENV, "1")
    try:
        with _quiet():
            compiled = torch._inductor.aoti_load_package(str(path))
    except (RuntimeError, ValueError, OSError) as err:
        raise ValueError(f"{path} is not a loadable AOTInductor package: {err}") from None
    metadata = compiled.get_metadata()
    if META_KEY not in metadata:
        raise ValueError(f"{path}: the package has no {META_KEY} (export it with `dse export`)")
    return PackagedEncoder(compiled), parse_json_text(metadata[META_KEY], f"{path}: {META_KEY}")


__all__ = ["CHECK_INPUTS_ENV", "META_KEY", "PackagedEncoder", "compile_package", "load_package"]
