"""Layer 0, helpers every layer uses: run configuration (TOML, resolved config files), atomic
file writes, the JSON file reader, number formatting, numpy polyline geometry, where the
executables are, and where the parallel stages run their units of work (local processes or Ray).
"""

from dse.util.config import (
    load_config,
    to_jsonable,
    write_config,
)
from dse.util.executables import (
    dse_plan_executable,
)
from dse.util.fmt import (
    cell,
    fmt,
    pct,
)
from dse.util.io import (
    MAX_JSON_DEPTH,
    atomic_open,
    atomic_path,
    atomic_write_json,
    atomic_write_text,
    file_digest,
    parse_json_text,
    read_json,
    temporary_path,
)
from dse.util.polyline import (
    JOIN_TOLERANCE_M,
    arc_length,
    as_points,
    chain,
    curvature,
    headings,
    interpolate,
    project_many,
    project_window,
    wrap_angle,
)
from dse.util.workers import (
    EXECUTORS,
    Executor,
    TaskFailedError,
    spawn_pool,
)

__all__ = [
    "EXECUTORS",
    "JOIN_TOLERANCE_M",
    "MAX_JSON_DEPTH",
    "Executor",
    "TaskFailedError",
    "arc_length",
    "as_points",
    "atomic_open",
    "atomic_path",
    "atomic_write_json",
    "atomic_write_text",
    "cell",
    "chain",
    "curvature",
    "dse_plan_executable",
    "file_digest",
    "fmt",
    "headings",
    "interpolate",
    "load_config",
    "parse_json_text",
    "pct",
    "project_many",
    "project_window",
    "read_json",
    "spawn_pool",
    "temporary_path",
    "to_jsonable",
    "wrap_angle",
    "write_config",
]
