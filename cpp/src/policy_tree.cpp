#include "dse/policy_tree.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "dse/check.hpp"

namespace dse {

namespace {

uint64_t splitmix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// Uniform in [0, 1) from a 64-bit state, advancing it.
double uniform(uint64_t& state) {
  state = splitmix64(state);
  return static_cast<double>(state >> 11) * 0x1.0p-53;
}

// A stratified position `u` in [0, 1) of one of `cells` samples, placed in [lo, hi] around
// `mid` with spacing |.|^c: the cells are shared between the two sides of `mid` in proportion
// to the sides' widths, so the sampling density is continuous at `mid` and a centre at an end
// of the interval (a parent command the limits clamp) puts every cell on the open side instead
// of half of them onto the end. One cell keeps the symmetric split (its centre is `mid`).
double spaced(double u, int cells, double mid, double lo, double hi, double c) {
  const double below = mid - lo, above = hi - mid, width = below + above;
  if (!(width > 0.0)) return mid;
  const double split = cells >= 2 ? below / width : 0.5;
  if (u < split) return mid - std::pow((split - u) / split, c) * below;
  return mid + std::pow((u - split) / (1.0 - split), c) * above;
}

// The interval [lo, hi] intersected with [lim_lo, lim_hi]; when they do not meet, the point of
// [lo, hi] nearest the limits (the rate limit wins: it is physical).
void intersect(double& lo, double& hi, double lim_lo, double lim_hi) {
  const double a = std::max(lo, lim_lo), b = std::min(hi, lim_hi);
  if (a <= b) {
    lo = a;
    hi = b;
  } else {
    lo = hi = (hi < lim_lo) ? hi : lo;
  }
}

}  // namespace

void PolicyTreeParams::validate() const {
  constexpr const char* kWhere = "PolicyTreeParams";
  for (int k = 0; k < kNumControlPoints; ++k) {
    require_int(branching[k] >= 1, kWhere, "branching[" + std::to_string(k) + "]", "be >= 1",
                branching[k]);
  }
  require(horizon_s > 0.0, kWhere, "horizon_s", "be positive", horizon_s);
  require(dt_s > 0.0, kWhere, "dt_s", "be positive", dt_s);
  require(steer_concentration >= 1.0, kWhere, "steer_concentration", "be >= 1",
          steer_concentration);
  require(accel_concentration >= 1.0, kWhere, "accel_concentration", "be >= 1",
          accel_concentration);
  // In double before num_steps() rounds to int: 1e6 / 0.1 must be refused, not overflow.
  const double steps = std::round(horizon_s / dt_s);
  require_int(steps <= kMaxSteps, kWhere, "horizon_s / dt_s",
              "give at most " + std::to_string(kMaxSteps) + " steps",
              static_cast<long long>(std::min(steps, 9e18)));
  require_int(num_steps() >= kNumControlPoints, kWhere, "horizon_s / dt_s",
              "give at least " + std::to_string(kNumControlPoints) + " steps", num_steps());
  // In double: four ints can overflow any integer type.
  double policies = 1.0;
  for (int b : branching) policies *= b;
  require_int(policies <= kMaxPolicies, kWhere, "branching",
              "give at most " + std::to_string(kMaxPolicies) + " policies",
              static_cast<long long>(std::min(policies, 9e18)));
  require_int(policies * steps <= static_cast<double>(kMaxPolicySteps), kWhere, "policies x steps",
              "be at most " + std::to_string(kMaxPolicySteps) + " (the states of " +
                  std::to_string(kMaxPolicies) + " policies over 50 steps)",
              static_cast<long long>(policies * steps));
}

int PolicyTreeParams::num_policies() const {
  return branching[0] * branching[1] * branching[2] * branching[3];
}

int PolicyTreeParams::num_steps() const { return static_cast<int>(std::lround(horizon_s / dt_s)); }

std::array<int, kNumControlPoints> PolicyTreeParams::branching_for(int policies) {
  if (policies < 16 || policies > (1 << 20) || (policies & (policies - 1)) != 0) {
    throw std::invalid_argument(
        "PolicyTreeParams::branching_for(): policies must be a power of two in [16, 1048576], "
        "got " +
        std::to_string(policies));
  }
  int bits = 0;
  while ((1 << bits) < policies) ++bits;
  std::array<int, kNumControlPoints> b{};
  for (int k = 0; k < kNumControlPoints; ++k) {
    // Earlier levels get the larger share: they shape the whole horizon.
    const int share = (bits + kNumControlPoints - 1 - k) / kNumControlPoints;
    b[k] = 1 << share;
  }
  return b;
}

PolicyTree::PolicyTree(const PolicyTreeParams& params, const VehicleParams& vehicle)
    : params_(params), vehicle_(vehicle) {
  params_.validate();
  vehicle_.validate();
  num_steps_ = params_.num_steps();
  int size = 1;
  for (int k = 0; k < kNumControlPoints; ++k) {
    size *= params_.branching[k];
    level_size_[k] = size;
    seg_begin_[k] = 1 + (k * num_steps_) / kNumControlPoints;
    seg_steps_[k] =
        ((k + 1) * num_steps_) / kNumControlPoints - (k * num_steps_) / kNumControlPoints;
    // Factor the branching into a steering x acceleration grid, steering getting the larger
    // factor: lateral variety matters most for matching human paths.
    const int b = params_.branching[k];
    int a_cells = 1;
    for (int d = 1; d * d <= b; ++d) {
      if (b % d == 0) a_cells = d;
    }
    accel_cells_[k] = a_cells;
    steer_cells_[k] = b / a_cells;
    controls_[k].assign(2 * static_cast<size_t>(size), 0.0f);
    states_[k].assign(static_cast<size_t>(size) * seg_steps_[k] * kStateDim, 0.0f);
  }
}

void PolicyTree::sample_children(int level, int parent, double steer0, double accel0,
                                 double speed_mps, uint64_t cycle_key) {
  const double T = segment_duration_s(level);
  const VehicleParams& vp = vehicle_;
  // Acceleration: within the sampling jerk of the parent's value and the absolute limits.
  double a_lo = accel0 - vp.sample_jerk_mps3 * T, a_hi = accel0 + vp.sample_jerk_mps3 * T;
  intersect(a_lo, a_hi, vp.min_accel_mps2, vp.max_accel_mps2);
  // Steering: within the rate limit, the steering limit and the lateral acceleration the
  // sampler aims at for the parent's speed (the distribution conditioned on dynamics).
  const double v = std::max(speed_mps, 1.0);
  const double lat_limit = std::atan(vp.wheelbase_m * vp.sample_lat_accel_mps2 / (v * v));
  const double steer_limit = std::min(vp.max_steer_rad, lat_limit);
  double s_lo = steer0 - vp.max_steer_rate_radps * T, s_hi = steer0 + vp.max_steer_rate_radps * T;
  intersect(s_lo, s_hi, -steer_limit, steer_limit);

  uint64_t rng =
      splitmix64(params_.seed ^ splitmix64(cycle_key) ^ (static_cast<uint64_t>(level) << 56) ^
                 splitmix64(static_cast<uint64_t>(parent) + 0x51ed27ULL));
  const int ns = steer_cells_[level], na = accel_cells_[level];
  float* out = controls_[level].data() + 2 * static_cast<size_t>(parent) * params_.branching[level];
  // The steering grid's centre is the parent's command clamped into the feasible interval.
  const double s_mid = std::clamp(steer0, s_lo, s_hi);
  const double a_mid = std::clamp(accel0, a_lo, a_hi);
  const double c = params_.steer_concentration, ca = params_.accel_concentration;
  for (int i = 0; i < ns; ++i) {
    for (int j = 0; j < na; ++j) {
      const double us = (i + (params_.jitter ? uniform(rng) : 0.5)) / ns;  // in [0, 1)
      const double ua = (j + (params_.jitter ? uniform(rng) : 0.5)) / na;
      *out++ = static_cast<float>(spaced(us, ns, s_mid, s_lo, s_hi, c));
      *out++ = static_cast<float>(spaced(ua, na, a_mid, a_lo, a_hi, ca));
    }
  }
  // One child always brakes as hard as the physical jerk allows, keeping the steering: a stop
  // (red light, obstacle) stays feasible even where the sampling range is too gentle for it.
  if (params_.branching[level] >= 8) {
    float* brake = controls_[level].data() +
                   2 * (static_cast<size_t>(parent) * params_.branching[level] + (ns / 2) * na);
    brake[0] = static_cast<float>(s_mid);
    brake[1] = static_cast<float>(std::max(vp.min_accel_mps2, accel0 - vp.max_jerk_mps3 * T));
  }
}

void PolicyTree::actions(int leaf, float* out) const {
  int node = leaf;
  for (int k = kNumControlPoints - 1; k >= 0; --k) {
    out[2 * k] = controls_[k][2 * static_cast<size_t>(node)];
    out[2 * k + 1] = controls_[k][2 * static_cast<size_t>(node) + 1];
    node = parent(k, node);
  }
}

void PolicyTree::policy_states(int leaf, const VehicleState& root, float* out) const {
  const float row0[kStateDim] = {static_cast<float>(root.x),   static_cast<float>(root.y),
                                 static_cast<float>(root.yaw), static_cast<float>(root.v),
                                 static_cast<float>(root.a),   static_cast<float>(root.steer)};
  std::copy(row0, row0 + kStateDim, out);
  std::array<int, kNumControlPoints> nodes{};
  int node = leaf;
  for (int k = kNumControlPoints - 1; k >= 0; --k) {
    nodes[k] = node;
    node = parent(k, node);
  }
  for (int k = 0; k < kNumControlPoints; ++k) {
    const float* s = states(k, nodes[k]);
    std::copy(s, s + static_cast<size_t>(seg_steps_[k]) * kStateDim,
              out + static_cast<size_t>(seg_begin_[k]) * kStateDim);
  }
}

}  // namespace dse
