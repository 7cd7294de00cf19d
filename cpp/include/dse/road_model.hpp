// The road model: lanes, road boundaries, stop lines with traffic lights, static objects, and the
// route the ego follows. Knows nothing about rewards.
#pragma once

#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "dse/geometry.hpp"

namespace dse {

/// One lane: a directed centreline with width and speed limit.
struct Lane {
  int id{0};
  Polyline centerline;
  double width_m{3.5};            ///< Must be positive.
  double speed_limit_mps{13.89};  ///< Must be positive.
  std::vector<int> successors;    ///< lane ids
  std::optional<int> left;        ///< neighbour lane id in the same direction
  std::optional<int> right;
};

/// A road boundary (curb) polyline.
struct Boundary {
  int id{0};
  Polyline points;
};

enum class LightState : int { kGreen = 0, kYellow = 1, kRed = 2 };

/// A fixed-time traffic light: green for t mod cycle in [0, green), yellow for
/// [green, green + yellow), red for the rest, with t = time + offset_s.
struct TrafficLight {
  double cycle_s{60.0};  ///< Must be positive.
  double offset_s{0.0};
  double green_s{30.0};  ///< In [0, cycle_s].
  double yellow_s{3.0};  ///< In [0, cycle_s - green_s].
  LightState state_at(double time_s) const;
  /// Throws std::invalid_argument naming `where` and the bad field.
  void validate(const std::string& where) const;
};

/// A stop line across lane `lane` at arc length `s_m` of that lane; without a light, always green.
struct StopLine {
  int id{0};
  int lane{0};
  double s_m{0.0};
  std::optional<TrafficLight> light;
  LightState state_at(double time_s) const {
    return light ? light->state_at(time_s) : LightState::kGreen;
  }
};

/// A static object as an oriented box.
struct StaticObject {
  int id{0};
  double x{0.0}, y{0.0}, yaw{0.0};
  double length_m{4.5}, width_m{1.8};
  /// The four corners, counter-clockwise.
  std::vector<Point2> corners() const;
};

/// Lanes, boundaries, stop lines and static objects, indexed by id.
class RoadModel {
 public:
  RoadModel() = default;
  /// Throws std::invalid_argument for duplicate ids, non-positive widths or speed limits, links
  /// to unknown lanes, stop lines on unknown lanes or off their lane.
  RoadModel(std::vector<Lane> lanes, std::vector<Boundary> boundaries,
            std::vector<StopLine> stop_lines, std::vector<StaticObject> objects);

  const std::vector<Lane>& lanes() const { return lanes_; }
  const std::vector<Boundary>& boundaries() const { return boundaries_; }
  const std::vector<StopLine>& stop_lines() const { return stop_lines_; }
  const std::vector<StaticObject>& objects() const { return objects_; }
  bool has_lane(int id) const { return lane_index_.count(id) > 0; }
  /// Throws std::out_of_range naming the id.
  const Lane& lane(int id) const;
  /// Id of the lane whose centreline is closest to p (its lateral offset in `frenet`).
  int nearest_lane(const Point2& p, FrenetPoint* frenet = nullptr) const;

 private:
  std::vector<Lane> lanes_;
  std::vector<Boundary> boundaries_;
  std::vector<StopLine> stop_lines_;
  std::vector<StaticObject> objects_;
  std::unordered_map<int, size_t> lane_index_;
};

/// A stop line expressed in route arc length.
struct RouteStopLine {
  double s_m{0.0};
  StopLine stop_line;
};

/// The lanes the ego should drive, concatenated into one centreline with arc length s.
class Route {
 public:
  Route() = default;
  /// Throws std::invalid_argument for an empty route, unknown lanes or a lane that is not a
  /// successor of the one before.
  Route(const RoadModel& road, std::vector<int> lane_ids);

  const Polyline& centerline() const { return centerline_; }
  const std::vector<int>& lane_ids() const { return lane_ids_; }
  double length() const { return centerline_.length(); }
  FrenetPoint project(const Point2& p) const { return centerline_.project(p); }
  /// The route lane at arc length s.
  const Lane& lane_at(double s) const;
  /// Route arc length at which each route lane starts; size = number of lanes + 1.
  const std::vector<double>& lane_starts() const { return lane_start_s_; }
  /// Stop lines on route lanes, sorted by s.
  const std::vector<RouteStopLine>& stop_lines() const { return stop_lines_; }

  /// Computes the reference speed profile on a 1 m grid: the lane's speed limit, lowered in
  /// curves to sqrt(lat_accel / |kappa|) (kappa of the centreline, smoothed over +-3 m) and
  /// before them so that a deceleration of `decel` reaches the curve's speed, and after them so
  /// that it rises at `accel` (the route start counts as the curve's end). All positive.
  void compute_reference_speed(double lat_accel_mps2, double decel_mps2, double accel_mps2);
  /// The profile at arc length s (the speed limit before compute_reference_speed is called).
  double reference_speed(double s) const;

 private:
  std::vector<Lane> lanes_;  // copies of the route lanes: a Route outlives no RoadModel
  std::vector<int> lane_ids_;
  std::vector<double> lane_start_s_;
  Polyline centerline_;
  std::vector<RouteStopLine> stop_lines_;
  std::vector<double> ref_speed_;  // on a 1 m grid from s = 0
};

}  // namespace dse
