// Planar polylines with arc length and Frenet projection.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <vector>

namespace dse {

using Point2 = Eigen::Vector2d;

/// Result of projecting a point onto a polyline.
struct FrenetPoint {
  double s{0.0};    ///< arc length of the foot point along the polyline, m
  double d{0.0};    ///< signed lateral offset, m; positive to the left of the direction of travel
  double yaw{0.0};  ///< heading of the polyline at the foot point, rad
  int segment{0};   ///< index of the segment holding the foot point
};

/// A polyline of at least two distinct consecutive points, with cumulative arc length.
class Polyline {
 public:
  Polyline() = default;
  /// Throws std::invalid_argument if fewer than 2 points, a point is not finite, or two
  /// consecutive points coincide.
  explicit Polyline(std::vector<Point2> points);

  const std::vector<Point2>& points() const { return points_; }
  /// Cumulative arc length per point, m; front() == 0.
  const std::vector<double>& arc_length() const { return s_; }
  double length() const { return s_.empty() ? 0.0 : s_.back(); }
  bool empty() const { return points_.empty(); }

  /// Closest point on the polyline (segments clamped at the ends).
  FrenetPoint project(const Point2& p) const;
  /// Closest point among the segments overlapping the arc-length range [s_min, s_max].
  FrenetPoint project(const Point2& p, double s_min, double s_max) const;
  /// Point at arc length s (clamped to [0, length]).
  Point2 point_at(double s) const;
  /// Heading at arc length s (of the segment holding s).
  double heading_at(double s) const;

 private:
  int segment_at(double s) const;
  std::vector<Point2> points_;
  std::vector<double> s_;
};

/// A place where a polyline comes back near itself: vertex `vertex` (at arc length `s_m`) lies
/// `distance_m` from the point at arc length `s_near_m`.
struct SelfOverlap {
  int vertex = -1;
  double s_m = 0.0;
  double s_near_m = 0.0;
  double distance_m = 0.0;
};

/// The first vertex of `line` within `reach_m` of the line at a place more than `separation_m`
/// away along it (a line that doubles back on itself or loops), or nullopt. A lane's rule is
/// reach = its width, separation = twice it (docs/scenario-format.md); the Python twin is
/// dse.util.polyline.self_overlap. O(N^2) in the points: a load-time check.
std::optional<SelfOverlap> self_overlap(const Polyline& line, double reach_m, double separation_m);

/// Wraps an angle to (-pi, pi].
double wrap_angle(double angle);

}  // namespace dse
