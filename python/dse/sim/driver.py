"""A human driver model that drives a scenario's route and records 10 Hz odometry.

The model is independent of the planner and of any reward (so learning from its drives is not
circular); it uses only the road geometry of the scenario:

* **lateral**: pure pursuit on the route centreline with a speed-dependent preview distance;
  the preview point is shifted towards the inside of curves (curve cutting);
* **longitudinal**: IDM-like. The free-road term ``a_max (1 - (v / v0)^4)`` drives to a desired
  speed ``v0`` that is the speed limit times a style factor, lowered by a lateral-acceleration
  comfort limit ``sqrt(a_lat / |kappa|)`` before and in curves and by the speed from which a stop
  ahead can still be made comfortably. A kinematic braking term ``-(v^2 - v_c^2) / (2 gap)``
  takes over once it exceeds a share of the comfortable deceleration. Stops: stop lines whose
  light is red, or yellow when the car can still stop (``max_decel_mps2``), otherwise it commits
  to go; parked cars only when they reach into the route lane; the end of the route;
* a **reaction delay** on both commands, then steering-rate and jerk limits;
* **noise**: Ornstein-Uhlenbeck processes on the steering angle and the acceleration;
* a kinematic single-track model (rear-axle reference point, the C++ core's convention) with
  the exact constant-curvature step, integrated at 50 Hz and recorded at ``1 / dt_s``.

All units SI: m, s, rad, m/s, m/s^2.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dse.data.odometry import FLOAT_COLUMNS, Odometry, validate_odometry
from dse.data.scenario import ScenarioDoc, validate_scenario
from dse.sim.driver_route import (
    BRAKE_SHARE,
    COAST_SHARE,
    CUT_RADIUS_M,
    LAT_PLAN_SHARE,
    SUBSTEPS,
    YELLOW_SHARE,
    DriverRoute,
    in_lane_obstacles,
    needed_decel,
)
from dse.sim.labels import segment_labels
from dse.util import polyline as pl

__all__ = [
    "DriverStyle",
    "HumanVehicle",
    "drive",
]


FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def _check_positive(owner: str, name: str, value: object, upper: float = math.inf) -> None:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or not 0.0 < value <= upper
    ):
        raise ValueError(f"{owner}: {name} must be in (0, {upper}], got {value!r}")


def _check_nonneg(owner: str, name: str, value: object, upper: float) -> None:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or not 0.0 <= value <= upper
    ):
        raise ValueError(f"{owner}: {name} must be in [0, {upper}], got {value!r}")


@dataclass(frozen=True)
class HumanVehicle:
    """Geometry and physical limits of the human's car (kinematic single-track model; the state's
    reference point is the rear axle, as in the C++ ``VehicleParams``)."""

    wheelbase_m: float = 2.7
    length_m: float = 4.5
    width_m: float = 1.8
    rear_overhang_m: float = 0.9  #: Rear axle to rear bumper.
    max_steer_rad: float = 0.6
    max_steer_rate_radps: float = 0.5
    min_accel_mps2: float = -6.0
    max_accel_mps2: float = 3.0

    def __post_init__(self) -> None:
        o = "HumanVehicle"
        _check_positive(o, "wheelbase_m", self.wheelbase_m, 10.0)
        _check_positive(o, "length_m", self.length_m, 20.0)
        _check_positive(o, "width_m", self.width_m, 5.0)
        _check_nonneg(o, "rear_overhang_m", self.rear_overhang_m, self.length_m - self.wheelbase_m)
        _check_positive(o, "max_steer_rad", self.max_steer_rad, 1.5)
        _check_positive(o, "max_steer_rate_radps", self.max_steer_rate_radps, 10.0)
        _check_positive(o, "max_accel_mps2", self.max_accel_mps2, 20.0)
        if (
            isinstance(self.min_accel_mps2, bool)
            or not isinstance(self.min_accel_mps2, (int, float))
            or not -20.0 <= self.min_accel_mps2 < 0.0
        ):
            raise ValueError(
                f"{o}: min_accel_mps2 must be in [-20, 0), got {self.min_accel_mps2!r}"
            )

    @property
    def front_offset_m(self) -> float:
        """Rear axle to front bumper (m)."""
        return self.length_m - self.rear_overhang_m


@dataclass(frozen=True)
class DriverStyle:
    """Parameters of one human driving style. Validated on construction (ValueError names the
    field and the bad value); use :meth:`calm` and :meth:`sporty` for the two built-in styles."""

    name: str = "calm"
    desired_speed_factor: float = 0.95  #: Desired speed / speed limit.
    max_accel_mps2: float = 1.3  #: IDM maximum acceleration (and the comfort limit).
    comfort_decel_mps2: float = 1.8  #: Planned deceleration for curves and stops.
    max_decel_mps2: float = 3.5  #: Hardest braking it accepts (yellow-light decision, limit).
    max_lat_accel_mps2: float = 1.8  #: Lateral-acceleration comfort limit.
    max_jerk_mps3: float = 2.0  #: |da/dt| limit.
    preview_time_s: float = 1.3  #: Pure-pursuit preview distance = max(min, time * v).
    min_preview_m: float = 5.0
    curve_cut_m: float = 0.15  #: Inward shift of the preview point in sharp curves.
    reaction_time_s: float = 0.6  #: Delay of the pedal commands (lights, stops, curves).
    steer_delay_s: float = 0.15  #: Delay of the steering command (lane keeping is faster).
    stop_gap_m: float = 2.0  #: Front bumper to stop line / obstacle / route end when stopped.
    steer_noise_rad: float = 0.0015  #: Stationary std of the OU steering noise.
    steer_noise_tau_s: float = 1.0  #: Correlation time of the steering noise.
    accel_noise_mps2: float = 0.08  #: Stationary std of the OU acceleration noise.
    accel_noise_tau_s: float = 2.0  #: Correlation time of the acceleration noise.

    def __post_init__(self) -> None:
        o = "DriverStyle"
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"{o}: name must be a non-empty string, got {self.name!r}")
        _check_positive(o, "desired_speed_factor", self.desired_speed_factor, 1.5)
        if self.desired_speed_factor < 0.3:
            value = self.desired_speed_factor
            raise ValueError(f"{o}: desired_speed_factor must be in [0.3, 1.5], got {value!r}")
        _check_positive(o, "max_accel_mps2", self.max_accel_mps2, 3.0)
        _check_positive(o, "comfort_decel_mps2", self.comfort_decel_mps2, 6.0)
        _check_positive(o, "max_decel_mps2", self.max_decel_mps2, 6.0)
        if self.max_decel_mps2 < self.comfort_decel_mps2:
            raise ValueError(
                f"{o}: max_decel_mps2 must be >= comfort_decel_mps2 "
                f"({self.comfort_decel_mps2!r}), got {self.max_decel_mps2!r}"
            )
        _check_positive(o, "max_lat_accel_mps2", self.max_lat_accel_mps2, 8.0)
        _check_positive(o, "max_jerk_mps3", self.max_jerk_mps3, 20.0)
        _check_positive(o, "preview_time_s", self.preview_time_s, 5.0)
        _check_positive(o, "min_preview_m", self.min_preview_m, 30.0)
        _check_nonneg(o, "curve_cut_m", self.curve_cut_m, 1.0)
        _check_nonneg(o, "reaction_time_s", self.reaction_time_s, 2.0)
        _check_nonneg(o, "steer_delay_s", self.steer_delay_s, 1.0)
        _check_nonneg(o, "stop_gap_m", self.stop_gap_m, 20.0)
        _check_nonneg(o, "steer_noise_rad", self.steer_noise_rad, 0.1)
        _check_positive(o, "steer_noise_tau_s", self.steer_noise_tau_s, 60.0)
        _check_nonneg(o, "accel_noise_mps2", self.accel_noise_mps2, 2.0)
        _check_positive(o, "accel_noise_tau_s", self.accel_noise_tau_s, 60.0)

    @classmethod
    def calm(cls) -> DriverStyle:
        """A calm driver: a little below the limit, gentle accelerations, long preview."""
        return cls()

    @classmethod
    def sporty(cls) -> DriverStyle:
        """A sporty driver: above the limit, firm accelerations, cuts curves, reacts faster."""
        return cls(
            name="sporty",
            desired_speed_factor=1.08,
            max_accel_mps2=2.3,
            comfort_decel_mps2=2.6,
            max_decel_mps2=4.5,
            max_lat_accel_mps2=3.0,
            max_jerk_mps3=3.5,
            preview_time_s=1.0,
            min_preview_m=4.0,
            curve_cut_m=0.4,
            reaction_time_s=0.4,
            steer_delay_s=0.1,
            stop_gap_m=1.0,
            steer_noise_rad=0.002,
            steer_noise_tau_s=0.8,
            accel_noise_mps2=0.15,
            accel_noise_tau_s=1.5,
        )


# --------------------------------------------------------------------------------------------
def _ou_step(x: float, dt: float, tau: float, sigma: float, rng: np.random.Generator) -> float:
    """Exact Ornstein-Uhlenbeck step with correlation time tau and stationary std sigma."""
    if sigma <= 0.0:
        return 0.0
    decay = math.exp(-dt / tau)
    return x * decay + sigma * math.sqrt(1.0 - decay * decay) * float(rng.standard_normal())


# --------------------------------------------------------------------------------------------
# The drive
# --------------------------------------------------------------------------------------------


class _HumanDriver:
    """The driver-vehicle loop: perception on the route, lateral and longitudinal commands,
    reaction delays, actuator limits and the kinematic single-track step. One instance per
    drive; `step` advances by one control step of `h` seconds."""

    def __init__(
        self,
        scenario: ScenarioDoc,
        route: DriverRoute,
        style: DriverStyle,
        vehicle: HumanVehicle,
        rng: np.random.Generator,
        h: float,
    ) -> None:
        st = style
        self.route, self.st, self.veh, self.rng, self.h = route, st, vehicle, rng, h
        self.front = vehicle.front_offset_m
        self.a_max = min(st.max_accel_mps2, vehicle.max_accel_mps2)
        self.a_min = max(-st.max_decel_mps2, vehicle.min_accel_mps2)
        self.b_on = BRAKE_SHARE * st.comfort_decel_mps2
        # Speed plan along the route: limit x factor, lateral comfort in curves.
        v_curve = np.minimum(
            st.desired_speed_factor * route.limit_grid,
            np.sqrt(LAT_PLAN_SHARE * st.max_lat_accel_mps2 / np.maximum(route.kappa_abs_max, 1e-6)),
        )
        self.v_curve2 = v_curve**2
        self.obstacles = in_lane_obstacles(scenario, route)
        self.end_target = route.length - self.front - st.stop_gap_m
        self.stop_lines = route.stop_lines
        self.lights = route.lights
        self.committed: set[int] = set()  # stop lines it decided to pass at yellow
        self.decided: set[int] = set()  # stop lines whose yellow it has decided on
        self.braking_for: set[tuple[str, int]] = set()  # stop targets it brakes for
        self.accel_delay_n = max(0, round(st.reaction_time_s / h))
        self.steer_delay_n = max(0, round(st.steer_delay_s / h))
        self.steer_queue: deque[float] = deque()
        self.accel_queue: deque[float] = deque()
        ego = scenario["ego"]
        self.x, self.y = float(ego["x"]), float(ego["y"])
        self.yaw, self.v = float(ego["yaw"]), float(ego["v"])
        self.steer, self.accel = 0.0, 0.0
        self.steer_noise, self.accel_noise = 0.0, 0.0
        self.s, _, self.idx = pl.project_window(
            route.points, route.s_cum, self.x, self.y, 0, len(route.points)
        )

    def locate(self) -> float:
        """Update and return the route arc length of the rear axle."""
        self.s, _, self.idx = self.route.project(self.x, self.y, self.idx)
        return self.s

    def steer_command(self) -> float:
        """Pure pursuit on a preview point shifted towards the inside of curves (rad)."""
        st, route = self.st, self.route
        s_now, x, y, yaw = self.s, self.x, self.y, self.yaw
        preview = max(st.min_preview_m, st.preview_time_s * self.v)
        s_t = s_now + preview
        px, py, ph = route.point_at(s_t)
        g0, g1 = route.grid_index(s_now), route.grid_index(s_t) + 1
        kappa_avg = route.mean_kappa(g0, min(g1, route.n_grid))
        cut = math.copysign(st.curve_cut_m * min(1.0, abs(kappa_avg) * CUT_RADIUS_M), kappa_avg)
        px, py = px - cut * math.sin(ph), py + cut * math.cos(ph)
        dx, dy = px - x, py - y
        lx = math.cos(yaw) * dx + math.sin(yaw) * dy
        ly = -math.sin(yaw) * dx + math.cos(yaw) * dy
        steer = math.atan(self.veh.wheelbase_m * 2.0 * ly / max(lx * lx + ly * ly, 1e-6))
        self.steer_noise = _ou_step(
            self.steer_noise, self.h, st.steer_noise_tau_s, st.steer_noise_rad, self.rng
        )
        return steer + self.steer_noise

    def _pipeline(self) -> tuple[float, float, float]:
        """(distance, speed, acceleration) when a command issued now takes effect: the driver
        knows what it has already commanded, so it runs the queued pedal commands through the
        jerk limit."""
        h = self.h
        max_da = self.st.max_jerk_mps3 * h
        d, v, a = 0.0, self.v, self.accel
        for cmd in self.accel_queue:
            step = cmd - a
            a += max_da if step > max_da else (-max_da if step < -max_da else step)
            v_next = v + a * h
            if v_next < 0.0:
                v_next = 0.0
            d += 0.5 * (v + v_next) * h
            v = v_next
        return d, v, a

    def _stop_targets(
        self, t: float, d_tau: float, v_pred: float, a_pred: float
    ) -> list[tuple[tuple[str, int], float]]:
        """Where the car must stand (rear-axle arc length): the next stop line when its light
        is red, or yellow and stopping is possible; the next in-lane obstacle; the route end."""
        st, s_now, front = self.st, self.s, self.front
        s_front = s_now + front
        targets: list[tuple[tuple[str, int], float]] = []
        for i_line, (s_line, _stop) in enumerate(self.stop_lines):
            if s_line <= s_front - 0.05 or i_line in self.committed:
                continue
            if s_line > s_now + 250.0:
                break
            light = self.lights[i_line]
            state = 0 if light is None else int(light.state_at(t))
            if state == 0:
                self.decided.discard(i_line)
                break
            if state == 1 and i_line not in self.decided:
                # First sight of yellow: stop if that is possible well within the hardest
                # braking it accepts (after its reaction and the brake ramp), else go on.
                self.decided.add(i_line)
                gap_line = s_line - st.stop_gap_m - s_front - d_tau
                b_yellow = needed_decel(gap_line, v_pred, a_pred, st.max_jerk_mps3)
                if b_yellow > YELLOW_SHARE * st.max_decel_mps2:
                    self.committed.add(i_line)
                    break
            targets.append((("line", i_line), s_line - st.stop_gap_m - front))
            break
        for i_obj, s_obj in enumerate(self.obstacles):
            if s_obj > s_front - 0.5:
                targets.append((("object", i_obj), s_obj - st.stop_gap_m - front))
                break
        targets.append((("end", 0), self.end_target))
        return targets

    def accel_command(self, t: float) -> float:
        """IDM-like longitudinal command (m/s^2) at time `t`, before delay and jerk limit.

        A new pedal command takes effect after the reaction time and a jerk-limited ramp, so
        every needed deceleration is computed from the state predicted for that moment."""
        st, route, v, s_now, b_on = self.st, self.route, self.v, self.s, self.b_on
        jerk = st.max_jerk_mps3
        d_tau, v_pred, a_pred = self._pipeline()
        d_pred = d_tau + v_pred * 0.5 * max(a_pred + b_on, 0.0) / jerk
        # Curves ahead: the desired speed is the highest from which every planned curve speed
        # ahead is still reached braking at b_on; the braking needed if faster than that.
        gi = route.grid_index(s_now)
        horizon = v * v / (2.0 * b_on) + d_pred + 10.0
        g_end = max(route.grid_index(s_now + horizon) + 1, gi + 2)
        ds = route.grid[gi:g_end] - s_now
        vc2 = self.v_curve2[gi:g_end]
        v0 = float(np.sqrt(np.min(vc2 + 2.0 * b_on * np.maximum(ds - d_pred, 0.0))))
        ds_brake = np.maximum(ds - d_pred, np.maximum(0.5 * ds, max(v * 0.5, 0.5)))
        b_curve = float(np.max((v_pred * v_pred - vc2) / (2.0 * ds_brake)))
        # Stops.
        targets = self._stop_targets(t, d_tau, v_pred, a_pred)
        self.braking_for &= {key for key, _ in targets}
        holding = False
        a_stop = math.inf
        for key, target in targets:
            gap = target - s_now
            if gap > 250.0:
                continue
            if gap <= 0.3:
                holding = v < 0.3
                a_stop = min(a_stop, -st.max_decel_mps2 if v > 0.5 else -st.comfort_decel_mps2)
                v0 = 0.0
                continue
            v0 = min(v0, math.sqrt(2.0 * b_on * max(gap - d_pred, 0.5 * gap)))
            # Deceleration needed from the state its command will meet, and the plain
            # kinematic one v^2 / (2 gap) it sees.
            b_comp = min(needed_decel(gap - d_tau, v_pred, a_pred, jerk), 1e3)
            b_plain = v * v / (2.0 * gap)
            if b_comp > b_on:
                self.braking_for.add(key)
            if key in self.braking_for:
                # Once braking for a stop it brakes down to it: compensating its lag while the
                # brake ramps up, then modulating on what it sees (smooth at the end).
                b_cmd = max(b_plain, b_comp) if self.accel > -b_plain else b_plain
                a_stop = min(a_stop, -b_cmd)
            elif b_comp > COAST_SHARE * b_on:  # foot off the throttle
                a_stop = min(a_stop, 0.0)
        a_free = self.a_max * (1.0 - (v_pred / v0) ** 4) if v0 > 0.05 else -st.comfort_decel_mps2
        if b_curve > b_on:
            a_curve = -b_curve
        elif b_curve > COAST_SHARE * b_on:
            a_curve = 0.0
        else:
            a_curve = math.inf
        a_des = min(a_free, a_stop, a_curve)
        self.accel_noise = _ou_step(
            self.accel_noise, self.h, st.accel_noise_tau_s, st.accel_noise_mps2, self.rng
        )
        if not holding and v0 > 0.5:
            a_des += self.accel_noise
        return min(max(a_des, self.a_min), self.a_max)

    def actuate(self, steer_des: float, accel_des: float) -> None:
        """Reaction delays, then the steering-rate and jerk limits."""
        veh, h = self.veh, self.h
        self.steer_queue.append(steer_des)
        q = self.steer_queue
        steer_cmd = q.popleft() if len(q) > self.steer_delay_n else q[0]
        self.accel_queue.append(accel_des)
        q = self.accel_queue
        accel_cmd = q.popleft() if len(q) > self.accel_delay_n else q[0]
        max_ds = veh.max_steer_rate_radps * h
        steer = self.steer + min(max(steer_cmd - self.steer, -max_ds), max_ds)
        self.steer = min(max(steer, -veh.max_steer_rad), veh.max_steer_rad)
        max_da = self.st.max_jerk_mps3 * h
        self.accel += min(max(accel_cmd - self.accel, -max_da), max_da)
        if self.v <= 0.0 and self.accel < 0.0:
            self.accel = 0.0  # standing on the brake decelerates nothing

    def integrate(self) -> None:
        """Kinematic single-track step of `h` seconds: the exact arc of constant curvature, the
        speed clamped at zero (as the C++ ``integrate_step``)."""
        h, v, accel = self.h, self.v, self.accel
        v1 = v + accel * h
        if v1 < 0.0:
            dist = 0.5 * v * v / -accel if accel < 0.0 else 0.0
            v1 = 0.0
        else:
            dist = 0.5 * (v + v1) * h
        dyaw = dist * math.tan(self.steer) / self.veh.wheelbase_m
        half = 0.5 * dyaw
        sinc = 1.0 - half * half / 6.0 if abs(half) < 1e-4 else math.sin(half) / half
        self.x += dist * sinc * math.cos(self.yaw + half)
        self.y += dist * sinc * math.sin(self.yaw + half)
        self.yaw += dyaw
        self.v = v1

    def step(self, t: float) -> None:
        """One control step at time `t`."""
        self.locate()
        steer_des = self.steer_command()
        accel_des = self.accel_command(t)
        self.actuate(steer_des, accel_des)
        self.integrate()


def drive(
    scenario: ScenarioDoc,
    style: DriverStyle,
    seed: int,
    dt_s: float = 0.1,
    max_time_s: float | None = None,
    vehicle: HumanVehicle | None = None,
) -> Odometry:
    """Drive the scenario's route from its ego state with the human model; return the odometry.

    Samples every `dt_s` seconds (default 0.1 s, 10 Hz; the model itself runs at 5 / dt_s Hz)
    from t = 0 until the car stands at the end of the route (front bumper
    ``style.stop_gap_m`` before the route end) or `max_time_s` is reached (default: 120 s plus
    1 s per metre of route, which only a blocked route reaches). Deterministic for (scenario,
    style, seed, dt_s). Raises ValueError for a malformed scenario, a bad style, seed or time
    step.
    """
    validate_scenario(scenario, where="drive()")
    if not isinstance(style, DriverStyle):
        raise ValueError(f"drive(): style must be a DriverStyle, got {style!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"drive(): seed must be a non-negative integer, got {seed!r}")
    if not isinstance(dt_s, (int, float)) or not math.isfinite(dt_s) or not 0.0 < dt_s <= 1.0:
        raise ValueError(f"drive(): dt_s must be in (0, 1], got {dt_s!r}")
    if vehicle is not None and not isinstance(vehicle, HumanVehicle):
        raise ValueError(f"drive(): vehicle must be a HumanVehicle or None, got {vehicle!r}")
    route = DriverRoute(scenario)
    if max_time_s is None:
        max_time_s = 120.0 + route.length
    if not isinstance(max_time_s, (int, float)) or not math.isfinite(max_time_s) or max_time_s <= 0:
        raise ValueError(f"drive(): max_time_s must be positive, got {max_time_s!r}")

    h = dt_s / SUBSTEPS
    car = _HumanDriver(
        scenario, route, style, vehicle or HumanVehicle(), np.random.default_rng(seed), h
    )
    rec: dict[str, list[float]] = {k: [] for k in FLOAT_COLUMNS}
    n_samples = math.floor(max_time_s / dt_s + 1e-9) + 1
    for k in range(n_samples):
        t = k * dt_s
        rec["t"].append(t)
        rec["x"].append(car.x)
        rec["y"].append(car.y)
        rec["yaw"].append(car.yaw)
        rec["v"].append(car.v)
        rec["a"].append(car.accel if car.v > 0.0 or car.accel > 0.0 else 0.0)
        rec["s"].append(car.s)
        if car.v < 0.05 and car.s >= car.end_target - 1.0 and k > 0:
            break  # standing at the end of the route
        if k == n_samples - 1:
            break
        for sub in range(SUBSTEPS):
            car.step(t + sub * h)
        car.locate()

    s_arr = np.asarray(rec["s"])
    segment_id, situation = segment_labels(scenario, s_arr)
    odom = Odometry(
        t=np.asarray(rec["t"]),
        x=np.asarray(rec["x"]),
        y=np.asarray(rec["y"]),
        yaw=pl.wrap_angle(np.asarray(rec["yaw"])),
        v=np.asarray(rec["v"]),
        a=np.asarray(rec["a"]),
        s=s_arr,
        segment_id=segment_id,
        situation=situation,
    )
    validate_odometry(odom, where="drive()")
    return odom
