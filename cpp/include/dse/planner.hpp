// One planning cycle: sample the policy tree, roll it out, integrate the 15 PI features, mark
// invalid policies, value them with -theta . f and pick the optimal one. Deterministic for a
// seed (whatever the thread count), threaded, anytime under a deadline, allocation-free per cycle
// once constructed (except a cycle that rasterises a feature-map window itself, OpenCV allocates
// there: with prefetch_maps only when the window built ahead was not the one it needed), and it
// never throws on bad input: it reports a status.
#pragma once

#include <Eigen/Core>
#include <array>
#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include "dse/feature_maps.hpp"
#include "dse/features.hpp"
#include "dse/policy_tree.hpp"
#include "dse/predictor.hpp"
#include "dse/scenario.hpp"
#include "dse/thread_pool.hpp"
#include "dse/vehicle_model.hpp"

namespace dse {

namespace internal {
class MapPrefetcher;
}

/// Sibling policies the vectorised rollout rolls out together.
inline constexpr int kRolloutLanes = 8;

/// The rollout kernels. kScalar rolls one policy out at a time: the reference. The vectorised
/// kernels roll kRolloutLanes siblings out together in structure-of-arrays form that the
/// compiler vectorises, compiled for SSE2 (every x86-64 CPU) and for AVX2; they give the
/// scalar kernel's features, validity bits and states bit for bit (tests/cpp/planner_test.cpp),
/// only faster. kAuto: AVX2 where the CPU has it, else SSE2.
enum class RolloutKernel : int { kAuto = 0, kScalar = 1, kSse2 = 2, kAvx2 = 3 };
const char* to_string(RolloutKernel kernel);
/// True when this CPU can run `kernel` (kAvx2 needs AVX2; the others run everywhere).
bool cpu_supports(RolloutKernel kernel);

struct PlannerParams {
  PolicyTreeParams tree;
  VehicleParams vehicle;
  FeatureParams features;
  FeatureMapParams maps;
  int num_threads{2};       ///< Threads of the cycle, the caller's included; in [1, 64].
  double deadline_ms{0.0};  ///< Anytime budget per cycle; 0 = none, else positive.
  PredictionMode prediction{PredictionMode::kConstantVelocity};
  /// Build the next feature-map window on a background thread at the end of each cycle, at the
  /// placement the ego reaches next along the route, so that the cycle that needs it swaps it in
  /// instead of rasterising (PolicySet::map_prefetched). The features are identical either way
  /// (a window is a function of its placement); only where the time goes changes.
  bool prefetch_maps{true};
  /// Each rollout segment looks only at the predicted road users it can come within the
  /// proximity cutoff of (a bound on the ego's travel against each user's extent over the
  /// segment), not at every user at every step. The features are identical either way; false
  /// is the reference that tests and benchmarks compare with.
  bool cull_users{true};
  /// How the tree is rolled out (RolloutKernel): kAuto is the vectorised kernel for the widest
  /// instruction set this CPU has.
  RolloutKernel rollout{RolloutKernel::kAuto};
  /// Throws std::invalid_argument "<Params>: <field> must ..., got <value>".
  void validate() const;
};

enum class PlanStatus : int {
  kOk = 0,
  kNoValidPolicy = 1,  ///< every policy is invalid; optimal_index is the fallback
  kDeadline = 2,       ///< time ran out; the best policy evaluated so far
  kInvalidInput = 3,   ///< NaN/inf or negative in state or theta, wrong theta size
  kOffMap = 4,         ///< the state is outside the map window or too far from the route
};

const char* to_string(PlanStatus status);

/// Wall time of the cycle's parts, ms. Sampling, rollout and feature integration are one fused
/// pass over the tree (that is what makes shared prefixes cheap), so they share `rollout_ms`.
struct PlanTiming {
  /// The cycle's time on the feature-map window: its rebuild, or the wait for / swap-in of the
  /// prefetched one (0 when the window was reused).
  double map_ms{0.0};
  double rollout_ms{0.0};  ///< sampling + rollout + features + values
  double select_ms{0.0};   ///< argmax over valid policies
  double total_ms{0.0};
};

/// The result of one cycle. Arrays are row-major with P = number of policies.
struct PolicySet {
  RowMatrixXf features;        ///< (P, 15) float32 PI features
  RowMatrixXf actions;         ///< (P, 8) float32 (steer_1, accel_1, ..., steer_4, accel_4)
  std::vector<uint8_t> valid;  ///< (P) 1 valid, 0 invalid
  std::vector<uint8_t> invalid_reason;  ///< (P) InvalidReason bit mask
  std::vector<float> value;             ///< (P) -theta . f (-inf where not evaluated)
  int optimal_index{-1};  ///< argmax of value over valid policies; fallback: over all evaluated
  PlanStatus status{PlanStatus::kInvalidInput};
  std::string message;  ///< why, when status is not kOk
  int num_valid{0};
  int num_evaluated{0};
  double time_s{0.0};
  VehicleState state;          ///< the root state
  double route_s_m{0.0};       ///< route arc length of the root (vehicle centre)
  double lateral_m{0.0};       ///< signed offset of the root from the route centreline
  bool map_rebuilt{false};     ///< the cycle moved to a new feature-map window
  bool map_prefetched{false};  ///< ... built ahead on the prefetch thread (prefetch_maps)
  PlanTiming timing;
};

class Planner {
 public:
  /// Throws std::invalid_argument for invalid params or a scenario without a usable route.
  Planner(const Scenario& scenario, const PlannerParams& params);
  ~Planner();

