"""The executors of the parallel stages (dse.util.workers): a buffer built by Ray tasks on a
local Ray of 2 CPUs is the buffer of the local processes, its resume too, and so is a batch of
CommonRoad files imported by Ray tasks; a failed task is retried and then reported by name;
bad settings are refused."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from dse.apps.real import RealConfig
from dse.data.buffer import FIELDS, Buffer
from dse.data.scenario import write_scenario
from dse.sim.course import default_course
from dse.sim.driver import DriverStyle, drive
from dse.sim.playback import PlaybackConfig, build_buffer
from dse.util.workers import Executor, TaskFailedError

sys.path.insert(0, str(Path(__file__).parents[1] / "importers"))
import test_commonroad as crt

ray = pytest.importorskip("ray", reason="the ray extra is not installed")
# Ray's start leaves Popen objects of its own processes (raylet, GCS) that warn when collected.
pytestmark = [
    pytest.mark.filterwarnings("ignore::ResourceWarning"),
    pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning"),
]

CONFIG = PlaybackConfig(policies=64)


@pytest.fixture(scope="module")
def course(tmp_path_factory):
    root = tmp_path_factory.mktemp("course")
    scenario = default_course()
    path = root / "course.json"
    write_scenario(scenario, path)
    drives = [drive(scenario, DriverStyle.calm(), seed=s, max_time_s=12.0) for s in (0, 1)]
    csvs = []
    for k, odo in enumerate(drives):
        csvs.append(root / f"d{k}.csv")
        odo.to_csv(csvs[-1])
    return path, scenario, drives, csvs


@pytest.fixture(scope="module")
def local_ray():
    """This process's local Ray (2 CPUs), shut down after the module."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    # The test's own task functions travel by value (the workers cannot import this module).
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield
    ray.shutdown()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gc.collect()  # Ray's Popen objects warn here, not in a later module


def _same(a: Path, b: Path) -> None:
    ba, bb = Buffer(a), Buffer(b)
    assert [p.name for p in ba.shard_paths] == [p.name for p in bb.shard_paths]
    assert len(ba) == len(bb) > 0
    pos = ba.select(None, include_filtered=True)
    fields = list(FIELDS)
    ra, rb = ba.read(pos, fields), bb.read(pos, fields)
    for k in fields:
        np.testing.assert_array_equal(ra[k], rb[k], err_msg=k)


def test_a_ray_build_and_its_resume_are_the_local_build(course, local_ray, tmp_path) -> None:
    path, scenario, drives, csvs = course
    local = tmp_path / "local"
    build_buffer(path, scenario, drives, local, CONFIG, workers=2, progress=False)
    # The command line, as a user runs it, joining this test's Ray as a cluster (--ray-address).
    out = tmp_path / "ray"
    cmd = [sys.executable, "-m", "dse", "buffer", "build", str(path), "--drives", *map(str, csvs)]
    cmd += ["--out", str(out), "--policies", "64", "--workers", "2", "--executor", "ray"]
    cmd += ["--ray-address", ray.get_runtime_context().gcs_address]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert '"executor": "ray"' in done.stdout and '"ray_address": "' in done.stdout
    _same(local, out)
    # A shard lost (as after a killed run) is rebuilt by Ray tasks into the same buffer.
    lost = sorted((out / "shards").glob("*.zarr"))[-1]
    subprocess.run(["rm", "-r", str(lost)], check=True)
    summary = build_buffer(
        path, scenario, drives, out, CONFIG, workers=2, progress=False, executor=Executor("ray")
    )
    assert summary["executor"] == "ray" and summary["cycles"] > 0
    _same(local, out)


def test_a_ray_import_is_the_local_import(local_ray, tmp_path) -> None:
    src = crt.batch_folder(crt._good_file(tmp_path / "good.xml"), tmp_path)
    local = tmp_path / "local"
    crt.import_commonroad([src], local, crt.ImportConfig())
    out = tmp_path / "ray"
    cmd = [sys.executable, "-m", "dse", "import", "commonroad", str(src), "--out", str(out)]
    cmd += ["--workers", "2", "--executor", "ray"]
    cmd += ["--ray-address", ray.get_runtime_context().gcs_address]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    config = crt.json.loads((out / "import_config.json").read_text())
    assert config["executor"] == "ray" and config["workers"] == 2
    ray_outputs = crt.import_outputs(out)
    assert ray_outputs == crt.import_outputs(local) and ray_outputs["summary"]["tracks"] == 2


def _flaky(counter: str) -> str:
    """Fails on its first try, succeeds on the next (tries counted in the file ``counter``)."""
    p = Path(counter)
    tries = int(p.read_text()) + 1 if p.exists() else 1
    p.write_text(str(tries))
    if tries == 1:
        raise RuntimeError("a worker's first try fails")
    return f"ok after {tries}"


def _broken(counter: str) -> str:
    p = Path(counter)
    p.write_text(str(int(p.read_text()) + 1 if p.exists() else 1))
    raise ValueError(f"cannot read {counter}")


def test_a_failed_task_is_retried_then_reported_by_name(local_ray, tmp_path) -> None:
    ex = Executor("ray", retries=1)
    flaky = str(tmp_path / "flaky")
    got = list(ex.imap_unordered(_flaky, [flaky], 2, ["drive 3 segment 1"], "buffer build"))
    assert got == ["ok after 2"]
    broken = str(tmp_path / "broken")
    jobs, names = [flaky, broken], ["drive 0 segment 0", "drive 7 segment 2"]
    with pytest.raises(
        TaskFailedError,
        match=r"buffer build: drive 7 segment 2 failed on all 2 tries: .*cannot read",
    ):
        list(ex.imap_unordered(_choose, jobs, 2, names, "buffer build"))
    assert Path(broken).read_text() == "2"  # tried, then retried once


def _choose(counter: str) -> str:
    return _broken(counter) if counter.endswith("broken") else "fine"


def test_bad_executor_settings_are_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(
        ValueError, match=r"Executor.kind must be one of \['local', 'ray'\], got 'spark'"
    ):
        Executor("spark")
    with pytest.raises(ValueError, match=r"--ray-address\) needs kind 'ray'"):
        Executor("local", "ray://head:10001")
    with pytest.raises(ValueError, match=r"RealConfig: Executor.kind must be one of"):
        RealConfig(executor="dask")
    with pytest.raises(ValueError, match=r"2 jobs but 1 names"):
        list(Executor().imap_unordered(str, [1, 2], 1, ["a"], "stage"))
    # Without Ray the error names the module, which the CLI turns into the extra to install.
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ModuleNotFoundError) as err:
        list(Executor("ray").imap_unordered(str, [1], 1, ["a"], "stage"))
    assert err.value.name == "ray"
