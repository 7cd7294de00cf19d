#include "dse/road_model.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <unordered_set>

#include "dse/check.hpp"
#include "dse/types.hpp"

namespace dse {

namespace {
std::invalid_argument error(const std::string& what) {
  return std::invalid_argument("RoadModel(): " + what);
}

void check_coordinates(const Polyline& line, const std::string& where) {
  const auto& pts = line.points();
  for (size_t i = 0; i < pts.size(); ++i) {
    check_coordinate(pts[i].x(), pts[i].y(),
                     "RoadModel(): " + where + "[" + std::to_string(i) + "]");
  }
}
}  // namespace

LightState TrafficLight::state_at(double time_s) const {
  double phase = std::fmod(time_s + offset_s, cycle_s);
  if (phase < 0.0) phase += cycle_s;
  if (phase < green_s) return LightState::kGreen;
  if (phase < green_s + yellow_s) return LightState::kYellow;
  return LightState::kRed;
}

void TrafficLight::validate(const std::string& where) const {
  if (!(cycle_s > 0.0) || !std::isfinite(cycle_s)) {
    throw std::invalid_argument(where + ".cycle_s must be positive, got " + format_value(cycle_s));
  }
  if (!std::isfinite(offset_s)) {
    throw std::invalid_argument(where + ".offset_s must be finite, got " + format_value(offset_s));
  }
  if (!(green_s >= 0.0 && green_s <= cycle_s)) {
    throw std::invalid_argument(where + ".green_s must be in [0, cycle_s], got " +
                                format_value(green_s));
  }
  if (!(yellow_s >= 0.0 && green_s + yellow_s <= cycle_s)) {
    throw std::invalid_argument(where + ".yellow_s must be in [0, cycle_s - green_s], got " +
                                format_value(yellow_s));
  }
}

std::vector<Point2> StaticObject::corners() const {
  const Point2 c(x, y);
  const Point2 u(std::cos(yaw), std::sin(yaw));
  const Point2 n(-u.y(), u.x());
  const double hl = 0.5 * length_m, hw = 0.5 * width_m;
  return {c + hl * u - hw * n, c + hl * u + hw * n, c - hl * u + hw * n, c - hl * u - hw * n};
}

RoadModel::RoadModel(std::vector<Lane> lanes, std::vector<Boundary> boundaries,
                     std::vector<StopLine> stop_lines, std::vector<StaticObject> objects)
    : lanes_(std::move(lanes)),
      boundaries_(std::move(boundaries)),
      stop_lines_(std::move(stop_lines)),
      objects_(std::move(objects)) {
  if (lanes_.empty()) throw error("a road model needs at least one lane, got 0");
  for (const Lane& lane : lanes_) {
    check_coordinates(lane.centerline, "lane " + std::to_string(lane.id) + ": centerline");
  }
  for (const Boundary& b : boundaries_) {
    check_coordinates(b.points, "boundary " + std::to_string(b.id) + ": points");
  }
  for (size_t i = 0; i < lanes_.size(); ++i) {
    const Lane& lane = lanes_[i];
    const std::string where = "lane " + std::to_string(lane.id);
    if (!lane_index_.emplace(lane.id, i).second) throw error("duplicate " + where);
    if (lane.centerline.empty()) throw error(where + ": centerline is empty");
    if (!(lane.width_m > 0.0) || !std::isfinite(lane.width_m)) {
      throw error(where + ": width_m must be positive, got " + format_value(lane.width_m));
    }
    if (!(lane.speed_limit_mps > 0.0) || !std::isfinite(lane.speed_limit_mps)) {
      throw error(where + ": speed_limit_mps must be positive, got " +
                  format_value(lane.speed_limit_mps));
    }
    if (const auto o = self_overlap(lane.centerline, lane.width_m, 2.0 * lane.width_m)) {
      throw error(where + ": centerline comes back onto itself: point " +
                  std::to_string(o->vertex) + " (s = " + format_value(o->s_m) + " m) lies " +
                  format_value(o->distance_m) + " m from s = " + format_value(o->s_near_m) +
                  " m, within the lane width " + format_value(lane.width_m) +
                  " m of a place more than twice the width away along it (a lane that doubles "
                  "back or loops makes the route position ambiguous; split it into lanes)");
    }
  }
  for (const Lane& lane : lanes_) {
    const std::string where = "lane " + std::to_string(lane.id);
    for (int succ : lane.successors) {
      if (!has_lane(succ)) throw error(where + ": unknown successor lane " + std::to_string(succ));
    }
    if (lane.left && !has_lane(*lane.left)) {
      throw error(where + ": unknown left neighbour lane " + std::to_string(*lane.left));
    }
    if (lane.right && !has_lane(*lane.right)) {
      throw error(where + ": unknown right neighbour lane " + std::to_string(*lane.right));
    }
  }
  std::unordered_set<int> ids;
  for (const StopLine& stop : stop_lines_) {
    const std::string where = "stop line " + std::to_string(stop.id);
    if (!ids.insert(stop.id).second) throw error("duplicate " + where);
    if (!has_lane(stop.lane)) throw error(where + ": unknown lane " + std::to_string(stop.lane));
    const double len = lane(stop.lane).centerline.length();
    if (!(stop.s_m >= 0.0 && stop.s_m <= len)) {
      throw error(where + ": s_m must be in [0, " + format_value(len) + "], got " +
                  format_value(stop.s_m));
    }
    if (stop.light) stop.light->validate("RoadModel(): " + where + ": light");
  }
  for (const StaticObject& obj : objects_) {
    const std::string where = "object " + std::to_string(obj.id);
    for (double value : {obj.x, obj.y, obj.yaw}) {
      if (!std::isfinite(value)) {
        throw error(where + ": pose must be finite, got " + format_value(value));
      }
    }
    check_coordinate(obj.x, obj.y, "RoadModel(): " + where + ": pose");
    if (!(obj.length_m > 0.0 && obj.width_m > 0.0)) {
      throw error(where + ": length_m and width_m must be positive, got " +
                  format_value(obj.length_m) + " x " + format_value(obj.width_m));
    }
  }
}

const Lane& RoadModel::lane(int id) const {
  const auto it = lane_index_.find(id);
  if (it == lane_index_.end()) {
    throw std::out_of_range("RoadModel::lane(): unknown lane id " + std::to_string(id));
  }
  return lanes_[it->second];
}

int RoadModel::nearest_lane(const Point2& p, FrenetPoint* frenet) const {
  int best = lanes_.front().id;
  double best_d = std::numeric_limits<double>::infinity();
  for (const Lane& lane : lanes_) {
    const FrenetPoint f = lane.centerline.project(p);
    if (std::abs(f.d) < best_d) {
      best_d = std::abs(f.d);
      best = lane.id;
      if (frenet) *frenet = f;
    }
  }
  return best;
}

Route::Route(const RoadModel& road, std::vector<int> lane_ids) : lane_ids_(std::move(lane_ids)) {
  if (lane_ids_.empty()) throw std::invalid_argument("Route(): the route has no lanes");
  std::vector<Point2> points;
  lane_start_s_.push_back(0.0);
  for (size_t i = 0; i < lane_ids_.size(); ++i) {
    const int id = lane_ids_[i];
    if (!road.has_lane(id)) {
      throw std::invalid_argument("Route(): route[" + std::to_string(i) + "] is unknown lane " +
                                  std::to_string(id));
    }
    const Lane& lane = road.lane(id);
    if (i > 0) {
      const auto& prev = lanes_.back().successors;
      if (std::find(prev.begin(), prev.end(), id) == prev.end()) {
        throw std::invalid_argument("Route(): lane " + std::to_string(id) +
                                    " is not a successor of lane " +
                                    std::to_string(lane_ids_[i - 1]));
      }
    }
    lanes_.push_back(lane);
    for (const Point2& p : lane.centerline.points()) {
      // Successor centrelines usually start where the predecessor ends: skip the duplicate.
      if (!points.empty() && (p - points.back()).norm() < 1e-6) continue;
      points.push_back(p);
    }
    lane_start_s_.push_back(0.0);  // filled below from the concatenated polyline
  }
  centerline_ = Polyline(points);
  // Lane starts in route arc length: accumulate the lane lengths plus any joining gaps.
  double s = 0.0;
  for (size_t i = 0; i < lanes_.size(); ++i) {
    lane_start_s_[i] = s;
    if (i + 1 < lanes_.size()) {
      const Point2 end = lanes_[i].centerline.points().back();
      const Point2 next = lanes_[i + 1].centerline.points().front();
      s += lanes_[i].centerline.length() + (next - end).norm();
    } else {
      s += lanes_[i].centerline.length();
    }
  }
  lane_start_s_.back() = centerline_.length();
  for (const StopLine& stop : road.stop_lines()) {
    for (size_t i = 0; i < lanes_.size(); ++i) {
      if (lanes_[i].id == stop.lane) stop_lines_.push_back({lane_start_s_[i] + stop.s_m, stop});
    }
  }
  std::sort(stop_lines_.begin(), stop_lines_.end(),
            [](const RouteStopLine& a, const RouteStopLine& b) { return a.s_m < b.s_m; });
}

const Lane& Route::lane_at(double s) const {
  const auto it = std::upper_bound(lane_start_s_.begin(), lane_start_s_.end() - 1, s);
  const int i = std::clamp(static_cast<int>(it - lane_start_s_.begin()) - 1, 0,
                           static_cast<int>(lanes_.size()) - 1);
  return lanes_[i];
}

}  // namespace dse

