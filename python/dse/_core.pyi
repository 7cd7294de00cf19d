"""
dse._core: the C++ planner core (private; use the dse package)
"""

from __future__ import annotations

import typing

import numpy
import pybind11_stubgen.typing_ext

__all__: list[str] = [
    "FEATURE_DEFINITION_VERSION",
    "FEATURE_NAMES",
    "MAP_CHANNELS",
    "MAX_COORDINATE_M",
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
    "SituationParams",
    "SituationReward",
    "SituationRule",
    "StaticObject",
    "StopLine",
    "TrafficLight",
    "VehicleParams",
    "VehicleState",
    "box_meets_segment",
    "boxes_overlap",
    "cpu_supports",
    "default_theta",
    "drive_closed_loop",
    "drive_contacts",
    "end_circles",
    "integrate_step",
    "label_drive",
    "load_json_reward_model",
    "replay_online",
    "wrap_angle",
]
M = typing.TypeVar("M", bound=int)

class Boundary:
    """
    A road boundary (curb) polyline.
    """

    id: int
    points: Polyline
    def __init__(self, id: int, points: Polyline) -> None: ...

class ClosedLoopParams:
    """
    Closed-loop drive parameters.
    """

    cycle_s: float
    cycles: int
    start_time_s: float
    stop_before_end_m: float
    def __init__(self) -> None: ...
    def __repr__(self) -> str: ...
    @property
    def situation(self) -> SituationParams:
        """
        SituationParams of the online rule labelling each cycle
        """
    @situation.setter
    def situation(self, arg0: SituationParams) -> None: ...

class Demonstration:
    """
    Projects recorded drives into policy sets.
    """
    def __init__(self, params: DemonstrationParams = ...) -> None: ...
    def project(self, planner: Planner, zeta: typing.Any) -> DemonstrationResult:
        """
        Distances of the planner's last policy set to zeta: (M, 5) rows (t, x, y, yaw, v).
        """
    @property
    def params(self) -> DemonstrationParams: ...

class DemonstrationParams:
    """
    Weights of the distance d(zeta, pi) (README).
    """

    discount_per_s: float
    weight_lat: float
    weight_lon: float
    weight_yaw: float
    def __init__(self) -> None: ...
    def __repr__(self) -> str: ...
    def validate(self) -> None: ...

class DemonstrationResult:
    @property
    def covered_steps(self) -> int: ...
    @property
    def distance(self) -> numpy.ndarray[typing.Any, numpy.dtype[numpy.float32]]:
        """
        (P,) float32 d(zeta, pi), m (inf where not evaluated)
        """
    @property
    def index(self) -> int:
        """
        closest valid policy, -1 if none
        """
    @property
    def min_distance(self) -> float: ...

class FeatureMapParams:
    """
    Raster window parameters.
    """

    look_ahead_m: float
    recentre_distance_m: float
    resolution_m: float
    route_ahead_m: float
    route_behind_m: float
    size_m: float
    def __init__(self) -> None: ...
    def __repr__(self) -> str: ...
    def validate(self) -> None: ...

class FeatureMaps:
    """
    The planner's local rasters (read-only view for plots and checks).
    """
    def channel(self, name: str) -> numpy.ndarray[typing.Any, numpy.dtype[numpy.float32]]:
        """
        One channel as a (cells, cells) float32 copy; row i is y = origin_y + (i + 0.5) * res.
        """
    def sample(self, x: float, y: float) -> typing.Any:
        """
        Bilinear sample of all channels at (x, y) as (9,) float32, or None outside.
        """
    @property
    def build_ms(self) -> float:
        """
        last build's wall time, ms
        """
    @property
    def builds(self) -> int:
        """
        builds so far
        """
    @property
    def built(self) -> bool: ...
    @property
    def cells(self) -> int:
        """
        cells per side
        """
    @property
    def origin(self) -> tuple:
        """
        world (x, y) of the window's lower-left corner
        """
    @property
    def resolution_m(self) -> float: ...

class FeatureParams:
    """
    Constants of the 15 PI features (README).
    """

    curb_margin_m: float
    discount_per_s: float
    follow_decel_mps2: float
    follow_gap_m: float
    headway_s: float
    max_route_offset_m: float
    overshoot_deadband_m: float
    progress_fraction: float
    proximity_sigma_m: float
    ref_accel_mps2: float
    ref_decel_mps2: float
    ref_lat_accel_mps2: float
    space_min_m: float
    stop_sigma_m: float
    stop_standoff_m: float
    def __init__(self) -> None: ...
    def __repr__(self) -> str: ...
    def validate(self) -> None: ...

class FrenetPoint:
    """
    Projection of a point onto a polyline.
    """
    def __repr__(self) -> str: ...
    @property
    def d(self) -> float:
        """
        signed lateral offset, m (left positive)
        """
    @property
    def s(self) -> float:
        """
        arc length of the foot point, m
        """
    @property
    def segment(self) -> int:
        """
        segment index of the foot point
        """
    @property
    def yaw(self) -> float:
        """
        heading of the polyline there, rad
        """

