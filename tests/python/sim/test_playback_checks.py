"""Bad odometry labels and drives that do not fit the scenario in a buffer build
(dse.sim.playback, dse.sim.playback_checks, ``dse buffer build``): refused with a message that
names the file, the column, the sample and the allowed values, or warned about."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dse.apps.cli import main
from dse.data.buffer import Buffer
from dse.data.odometry import Odometry
from dse.data.scenario import write_scenario
from dse.sim.course import default_course
from dse.sim.driver import DriverStyle, drive
from dse.sim.multi_playback import build_multi_buffer, find_drive_sources
from dse.sim.playback import PlaybackConfig, build_buffer, plan_units

CONFIG = PlaybackConfig(policies=256, cycle_stride=10)


@pytest.fixture(scope="module")
def course(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("checks")
    scenario = default_course()
    path = root / "course.json"
    write_scenario(scenario, path)
    odo = drive(scenario, DriverStyle.calm(), seed=0, max_time_s=20.0)
    return {"path": path, "scenario": scenario, "odo": odo, "csv": odo.to_csv(root / "d.csv")}


def _with(odo: Odometry, **fields: Any) -> Odometry:
    values = {f.name: getattr(odo, f.name) for f in dataclasses.fields(odo)}
    return Odometry(**{**values, **fields})


def _drop_columns(src: Path, dst: Path, columns: set[str]) -> Path:
    rows = [line.split(",") for line in src.read_text().splitlines()]
    keep = [i for i, name in enumerate(rows[0]) if name not in columns]
    dst.write_text("\n".join(",".join(r[i] for i in keep) for r in rows) + "\n")
    return dst


def _cli_build(course: dict[str, Any], csv: Path, out: Path) -> list[str]:
    args = ["buffer", "build", str(course["path"]), "--drives", str(csv), "--out", str(out)]
    return [*args, "--workers", "1", "--policies", "256", "--stride", "10"]


def test_a_valid_build_reports_its_filtered_share(course: dict[str, Any], tmp_path: Path) -> None:
    summary = build_buffer(
        course["path"], course["scenario"], [course["odo"]], tmp_path / "b", CONFIG, 1, False
    )
    flags = Buffer(tmp_path / "b").index["filtered"].astype(bool)
    assert summary["cycles"] == len(flags) > 0
    assert summary["filtered_rate"] == round(float(flags.mean()), 4)
    assert isinstance(summary["warnings"], list)


@pytest.mark.parametrize("column", ["situation", "segment_id"])
def test_a_csv_without_label_columns_is_refused(
    course: dict[str, Any], tmp_path: Path, capsys: Any, column: str
) -> None:
    csv = _drop_columns(course["csv"], tmp_path / "nolabels.csv", {column})
    assert main(_cli_build(course, csv, tmp_path / "b")) == 2
    err = capsys.readouterr().err
    assert f"dse buffer: error: Odometry.from_csv({csv})" in err
    assert "must name the label columns ['segment_id', 'situation']" in err
    assert f"missing ['{column}']" in err
    assert not (tmp_path / "b").exists()


def test_a_situation_outside_1_to_4_is_refused(
    course: dict[str, Any], tmp_path: Path, capsys: Any
) -> None:
    odo = course["odo"]
    situation = np.asarray(odo.situation).copy()
    situation[50] = 7  # sample 50 is buffered (stride 10), CSV line 52
    csv = _with(odo, situation=situation).to_csv(tmp_path / "seven.csv")
    assert main(_cli_build(course, csv, tmp_path / "b")) == 2
    err = capsys.readouterr().err
    assert (
        f"dse buffer: error: {csv}: column situation, sample 50 (CSV line 52): must be one "
        "of [1, 2, 3, 4] where a cycle is buffered" in err
    )
    assert "got 7" in err and not (tmp_path / "b").exists()
    situation[50] = 0
    with pytest.raises(ValueError, match=r"drive 0: column situation, sample 50 .* got 0"):
        plan_units(course["scenario"], [_with(odo, situation=situation)], CONFIG)


def test_a_segment_id_the_scenario_lacks_is_refused(course: dict[str, Any]) -> None:
    odo = course["odo"]
    segment_id = np.asarray(odo.segment_id).copy()
    segment_id[segment_id == segment_id[0]] = 999
    known = sorted(int(s["id"]) for s in course["scenario"]["segments"])
    with pytest.raises(
        ValueError,
        match=rf"d.csv: column segment_id, sample 0 \(CSV line 2\): must be -1 \(no segment\) "
        rf"or a segment id of the scenario \[{', '.join(map(str, known))}\], got 999",
    ):
        plan_units(course["scenario"], [_with(odo, segment_id=segment_id)], CONFIG, ["d.csv"])


def test_a_drive_outside_every_segment_is_refused(
    course: dict[str, Any], tmp_path: Path, capsys: Any
) -> None:
    odo = course["odo"]
    csv = _with(odo, segment_id=np.full(len(odo), -1)).to_csv(tmp_path / "outside.csv")
    assert main(_cli_build(course, csv, tmp_path / "b")) == 2
    err = capsys.readouterr().err
    assert "no odometry sample lies in a scenario segment" in err
    assert "the buffer would hold zero cycles" in err and not (tmp_path / "b").exists()


def test_time_times_100_is_refused(course: dict[str, Any], tmp_path: Path) -> None:
    odo = _with(course["odo"], t=np.asarray(course["odo"].t) * 100)
    with pytest.raises(ValueError, match=r"every one of the \d+ cycles in .* is filtered"):
        build_buffer(course["path"], course["scenario"], [odo], tmp_path / "b", CONFIG, 1, False)


def test_more_than_half_filtered_is_a_warning(
    course: dict[str, Any], tmp_path: Path, capsys: Any
) -> None:
    # 256 policies leave most demonstrations of this drive farther than 1 m from every policy.
    csv = course["csv"]
    args = [*_cli_build(course, csv, tmp_path / "b")]
    assert main(args) == 0
    err = capsys.readouterr().err
    flags = Buffer(tmp_path / "b").index["filtered"].astype(bool)
    assert 0.5 < flags.mean() < 1.0
    assert f"dse buffer: warning: {int(flags.sum())} of {len(flags)} cycles" in err
    assert "more than 50 %: do the drives belong to this scenario" in err


def test_buffer_build_out_a_file_is_an_error(
    course: dict[str, Any], tmp_path: Path, capsys: Any
) -> None:
    out = tmp_path / "file"
    out.write_text("not a folder\n")
    assert main(_cli_build(course, course["csv"], out)) == 2
    assert (
        f"dse buffer: error: --out {out} must be a folder (new or a buffer to resume), "
        f"but {out} is a file" in capsys.readouterr().err
    )
    assert main(_cli_build(course, course["csv"], out / "sub")) == 2
    assert f"but {out} is a file" in capsys.readouterr().err
    assert out.read_text() == "not a folder\n"


def test_a_multi_scenario_build_skips_a_drive_with_bad_labels(
    course: dict[str, Any], tmp_path: Path
) -> None:
    src = tmp_path / "imported" / "rec"
    src.mkdir(parents=True)
    odo = course["odo"]
    situation = np.asarray(odo.situation).copy()
    situation[0] = 7
    for name, o in (("1", odo), ("2", _with(odo, situation=situation))):
        write_scenario(course["scenario"], src / f"{name}.json")
        o.to_csv(src / f"{name}.csv")
    reported: list[str] = []
    summary = build_multi_buffer(
        find_drive_sources([tmp_path / "imported"]),
        tmp_path / "b",
        CONFIG,
        workers=1,
        progress=False,
        report=reported.append,
    )
    assert summary["drives"] == 1 and summary["skipped_counts"] == {"bad_labels": 1}
    assert summary["skipped"][0]["name"] == "rec/2"
    assert "rec/2: column situation, sample 0 (CSV line 2)" in summary["skipped"][0]["message"]
