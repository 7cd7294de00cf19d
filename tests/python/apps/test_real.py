"""Real driving end to end: many imported CommonRoad scenarios in ONE buffer
(dse.sim.multi_playback.build_multi_buffer), training and evaluation on it, the real-data report
section and the one command ``dse real``.

The CommonRoad files are written here with commonroad-io's writer (the helpers of
test_commonroad.py); the tests marked ``needs_data`` read ../shared/data and skip without it.
"""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import dse
from dse.apps.cli import main
from dse.data.buffer import SITUATIONS, Buffer, BufferError
from dse.data.odometry import Odometry
from dse.data.scenario import read_scenario
from dse.eval.traffic_loop import (
    TrafficLoopConfig,
    evaluate_traffic,
    human_drive,
    select_drives,
    start_controls,
    start_index,
)
from dse.importers.commonroad import ImportConfig, import_commonroad
from dse.irl.data import load_cycles
from dse.sim.multi_playback import SelectionConfig, build_multi_buffer, find_drive_sources
from dse.sim.playback import SEGMENT_ID_STRIDE, PlaybackConfig, build_buffer

sys.path.insert(0, str(Path(__file__).parents[1] / "importers"))
import test_commonroad as crt  # the CommonRoad file writers (tests/python/importers)

DATA = crt.DATA
needs_data = crt.needs_data

SMALL = PlaybackConfig(policies=64, horizon_s=2.0, min_future_s=2.0, cycle_stride=10)


