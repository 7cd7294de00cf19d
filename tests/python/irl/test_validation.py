"""Model selection without the test split: the validation split holds out whole segments /
recording files of the train split only, the kept epoch is the argmin of the chosen validation
metric (test metrics cannot change it), bad shares raise, resume keeps the best, early stopping
and the learning-rate schedule do what metrics.json says."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from dse.apps import cli
from dse.data.buffer import SPLITS, Buffer, ShardWriter, create_or_check_manifest
from dse.irl import load_cycles, load_model, validation_split
from dse.irl.selection import LR_SCHEDULES, SELECT_METRICS, best_epoch, evaluate_split, lr_factor
from dse.irl.train import TrainConfig, train

P, STEPS, CYCLES = 32, 2, 24  # policies, rollout steps, cycles per (drive, segment)
# A step at which the validation metrics improve for a few epochs and then wander, so that
# the best epoch is neither the initialisation nor the last (asserted where it matters).
LR = 0.3

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _write_buffer(root: Path, shards: list[dict[str, Any]], multi: bool, seed: int = 0) -> Path:
    """A small buffer of random policy sets whose demonstrations are drawn from a hidden
    per-situation reward. ``shards``: drive, segment, situation, split (and attrs) of each."""
    rng = np.random.default_rng(seed)
    manifest: dict[str, Any] = {"policies": P, "steps": STEPS}
    if multi:
        manifest["scenarios"] = [{"drive_id": s["drive"]} for s in shards]
    create_or_check_manifest(root, manifest)
    hidden = {k: rng.uniform(0.2, 3.0, 15) for k in range(1, 5)}
    for s in shards:
        attrs = {k: s[k] for k in ("situation", "split")}
        attrs.update(drive_id=s["drive"], segment_id=s["segment"], **s.get("attrs", {}))
        w = ShardWriter(root, s["drive"], s["segment"], P, STEPS, attrs)
        for k in range(CYCLES):
            f = rng.exponential(1.0, (P, 15)).astype(np.float32)
            logits = -f @ hidden[s["situation"]]
            p = np.exp(logits - logits.max())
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
                    "situation": s["situation"],
                    "situation_hindsight": s["situation"],
                    "segment_id": s["segment"],
                    "drive_id": s["drive"],
                    "split": SPLITS[s["split"]],
                    "ego_state": np.zeros(6),
                    "time_s": 0.1 * (s["segment"] * CYCLES + k),
                    "route_s": 0.0,
                    "status": 0,
                    "optimal_index": 0,
                    "human_path": np.zeros((STEPS + 1, 2)),
                }
            )
        w.finish()
    return root


def _course_shards(drives: int = 2) -> list[dict[str, Any]]:
    """Segments 0-11, situations 1-4 in turn, every third segment a test one, on every drive."""
    return [
        {
            "drive": d,
            "segment": g,
            "situation": g % 4 + 1,
            "split": "test" if g % 3 == 2 else "train",
        }
        for d in range(drives)
        for g in range(12)
    ]


@pytest.fixture(scope="module")
def course(tmp_path_factory) -> Path:
    return _write_buffer(tmp_path_factory.mktemp("val") / "course", _course_shards(), multi=False)


@pytest.fixture(scope="module")
def real(tmp_path_factory) -> Path:
    """Five recording files of two folders, one to three vehicles (drives) each."""
    shards, drive = [], 0
    for f, (folder, vehicles, split) in enumerate(
        [
            ("a", 2, "train"),
            ("a", 1, "train"),
            ("a", 2, "test"),
            ("b", 3, "train"),
            ("b", 1, "train"),
        ]
    ):
        for _ in range(vehicles):
            group = f"{folder}/file{f}"
            attrs = {"group": group, "source": f"{group}/{drive}", "local_segment_id": 0}
            shards.append(
                {"drive": drive, "segment": drive, "situation": 4, "split": split, "attrs": attrs}
            )
            drive += 1
    return _write_buffer(tmp_path_factory.mktemp("val") / "real", shards, multi=True)


def _config(**kw: Any) -> TrainConfig:
    base: dict[str, Any] = {"method": "piirl", "epochs": 6, "progress": False, "threads": 1}
    base["select"] = "val_nll"  # smooth on this random data; both are tested below
    return TrainConfig(**{**base, **kw})


# --- the split -------------------------------------------------------------------------------


def test_validation_holds_out_whole_train_segments_of_every_situation(course: Path) -> None:
    buf = Buffer(course)
    split = validation_split(buf, 0.2)
    assert split.unit == "segment"
    train = set(buf.select("train", include_filtered=True).tolist())
    fit, val = set(split.fit.tolist()), set(split.val.tolist())
    assert fit and val and not fit & val and fit | val == train  # nothing from test
    seg = buf.index["segment_id"]
    val_segments = set(seg[split.val].tolist())
    assert not val_segments & set(seg[split.fit].tolist())  # whole segments, every drive's
    assert {f"segment {s}" for s in val_segments} == set(split.groups)
    # Every situation has two train segments here: each gives one to validation.
    assert sorted(buf.index["situation"][split.val].tolist()) == sorted(
        np.repeat([1, 2, 3, 4], 2 * CYCLES).tolist()
    )
    again = validation_split(Buffer(course), 0.2)
    assert np.array_equal(again.val, split.val)  # deterministic


def test_validation_holds_out_whole_files_else_drives(real: Path, tmp_path: Path) -> None:
    buf = Buffer(real)
    split = validation_split(buf, 0.3)
    assert split.unit == "file"
    groups = {int(p): buf.shard_attrs(int(p))["group"] for p in np.flatnonzero(np.ones(len(buf)))}
    val_files = {groups[int(p)] for p in split.val}
    fit_files = {groups[int(p)] for p in split.fit}
    assert val_files == set(split.groups) and not val_files & fit_files
    assert "a/file2" not in val_files | fit_files  # the test file
    assert {g.split("/")[0] for g in val_files} == {"a", "b"}  # per folder

    # One training file of three vehicles: whole drives instead.
    shards = [
        {"drive": d, "segment": d, "situation": 4, "split": "train", "attrs": {"group": "a/f"}}
        for d in range(3)
    ]
    one = Buffer(_write_buffer(tmp_path / "one", shards, multi=True))
    split = validation_split(one, 0.3)
    assert split.unit == "drive" and len(split.groups) == 1
    held = int(split.groups[0].split()[1])
    assert set(one.index["drive_id"][split.val].tolist()) == {held}
    assert held not in set(one.index["drive_id"][split.fit].tolist())


def test_bad_validation_raises_naming_the_field_and_the_limit(course: Path, tmp_path: Path) -> None:
    for bad in (-0.1, 1.0, 1.5, math.nan):
        with pytest.raises(ValueError, match=r"TrainConfig\.validation must be in \[0, 1\)"):
            _config(validation=bad)
    # Two train segments a situation: a share of 0.8 would hold out both.
    with pytest.raises(ValueError, match=r"TrainConfig\.validation=0.8 would hold out all 2 "):
        train(course, _config(validation=0.8), tmp_path / "r")
    with pytest.raises(ValueError, match=r"choose TrainConfig\.validation < 0\.75"):
        train(course, _config(validation=0.8), tmp_path / "r")
    one = [{"drive": 0, "segment": 0, "situation": 4, "split": "train"}]
    single = _write_buffer(tmp_path / "single", one, multi=False)
    with pytest.raises(ValueError, match=r"single segment of a single drive.*validation=0"):
        train(single, _config(test_split=None), tmp_path / "s")
    with pytest.raises(ValueError, match=r"TrainConfig\.select must be one of"):
        _config(select="test_nll")
    with pytest.raises(ValueError, match=r"TrainConfig\.patience needs a validation split"):
        _config(validation=0.0, patience=2)
    with pytest.raises(ValueError, match=r"TrainConfig\.lr_schedule must be one of"):
        _config(lr_schedule="warm")


def test_load_cycles_reads_given_positions(course: Path) -> None:
    split = validation_split(Buffer(course), 0.2)
    data = load_cycles(course, "val", positions=split.val)
    assert data.split == "val" and sorted(data.position.tolist()) == split.val.tolist()
    with pytest.raises(ValueError, match="positions must be in"):
        load_cycles(course, "val", positions=np.array([len(Buffer(course))]))


# --- selection -------------------------------------------------------------------------------


def _rows(run: Path) -> list[dict[str, float]]:
    return list(json.loads((run / "metrics.json").read_text()))


@pytest.mark.parametrize("select", ["val_nll", "val_optimal_distance"])
def test_kept_epoch_is_the_validation_argmin_not_the_last(
    course: Path, tmp_path: Path, select: str
) -> None:
    result = train(course, _config(lr=LR, epochs=8, select=select), tmp_path / "run")
    rows = _rows(tmp_path / "run")
    values = [r[select] for r in rows]
    kept = int(np.argmin(values))
    assert 0 < kept < len(rows) - 1, values
    assert result.selection["epoch"] == kept == best_epoch(rows, select)[0]
    assert result.selection["selected_by"] == select
    assert result.selection["best_value"] == pytest.approx(values[kept])
    assert json.loads((tmp_path / "run" / "selection.json").read_text())["epoch"] == kept
    model, meta = load_model(tmp_path / "run")
    assert meta["epoch"] == kept and meta["selected_by"] == select
    assert meta["validation"]["groups"] == list(validation_split(Buffer(course), 0.2).groups)
    # The kept file holds that epoch's weights: it reproduces that epoch's validation metric.
    val = load_cycles(course, "val", positions=validation_split(Buffer(course), 0.2).val)
    assert evaluate_split(model, val, "val")[select] == pytest.approx(values[kept], rel=1e-5)


def test_test_metrics_do_not_choose_the_epoch(course: Path, tmp_path: Path) -> None:
    with_test = train(course, _config(lr=LR, epochs=8), tmp_path / "a")
    without = train(course, _config(lr=LR, epochs=8, test_split=None), tmp_path / "b")
    assert "test_nll" in with_test.metrics[0] and "test_nll" not in without.metrics[0]
    assert with_test.selection["epoch"] == without.selection["epoch"]
    for a, b in zip(with_test.metrics, without.metrics, strict=True):
        assert a["val_nll"] == pytest.approx(b["val_nll"], rel=1e-6)
    assert with_test.selection["epoch"] == int(np.argmin([r["val_nll"] for r in without.metrics]))


def test_initialisation_is_a_candidate(course: Path, tmp_path: Path) -> None:
    # A huge step ruins the weights in the first epoch: the initialisation stays the best.
    result = train(course, _config(lr=50.0, epochs=2, init_std=0.01), tmp_path / "run")
    rows = result.metrics
    assert rows[0]["val_nll"] < min(r["val_nll"] for r in rows[1:])
    assert result.selection["epoch"] == 0
    model, _ = load_model(tmp_path / "run")
    val = load_cycles(course, "val", positions=validation_split(Buffer(course), 0.2).val)
    assert evaluate_split(model, val, "val")["val_nll"] == pytest.approx(rows[0]["val_nll"])


def test_resume_keeps_the_best_epoch(course: Path, tmp_path: Path) -> None:
    whole = train(course, _config(lr=LR, epochs=8, keep_checkpoints=1), tmp_path / "whole")
    cut_at = 7
    assert 0 < whole.selection["epoch"] < cut_at  # the best lies before the cut ...
    train(course, _config(lr=LR, epochs=cut_at, keep_checkpoints=1), tmp_path / "cut")
    ckpts = sorted(p.name for p in (tmp_path / "cut" / "checkpoints").iterdir())
    assert ckpts == [f"epoch_{cut_at:04d}.pt"]  # ... and its own checkpoint is gone
    resumed = train(
        course, _config(lr=LR, epochs=8, keep_checkpoints=1), tmp_path / "cut", resume=True
    )
    assert resumed.selection["epoch"] == whole.selection["epoch"]
    assert resumed.selection["best_value"] == pytest.approx(whole.selection["best_value"])
    a, b = load_model(tmp_path / "whole")[0], load_model(tmp_path / "cut")[0]
    for (k, va), vb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        torch.testing.assert_close(va, vb, msg=k)


def test_early_stopping_and_validation_off(course: Path, tmp_path: Path) -> None:
    full = train(course, _config(lr=LR, epochs=8), tmp_path / "full")
    stopped = train(course, _config(lr=LR, epochs=8, patience=1), tmp_path / "stop")
    kept, last = stopped.selection["epoch"], int(stopped.metrics[-1]["epoch"])
    assert kept > 0
    # It stops after the first epoch that does not beat the best so far ...
    assert last == kept + 1 < 8 and stopped.selection["stopped_early_at"] == last
    assert kept == best_epoch(stopped.metrics, "val_nll")[0]
    assert stopped.metrics[-1]["val_nll"] >= stopped.metrics[kept]["val_nll"]
    # ... and until then it is the same run.
    for a, b in zip(stopped.metrics, full.metrics, strict=False):
        assert a["val_nll"] == pytest.approx(b["val_nll"], rel=1e-6)

    off = train(course, _config(lr=LR, epochs=3, validation=0.0), tmp_path / "off")
    assert off.selection["epoch"] == 3 and off.selection["selected_by"].startswith("last epoch")
    assert "val_nll" not in off.metrics[0] and off.selection["validation"] is None
    assert json.loads((tmp_path / "off" / "config.json").read_text())["val_cycles"] == 0


def test_lr_schedule_follows_lr_factor(course: Path, tmp_path: Path) -> None:
    run = train(course, _config(lr=0.1, epochs=4, lr_schedule="cosine"), tmp_path / "cos")
    lrs = [r["lr"] for r in run.metrics[1:]]
    assert lrs == pytest.approx([0.1 * lr_factor("cosine", e, 4) for e in range(1, 5)])
    assert lrs[0] == pytest.approx(0.1) and lrs[-1] < lrs[0] / 5
    assert [lr_factor("step", e, 8) for e in range(1, 9)] == pytest.approx(
        [1, 1, 1, 1, 0.1, 0.1, 0.01, 0.01]
    )


def test_cli_choices_match_the_library() -> None:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.choices and "train" in a.choices)
    trn = sub.choices["train"]
    opts = {a.dest: a for a in trn._actions}
    assert list(opts["select"].choices) == list(SELECT_METRICS)
    assert list(opts["lr_schedule"].choices) == list(LR_SCHEDULES)
    assert TrainConfig().validation == 0.2 and TrainConfig().select == "val_optimal_distance"


def test_a_run_from_before_validation_resumes_as_it_was(course: Path, tmp_path: Path) -> None:
    run = tmp_path / "old"
    train(course, _config(validation=0.0, epochs=2), run)
    new = ("validation", "select", "patience", "lr_schedule")
    config = json.loads((run / "config.json").read_text())
    config["config"] = {k: v for k, v in config["config"].items() if k not in new}
    (run / "config.json").write_text(json.dumps(config))
    for ckpt in (run / "checkpoints").iterdir():
        payload = torch.load(ckpt, weights_only=True)
        payload["config"] = {k: v for k, v in payload["config"].items() if k not in new}
        del payload["best"]
        torch.save(payload, ckpt)
    args = ["train", str(course), "--out", str(run), "--epochs", "3", "--resume", "--no-progress"]
    assert cli.main(args) == 0
    assert [r["epoch"] for r in _rows(run)] == [0, 1, 2, 3]
    _, meta = load_model(run)
    assert meta["epoch"] == 3 and meta["selected_by"].startswith("last epoch")


def test_refit_trains_the_selected_epochs_on_the_whole_train_split(
    course: Path, tmp_path: Path
) -> None:
    result = train(course, _config(lr=LR, epochs=8, refit=True), tmp_path / "run")
    kept = result.selection["epoch"]
    assert 0 < kept < 8 and result.selection["refit"]["epochs"] == kept
    assert kept == best_epoch(result.metrics, "val_nll")[0]  # chosen on validation as before
    alone = train(course, _config(lr=LR, epochs=kept, validation=0.0), tmp_path / "alone")
    refit = json.loads((tmp_path / "run" / "refit" / "config.json").read_text())
    whole = json.loads((tmp_path / "alone" / "config.json").read_text())["train_cycles"]
    assert refit["train_cycles"] == whole == result.selection["refit"]["cycles"]
    assert refit["config"]["validation"] == 0.0 and refit["config"]["epochs"] == kept
    a, b = load_model(tmp_path / "run")[0], alone.model
    for (k, va), vb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        torch.testing.assert_close(va, vb, msg=k)
    with pytest.raises(ValueError, match=r"TrainConfig\.refit needs a validation split"):
        _config(validation=0.0, refit=True)
