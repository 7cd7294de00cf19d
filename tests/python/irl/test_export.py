"""dse export (TorchScript and AOTInductor encoders, JSON linear / situation / mixture models),
parity of the C++
loader (dse-infer) with the Python models to 1e-5 relative, corrupted model files refused with a
message by dse-infer and dse-plan, and the closed-loop evaluation (dse evaluate --closed-loop)
end to end with dse-plan --reward."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from torch import nn

import dse
from dse.apps.cli import main
from dse.data.scenario import read_scenario, write_scenario
from dse.data.trajectory import Drive
from dse.eval.closed_loop import human_drives, segment_scenario
from dse.eval.closed_loop_metrics import Course, drive_samples
from dse.irl import PIDIRL, load_cycles, load_model, subset_indices
from dse.irl.export import (
    ENCODER_FORMATS,
    ExportConfig,
    contiguous_cycles,
    export_run,
    load_exported,
    model_metadata,
    online_theta,
    save_scripted,
)
from dse.irl.export_aoti import CHECK_INPUTS_ENV
from dse.irl.maths import FeatureScale
from dse.irl.train import TrainConfig, train
from dse.irl.train_config import build_model
from dse.sim.course import default_course
from dse.sim.driver import DriverStyle, drive
from dse.sim.playback import PlaybackConfig, build_buffer

METHODS = ("piirl", "piirl-situation", "pilirl", "pidirl", "pidirl-set")
POLICIES = 256
SUBSET = 64
RTOL = 1e-5


def _exe(name: str) -> Path:
    path = Path(sys.executable).parent / name
    assert path.exists(), f"{path} is not installed (make install)"
    return path


@pytest.fixture(scope="module")
def course(tmp_path_factory) -> tuple[Path, Path, dict[str, Path]]:
    """The default course with segment 1 as the only test segment, 30 s of calm driving at 256
    policies (segments 0-3), every method trained for one epoch. Returns (scenario, buffer,
    runs by method)."""
    root = tmp_path_factory.mktemp("export")
    scenario = default_course()
    scenario["segments"][1]["split"] = "test"
    path = root / "course.json"
    write_scenario(scenario, path)
    drives = [drive(scenario, DriverStyle.calm(), seed=0, max_time_s=30.0)]
    buffer = root / "buffer"
    build_buffer(
        path, scenario, drives, buffer, PlaybackConfig(policies=POLICIES), workers=1, progress=False
    )
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    runs = {}
    for method in METHODS:
        config = TrainConfig(
            method=method,
            epochs=1,
            subset=SUBSET,
            subset_rule="stratified",  # the encoders gather their subset inside the module
            split_epoch=0,  # pilirl's clusters start apart: after one epoch they differ
            batch_size=16,
            progress=False,
            threads=1,
        )
        runs[method] = train(buffer, config, root / "runs" / method).run_dir
    torch.set_num_threads(threads)
    return path, buffer, runs


STRIDE = "pidirl-stride-k1"  # the encoder of the stride subset rule and kernel 1
AOTI = ("pidirl@aoti", "pidirl-set@aoti")  # the two encoders as AOTInductor packages (.pt2)


def _base(name: str) -> str:
    """The run of an exported file's name (``pidirl@aoti`` -> ``pidirl``)."""
    return name.split("@")[0]


@pytest.fixture(scope="module")
def stride_run(course, tmp_path_factory) -> Path:
    """A pidirl run with the stride subset rule (the C++ runtime gathers its K policies)
    and per-policy (kernel 1) convolutions, on the course buffer."""
    config = TrainConfig(
        method="pidirl",
        epochs=1,
        subset=SUBSET,
        subset_rule="stride",
        kernel=1,
        batch_size=16,
        progress=False,
        threads=1,
    )
    return train(course[1], config, tmp_path_factory.mktemp("stride") / STRIDE).run_dir


@pytest.fixture(scope="module")
def exported(course, stride_run, tmp_path_factory) -> dict[str, Path]:
    """Every method (and the stride encoder) exported through the command line, and the two
    encoders as AOTInductor packages (in a folder of their own: the config files are named by
    the stem)."""
    out = tmp_path_factory.mktemp("models")
    files = {}
    for method, run in {**course[2], STRIDE: stride_run}.items():
        suffix = ".pt" if method.startswith("pidirl") else ".json"
        files[method] = out / f"{method}{suffix}"
        assert main(["export", str(run), "--out", str(files[method])]) == 0
    for name in AOTI:
        files[name] = out / "aoti" / f"{_base(name)}.pt2"
        run = course[2][_base(name)]
        assert main(["export", str(run), "--out", str(files[name]), "--format", "aoti"]) == 0
    return files