def _recording(path: Path, lane_speed: float, nan_track: bool = False) -> Path:
    """A CommonRoad file of the test map: vehicle 100 along lanes 1 -> 2 -> 3 (18 s, the left
    turn at the end), vehicle 101 in the left lane (10 s), a 2 s track (too short) and, with
    ``nan_track``, a track with a NaN velocity."""
    sc = crt._road_scenario()
    n = 180
    d = lane_speed * crt.DT * np.arange(n)
    x, y, yaw = crt._centre_path(np.minimum(d, 170.0))
    sc.add_objects(crt._obstacle(100, x, y, yaw, np.full(n, lane_speed)))
    m = 100
    # Another vehicle in each file (its start follows the lane speed): a vehicle recorded
    # identically in two files is imported once.
    x2 = 2.0 + (lane_speed - 7.0) + 1.0 * np.arange(m)
    sc.add_objects(
        crt._obstacle(101, x2, np.full(m, 1.5 * crt.WIDTH), np.zeros(m), np.full(m, 10.0))
    )
    sc.add_objects(
        crt._obstacle(
            104, 30.0 + np.arange(20.0), np.full(20, 1.75), np.zeros(20), np.full(20, 10.0)
        )
    )
    if nan_track:
        v = np.full(80, 5.0)
        v[5] = np.nan
        sc.add_objects(
            crt._obstacle(103, 20.0 + 0.5 * np.arange(80), np.full(80, 1.75), np.zeros(80), v)
        )
    return crt._write(sc, path)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Windows 1 and 2 of map ZAM_Test-1 are train files, window 3 the test file; a junk file
    and a file without a drivable vehicle are skipped by the import."""
    root = tmp_path_factory.mktemp("real")
    src = root / "src"
    src.mkdir()
    _recording(src / "ZAM_Test-1_1_T-1.xml", 7.0, nan_track=True)
    _recording(src / "ZAM_Test-1_2_T-1.xml", 8.0)
    _recording(src / "ZAM_Test-1_3_T-1.xml", 9.0)
    crt._short_only_file(src / "ZAM_Test-1_4_T-1.xml")
    (src / "junk.xml").write_text("<html>not CommonRoad</html>\n")
    out = root / "import"
    summary = import_commonroad([src], out, ImportConfig(min_track_s=3.0, label_horizon_s=2.0))
    return {"root": root, "src": src, "import": out, "summary": summary.to_dict()}


@pytest.fixture(scope="module")
def multi(recordings: dict[str, Any]) -> dict[str, Any]:
    out = recordings["root"] / "buffer"
    sources = find_drive_sources([recordings["import"]])
    summary = build_multi_buffer(sources, out, SMALL, workers=1, progress=False)
    return {"out": out, "summary": summary, "sources": sources}


def test_find_drive_sources(recordings: dict[str, Any]) -> None:
    sources = find_drive_sources([recordings["import"]])
    assert [s.name for s in sources] == [
        f"src/ZAM_Test-1_{w}_T-1/{oid}" for w in (1, 2, 3) for oid in (100, 101)
    ]
    assert {s.group for s in sources} == {f"src/ZAM_Test-1_{w}_T-1" for w in (1, 2, 3)}
    assert all(Path(s.odometry).is_file() and Path(s.scenario).is_file() for s in sources)
    one = find_drive_sources([sources[0].scenario])
    assert one[0].name == sources[0].name
    with pytest.raises(ValueError, match=r"holds no scenario JSON \+ odometry CSV pair"):
        find_drive_sources([recordings["src"]])


def test_many_scenarios_in_one_buffer(multi: dict[str, Any]) -> None:
    buf = Buffer(multi["out"])
    assert buf.multi_scenario and len(buf) == multi["summary"]["cycles"] > 0
    table = buf.manifest["scenarios"]
    assert [d["drive_id"] for d in table] == list(range(6))
    assert [d["name"] for d in table] == [s.name for s in multi["sources"]]
    # Splits by file: window 3 is the test file.
    assert [d["split"] for d in table] == ["train"] * 4 + ["test"] * 2
    idx = buf.index
    for split, drives in (("train", {0, 1, 2, 3}), ("test", {4, 5})):
        sel = buf.select(split, include_filtered=True)
        assert set(idx["drive_id"][sel].tolist()) == drives
    # Segment ids are unique across scenarios: drive_id * stride + the scenario's own id.
    assert np.all(idx["segment_id"] // SEGMENT_ID_STRIDE == idx["drive_id"])
    for pos in (0, len(buf) - 1):
        attrs = buf.shard_attrs(pos)
        drive = table[int(idx["drive_id"][pos])]
        assert attrs["scenario"] == drive["scenario"] == buf.scenario_path(pos)
        assert attrs["source"] == drive["name"] and attrs["group"] == drive["group"]
        assert attrs["local_segment_id"] == int(idx["segment_id"][pos]) % SEGMENT_ID_STRIDE
    # Every cycle was planned in its own drive's scenario: the ego starts on that drive's path.
    state = buf.read(np.arange(len(buf)), ["ego_state", "time_s"])
    for pos in np.flatnonzero(idx["row"] == 0):
        sc = read_scenario(buf.scenario_path(int(pos)))
        assert sc["source"]["obstacle_id"] == int(table[int(idx["drive_id"][pos])]["name"][-3:])
    assert np.isfinite(state["ego_state"]).all()
    info = buf.info()
    assert info["scenarios"] == 6 and info["drives"] == 6
    assert set(info["splits"]["train"]["by_situation"]) <= set(SITUATIONS.values())


def test_load_cycles_of_a_multi_scenario_buffer(multi: dict[str, Any]) -> None:
    train = load_cycles(multi["out"], "train")
    test = load_cycles(multi["out"], "test")
    assert set(train.drive_id.tolist()).isdisjoint(test.drive_id.tolist())
    for data in (train, test):
        # Cycles ordered by (drive, time); a cycle's predecessor is in the same drive.
        key = data.drive_id.numpy() * 1e6 + data.time_s.numpy()
        assert np.all(np.diff(key) > 0)
        has = data.prev >= 0
        assert torch_equal(data.drive_id[has], data.drive_id[data.prev[has]])


def torch_equal(a: Any, b: Any) -> bool:
    return bool((a == b).all())


def test_rebuild_is_idempotent_and_other_selection_refused(
    recordings: dict[str, Any], multi: dict[str, Any]
) -> None:
    again = build_multi_buffer(
        multi["sources"],
        multi["out"],
        SMALL,
        workers=1,
        progress=False,
    )
    assert again["cycles"] == 0 and again["skipped"] == []
    with pytest.raises(BufferError, match="written with other scenarios") as err:
        build_multi_buffer(multi["sources"][:3], multi["out"], SMALL, workers=1, progress=False)
    # The message names the first difference, not both lists of every drive.
    assert "first difference at scenarios" in str(err.value) and len(str(err.value)) < 600


def test_selection_skips_and_caps_with_counts(
    recordings: dict[str, Any], multi: dict[str, Any], tmp_path: Path
) -> None:
    sources = list(multi["sources"])
    broken = tmp_path / "broken" / "f" / "1.json"
    broken.parent.mkdir(parents=True)
    broken.write_text("{not json")
    broken.with_suffix(".csv").write_text("t,x\n")
    sources += find_drive_sources([broken])
    reported: list[str] = []
    cap = 12
    summary = build_multi_buffer(
        sources,
        tmp_path / "buf",
        SMALL,
        SelectionConfig(min_track_s=12.0, max_cycles_per_group=cap),
        workers=1,
        progress=False,
        report=reported.append,
    )
    # Vehicle 101 (10 s) is shorter than 12 s in every file; the broken source is named.
    assert summary["skipped_counts"]["too_short"] == 3
    assert summary["skipped_counts"]["bad_input"] == 1
    assert any("broken/f/1: cannot be read" in m for m in reported)
    assert summary["drives"] == 3
    buf = Buffer(tmp_path / "buf")
    per_group = {d["group"]: d["cycles"] for d in buf.manifest["scenarios"]}
    assert len(per_group) == 3  # one drive of each file is always kept
    assert buf.manifest["selection"]["max_cycles_per_group"] == cap
    small_cap = build_multi_buffer(
        multi["sources"],
        tmp_path / "buf2",
        SMALL,
        SelectionConfig(min_track_s=2.0, max_cycles_per_group=12),
        workers=1,
        progress=False,
    )
    assert small_cap["skipped_counts"]["over_cap"] == 3  # 100 (17 cycles) + 101 (9) > 12
    for d in Buffer(tmp_path / "buf2").manifest["scenarios"]:
        assert d["cycles"] <= 17


def test_predictor_option_and_old_manifests_resume(multi: dict[str, Any], tmp_path: Path) -> None:
    assert PlaybackConfig(predictor="oracle").planner_params().prediction == (
        dse.PredictionMode.ORACLE
    )
    assert PlaybackConfig().planner_params().prediction == dse.PredictionMode.CONSTANT_VELOCITY
    with pytest.raises(ValueError, match=r"PlaybackConfig\.predictor must be one of"):
        PlaybackConfig(predictor="psychic")
    # A single-scenario buffer written before `predictor` existed still resumes.
    src = multi["sources"][0]
    scenario = read_scenario(src.scenario)
    odo = Odometry.from_csv(src.odometry)
    first = build_buffer(src.scenario, scenario, [odo], tmp_path / "b", SMALL, 1, False)
    path = tmp_path / "b" / "manifest.json"
    manifest = json.loads(path.read_text())
    del manifest["playback"]["predictor"]
    path.write_text(json.dumps(manifest))
    again = build_buffer(src.scenario, scenario, [odo], tmp_path / "b", SMALL, 1, False)
    assert first["cycles"] > 0 and again["cycles"] == 0
    buf = Buffer(tmp_path / "b")
    assert not buf.multi_scenario and buf.scenario_path(0) == src.scenario
    assert buf.info()["scenarios"] == 1


def test_cli_buffer_build_imported(recordings: dict[str, Any], tmp_path: Path) -> None:
    out = tmp_path / "cli"
    args = ["buffer", "build", "--imported", str(recordings["import"]), "--out", str(out)]
    args += ["--policies", "64", "--horizon-s", "2", "--stride", "10", "--workers", "1"]
    args += ["--sample-jerk", "3", "--accel-concentration", "1.5"]
    assert main([*args, "--max-cycles-per-file", "20", "--predictor", "oracle"]) == 0
    buf = Buffer(out)
    assert buf.manifest["playback"]["predictor"] == "oracle"
    assert buf.manifest["playback"]["sample_jerk_mps3"] == 3.0
    assert buf.manifest["playback"]["accel_concentration"] == 1.5
    assert json.loads((out / "build_config.json").read_text())["selection"]["min_track_s"] == 2.0
    assert main(["buffer", "build", "--out", str(tmp_path / "x")]) == 2  # nothing to build


def test_real_pipeline_end_to_end(recordings: dict[str, Any], tmp_path: Path) -> None:
    out = tmp_path / "real"
    args = ["real", "--data", str(recordings["src"]), "--folders", "--out", str(out)]
    args += ["--policies", "64", "--horizon-s", "2", "--min-track-s", "3", "--stride", "10"]
    args += ["--epochs", "1", "--workers", "1", "--no-progress"]
    config = out / "real.toml"
    out.mkdir()
    config.write_text("subset = 32\npictures = 1\nthreads = 1\n")
    assert main([*args, "--config", str(config)]) == 0
    resolved = json.loads((out / "config.json").read_text())["config"]
    assert resolved["folders"] == [] and resolved["subset"] == 32
    # The buffer samples dse real's wider acceleration set, and says so.
    playback = Buffer(out / "buffer").manifest["playback"]
    assert (playback["sample_jerk_mps3"], playback["accel_concentration"]) == (4.0, 1.0)
    # ... and so do the models trained on it (dse-plan warns of a planner sampling another).
    model = json.loads((out / "closed_loop" / "models" / "piirl.json").read_text())
    assert model["trained_on"]["sampling"] == {"sample_jerk_mps3": 4.0, "accel_concentration": 1.0}
    summary = json.loads((out / "real_summary.json").read_text())
    # The import named and skipped the bad input; the batch went on.
    assert summary["import"]["skipped_counts"]["file"] == {
        "not_commonroad": 1,
        "no_drivable_vehicle": 1,
    }
    assert summary["import"]["skipped_counts"]["track"]["track_nan"] == 1
    assert set(summary["methods"]) == {
        "piirl",
        "piirl-situation",
        "pilirl",
        "pidirl",
        "pidirl-set",
        "direct-search",
    }
    for method in summary["methods"]:
        ev = json.loads((out / "runs" / method / "evaluation" / "summary.json").read_text())
        assert ev["split"] == "test" and ev["cycles"] > 0
        # Every evaluation takes its direct-search baseline from the direct-search run.
        ds = ev["baselines"]["direct_search"]
        assert ds["source"] == f"direct-search run {out / 'runs' / 'direct-search'}"
    assert {"import_s", "buffer_s", "train_evaluate_s", "total_s"} <= set(summary["timings"])
    report = (out / "report.md").read_text()
    for heading in ("ED reduction", "Optimal-policy distance per situation", "Reward weights"):
        assert heading in report
    assert (out / "report_files" / "real_cycle_0.png").stat().st_size > 10_000
    assert "OpenStreetMap" in report
    page = (out / "report.html").read_text(encoding="utf-8")
    assert "Reward weights" in page and "<table>" in page and 'src="report_files/' not in page
    _check_closed_loop(out, summary, report)
    results = sorted((out / "closed_loop" / "drives").glob("*/result.json"))
    stamps = [p.stat().st_mtime_ns for p in results]
    gifs = sorted((out / "closed_loop").glob("drive_*.gif"))
    assert len(gifs) >= 2
    others = [p for g in gifs[1:] for p in (g, g.with_name(f"paths_{g.stem[6:]}.png"))]
    drawn = [p.stat().st_mtime_ns for p in [gifs[0], *others]]
    gifs[0].unlink()
    lost = results[0]  # as after a run killed before this drive finished
    before = json.loads(lost.read_text())
    lost.unlink()
    evaluations = sorted((out / "runs").glob("*/evaluation/summary.json"))
    evaluated = [p.stat().st_mtime_ns for p in evaluations]
    # A second run reuses every finished stage, the evaluations, the closed loop's drives and
    # pictures too; the deleted picture is drawn again and the lost drive driven again, by Ray
    # tasks where the ray extra is installed, to the same result.
    rerun = [sys.executable, "-m", "dse", *args, "--config", str(config)]
    if importlib.util.find_spec("ray") is not None:
        rerun += ["--executor", "ray"]
    done = subprocess.run(rerun, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    again = json.loads((out / "real_summary.json").read_text())
    assert again["buffer"]["cycles"] == 0
    assert all(m["evaluation_reused"] for m in again["methods"].values()), again["methods"]
    assert len(evaluations) == 6 and [p.stat().st_mtime_ns for p in evaluations] == evaluated
    assert json.loads(lost.read_text()) == before
    resolved = json.loads((out / "closed_loop" / "config.json").read_text())["config"]
    assert resolved["executor"] == ("ray" if "--executor" in rerun else "local")
    assert [p.stat().st_mtime_ns for p in results[1:]] == stamps[1:]
    assert gifs[0].exists() and gifs[0].stat().st_mtime_ns > drawn[0]
    assert [p.stat().st_mtime_ns for p in others] == drawn[1:]
    plots = json.loads((out / "closed_loop" / "summary.json").read_text())["plots"]
    assert {p.name for p in [gifs[0], *others]} <= set(plots)
    # Bad input to the stage is refused by name.
    with pytest.raises(ValueError, match=r"nothing is neither a run folder nor a folder of runs"):
        evaluate_traffic([out / "import"], [tmp_path / "nothing"], tmp_path / "cl")
    far = TrafficLoopConfig(min_duration_s=1000.0)
    with pytest.raises(ValueError, match=r"hold no test drive of >= 1000.0 s"):
        evaluate_traffic([out / "import"], [out / "runs"], tmp_path / "cl", far)
    # A run of an oracle-predictor buffer (the planner read the replayed vehicles' future) is
    # refused, and so are runs of two buffers together.
    oracle = tmp_path / "oracle"
    build = ["buffer", "build", "--imported", str(out / "import"), "--out", str(oracle)]
    build += ["--policies", "64", "--horizon-s", "2", "--stride", "10", "--workers", "1"]
    assert main([*build, "--min-track-s", "3", "--predictor", "oracle"]) == 0
    train = ["train", str(oracle), "--method", "piirl", "--out", str(tmp_path / "oracle_run")]
    assert main([*train, "--epochs", "1", "--validation", "0"]) == 0
    with pytest.raises(ValueError, match=r"built with the 'oracle' predictor"):
        evaluate_traffic([out / "import"], [tmp_path / "oracle_run"], tmp_path / "cl")
    with pytest.raises(ValueError, match=r"trained on different buffers"):
        runs = [out / "runs" / "piirl", tmp_path / "oracle_run"]
        evaluate_traffic([out / "import"], runs, tmp_path / "cl")
    assert not (tmp_path / "cl" / "closed_loop.csv").exists()  # nothing was driven
    # The section also goes into the synthetic report (`dse report DIR --real OUT`).
    shutil.copytree(out / "runs" / "piirl", tmp_path / "syn" / "piirl")
    assert main(["report", str(tmp_path / "syn"), "--real", str(out)]) == 0
    assert "Real human driving" in (tmp_path / "syn" / "report.md").read_text()


def _check_closed_loop(out: Path, summary: dict[str, Any], report: str) -> None:
    """The closed-loop stage of the end-to-end run: both held-out drives (window 3), every
    method, the log replay scored by the same checks, the table, pictures and report."""
    cl = out / "closed_loop"
    s = json.loads((cl / "summary.json").read_text())
    assert s["drives"] == ["src/ZAM_Test-1_3_T-1/100", "src/ZAM_Test-1_3_T-1/101"]
    assert list(s["methods"])[:2] == ["human", "baseline"]
    assert set(s["methods"]) == {"human", "baseline", *summary["methods"]}
    with open(cl / "closed_loop.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * len(s["methods"])
    for row in rows:
        if row["method"] == "human":
            assert float(row["ade_m"]) == 0.0 and row["completed"] == "True"
        assert int(row["samples"]) > 10 and int(row["red_violations"]) == 0
        # Why a drive fell short, for exactly the drives that did (dse-plan's drives too).
        assert (row["shortfall"] == "") == (row["completed"] == "True")
        assert int(row["brake_fallbacks"]) >= 0 and float(row["stopped_s"]) >= 0.0
    for entry in s["methods"].values():
        assert entry["drives"] == 2 and entry["per_situation"]
        short = round(entry["drives"] * (1.0 - entry["completed_pct"] / 100.0))
        assert sum(entry["not_completed"].values()) == short
        assert sum(v["samples"] for v in entry["per_situation"].values()) > 0
    assert s["targets"]["best_learned"] in summary["methods"]
    assert summary["closed_loop"]["targets"] == s["targets"]
    # Each drive starts 1 s in at the human's state, acceleration and steering included
    # (version 2), and is scored from there.
    start = json.loads((cl / "drives" / "src_ZAM_Test-1_3_T-1_100" / "scenario.json").read_text())
    odo = Odometry.from_csv(out / "import" / "src" / "ZAM_Test-1_3_T-1" / "100.csv")
    vehicle = dse.PlannerParams().vehicle
    human = human_drive(odo, vehicle)
    k = start_index(human.t)
    assert odo.t[k] == pytest.approx(1.0)
    assert start["version"] == 2 and start["ego"]["x"] == pytest.approx(odo.x[k])
    accel, steer = start_controls(human, k, vehicle.wheelbase_m, vehicle.max_steer_rad)
    assert start["ego"]["a"] == pytest.approx(accel) and start["ego"]["steer"] == steer
    result = json.loads((cl / "drives" / "src_ZAM_Test-1_3_T-1_100" / "result.json").read_text())
    for name, drive in result["drives"].items():  # every method, encoders (dse-plan) too
        cycles = len(odo.t) - k - (name != "human")  # a cycle per human step
        assert drive["t"][0] == pytest.approx(1.0) and len(drive["t"]) == cycles
    assert dse.Scenario.load(str(cl / "drives" / "src_ZAM_Test-1_3_T-1_100" / "scenario.json"))
    assert s["plots"] and all((cl / name).stat().st_size > 1000 for name in s["plots"])
    assert any(name.endswith(".gif") for name in s["plots"])
    assert "Closed loop among recorded traffic" in report
    assert "| not completed: no valid policy / stopped / slower |" in report
    assert "closed_loop_s" in summary["timings"]


def test_closed_loop_drive_selection_round_robin(
    recordings: dict[str, Any], tmp_path: Path
) -> None:
    sources = find_drive_sources([recordings["import"]])
    test = select_drives(sources, "test", 0, 3.0)
    assert [s.name for s in test] == ["src/ZAM_Test-1_3_T-1/100", "src/ZAM_Test-1_3_T-1/101"]
    # Train: windows 1 and 2; a cap of 2 takes one drive of each recording.
    two = select_drives(sources, "train", 2, 3.0)
    assert sorted(s.group for s in two) == ["src/ZAM_Test-1_1_T-1", "src/ZAM_Test-1_2_T-1"]
    assert select_drives(sources, "test", 0, 1000.0) == []
    # A drive whose route ends (less the loop's stop distance) within 1 m of its start has
    # nothing to drive: left out.
    src = next(s for s in test if s.name.endswith("/101"))
    folder = tmp_path / "import" / "src" / "ZAM_Test-1_3_T-1"
    folder.mkdir(parents=True)
    shutil.copy(src.scenario, folder / "101.json")
    odo = Odometry.from_csv(src.odometry)
    far = dataclasses.replace(odo, s=np.full(len(odo.t), 1e4))  # beyond the route's end
    far.to_csv(folder / "101.csv")
    assert select_drives(find_drive_sources([tmp_path / "import"]), "test", 0, 3.0) == []
    doc = json.loads((folder / "101.json").read_text())
    doc["route"] = [9999]  # a lane the scenario lacks: named, not a KeyError
    (folder / "101.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=r"101.json: route or lanes unreadable \(KeyError"):
        select_drives(find_drive_sources([tmp_path / "import"]), "test", 0, 3.0)
    with pytest.raises(ValueError, match=r"TrafficLoopConfig.split must be one of"):
        TrafficLoopConfig(split="val")


def test_real_config_validates(tmp_path: Path) -> None:
    from dse.apps.real import RealConfig

    with pytest.raises(ValueError, match=r"RealConfig.min_track_s must be >= horizon_s"):
        RealConfig(horizon_s=5.0, min_track_s=4.0)
    with pytest.raises(ValueError, match=r"RealConfig.methods must be among"):
        RealConfig(methods=("svm",))
    with pytest.raises(ValueError, match=r"RealConfig: PlaybackConfig.sample_jerk_mps3 must be"):
        RealConfig(sample_jerk_mps3=0.0)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        RealConfig(data=tmp_path / "absent").source_paths()


# --------------------------------------------------------------------------------------------
# The NGSIM files in ../shared/data
# --------------------------------------------------------------------------------------------


@needs_data
def test_real_files_in_one_buffer(tmp_path: Path) -> None:
    files = [DATA / "peachtree" / f"USA_Peach-4_{w}_T-1.xml" for w in (2, 3)]
    import_commonroad(
        files, tmp_path / "import", ImportConfig(min_track_s=4.0, label_horizon_s=3.0)
    )
    sources = find_drive_sources([tmp_path / "import"])
    config = PlaybackConfig(policies=64, horizon_s=3.0, min_future_s=3.0, cycle_stride=20)
    summary = build_multi_buffer(
        sources,
        tmp_path / "buf",
        config,
        SelectionConfig(min_track_s=4.0, max_cycles_per_group=30),
        workers=2,
        progress=False,
    )
    buf = Buffer(tmp_path / "buf")
    assert len(buf) == summary["cycles"] > 0
    groups = {d["group"]: d["split"] for d in buf.manifest["scenarios"]}
    assert groups == {"peachtree/USA_Peach-4_2_T-1": "train", "peachtree/USA_Peach-4_3_T-1": "test"}
    # Each recording is capped (whole drives; the first drive tried is always kept).
    for g in groups:
        cycles = [d["cycles"] for d in buf.manifest["scenarios"] if d["group"] == g]
        assert sum(cycles) <= 30 or len(cycles) == 1
    train, test = load_cycles(buf, "train"), load_cycles(buf, "test")
    assert set(train.drive_id.tolist()).isdisjoint(test.drive_id.tolist())
