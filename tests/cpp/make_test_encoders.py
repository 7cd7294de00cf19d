"""Writes the TorchScript archives the C++ reward-model tests load (run by CMake at build time
with the Python that builds dse). Each is a tiny hand-written network with a closed-form output,
so the C++ test can check the values, plus deliberately broken files:

good.pt        theta_j = 1 + mean over valid policies of f[:, j] + 0.5 * mean of a[:, 0]  (B, 15)
wrong_shape.pt returns (B, 14)
nan.pt         returns NaN everywhere when any feature exceeds 1000, else as good.pt
raises.pt      raises when any feature exceeds 1000
no_meta.pt     good.pt without dse_meta.json
not_encoder.pt good.pt whose metadata says "linear"
old_schema.pt  good.pt with schema_version 0
huge_history.pt, huge_subset.pt  good.pt whose metadata asks for h = 2e9, K = 2e9
truncated.pt   the first half of good.pt
bitflip.pt     good.pt with one bit of a stored member flipped (its CRC-32 no longer matches)
good.pt2       good as an AOTInductor package (torch.export, aoti_compile_and_package)
foreign_isa.pt2, bitflip.pt2  good.pt2 compiled "for NEON" (its metadata says so), and with one
               bit of its shared library flipped
wrong_k.pt2    good.pt2 whose metadata says subset 16 (the network was compiled for 8)
"""

import json
import logging
import sys
import warnings
import zipfile
from pathlib import Path

import torch
from torch import nn

FEATURES = (
    "lon_acceleration lon_jerk lon_velocity lat_acceleration lat_jerk centerline direction "
    "proximity curbs lat_overshooting lane_change_delay state_class maneuver_space "
    "end_direction min_progress"
).split()
SUBSET = 8
ENCODER = {"architecture": "conv", "subset": SUBSET, "subset_rule": "stride", "history": 2}


def good(f: torch.Tensor, a: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    m = v.to(f.dtype).unsqueeze(-1)
    n = m.sum(1).clamp(min=1.0)
    return 1.0 + (f * m).sum(1) / n + 0.5 * ((a[..., :1] * m).sum(1) / n)


class Good(nn.Module):
    def forward(self, f: torch.Tensor, a: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        return good(f, a, v)


class WrongShape(nn.Module):
    def forward(self, f: torch.Tensor, a: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        return good(f, a, v)[:, :14]


class NaN(nn.Module):
    def forward(self, f: torch.Tensor, a: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        out = good(f, a, v)
        if bool((f > 1000.0).any()):
            out = out * float("nan")
        return out


class Raises(nn.Module):
    def forward(self, f: torch.Tensor, a: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        if bool((f > 1000.0).any()):
            raise RuntimeError("feature out of range")
        return good(f, a, v)


def meta(**overrides: object) -> str:
    doc = {
        "kind": "dse-reward-model",
        "schema_version": 1,
        "model": "encoder",
        "method": "pidirl",
        "run_id": "test-encoder",
        "feature_names": FEATURES,
        "trained_on": {"buffer": "", "scenarios": ["straight"], "policies": 64},
        "dse_version": "test",
        "encoder": ENCODER,
    }
    doc.update(overrides)
    return json.dumps(doc)


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.jit.script is deprecated upstream
        classes = {"good": Good, "wrong_shape": WrongShape, "nan": NaN, "raises": Raises}
        modules = {k: torch.jit.script(c()) for k, c in classes.items()}
    extra = {"dse_meta.json": meta()}
    for name, module in modules.items():
        torch.jit.save(module, str(out / f"{name}.pt"), _extra_files=extra)
    torch.jit.save(modules["good"], str(out / "no_meta.pt"))
    for name, doc in (
        ("not_encoder", meta(model="linear")),
        ("old_schema", meta(schema_version=0)),
        ("huge_history", meta(encoder={**ENCODER, "history": 2_000_000_000})),
        ("huge_subset", meta(encoder={**ENCODER, "subset": 2_000_000_000})),
    ):
        torch.jit.save(
            modules["good"], str(out / f"{name}.pt"), _extra_files={"dse_meta.json": doc}
        )
    data = (out / "good.pt").read_bytes()
    (out / "truncated.pt").write_bytes(data[: len(data) // 2])
    flip_bit(out / "good.pt", out / "bitflip.pt", "data/")
    write_aoti(out)


def flip_bit(src: Path, dst: Path, member: str) -> None:
    """``src`` with one bit flipped in the middle of the first stored member whose name holds
    ``member``."""
    with zipfile.ZipFile(src) as archive:
        info = next(i for i in archive.infolist() if member in i.filename and i.file_size > 8)
    data = bytearray(src.read_bytes())
    name_len, extra_len = (
        int.from_bytes(data[info.header_offset + 26 : info.header_offset + 28], "little"),
        int.from_bytes(data[info.header_offset + 28 : info.header_offset + 30], "little"),
    )
    at = info.header_offset + 30 + name_len + extra_len + info.file_size // 2
    data[at] ^= 0x10
    dst.write_bytes(bytes(data))


def write_aoti(out: Path) -> None:
    """good.pt2 and its broken copies."""
    logging.getLogger("torch").setLevel(logging.ERROR)
    # One policy set (batch 1, static shapes), as dse export --format aoti compiles.
    example = (
        torch.rand(1, SUBSET, 15),
        torch.rand(1, SUBSET, 8),
        torch.ones(1, SUBSET, dtype=torch.bool),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        program = torch.export.export(Good(), example, strict=False)
        torch._inductor.aoti_compile_and_package(
            program,
            package_path=str(out / "good.pt2"),
            inductor_configs={"aot_inductor.metadata": {"dse_meta.json": meta()}},
        )
    rewrite_metadata(out / "good.pt2", out / "foreign_isa.pt2", AOTI_CPU_ISA="NEON")
    wrong_k = meta(encoder={**ENCODER, "subset": 2 * SUBSET})
    rewrite_metadata(out / "good.pt2", out / "wrong_k.pt2", **{"dse_meta.json": wrong_k})
    flip_bit(out / "good.pt2", out / "bitflip.pt2", ".so")


def rewrite_metadata(src: Path, dst: Path, **entries: str) -> None:
    """A copy of the package ``src`` whose metadata has ``entries`` (CRCs recomputed)."""
    with zipfile.ZipFile(src) as old, zipfile.ZipFile(dst, "w") as new:
        for info in old.infolist():
            data = old.read(info)
            if info.filename.endswith("_metadata.json"):
                data = json.dumps({**json.loads(data), **entries}).encode()
            new.writestr(info.filename, data, compress_type=zipfile.ZIP_STORED)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
