#include "dse/footprint.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "dse/check.hpp"

namespace dse {

namespace {

// Half the box's extent along the unit axis (ux, uy).
inline double half_extent(const OrientedBox& b, double ux, double uy) {
  return b.half_length * std::abs(b.cos_yaw * ux + b.sin_yaw * uy) +
         b.half_width * std::abs(-b.sin_yaw * ux + b.cos_yaw * uy);
}

// True when the projections of the boxes on the unit axis (ux, uy) are apart.
inline bool separated(const OrientedBox& a, const OrientedBox& b, double ux, double uy) {
  const double d = std::abs((b.cx - a.cx) * ux + (b.cy - a.cy) * uy);
  return d > half_extent(a, ux, uy) + half_extent(b, ux, uy);
}

// Liang-Barsky: narrows [t0, t1] to where p + t d satisfies lo <= coordinate <= hi.
inline bool clip(double p, double d, double lo, double hi, double& t0, double& t1) {
  if (d == 0.0) return p >= lo && p <= hi;
  double a = (lo - p) / d, b = (hi - p) / d;
  if (a > b) std::swap(a, b);
  t0 = std::max(t0, a);
  t1 = std::min(t1, b);
  return t0 <= t1;
}

// The ego's samples and their time step must be usable.
void check_drive(const std::vector<double>& t, const std::vector<VehicleState>& states,
                 double ttc_horizon_s, double stop_speed_mps) {
  constexpr const char* kWhere = "drive_contacts()";
  if (t.size() != states.size()) {
    throw std::invalid_argument(std::string(kWhere) + ": t has " + std::to_string(t.size()) +
                                " samples, states " + std::to_string(states.size()));
  }
  for (size_t i = 0; i < t.size(); ++i) {
    require(std::isfinite(t[i]), kWhere, ("t[" + std::to_string(i) + "]").c_str(), "be finite",
            t[i]);
    validate_state(states[i], std::string(kWhere) + ": sample " + std::to_string(i));
  }
  require(std::isfinite(ttc_horizon_s) && ttc_horizon_s >= 0.0, kWhere, "ttc_horizon_s",
          "be finite and >= 0", ttc_horizon_s);
  require(std::isfinite(stop_speed_mps) && stop_speed_mps >= 0.0, kWhere, "stop_speed_mps",
          "be finite and >= 0", stop_speed_mps);
}

// The box moved `tau` seconds on at speed v along its heading.
inline OrientedBox advanced(const OrientedBox& b, double v, double tau) {
  OrientedBox out = b;
  out.cx += v * tau * b.cos_yaw;
  out.cy += v * tau * b.sin_yaw;
  return out;
}

constexpr double kTtcStepS = 0.1;

}  // namespace

OrientedBox OrientedBox::make(double cx, double cy, double yaw, double length_m, double width_m) {
  return {cx, cy, std::cos(yaw), std::sin(yaw), 0.5 * length_m, 0.5 * width_m};
}

std::array<Point2, 4> OrientedBox::corners() const {
  const Point2 c(cx, cy), u(cos_yaw, sin_yaw), v(-sin_yaw, cos_yaw);
  return {c + half_length * u + half_width * v, c - half_length * u + half_width * v,
          c - half_length * u - half_width * v, c + half_length * u - half_width * v};
}

double OrientedBox::bounding_radius() const { return std::hypot(half_length, half_width); }

bool boxes_overlap(const OrientedBox& a, const OrientedBox& b) {
  return !(separated(a, b, a.cos_yaw, a.sin_yaw) || separated(a, b, -a.sin_yaw, a.cos_yaw) ||
           separated(a, b, b.cos_yaw, b.sin_yaw) || separated(a, b, -b.sin_yaw, b.cos_yaw));
}

bool box_meets_segment(const OrientedBox& box, const Point2& p, const Point2& q) {
  // The segment in the box's frame, clipped against the box.
  const double px = p.x() - box.cx, py = p.y() - box.cy;
  const double dx = q.x() - p.x(), dy = q.y() - p.y();
  const double lx = px * box.cos_yaw + py * box.sin_yaw;
  const double ly = -px * box.sin_yaw + py * box.cos_yaw;
  const double ldx = dx * box.cos_yaw + dy * box.sin_yaw;
  const double ldy = -dx * box.sin_yaw + dy * box.cos_yaw;
  double t0 = 0.0, t1 = 1.0;
  return clip(lx, ldx, -box.half_length, box.half_length, t0, t1) &&
         clip(ly, ldy, -box.half_width, box.half_width, t0, t1);
}

OrientedBox vehicle_box(const VehicleState& s, const VehicleParams& vehicle) {
  const double c = vehicle.center_offset_m();
  return OrientedBox::make(s.x + c * std::cos(s.yaw), s.y + c * std::sin(s.yaw), s.yaw,
                           vehicle.length_m, vehicle.width_m);
}

DriveContacts drive_contacts(const Scenario& scenario, const std::vector<double>& t,
                             const std::vector<VehicleState>& states, const VehicleParams& vehicle,
                             double ttc_horizon_s, double stop_speed_mps) {
  check_drive(t, states, ttc_horizon_s, stop_speed_mps);
  const size_t n = t.size();
  DriveContacts out;
  out.curb.assign(n, 0);
  out.object.assign(n, 0);
  out.ttc_s.assign(n, std::numeric_limits<double>::infinity());
  std::vector<std::array<Point2, 2>> segments;
  for (const Boundary& b : scenario.road.boundaries()) {
    const auto& pts = b.points.points();
    for (size_t i = 0; i + 1 < pts.size(); ++i) segments.push_back({pts[i], pts[i + 1]});
  }
  std::vector<OrientedBox> objects;
  for (const StaticObject& o : scenario.road.objects()) {
    objects.push_back(OrientedBox::make(o.x, o.y, o.yaw, o.length_m, o.width_m));
  }
  const std::vector<RoadUser>& users = scenario.road_users;
  const int ttc_steps = static_cast<int>(std::floor(ttc_horizon_s / kTtcStepS + 1e-9));
  for (size_t i = 0; i < n; ++i) {
    const OrientedBox ego = vehicle_box(states[i], vehicle);
    const double r_ego = ego.bounding_radius();
    for (const auto& seg : segments) {
      // Quick reject: the segment's bounding box is farther than the box's radius.
      const Point2 lo = seg[0].cwiseMin(seg[1]), hi = seg[0].cwiseMax(seg[1]);
      if (ego.cx + r_ego < lo.x() || ego.cx - r_ego > hi.x() || ego.cy + r_ego < lo.y() ||
          ego.cy - r_ego > hi.y()) {
        continue;
      }
      if (box_meets_segment(ego, seg[0], seg[1])) {
        out.curb[i] = 1;
        break;
      }
    }
    for (const OrientedBox& o : objects) {
      if (boxes_overlap(ego, o)) {
        out.object[i] = 1;
        break;
      }
    }
    const bool moving = states[i].v >= stop_speed_mps;
    for (size_t u = 0; u < users.size(); ++u) {
      RoadUserSample s;
      if (!users[u].state_at(t[i], &s)) continue;
      const OrientedBox other =
          OrientedBox::make(s.x, s.y, s.yaw, users[u].length_m, users[u].width_m);
      const double reach = r_ego + other.bounding_radius();
      const double dx = other.cx - ego.cx, dy = other.cy - ego.cy;
      const double d2 = dx * dx + dy * dy;
      if (d2 <= reach * reach && boxes_overlap(ego, other)) {
        out.users.push_back({static_cast<int>(i), static_cast<int>(u)});
        continue;
      }
      // Time to collision, both moved on at constant velocity; a user behind the ego's rear
      // bumper is the follower's business.
      if (!moving || ttc_steps == 0) continue;
      if (dx * ego.cos_yaw + dy * ego.sin_yaw < -ego.half_length) continue;
      const double travel = (states[i].v + std::abs(s.v)) * ttc_steps * kTtcStepS;
      if (d2 > (reach + travel) * (reach + travel)) continue;
      for (int k = 1; k <= ttc_steps; ++k) {
        const double tau = k * kTtcStepS;
        if (tau >= out.ttc_s[i]) break;
        if (boxes_overlap(advanced(ego, states[i].v, tau), advanced(other, s.v, tau))) {
          out.ttc_s[i] = tau;
          break;
        }
      }
    }
  }
  return out;
}

}  // namespace dse
