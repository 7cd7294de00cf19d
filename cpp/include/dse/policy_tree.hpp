// The policy set as a tree: 4 control points x (steering angle, acceleration). Children are
// sampled around their parent within the vehicle's dynamic limits; a policy is a root-to-leaf
// path, and shared prefixes are stored (and rolled out) once.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "dse/types.hpp"
#include "dse/vehicle_model.hpp"

namespace dse {

/// Most policies a tree may hold: a sanity cap on memory (the leaf level's states alone are
/// ~1.2 GB at this size with a 5 s / 0.1 s horizon: P x 12 steps x 6 floats).
inline constexpr int kMaxPolicies = 1 << 22;
/// Most integration steps a horizon may have (horizon_s / dt_s: 100 s at 0.1 s), and most
/// policy-steps P x N: the leaf states' memory of kMaxPolicies over the default 50 steps.
inline constexpr int kMaxSteps = 1000;
inline constexpr long long kMaxPolicySteps = 50LL * kMaxPolicies;

struct PolicyTreeParams {
  /// Children per node at each of the 4 levels; P = product. Each must be >= 1.
  std::array<int, kNumControlPoints> branching{16, 16, 8, 8};
  double horizon_s{5.0};  ///< Must be positive.
  double dt_s{0.1};       ///< Integration step; must be positive, horizon / dt >= 4 steps.
  uint64_t seed{0};       ///< Sampling seed: equal seeds, states and times give equal sets.
  bool jitter{true};      ///< Stratified jitter inside each sampling cell (false: cell centres).
  /// Steering samples are spaced as |u|^c on either side of the parent's command (clamped into
  /// the feasible interval), u in [0, 1], the cells shared between the two sides in proportion
  /// to their widths: c = 1 is uniform over the feasible interval, c > 1 puts more policies near
  /// "keep steering" (lane following) while still reaching the interval's ends; a command the
  /// limits clamp (a noisy measured steering beyond the lateral limit) spreads every sample
  /// over the open side instead of stacking half of them on the limit. Must be >= 1.
  double steer_concentration{3.0};
  /// The same spacing for the acceleration samples around the parent's command. Must be >= 1.
  double accel_concentration{2.0};
  void validate() const;
  int num_policies() const;
  int num_steps() const;
  /// A branching whose product is `policies` (a power of two from 16 to 2^20), spread over the
  /// levels with the most children first. Throws std::invalid_argument otherwise.
  static std::array<int, kNumControlPoints> branching_for(int policies);
};

/// Layout and storage of one planning cycle's tree. Sized once; reused every cycle.
class PolicyTree {
 public:
  PolicyTree(const PolicyTreeParams& params, const VehicleParams& vehicle);

  const PolicyTreeParams& params() const { return params_; }
  int num_policies() const { return level_size_[kNumControlPoints - 1]; }
  int num_steps() const { return num_steps_; }
  int level_size(int level) const { return level_size_[level]; }
  /// First step (1-based: step k ends at time k * dt) and number of steps of a level's segment.
  int segment_begin(int level) const { return seg_begin_[level]; }
  int segment_steps(int level) const { return seg_steps_[level]; }
  double segment_duration_s(int level) const { return seg_steps_[level] * params_.dt_s; }
  int parent(int level, int node) const { return node / params_.branching[level]; }

  /// Samples the `branching[level]` children controls of one node into
  /// controls(level)[2 * first_child ...]. `steer0`, `accel0`: the parent's control (the root's
  /// state for level 0); `speed_mps`: the parent's end speed. Deterministic in (seed, cycle_key,
  /// level, parent). With 8 or more children, one of them (steering cell ns/2, acceleration cell 0)
  /// is the emergency brake: the parent's steering and the deceleration the physical jerk limit
  /// reaches in the segment.
  void sample_children(int level, int parent, double steer0, double accel0, double speed_mps,
                       uint64_t cycle_key);

  /// Node controls (steer, accel) of a level, 2 floats per node.
  float* controls(int level) { return controls_[level].data(); }
  const float* controls(int level) const { return controls_[level].data(); }
  /// States after each step of a node's segment: segment_steps(level) rows of kStateDim floats.
  float* states(int level, int node) {
    return states_[level].data() + static_cast<size_t>(node) * seg_steps_[level] * kStateDim;
  }
  const float* states(int level, int node) const {
    return states_[level].data() + static_cast<size_t>(node) * seg_steps_[level] * kStateDim;
  }

  /// The 8 actions of policy `leaf`: (steer_1, accel_1, ..., steer_4, accel_4).
  void actions(int leaf, float* out) const;
  /// The policy's states at steps 0..num_steps (row 0 = root), (num_steps + 1) x kStateDim.
  void policy_states(int leaf, const VehicleState& root, float* out) const;

 private:
  PolicyTreeParams params_;
  VehicleParams vehicle_;
  int num_steps_{0};
  std::array<int, kNumControlPoints> level_size_{};
  std::array<int, kNumControlPoints> seg_begin_{};
  std::array<int, kNumControlPoints> seg_steps_{};
  std::array<int, kNumControlPoints> steer_cells_{};
  std::array<int, kNumControlPoints> accel_cells_{};
  std::array<std::vector<float>, kNumControlPoints> controls_;
  std::array<std::vector<float>, kNumControlPoints> states_;
};

}  // namespace dse