def test_export_writes_the_file_contract(course, stride_run, exported) -> None:
    _, buffer, runs = course
    runs = {**runs, STRIDE: stride_run}
    for name, path in exported.items():
        method = "pidirl" if name == STRIDE else _base(name)
        model, saved = load_model(runs[_base(name)])
        module, meta = load_exported(path)
        assert meta["kind"] == "dse-reward-model" and meta["schema_version"] == 1
        assert meta["method"] == method
        assert meta["feature_names"] == list(dse.FEATURE_NAMES)
        assert meta["run_id"] == f"{runs[_base(name)].name}@epoch{saved['epoch']}"
        assert meta["trained_on"] == {
            "buffer": str(Path(buffer).resolve()),
            "scenarios": ["urban-course"],
            "policies": POLICIES,
            "feature_definition_version": dse.FEATURE_DEFINITION_VERSION,
            # The buffer's set (the planner's default here).
            "sampling": {"sample_jerk_mps3": 2.0, "accel_concentration": 2.0},
        }
        assert meta["dse_version"] == dse._core.__version__
        assert not path.with_name(path.name + ".tmp").exists()
        assert not path.with_name(path.name + ".tmp" + path.suffix).exists()
        config = json.loads(path.with_name(path.stem + ".config.json").read_text())
        assert config["command"] == "export" and config["config"]["rtol"] == RTOL
        fmt = "aoti" if name in AOTI else "torchscript"
        assert config["config"]["format"] == fmt and path.suffix == ENCODER_FORMATS.get(
            fmt if meta["model"] == "encoder" else "", ".json"
        )
        assert config["verified_cycles"] > 1 and config["max_relative_difference"] <= RTOL
        scale = model.feature_scale.double().numpy()
        log_theta = getattr(model, "log_theta", None)
        if method == "piirl":
            assert meta["model"] == "linear"
            np.testing.assert_allclose(
                meta["theta"], np.exp(log_theta[0].detach().double().numpy()) / scale, rtol=1e-6
            )
        elif method == "piirl-situation":
            assert meta["model"] == "situation" and sorted(meta["theta_by_situation"]) == list(
                "1234"
            )
            np.testing.assert_allclose(
                meta["theta_by_situation"]["3"],
                np.exp(log_theta[2].detach().double().numpy()) / scale,
                rtol=1e-6,
            )
        elif method == "pilirl":
            assert meta["model"] == "mixture"
            assert np.asarray(meta["theta_c"]).shape == (4, 15)
            np.testing.assert_allclose(sum(meta["psi"]), 1.0, rtol=1e-6)
        else:
            _check_encoder_file(name, model, module, meta)
        for key in ("theta", "theta_c", "psi"):
            assert np.all(np.asarray(meta.get(key, [])) >= 0)


