"""The catalogue of known bad inputs (issue 14): every one run against the real command-line tools
(``dse``, ``dse-plan``, ``dse-infer``), pinning its exit status and a fragment of its message,
that no traceback reaches stderr and, where the input damages or would overwrite data already
written, that this data is still there and still reads the same.

Each :class:`Case` names its setup (it writes the bad files into the test's folder, copying what
it needs from the small module-scope artefacts of :func:`shared`), its argv with ``{name}``
placeholders (:meth:`Ctx.format`), its expected exit status (``"warn"``: exit 0 with the fragment
on stderr) and its outcome: ``refused`` (bad input, nothing written), ``warned`` (the command
goes on around the bad input), ``damaged-detected`` (data on disk was damaged after it was
written) or ``kept`` (an input that used to lose data now keeps all of it). ``dse-plan`` and
``dse-infer`` always run as processes; ``dse`` runs in-process (its imports cost 2-3 s a process)
except for the cases marked ``process=True``, which prove that the executable prints no traceback.
"""

from __future__ import annotations

import io
import json
import shutil
import struct
import subprocess
import sys
import zipfile
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pytest
import torch

import dse
from dse.apps.cli import main
from dse.data.buffer import CHUNK_CYCLES, Buffer, field_dims
from dse.data.chunks import chunk_files
from dse.data.scenario import write_scenario
from dse.irl.train import TrainConfig, train
from dse.sim.course import default_course
from dse.sim.driver import DriverStyle, drive

DATA = Path(__file__).resolve().parents[2] / "data"
BIN = Path(sys.executable).parent
POLICIES = 32  # of the shared buffer: its build takes a few seconds
BUILD = ("--policies", str(POLICIES), "--workers", "1")
pytestmark = pytest.mark.usefixtures("one_torch_thread")

Outcome = Literal["refused", "warned", "damaged-detected", "kept"]


# --- shared artefacts ------------------------------------------------------------------------


@dataclass(frozen=True)
class Shared:
    """Built once per module: the default course (segment 1 the test split), three 20 s calm
    drives d0, d1, d2 as CSVs, the buffer of d0 + d1 (``dse buffer build`` at 32 policies) and
    a two-epoch piirl run on it (checkpoints epoch_0001.pt, epoch_0002.pt, model.pt)."""

    root: Path
    course: Path
    drives: tuple[Path, ...]
    buffer: Path
    run: Path


def _build_argv(course: str, drives: list[str], out: str) -> list[str]:
    """``dse buffer build`` (without the program name) at the shared buffer's options."""
    return ["buffer", "build", course, "--drives", *drives, "--out", out, *BUILD]


@pytest.fixture(scope="module")
def shared(tmp_path_factory: pytest.TempPathFactory) -> Shared:
    root = tmp_path_factory.mktemp("catalogue")
    scenario = default_course()
    scenario["segments"][1]["split"] = "test"
    course = root / "course.json"
    write_scenario(scenario, course)
    drives = []
    for seed in range(3):
        drives.append(root / f"d{seed}.csv")
        drive(scenario, DriverStyle.calm(), seed=seed, max_time_s=20.0).to_csv(drives[-1])
    buffer = root / "buffer"
    assert main(_build_argv(str(course), [str(p) for p in drives[:2]], str(buffer))) == 0
    config = TrainConfig(method="piirl", epochs=2, validation=0.0, progress=False, threads=1)
    threads = torch.get_num_threads()  # train() sets them; later modules get theirs back
    try:
        run = train(buffer, config, root / "run").run_dir
    finally:
        torch.set_num_threads(threads)
    return Shared(root, course, tuple(drives), buffer, run)


