// Kinematic single-track ("bicycle") model with the limits the sampler respects.
#pragma once

#include <cmath>
#include <string>

#include "dse/types.hpp"

namespace dse {

/// Vehicle geometry and dynamic limits.
struct VehicleParams {
  double wheelbase_m{2.7};            ///< Must be positive.
  double length_m{4.5};               ///< Must be positive.
  double width_m{1.8};                ///< Must be positive.
  double max_steer_rad{0.6};          ///< |steer| limit; in (0, pi/2).
  double max_steer_rate_radps{0.5};   ///< |d steer / dt| limit; must be positive.
  double min_accel_mps2{-6.0};        ///< Must be negative.
  double max_accel_mps2{3.0};         ///< Must be positive.
  double max_jerk_mps3{4.0};          ///< |d a / dt| limit; must be positive.
  double sample_jerk_mps3{2.0};       ///< Jerk the sampler spans per segment; in (0, max_jerk].
  double sample_lat_accel_mps2{3.0};  ///< Lateral acceleration the sampler aims within; > 0.
  double max_lat_accel_mps2{6.0};     ///< Beyond this a policy is invalid; >= sample limit.

  /// Throws std::invalid_argument "VehicleParams: <field> must ..., got <value>".
  void validate() const;
  /// Distance from the rear axle (the state's reference point) to the vehicle centre.
  double center_offset_m() const { return 0.5 * wheelbase_m; }
};

/// One integration step of length dt with steering and acceleration linear in time from
/// (steer0, accel0) to (steer1, accel1). Uses the mid-step controls and the exact arc of constant
/// curvature, so a constant steering angle at constant speed traces an exact circle of radius
/// wheelbase / tan(steer). Speed is clamped at zero (the vehicle stops, it does not reverse).
struct StepResult {
  double x, y, yaw, v;
  double accel;  ///< applied acceleration (0 while standing with a braking command)
  double kappa;  ///< curvature of the step, tan(steer_mid) / wheelbase, 1/m
};

/// The distance a step travels and the speed after it, clamped at zero: a step that would
/// reverse travels only to standstill.
struct StepTravel {
  double ds;     ///< arc length travelled, m
  double v1;     ///< speed after the step, m/s
  double accel;  ///< applied acceleration (0 while standing with a braking command)
};

inline StepTravel step_travel(double v, double accel_mid, double dt) {
  // Branch-free (selects, no jumps) so that the vectorised rollout runs it across policies.
  const double v1 = v + accel_mid * dt;
  const bool stops = v1 < 0.0;  // within the step: it travels until standstill
  const double brake = accel_mid < 0.0 ? -accel_mid : 1.0;
  const double ds_stop = accel_mid < 0.0 ? 0.5 * v * v / brake : 0.0;
  return {stops ? ds_stop : 0.5 * (v + v1) * dt, stops ? 0.0 : v1,
          stops && !(v > 0.0) ? 0.0 : accel_mid};
}

inline StepResult integrate_step(double x, double y, double yaw, double v, double steer_mid,
                                 double accel_mid, double dt, double wheelbase_m) {
  const StepTravel t = step_travel(v, accel_mid, dt);
  const double ds = t.ds;
  const double kappa = std::tan(steer_mid) / wheelbase_m;
  const double dyaw = ds * kappa;
  const double half = 0.5 * dyaw;
  // sin(h)/h, exact chord length factor of a circular arc.
  const double sinc = std::abs(half) < 1e-4 ? 1.0 - half * half / 6.0 : std::sin(half) / half;
  const double heading = yaw + half;
  return {x + ds * sinc * std::cos(heading),
          y + ds * sinc * std::sin(heading),
          yaw + dyaw,
          t.v1,
          t.accel,
          kappa};
}

/// The heading of a state as its cosine and sine.
struct Heading {
  double cos{1.0}, sin{0.0};
  static Heading of(double yaw) { return {std::cos(yaw), std::sin(yaw)}; }
};

/// |h| up to which half_turn uses its series: the first term left out is below 1e-16 of the
/// result there.
inline constexpr double kHalfTurnSeriesMax = 0.5;

/// sin(h) / h and cos(h) from z = h^2 by their Taylor series to h^12 and h^14: within 1e-16 for
/// |h| <= kHalfTurnSeriesMax (half_turn).
inline void half_turn_series(double z, double* sinc, double* cos_h) {
  *sinc =
      1.0 + z * (-1.0 / 6 +
                 z * (1.0 / 120 +
                      z * (-1.0 / 5040 +
                           z * (1.0 / 362880 + z * (-1.0 / 39916800 + z * (1.0 / 6227020800.0))))));
  *cos_h =
      1.0 +
      z * (-1.0 / 2 +
           z * (1.0 / 24 +
                z * (-1.0 / 720 +
                     z * (1.0 / 40320 + z * (-1.0 / 3628800 + z * (1.0 / 479001600.0 +
                                                                   z * (-1.0 / 87178291200.0)))))));
}

/// sin(h) / h and cos(h) of a step's half heading change h: the series where |h| <=
/// kHalfTurnSeriesMax, which covers every step a car takes in 0.1 s (|h| = |ds tan(steer)| /
/// (2 wheelbase)); libm beyond.
inline void half_turn(double h, double* sinc, double* cos_h) {
  if (!(std::abs(h) <= kHalfTurnSeriesMax)) {
    *sinc = std::sin(h) / h;
    *cos_h = std::cos(h);
    return;
  }
  half_turn_series(h * h, sinc, cos_h);
}

/// Moves (x, y) along a step's arc of length ds whose heading turns by 2 h (sinc = sin(h) / h,
/// cos_h = cos(h): half_turn): along the chord, at the heading turned by h, then turns
/// `heading` by h again.
inline void advance_arc(double ds, double h, double sinc, double cos_h, double& x, double& y,
                        Heading& heading) {
  const double s = sinc * h;
  const double chord_cos = heading.cos * cos_h - heading.sin * s;
  const double chord_sin = heading.sin * cos_h + heading.cos * s;
  heading = {chord_cos * cos_h - chord_sin * s, chord_sin * cos_h + chord_cos * s};
  x += ds * sinc * chord_cos;
  y += ds * sinc * chord_sin;
}

/// integrate_step for a rollout that carries the heading's cosine and sine from step to step
/// (`heading`: in, the state's; out, the new state's) and knows tan(steer_mid): the same arc,
/// rotated by the step's half and whole heading change instead of evaluated from the yaw, so
/// that a step makes no libm call (half_turn). The yaw is summed exactly as integrate_step sums
/// it; positions and the carried heading agree with integrate_step to about 1e-15 per step
/// (tests/cpp/vehicle_model_test.cpp).
inline StepResult integrate_step_carried(double x, double y, double yaw, Heading& heading, double v,
                                         double tan_steer_mid, double accel_mid, double dt,
                                         double wheelbase_m) {
  const StepTravel t = step_travel(v, accel_mid, dt);
  const double kappa = tan_steer_mid / wheelbase_m;
  const double dyaw = t.ds * kappa;
  const double half = 0.5 * dyaw;
  double sinc, cos_h;
  half_turn(half, &sinc, &cos_h);
  advance_arc(t.ds, half, sinc, cos_h, x, y, heading);
  return {x, y, yaw + dyaw, t.v1, t.accel, kappa};
}

}  // namespace dse
