// Future positions of other road users over the planning horizon.
#pragma once

#include <vector>

#include "dse/geometry.hpp"

namespace dse {

/// One recorded trajectory sample of a road user.
struct RoadUserSample {
  double t{0.0}, x{0.0}, y{0.0}, yaw{0.0}, v{0.0};
};

/// Another road user: an oriented box with a recorded trajectory (time strictly increasing).
/// With a single sample it drives at constant velocity from that sample's time on.
struct RoadUser {
  int id{0};
  double length_m{4.5}, width_m{1.8};
  std::vector<RoadUserSample> trajectory;
  /// State at time t, interpolated; false if the user is not present at t (before the first
  /// sample, or after the last of a multi-sample trajectory).
  bool state_at(double t, RoadUserSample* out) const;
  /// The acceleration at time t from the recorded past only (samples at or before t): the
  /// Theil-Sen slope (median of the pairwise slopes) of the speed at t, t - 0.1, ... over the
  /// kPastAccelWindowS before t that the recording covers, clamped to the prediction limits.
  /// A median reads neither a short recorded speed dip nor a one-sample glitch, which a
  /// two-point difference would extrapolate over the horizon. 0 without a past (the first
  /// sample, a single-sample trajectory). Allocation-free.
  double past_acceleration(double t) const;
};

enum class PredictionMode : int {
  kConstantVelocity = 0,  ///< extrapolate the state at planning time
  kOracle = 1,            ///< follow the recorded future (playback studies)
  /// Extrapolate the state at planning time along its heading with the acceleration of the
  /// recorded past (RoadUser::past_acceleration); a braking user stops and stays stopped.
  kConstantAcceleration = 2,
};

/// The constant-acceleration prediction reads the past this long (s), at this spacing (s).
inline constexpr double kPastAccelWindowS = 1.0;
inline constexpr double kPastAccelSpacingS = 0.1;
/// ... and clamps what it reads to [-kPredictionMaxDecel, kPredictionMaxAccel] (m/s^2): beyond
/// these a car's recorded speed is noise, not what it will do for the next seconds.
inline constexpr double kPredictionMaxDecel = 6.0;
inline constexpr double kPredictionMaxAccel = 2.0;

/// Predicted circles of the road users present at planning time, per step of the horizon.
/// `position(k, u)` is the centre of user u at time t0 + k * dt; `radius(u)` is the radius of the
/// circle the proximity feature keeps away from: half the width plus a quarter of the length
/// (between the inscribed circle and the half diagonal, which over-covers a car's sides).
class Predictor {
 public:
  explicit Predictor(PredictionMode mode = PredictionMode::kConstantVelocity) : mode_(mode) {}
  PredictionMode mode() const { return mode_; }
  void set_mode(PredictionMode mode) { mode_ = mode; }
  /// Fills the prediction for `steps + 1` time points; reuses its buffers (no allocation once
  /// capacity suffices).
  void predict(const std::vector<RoadUser>& users, double t0, double dt, int steps);
  int num_users() const { return num_users_; }
  int num_steps() const { return steps_; }
  /// Centre of user u at step k (k in [0, steps]); NaN when the user has left (oracle mode).
  const Point2& position(int k, int u) const { return positions_[k * num_users_ + u]; }
  /// (cos, sin) of user u's heading at step k.
  const Point2& heading(int k, int u) const { return headings_[k * num_users_ + u]; }
  double radius(int u) const { return radii_[u]; }
  /// Half length and half width of user u's box.
  double half_length(int u) const { return half_extents_[u].x(); }
  double half_width(int u) const { return half_extents_[u].y(); }
  /// Half the diagonal of user u's box.
  double box_radius(int u) const { return box_radii_[u]; }

 private:
  PredictionMode mode_;
  int num_users_{0};
  int steps_{0};
  std::vector<Point2> positions_;
  std::vector<Point2> headings_;
  std::vector<double> radii_;
  std::vector<Point2> half_extents_;
  std::vector<double> box_radii_;
};

}  // namespace dse
