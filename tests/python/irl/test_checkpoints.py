"""Damaged torch files: checkpoints, model.pt and exported TorchScript models that are
truncated, fail a CRC, are random bytes or hold a weight that is not finite or beyond the limit
are refused by file name (never read as a model), and a resume falls back over a damaged newest
checkpoint to the intact one before it, keeping the damaged file."""

from __future__ import annotations

import json
import re
import shutil
import struct
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from dse.apps.cli import main
from dse.data.buffer import SPLITS, ShardWriter, create_or_check_manifest
from dse.irl import load_model
from dse.irl.checkpoint_files import WEIGHT_LIMIT, same_payload, save_torch_file
from dse.irl.export import export_run, load_exported
from dse.irl.train import TrainConfig, checkpoints, load_checkpoint, save_model, train

P, STEPS, CYCLES = 32, 2, 16  # policies, rollout steps, cycles per segment
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def buffer(tmp_path_factory) -> Path:
    """Four segments of random policy sets (segment 3 the test split), demonstrations drawn
    from a hidden reward: enough for a few fast epochs of every method."""
    root = tmp_path_factory.mktemp("ckpt") / "buffer"
    rng = np.random.default_rng(0)
    create_or_check_manifest(root, {"policies": P, "steps": STEPS})
    hidden = rng.uniform(0.2, 3.0, 15)
    for segment in range(4):
        split = "test" if segment == 3 else "train"
        attrs = {"situation": 1, "split": split, "drive_id": 0, "segment_id": segment}
        w = ShardWriter(root, 0, segment, P, STEPS, attrs)
        for k in range(CYCLES):
            f = rng.exponential(1.0, (P, 15)).astype(np.float32)
            p = np.exp(-f @ hidden - (-f @ hidden).max())
            demo = int(rng.choice(P, p=p / p.sum()))
            w.append(
                {
                    "features": f,
                    "actions": rng.normal(size=(P, 8)),
                    "valid": np.ones(P, dtype=bool),
                    "distance": np.abs(f[:, :2] - f[demo, :2]).sum(-1),
                    "demo_index": demo,
                    "demo_distance": 0.0,
                    "filtered": False,
                    "situation": 1,
                    "situation_hindsight": 1,
                    "segment_id": segment,
                    "drive_id": 0,
                    "split": SPLITS[split],
                    "ego_state": np.zeros(6),
                    "time_s": 0.1 * (segment * CYCLES + k),
                    "route_s": 0.0,
                    "status": 0,
                    "optimal_index": 0,
                    "human_path": np.zeros((STEPS + 1, 2)),
                }
            )
        w.finish()
    return root


def _config(**kw: Any) -> TrainConfig:
    base: dict[str, Any] = {"method": "piirl", "epochs": 2, "progress": False, "threads": 1}
    return TrainConfig(**{**base, "validation": 0.0, **kw})


@pytest.fixture(scope="module")
def run(buffer: Path, tmp_path_factory) -> Path:
    """A two-epoch piirl run (checkpoints epoch_0001.pt and epoch_0002.pt, model.pt)."""
    return train(buffer, _config(), tmp_path_factory.mktemp("ckpt") / "run").run_dir


def _copy(run: Path, tmp_path: Path, name: str = "run") -> Path:
    return Path(shutil.copytree(run, tmp_path / name))


def _data_offset(raw: bytes, member: str) -> int:
    """Where the bytes of the zip member whose name ends in ``member`` begin in ``raw``."""
    import io

    with zipfile.ZipFile(io.BytesIO(raw)) as z:
        info = next(i for i in z.infolist() if i.filename.endswith(member))
    name_len, extra_len = struct.unpack(
        "<HH", raw[info.header_offset + 26 : info.header_offset + 30]
    )
    return info.header_offset + 30 + name_len + extra_len


def _flip(path: Path, offset: int) -> None:
    raw = bytearray(path.read_bytes())
    raw[offset] ^= 0x01
    path.write_bytes(bytes(raw))


def _set_weight(path: Path, value: float, key: str = "log_theta") -> None:
    payload = torch.load(path, weights_only=True)
    payload["state_dict"][key].view(-1)[3] = value
    torch.save(payload, path)


def _scores(rows: list[dict[str, float]]) -> list[dict[str, float]]:
    """The metric rows without their timings."""
    timing = ("seconds", "eval_seconds", "elapsed_s")
    return [{k: v for k, v in r.items() if k not in timing} for r in rows]


# --- resume ----------------------------------------------------------------------------------


