"""Fuzzing of the Python readers with hypothesis: the odometry CSV reader and the JSON file
reader (dse.util.io.read_json) on random bytes and on mutations of good files. Every input must
load or be refused with a ValueError naming the file; any other exception is a bug.

``DSE_FUZZ_EXAMPLES`` sets the examples per test (default 300, a few seconds each; `make fuzz`
runs a longer bounded campaign)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dse.data.odometry import Odometry
from dse.util.io import read_json

EXAMPLES = int(os.environ.get("DSE_FUZZ_EXAMPLES", "300"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    database=None,
)


def _good_csv() -> bytes:
    n = 6
    t = np.arange(n) * 0.1
    odo = Odometry(
        t=t,
        x=8.0 * t,
        y=np.zeros(n),
        yaw=np.zeros(n),
        v=np.full(n, 8.0),
        a=np.zeros(n),
        s=8.0 * t,
        segment_id=np.zeros(n, dtype=np.int64),
        situation=np.full(n, 4, dtype=np.int64),
    )
    with tempfile.TemporaryDirectory() as d:
        return odo.to_csv(Path(d) / "good.csv").read_bytes()


GOOD_CSV = _good_csv()
GOOD_JSON = (Path(__file__).parents[2] / "data" / "straight.json").read_bytes()


def _mutated(seed: bytes) -> st.SearchStrategy[bytes]:
    """``seed`` with byte edits: replace, insert, delete, duplicate a span, or random bytes."""

    def edit(ops: list[tuple[int, int, int, bytes]]) -> bytes:
        out = bytearray(seed)
        for kind, pos, length, extra in ops:
            p = pos % (len(out) + 1)
            if kind == 0 and out:
                out[p % len(out)] = extra[0] if extra else 0
            elif kind == 1:
                out[p:p] = extra
            elif kind == 2:
                del out[p : p + length]
            else:
                out[p:p] = out[p : p + length] * 3
        return bytes(out)

    op = st.tuples(
        st.integers(0, 3), st.integers(0, 1 << 16), st.integers(0, 64), st.binary(max_size=12)
    )
    return st.one_of(st.lists(op, min_size=1, max_size=8).map(edit), st.binary(max_size=512))


def _refused_or_loaded(read, data: bytes, suffix: str) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"fuzz{suffix}"
        path.write_bytes(data)
        try:
            read(path)
        except ValueError as err:
            assert str(path) in str(err) or path.name in str(err), f"{err!r} names no file"


@FUZZ
@given(_mutated(GOOD_CSV))
def test_the_odometry_reader_loads_or_refuses_naming_the_file(data: bytes) -> None:
    _refused_or_loaded(Odometry.from_csv, data, ".csv")


@FUZZ
@given(_mutated(GOOD_JSON))
def test_the_json_reader_loads_or_refuses_naming_the_file(data: bytes) -> None:
    _refused_or_loaded(read_json, data, ".json")