@dataclass(frozen=True)
class Ctx:
    """What a case's setup and check see: its own folder ``tmp`` and the shared artefacts."""

    tmp: Path
    shared: Shared

    def format(self, text: str) -> str:
        """``text`` with ``{tmp}``, ``{course}``, ``{d0}``..``{d2}``, ``{buffer}`` (the shared
        one) and ``{straight}`` (tests/data/straight.json) filled in."""
        names = {f"d{k}": str(p) for k, p in enumerate(self.shared.drives)}
        return text.format(
            tmp=self.tmp,
            course=self.shared.course,
            straight=DATA / "straight.json",
            buffer=self.shared.buffer,
            **names,
        )


# --- setup helpers ---------------------------------------------------------------------------


def _copy_buffer(ctx: Ctx) -> Path:
    return Path(shutil.copytree(ctx.shared.buffer, ctx.tmp / "buf"))


def _copy_run(ctx: Ctx) -> Path:
    return Path(shutil.copytree(ctx.shared.run, ctx.tmp / "run"))


def _first_feature_chunk(buffer: Path) -> Path:
    shard = sorted((buffer / "shards").glob("*.zarr"))[0]
    ndim = dict(field_dims())["features"]
    return chunk_files(shard, "features", CHUNK_CYCLES, ndim, CHUNK_CYCLES)[0]


def _all_cycles(buffer: Path) -> dict[str, np.ndarray]:
    buf = Buffer(buffer)
    return buf.read(buf.select(None, include_filtered=True), ["features", "demo_index", "time_s"])


def _flip_byte(path: Path, offset: int, mask: int = 0x10) -> None:
    raw = bytearray(path.read_bytes())
    raw[offset] ^= mask
    path.write_bytes(bytes(raw))


def _zip_member_offset(raw: bytes, member: str) -> int:
    """Where the bytes of the zip member whose name ends in ``member`` begin in ``raw``."""
    with zipfile.ZipFile(io.BytesIO(raw)) as z:
        info = next(i for i in z.infolist() if i.filename.endswith(member))
    name_len, extra_len = struct.unpack(
        "<HH", raw[info.header_offset + 26 : info.header_offset + 30]
    )
    return info.header_offset + 30 + name_len + extra_len


def _random_bytes(path: Path, n: int = 4096) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(np.random.default_rng(0).bytes(n))


def _straight_with(ctx: Ctx, name: str, mutate: Callable[[dict[str, Any]], None]) -> Path:
    doc = json.loads((DATA / "straight.json").read_text())
    mutate(doc)
    path = ctx.tmp / name
    path.write_text(json.dumps(doc))
    return path


def _doubling_back(ctx: Ctx) -> None:
    def mutate(doc: dict[str, Any]) -> None:
        doc["lanes"][0]["centerline"] = [[0.0, 0.0], [100.0, 0.0], [20.0, 0.0]]

    _straight_with(ctx, "back.json", mutate)


def _far_ego(ctx: Ctx) -> None:
    def mutate(doc: dict[str, Any]) -> None:
        doc["ego"]["x"] = 1e7

    _straight_with(ctx, "far.json", mutate)


def _bad_json_files(ctx: Ctx) -> None:
    """The five unreadable JSON files every JSON reader refuses: a folder, 0 bytes, Latin-1,
    a duplicate key and arrays nested 100 deep (the readers' limit is 64)."""
    (ctx.tmp / "folder.json").mkdir()
    (ctx.tmp / "empty.json").write_bytes(b"")
    (ctx.tmp / "latin1.json").write_bytes(b'{"name": "caf\xe9"}')
    straight = (DATA / "straight.json").read_bytes()
    (ctx.tmp / "dup.json").write_bytes(b'{"version": 1, ' + straight[1:])
    (ctx.tmp / "deep.json").write_bytes(b"[" * 100 + b"]" * 100)


def _theta_file(text: str) -> Callable[[Ctx], None]:
    def setup(ctx: Ctx) -> None:
        (ctx.tmp / "theta.json").write_text(text)

    return setup


