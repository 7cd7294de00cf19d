// Receding-horizon closed-loop driving: plan, execute the optimal policy for one cycle, repeat.
#pragma once

#include <functional>
#include <vector>

#include "dse/planner.hpp"
#include "dse/reward_model.hpp"
#include "dse/situation.hpp"

namespace dse {

struct ClosedLoopParams {
  int cycles{100};                ///< Maximum number of cycles; >= 1.
  double cycle_s{0.1};            ///< Planning period (10 Hz); a multiple of the tree's dt.
  double start_time_s{0.0};       ///< Scenario time of the first cycle.
  double stop_before_end_m{8.0};  ///< Stop once the vehicle centre is this close to the route end.
  SituationParams situation;      ///< The online rule labelling each cycle (per-situation models).
  void validate(double dt_s) const;
};

/// One cycle of a closed-loop drive.
struct CycleRecord {
  int cycle{0};
  double time_s{0.0};
  VehicleState state;  ///< state at the start of the cycle (where it planned from)
  PlanStatus status{PlanStatus::kOk};
  int optimal_index{-1};
  float value{0.0f};
  int num_valid{0};
  bool fallback_brake{false};  ///< no valid policy to execute: braked instead
  bool map_rebuilt{false};
  bool map_prefetched{false};  ///< the new window came from the prefetch thread
  double route_s_m{0.0};
  double lateral_m{0.0};
  PlanTiming timing;
  std::array<double, kNumFeatures> theta{};       ///< the weights this cycle planned with
  RewardStatus reward_status{RewardStatus::kOk};  ///< of the inference that produced `theta`
  double inference_ms{0.0};  ///< the reward model's inference after this cycle (next theta)
  int situation{4};          ///< the online label of the cycle (SituationRule: map + past)
  int segment_situation{0};  ///< the scenario segment's label there (analysis only; 0: none)
};

/// Drives from `start` under fixed weights `theta` until `cycles` cycles or the route end. When a
/// cycle yields no valid policy (none valid, invalid input, off the map), it never executes an
/// invalid one: it brakes towards the minimum acceleration at the physical jerk limit with the
/// steering held, and goes on: the loop never throws on planning outcomes.
/// `on_cycle`, if set, is called after each cycle (progress reporting); it must not throw.
std::vector<CycleRecord> drive_closed_loop(
    Planner& planner, const VehicleState& start, const Eigen::Ref<const Eigen::VectorXd>& theta,
    const ClosedLoopParams& params,
    const std::function<void(const CycleRecord&)>& on_cycle = nullptr);

/// As above with a learned reward (the paper's Sec. V-C): plan with theta_k, execute, then the
/// model infers theta_{k+1} from cycle k's policy set (OnlineReward: a failed inference keeps
/// the last good theta and the drive goes on). A bootstrapping model (the encoder) re-values
/// the first cycle with the weights inferred from its own set. A cycle without a policy set
/// (invalid input, off the map) infers nothing: the weights stay.
std::vector<CycleRecord> drive_closed_loop(
    Planner& planner, const VehicleState& start, OnlineReward& reward,
    const ClosedLoopParams& params,
    const std::function<void(const CycleRecord&)>& on_cycle = nullptr);

}  // namespace dse
