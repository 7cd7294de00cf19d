// Projection of a recorded human drive zeta into the policy set: the distance d(zeta, pi) of
// every policy and the closest valid policy pi^D (the demonstration).
#pragma once

#include <vector>

#include "dse/planner.hpp"
#include "dse/types.hpp"

namespace dse {

/// d(zeta, pi) = sum_k w_k (w_lon |dlon_k| + w_lat |dlat_k| + w_yaw dyaw_k^2) / sum_k w_k over the
/// steps k whose time zeta covers, with w_k = gamma^(k dt): the discounted mean of the
/// longitudinal and lateral Euclidean distance in zeta's Frenet frame (tangent = zeta's heading)
/// plus the squared yaw difference. Units: m (yaw in rad^2 scaled by w_yaw m/rad^2).
struct DemonstrationParams {
  double weight_lon{1.0};      ///< >= 0
  double weight_lat{1.0};      ///< >= 0
  double weight_yaw{1.0};      ///< >= 0, m per rad^2
  double discount_per_s{1.0};  ///< in (0, 1]
  void validate() const;
};

struct DemonstrationResult {
  std::vector<float> distance;  ///< (P) d(zeta, pi) for every policy, valid or not
  int index{-1};                ///< closest valid policy, -1 if none is valid
  float min_distance{0.0f};     ///< its distance
  int covered_steps{0};         ///< steps of the horizon zeta covers
};

class Demonstration {
 public:
  explicit Demonstration(DemonstrationParams params = {});
  const DemonstrationParams& params() const { return params_; }

  /// Projects zeta (M x 5 rows t, x, y, yaw, v; t in scenario time, strictly increasing, M >= 2)
  /// into the planner's last policy set. Throws std::invalid_argument naming the bad entry, or
  /// when zeta covers no step of the horizon, or the planner has no evaluated set.
  const DemonstrationResult& project(const Planner& planner, const RowMatrixXd& zeta);

 private:
  DemonstrationParams params_;
  DemonstrationResult result_;
  std::vector<double> zx_, zy_, zyaw_, zw_;
  std::vector<std::vector<float>> partial_;
};

}  // namespace dse