def _linear_model(ctx: Ctx, value: float) -> None:
    theta = [1.0] * dse.NUM_FEATURES
    theta[3] = value
    model = {
        "kind": "dse-reward-model",
        "schema_version": 1,
        "model": "linear",
        "method": "piirl",
        "run_id": "catalogue",
        "feature_names": list(dse.FEATURE_NAMES),
        "theta": theta,
    }
    (ctx.tmp / "model.json").write_text(json.dumps(model))


def _cycles_file(ctx: Ctx) -> None:
    """A good dse-infer input of one cycle of 4 policies."""
    p = 4
    cycle = {"features": [[0.0] * 15] * p, "actions": [[0.0] * 8] * p, "valid": [1] * p}
    (ctx.tmp / "cycles.json").write_text(json.dumps({"cycles": [cycle]}))


def _drive_without_situation(ctx: Ctx) -> None:
    lines = ctx.shared.drives[0].read_text().splitlines()
    column = lines[0].split(",").index("situation")
    rows = [",".join(c for k, c in enumerate(line.split(",")) if k != column) for line in lines]
    (ctx.tmp / "bad.csv").write_text("\n".join(rows) + "\n")


def _drive_with_situation_7(ctx: Ctx) -> None:
    lines = ctx.shared.drives[0].read_text().splitlines()
    column = lines[0].split(",").index("situation")
    rows = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        cells[column] = "7"
        rows.append(",".join(cells))
    (ctx.tmp / "bad.csv").write_text("\n".join(rows) + "\n")


def _set_weight(path: Path, value: float, key: str = "log_theta") -> None:
    payload = torch.load(path, weights_only=True)
    payload["state_dict"][key].view(-1)[3] = value
    torch.save(payload, path)


# CommonRoad files: one straight lanelet, one car at `speed` for 8 s (tests/python/importers
# writes the richer ones; this is the least an import keeps a vehicle of).


def _commonroad_file(path: Path, speed_mps: float) -> None:
    from commonroad.common.file_writer import (
        CommonRoadFileWriter,
        FileFormat,
        OverwriteExistingFile,
    )
    from commonroad.geometry.obstacle_shapes.rect_obstacle_shape import RectObstacleShape
    from commonroad.planning.planning_problem import PlanningProblemSet
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.lanelet import Lanelet, LaneletType
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
    from commonroad.scenario.scenario import Scenario, ScenarioID
    from commonroad.scenario.state import CustomState, InitialState
    from commonroad.scenario.trajectory import Trajectory

    sc = Scenario(dt=0.1, scenario_id=ScenarioID(country_id="ZAM", map_name="Cat", map_id=1))
    x = np.linspace(0.0, 200.0, 21)
    left, right = np.c_[x, np.full(21, 3.5)], np.c_[x, np.zeros(21)]
    centre = 0.5 * (left + right)
    sc.add_objects(Lanelet(left, centre, right, 1, lanelet_type={LaneletType.URBAN}))
    xs = 5.0 + speed_mps * 0.1 * np.arange(80)

    def state(k: int) -> dict[str, Any]:
        return {
            "time_step": k,
            "position": np.array([xs[k], 1.75]),
            "orientation": 0.0,
            "velocity": speed_mps,
        }

    shape = RectObstacleShape(width=1.8, length=4.5)
    init = InitialState(**state(0), acceleration=0.0, yaw_rate=0.0, slip_angle=0.0)
    trajectory = Trajectory(1, [CustomState(**state(k)) for k in range(1, len(xs))])
    car = DynamicObstacle(
        100, ObstacleType.CAR, shape, init, TrajectoryPrediction(trajectory, shape)
    )
    sc.add_objects(car)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = CommonRoadFileWriter(
        sc,
        PlanningProblemSet(),
        author="dse tests",
        affiliation="dse",
        source="synthetic",
        tags=set(),
        file_format=FileFormat.XML,
    )
    writer.write_to_file(str(path), OverwriteExistingFile.ALWAYS)


def _same_name_in_two_folders(ctx: Ctx) -> None:
    _commonroad_file(ctx.tmp / "colA" / "x" / "f.xml", 8.0)
    _commonroad_file(ctx.tmp / "colB" / "x" / "f.xml", 9.0)  # another car: no duplicate