namespace dse {

void Route::compute_reference_speed(double lat_accel_mps2, double decel_mps2, double accel_mps2) {
  if (!(lat_accel_mps2 > 0.0) || !(decel_mps2 > 0.0) || !(accel_mps2 > 0.0)) {
    throw std::invalid_argument("Route::compute_reference_speed(): accelerations must be positive");
  }
  const int n = static_cast<int>(std::floor(length())) + 1;
  std::vector<double> heading(n), kappa(n, 0.0);
  for (int k = 0; k < n; ++k) heading[k] = centerline_.heading_at(k + 0.5);
  for (int k = 1; k + 1 < n; ++k) kappa[k] = 0.5 * wrap_angle(heading[k + 1] - heading[k - 1]);
  ref_speed_.assign(n, 0.0);
  constexpr int kSmooth = 3;  // +-3 m: polyline corners are not curvature spikes
  for (int k = 0; k < n; ++k) {
    double sum = 0.0;
    int count = 0;
    for (int j = std::max(0, k - kSmooth); j <= std::min(n - 1, k + kSmooth); ++j, ++count) {
      sum += kappa[j];
    }
    const double curv = std::abs(sum / count);
    const double v_curve = std::sqrt(lat_accel_mps2 / std::max(curv, 1e-6));
    ref_speed_[k] = std::min(lane_at(k).speed_limit_mps, v_curve);
  }
  // Slow down before a curve at `decel`, speed up after it at `accel` (1 m grid: ds = 1).
  for (int k = n - 2; k >= 0; --k) {
    ref_speed_[k] = std::min(ref_speed_[k],
                             std::sqrt(ref_speed_[k + 1] * ref_speed_[k + 1] + 2.0 * decel_mps2));
  }
  for (int k = 1; k < n; ++k) {
    ref_speed_[k] = std::min(ref_speed_[k],
                             std::sqrt(ref_speed_[k - 1] * ref_speed_[k - 1] + 2.0 * accel_mps2));
  }
}

double Route::reference_speed(double s) const {
  if (ref_speed_.empty()) return lane_at(s).speed_limit_mps;
  const int k =
      std::clamp(static_cast<int>(std::lround(s)), 0, static_cast<int>(ref_speed_.size()) - 1);
  return ref_speed_[k];
}

}  // namespace dse
