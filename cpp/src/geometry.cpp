#include "dse/geometry.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "dse/types.hpp"

namespace dse {

Polyline::Polyline(std::vector<Point2> points) : points_(std::move(points)) {
  if (points_.size() < 2) {
    throw std::invalid_argument("Polyline(): needs at least 2 points, got " +
                                std::to_string(points_.size()));
  }
  s_.resize(points_.size());
  s_[0] = 0.0;
  for (size_t i = 0; i < points_.size(); ++i) {
    if (!points_[i].allFinite()) {
      throw std::invalid_argument("Polyline(): point " + std::to_string(i) +
                                  " must be finite, got (" + format_value(points_[i].x()) + ", " +
                                  format_value(points_[i].y()) + ")");
    }
    if (i > 0) {
      const double ds = (points_[i] - points_[i - 1]).norm();
      if (ds <= 1e-9) {
        throw std::invalid_argument("Polyline(): points " + std::to_string(i - 1) + " and " +
                                    std::to_string(i) + " coincide");
      }
      s_[i] = s_[i - 1] + ds;
    }
  }
}

FrenetPoint Polyline::project(const Point2& p) const {
  return project(p, -std::numeric_limits<double>::infinity(),
                 std::numeric_limits<double>::infinity());
}

FrenetPoint Polyline::project(const Point2& p, double s_min, double s_max) const {
  FrenetPoint best;
  double best_d2 = std::numeric_limits<double>::infinity();
  const size_t first = s_min <= 0.0 ? 0 : static_cast<size_t>(segment_at(s_min));
  for (size_t i = first; i + 1 < points_.size() && s_[i] <= s_max; ++i) {
    const Point2 a = points_[i];
    const Point2 ab = points_[i + 1] - a;
    const double len2 = ab.squaredNorm();
    const double u = std::clamp((p - a).dot(ab) / len2, 0.0, 1.0);
    const Point2 foot = a + u * ab;
    const double d2 = (p - foot).squaredNorm();
    if (d2 < best_d2) {
      best_d2 = d2;
      const double cross = ab.x() * (p - a).y() - ab.y() * (p - a).x();
      best.s = s_[i] + u * std::sqrt(len2);
      best.d = std::copysign(std::sqrt(d2), cross);
      best.yaw = std::atan2(ab.y(), ab.x());
      best.segment = static_cast<int>(i);
    }
  }
  if (!std::isfinite(best_d2) && std::isfinite(s_min)) return project(p);  // empty range
  return best;
}

int Polyline::segment_at(double s) const {
  const auto it = std::upper_bound(s_.begin(), s_.end(), s);
  const int i = static_cast<int>(it - s_.begin()) - 1;
  return std::clamp(i, 0, static_cast<int>(points_.size()) - 2);
}

Point2 Polyline::point_at(double s) const {
  s = std::clamp(s, 0.0, length());
  const int i = segment_at(s);
  const double u = (s - s_[i]) / (s_[i + 1] - s_[i]);
  return points_[i] + u * (points_[i + 1] - points_[i]);
}

double Polyline::heading_at(double s) const {
  const int i = segment_at(std::clamp(s, 0.0, length()));
  const Point2 ab = points_[i + 1] - points_[i];
  return std::atan2(ab.y(), ab.x());
}

double wrap_angle(double angle) {
  angle = std::fmod(angle + M_PI, 2.0 * M_PI);
  if (angle <= 0.0) angle += 2.0 * M_PI;
  return angle - M_PI;
}

std::optional<SelfOverlap> self_overlap(const Polyline& line, double reach_m, double separation_m) {
  const std::vector<Point2>& pts = line.points();
  const std::vector<double>& s = line.arc_length();
  if (pts.size() < 2 || line.length() <= separation_m) return std::nullopt;
  for (size_t i = 0; i < pts.size(); ++i) {
    for (size_t j = 0; j + 1 < pts.size(); ++j) {
      const Point2 ab = pts[j + 1] - pts[j];
      const double len = s[j + 1] - s[j];
      const double u = std::clamp((pts[i] - pts[j]).dot(ab) / (len * len), 0.0, 1.0);
      const double s_near = s[j] + u * len;
      if (std::abs(s_near - s[i]) <= separation_m) continue;
      const double d = (pts[i] - pts[j] - u * ab).norm();
      if (d < reach_m) return SelfOverlap{static_cast<int>(i), s[i], s_near, d};
    }
  }
  return std::nullopt;
}

}  // namespace dse