def _dotdot_input(ctx: Ctx) -> None:
    (ctx.tmp / "src" / "sub").mkdir(parents=True)
    _commonroad_file(ctx.tmp / "src" / "f.xml", 8.0)


# --- checks after the command ----------------------------------------------------------------


def _nothing_at(*names: str) -> Callable[[Ctx], None]:
    def check(ctx: Ctx) -> None:
        for name in names:
            assert not (ctx.tmp / name).exists(), f"{name} was written"

    return check


def _buffer_reads_as_before(ctx: Ctx) -> None:
    before, after = _all_cycles(ctx.shared.buffer), _all_cycles(ctx.tmp / "buf")
    for key, value in before.items():
        np.testing.assert_array_equal(after[key], value, err_msg=key)


def _file_kept(ctx: Ctx) -> None:
    assert (ctx.tmp / "file").read_text() == "keep me\n"


def _damaged_checkpoint_kept_aside(ctx: Ctx) -> None:
    checkpoints = ctx.tmp / "run" / "checkpoints"
    aside = checkpoints / "epoch_0002.pt.damaged"
    assert aside.is_file(), sorted(p.name for p in checkpoints.iterdir())
    bad = torch.load(aside, weights_only=True)["state_dict"]["log_theta"].view(-1)[3]
    assert float(bad) == float(np.float32(1e30))
    assert (checkpoints / "epoch_0003.pt").is_file()


def _no_reward_model(ctx: Ctx) -> None:
    assert not (ctx.tmp / "run" / "reward_model.json").exists()
    assert not (ctx.tmp / "run" / "reward_model.pt").exists()


def _imported(count: int, parents: list[str]) -> Callable[[Ctx], None]:
    """summary.json's track count equals the tracks on disk, each below --out in `parents`."""

    def check(ctx: Ctx) -> None:
        out = ctx.tmp / "deep" / "out"
        summary = json.loads((out / "summary.json").read_text())
        tracks = sorted(p for p in out.rglob("*.csv"))
        assert summary["tracks"] == len(tracks) == count
        assert sorted(p.parent.relative_to(out).as_posix() for p in tracks) == parents
        for p in tracks:
            assert p.resolve().is_relative_to(out.resolve())
            assert p.with_suffix(".json").is_file()
        assert not (ctx.tmp / "deep" / "f").exists()

    return check


# --- the catalogue ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One bad input: ``argv[0]`` is ``dse``, ``dse-plan`` or ``dse-infer``."""

    id: str
    setup: Callable[[Ctx], None] | None
    argv: tuple[str, ...]
    expect: int | Literal["warn"]
    message: str
    outcome: Outcome
    check: Callable[[Ctx], None] | None = None
    process: bool = False  # `dse` as a process (dse-plan, dse-infer always are)
    stream: Literal["err", "out"] = "err"  # where `message` is printed
    xfail: str | None = None  # why the input is not handled yet (then strict xfail)


def _buffer_case(
    id: str, damage: Callable[[Path], None], command: str, expect: int, message: str, **kw: Any
) -> Case:
    def setup(ctx: Ctx) -> None:
        damage(_copy_buffer(ctx))

    return Case(
        id,
        setup,
        ("dse", "buffer", command, "{tmp}/buf"),
        expect,
        message,
        "damaged-detected",
        **kw,
    )