class InvalidReason:
    """
    Bits of invalid_reason.

    Members:

      VALID

      CURB_CONTACT

      OBJECT_CONTACT

      RED_LIGHT

      LAT_ACCEL_LIMIT

      OFF_MAP

      NOT_EVALUATED

      ROAD_USER_CONTACT
    """

    CURB_CONTACT: typing.ClassVar[InvalidReason]  # value = <InvalidReason.CURB_CONTACT: 1>
    LAT_ACCEL_LIMIT: typing.ClassVar[InvalidReason]  # value = <InvalidReason.LAT_ACCEL_LIMIT: 8>
    NOT_EVALUATED: typing.ClassVar[InvalidReason]  # value = <InvalidReason.NOT_EVALUATED: 32>
    OBJECT_CONTACT: typing.ClassVar[InvalidReason]  # value = <InvalidReason.OBJECT_CONTACT: 2>
    OFF_MAP: typing.ClassVar[InvalidReason]  # value = <InvalidReason.OFF_MAP: 16>
    RED_LIGHT: typing.ClassVar[InvalidReason]  # value = <InvalidReason.RED_LIGHT: 4>
    ROAD_USER_CONTACT: typing.ClassVar[
        InvalidReason
    ]  # value = <InvalidReason.ROAD_USER_CONTACT: 64>
    VALID: typing.ClassVar[InvalidReason]  # value = <InvalidReason.VALID: 0>
    __members__: typing.ClassVar[
        dict[str, InvalidReason]
    ]  # value = {'VALID': <InvalidReason.VALID: 0>, 'CURB_CONTACT': <InvalidReason.CURB_CONTACT: 1>, 'OBJECT_CONTACT': <InvalidReason.OBJECT_CONTACT: 2>, 'RED_LIGHT': <InvalidReason.RED_LIGHT: 4>, 'LAT_ACCEL_LIMIT': <InvalidReason.LAT_ACCEL_LIMIT: 8>, 'OFF_MAP': <InvalidReason.OFF_MAP: 16>, 'NOT_EVALUATED': <InvalidReason.NOT_EVALUATED: 32>, 'ROAD_USER_CONTACT': <InvalidReason.ROAD_USER_CONTACT: 64>}
    def __and__(self, other: typing.Any) -> typing.Any: ...
    def __eq__(self, other: typing.Any) -> bool: ...
    def __ge__(self, other: typing.Any) -> bool: ...
    def __getstate__(self) -> int: ...
    def __gt__(self, other: typing.Any) -> bool: ...
    def __hash__(self) -> int: ...
    def __index__(self) -> int: ...
    def __init__(self, value: int) -> None: ...
    def __int__(self) -> int: ...
    def __invert__(self) -> typing.Any: ...
    def __le__(self, other: typing.Any) -> bool: ...
    def __lt__(self, other: typing.Any) -> bool: ...
    def __ne__(self, other: typing.Any) -> bool: ...
    def __or__(self, other: typing.Any) -> typing.Any: ...
    def __rand__(self, other: typing.Any) -> typing.Any: ...
    def __repr__(self) -> str: ...
    def __ror__(self, other: typing.Any) -> typing.Any: ...
    def __rxor__(self, other: typing.Any) -> typing.Any: ...
    def __setstate__(self, state: int) -> None: ...
    def __str__(self) -> str: ...
    def __xor__(self, other: typing.Any) -> typing.Any: ...
    @property
    def name(self) -> str: ...
    @property
    def value(self) -> int: ...

class Lane:
    """
    A directed lane: centreline, width, speed limit, links.
    """

    centerline: Polyline
    id: int
    left: int | None
    right: int | None
    speed_limit_mps: float
    successors: list[int]
    width_m: float
    def __init__(
        self,
        id: int,
        centerline: Polyline,
        width_m: float = 3.5,
        speed_limit_mps: float = 13.89,
        successors: list[int] = [],
        left: int | None = None,
        right: int | None = None,
    ) -> None: ...
    def __repr__(self) -> str: ...