def test_a_truncated_last_checkpoint_falls_back_to_the_one_before(
    buffer: Path, run: Path, tmp_path: Path, capsys
) -> None:
    cut, reference = _copy(run, tmp_path, "cut"), _copy(run, tmp_path, "reference")
    last = cut / "checkpoints" / "epoch_0002.pt"
    truncated = last.read_bytes()[: last.stat().st_size // 2]
    last.write_bytes(truncated)
    (reference / "checkpoints" / "epoch_0002.pt").unlink()

    resumed = train(buffer, _config(epochs=3), cut, resume=True)
    err = capsys.readouterr().err
    assert f"{last} is damaged: truncated" in err
    assert f"resuming from {cut / 'checkpoints' / 'epoch_0001.pt'} instead" in err
    # Kept, byte for byte, out of the way of the epoch 2 written again.
    aside = cut / "checkpoints" / "epoch_0002.pt.damaged"
    assert f"kept as {aside}" in err and aside.read_bytes() == truncated
    assert [p.name for p in checkpoints(cut)] == ["epoch_0002.pt", "epoch_0003.pt"]

    expected = train(buffer, _config(epochs=3), reference, resume=True)
    np.testing.assert_equal(_scores(resumed.metrics), _scores(expected.metrics))  # NaN == NaN
    assert [r["epoch"] for r in resumed.metrics] == [0, 1, 2, 3]
    for k, v in expected.model.state_dict().items():
        assert torch.equal(resumed.model.state_dict()[k], v), k


def test_a_resume_without_an_intact_checkpoint_is_refused_leaving_the_files(
    buffer: Path, run: Path, tmp_path: Path
) -> None:
    cut = _copy(run, tmp_path)
    first, last = checkpoints(cut)
    first.write_bytes(first.read_bytes()[:100])
    _set_weight(last, 1e30)
    before = {p.name: p.read_bytes() for p in (cut / "checkpoints").iterdir()}
    with pytest.raises(ValueError, match=r"cannot resume .*none of its 2 checkpoints is intact"):
        train(buffer, _config(epochs=3), cut, resume=True)
    assert {p.name: p.read_bytes() for p in (cut / "checkpoints").iterdir()} == before


def test_the_cli_resume_of_a_1e30_checkpoint_warns_and_uses_the_one_before(
    buffer: Path, run: Path, tmp_path: Path, capsys
) -> None:
    cut = _copy(run, tmp_path)
    _set_weight(cut / "checkpoints" / "epoch_0002.pt", 1e30)
    args = ["train", str(buffer), "--out", str(cut), "--epochs", "3", "--resume"]
    assert main([*args, "--validation", "0", "--no-progress", "--threads", "1"]) == 0
    err = capsys.readouterr().err
    assert (
        "epoch_0002.pt is damaged or from a diverged run: tensor state_dict.log_theta[0, 3]" in err
    )
    assert "resuming from" in err and "epoch_0001.pt instead" in err
    final = load_checkpoint(cut / "checkpoints" / "epoch_0003.pt")
    assert float(final["state_dict"]["log_theta"].abs().max()) < 100
    assert 0 < final["metrics"][-1]["train_loss"] < 100  # not the 3.6e10


def test_the_cli_trains_and_resumes_without_a_test_split(buffer: Path, tmp_path: Path) -> None:
    """--test-split none (a buffer of one's own may have no test split): no test metrics, and
    the resumed run keeps the choice without being told again."""
    out = tmp_path / "no_test"
    args = ["train", str(buffer), "--out", str(out), "--validation", "0", "--no-progress"]
    assert main([*args, "--epochs", "1", "--test-split", "none"]) == 0
    assert main([*args, "--epochs", "2", "--resume"]) == 0
    rows = json.loads((out / "metrics.json").read_text())
    assert [r["epoch"] for r in rows] == [0, 1, 2]
    assert all("train_ed" in r and not any(k.startswith("test_") for k in r) for r in rows)
    assert json.loads((out / "config.json").read_text())["config"]["test_split"] is None


def test_a_resume_of_a_finished_run_keeps_its_model_file(buffer: Path, tmp_path: Path) -> None:
    """The model file of a finished run is not rewritten by a resume (torch.save of equal values
    is not always byte-identical, and an evaluation read back on resume is stamped with its
    bytes); a resume that trains on rewrites it."""
    out = tmp_path / "finished"
    args = ["train", str(buffer), "--out", str(out), "--no-progress", "--validation", "0"]
    assert main([*args, "--epochs", "1"]) == 0
    model = out / "model.pt"
    before = (model.read_bytes(), model.stat().st_mtime_ns)
    assert main([*args, "--epochs", "1", "--resume"]) == 0
    assert (model.read_bytes(), model.stat().st_mtime_ns) == before
    assert main([*args, "--epochs", "2", "--resume"]) == 0  # the last epoch is kept: another
    assert model.read_bytes() != before[0]


def test_same_payload_compares_values_dtypes_and_key_order(tmp_path: Path) -> None:
    a = {"x": torch.ones(3), "n": [1, (2.0, "s")], "none": None}
    assert same_payload(a, {"x": torch.ones(3), "n": [1, (2.0, "s")], "none": None})
    assert not same_payload(a, {"x": torch.ones(3, dtype=torch.float64), "n": [1, (2.0, "s")],
                                "none": None})  # fmt: skip
    assert not same_payload(a, {"n": [1, (2.0, "s")], "x": torch.ones(3), "none": None})
    assert not same_payload(a, {"x": torch.ones(3), "n": [1, [2.0, "s"]], "none": None})
    assert not same_payload({"v": float("nan")}, {"v": float("nan")})
    assert not same_payload({"t": torch.ones(2)}, {"t": 1.0})
    path = tmp_path / "m.pt"
    save_torch_file(a, path, keep_same=True)
    stamp = path.stat().st_mtime_ns
    save_torch_file({**a}, path, keep_same=True)
    assert path.stat().st_mtime_ns == stamp
    save_torch_file({**a, "x": torch.zeros(3)}, path, keep_same=True)
    assert torch.equal(torch.load(path, weights_only=True)["x"], torch.zeros(3))
    path.write_bytes(b"damaged")
    save_torch_file(a, path, keep_same=True)  # a damaged file is written anew
    assert same_payload(torch.load(path, weights_only=True), a)


# --- what load refuses -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("value", "shown"), [(1e30, "1e+30"), (-3e7, "-3e+07"), (float("nan"), "nan")]
)
def test_a_weight_beyond_the_limit_or_not_finite_is_refused_naming_the_tensor(
    run: Path, tmp_path: Path, value: float, shown: str
) -> None:
    cut = _copy(run, tmp_path)
    ckpt = cut / "checkpoints" / "epoch_0002.pt"
    _set_weight(ckpt, value)
    message = (
        f"{ckpt} is damaged or from a diverged run: tensor state_dict.log_theta[0, 3] = {shown} "
        "(1 of 15 values out of bounds; must be finite with |value| <= 1e+06)"
    )
    with pytest.raises(ValueError, match=re.escape(message)):
        load_checkpoint(ckpt)
    _set_weight(cut / "model.pt", value)
    with pytest.raises(ValueError, match=rf"model\.pt is damaged .* = {re.escape(shown)} "):
        load_model(cut)


