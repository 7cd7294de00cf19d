#include "dse/situation.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "dse/check.hpp"

namespace dse {

namespace {

constexpr double kDegToRad = 3.14159265358979323846 / 180.0;
constexpr double kChordHalfM = 2.0;  // the route heading at s: the chord over s -+ this (m)
constexpr double kTimeEps = 1e-9;    // s: a sample "at" the cycle's time

/// The road user's last recorded state at or before t (a single sample: constant velocity from
/// it on, the user's own definition). Interpolating towards the next sample would read the
/// future, so this never does. False when the user is not present at t.
bool last_state_at(const RoadUser& user, double t, RoadUserSample* out) {
  const std::vector<RoadUserSample>& tr = user.trajectory;
  if (tr.empty() || t < tr.front().t - kTimeEps) return false;
  if (tr.size() == 1) return user.state_at(std::max(t, tr.front().t), out);
  if (t > tr.back().t + kTimeEps) return false;
  const auto it = std::upper_bound(tr.begin(), tr.end(), t + kTimeEps,
                                   [](double tt, const RoadUserSample& s) { return tt < s.t; });
  *out = *(it - 1);
  return true;
}

}  // namespace

void SituationParams::validate() const {
  constexpr const char* kWhere = "SituationParams";
  require(reach_time_s > 0.0, kWhere, "reach_time_s", "be > 0", reach_time_s);
  require(min_reach_m > 0.0, kWhere, "min_reach_m", "be > 0", min_reach_m);
  require(behind_m >= 0.0, kWhere, "behind_m", "be >= 0", behind_m);
  require(turn_window_m >= 1.0, kWhere, "turn_window_m", "be >= 1", turn_window_m);
  require(turn_heading_deg > 0.0 && turn_heading_deg < 180.0, kWhere, "turn_heading_deg",
          "be in (0, 180)", turn_heading_deg);
  require(stop_speed_mps > 0.0, kWhere, "stop_speed_mps", "be > 0", stop_speed_mps);
  require(restart_s >= 0.0, kWhere, "restart_s", "be >= 0", restart_s);
  require(queue_speed_mps >= 0.0, kWhere, "queue_speed_mps", "be >= 0", queue_speed_mps);
  require(queue_lateral_m > 0.0, kWhere, "queue_lateral_m", "be > 0", queue_lateral_m);
  require(brake_decel_mps2 > 0.0, kWhere, "brake_decel_mps2", "be > 0", brake_decel_mps2);
}

double StandingClock::observe(double t_s, double v_mps) {
  if (v_mps < stop_speed_) last_standing_t_ = t_s;
  return t_s - last_standing_t_;  // +inf until it has stood
}

SituationRule::SituationRule(const Route& route, SituationParams params)
    : params_(params), centerline_(route.centerline()), length_m_(route.length()) {
  params_.validate();
  if (centerline_.empty() || !(length_m_ > 0.0)) {
    throw std::invalid_argument("SituationRule: the route is empty");
  }
  // Every stop line marks a junction, signalised or not: a label must not change with an
  // importer's decision to drop a light (the with-traffic-lights import drops the lights a
  // recorded vehicle crossed at red, which is known only afterwards).
  stop_lines_ = route.stop_lines();
  window_cells_ = std::max(1, static_cast<int>(std::lround(params_.turn_window_m / grid_m_)));
  const int cells = static_cast<int>(std::floor(length_m_ / grid_m_));
  // Unwrapped chord heading on the grid, then a prefix count of the turning windows.
  std::vector<double> heading(static_cast<size_t>(cells) + 1);
  double prev = 0.0;
  for (int i = 0; i <= cells; ++i) {
    const double s = i * grid_m_;
    const Point2 a = centerline_.point_at(s - kChordHalfM);
    const Point2 b = centerline_.point_at(s + kChordHalfM);
    const double h = std::atan2(b.y() - a.y(), b.x() - a.x());
    heading[i] = i == 0 ? h : prev + wrap_angle(h - prev);
    prev = heading[i];
  }
  const double threshold = params_.turn_heading_deg * kDegToRad;
  const int windows = std::max(0, cells - window_cells_ + 1);
  turn_prefix_.assign(static_cast<size_t>(windows) + 1, 0);
  for (int i = 0; i < windows; ++i) {
    const bool turns = std::abs(heading[i + window_cells_] - heading[i]) > threshold;
    turn_prefix_[i + 1] = turn_prefix_[i] + static_cast<int>(turns);
  }
  if (windows == 0) {  // a route shorter than one window: its whole heading change
    turn_prefix_ = {0, static_cast<int>(std::abs(heading.back() - heading.front()) > threshold)};
  }
}

double SituationRule::reach_m(double v_mps) const {
  return std::max(params_.min_reach_m, std::max(v_mps, 0.0) * params_.reach_time_s);
}

bool SituationRule::turn_ahead(double s_m, double reach_m) const {
  if (!std::isfinite(s_m) || !std::isfinite(reach_m)) return false;  // no position: no map
  const int windows = static_cast<int>(turn_prefix_.size()) - 1;
  const double lo = std::max(0.0, s_m - params_.behind_m);
  const double hi = s_m + reach_m;
  // Windows starting in [lo, hi]: a turn counts once its start is within reach.
  int first = static_cast<int>(std::ceil(lo / grid_m_ - 1e-9));
  int last = static_cast<int>(std::floor(hi / grid_m_ + 1e-9));
  first = std::clamp(first, 0, windows - 1);
  last = std::clamp(last, first, windows - 1);
  return turn_prefix_[last + 1] - turn_prefix_[first] > 0;
}

bool SituationRule::stop_line_ahead(double s_m, double v_mps, double t_s) const {
  if (!std::isfinite(s_m)) return false;
  const double reach = reach_m(v_mps);
  const double braking = v_mps * v_mps / (2.0 * params_.brake_decel_mps2);
  for (const RouteStopLine& sl : stop_lines_) {
    const double ahead = sl.s_m - s_m;
    if (ahead < -params_.behind_m) continue;
    if (ahead <= reach) return true;
    if (sl.stop_line.light && ahead <= braking &&
        sl.stop_line.state_at(t_s) != LightState::kGreen) {
      return true;
    }
  }
  return false;
}

bool SituationRule::queue_ahead(double s_m, double v_mps, double t_s,
                                const std::vector<RoadUser>& users) const {
  if (!std::isfinite(s_m)) return false;
  const double reach = reach_m(v_mps);
  const Point2 here = centerline_.point_at(s_m);
  const double radius = reach + params_.queue_lateral_m;
  RoadUserSample now;
  for (const RoadUser& user : users) {
    if (!last_state_at(user, t_s, &now) || !(now.v < params_.queue_speed_mps)) continue;
    const Point2 p(now.x, now.y);
    if ((p - here).norm() > radius) continue;
    const FrenetPoint f = centerline_.project(p, s_m, std::min(length_m_, s_m + reach));
    const double ahead = f.s - s_m;
    if (ahead > 0.0 && ahead <= reach && std::abs(f.d) <= params_.queue_lateral_m) return true;
  }
  return false;
}

int SituationRule::label(const SituationInput& in, const std::vector<RoadUser>& users) const {
  const bool stop = in.v_mps < params_.stop_speed_mps || in.since_standing_s <= params_.restart_s ||
                    stop_line_ahead(in.s_m, in.v_mps, in.t_s) ||
                    queue_ahead(in.s_m, in.v_mps, in.t_s, users);
  const bool turn = turn_ahead(in.s_m, reach_m(in.v_mps));
  if (turn) return stop ? kSituationStopStartTurn : kSituationTurn;
  return stop ? kSituationStopStart : kSituationLaneFollowing;
}

std::vector<int> label_drive(const SituationRule& rule, const std::vector<double>& t,
                             const std::vector<double>& s, const std::vector<double>& v,
                             const std::vector<RoadUser>& users) {
  const size_t n = t.size();
  if (s.size() != n || v.size() != n) {
    throw std::invalid_argument("label_drive(): t, s and v must have one entry per sample, got " +
                                std::to_string(n) + ", " + std::to_string(s.size()) + " and " +
                                std::to_string(v.size()));
  }
  std::vector<int> out(n);
  StandingClock clock(rule.params().stop_speed_mps);
  for (size_t i = 0; i < n; ++i) {
    const bool ordered = i == 0 || t[i] >= t[i - 1];
    if (!std::isfinite(t[i]) || !std::isfinite(s[i]) || !std::isfinite(v[i]) || !ordered) {
      const std::string at = "[" + std::to_string(i) + "]";
      require(std::isfinite(s[i]), "label_drive()", "s" + at, "be finite", s[i]);
      require(std::isfinite(v[i]), "label_drive()", "v" + at, "be finite", v[i]);
      require(ordered, "label_drive()", "t" + at, "be finite and >= the sample before", t[i]);
    }
    const double since = clock.observe(t[i], v[i]);
    out[i] = rule.label({s[i], v[i], t[i], since}, users);
  }
  return out;
}

}  // namespace dse
