#include "dse/predictor.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include "dse/geometry.hpp"

namespace dse {

bool RoadUser::state_at(double t, RoadUserSample* out) const {
  if (trajectory.empty() || t < trajectory.front().t) return false;
  if (trajectory.size() == 1) {
    const RoadUserSample& s = trajectory.front();
    const double dt = t - s.t;
    *out = {t, s.x + s.v * std::cos(s.yaw) * dt, s.y + s.v * std::sin(s.yaw) * dt, s.yaw, s.v};
    return true;
  }
  if (t > trajectory.back().t) return false;
  size_t lo = 0, hi = trajectory.size() - 1;
  while (hi - lo > 1) {
    const size_t mid = (lo + hi) / 2;
    (trajectory[mid].t <= t ? lo : hi) = mid;
  }
  const RoadUserSample& a = trajectory[lo];
  const RoadUserSample& b = trajectory[hi];
  const double u = (t - a.t) / (b.t - a.t);
  *out = {t, a.x + u * (b.x - a.x), a.y + u * (b.y - a.y), a.yaw + u * wrap_angle(b.yaw - a.yaw),
          a.v + u * (b.v - a.v)};
  return true;
}

double RoadUser::past_acceleration(double t) const {
  if (trajectory.size() < 2) return 0.0;
  constexpr int kMax = static_cast<int>(kPastAccelWindowS / kPastAccelSpacingS + 0.5) + 1;
  std::array<double, kMax> ts{}, vs{};
  int n = 0;
  RoadUserSample s;
  for (int j = 0; j < kMax; ++j) {
    const double tj = t - j * kPastAccelSpacingS;
    if (tj < trajectory.front().t - 1e-9 || !state_at(std::max(tj, trajectory.front().t), &s)) {
      break;
    }
    ts[n] = tj;
    vs[n] = s.v;
    ++n;
  }
  if (n < 2) return 0.0;
  std::array<double, kMax*(kMax - 1) / 2> slopes{};
  int m = 0;
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) slopes[m++] = (vs[i] - vs[j]) / (ts[i] - ts[j]);
  }
  const auto mid = slopes.begin() + m / 2;
  std::nth_element(slopes.begin(), mid, slopes.begin() + m);
  double a = *mid;
  if (m % 2 == 0) a = 0.5 * (a + *std::max_element(slopes.begin(), mid));
  return std::clamp(a, -kPredictionMaxDecel, kPredictionMaxAccel);
}

void Predictor::predict(const std::vector<RoadUser>& users, double t0, double dt, int steps) {
  num_users_ = 0;
  steps_ = steps;
  radii_.clear();
  half_extents_.clear();
  box_radii_.clear();
  // Only users present at planning time are predicted; count them first.
  RoadUserSample now;
  for (const RoadUser& user : users) {
    if (user.state_at(t0, &now)) ++num_users_;
  }
  positions_.resize(static_cast<size_t>(steps + 1) * num_users_);
  headings_.resize(positions_.size());
  int u = 0;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (const RoadUser& user : users) {
    if (!user.state_at(t0, &now)) continue;
    radii_.push_back(0.5 * user.width_m + 0.25 * user.length_m);
    half_extents_.emplace_back(0.5 * user.length_m, 0.5 * user.width_m);
    box_radii_.push_back(0.5 * std::hypot(user.length_m, user.width_m));
    const Point2 heading_now(std::cos(now.yaw), std::sin(now.yaw));
    const double accel =
        mode_ == PredictionMode::kConstantAcceleration ? user.past_acceleration(t0) : 0.0;
    // A braking user stands still from tau_stop on (never reverses).
    const double tau_stop = accel < 0.0 ? std::max(0.0, now.v) / -accel : 0.0;
    for (int k = 0; k <= steps; ++k) {
      const double t = t0 + k * dt;
      Point2& p = positions_[k * num_users_ + u];
      Point2& h = headings_[k * num_users_ + u];
      if (mode_ == PredictionMode::kConstantVelocity) {
        const double tau = t - t0;
        p = {now.x + now.v * heading_now.x() * tau, now.y + now.v * heading_now.y() * tau};
        h = heading_now;
      } else if (mode_ == PredictionMode::kConstantAcceleration) {
        const double tau = accel < 0.0 ? std::min(t - t0, tau_stop) : t - t0;
        const double d = now.v * tau + 0.5 * accel * tau * tau;
        p = {now.x + d * heading_now.x(), now.y + d * heading_now.y()};
        h = heading_now;
      } else {
        RoadUserSample future;
        const bool present = user.state_at(t, &future);
        p = present ? Point2(future.x, future.y) : Point2(nan, nan);
        h = present ? Point2(std::cos(future.yaw), std::sin(future.yaw)) : heading_now;
      }
    }
    ++u;
  }
}

}  // namespace dse
