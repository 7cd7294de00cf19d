"""Layer 5, the commands: the ``dse`` CLI, ``dse demo`` and ``dse real`` (orchestration only)."""

from dse.apps.cli import (
    build_parser,
    main,
)
from dse.apps.closed_loop import (
    demo_closed_loop,
    main_closed_loop,
)
from dse.apps.demo import (
    DemoConfig,
    run_demo,
)
from dse.apps.real import (
    DEFAULT_DATA,
    DEFAULT_FOLDERS,
    RealConfig,
    config_from_args,
    run_real,
)

__all__ = [
    "DEFAULT_DATA",
    "DEFAULT_FOLDERS",
    "DemoConfig",
    "RealConfig",
    "build_parser",
    "config_from_args",
    "demo_closed_loop",
    "main",
    "main_closed_loop",
    "run_demo",
    "run_real",
]