def test_non_finite_optimiser_state_and_best_state_are_refused(run: Path, tmp_path: Path) -> None:
    ckpt = _copy(run, tmp_path) / "checkpoints" / "epoch_0002.pt"
    payload = torch.load(ckpt, weights_only=True)
    payload["optimizer"]["state"][0]["exp_avg_sq"][0, 2] = float("inf")
    torch.save(payload, ckpt)
    with pytest.raises(ValueError, match=r"optimizer\.state\.0\.exp_avg_sq\[0, 2\] = inf .*1e\+12"):
        load_checkpoint(ckpt)
    payload = torch.load(run / "checkpoints" / "epoch_0002.pt", weights_only=True)
    payload["best"] = {"metric": "m", "epoch": 1, "value": 0.0, "state": {"w": torch.tensor([2e6])}}
    torch.save(payload, ckpt)
    with pytest.raises(ValueError, match=r"tensor best\.state\.w\[0\] = 2e\+06"):
        load_checkpoint(ckpt)


def test_a_one_byte_flip_is_refused_naming_the_file_and_the_member(
    run: Path, tmp_path: Path
) -> None:
    model = _copy(run, tmp_path) / "model.pt"
    _flip(model, _data_offset(model.read_bytes(), "data/0") + 5)
    with pytest.raises(
        ValueError, match=rf"{re.escape(str(model))} is damaged: CRC mismatch in member '.*data/0'"
    ):
        load_model(model)


def test_every_one_byte_flip_of_a_checkpoint_is_refused_or_harmless(
    run: Path, tmp_path: Path
) -> None:
    """A flip lands in a member's bytes (CRC), the zip directory, or a field no reader uses
    (local header copies, alignment padding): the payload then loads unchanged."""
    src = run / "checkpoints" / "epoch_0002.pt"
    raw = src.read_bytes()
    reference = load_checkpoint(src)
    path = tmp_path / "flipped.pt"
    refused = 0
    for offset in range(0, len(raw), 7):
        flipped = bytearray(raw)
        flipped[offset] ^= 0xFF
        path.write_bytes(bytes(flipped))
        try:
            payload = load_checkpoint(path)
        except ValueError as err:
            assert str(err).startswith(f"{path} is damaged"), (offset, str(err))
            refused += 1
            continue
        torch.testing.assert_close(payload["state_dict"], reference["state_dict"], rtol=0, atol=0)
        torch.testing.assert_close(payload["optimizer"], reference["optimizer"], rtol=0, atol=0)
        np.testing.assert_equal(payload["metrics"], reference["metrics"], err_msg=str(offset))
    assert refused > len(raw) // 10  # the member bytes are most of the file


