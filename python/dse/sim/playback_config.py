"""What a buffer build plays back with (``PlaybackConfig``: the policy set, the demonstrations,
the predictor), and how older manifests read it. Split from :mod:`dse.sim.playback`, which
re-exports every name."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from dse import _core

__all__ = ["DEMONSTRATIONS", "PLAYBACK_ADDED_FIELDS", "PREDICTORS", "PlaybackConfig"]

PREDICTORS = {
    "constant_velocity": _core.PredictionMode.CONSTANT_VELOCITY,
    "oracle": _core.PredictionMode.ORACLE,
    "constant_acceleration": _core.PredictionMode.CONSTANT_ACCELERATION,
}
_VEHICLE_DEFAULTS = _core.VehicleParams()
_TREE_DEFAULTS = _core.PolicyTreeParams()
#: PlaybackConfig fields added after buffer schema 1 was first written, with the value that
#: older buffers were built with (their manifests lack the field; resuming them still works).
PLAYBACK_ADDED_FIELDS: dict[str, Any] = {
    "predictor": "constant_velocity",
    "demonstrations": "projected",
    "demonstration_beta": 1.0,
    "demonstration_seed": 0,
    "sample_jerk_mps3": 2.0,
    "accel_concentration": 2.0,
}
#: How a cycle's demonstration index is chosen (``PlaybackConfig.demonstrations``):
#: "projected": the recorded 5 s future projected into the set (the closest valid policy; the
#: only choice for human drives); "optimal": the expert planner's own choice from the set, the
#: argmax of ``-theta*(situation) . f`` over the valid policies; "boltzmann": a seeded draw from
#: ``p(pi | theta*) ∝ exp(beta * -theta* . f)``, the max-ent model's own assumption.
DEMONSTRATIONS = ("projected", "optimal", "boltzmann")


@dataclass(frozen=True)
class PlaybackConfig:
    """Parameters of a buffer build (all of them land in the buffer's manifest)."""

    policies: int = 4096  # a power of two
    horizon_s: float = 5.0
    dt_s: float = 0.1
    seed: int = 0
    cycle_stride: int = 1  # plan at every k-th odometry sample (10 Hz odometry: 1 = 10 Hz)
    filter_distance_m: float = 1.0  # demonstrations farther than this from every policy are flagged
    min_future_s: float = 5.0  # a cycle needs this much recorded future
    weight_lon: float = 1.0
    weight_lat: float = 1.0
    weight_yaw: float = 1.0
    #: Future of the other road users (PREDICTORS): "constant_velocity" (default),
    #: "constant_acceleration" (the acceleration of each user's recorded past second, Theil-Sen,
    #: extrapolated; a braking user stops) or "oracle" (the recorded future).
    predictor: str = "constant_velocity"
    #: One of DEMONSTRATIONS. "optimal" / "boltzmann" need an expert drive (its hidden theta*
    #: lands in the manifest under "expert"): the demonstration is then the expert's choice from
    #: the very set it is stored with, not a projection of its replanned future.
    demonstrations: str = "projected"
    demonstration_beta: float = 1.0  #: "boltzmann": inverse temperature on raw -theta* . f
    demonstration_seed: int = 0  #: "boltzmann": seed of the draws (one stream per cycle)
    #: The policy set's acceleration sampling (the planner's VehicleParams.sample_jerk_mps3 and
    #: PolicyTreeParams.accel_concentration; their C++ defaults here): each control point's
    #: acceleration spans +- sample_jerk * segment around its parent's, spaced |u|^c. The set a
    #: buffer is built with is the set its models drive with (the closed loops read it here).
    sample_jerk_mps3: float = _VEHICLE_DEFAULTS.sample_jerk_mps3
    accel_concentration: float = _TREE_DEFAULTS.accel_concentration

    def __post_init__(self) -> None:
        if self.demonstrations not in DEMONSTRATIONS:
            raise ValueError(
                f"PlaybackConfig.demonstrations must be one of {list(DEMONSTRATIONS)}, "
                f"got {self.demonstrations!r}"
            )
        beta = self.demonstration_beta
        if not (isinstance(beta, (int, float)) and math.isfinite(beta) and beta > 0):
            raise ValueError(f"PlaybackConfig.demonstration_beta must be positive, got {beta!r}")
        if self.predictor not in PREDICTORS:
            raise ValueError(
                f"PlaybackConfig.predictor must be one of {sorted(PREDICTORS)}, "
                f"got {self.predictor!r}"
            )
        if self.policies < 16 or self.policies & (self.policies - 1):
            raise ValueError(
                f"PlaybackConfig.policies must be a power of two >= 16, got {self.policies}"
            )
        jerk, max_jerk = self.sample_jerk_mps3, _VEHICLE_DEFAULTS.max_jerk_mps3
        if not (isinstance(jerk, (int, float)) and 0 < jerk <= max_jerk):
            raise ValueError(
                f"PlaybackConfig.sample_jerk_mps3 must be in (0, {max_jerk}] (the vehicle's "
                f"max_jerk_mps3), got {jerk!r}"
            )
        conc = self.accel_concentration
        if not (isinstance(conc, (int, float)) and math.isfinite(conc) and conc >= 1):
            raise ValueError(f"PlaybackConfig.accel_concentration must be >= 1, got {conc!r}")
        for name in ("horizon_s", "dt_s", "filter_distance_m", "min_future_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"PlaybackConfig.{name} must be positive, got {value!r}")
        if self.cycle_stride < 1:
            raise ValueError(f"PlaybackConfig.cycle_stride must be >= 1, got {self.cycle_stride}")
        if self.min_future_s > self.horizon_s + 1e-9:
            raise ValueError(
                f"PlaybackConfig.min_future_s must be <= horizon_s ({self.horizon_s}), "
                f"got {self.min_future_s}"
            )

    def planner_params(self, threads: int = 1, prefetch: bool = True) -> _core.PlannerParams:
        """The planner that samples this policy set, with ``threads`` threads. ``prefetch``
        False: no map prefetch thread (PlannerParams.prefetch_maps; the same results). A batch
        job whose workers already fill every core turns it off: the thread's guesses then take
        CPU from the other workers (a fifth to a third of a closed-loop drive's CPU time on
        NGSIM, benchmarks/closed_loop_cpu.py), and latency is nobody's concern there."""
        params = _core.PlannerParams()
        params.tree.branching = _core.PolicyTreeParams.branching_for(self.policies)
        params.tree.horizon_s = self.horizon_s
        params.tree.dt_s = self.dt_s
        params.tree.seed = self.seed
        params.tree.accel_concentration = self.accel_concentration
        params.vehicle.sample_jerk_mps3 = self.sample_jerk_mps3
        params.prediction = PREDICTORS[self.predictor]
        params.num_threads = threads
        params.prefetch_maps = prefetch
        return params

    def dse_plan_flags(self, prefetch: bool = True) -> list[str]:
        """The ``dse-plan`` options that sample this policy set (``prefetch``: as in
        :meth:`planner_params`)."""
        return [
            *([] if prefetch else ["--no-map-prefetch"]),
            "--policies",
            str(self.policies),
            "--horizon",
            repr(self.horizon_s),
            "--dt",
            repr(self.dt_s),
            "--sample-jerk",
            repr(self.sample_jerk_mps3),
            "--accel-concentration",
            repr(self.accel_concentration),
            "--predictor",
            self.predictor,
        ]

    @classmethod
    def from_manifest(cls, manifest: dict[str, Any]) -> PlaybackConfig:
        """The configuration a buffer was built with (its manifest's ``"playback"``; fields a
        newer build added take the value older builds used, PLAYBACK_ADDED_FIELDS)."""
        fields = cls.__dataclass_fields__
        given = {**PLAYBACK_ADDED_FIELDS, **manifest["playback"]}
        return cls(**{k: v for k, v in given.items() if k in fields})

    def demonstration_params(self) -> _core.DemonstrationParams:
        p = _core.DemonstrationParams()
        p.weight_lon, p.weight_lat, p.weight_yaw = self.weight_lon, self.weight_lat, self.weight_yaw
        return p
