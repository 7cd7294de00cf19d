"""Layer 3, pictures: policy sets, buffered cycles, courses, evaluation curves and closed-loop
drives (also among recorded traffic, with GIF animations), as PNG and GIF files.
"""

from dse.viz.buffer_cycle import (
    plot_buffer_cycle,
    road_users_at,
)
from dse.viz.closed_loop import (
    XY,
    plot_closed_loop,
)
from dse.viz.course import (
    plot_course,
)
from dse.viz.evaluation import (
    NUM_BINS,
    PAPER_BIN_M,
    bin_edges,
    plot_ed_curves,
    plot_grouped_bars,
    plot_histograms,
    plot_segment_bars,
    plot_weights_per_cycle,
)
from dse.viz.policy_set import (
    plot_policy_set,
    plot_timing,
)
from dse.viz.style import (
    METHOD_COLORS,
    SITUATION_COLORS,
)
from dse.viz.traffic_loop import (
    VIEW_MARGIN_M,
    animate_traffic_drive,
    plot_traffic_drive,
    road_user_boxes_at,
)

__all__ = [
    "METHOD_COLORS",
    "NUM_BINS",
    "PAPER_BIN_M",
    "SITUATION_COLORS",
    "VIEW_MARGIN_M",
    "XY",
    "animate_traffic_drive",
    "bin_edges",
    "plot_buffer_cycle",
    "plot_closed_loop",
    "plot_course",
    "plot_ed_curves",
    "plot_grouped_bars",
    "plot_histograms",
    "plot_policy_set",
    "plot_segment_bars",
    "plot_timing",
    "plot_traffic_drive",
    "plot_weights_per_cycle",
    "road_user_boxes_at",
    "road_users_at",
]
