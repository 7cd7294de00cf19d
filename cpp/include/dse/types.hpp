// Shared value types of the dse core: the vehicle state, array aliases, feature names.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>

namespace dse {

/// Row-major float matrix: C-order numpy arrays map onto it without a copy.
using RowMatrixXf = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using RowMatrixXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// Number of path-integral features (the paper's table, DESIGN.md).
inline constexpr int kNumFeatures = 15;
/// Number of actions per policy: 4 control points x (steering angle, acceleration).
inline constexpr int kNumControlPoints = 4;
inline constexpr int kNumActions = 2 * kNumControlPoints;
/// Number of entries of a sampled state row: x, y, yaw, v, a, steer.
inline constexpr int kStateDim = 6;

/// Indices of the 15 PI features, in the paper's order.
enum Feature : int {
  kLonAcceleration = 0,
  kLonJerk = 1,
  kLonVelocity = 2,
  kLatAcceleration = 3,
  kLatJerk = 4,
  kCenterline = 5,
  kDirection = 6,
  kProximity = 7,
  kCurbs = 8,
  kLatOvershooting = 9,
  kLaneChangeDelay = 10,
  kStateClass = 11,
  kManeuverSpace = 12,
  kEndDirection = 13,
  kMinProgress = 14,
};

/// Feature names, indexed by `Feature`.
inline const std::array<std::string, kNumFeatures>& feature_names() {
  static const std::array<std::string, kNumFeatures> names = {
      "lon_acceleration", "lon_jerk",          "lon_velocity",
      "lat_acceleration", "lat_jerk",          "centerline",
      "direction",        "proximity",         "curbs",
      "lat_overshooting", "lane_change_delay", "state_class",
      "maneuver_space",   "end_direction",     "min_progress"};
  return names;
}

/// Ego state of the kinematic single-track model (reference point: rear axle).
struct VehicleState {
  double x{0.0};    ///< m
  double y{0.0};    ///< m
  double yaw{0.0};  ///< rad, counter-clockwise from +x
  double v{0.0};    ///< m/s, must be >= 0
  /// Longitudinal acceleration at this instant, m/s^2: the planner's command here (a policy's
  /// state rows: its linear ramp at each step's end, 0 while standing with a braking one).
  double a{0.0};
  double steer{0.0};  ///< front-wheel steering angle, rad
};

/// Throws std::invalid_argument "<where>: state.<field> must be finite, got <value>" (or >= 0
/// for v). Returns normally when every field is usable.
void validate_state(const VehicleState& state, const std::string& where);

/// Formats a double the way error messages show it ("nan", "inf", "1.5").
std::string format_value(double value);

}  // namespace dse
