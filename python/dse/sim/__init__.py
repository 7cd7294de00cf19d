"""Layer 2, simulation: the procedural course generator, the human driver model, the expert
demonstrator and the playback of recorded drives into the buffer.

The generator's, the driver's and the playback's internals (:mod:`.course_geometry`,
:mod:`.course_lanes`, :mod:`.driver_route`, :mod:`.playback_checks`) are not re-exported.
"""

from dse.sim.course import (
    default_course,
    generate_course,
)
from dse.sim.course_params import (
    COORD_DECIMALS,
    CORNER_RADIUS_M,
    CURB_MARGIN_M,
    EXIT_LENGTH_M,
    MAX_ARC_STEP_RAD,
    MAX_STEP_M,
    PARKED_CAR_GAP_M,
    PARKING_STRIP_M,
    STOP_SETBACK_M,
    STUB_LENGTH_M,
    CourseParams,
)
from dse.sim.driver import (
    DriverStyle,
    HumanVehicle,
    drive,
)
from dse.sim.expert import (
    drive_expert,
    hidden_theta,
    theta_for,
    theta_star_from_manifest,
    theta_star_to_json,
)
from dse.sim.multi_playback import (
    DriveSource,
    SelectionConfig,
    build_multi_buffer,
    find_drive_sources,
)
from dse.sim.playback import (
    DEMONSTRATIONS,
    PLAYBACK_ADDED_FIELDS,
    PREDICTORS,
    SEGMENT_ID_STRIDE,
    SPLIT_TEST_EVERY,
    PlaybackConfig,
    Unit,
    build_buffer,
    code_version,
    drive_digest,
    expert_demonstration,
    plan_units,
    playback_manifest,
    run_jobs,
    run_unit,
    scenario_digest,
    segment_splits,
)

__all__ = [
    "COORD_DECIMALS",
    "CORNER_RADIUS_M",
    "CURB_MARGIN_M",
    "DEMONSTRATIONS",
    "EXIT_LENGTH_M",
    "MAX_ARC_STEP_RAD",
    "MAX_STEP_M",
    "PARKED_CAR_GAP_M",
    "PARKING_STRIP_M",
    "PLAYBACK_ADDED_FIELDS",
    "PREDICTORS",
    "SEGMENT_ID_STRIDE",
    "SPLIT_TEST_EVERY",
    "STOP_SETBACK_M",
    "STUB_LENGTH_M",
    "CourseParams",
    "DriveSource",
    "DriverStyle",
    "HumanVehicle",
    "PlaybackConfig",
    "SelectionConfig",
    "Unit",
    "build_buffer",
    "build_multi_buffer",
    "code_version",
    "default_course",
    "drive",
    "drive_digest",
    "drive_expert",
    "expert_demonstration",
    "find_drive_sources",
    "generate_course",
    "hidden_theta",
    "plan_units",
    "playback_manifest",
    "run_jobs",
    "run_unit",
    "scenario_digest",
    "segment_splits",
    "theta_for",
    "theta_star_from_manifest",
    "theta_star_to_json",
]
