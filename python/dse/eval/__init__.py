"""Layer 3, evaluation: open-loop scores of trained models on a buffer split, and closed-loop
driving of the exported models in C++ with its scores.
"""

from dse.eval.closed_loop import (
    CLOSED_LOOP_DIR,
    METRICS,
    TABLE_COLUMNS,
    ClosedLoopConfig,
    ClosedLoopError,
    Pictures,
    evaluate_closed_loop,
    human_drives,
    run_dse_plan,
    segment_scenario,
    table_rows,
)
from dse.eval.closed_loop_metrics import (
    Course,
    aggregate,
    drive_samples,
)
from dse.eval.open_loop import (
    EVAL_DIR,
    EvaluateConfig,
    ed_reduction,
    evaluate_baseline,
    evaluate_run,
    evaluate_scores,
    expert_metrics,
    load_evaluation,
    summarize,
)

__all__ = [
    "CLOSED_LOOP_DIR",
    "EVAL_DIR",
    "METRICS",
    "TABLE_COLUMNS",
    "ClosedLoopConfig",
    "ClosedLoopError",
    "Course",
    "EvaluateConfig",
    "Pictures",
    "aggregate",
    "drive_samples",
    "ed_reduction",
    "evaluate_baseline",
    "evaluate_closed_loop",
    "evaluate_run",
    "evaluate_scores",
    "expert_metrics",
    "human_drives",
    "load_evaluation",
    "run_dse_plan",
    "segment_scenario",
    "summarize",
    "table_rows",
]
