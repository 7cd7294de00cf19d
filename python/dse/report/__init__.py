"""Layer 4, the Markdown report and its sections (synthetic course, real driving, closed loop)."""

from dse.report.closed_loop import (
    report_section,
)
from dse.report.real import (
    CREDITS,
    real_section,
    write_real_report,
)
from dse.report.synthetic import (
    PAPER_DISTANCE_ROWS,
    PAPER_ED_REDUCTION,
    PAPER_ED_ROWS,
    PAPER_TEST_CYCLES,
    ReportConfig,
    write_report,
)
from dse.report.tables import (
    distance_cell,
    reduction_cell,
    relative_pct,
    situation_mean,
)

__all__ = [
    "CREDITS",
    "PAPER_DISTANCE_ROWS",
    "PAPER_ED_REDUCTION",
    "PAPER_ED_ROWS",
    "PAPER_TEST_CYCLES",
    "ReportConfig",
    "distance_cell",
    "real_section",
    "reduction_cell",
    "relative_pct",
    "report_section",
    "situation_mean",
    "write_real_report",
    "write_report",
]
