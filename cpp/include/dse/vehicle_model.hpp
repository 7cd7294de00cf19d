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

inline StepResult integrate_step(double x, double y, double yaw, double v, double steer_mid,
                                 double accel_mid, double dt, double wheelbase_m) {
  double v1 = v + accel_mid * dt;
  double accel = accel_mid;
  double ds;
  if (v1 < 0.0) {
    // Stops within the step: travel until standstill.
    ds = accel_mid < 0.0 ? 0.5 * v * v / -accel_mid : 0.0;
    v1 = 0.0;
    accel = v > 0.0 ? accel_mid : 0.0;
  } else {
    ds = 0.5 * (v + v1) * dt;
  }
  const double kappa = std::tan(steer_mid) / wheelbase_m;
  const double dyaw = ds * kappa;
  const double half = 0.5 * dyaw;
  // sin(h)/h, exact chord length factor of a circular arc.
  const double sinc = std::abs(half) < 1e-4 ? 1.0 - half * half / 6.0 : std::sin(half) / half;
  const double heading = yaw + half;
  return {x + ds * sinc * std::cos(heading),
          y + ds * sinc * std::sin(heading),
          yaw + dyaw,
          v1,
          accel,
          kappa};
}

}  // namespace dse
