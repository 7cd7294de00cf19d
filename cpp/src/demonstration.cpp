#include "dse/demonstration.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "dse/check.hpp"

namespace dse {

void DemonstrationParams::validate() const {
  constexpr const char* kWhere = "DemonstrationParams";
  require(weight_lon >= 0.0, kWhere, "weight_lon", "be >= 0", weight_lon);
  require(weight_lat >= 0.0, kWhere, "weight_lat", "be >= 0", weight_lat);
  require(weight_yaw >= 0.0, kWhere, "weight_yaw", "be >= 0", weight_yaw);
  require(discount_per_s > 0.0 && discount_per_s <= 1.0, kWhere, "discount_per_s", "be in (0, 1]",
          discount_per_s);
}

Demonstration::Demonstration(DemonstrationParams params) : params_(params) { params_.validate(); }

const DemonstrationResult& Demonstration::project(const Planner& planner, const RowMatrixXd& zeta) {
  const char* where = "Demonstration::project(): ";
  if (zeta.cols() != 5) {
    throw std::invalid_argument(std::string(where) +
                                "zeta must have 5 columns (t, x, y, yaw, v)"
                                ", got " +
                                std::to_string(zeta.cols()));
  }
  if (zeta.rows() < 2) {
    throw std::invalid_argument(std::string(where) + "zeta must have at least 2 rows, got " +
                                std::to_string(zeta.rows()));
  }
  static const char* cols[] = {"t", "x", "y", "yaw", "v"};
  for (Eigen::Index i = 0; i < zeta.rows(); ++i) {
    for (int c = 0; c < 5; ++c) {
      if (!std::isfinite(zeta(i, c))) {
        throw std::invalid_argument(std::string(where) + "zeta[" + std::to_string(i) + ", " +
                                    std::to_string(c) + "] (" + cols[c] + ") must be finite, got " +
                                    format_value(zeta(i, c)));
      }
    }
    if (i > 0 && !(zeta(i, 0) > zeta(i - 1, 0))) {
      throw std::invalid_argument(std::string(where) + "zeta[" + std::to_string(i) +
                                  ", 0] (t) must increase strictly, got " +
                                  format_value(zeta(i, 0)) + " after " +
                                  format_value(zeta(i - 1, 0)));
    }
  }
  const PolicySet& set = planner.last();
  if (set.status == PlanStatus::kInvalidInput || set.status == PlanStatus::kOffMap) {
    throw std::invalid_argument(std::string(where) +
                                "the planner's last cycle has no policy set"
                                " (status " +
                                to_string(set.status) + ")");
  }
  const PolicyTree& tree = planner.tree();
  const int N = tree.num_steps();
  const double dt = tree.params().dt_s;
  // zeta at the step times; weight 0 where zeta does not cover the step.
  zx_.assign(N + 1, 0.0);
  zy_.assign(N + 1, 0.0);
  zyaw_.assign(N + 1, 0.0);
  zw_.assign(N + 1, 0.0);
  double weight_sum = 0.0;
  int covered = 0;
  Eigen::Index seg = 0;
  for (int k = 1; k <= N; ++k) {
    const double t = set.time_s + k * dt;
    if (t < zeta(0, 0) || t > zeta(zeta.rows() - 1, 0)) continue;
    while (seg + 2 < zeta.rows() && zeta(seg + 1, 0) < t) ++seg;
    const double u = (t - zeta(seg, 0)) / (zeta(seg + 1, 0) - zeta(seg, 0));
    zx_[k] = zeta(seg, 1) + u * (zeta(seg + 1, 1) - zeta(seg, 1));
    zy_[k] = zeta(seg, 2) + u * (zeta(seg + 1, 2) - zeta(seg, 2));
    zyaw_[k] = zeta(seg, 3) + u * wrap_angle(zeta(seg + 1, 3) - zeta(seg, 3));
    zw_[k] = std::pow(params_.discount_per_s, k * dt);
    weight_sum += zw_[k];
    ++covered;
  }
  if (covered == 0) {
    throw std::invalid_argument(
        std::string(where) + "zeta spans t in [" + format_value(zeta(0, 0)) + ", " +
        format_value(zeta(zeta.rows() - 1, 0)) +
        "], which covers no step of the horizon after t = " + format_value(set.time_s));
  }
  for (int k = 1; k <= N; ++k) zw_[k] /= weight_sum;

  // Partial sums per node, accumulated down the tree (shared prefixes once).
  partial_.resize(kNumControlPoints);
  for (int level = 0; level < kNumControlPoints; ++level) {
    const int nodes = tree.level_size(level);
    const int steps = tree.segment_steps(level);
    const int k0 = tree.segment_begin(level);
    partial_[level].resize(nodes);
    for (int n = 0; n < nodes; ++n) {
      double sum = level == 0 ? 0.0 : partial_[level - 1][tree.parent(level, n)];
      const float* s = tree.states(level, n);
      for (int j = 0; j < steps; ++j, s += kStateDim) {
        const int k = k0 + j;
        if (zw_[k] == 0.0) continue;
        const double dx = s[0] - zx_[k], dy = s[1] - zy_[k];
        const double c = std::cos(zyaw_[k]), sn = std::sin(zyaw_[k]);
        const double lon = std::abs(c * dx + sn * dy), lat = std::abs(-sn * dx + c * dy);
        const double dyaw = wrap_angle(s[2] - zyaw_[k]);
        sum += zw_[k] * (params_.weight_lon * lon + params_.weight_lat * lat +
                         params_.weight_yaw * dyaw * dyaw);
      }
      partial_[level][n] = static_cast<float>(sum);
    }
  }
  const int P = tree.num_policies();
  const std::vector<float>& leaves = partial_[kNumControlPoints - 1];
  result_.distance.assign(leaves.begin(), leaves.end());
  result_.index = -1;
  result_.min_distance = std::numeric_limits<float>::infinity();
  result_.covered_steps = covered;
  for (int i = 0; i < P; ++i) {
    if (set.valid[i] && leaves[i] < result_.min_distance) {
      result_.min_distance = leaves[i];
      result_.index = i;
    }
    if (set.invalid_reason[i] & kNotEvaluated) {
      result_.distance[i] = std::numeric_limits<float>::infinity();
    }
  }
  return result_;
}

}  // namespace dse
