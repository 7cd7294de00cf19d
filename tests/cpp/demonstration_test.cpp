#include "dse/demonstration.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "test_scenarios.hpp"

namespace dse {
namespace {

using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

// The states of policy `index` as a recorded drive zeta: rows t, x, y, yaw, v at the step times.
RowMatrixXd zeta_of(const Planner& planner, int index) {
  const RowMatrixXd s = test::policy_states(planner, index);
  const double dt = planner.params().tree.dt_s;
  RowMatrixXd z(s.rows(), 5);
  for (int k = 0; k < s.rows(); ++k) {
    z.row(k) << planner.last().time_s + k * dt, s(k, 0), s(k, 1), s(k, 2), s(k, 3);
  }
  return z;
}

class DemonstrationTest : public ::testing::Test {
 protected:
  DemonstrationTest() : scenario_(Scenario::load(test::data_path("straight.json"))) {
    PlannerParams params;
    params.tree.branching = PolicyTreeParams::branching_for(1024);
    planner_ = std::make_unique<Planner>(scenario_, params);
    set_ = &planner_->plan(scenario_.ego, test::theta_default(), 2.0);
  }
  Scenario scenario_;
  std::unique_ptr<Planner> planner_;
  const PolicySet* set_;
};

TEST_F(DemonstrationTest, TheOptimalPolicysOwnStatesProjectOntoIt) {
  ASSERT_EQ(set_->status, PlanStatus::kOk);
  Demonstration demo;
  const DemonstrationResult& r = demo.project(*planner_, zeta_of(*planner_, set_->optimal_index));
  EXPECT_EQ(r.index, set_->optimal_index);
  EXPECT_NEAR(r.min_distance, 0.0f, 1e-4f);
  EXPECT_EQ(r.covered_steps, planner_->num_steps());
  ASSERT_EQ(r.distance.size(), static_cast<size_t>(planner_->num_policies()));
  for (int i = 0; i < planner_->num_policies(); ++i) EXPECT_GE(r.distance[i], r.min_distance);
}

TEST_F(DemonstrationTest, AnyValidPolicysOwnStatesProjectOntoIt) {
  Demonstration demo;
  int checked = 0;
  for (int i = 0; i < planner_->num_policies() && checked < 10; i += 97) {
    if (!set_->valid[i]) continue;
    const DemonstrationResult& r = demo.project(*planner_, zeta_of(*planner_, i));
    EXPECT_NEAR(r.distance[i], 0.0f, 1e-4f);
    EXPECT_NEAR(r.min_distance, 0.0f, 1e-4f);
    EXPECT_NEAR(r.distance[r.index], 0.0f, 1e-4f) << "policy " << i;
    ++checked;
  }
  EXPECT_GT(checked, 3);
}

TEST_F(DemonstrationTest, DistanceIsTheWeightedLateralLongitudinalAndYawError) {
  DemonstrationParams params;
  params.weight_lon = 3.0;
  params.weight_lat = 2.0;
  params.weight_yaw = 5.0;
  Demonstration demo(params);
  const int opt = set_->optimal_index;
  const RowMatrixXd zeta = zeta_of(*planner_, opt);
  // Shift zeta 1 m to its left: a pure lateral error of 1 m at every step.
  RowMatrixXd left = zeta;
  for (int k = 0; k < left.rows(); ++k) {
    left(k, 1) -= std::sin(zeta(k, 3));
    left(k, 2) += std::cos(zeta(k, 3));
  }
  EXPECT_NEAR(demo.project(*planner_, left).distance[opt], 2.0 * 1.0, 1e-3);
  // 0.5 m back along its heading: a pure longitudinal error.
  RowMatrixXd back = zeta;
  for (int k = 0; k < back.rows(); ++k) {
    back(k, 1) -= 0.5 * std::cos(zeta(k, 3));
    back(k, 2) -= 0.5 * std::sin(zeta(k, 3));
  }
  EXPECT_NEAR(demo.project(*planner_, back).distance[opt], 3.0 * 0.5, 1e-3);
  // A heading error of 0.1 rad at the same positions: w_yaw * 0.1^2.
  RowMatrixXd turned = zeta;
  turned.col(3).array() += 0.1;
  EXPECT_NEAR(demo.project(*planner_, turned).distance[opt], 5.0 * 0.01, 1e-4);
}

TEST_F(DemonstrationTest, DistanceIsADiscountedMeanOverTheCoveredSteps) {
  const int opt = set_->optimal_index;
  const RowMatrixXd zeta = zeta_of(*planner_, opt);
  const int N = planner_->num_steps();
  // A lateral error of 1 m from step N / 2 on (the steps before match exactly).
  RowMatrixXd late = zeta;
  for (int k = N / 2; k <= N; ++k) late(k, 2) += 1.0;  // the drive heads roughly along +x
  for (double gamma : {1.0, 0.5}) {
    DemonstrationParams params;
    params.discount_per_s = gamma;
    Demonstration demo(params);
    double num = 0.0, den = 0.0;
    for (int k = 1; k <= N; ++k) {
      const double w = std::pow(gamma, k * 0.1);
      const double e = k >= N / 2 ? std::abs(std::cos(zeta(k, 3))) + std::abs(std::sin(zeta(k, 3)))
                                  : 0.0;  // |lat| + |lon| of a +y shift in zeta's frame
      num += w * e;
      den += w;
    }
    EXPECT_NEAR(demo.project(*planner_, late).distance[opt], num / den, 1e-3) << gamma;
  }
  // zeta covering only the first 2 s of the horizon: 20 steps, all of them exact.
  Demonstration demo;
  const RowMatrixXd first = zeta.topRows(21);
  const DemonstrationResult& r = demo.project(*planner_, first);
  EXPECT_EQ(r.covered_steps, 20);
  EXPECT_NEAR(r.distance[opt], 0.0f, 1e-4f);
  // The same with the late error: still exact, the error lies beyond what zeta covers.
  EXPECT_NEAR(demo.project(*planner_, late.topRows(21)).distance[opt], 0.0f, 1e-4f);
}

TEST_F(DemonstrationTest, InvalidPoliciesAreNeverTheDemonstration) {
  // A policy that touches a curb matches its own states exactly, but is not a demonstration.
  int invalid = -1;
  for (int i = 0; i < planner_->num_policies(); ++i) {
    if (set_->invalid_reason[i] & kCurbContact) {
      invalid = i;
      break;
    }
  }
  ASSERT_GE(invalid, 0) << "the straight scenario's set should hold curb-touching policies";
  Demonstration demo;
  const DemonstrationResult& r = demo.project(*planner_, zeta_of(*planner_, invalid));
  EXPECT_NEAR(r.distance[invalid], 0.0f, 1e-4f);
  ASSERT_GE(r.index, 0);
  EXPECT_NE(r.index, invalid);
  EXPECT_TRUE(set_->valid[r.index]);
  EXPECT_GT(r.min_distance, 0.0f);
  for (int i = 0; i < planner_->num_policies(); ++i) {
    if (set_->valid[i]) EXPECT_GE(r.distance[i], r.min_distance);
  }
}

TEST_F(DemonstrationTest, BadZetaThrowsNamingTheEntry) {
  Demonstration demo;
  const RowMatrixXd zeta = zeta_of(*planner_, set_->optimal_index);
  auto throws = [&](const RowMatrixXd& z, const std::string& message) {
    EXPECT_THAT([&] { demo.project(*planner_, z); },
                ThrowsMessage<std::invalid_argument>(HasSubstr(message)));
  };
  throws(zeta.leftCols(4),
         "Demonstration::project(): zeta must have 5 columns (t, x, y, yaw, v), got 4");
  throws(zeta.topRows(1), "zeta must have at least 2 rows, got 1");
  RowMatrixXd nan = zeta;
  nan(1, 2) = NAN;
  throws(nan, "zeta[1, 2] (y) must be finite, got nan");
  RowMatrixXd inf = zeta;
  inf(3, 4) = INFINITY;
  throws(inf, "zeta[3, 4] (v) must be finite, got inf");
  RowMatrixXd back = zeta;
  back(2, 0) = back(1, 0);
  throws(back, "zeta[2, 0] (t) must increase strictly, got 2.1 after 2.1");
  RowMatrixXd later = zeta;
  later.col(0).array() += 100.0;
  throws(later, "covers no step of the horizon after t = 2");
}

TEST_F(DemonstrationTest, APlannerWithoutASetIsRefused) {
  Demonstration demo;
  const RowMatrixXd zeta = zeta_of(*planner_, set_->optimal_index);
  VehicleState bad = scenario_.ego;
  bad.v = NAN;
  planner_->plan(bad, test::theta_default(), 2.0);
  EXPECT_THAT([&] { demo.project(*planner_, zeta); },
              ThrowsMessage<std::invalid_argument>(
                  HasSubstr("the planner's last cycle has no policy set (status invalid_input)")));
}

TEST(Demonstration, UnevaluatedPoliciesAreInfinitelyFar) {
  const Scenario sc = Scenario::load(test::data_path("straight.json"));
  PlannerParams params;
  params.tree.branching = PolicyTreeParams::branching_for(1024);
  params.deadline_ms = 1e-3;
  Planner planner(sc, params);
  const PolicySet& set = planner.plan(sc.ego, test::theta_default(), 0.0);
  ASSERT_EQ(set.status, PlanStatus::kDeadline);
  RowMatrixXd zeta(2, 5);
  zeta << 0.0, 5.0, 0.0, 0.0, 10.0, 5.0, 55.0, 0.0, 0.0, 10.0;
  Demonstration demo;
  const DemonstrationResult& r = demo.project(planner, zeta);
  int inf = 0;
  for (int i = 0; i < planner.num_policies(); ++i) {
    if (set.invalid_reason[i] & kNotEvaluated) {
      EXPECT_EQ(r.distance[i], std::numeric_limits<float>::infinity());
      ++inf;
    }
  }
  EXPECT_GT(inf, 0);
  if (set.num_valid == 0) EXPECT_EQ(r.index, -1);
}

TEST(DemonstrationParams, ValidateNamesTheField) {
  auto check = [](auto mutate, const std::string& message) {
    DemonstrationParams p;
    mutate(p);
    EXPECT_THAT([&] { p.validate(); }, ThrowsMessage<std::invalid_argument>(HasSubstr(message)));
    EXPECT_THAT([&] { Demonstration demo(p); },
                ThrowsMessage<std::invalid_argument>(HasSubstr(message)));
  };
  EXPECT_NO_THROW(DemonstrationParams().validate());
  check([](DemonstrationParams& p) { p.weight_lon = -1.0; },
        "DemonstrationParams: weight_lon must be >= 0, got -1");
  check([](DemonstrationParams& p) { p.weight_lat = NAN; }, "weight_lat must be >= 0, got nan");
  check([](DemonstrationParams& p) { p.weight_yaw = -0.5; }, "weight_yaw must be >= 0");
  check([](DemonstrationParams& p) { p.discount_per_s = 0.0; },
        "discount_per_s must be in (0, 1], got 0");
  check([](DemonstrationParams& p) { p.discount_per_s = 1.1; }, "discount_per_s must be in (0, 1]");
}

}  // namespace
}  // namespace dse
