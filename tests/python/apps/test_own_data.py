"""One's own data (issue 15): a recording with only t, x, y, yaw, v labelled from its scenario,
and docs/own-data.md run exactly as written."""

from __future__ import annotations

import dataclasses
import json
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dse.apps.cli import main
from dse.data.odometry import Odometry
from dse.data.scenario import read_scenario
from dse.sim.driver import DriverStyle, drive
from dse.sim.labels import MAX_ROUTE_OFFSET_M, label_drive

ROOT = Path(__file__).resolve().parents[3]
DATA = ROOT / "tests" / "data"


def _doc_commands() -> list[list[str]]:
    text = (ROOT / "docs" / "own-data.md").read_text(encoding="utf-8")
    block = text.split("## 3.", 1)[1].split("```sh\n", 1)[1].split("```", 1)[0]
    return [shlex.split(line) for line in block.splitlines() if line.strip()]


def test_labels_of_a_bare_recording_are_the_drivers_own() -> None:
    """tests/data/own_drive.csv is the calm driver's drive (seed 4) of own_scenario.json, cut to
    t, x, y, yaw, v and rounded: labelling it recovers the driver's s and labels."""
    scenario = read_scenario(DATA / "own_scenario.json")
    human = drive(scenario, DriverStyle.calm(), seed=4)
    raw = Odometry.from_csv(DATA / "own_drive.csv", validate=False, derived_missing=True)
    assert np.isnan(raw.s).all() and np.isnan(raw.a).all()
    labelled = label_drive(raw, scenario)
    assert len(labelled) == len(human)
    assert float(np.abs(labelled.s - human.s).max()) < 0.01
    assert np.array_equal(labelled.segment_id, human.segment_id)
    assert np.array_equal(labelled.situation, human.situation)
    assert set(np.unique(labelled.situation)) == {1, 4}
    assert np.all(np.isfinite(labelled.a))


def test_a_drive_of_another_scenario_is_refused_naming_the_sample() -> None:
    scenario = read_scenario(DATA / "own_scenario.json")
    raw = Odometry.from_csv(DATA / "own_drive.csv", validate=False, derived_missing=True)
    # The same drive 30 m to the side: its first sample is named with its distance.
    moved = dataclasses.replace(raw, y=raw.y + 30.0)
    with pytest.raises(
        ValueError, match=r"where: sample 0 \(t = 0 s, x = 2, y = 30\) lies 30\.0 m"
    ):
        label_drive(moved, scenario, where="where")
    # A drive that leaves the route halfway: the first sample beyond the limit is named.
    off = dataclasses.replace(raw, x=np.where(np.arange(len(raw)) >= 100, raw.x + 40.0, raw.x))
    with pytest.raises(ValueError, match=r"where: sample 100 "):
        label_drive(off, scenario, where="where")
    assert MAX_ROUTE_OFFSET_M < 30.0


def test_a_partly_missing_acceleration_is_not_filled_in(tmp_path: Path) -> None:
    lines = (DATA / "own_drive.csv").read_text().splitlines()
    rows = [lines[0] + ",a"] + [f"{row},{'nan' if k == 5 else '0.1'}" for k, row in
                                enumerate(lines[1:])]  # fmt: skip
    path = tmp_path / "d.csv"
    path.write_text("\n".join(rows) + "\n")
    raw = Odometry.from_csv(path, validate=False, derived_missing=True)
    with pytest.raises(ValueError, match=r"a\[5\] must be finite"):
        label_drive(raw, read_scenario(DATA / "own_scenario.json"))


def test_a_recording_without_speed_is_refused_naming_the_column(tmp_path: Path) -> None:
    path = tmp_path / "d.csv"
    path.write_text("t,x,y,yaw\n0,2,0,0\n")
    with pytest.raises(ValueError, match=r"d\.csv.*missing \['v'\]"):
        Odometry.from_csv(path, derived_missing=True)


def test_the_own_data_guide_runs_as_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "tests").symlink_to(ROOT / "tests")
    monkeypatch.chdir(tmp_path)
    commands = _doc_commands()
    assert [c[0] for c in commands].count("dse") >= 5 and commands[-1][0] == "dse-plan"
    dse_plan = shutil.which("dse-plan", path=str(Path(sys.executable).parent))
    assert dse_plan is not None
    for argv in commands:
        if argv[0] == "dse":
            assert main(argv[1:]) == 0, argv
        else:
            run = subprocess.run([dse_plan, *argv[1:]], capture_output=True, text=True)
            assert run.returncode == 0, run.stderr
    labelled = Odometry.from_csv(tmp_path / "own/buffer/labelled_drives/0-own_drive.csv")
    assert set(np.unique(labelled.segment_id)) == {0, 1, 2}
    info = json.loads((tmp_path / "own/buffer/build_config.json").read_text())
    assert info["label_from_scenario"] is True
    assert (tmp_path / "own/cycle40.png").stat().st_size > 10_000
    summary = json.loads((tmp_path / "own/plan/summary.json").read_text())
    assert summary["reward_model"] == "linear"
    assert summary["cycles"] == 150 and summary["cycles_ok"] == 150