class LightState:
    """
    Members:

      GREEN

      YELLOW

      RED
    """

    GREEN: typing.ClassVar[LightState]  # value = <LightState.GREEN: 0>
    RED: typing.ClassVar[LightState]  # value = <LightState.RED: 2>
    YELLOW: typing.ClassVar[LightState]  # value = <LightState.YELLOW: 1>
    __members__: typing.ClassVar[
        dict[str, LightState]
    ]  # value = {'GREEN': <LightState.GREEN: 0>, 'YELLOW': <LightState.YELLOW: 1>, 'RED': <LightState.RED: 2>}
    def __eq__(self, other: typing.Any) -> bool: ...
    def __getstate__(self) -> int: ...
    def __hash__(self) -> int: ...
    def __index__(self) -> int: ...
    def __init__(self, value: int) -> None: ...
    def __int__(self) -> int: ...
    def __ne__(self, other: typing.Any) -> bool: ...
    def __repr__(self) -> str: ...
    def __setstate__(self, state: int) -> None: ...
    def __str__(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def value(self) -> int: ...

class LinearReward(RewardModel):
    """
    PIIRL: one theta for every cycle.
    """

class MixtureReward(RewardModel):
    """
    PILIRL: theta = sum_c beta_c theta_c with beta from the previous cycle's optimal policy.
    """
    @property
    def beta(self) -> numpy.ndarray[tuple[M, typing.Literal[1]], numpy.dtype[numpy.float64]]:
        """
        the current cluster mixture (N,) (a copy)
        """

class OnlineReward:
    """
    A reward model in the real-time loop: start / next never raise; a failed inference keeps the last good theta (the fallback before the first), is counted and its message kept.
    """
    def __init__(self, path: str, fallback: typing.Any = None) -> None:
        """
        Loads the JSON model at path (load_json_reward_model); fallback: (15,) finite weights until the first good inference (default: default_theta()).
        """
    def __repr__(self) -> str: ...
    def next(
        self, set: PolicySet, next: RewardContext
    ) -> numpy.ndarray[tuple[M, typing.Literal[1]], numpy.dtype[numpy.float64]]:
        """
        The next cycle's theta (15,) from the set just planned; never raises.
        """
    def start(
        self, first: RewardContext
    ) -> numpy.ndarray[tuple[M, typing.Literal[1]], numpy.dtype[numpy.float64]]:
        """
        Resets the model; returns the first cycle's theta (15,).
        """
    @property
    def failures(self) -> int: ...
    @property
    def inference_ms(self) -> float:
        """
        wall time of the last next(), ms
        """
    @property
    def inferences(self) -> int: ...
    @property
    def last_error(self) -> str: ...
    @property
    def model(self) -> RewardModel:
        """
        the wrapped model
        """
    @property
    def status(self) -> RewardStatus: ...
    @property
    def theta(self) -> numpy.ndarray[tuple[M, typing.Literal[1]], numpy.dtype[numpy.float64]]:
        """
        the current theta (15,) (a copy)
        """

class PlanStatus:
    """
    Members:

      OK

      NO_VALID_POLICY

      DEADLINE

      INVALID_INPUT

      OFF_MAP
    """

    DEADLINE: typing.ClassVar[PlanStatus]  # value = <PlanStatus.DEADLINE: 2>
    INVALID_INPUT: typing.ClassVar[PlanStatus]  # value = <PlanStatus.INVALID_INPUT: 3>
    NO_VALID_POLICY: typing.ClassVar[PlanStatus]  # value = <PlanStatus.NO_VALID_POLICY: 1>
    OFF_MAP: typing.ClassVar[PlanStatus]  # value = <PlanStatus.OFF_MAP: 4>
    OK: typing.ClassVar[PlanStatus]  # value = <PlanStatus.OK: 0>
    __members__: typing.ClassVar[
        dict[str, PlanStatus]
    ]  # value = {'OK': <PlanStatus.OK: 0>, 'NO_VALID_POLICY': <PlanStatus.NO_VALID_POLICY: 1>, 'DEADLINE': <PlanStatus.DEADLINE: 2>, 'INVALID_INPUT': <PlanStatus.INVALID_INPUT: 3>, 'OFF_MAP': <PlanStatus.OFF_MAP: 4>}
    def __eq__(self, other: typing.Any) -> bool: ...
    def __getstate__(self) -> int: ...
    def __hash__(self) -> int: ...
    def __index__(self) -> int: ...
    def __init__(self, value: int) -> None: ...
    def __int__(self) -> int: ...
    def __ne__(self, other: typing.Any) -> bool: ...
    def __repr__(self) -> str: ...
    def __setstate__(self, state: int) -> None: ...
    def __str__(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def value(self) -> int: ...

class PlanTiming:
    """
    Wall time of a cycle's parts, ms.
    """
    def __repr__(self) -> str: ...
    @property
    def map_ms(self) -> float: ...
    @property
    def rollout_ms(self) -> float: ...
    @property
    def select_ms(self) -> float: ...
    @property
    def total_ms(self) -> float: ...

class Planner:
    """
    The sampling MPC planner.
    """
    def __init__(self, scenario: Scenario, params: PlannerParams = ...) -> None: ...
    def feature_maps(self) -> FeatureMaps:
        """
        The planner's rasters; the returned view is kept valid by the planner (reference_internal keeps the planner alive) and changes when it replans.
        """
    def plan(self, state: typing.Any, theta: typing.Any, time_s: float = 0.0) -> PolicySet:
        """
        Plans one cycle. state: VehicleState or (4,)/(6,) array; theta: (15,) >= 0. Raises ValueError for NaN/inf/negative input or a state off the map; other outcomes are in PolicySet.status.
        """
    def policy_states(
        self, indices: list[int] | None = None
    ) -> numpy.ndarray[typing.Any, numpy.dtype[numpy.float32]]:
        """
        States (K, N + 1, 6) (x, y, yaw, v, a, steer) of the last cycle's policies `indices` (default: all). Row 0 is the root state.
        """
    def reset(self) -> None:
        """
        Drops the route hint and the map window.
        """
    def revalue(self, theta: typing.Any) -> PolicySet:
        """
        Re-values the last cycle's set under other weights.
        """
    def set_road_users(self, users: list[RoadUser]) -> None: ...
    def wait_for_prefetch(self) -> None:
        """
        Blocks until the map prefetch thread is idle; results never depend on it.
        """
    @property
    def num_policies(self) -> int: ...
    @property
    def num_steps(self) -> int: ...
    @property
    def params(self) -> PlannerParams: ...
    @property
    def prefetched_windows(self) -> int: ...
    @property
    def rollout_kernel(self) -> RolloutKernel:
        """
        the kernel in use (PlannerParams.rollout, AUTO resolved)
        """
    @property
    def route(self) -> Route: ...

class PlannerParams:
    """
    All planner parameters.
    """

    features: FeatureParams
    maps: FeatureMapParams
    num_threads: int
    prediction: PredictionMode
    tree: PolicyTreeParams
    vehicle: VehicleParams
    def __init__(self) -> None: ...
    def __repr__(self) -> str: ...
    def validate(self) -> None: ...
    @property
    def cull_users(self) -> bool:
        """
        each rollout segment looks only at the road users it can come near (identical features; False: all of them, the reference)
        """
    @cull_users.setter
    def cull_users(self, arg0: bool) -> None: ...
    @property
    def deadline_ms(self) -> float:
        """
        0 = no deadline
        """
    @deadline_ms.setter
    def deadline_ms(self, arg0: float) -> None: ...
    @property
    def prefetch_maps(self) -> bool:
        """
        build the next feature-map window ahead, on a background thread
        """
    @prefetch_maps.setter
    def prefetch_maps(self, arg0: bool) -> None: ...
    @property
    def rollout(self) -> RolloutKernel:
        """
        the rollout kernel (RolloutKernel; AUTO: the widest this CPU runs)
        """
    @rollout.setter
    def rollout(self, arg0: RolloutKernel) -> None: ...

class PolicySet:
    """
    One planning cycle's policy set (P policies).
    """
    def __repr__(self) -> str: ...
    @property
    def actions(self) -> numpy.ndarray[typing.Any, numpy.dtype[numpy.float32]]:
        """
        (P, 8) float32 (steer_1, accel_1, ..., steer_4, accel_4), rad and m/s^2
        """
    @property
    def features(self) -> numpy.ndarray[typing.Any, numpy.dtype[numpy.float32]]:
        """
        (P, 15) float32 PI features
        """
    @property
    def invalid_reason(self) -> numpy.ndarray[typing.Any, numpy.dtype[numpy.uint8]]:
        """
        (P,) uint8 InvalidReason bit mask
        """
    @property
    def lateral_m(self) -> float: ...
    @property
    def map_prefetched(self) -> bool:
        """
        the new window was built ahead on the prefetch thread
        """
    @property
    def map_rebuilt(self) -> bool: ...
    @property
    def message(self) -> str: ...
    @property
    def num_evaluated(self) -> int: ...
    @property
    def num_policies(self) -> int: ...
    @property
    def num_valid(self) -> int: ...
    @property
    def optimal_index(self) -> int: ...
    @property
    def route_s_m(self) -> float: ...
    @property
    def state(self) -> VehicleState: ...
    @property
    def status(self) -> PlanStatus: ...
    @property
    def time_s(self) -> float: ...
    @property
    def timing(self) -> PlanTiming: ...
    @property
    def valid(self) -> typing.Any:
        """
        (P,) bool
        """
    @property
    def value(self) -> numpy.ndarray[typing.Any, numpy.dtype[numpy.float32]]:
        """
        (P,) float32 -theta . f (-inf where not evaluated)
        """

class PolicyTreeParams:
    """
    Policy tree: branching per level, horizon, step, seed.
    """

    accel_concentration: float
    dt_s: float
    horizon_s: float
    jitter: bool
    seed: int
    steer_concentration: float
    @staticmethod
    def branching_for(
        policies: int,
    ) -> typing.Annotated[list[int], pybind11_stubgen.typing_ext.FixedSize(4)]:
        """
        A branching whose product is `policies` (a power of two, 16 .. 2^20).
        """
    def __init__(self) -> None: ...
    def __repr__(self) -> str: ...
    def validate(self) -> None: ...
    @property
    def branching(self) -> typing.Annotated[list[int], pybind11_stubgen.typing_ext.FixedSize(4)]:
        """
        children per node at each of the 4 levels; P = product
        """
    @branching.setter
    def branching(
        self, arg0: typing.Annotated[list[int], pybind11_stubgen.typing_ext.FixedSize(4)]
    ) -> None: ...
    @property
    def num_policies(self) -> int: ...
    @property
    def num_steps(self) -> int: ...

class Polyline:
    """
    A planar polyline with arc length and Frenet projection.
    """
    def __init__(self, points: typing.Any) -> None:
        """
        points: (N, 2) array, N >= 2, consecutive points distinct.
        """
    def heading_at(self, s: float) -> float:
        """
        Heading at arc length s, rad.
        """
    def point_at(
        self, s: float
    ) -> numpy.ndarray[tuple[typing.Literal[2], typing.Literal[1]], numpy.dtype[numpy.float64]]:
        """
        Point at arc length s (clamped).
        """
    def project(
        self,
        point: numpy.ndarray[
            tuple[typing.Literal[2], typing.Literal[1]], numpy.dtype[numpy.float64]
        ],
    ) -> FrenetPoint:
        """
        Closest point on the polyline to point (x, y).
        """
    def project_many(
        self, points: typing.Any
    ) -> numpy.ndarray[tuple[M, typing.Literal[3]], numpy.dtype[numpy.float64]]:
        """
        Projects (M, 2) points; returns (M, 3) rows (s, d, yaw).
        """
    @property
    def length(self) -> float:
        """
        total arc length, m
        """
    @property
    def points(self) -> numpy.ndarray[tuple[M, typing.Literal[2]], numpy.dtype[numpy.float64]]:
        """
        (N, 2) float64 points
        """

class PredictionMode:
    """
    Members:

      CONSTANT_VELOCITY

      ORACLE

      CONSTANT_ACCELERATION
    """

    CONSTANT_ACCELERATION: typing.ClassVar[
        PredictionMode
    ]  # value = <PredictionMode.CONSTANT_ACCELERATION: 2>
    CONSTANT_VELOCITY: typing.ClassVar[
        PredictionMode
    ]  # value = <PredictionMode.CONSTANT_VELOCITY: 0>
    ORACLE: typing.ClassVar[PredictionMode]  # value = <PredictionMode.ORACLE: 1>
    __members__: typing.ClassVar[
        dict[str, PredictionMode]
    ]  # value = {'CONSTANT_VELOCITY': <PredictionMode.CONSTANT_VELOCITY: 0>, 'ORACLE': <PredictionMode.ORACLE: 1>, 'CONSTANT_ACCELERATION': <PredictionMode.CONSTANT_ACCELERATION: 2>}
    def __eq__(self, other: typing.Any) -> bool: ...
    def __getstate__(self) -> int: ...
    def __hash__(self) -> int: ...
    def __index__(self) -> int: ...
    def __init__(self, value: int) -> None: ...
    def __int__(self) -> int: ...
    def __ne__(self, other: typing.Any) -> bool: ...
    def __repr__(self) -> str: ...
    def __setstate__(self, state: int) -> None: ...
    def __str__(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def value(self) -> int: ...

class RewardContext:
    """
    What a model may use about the cycle it gives weights for.
    """
    def __init__(self, situation: int = 1) -> None: ...
    def __repr__(self) -> str: ...
    @property
    def situation(self) -> int:
        """
        the situation label at the cycle's route position (1..4)
        """
    @situation.setter
    def situation(self, arg0: int) -> None: ...

class RewardModel:
    """
    A reward model: the weights theta for the next planning cycle from the cycle just planned. Not thread-safe.
    """
    def bootstraps(self) -> bool:
        """
        True if the first cycle is re-valued with the weights inferred from its own set.
        """
    def check_planner(self, num_policies: int) -> None:
        """
        Raises ValueError if the model cannot run with a planner of num_policies.
        """
    def infer(
        self, set: PolicySet, next: RewardContext
    ) -> numpy.ndarray[tuple[M, typing.Literal[1]], numpy.dtype[numpy.float64]]:
        """
        Weights (15,) for the next cycle from the set just planned (its optimal_index is the policy chosen). Raises on failure; unchecked (OnlineReward validates).
        """
    def initial_theta(
        self, first: RewardContext
    ) -> numpy.ndarray[tuple[M, typing.Literal[1]], numpy.dtype[numpy.float64]]:
        """
        Weights (15,) for the first cycle of a drive, before any policy set.
        """
    def reset(self) -> None:
        """
        Clears the online state (a new drive).
        """
    @property
    def info(self) -> RewardModelInfo:
        """
        the file's metadata (a copy)
        """

class RewardModelInfo:
    """
    What a model file says about itself (docs/reward-models.md).
    """
    def __repr__(self) -> str: ...
    @property
    def architecture(self) -> str:
        """
        encoder: "conv" or "set"
        """
    @property
    def dse_version(self) -> str: ...
    @property
    def history(self) -> int:
        """
        encoder: h
        """
    @property
    def method(self) -> str:
        """
        the training method, e.g. "pilirl"
        """
    @property
    def model(self) -> str:
        """
        "linear", "situation", "mixture" or "encoder"
        """
    @property
    def path(self) -> str: ...
    @property
    def run_id(self) -> str: ...
    @property
    def subset(self) -> int:
        """
        encoder: K
        """
    @property
    def trained_accel_concentration(self) -> float:
        """
        the training buffer's accel_concentration (0: unknown)
        """
    @property
    def trained_policies(self) -> int:
        """
        policies per cycle of the training buffer (0: unknown)
        """
    @property
    def trained_sample_jerk_mps3(self) -> float:
        """
        the training buffer's sample_jerk_mps3 (0: unknown)
        """
    @property
    def trained_scenarios(self) -> list[str]: ...

class RewardStatus:
    """
    Where a cycle's weights came from.

    Members:

      OK : the model's weights

      FALLBACK : the model failed: the last good weights (or the fallback)
    """

    FALLBACK: typing.ClassVar[RewardStatus]  # value = <RewardStatus.FALLBACK: 1>
    OK: typing.ClassVar[RewardStatus]  # value = <RewardStatus.OK: 0>
    __members__: typing.ClassVar[
        dict[str, RewardStatus]
    ]  # value = {'OK': <RewardStatus.OK: 0>, 'FALLBACK': <RewardStatus.FALLBACK: 1>}
    def __eq__(self, other: typing.Any) -> bool: ...
    def __getstate__(self) -> int: ...
    def __hash__(self) -> int: ...
    def __index__(self) -> int: ...
    def __init__(self, value: int) -> None: ...
    def __int__(self) -> int: ...
    def __ne__(self, other: typing.Any) -> bool: ...
    def __repr__(self) -> str: ...
    def __setstate__(self, state: int) -> None: ...
    def __str__(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def value(self) -> int: ...

class RoadModel:
    """
    Lanes, boundaries, stop lines and static objects.
    """
    def __init__(
        self,
        lanes: list[Lane],
        boundaries: list[Boundary] = [],
        stop_lines: list[StopLine] = [],
        objects: list[StaticObject] = [],
    ) -> None: ...
    def has_lane(self, id: int) -> bool: ...
    def lane(self, id: int) -> Lane:
        """
        The lane with this id (IndexError if none).
        """
    def nearest_lane(
        self,
        point: numpy.ndarray[
            tuple[typing.Literal[2], typing.Literal[1]], numpy.dtype[numpy.float64]
        ],
    ) -> tuple:
        """
        (lane id, FrenetPoint) of the lane whose centreline is nearest.
        """
    @property
    def boundaries(self) -> list[Boundary]: ...
    @property
    def lanes(self) -> list[Lane]: ...
    @property
    def objects(self) -> list[StaticObject]: ...
    @property
    def stop_lines(self) -> list[StopLine]: ...

class RoadUser:
    """
    Another road user: a box with a recorded trajectory.
    """
    def __init__(self, id: int, length_m: float, width_m: float, trajectory: typing.Any) -> None:
        """
        trajectory: (M, 5) rows (t, x, y, yaw, v), t strictly increasing.
        """
    def past_acceleration(self, t: float) -> float:
        """
        The acceleration at time t read from the recorded past only (Theil-Sen over the second before t, clamped): what the constant-acceleration predictor extrapolates.
        """
    @property
    def id(self) -> int: ...
    @property
    def length_m(self) -> float: ...
    @property
    def width_m(self) -> float: ...

class RolloutKernel:
    """
    How the policy tree is rolled out: SCALAR one policy at a time (the reference), SSE2 / AVX2 sibling policies vectorised, AUTO the widest this CPU runs. Every kernel gives the same policy set.

    Members:

      AUTO

      SCALAR

      SSE2

      AVX2
    """

    AUTO: typing.ClassVar[RolloutKernel]  # value = <RolloutKernel.AUTO: 0>
    AVX2: typing.ClassVar[RolloutKernel]  # value = <RolloutKernel.AVX2: 3>
    SCALAR: typing.ClassVar[RolloutKernel]  # value = <RolloutKernel.SCALAR: 1>
    SSE2: typing.ClassVar[RolloutKernel]  # value = <RolloutKernel.SSE2: 2>
    __members__: typing.ClassVar[
        dict[str, RolloutKernel]
    ]  # value = {'AUTO': <RolloutKernel.AUTO: 0>, 'SCALAR': <RolloutKernel.SCALAR: 1>, 'SSE2': <RolloutKernel.SSE2: 2>, 'AVX2': <RolloutKernel.AVX2: 3>}
    def __eq__(self, other: typing.Any) -> bool: ...
    def __getstate__(self) -> int: ...
    def __hash__(self) -> int: ...
    def __index__(self) -> int: ...
    def __init__(self, value: int) -> None: ...
    def __int__(self) -> int: ...
    def __ne__(self, other: typing.Any) -> bool: ...
    def __repr__(self) -> str: ...
    def __setstate__(self, state: int) -> None: ...
    def __str__(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def value(self) -> int: ...

class Route:
    """
    The route lanes concatenated into one centreline.
    """
    def __init__(self, road: RoadModel, lane_ids: list[int]) -> None: ...
    def project(
        self,
        point: numpy.ndarray[
            tuple[typing.Literal[2], typing.Literal[1]], numpy.dtype[numpy.float64]
        ],
    ) -> FrenetPoint: ...
    def reference_speed(self, s: float) -> float:
        """
        Reference speed at arc length s, m/s (the planner's route has its profile computed)
        """
    def stop_line_s(self) -> list[float]:
        """
        Route arc length of each stop line on the route, sorted.
        """
    @property
    def centerline(self) -> Polyline: ...
    @property
    def lane_ids(self) -> list[int]: ...
    @property
    def lane_starts(self) -> list[float]: ...
    @property
    def length(self) -> float: ...

class Scenario:
    """
    Road model, route, initial ego state, road users, situation segments.
    """

    ego: VehicleState
    name: str
    road: RoadModel
    road_users: list[RoadUser]
    route_lanes: list[int]
    segments: list[Segment]
    @staticmethod
    def from_json(text: str) -> Scenario:
        """
        Parses scenario JSON (docs/scenario-format.md); ValueError naming the field.
        """
    @staticmethod
    def load(path: str) -> Scenario:
        """
        Reads a scenario JSON file.
        """
    def __init__(
        self,
        road: RoadModel,
        route: list[int],
        ego: VehicleState,
        road_users: list[RoadUser] = [],
        segments: list[Segment] = [],
        name: str = "",
    ) -> None: ...
    def __repr__(self) -> str: ...
    def route(self) -> Route:
        """
        The Route of route_lanes.
        """
    def to_json(self) -> str:
        """
        The scenario as JSON text (format version 1).
        """

class Segment:
    """
    A situation label over a route interval.
    """

    id: int
    s_end_m: float
    s_start_m: float
    situation: int
    def __init__(self, id: int, s_start_m: float, s_end_m: float, situation: int) -> None: ...

class SituationParams:
    """
    Parameters of the online situation rule (SI units; degrees named).
    """

    behind_m: float
    brake_decel_mps2: float
    min_reach_m: float
    queue_lateral_m: float
    queue_speed_mps: float
    reach_time_s: float
    restart_s: float
    stop_speed_mps: float
    turn_heading_deg: float
    turn_window_m: float
    def __init__(self) -> None: ...
    def __repr__(self) -> str: ...
    def validate(self) -> None:
        """
        Raises ValueError naming a bad field.
        """

class SituationReward(RewardModel):
    """
    Per-situation PIIRL: theta of the cycle's situation label 1..4.
    """

class SituationRule:
    """
    The online situation rule of one route: labels 1 turn, 2 stop/start + turn, 3 stop/start, 4 lane following from the map, the road users' state at the cycle's time and the ego's past only.
    """
    def __init__(self, route: Route, params: SituationParams = ...) -> None: ...
    def label(
        self,
        s_m: float,
        v_mps: float,
        t_s: float,
        since_standing_s: float = ...,
        users: list[RoadUser] = [],
    ) -> int:
        """
        The label 1..4 of one cycle; since_standing_s: time since the ego last stood (inf: never or unknown).
        """
    def queue_ahead(self, s_m: float, v_mps: float, t_s: float, users: list[RoadUser]) -> bool: ...
    def reach_m(self, v_mps: float) -> float: ...
    def stop_line_ahead(self, s_m: float, v_mps: float, t_s: float) -> bool: ...
    def turn_ahead(self, s_m: float, reach_m: float) -> bool: ...
    @property
    def params(self) -> SituationParams: ...

class StaticObject:
    """
    A static object as an oriented box.
    """

    id: int
    length_m: float
    width_m: float
    x: float
    y: float
    yaw: float
    def __init__(
        self,
        id: int,
        x: float,
        y: float,
        yaw: float = 0.0,
        length_m: float = 4.5,
        width_m: float = 1.8,
    ) -> None: ...
    def corners(
        self,
    ) -> list[
        numpy.ndarray[tuple[typing.Literal[2], typing.Literal[1]], numpy.dtype[numpy.float64]]
    ]:
        """
        The four corners, counter-clockwise.
        """

class StopLine:
    """
    A stop line across a lane at arc length s_m.
    """

    id: int
    lane: int
    light: TrafficLight | None
    s_m: float
    def __init__(
        self, id: int, lane: int, s_m: float, light: TrafficLight | None = None
    ) -> None: ...
    def state_at(self, time_s: float) -> LightState: ...

class TrafficLight:
    """
    Fixed-time light: green [0, green), yellow, then red, of t + offset.
    """

    cycle_s: float
    green_s: float
    offset_s: float
    yellow_s: float
    def __init__(
        self,
        cycle_s: float = 60.0,
        offset_s: float = 0.0,
        green_s: float = 30.0,
        yellow_s: float = 3.0,
    ) -> None: ...
    def state_at(self, time_s: float) -> LightState: ...

class VehicleParams:
    """
    Vehicle geometry and dynamic limits.
    """

    length_m: float
    max_accel_mps2: float
    max_jerk_mps3: float
    max_lat_accel_mps2: float
    max_steer_rad: float
    max_steer_rate_radps: float
    min_accel_mps2: float
    sample_jerk_mps3: float
    sample_lat_accel_mps2: float
    wheelbase_m: float
    width_m: float
    def __init__(self) -> None: ...
    def __repr__(self) -> str: ...
    def validate(self) -> None:
        """
        Raises ValueError naming a bad field.
        """

class VehicleState:
    """
    Ego state; reference point: rear axle. Units m, rad, m/s, m/s^2.
    """

    a: float
    steer: float
    v: float
    x: float
    y: float
    yaw: float
    def __init__(
        self,
        x: float = 0.0,
        y: float = 0.0,
        yaw: float = 0.0,
        v: float = 0.0,
        a: float = 0.0,
        steer: float = 0.0,
    ) -> None: ...
    def __repr__(self) -> str: ...
    def to_array(self) -> list[float]: ...

def box_meets_segment(box: typing.Any, p: typing.Any, q: typing.Any) -> bool:
    """
    True when the segment [p, q] meets the box (cx, cy, yaw, length, width).
    """

def boxes_overlap(a: typing.Any, b: typing.Any) -> bool:
    """
    True when two oriented boxes (cx, cy, yaw, length, width) overlap or touch (separating axes).
    """

def cpu_supports(kernel: RolloutKernel) -> bool:
    """
    True when this CPU can run the rollout kernel (AVX2 needs AVX2).
    """

def default_theta() -> typing.Annotated[list[float], pybind11_stubgen.typing_ext.FixedSize(15)]:
    """
    The hand-tuned baseline weights (15,) for raw features.
    """

@typing.overload
def drive_closed_loop(
    planner: Planner, start: typing.Any, reward: OnlineReward, params: ClosedLoopParams = ...
) -> dict:
    """
    Drives closed loop with a learned reward (OnlineReward): plans with theta_k, executes, infers theta_{k+1} from cycle k's set, as dse-plan --reward. The reward's counters (failures, last_error) are those of the drive. Returns a dict of per-cycle arrays (time_s, state (C, 6), status, optimal_index, value, num_valid, fallback_brake, route_s_m, lateral_m, total_ms, map_ms, theta (C, 15) the weights each cycle planned with, situation (the online label), segment_situation (the scenario segment's, 0: none; analysis only), reward_status (RewardStatus values), inference_ms).
    """

@typing.overload
def drive_closed_loop(
    planner: Planner, start: typing.Any, theta: typing.Any, params: ClosedLoopParams = ...
) -> dict:
    """
    Drives closed loop under fixed weights theta (15,); returns a dict of per-cycle arrays (time_s, state (C, 6), status, optimal_index, value, num_valid, fallback_brake, route_s_m, lateral_m, total_ms, map_ms, theta (C, 15) the weights each cycle planned with, situation (the online label), segment_situation (the scenario segment's, 0: none; analysis only), reward_status (RewardStatus values), inference_ms).
    """

def drive_contacts(
    scenario: Scenario,
    t: typing.Any,
    states: typing.Any,
    vehicle: VehicleParams,
    ttc_horizon_s: float = 3.0,
    stop_speed_mps: float = 0.05,
) -> dict:
    """
    Contacts of a drive (times t (T,), rear-axle states (T, 6)) with the scenario, the ego as its rectangle: curb (T,) meets a road boundary, object (T,) overlaps a static object, user_contacts (K, 2) [sample, road_users index] pairs of overlapping boxes (road users at their recorded state then), ttc_s (T,) the time to collision at constant velocity within ttc_horizon_s (inf: none; not while standing, nor for users behind the rear bumper).
    """

def end_circles(clearance: float, half_length: float, half_width: float) -> dict:
    """
    What a clearance at a box's centre leaves to check: {contact, clear, offset, radius} of the two end circles (the planner's curb / object contact check).
    """

def integrate_step(
    x: float,
    y: float,
    yaw: float,
    v: float,
    steer: float,
    accel: float,
    dt: float,
    wheelbase_m: float = 2.7,
) -> tuple:
    """
    One step of the kinematic single-track model with mid-step controls; returns (x, y, yaw, v, applied_accel).
    """

def label_drive(
    rule: SituationRule, t: typing.Any, s: typing.Any, v: typing.Any, users: list[RoadUser] = []
) -> numpy.ndarray[typing.Any, numpy.dtype[numpy.int32]]:
    """
    Online labels (n,) int of one recorded drive: t (s), route arc length s (m), speed v (m/s) per sample in time order; sample i reads samples 0..i and the users' last recorded state at t[i] only. Raises ValueError naming a bad sample.
    """

def load_json_reward_model(path: str) -> RewardModel:
    """
    Loads a JSON reward model ("linear", "situation" or "mixture") from path. Raises ValueError naming the file and the field; a TorchScript encoder is refused (this extension has no libtorch: drive it with dse-plan --reward or dse-infer).
    """

def replay_online(
    reward: OnlineReward,
    features: typing.Any,
    actions: typing.Any,
    valid: typing.Any,
    situation: typing.Any = None,
) -> dict:
    """
    The weights reward gives n consecutive recorded cycles of one drive, with the closed loop's online semantics (docs/reward-models.md; what dse-infer computes): starts the drive, picks each cycle's optimal policy under its weights as the planner does and infers the next cycle's weights from it. features: (n, P, 15) float32; actions: (n, P, 8) float32 or None (zeros); valid: (n, P) bool; situation: (n,) labels or None (all 1). Returns {theta (n, 15) float64, status (n,) RewardStatus values, optimal_index (n,) (-1: no valid policy)}. Raises ValueError for bad shapes, non-finite features of valid policies, or a P the model cannot run with.
    """

def wrap_angle(angle: float) -> float:
    """
    Wraps an angle to (-pi, pi].
    """

FEATURE_DEFINITION_VERSION: int = 2
FEATURE_NAMES: list = [
    "lon_acceleration",
    "lon_jerk",
    "lon_velocity",
    "lat_acceleration",
    "lat_jerk",
    "centerline",
    "direction",
    "proximity",
    "curbs",
    "lat_overshooting",
    "lane_change_delay",
    "state_class",
    "maneuver_space",
    "end_direction",
    "min_progress",
]
MAP_CHANNELS: list = [
    "lateral",
    "dir_cos",
    "dir_sin",
    "route_s",
    "curb",
    "object",
    "drivable",
    "speed_limit",
    "half_width",
]
MAX_COORDINATE_M: float = 100000.0
NUM_ACTIONS: int = 8
NUM_CONTROL_POINTS: int = 4
NUM_FEATURES: int = 15
REWARD_SCHEMA_VERSION: int = 1
SCENARIO_FORMAT_VERSION: int = 2
STATE_DIM: int = 6
THETA_MAX: float = 1e20
__version__: str = "0.1.0"
