// The vehicle's footprint and the contact checks built on it: oriented boxes, their overlap with
// each other and with road-boundary segments, the circles that cover a box (what the planner
// checks against its distance maps), and the contacts and time to collision of a whole drive
// among recorded road users (what the closed-loop evaluation scores).
#pragma once

#include <array>
#include <cmath>
#include <limits>
#include <vector>

#include "dse/geometry.hpp"
#include "dse/scenario.hpp"
#include "dse/types.hpp"
#include "dse/vehicle_model.hpp"

namespace dse {

/// An oriented rectangle: centre, heading (unit vector) and half extents along / across it.
struct OrientedBox {
  double cx{0.0}, cy{0.0};
  double cos_yaw{1.0}, sin_yaw{0.0};
  double half_length{0.0}, half_width{0.0};
  static OrientedBox make(double cx, double cy, double yaw, double length_m, double width_m);
  /// The corners, counter-clockwise from the front left.
  std::array<Point2, 4> corners() const;
  /// Radius of the circle around the centre that holds the box (half its diagonal).
  double bounding_radius() const;
};

/// True when the boxes overlap or touch (separating-axis test on the four edge normals; a gap of
/// exactly zero is contact).
bool boxes_overlap(const OrientedBox& a, const OrientedBox& b);

/// True when the segment [p, q] meets the box (inside, crossing or touching it).
bool box_meets_segment(const OrientedBox& box, const Point2& p, const Point2& q);

/// What a clearance at the box centre leaves to check. A road boundary (or object) at distance
/// `clearance` from the centre leaves the circle of that radius free, which covers the box's
/// middle |x| <= sqrt(clearance^2 - half_width^2); each end piece beyond it is covered by one
/// circle at +-offset along the heading with `radius` (the piece's half diagonal). The box is
/// free of contact when both end circles are clear; `contact` (clearance <= half_width: the
/// centre's own inscribed circle touches) and `clear` (clearance >= half the box's diagonal)
/// need no further lookup. The end circles over-cover the box's sides by radius - half_width:
/// 0.09 m for a 4.5 x 1.8 m car centred in a 3.5 m lane beside a curb.
struct EndCircles {
  bool contact{false};
  bool clear{false};
  double offset{0.0};
  double radius{0.0};
};
/// Inline: the planner's footprint check calls it twice per rollout step.
inline EndCircles end_circles(double clearance, double half_length, double half_width) {
  EndCircles out;
  if (!(clearance > half_width)) {  // NaN counts as contact
    out.contact = true;
    return out;
  }
  if (clearance * clearance >= half_length * half_length + half_width * half_width) {
    out.clear = true;
    return out;
  }
  const double middle = std::sqrt(clearance * clearance - half_width * half_width);
  const double piece = half_length - middle;
  out.offset = half_length - 0.5 * piece;
  // sqrt, not hypot: neither term can overflow, and hypot was 5 % of a planning cycle.
  out.radius = std::sqrt(0.25 * piece * piece + half_width * half_width);
  return out;
}

/// The ego's box at state `s` (rear axle reference): centred wheelbase / 2 ahead of the axle.
OrientedBox vehicle_box(const VehicleState& s, const VehicleParams& vehicle);

/// One contact of a drive's footprint with a road user.
struct UserContact {
  int step{0};  ///< index of the drive sample
  int user{0};  ///< index into the scenario's road_users
};

/// The contacts of a drive (samples at times `t` with rear-axle states `states`) with the
/// scenario: per sample, whether the ego box meets a road boundary or a static object, every
/// (sample, road user) pair whose boxes overlap (road users at their recorded state at that
/// time, interpolated), and the time to collision: the first time within `ttc_horizon_s` (0.1 s
/// steps) at which the ego box and a road user's, both moved on at constant velocity along their
/// headings, overlap (infinity when none; not computed while the ego stands, nor for a user
/// already in contact or behind the ego's rear bumper).
struct DriveContacts {
  std::vector<uint8_t> curb;    ///< (T) the box meets a road boundary
  std::vector<uint8_t> object;  ///< (T) the box overlaps a static object
  std::vector<UserContact> users;
  std::vector<double> ttc_s;  ///< (T)
};

/// Throws std::invalid_argument when `t` and `states` differ in length, a value is not finite,
/// or the horizon is negative or not finite.
DriveContacts drive_contacts(const Scenario& scenario, const std::vector<double>& t,
                             const std::vector<VehicleState>& states, const VehicleParams& vehicle,
                             double ttc_horizon_s = 3.0, double stop_speed_mps = 0.05);

}  // namespace dse