def _check_encoder_file(name: str, model: Any, module: Any, meta: dict[str, Any]) -> None:
    """An encoder file: the ``encoder`` object records the subset rule, K, P, the indices
    and the kernel; the module reads the same policies as the model (a "stride" model takes
    its K, any other rule the whole set of P, gathering its K itself)."""
    assert isinstance(model, PIDIRL) and module is not None
    assert meta["model"] == "encoder"
    rule = "stride" if name == STRIDE else "stratified"
    index = subset_indices(POLICIES, SUBSET, rule)
    assert model.subset_rule == rule and model.policies == POLICIES
    assert meta["encoder"] == {
        "architecture": "set" if _base(name) == "pidirl-set" else "conv",
        "subset": SUBSET if rule == "stride" else POLICIES,
        "subset_rule": "stride",  # the C++ gather: every P/subset-th policy
        "history": model.history,
        "kernel": 1 if name == STRIDE else 3,
        "input": {"rule": rule, "k": SUBSET, "policies": POLICIES, "indices": index.tolist()},
    }
    gen = torch.Generator().manual_seed(3)
    f = torch.rand((3, POLICIES, 15), generator=gen) * model.feature_scale * 4
    a = torch.randn((3, POLICIES, 8), generator=gen)
    v = torch.rand((3, POLICIES), generator=gen) > 0.3
    sub = torch.from_numpy(index)
    expected = model.theta_raw(model(f[:, sub], a[:, sub], v[:, sub]))
    n = meta["encoder"]["subset"]
    stride = torch.arange(n) * (POLICIES // n)  # what EncoderReward hands the module
    # AOTInductor's fused float32 reductions sum in another order: up to 1.5e-5 relative on
    # these inputs at 4x the feature scale (theta up to 1e10); dse-infer's parity on recorded
    # cycles holds to RTOL (test_dse_infer_equals_the_python_model).
    tol = {"rtol": 5e-5, "atol": 0.0} if name in AOTI else {}
    with torch.no_grad():
        torch.testing.assert_close(
            module(f[:, stride], a[:, stride], v[:, stride]), expected, **tol
        )
    if name in AOTI:  # the compiled kernels check their input shapes (AOTI_RUNTIME_CHECK_INPUTS)
        assert os.environ.get(CHECK_INPUTS_ENV) == "1"
        with pytest.raises(RuntimeError, match="unmatched dim value at 2, expected: 15, but got"):
            module(f[..., :14].contiguous(), a, v)
        with pytest.raises(RuntimeError, match=f"unmatched dim value at 1, expected: {n}, but"):
            module(f[:, :16].contiguous(), a[:, :16].contiguous(), v[:, :16].contiguous())
        return
    with pytest.raises(torch.jit.Error, match=r"features must have shape \(B, K, 15\)"):
        module(f[..., :14], a, v)
    if rule != "stride":
        with pytest.raises(torch.jit.Error, match="takes the whole set of its P policies"):
            module(f[:, sub], a[:, sub], v[:, sub])


def test_export_refuses_bad_output_and_keeps_the_old_file(course, tmp_path, capsys) -> None:
    runs = course[2]
    assert main(["export", str(runs["pidirl"]), "--out", str(tmp_path / "x.json")]) == 2
    assert "a pidirl model is written as .pt" in capsys.readouterr().err
    target = tmp_path / "mixture.json"
    target.write_text("old")
    # The numpy mixture (float64) cannot equal the float32 model to 1e-12: the check fails
    # and the target is left as it was, without a temporary file.
    with pytest.raises(ValueError, match="export check: the exported mixture model"):
        export_run(runs["pilirl"], target, ExportConfig(rtol=1e-12))
    assert target.read_text() == "old"
    assert not (tmp_path / "mixture.json.tmp").exists()
    with pytest.raises(ValueError, match="verify_cycles must be a positive integer"):
        ExportConfig(verify_cycles=0)


def test_export_without_the_buffer_checks_on_synthetic_cycles(course, tmp_path) -> None:
    import shutil

    run = tmp_path / "pidirl"
    shutil.copytree(course[2]["pidirl"], run)
    payload = torch.load(run / "model.pt", weights_only=True)
    payload["buffer"] = str(tmp_path / "gone")
    torch.save(payload, run / "model.pt")
    result = export_run(run)
    assert result["path"] == str(run / "reward_model.pt")
    assert result["verified_on"] == "synthetic" and result["max_relative_difference"] <= RTOL
    meta = load_exported(run / "reward_model.pt")[1]
    assert meta["trained_on"] == {"buffer": str(tmp_path / "gone"), "scenarios": [], "policies": 0}


def _parity_cycles(buffer: Path, model: Any) -> torch.Tensor:
    """8 consecutive train cycles of the drive, as a drive of their own, with situation labels
    switching through every value (0: none) and one cycle without any valid policy."""
    if isinstance(model, PIDIRL):
        data = load_cycles(buffer, "train", subset=SUBSET, subset_rule=model.subset_rule)
    else:
        data = load_cycles(buffer, "train")
    cycles = contiguous_cycles(data, 10, 8)
    cycles.situation = torch.tensor([4, 4, 3, 3, 1, 2, 0, 4])
    cycles.valid[4] = False
    cycles.features[4] = 0.0
    if cycles.enc_valid is not None and cycles.enc_features is not None:
        cycles.enc_valid[4] = False
        cycles.enc_features[4] = 0.0
    return cycles


def _cycles_json(cycles, actions: np.ndarray, path: Path) -> Path:
    payload = {
        "cycles": [
            {
                "features": cycles.features[k].tolist(),
                "actions": actions[k].tolist(),
                "valid": cycles.valid[k].int().tolist(),
                "situation": int(cycles.situation[k]),
            }
            for k in range(len(cycles))
        ]
    }
    path.write_text(json.dumps(payload))
    return path


@pytest.mark.parametrize("method", [*METHODS, STRIDE, *AOTI])
def test_dse_infer_equals_the_python_model(course, stride_run, exported, method, tmp_path) -> None:
    _, buffer, runs = course
    model, _ = load_model({**runs, STRIDE: stride_run}[_base(method)])
    cycles = _parity_cycles(buffer, model)
    actions = np.zeros((len(cycles), POLICIES, 8), np.float32)
    if cycles.enc_actions is not None and isinstance(model, PIDIRL):
        actions[:, model.input_indices(POLICIES)] = cycles.enc_actions.numpy()
    expected = model.score(cycles)["theta_raw"].double().numpy()
    module, meta = load_exported(exported[method])
    reference = online_theta(
        module,
        meta,
        cycles.features.numpy(),
        actions,
        cycles.valid.numpy(),
        cycles.situation.numpy(),
        path=exported[method],
    )
    np.testing.assert_allclose(reference, expected, rtol=RTOL)
    src = _cycles_json(cycles, actions, tmp_path / "cycles.json")
    out = tmp_path / "theta.json"
    proc = subprocess.run(
        [str(_exe("dse-infer")), str(exported[method]), str(src), "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    assert result["failures"] == 0 and result["status"] == ["ok"] * len(cycles)
    if meta["model"] == "encoder":
        assert result["info"]["runtime"] == ("aoti" if method in AOTI else "torchscript")
    np.testing.assert_allclose(np.asarray(result["theta"]), expected, rtol=RTOL)
    if _base(method) in ("pidirl", "pidirl-set", "pilirl", STRIDE):
        assert np.ptp(expected, axis=0).max() > 0  # the weights really change between cycles


class _Wrong(nn.Module):
    def forward(self, features: torch.Tensor, actions: torch.Tensor, valid: torch.Tensor):
        return features.sum(1)[:, :14] + 1.0


def _corrupt(exported: dict[str, Path], case: str, tmp: Path) -> tuple[Path, list[str]]:
    """A broken model file and words its error message must contain."""
    linear = json.loads(exported["piirl"].read_text())
    if case == "missing":
        return tmp / "nothing.pt", ["nothing.pt"]
    if case in ("truncated", "aoti_truncated"):
        src = exported["pidirl@aoti" if case.startswith("aoti") else "pidirl"]
        data = src.read_bytes()
        path = tmp / f"{case}{src.suffix}"
        path.write_bytes(data[: len(data) // 2])
        return path, [path.name, "truncated"]
    if case in ("bitflip", "aoti_bitflip"):  # one bit of the weights / the compiled library
        aoti = case.startswith("aoti")
        src = exported["pidirl-set@aoti" if aoti else "pidirl-set"]
        path = tmp / f"{case}{src.suffix}"
        _flip_bit(src, path, ".so" if aoti else "/data/")
        return path, [path.name, "CRC-32"]
    if case == "encoder_schema":
        module, meta = load_exported(exported["pidirl-set"])
        path = tmp / "schema.pt"
        save_scripted(module, path, {**meta, "schema_version": 2})
        return path, ["schema.pt", "schema_version"]
    if case == "wrong_shape":
        module, meta = load_exported(exported["pidirl-set"])
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=DeprecationWarning)
            wrong = torch.jit.script(_Wrong())
        path = tmp / "shape.pt"
        save_scripted(wrong, path, meta)
        return path, ["shape.pt", "14"]
    edits: dict[str, tuple[str, object, list[str]]] = {
        "schema": ("schema_version", 2, ["schema_version"]),
        "kind": ("kind", "dse-irl-model", ["kind"]),
        "features": (
            "feature_names",
            [*linear["feature_names"][1:], linear["feature_names"][0]],
            ["feature_names"],
        ),
        "negative": ("theta", [*linear["theta"][:3], -1.0, *linear["theta"][4:]], ["theta", "-1"]),
    }
    key, value, words = edits[case]
    path = tmp / f"{case}.json"
    path.write_text(json.dumps({**linear, key: value}))
    return path, [path.name, *words]


def _flip_bit(src: Path, dst: Path, member: str) -> None:
    """``src`` with one bit flipped in the middle of the largest member whose name holds
    ``member`` (the archives store their members: the bytes are the data)."""
    with zipfile.ZipFile(src) as archive:
        info = max(
            (i for i in archive.infolist() if member in i.filename), key=lambda i: i.file_size
        )
        assert info.compress_type == zipfile.ZIP_STORED
    data = bytearray(src.read_bytes())
    head = data[info.header_offset : info.header_offset + 30]
    start = info.header_offset + 30 + int.from_bytes(head[26:28], "little")
    start += int.from_bytes(head[28:30], "little")
    data[start + info.file_size // 2] ^= 0x08
    dst.write_bytes(bytes(data))


CORRUPT = (
    "missing",
    "truncated",
    "aoti_truncated",
    "bitflip",
    "aoti_bitflip",
    "schema",
    "encoder_schema",
    "kind",
    "features",
    "negative",
    "wrong_shape",
)


@pytest.mark.parametrize("case", CORRUPT)
def test_corrupt_models_are_refused_with_a_message(course, exported, case, tmp_path) -> None:
    scenario, buffer, _ = course
    path, words = _corrupt(exported, case, tmp_path)
    cycles = _parity_cycles(buffer, "piirl")
    src = _cycles_json(cycles, np.zeros((len(cycles), POLICIES, 8)), tmp_path / "cycles.json")
    commands = {
        "dse-infer": [str(_exe("dse-infer")), str(path), str(src), "--out", str(tmp_path / "o")],
        "dse-plan": [
            str(_exe("dse-plan")),
            str(scenario),
            "--reward",
            str(path),
            "--cycles",
            "2",
            "--policies",
            str(POLICIES),
            "--out",
            str(tmp_path / "plan"),
        ],
    }
    for tool, cmd in commands.items():
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 2, f"{tool} {case}: status {proc.returncode}: {proc.stderr}"
        for word in words:
            assert word in proc.stderr, f"{tool} {case}: {word!r} not in {proc.stderr!r}"


@pytest.mark.parametrize("name", ["pidirl-set", "pidirl-set@aoti"])
def test_a_damaged_encoder_is_refused_by_python_naming_the_member(exported, name, tmp_path):
    path = tmp_path / f"damaged{exported[name].suffix}"
    _flip_bit(exported[name], path, ".so" if name in AOTI else "/data/")
    with pytest.raises(ValueError, match=rf"{path}.*(CRC|damaged)"):
        load_exported(path)


def test_dse_infer_refuses_bad_cycles(exported, tmp_path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps({"cycles": [{"features": [[0.0] * 14], "actions": [[0.0] * 8], "valid": [1]}]})
    )
    proc = subprocess.run(
        [str(_exe("dse-infer")), str(exported["piirl"]), str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "15" in proc.stderr, proc.stderr


def test_metrics_count_red_crossings_and_curb_contacts(data_dir: Path) -> None:
    scenario = read_scenario(data_dir / "straight.json")  # stop line at route s = 200, red 23-40
    course = Course(scenario, dse.PlannerParams().vehicle)
    t = np.arange(0.0, 15.0, 0.1)
    x = 160.0 + 10.0 * t  # the front bumper (rear + 3.6 m) passes s = 200 at t = 3.64 s
    ones = np.ones_like(t)
    inside = x + 1.35 < 300.0  # the vehicle centre before the end of segment 1

    def run(t0: float, y: np.ndarray) -> dict:
        d = Drive(t=t + t0, x=x, y=y, yaw=0 * t, v=10 * ones, a=0 * t, steer=0 * t)
        human = Drive(t=t + t0, x=x, y=0 * t, yaw=0 * t, v=10 * ones, a=0 * t, steer=0 * t)
        return drive_samples(course, 1, d, human)

    green = run(0.0, 0 * t)
    assert green["red_violations"] == 0 and green["curb_contacts"] == 0
    assert green["completed"] and np.allclose(green["lat_dev"], 0.0, atol=1e-9)
    assert np.allclose(green["speed_err"], 0.0, atol=1e-9)
    red = run(25.0, 0 * t)
    assert red["red_violations"] == 1
    # Curb at y = -1.75, ego radius 0.9: in contact below y = -0.85, twice.
    y = np.where((t > 2) & (t < 3), -1.0, 0.0) + np.where(t > 5, -1.2, 0.0)
    curb = run(0.0, y)
    assert curb["curb_contacts"] == 2
    contact = ((t > 2) & (t < 3)) | (t > 5)
    np.testing.assert_allclose(curb["curb_contact_s"], 0.1 * np.sum(contact & inside))
    np.testing.assert_allclose(np.quantile(curb["lat_dev"], 1.0), 1.2, atol=1e-9)


def test_segment_scenario_shifts_time(course) -> None:
    scenario_path, buffer, _ = course
    from dse.data.buffer import Buffer
    from dse.data.scenario import light_state

    scenario = read_scenario(scenario_path)
    human = human_drives(Buffer(buffer), "test", 0)[1]
    moved = segment_scenario(scenario, human)
    assert moved["ego"]["x"] == pytest.approx(human.x[0])
    t0 = float(human.t[0])
    for a, b in zip(scenario["stop_lines"], moved["stop_lines"], strict=True):
        times = np.linspace(0.0, 120.0, 241)
        np.testing.assert_array_equal(light_state(b, times), light_state(a, times + t0))


def test_closed_loop_evaluation_end_to_end(course, tmp_path, capsys) -> None:
    _, _, runs = course
    root = tmp_path / "runs"
    root.mkdir()
    for method, run in runs.items():
        (root / method).symlink_to(run, target_is_directory=True)
    assert main(["evaluate", "--closed-loop", str(root), "--no-progress"]) == 0, (
        capsys.readouterr().err
    )
    out = root / "closed_loop"
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["methods"]) == ["human", "baseline", *METHODS]
    assert list(summary["segments"]) == ["1"] and summary["policies"] == POLICIES
    human = summary["methods"]["human"]["all"]
    assert human["lat_dev_p95_m"] == pytest.approx(0.0, abs=1e-5)
    assert human["speed_rmse_mps"] == pytest.approx(0.0, abs=1e-9)
    for name in ("baseline", *METHODS):
        entry = summary["methods"][name]
        assert entry["per_situation"]["4"]["segments"] == 1
        assert entry["all"]["reward_fallbacks"] == 0
        assert entry["all"]["cycles"] > 20
        assert np.isfinite(entry["all"]["lat_dev_p95_m"])
    # The drives planned with the exported weights: the linear theta in every cycle, a theta
    # that changes for the encoder.
    from dse.data.trajectory import read_trajectory

    names = [f"theta_{n}" for n in dse.FEATURE_NAMES]
    traj = read_trajectory(out / "drives" / "piirl" / "segment_01" / "trajectory.csv")
    theta = json.loads((out / "models" / "piirl.json").read_text())["theta"]
    np.testing.assert_allclose(
        np.column_stack([traj[n] for n in names]), np.tile(theta, (len(traj["t"]), 1)), rtol=1e-6
    )
    traj = read_trajectory(out / "drives" / "pidirl" / "segment_01" / "trajectory.csv")
    assert np.ptp(np.column_stack([traj[n] for n in names]), axis=0).max() > 0
    assert np.all(traj["inference_ms"] > 0)
    table = (out / "closed_loop.csv").read_text().splitlines()
    assert table[0].startswith("method,situation,segments,completed,curb_contacts")
    assert len(table) == 1 + 7 * 2  # 7 methods x (situation 4, all)
    assert (out / "paths_segment_01.png").stat().st_size > 0
    assert (out / "theta.png").stat().st_size > 0
    assert json.loads((out / "config.json").read_text())["command"] == "evaluate --closed-loop"
    assert main(["report", str(root)]) == 0
    report = (root / "report.md").read_text()
    assert "## Closed loop" in report and "| pidirl | 4 lane following | 1 |" in report
    assert "(closed_loop/paths_segment_01.png)" in report


@pytest.mark.parametrize(
    ("method", "match"),
    [
        ("piirl", r"theta holds a weight of 7\.20049e\+22, above the planner's limit THETA_MAX"),
        ("piirl-situation", r"theta_by_situation holds a weight of 7\.20049e\+22, above"),
    ],
)
def test_export_refuses_weights_the_planner_would_refuse(method, match, tmp_path):
    # Training cannot reach the limit (feature scales are >= 1e-9); a hand-made scale can.
    model = build_model(TrainConfig(method=method), FeatureScale(tuple([1e-12] * 15)))
    with torch.no_grad():
        model.log_theta.fill_(25.0)
    with pytest.raises(ValueError, match=match):
        model_metadata(model, {"method": method}, tmp_path)


@pytest.mark.parametrize("version", [None, 1])
def test_export_refuses_a_buffer_of_other_feature_definitions(course, version, tmp_path):
    """A model trained on features of another definition (a buffer without the record was
    built with version 1) would run in this planner on features it does not compute."""
    manifest = json.loads((course[1] / "manifest.json").read_text())
    assert manifest["features"]["definition_version"] == dse.FEATURE_DEFINITION_VERSION
    if version is None:
        del manifest["features"]
    else:
        manifest["features"]["definition_version"] = version
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    model = build_model(TrainConfig(method="piirl"), FeatureScale(tuple([1.0] * 15)))
    with pytest.raises(ValueError, match=r"holds features of definition version 1, this planner"):
        model_metadata(model, {"method": "piirl", "buffer": str(tmp_path)}, tmp_path)
