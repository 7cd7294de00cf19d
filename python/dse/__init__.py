"""dse, the driving style encoder.

A C++ sampling MPC planner (bound as the private extension ``dse._core``) whose linear reward
``R = -theta . f`` over 15 path-integral features is learned from human driving by maximum-entropy
inverse reinforcement learning. This module is the typed facade: import from ``dse``, not from
``dse._core``.
"""

from __future__ import annotations

import pathlib

from dse._core import (
    FEATURE_DEFINITION_VERSION,
    FEATURE_NAMES,
    MAP_CHANNELS,
    NUM_ACTIONS,
    NUM_CONTROL_POINTS,
    NUM_FEATURES,
    REWARD_SCHEMA_VERSION,
    SCENARIO_FORMAT_VERSION,
    STATE_DIM,
    THETA_MAX,
    Boundary,
    ClosedLoopParams,
    Demonstration,
    DemonstrationParams,
    DemonstrationResult,
    FeatureMapParams,
    FeatureMaps,
    FeatureParams,
    FrenetPoint,
    InvalidReason,
    Lane,
    LightState,
    LinearReward,
    MixtureReward,
    OnlineReward,
    Planner,
    PlannerParams,
    PlanStatus,
    PlanTiming,
    PolicySet,
    PolicyTreeParams,
    Polyline,
    PredictionMode,
    RewardContext,
    RewardModel,
    RewardModelInfo,
    RewardStatus,
    RoadModel,
    RoadUser,
    RolloutKernel,
    Route,
    Scenario,
    Segment,
    SituationReward,
    StaticObject,
    StopLine,
    TrafficLight,
    VehicleParams,
    VehicleState,
    cpu_supports,
    default_theta,
    drive_closed_loop,
    integrate_step,
    load_json_reward_model,
    replay_online,
    wrap_angle,
)
from dse._core import __version__ as __version__


def cmake_dir() -> str:
    """The folder of dse's CMake package in this installation (``dseConfig.cmake``, target
    ``dse::core``): ``cmake -Ddse_DIR=$(python -c "import dse; print(dse.cmake_dir())")``.
    Raises FileNotFoundError when this installation has none (a source tree on PYTHONPATH)."""
    root = pathlib.Path(__file__).resolve().parent
    found = sorted(root.glob("lib*/cmake/dse/dseConfig.cmake"))
    if not found:
        raise FileNotFoundError(
            f"no dseConfig.cmake below {root}: this dse is not an installed wheel "
            "(cmake --install BUILD --component dse_dev --prefix P gives one under P)"
        )
    return str(found[0].parent)


__all__ = [
    "FEATURE_DEFINITION_VERSION",
    "FEATURE_NAMES",
    "MAP_CHANNELS",
    "NUM_ACTIONS",
    "NUM_CONTROL_POINTS",
    "NUM_FEATURES",
    "REWARD_SCHEMA_VERSION",
    "SCENARIO_FORMAT_VERSION",
    "STATE_DIM",
    "THETA_MAX",
    "Boundary",
    "ClosedLoopParams",
    "Demonstration",
    "DemonstrationParams",
    "DemonstrationResult",
    "FeatureMapParams",
    "FeatureMaps",
    "FeatureParams",
    "FrenetPoint",
    "InvalidReason",
    "Lane",
    "LightState",
    "LinearReward",
    "MixtureReward",
    "OnlineReward",
    "PlanStatus",
    "PlanTiming",
    "Planner",
    "PlannerParams",
    "PolicySet",
    "PolicyTreeParams",
    "Polyline",
    "PredictionMode",
    "RewardContext",
    "RewardModel",
    "RewardModelInfo",
    "RewardStatus",
    "RoadModel",
    "RoadUser",
    "RolloutKernel",
    "Route",
    "Scenario",
    "Segment",
    "SituationReward",
    "StaticObject",
    "StopLine",
    "TrafficLight",
    "VehicleParams",
    "VehicleState",
    "cmake_dir",
    "cpu_supports",
    "default_theta",
    "drive_closed_loop",
    "integrate_step",
    "load_json_reward_model",
    "replay_online",
    "wrap_angle",
]