def _flip_feature_chunk(buffer: Path) -> None:
    chunk = _first_feature_chunk(buffer)
    _flip_byte(chunk, chunk.stat().st_size // 2)


def _delete_feature_chunk(buffer: Path) -> None:
    _first_feature_chunk(buffer).unlink()


def _empty_feature_chunk(buffer: Path) -> None:
    _first_feature_chunk(buffer).write_bytes(b"")


def _delete_last_shard(buffer: Path) -> None:
    shutil.rmtree(sorted((buffer / "shards").glob("*.zarr"))[-1])


FIRST_SHARD = "{tmp}/buf/shards/d00-s0000.zarr"
FIRST_CHUNK = f"dse buffer: error: buffer shard {FIRST_SHARD}: field 'features', chunk 0"
CHUNK_FILE = f"file {FIRST_SHARD}/features/c/0/0/0"
LAST_SHARD = "d01-s0001.zarr"

BUFFER_CASES = [
    _buffer_case(
        "buffer-verify-flipped-byte",
        _flip_feature_chunk,
        "verify",
        1,
        "d00-s0000.zarr: field 'features': chunk at cycle 0 fails to decode",
        process=True,
    ),
    _buffer_case(
        "buffer-info-deleted-chunk",
        _delete_feature_chunk,
        "info",
        2,
        f"{FIRST_CHUNK} (rows 0..7 of 93): {CHUNK_FILE} is missing; the buffer is damaged",
    ),
    _buffer_case(
        "buffer-info-empty-chunk",
        _empty_feature_chunk,
        "info",
        2,
        f"{FIRST_CHUNK}: {CHUNK_FILE} is empty (0 bytes); the buffer is damaged",
    ),
    _buffer_case(
        "buffer-info-deleted-shard",
        _delete_last_shard,
        "info",
        2,
        f"missing on disk: {LAST_SHARD}",
    ),
    Case(
        "buffer-build-resume-with-other-drives",
        _copy_buffer,
        ("dse", *_build_argv("{course}", ["{d0}", "{d2}"], "{tmp}/buf")),
        2,
        "dse buffer: error: buffer {tmp}/buf was written with other inputs",
        "refused",
        check=_buffer_reads_as_before,
    ),
    Case(
        "buffer-build-drive-without-situation",
        _drive_without_situation,
        ("dse", *_build_argv("{course}", ["{tmp}/bad.csv"], "{tmp}/new")),
        2,
        "Odometry.from_csv({tmp}/bad.csv): header must name the label columns",
        "refused",
        check=_nothing_at("new"),
    ),
    Case(
        "buffer-build-drive-with-situation-7",
        _drive_with_situation_7,
        ("dse", *_build_argv("{course}", ["{tmp}/bad.csv"], "{tmp}/new")),
        2,
        "column situation, sample",
        "refused",
        check=_nothing_at("new"),
    ),
    Case(
        "buffer-build-out-is-a-file",
        lambda ctx: (ctx.tmp / "file").write_text("keep me\n"),
        ("dse", *_build_argv("{course}", ["{d0}"], "{tmp}/file")),
        2,
        "--out {tmp}/file must be a folder (new or a buffer to resume), but {tmp}/file is a file",
        "refused",
        check=_file_kept,
    ),
]

PLAN = ("dse-plan", "{straight}", "--cycles", "1", "--policies", "16", "--out", "{tmp}/plan")
THETA_CASES = [
    Case(
        "plan-theta-1e308",
        _theta_file('{"lon_velocity": 1e308}'),
        (*PLAN, "--theta", "{tmp}/theta.json"),
        2,
        "dse-plan: error: --theta {tmp}/theta.json: theta[2] (lon_velocity) must be <= 1e+20",
        "refused",
    ),
    Case(
        "plan-theta-directory",
        None,
        (*PLAN, "--theta", "{tmp}"),
        2,
        "dse-plan: error: --theta {tmp}: is a directory, not a file",
        "refused",
    ),
    Case(
        "plan-reward-json-1e39",
        lambda ctx: _linear_model(ctx, 1e39),
        (*PLAN, "--reward", "{tmp}/model.json"),
        2,
        "dse-plan: error: reward model {tmp}/model.json: theta[3] (lat_acceleration) must be "
        "<= 1e+20 (rewards are summed in float arithmetic), got 1e+39",
        "refused",
    ),
    Case(
        "plan-reward-random-bytes",
        lambda ctx: _random_bytes(ctx.tmp / "junk.pt"),
        (*PLAN, "--reward", "{tmp}/junk.pt"),
        2,
        "dse-plan: error: reward model {tmp}/junk.pt: neither a JSON reward model",
        "refused",
    ),
    Case(
        "plan-reward-empty",
        lambda ctx: (ctx.tmp / "empty.pt").write_bytes(b""),
        (*PLAN, "--reward", "{tmp}/empty.pt"),
        2,
        "dse-plan: error: reward model {tmp}/empty.pt: is empty (0 bytes)",
        "refused",
    ),
    Case(
        "infer-model-json-1e39",
        lambda ctx: (_linear_model(ctx, 1e39), _cycles_file(ctx)),
        ("dse-infer", "{tmp}/model.json", "{tmp}/cycles.json", "--out", "{tmp}/inferred.json"),
        2,
        "dse-infer: error: reward model {tmp}/model.json: theta[3] (lat_acceleration) must be "
        "<= 1e+20",
        "refused",
        check=_nothing_at("inferred.json"),
    ),
    Case(
        "infer-model-random-bytes",
        lambda ctx: (_random_bytes(ctx.tmp / "junk.pt"), _cycles_file(ctx)),
        ("dse-infer", "{tmp}/junk.pt", "{tmp}/cycles.json", "--out", "{tmp}/inferred.json"),
        2,
        "dse-infer: error: reward model {tmp}/junk.pt: neither a JSON reward model",
        "refused",
        check=_nothing_at("inferred.json"),
    ),
    Case(
        "infer-cycles-nested-100-deep",
        lambda ctx: (_linear_model(ctx, 1.0), _bad_json_files(ctx)),
        ("dse-infer", "{tmp}/model.json", "{tmp}/deep.json", "--out", "{tmp}/inferred.json"),
        2,
        "{tmp}/deep.json: arrays and objects nest deeper than 64 levels",
        "refused",
        check=_nothing_at("inferred.json"),
    ),
]

DRIVE = ("--out", "{tmp}/x.csv")
BAD_JSON = [
    ("directory", "folder.json", "is a directory, not a file"),
    ("empty", "empty.json", "is empty (0 bytes)"),
    ("non-utf8", "latin1.json", "is not UTF-8 text: byte 0xe9 at line 1, column 14"),
    ("duplicate-key", "dup.json", 'duplicate key "version"'),
    ("nested-100-deep", "deep.json", "arrays and objects nest deeper than 64 levels"),
]
SCENARIO_CASES = [
    Case(
        "plan-scenario-lane-doubles-back",
        _doubling_back,
        ("dse-plan", "{tmp}/back.json", *PLAN[2:]),
        2,
        "dse-plan: error: {tmp}/back.json: Scenario::from_json(): RoadModel(): lane 1: "
        "centerline comes back onto itself",
        "refused",
    ),
    Case(
        "drive-scenario-lane-doubles-back",
        _doubling_back,
        ("dse", "drive", "{tmp}/back.json", *DRIVE),
        2,
        # The Python reader words it otherwise: "doubles back or loops".
        "dse drive: error: read_scenario({tmp}/back.json): lanes[0].centerline[2] (s = 180.0 m) "
        "lies 0.00 m from s = 20.0 m, within the lane width 3.5 m",
        "refused",
        check=_nothing_at("x.csv"),
        process=True,
    ),
    Case(
        "plan-scenario-ego-at-1e7",
        _far_ego,
        ("dse-plan", "{tmp}/far.json", *PLAN[2:]),
        2,
        "dse-plan: error: {tmp}/far.json: Scenario::from_json(): ego (x, y) = (1e+07, 0) is "
        "farther than 100000 m from the origin",
        "refused",
    ),
    Case(
        "drive-scenario-ego-at-1e7",
        _far_ego,
        ("dse", "drive", "{tmp}/far.json", *DRIVE),
        2,
        "dse drive: error: read_scenario({tmp}/far.json): ego (x, y) must lie within 100000 m",
        "refused",
        check=_nothing_at("x.csv"),
    ),
    *(
        Case(
            f"plan-scenario-{kind}",
            _bad_json_files,
            ("dse-plan", f"{{tmp}}/{name}", *PLAN[2:]),
            2,
            f"dse-plan: error: Scenario::load(): {{tmp}}/{name}: {message}",
            "refused",
        )
        for kind, name, message in BAD_JSON
    ),
    *(
        Case(
            f"drive-scenario-{kind}",
            _bad_json_files,
            ("dse", "drive", f"{{tmp}}/{name}", *DRIVE),
            2,
            f"dse drive: error: read_scenario({{tmp}}/{name}): {message}",
            "refused",
            check=_nothing_at("x.csv"),
            process=kind == "nested-100-deep",  # a RecursionError would show as a traceback
        )
        for kind, name, message in BAD_JSON
    ),
]

STRAIGHT_PLAN = ("dse-plan", "{straight}", "--policies", "16", "--out", "{tmp}/plan")
OPTION_CASES = [
    Case(
        "plan-cycles-0",
        None,
        (*STRAIGHT_PLAN, "--cycles", "0"),
        105,  # CLI11's ValidationError status, not 2
        "--cycles: Value 0 not in range 1 to 100000",
        "refused",
        check=_nothing_at("plan"),
    ),
    Case(
        "plan-horizon-1e6",
        None,
        (*STRAIGHT_PLAN, "--cycles", "1", "--horizon", "1e6"),
        2,
        "dse-plan: error: PolicyTreeParams: horizon_s / dt_s must give at most 1000 steps, got "
        "10000000",
        "refused",
    ),
]


def _model_random_bytes(ctx: Ctx) -> None:
    _random_bytes(_copy_run(ctx) / "model.pt")


def _model_flipped_byte(ctx: Ctx) -> None:
    model = _copy_run(ctx) / "model.pt"
    _flip_byte(model, _zip_member_offset(model.read_bytes(), "data/0") + 5, mask=0x01)


def _checkpoint_1e30(ctx: Ctx) -> None:
    _set_weight(_copy_run(ctx) / "checkpoints" / "epoch_0002.pt", 1e30)


TRAIN = ("--epochs", "3", "--validation", "0", "--no-progress", "--threads", "1")
MODEL_CASES = [
    Case(
        "export-model-random-bytes",
        _model_random_bytes,
        ("dse", "export", "{tmp}/run"),
        2,
        "dse export: error: {tmp}/run/model.pt is not a dse-irl-model file (not a zip archive",
        "damaged-detected",
        check=_no_reward_model,
        process=True,
    ),
    Case(
        "export-model-flipped-byte",
        _model_flipped_byte,
        ("dse", "export", "{tmp}/run"),
        2,
        "dse export: error: {tmp}/run/model.pt is damaged: CRC mismatch in member",
        "damaged-detected",
        check=_no_reward_model,
    ),
    Case(
        "train-resume-checkpoint-1e30",
        _checkpoint_1e30,
        ("dse", "train", "{buffer}", "--resume", "--out", "{tmp}/run", *TRAIN),
        "warn",
        "dse train: warning: {tmp}/run/checkpoints/epoch_0002.pt is damaged or from a diverged "
        "run: tensor state_dict.log_theta[0, 3] = 1e+30",
        "warned",
        check=_damaged_checkpoint_kept_aside,
    ),
    Case(
        "evaluate-empty-metrics-json",
        lambda ctx: (_copy_run(ctx) / "metrics.json").write_bytes(b""),
        ("dse", "evaluate", "{tmp}/run", "--no-progress", "--threads", "1"),
        2,
        "dse evaluate: error: {tmp}/run/metrics.json",
        "damaged-detected",
    ),
    Case(
        "train-config-toml-random-bytes",
        lambda ctx: _random_bytes(ctx.tmp / "junk.toml", 300),
        ("dse", "train", "{buffer}", "--out", "{tmp}/run", "--config", "{tmp}/junk.toml"),
        2,
        "dse train: error: config file {tmp}/junk.toml",
        "refused",
        check=_nothing_at("run"),
    ),
]

IMPORT = ("dse", "import", "commonroad")
IMPORT_CASES = [
    Case(
        "import-same-name-in-two-folders",
        _same_name_in_two_folders,
        (*IMPORT, "{tmp}/colA", "{tmp}/colB", "--out", "{tmp}/deep/out"),
        0,
        '"tracks": 2',
        "kept",
        check=_imported(2, ["colA_x/f", "colB_x/f"]),
        stream="out",
    ),
    Case(
        "import-dotdot-stays-below-out",
        _dotdot_input,
        (*IMPORT, "{tmp}/src/sub/../f.xml", "--out", "{tmp}/deep/out"),
        0,
        '"tracks": 1',
        "kept",
        check=_imported(1, ["src/f"]),
        stream="out",
    ),
]

CASES: list[Case] = [
    *BUFFER_CASES,
    *THETA_CASES,
    *SCENARIO_CASES,
    *OPTION_CASES,
    *MODEL_CASES,
    *IMPORT_CASES,
]
EXPECTED_SIZE = 39


def _params() -> list[Any]:
    marks = {
        c.id: [pytest.mark.xfail(strict=True, reason=c.xfail)] if c.xfail else [] for c in CASES
    }
    return [pytest.param(c, id=c.id, marks=marks[c.id]) for c in CASES]


def _run(case: Case, argv: list[str], capsys: Any) -> tuple[int, str, str]:
    """(status, stdout, stderr) of ``argv``: a process for dse-plan / dse-infer and cases
    marked ``process``, else :func:`dse.apps.cli.main` in this process."""
    if argv[0] != "dse" or case.process:
        proc = subprocess.run(
            [str(BIN / argv[0]), *argv[1:]], capture_output=True, text=True, timeout=120
        )
        return proc.returncode, proc.stdout, proc.stderr
    capsys.readouterr()
    try:
        status = main(argv[1:])
    except SystemExit as err:  # argparse
        status = err.code if isinstance(err.code, int) else 2
    captured = capsys.readouterr()
    return status, captured.out, captured.err


@pytest.mark.parametrize("case", _params())
def test_bad_input(case: Case, shared: Shared, tmp_path: Path, capsys: Any) -> None:
    ctx = Ctx(tmp_path, shared)
    if case.setup is not None:
        case.setup(ctx)
    argv = [ctx.format(a) for a in case.argv]
    status, out, err = _run(case, argv, capsys)
    expected = 0 if case.expect == "warn" else case.expect
    assert status == expected, f"{case.id}: exit {status}, stderr:\n{err}"
    assert "Traceback" not in err, err
    text = err if case.stream == "err" else out
    fragment = ctx.format(case.message)
    assert fragment in text, f"{case.id}: {fragment!r} not in:\n{text}"
    if case.expect == "warn":
        assert ": warning: " in err, err
    if argv[0] == "dse-plan" and expected != 0:
        assert not (tmp_path / "plan" / "summary.json").exists()
    if case.check is not None:
        case.check(ctx)


def test_the_catalogue_size_and_outcomes(capsys: Any) -> None:
    ids = [c.id for c in CASES]
    assert len(set(ids)) == len(ids), "case ids must be unique"
    assert len(CASES) == EXPECTED_SIZE
    for c in CASES:
        assert (c.expect == "warn") == (c.outcome == "warned"), c.id
        assert c.outcome != "kept" or c.expect == 0, c.id
    counts = Counter(c.outcome for c in CASES)
    unhandled = [c.id for c in CASES if c.xfail]
    with capsys.disabled():  # shown in the run's output, passed or not
        print(
            f"\nbad-input catalogue: {len(CASES)} cases, "
            + ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
            + f"; {len(unhandled)} not handled yet (xfail) {unhandled}"
        )
