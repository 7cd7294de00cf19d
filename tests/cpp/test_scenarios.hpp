// Small scenarios built in code for the C++ tests, and helpers to read a planner's policy set.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "dse/features.hpp"
#include "dse/planner.hpp"
#include "dse/scenario.hpp"

namespace dse::test {

inline std::string data_path(const std::string& name) {
  return std::string(DSE_TEST_DATA_DIR) + "/" + name;
}

/// The whole file at `path` ("" if it cannot be read).
inline std::string read_text(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::stringstream buffer;
  buffer << in.rdbuf();
  return buffer.str();
}

/// A straight road along +x (y = 0), one route lane with id 1. Nothing else unless added.
struct StraightRoad {
  double length_m{300.0};
  double width_m{3.5};
  double speed_limit_mps{10.0};
  std::vector<Boundary> boundaries;
  std::vector<StopLine> stop_lines;
  std::vector<StaticObject> objects;
  std::vector<RoadUser> users;

  /// Adds a curb along y = `y`.
  StraightRoad& curb(double y) {
    boundaries.push_back(
        {static_cast<int>(boundaries.size()) + 1, Polyline({{0.0, y}, {length_m, y}})});
    return *this;
  }
  /// Adds a stop line at arc length `s` of lane 1 with a light that is always red (or, with
  /// `red` false, always green).
  StraightRoad& stop_line(double s, bool red = true) {
    TrafficLight light;
    light.cycle_s = 60.0;
    light.green_s = red ? 0.0 : 60.0;
    light.yellow_s = 0.0;
    stop_lines.push_back({static_cast<int>(stop_lines.size()) + 1, 1, s, light});
    return *this;
  }
  StraightRoad& object(double x, double y, double length, double width) {
    objects.push_back({static_cast<int>(objects.size()) + 1, x, y, 0.0, length, width});
    return *this;
  }

  Scenario build(const VehicleState& ego) const {
    std::vector<Point2> pts;
    for (double x = 0.0; x <= length_m + 1e-9; x += 10.0) pts.emplace_back(x, 0.0);
    Lane lane;
    lane.id = 1;
    lane.centerline = Polyline(pts);
    lane.width_m = width_m;
    lane.speed_limit_mps = speed_limit_mps;
    Scenario sc;
    sc.name = "straight-in-code";
    sc.road = RoadModel({lane}, boundaries, stop_lines, objects);
    sc.route_lanes = {1};
    sc.ego = ego;
    sc.road_users = users;
    return sc;
  }
};

inline VehicleState state_at(double x, double y, double v, double yaw = 0.0, double steer = 0.0) {
  VehicleState s;
  s.x = x;
  s.y = y;
  s.yaw = yaw;
  s.v = v;
  s.steer = steer;
  return s;
}

/// Parameters that make a small tree predictable: cell centres (no jitter), symmetric
/// acceleration limits (a single child of a node at a = 0 keeps a = 0), one thread.
inline PlannerParams analytic_params(std::array<int, kNumControlPoints> branching = {1, 1, 1, 1}) {
  PlannerParams p;
  p.tree.branching = branching;
  p.tree.jitter = false;
  p.vehicle.min_accel_mps2 = -3.0;
  p.vehicle.max_accel_mps2 = 3.0;
  p.num_threads = 1;
  return p;
}

inline Eigen::VectorXd theta_default() {
  const auto t = default_theta();
  return Eigen::Map<const Eigen::VectorXd>(t.data(), kNumFeatures);
}

/// The discount weights gamma^(k dt) dt summed over steps k in [k_begin, k_end].
inline double weight_sum(const PlannerParams& p, int k_begin, int k_end) {
  double sum = 0.0;
  for (int k = k_begin; k <= k_end; ++k) {
    sum += std::pow(p.features.discount_per_s, k * p.tree.dt_s) * p.tree.dt_s;
  }
  return sum;
}
inline double weight_sum(const PlannerParams& p) { return weight_sum(p, 1, p.tree.num_steps()); }
inline double weight(const PlannerParams& p, int k) { return weight_sum(p, k, k); }

/// States of policy `index` of the planner's last set: (N + 1) rows of x, y, yaw, v, a, steer.
inline RowMatrixXd policy_states(const Planner& planner, int index) {
  std::vector<float> buf(static_cast<size_t>(planner.num_steps() + 1) * kStateDim);
  planner.policy_states({index}, buf.data());
  RowMatrixXd out(planner.num_steps() + 1, kStateDim);
  for (int k = 0; k <= planner.num_steps(); ++k) {
    for (int c = 0; c < kStateDim; ++c) out(k, c) = buf[static_cast<size_t>(k) * kStateDim + c];
  }
  return out;
}

/// Vehicle centre (rear axle + wheelbase / 2 along the heading) of a state row.
inline Point2 centre_of(const RowMatrixXd& states, int k, double wheelbase_m) {
  const double c = 0.5 * wheelbase_m;
  return {states(k, 0) + c * std::cos(states(k, 2)), states(k, 1) + c * std::sin(states(k, 2))};
}

/// The policy whose actions are closest (max norm) to `actions`.
inline int find_policy(const PolicySet& set, const std::array<float, kNumActions>& actions) {
  int best = -1;
  float best_err = 1e30f;
  for (int i = 0; i < set.actions.rows(); ++i) {
    float err = 0.0f;
    for (int j = 0; j < kNumActions; ++j)
      err = std::max(err, std::abs(set.actions(i, j) - actions[j]));
    if (err < best_err) {
      best_err = err;
      best = i;
    }
  }
  return best;
}

}  // namespace dse::test