def test_random_bytes_empty_and_foreign_files_get_a_clear_message(tmp_path: Path) -> None:
    junk = tmp_path / "junk.pt"
    junk.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(
        ValueError, match=rf"{re.escape(str(junk))} is not a dse-irl-model file \(not a zip archive"
    ):
        load_model(junk)
    try:
        load_model(junk)
    except ValueError as err:
        assert "Weights only" not in str(err) and "weights_only" not in str(err)
    junk.write_bytes(b"")
    with pytest.raises(
        ValueError, match=rf"{re.escape(str(junk))} is damaged: it is empty \(0 bytes"
    ):
        load_checkpoint(junk)
    torch.save({"net": torch.nn.Linear(2, 2)}, junk)
    foreign = f"{junk} is not a dse-irl-model file: it holds a torch.nn.modules.linear.Linear"
    with pytest.raises(ValueError, match=re.escape(foreign)):
        load_model(junk)


# --- what save refuses, export ---------------------------------------------------------------


def test_a_model_beyond_the_limit_is_not_written(run: Path, tmp_path: Path) -> None:
    model, meta = load_model(run)
    with torch.no_grad():
        model.state_dict()["log_theta"].view(-1)[0] = 10 * WEIGHT_LIMIT
    path = tmp_path / "model.pt"
    with pytest.raises(ValueError, match=r"model\.pt not written: tensor state_dict\.log_theta"):
        save_model(model, _config(), path, meta["buffer"])
    assert not path.exists() and not (tmp_path / "model.pt.tmp").exists()


def test_export_refuses_a_model_with_a_bad_weight(run: Path, tmp_path: Path, capsys) -> None:
    cut = _copy(run, tmp_path)
    _set_weight(cut / "model.pt", 1e30)
    with pytest.raises(ValueError, match=r"model\.pt is damaged .*log_theta\[0, 3\] = 1e\+30"):
        export_run(cut)
    assert main(["export", str(cut)]) == 2
    assert "1e+30" in capsys.readouterr().err
    assert not (cut / "reward_model.json").exists()


def test_a_flipped_exported_torchscript_model_is_refused(buffer: Path, tmp_path: Path) -> None:
    """torch.jit.load itself checks no CRC: a flipped weight byte would load as a model."""
    config = _config(method="pidirl", epochs=1, subset=P, batch_size=16)
    enc = train(buffer, config, tmp_path / "pidirl").run_dir
    exported = Path(export_run(enc)["path"])
    load_exported(exported)
    _flip(exported, _data_offset(exported.read_bytes(), "data/1") + 7)
    with pytest.raises(
        ValueError, match=rf"{re.escape(str(exported))} is damaged: CRC mismatch in member"
    ):
        load_exported(exported)


def _drop_config_field(run: Path, name: str) -> None:
    """Every checkpoint of ``run`` as written before the field ``name`` existed."""
    for ckpt in checkpoints(run):
        payload = torch.load(ckpt, weights_only=True)
        del payload["config"][name]
        torch.save(payload, ckpt)


def test_a_resume_compares_only_the_options_its_method_reads(buffer: Path, tmp_path) -> None:
    """A piirl checkpoint written before PILIRL's split options existed resumes (piirl never
    reads them), whereas a pilirl one is refused by name: its clusters started apart
    (split_epoch 0), which the default start (2) would not continue."""
    piirl = train(buffer, _config(epochs=1), tmp_path / "piirl").run_dir
    _drop_config_field(piirl, "split_epoch")
    resumed = train(buffer, _config(epochs=2, clusters=7), piirl, resume=True)
    assert [r["epoch"] for r in resumed.metrics] == [0, 1, 2]
    with pytest.raises(ValueError, match=r"the options \['lr'\] differ from its checkpoint"):
        train(buffer, _config(epochs=3, lr=0.2), piirl, resume=True)
    pilirl = train(buffer, _config(method="pilirl", epochs=1), tmp_path / "pilirl").run_dir
    _drop_config_field(pilirl, "split_epoch")
    with pytest.raises(ValueError, match=r"\['split_epoch'\] differ .*saved \[0\], given \[2\]"):
        train(buffer, _config(method="pilirl", epochs=2), pilirl, resume=True)
    train(buffer, _config(method="pilirl", epochs=2, split_epoch=0), pilirl, resume=True)