  const PlannerParams& params() const { return params_; }
  int num_policies() const { return tree_.num_policies(); }
  int num_steps() const { return tree_.num_steps(); }
  /// The kernel that rolls the tree out (PlannerParams::rollout with kAuto resolved).
  RolloutKernel rollout_kernel() const { return kernel_; }
  const Scenario& scenario() const { return scenario_; }
  const Route& route() const { return route_; }
  const FeatureMaps& feature_maps() const { return maps_; }
  const PolicyTree& tree() const { return tree_; }

  /// Plans one cycle from `state` at scenario time `time_s` with weights `theta` (15, >= 0).
  /// Never throws; the returned reference stays valid until the next call.
  const PolicySet& plan(const VehicleState& state, const Eigen::Ref<const Eigen::VectorXd>& theta,
                        double time_s);
  /// Re-values the last cycle's set under other weights (the set does not depend on theta).
  const PolicySet& revalue(const Eigen::Ref<const Eigen::VectorXd>& theta);
  const PolicySet& last() const { return result_; }

  /// States of the last cycle's policies at steps 0..N: (len(indices), N + 1, 6) into `out`,
  /// row-major. Throws std::out_of_range for an index outside [0, P).
  void policy_states(const std::vector<int>& indices, float* out) const;

  /// Drops the route arc-length hint and the feature map, as after a teleport.
  void reset();
  /// Blocks until the map prefetch thread is idle (no-op without prefetch_maps). Results never
  /// depend on it; a test or a benchmark uses it to fix where the build time goes.
  void wait_for_prefetch();
  /// Windows built ahead on the prefetch thread so far (0 without prefetch_maps).
  int prefetched_windows() const;
  /// Replaces the other road users (e.g. a playback's recorded traffic).
  void set_road_users(std::vector<RoadUser> users) { scenario_.road_users = std::move(users); }

 private:
  struct Carry;
  struct Context;
  bool check_inputs(const VehicleState& state, const Eigen::Ref<const Eigen::VectorXd>& theta);
  void prepare_context(double time_s, float speed_limit0);
  /// Which predicted users the contact check covers (FeatureContext::user_checked).
  void mark_checked_users();
  /// Each predicted user's extent over each level's segment of the horizon (Context), for
  /// near_users.
  void bound_users();
  /// The predicted users that a rollout of `level` from `from` can come within their reach
  /// of (FeatureContext::user_reach2; the others add nothing to its proximity or contact), for the
  /// `count` sibling nodes from `first`: their indices, ascending, in thread `thread`'s list
  /// for the level; `n` is set to how many.
  const int* near_users(int level, int first, int count, const Carry& from, int thread, int& n);
  /// The cap of the reference speed per step (FeatureContext::ahead_s / ahead_v2) from the
  /// cycle's stop lines, predicted road users on the route ahead and `object_rear` (route s of
  /// the nearest static object's rear ahead; kNothingAheadM for none).
  void set_ahead(float object_rear);
  /// How deep a policy may overlap curbs and objects (FeatureContext::curb_allowance).
  void set_contact_allowance(const Point2& centre, double yaw, const float* ch);
  /// `users`, `num_users`: near_users' list for the node.
  void rollout(int level, int node, const Carry& from, Carry& to, const int* users, int num_users);
  void finish_leaf(int leaf, const Carry& carry);
  /// rollout of `count` (<= kRolloutLanes) consecutive sibling nodes from `first`, all from
  /// `from`, into to[0, count): the vectorised kernel (rollout_block_sse2 / _avx2, the same
  /// code compiled for each).
  void rollout_block(int level, int first, int count, const Carry& from, Carry* to,
                     const int* users, int num_users);
  void rollout_block_sse2(int level, int first, int count, const Carry& from, Carry* to,
                          const int* users, int num_users);
  void rollout_block_avx2(int level, int first, int count, const Carry& from, Carry* to,
                          const int* users, int num_users);
  /// The tree walk over blocks of siblings (every kernel) on pool thread `thread`: `carries`
  /// holds kRolloutLanes carries per level.
  void descend_block(int level, int first, int count, const Carry& parent, Carry* carries,
                     int thread);
  void evaluate_unit(int unit, int thread);
  void select();
  /// Asks the prefetch thread for the first window placement that differs from the current
  /// window's along the chosen policy's path, then the route ahead of the root's point `fp`.
  void request_prefetch(const FrenetPoint& fp);

  Scenario scenario_;
  PlannerParams params_;
  Route route_;
  FeatureMaps maps_;
  PolicyTree tree_;
  Predictor predictor_;
  std::unique_ptr<ThreadPool> pool_;
  std::unique_ptr<Context> ctx_;
  std::vector<Carry> level0_;
  PolicySet result_;
  Eigen::VectorXd theta_;
  double s_hint_{-1.0};
  RolloutKernel kernel_{RolloutKernel::kScalar};
  std::vector<float> plan_states_;  // the chosen policy's states, for the prefetch's guess
  // Last: its thread reads scenario_.road and route_, so it stops before they are destroyed.
  std::unique_ptr<internal::MapPrefetcher> prefetch_;
};

}  // namespace dse
