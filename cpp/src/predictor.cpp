#include "dse/predictor.hpp"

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
    for (int k = 0; k <= steps; ++k) {
      const double t = t0 + k * dt;
      Point2& p = positions_[k * num_users_ + u];
      Point2& h = headings_[k * num_users_ + u];
      if (mode_ == PredictionMode::kConstantVelocity) {
        const double tau = t - t0;
        p = {now.x + now.v * heading_now.x() * tau, now.y + now.v * heading_now.y() * tau};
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
