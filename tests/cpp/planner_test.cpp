#include "dse/planner.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <new>
#include <random>
#include <thread>
#include <vector>

#include "alloc_counter.hpp"
#include "dse/closed_loop.hpp"
#include "dse/footprint.hpp"
#include "test_scenarios.hpp"

namespace dse {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

PlannerParams small_params(int policies = 1024, int threads = 2, uint64_t seed = 0) {
  PlannerParams p;
  p.tree.branching = PolicyTreeParams::branching_for(policies);
  p.tree.seed = seed;
  p.num_threads = threads;
  return p;
}

Scenario straight() { return Scenario::load(test::data_path("straight.json")); }

TEST(Planner, PlanReturnsTheDocumentedSet) {
  const Scenario sc = straight();
  Planner planner(sc, small_params());
  const Eigen::VectorXd theta = test::theta_default();
  const PolicySet& set = planner.plan(sc.ego, theta, 0.0);
  const int P = planner.num_policies();
  ASSERT_EQ(P, 1024);
  EXPECT_EQ(set.status, PlanStatus::kOk) << set.message;
  EXPECT_TRUE(set.message.empty());
  EXPECT_EQ(set.features.rows(), P);
  EXPECT_EQ(set.features.cols(), kNumFeatures);
  EXPECT_EQ(set.actions.cols(), kNumActions);
  ASSERT_EQ(set.valid.size(), static_cast<size_t>(P));
  EXPECT_EQ(set.num_evaluated, P);
  EXPECT_TRUE(set.features.allFinite());
  EXPECT_GE(set.features.minCoeff(), 0.0f);
  // value = -theta . f; optimal_index is the argmax over valid policies.
  int valid = 0;
  for (int i = 0; i < P; ++i) {
    double v = 0.0;
    for (int j = 0; j < kNumFeatures; ++j) v -= theta[j] * set.features(i, j);
    EXPECT_NEAR(set.value[i], v, 1e-4 * std::abs(v) + 1e-4) << "policy " << i;
    EXPECT_EQ(set.valid[i] != 0, set.invalid_reason[i] == kValid);
    if (set.valid[i]) {
      ++valid;
      EXPECT_LE(set.value[i], set.value[set.optimal_index]);
    }
  }
  EXPECT_EQ(set.num_valid, valid);
  ASSERT_GE(set.optimal_index, 0);
  EXPECT_TRUE(set.valid[set.optimal_index]);
  // The root: route arc length and offset of the vehicle centre (rear axle at x = 5).
  EXPECT_NEAR(set.route_s_m, 5.0 + 1.35, 0.05);
  EXPECT_NEAR(set.lateral_m, 0.0, 0.05);
  EXPECT_EQ(set.time_s, 0.0);
  EXPECT_EQ(set.state.x, sc.ego.x);
  EXPECT_TRUE(set.map_rebuilt);
  EXPECT_GT(set.timing.map_ms, 0.0);
  EXPECT_GE(set.timing.total_ms, set.timing.rollout_ms);
  // A second cycle from a nearby state reuses the window.
  const PolicySet& again = planner.plan(test::state_at(6.0, 0.0, 10.0), theta, 0.1);
  EXPECT_FALSE(again.map_rebuilt);
  EXPECT_EQ(again.timing.map_ms, 0.0);
  EXPECT_EQ(planner.feature_maps().builds(), 1);
}

TEST(Planner, DeterministicForASeedWhateverTheThreadCount) {
  const Scenario sc = straight();
  const Eigen::VectorXd theta = test::theta_default();
  Planner one(sc, small_params(1024, 1, 7)), two(sc, small_params(1024, 2, 7));
  const PolicySet a = one.plan(sc.ego, theta, 0.0);
  const PolicySet& b = two.plan(sc.ego, theta, 0.0);
  EXPECT_EQ(a.features, b.features);  // bit-identical
  EXPECT_EQ(a.actions, b.actions);
  EXPECT_EQ(a.value, b.value);
  EXPECT_EQ(a.invalid_reason, b.invalid_reason);
  EXPECT_EQ(a.optimal_index, b.optimal_index);
  // Replanning the same cycle gives the same set again.
  const PolicySet& c = one.plan(sc.ego, theta, 0.0);
  EXPECT_EQ(c.features, a.features);
  // Another seed or another planning time samples another set.
  Planner other(sc, small_params(1024, 2, 8));
  EXPECT_NE(other.plan(sc.ego, theta, 0.0).actions, a.actions);
  EXPECT_NE(one.plan(sc.ego, theta, 0.1).actions, a.actions);
}

TEST(Planner, TheSetDoesNotDependOnTheta) {
  const Scenario sc = straight();
  Planner planner(sc, small_params(512));
  const Eigen::VectorXd theta = test::theta_default();
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(kNumFeatures);
  const PolicySet a = planner.plan(sc.ego, theta, 0.0);
  const PolicySet b = planner.plan(sc.ego, ones, 0.0);
  EXPECT_EQ(a.features, b.features);
  EXPECT_EQ(a.actions, b.actions);
  EXPECT_NE(a.value, b.value);
  // revalue() gives what plan() with that theta gives, without a new rollout.
  const PolicySet& c = planner.revalue(theta);
  EXPECT_EQ(c.features, a.features);
  for (size_t i = 0; i < a.value.size(); ++i) {
    EXPECT_NEAR(c.value[i], a.value[i], 1e-4 * std::abs(a.value[i]) + 1e-4) << i;
  }
  EXPECT_EQ(c.status, PlanStatus::kOk);
  // A centreline-only reward picks the policy with the least centreline cost.
  Eigen::VectorXd centre_only = Eigen::VectorXd::Zero(kNumFeatures);
  centre_only[kCenterline] = 1.0;
  const PolicySet& d = planner.revalue(centre_only);
  float least = std::numeric_limits<float>::infinity();
  for (int i = 0; i < d.features.rows(); ++i) {
    if (d.valid[i]) least = std::min(least, d.features(i, kCenterline));
  }
  EXPECT_EQ(d.features(d.optimal_index, kCenterline), least);
}

TEST(Planner, DeadlineReturnsTheBestSoFarWithFewerEvaluatedPolicies) {
  const Scenario sc = straight();
  PlannerParams params = small_params(4096);
  params.deadline_ms = 1e-3;
  Planner planner(sc, params);
  const PolicySet& set = planner.plan(sc.ego, test::theta_default(), 0.0);
  EXPECT_EQ(set.status, PlanStatus::kDeadline);
  EXPECT_LT(set.num_evaluated, planner.num_policies());
  int not_evaluated = 0;
  for (int i = 0; i < planner.num_policies(); ++i) {
    if (set.invalid_reason[i] & kNotEvaluated) {
      ++not_evaluated;
      EXPECT_FALSE(set.valid[i]);
      EXPECT_EQ(set.value[i], -std::numeric_limits<float>::infinity());
    }
  }
  EXPECT_EQ(not_evaluated, planner.num_policies() - set.num_evaluated);
  if (set.optimal_index >= 0) EXPECT_FALSE(set.invalid_reason[set.optimal_index] & kNotEvaluated);
  // Without a deadline, the same planner parameters evaluate everything.
  params.deadline_ms = 0.0;
  Planner unhurried(sc, params);
  const PolicySet& full = unhurried.plan(sc.ego, test::theta_default(), 0.0);
  EXPECT_EQ(full.status, PlanStatus::kOk);
  EXPECT_EQ(full.num_evaluated, unhurried.num_policies());
}

// DISABLED: when the deadline passes before any policy is evaluated, plan() returns kDeadline with
// optimal_index -1 but the message "no valid policy among 0 evaluated; optimal_index is the
// highest-valued invalid one" (planner.cpp, Planner::select(), the `else` branch sets that message
// whatever the status). It should say the deadline of N ms was reached after 0 of P policies.
TEST(Planner, DeadlineBeforeAnyPolicyNamesTheDeadlineInTheMessage) {
  const Scenario sc = straight();
  PlannerParams params = small_params(4096);
  params.deadline_ms = 1e-3;
  Planner planner(sc, params);
  const PolicySet& set = planner.plan(sc.ego, test::theta_default(), 0.0);
  ASSERT_EQ(set.status, PlanStatus::kDeadline);
  ASSERT_EQ(set.num_evaluated, 0);
  EXPECT_EQ(set.optimal_index, -1);
  EXPECT_THAT(set.message, HasSubstr("deadline"));
  EXPECT_THAT(set.message, ::testing::Not(HasSubstr("highest-valued invalid one")));
}

TEST(Planner, BadInputIsAStatusWithAMessageNeverAnException) {
  const Scenario sc = straight();
  Planner planner(sc, small_params(256));
  const Eigen::VectorXd theta = test::theta_default();
  struct Case {
    VehicleState state;
    Eigen::VectorXd theta;
    double time_s;
    std::string message;
  };
  auto with = [&](auto mutate) {
    VehicleState s = sc.ego;
    mutate(s);
    return s;
  };
  Eigen::VectorXd nan_theta = theta, neg_theta = theta;
  nan_theta[3] = NAN;
  neg_theta[14] = -1.0;
  const std::vector<Case> cases = {
      {with([](VehicleState& s) { s.v = NAN; }), theta, 0.0,
       "Planner::plan(): state.v must be finite, got nan"},
      {with([](VehicleState& s) { s.x = INFINITY; }), theta, 0.0,
       "state.x must be finite, got inf"},
      {with([](VehicleState& s) { s.yaw = NAN; }), theta, 0.0, "state.yaw must be finite, got nan"},
      {with([](VehicleState& s) { s.steer = NAN; }), theta, 0.0, "state.steer must be finite"},
      {with([](VehicleState& s) { s.v = -1.0; }), theta, 0.0, "state.v must be >= 0, got -1"},
      {sc.ego, nan_theta, 0.0,
       "Planner::plan(): theta[3] (lat_acceleration) must be finite and >= 0, got nan"},
      {sc.ego, neg_theta, 0.0, "theta[14] (min_progress) must be finite and >= 0, got -1"},
      {sc.ego, Eigen::VectorXd::Ones(14), 0.0, "theta must have 15 entries, got 14"},
      {sc.ego, theta, NAN, "time_s must be finite, got nan"},
  };
  for (const Case& c : cases) {
    const PolicySet* set = nullptr;
    EXPECT_NO_THROW(set = &planner.plan(c.state, c.theta, c.time_s)) << c.message;
    ASSERT_NE(set, nullptr);
    EXPECT_EQ(set->status, PlanStatus::kInvalidInput) << c.message;
    EXPECT_THAT(set->message, HasSubstr(c.message));
    EXPECT_EQ(set->optimal_index, -1);
    EXPECT_EQ(set->num_evaluated, 0);
  }
  // The planner recovers on the next good cycle.
  EXPECT_EQ(planner.plan(sc.ego, theta, 0.0).status, PlanStatus::kOk);
  // revalue() checks theta the same way.
  EXPECT_NO_THROW(planner.revalue(nan_theta));
  EXPECT_EQ(planner.last().status, PlanStatus::kInvalidInput);
  EXPECT_THAT(planner.last().message, HasSubstr("theta[3] (lat_acceleration)"));
}

TEST(Planner, AStateFarFromTheRouteIsOffMap) {
  const Scenario sc = straight();
  Planner planner(sc, small_params(256));
  const Eigen::VectorXd theta = test::theta_default();
  const PolicySet& set = planner.plan(test::state_at(50.0, 40.0, 10.0), theta, 0.0);
  EXPECT_EQ(set.status, PlanStatus::kOffMap);
  EXPECT_THAT(set.message, AllOf(HasSubstr("Planner::plan(): state (x=50, y=40)"),
                                 HasSubstr("m from the route, more than max_route_offset_m = 15")));
  EXPECT_EQ(set.optimal_index, -1);
  // Back on the road, the planner plans again (the arc-length hint was dropped).
  EXPECT_EQ(planner.plan(sc.ego, theta, 0.1).status, PlanStatus::kOk);
  // Teleporting along the route works after reset(), which also drops the window.
  planner.reset();
  EXPECT_FALSE(planner.feature_maps().built());
  const PolicySet& far = planner.plan(test::state_at(250.0, 0.0, 10.0), theta, 0.2);
  EXPECT_EQ(far.status, PlanStatus::kOk) << far.message;
  EXPECT_TRUE(far.map_rebuilt);
  EXPECT_NEAR(far.route_s_m, 251.35, 0.05);
}

// DISABLED: after a cycle at route s = 11, a cycle from a state on the route 190 m further on
// (without reset()) returns kOffMap with "state (x=200, y=0) is 81.35 m from the route": plan()
// projects onto the route range [s_hint - 50, s_hint + 100] only (planner.cpp, Planner::plan()),
// and takes the distance to that range's end for the distance to the route. reset() avoids it,
// but the status and the message are false; a cheap fix is to re-project onto the whole route
// when the restricted projection exceeds max_route_offset_m, before declaring kOffMap.
TEST(Planner, AJumpAlongTheRouteIsNotOffMap) {
  const Scenario sc = straight();
  Planner planner(sc, small_params(256));
  const Eigen::VectorXd theta = test::theta_default();
  ASSERT_EQ(planner.plan(test::state_at(10.0, 0.0, 10.0), theta, 0.0).status, PlanStatus::kOk);
  const PolicySet& set = planner.plan(test::state_at(200.0, 0.0, 10.0), theta, 0.1);
  EXPECT_EQ(set.status, PlanStatus::kOk) << set.message;
}

TEST(Planner, InvalidParametersThrowNamingTheField) {
  const Scenario sc = straight();
  auto check = [&](auto mutate, const std::string& message) {
    PlannerParams p = small_params(256);
    mutate(p);
    EXPECT_THAT([&] { p.validate(); }, ThrowsMessage<std::invalid_argument>(HasSubstr(message)));
    EXPECT_THAT([&] { Planner planner(sc, p); },
                ThrowsMessage<std::invalid_argument>(HasSubstr(message)));
  };
  check([](PlannerParams& p) { p.num_threads = 0; },
        "PlannerParams: num_threads must be in [1, 64], got 0");
  check([](PlannerParams& p) { p.num_threads = 65; }, "num_threads must be in [1, 64], got 65");
  check([](PlannerParams& p) { p.deadline_ms = -1.0; },
        "deadline_ms must be >= 0 (0 = none), got -1");
  check([](PlannerParams& p) { p.deadline_ms = NAN; }, "deadline_ms must be >= 0");
  check([](PlannerParams& p) { p.tree.horizon_s = 0.0; }, "PolicyTreeParams: horizon_s");
  check([](PlannerParams& p) { p.vehicle.wheelbase_m = 0.0; }, "VehicleParams: wheelbase_m");
  check([](PlannerParams& p) { p.features.stop_sigma_m = 0.0; }, "FeatureParams: stop_sigma_m");
  check([](PlannerParams& p) { p.maps.resolution_m = -0.2; }, "FeatureMapParams: resolution_m");
  Scenario no_route = sc;
  no_route.route_lanes.clear();
  EXPECT_THAT([&] { Planner planner(no_route, small_params(256)); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("the route has no lanes")));
}

TEST(Planner, PolicyStatesStartAtTheRootAndRespectTheLimits) {
  const Scenario sc = straight();
  PlannerParams params = small_params(256);
  Planner planner(sc, params);
  const PolicySet& set = planner.plan(sc.ego, test::theta_default(), 0.0);
  const VehicleParams& vp = params.vehicle;
  const double dt = params.tree.dt_s;
  for (int p = 0; p < planner.num_policies(); p += 5) {
    const RowMatrixXd s = test::policy_states(planner, p);
    ASSERT_EQ(s.rows(), planner.num_steps() + 1);
    EXPECT_EQ(s(0, 0), sc.ego.x);
    EXPECT_EQ(s(0, 3), sc.ego.v);
    for (int k = 1; k < s.rows(); ++k) {
      EXPECT_GE(s(k, 3), 0.0);
      EXPECT_LE(std::abs(s(k, 5)), vp.max_steer_rad + 1e-6);
      EXPECT_LE(std::abs(s(k, 5) - s(k - 1, 5)) / dt, vp.max_steer_rate_radps + 1e-4);
      EXPECT_GE(s(k, 4), vp.min_accel_mps2 - 1e-6);
      EXPECT_LE(s(k, 4), vp.max_accel_mps2 + 1e-6);
    }
    // The last state's steering is the last control point's command.
    EXPECT_NEAR(s(s.rows() - 1, 5), set.actions(p, 6), 1e-6);
  }
  std::vector<float> buf((planner.num_steps() + 1) * kStateDim);
  EXPECT_THAT([&] { planner.policy_states({256}, buf.data()); },
              ThrowsMessage<std::out_of_range>(HasSubstr("index 256 outside [0, 256)")));
  EXPECT_THAT([&] { planner.policy_states({-1}, buf.data()); },
              ThrowsMessage<std::out_of_range>(HasSubstr("index -1")));
}

TEST(Planner, AConstantSteeringRolloutLiesOnTheAnalyticCircle) {
  test::StraightRoad road;
  const double steer = 0.05, L = 2.7;
  const VehicleState ego = test::state_at(10.0, 0.0, 8.0, 0.0, steer);
  Planner planner(road.build(ego), test::analytic_params());
  ASSERT_EQ(planner.plan(ego, test::theta_default(), 0.0).status, PlanStatus::kOk);
  const double R = L / std::tan(steer);
  const RowMatrixXd s = test::policy_states(planner, 0);
  for (int k = 0; k < s.rows(); ++k) {
    EXPECT_NEAR(std::hypot(s(k, 0) - 10.0, s(k, 1) - R), R, 2e-3) << "step " << k;
    EXPECT_NEAR(s(k, 2), 8.0 * 0.1 * k / R, 1e-4) << "step " << k;
    EXPECT_NEAR(s(k, 5), steer, 1e-6);
  }
}

TEST(Planner, TheOptimalPolicyKeepsTheLane) {
  for (const char* name : {"straight.json", "curve.json"}) {
    const Scenario sc = Scenario::load(test::data_path(name));
    Planner planner(sc, small_params(1024));
    const PolicySet& set = planner.plan(sc.ego, test::theta_default(), 0.0);
    ASSERT_EQ(set.status, PlanStatus::kOk) << name << ": " << set.message;
    const RowMatrixXd s = test::policy_states(planner, set.optimal_index);
    const Route& route = planner.route();
    for (int k = 0; k < s.rows(); ++k) {
      const FrenetPoint f = route.project(test::centre_of(s, k, 2.7));
      EXPECT_LT(std::abs(f.d), 1.0) << name << ", step " << k;
    }
    // It drives on: at least some metres along the route.
    const double s0 = route.project(test::centre_of(s, 0, 2.7)).s;
    EXPECT_GT(route.project(test::centre_of(s, s.rows() - 1, 2.7)).s - s0, 15.0) << name;
  }
}

// A start whose centre circle just touches a curb while its front corner is over it (a recorded
// start on a map that is off by a little): the policies that leave the contact, or keep it, are
// valid. The root and its policies are measured on one scale (contact_margins): before, the
// root read its centre circle's depth (a few cm) and every policy's next step, its centre clear,
// its front circle's over the same curb (0.3 m), so every policy "deepened" the contact and the
// car braked for good (3 of 100 NGSIM closed-loop drives, every method). A policy may keep the
// contact on its way out, but must have left it by its last step.
TEST(Planner, AStartTouchingACurbCanDriveAwayFromIt) {
  test::StraightRoad road;
  road.curb(-1.75).curb(5.25);
  const double yaw = -0.05, half_wheelbase = 1.35;
  // The box centre 0.88 m from the curb (its half width is 0.9 m), heading into it.
  const double cy = -1.75 + 0.88;
  const VehicleState ego = test::state_at(50.0 - half_wheelbase * std::cos(yaw),
                                          cy - half_wheelbase * std::sin(yaw), 5.0, yaw);
  const Scenario sc = road.build(ego);
  Planner planner(sc, small_params(1024));
  const PolicySet& set = planner.plan(sc.ego, test::theta_default(), 0.0);
  ASSERT_EQ(set.status, PlanStatus::kOk) << set.message;
  EXPECT_GT(set.num_valid, 0);
  // How deep the box is over the curb (exact: its lowest corner below y = -1.75).
  const VehicleParams& vp = planner.params().vehicle;
  auto depth = [&](const RowMatrixXd& s, int k) {
    const OrientedBox box = vehicle_box(test::state_at(s(k, 0), s(k, 1), s(k, 3), s(k, 2)), vp);
    double low = std::numeric_limits<double>::infinity();
    for (const Point2& c : box.corners()) low = std::min(low, c.y());
    return std::max(0.0, -1.75 - low);
  };
  const RowMatrixXd s = test::policy_states(planner, set.optimal_index);
  const double root = depth(s, 0);
  ASSERT_GT(root, 0.1);  // the front corner is over the curb
  for (int k = 1; k < s.rows(); ++k) {
    // Never deeper than the root by more than a raster cell and the circles' over-cover.
    EXPECT_LE(depth(s, k), root + 0.2 + 0.1) << "step " << k;
  }
  // Every valid policy has left the curb by its last step: none drives along it in contact.
  int valid = 0;
  for (int i = 0; i < planner.num_policies(); ++i) {
    if (set.invalid_reason[i] != kValid) continue;
    ++valid;
    const RowMatrixXd p = test::policy_states(planner, i);
    EXPECT_EQ(depth(p, static_cast<int>(p.rows()) - 1), 0.0) << "policy " << i;
  }
  EXPECT_EQ(valid, set.num_valid);
}

TEST(Planner, RoadUsersCanBeReplaced) {
  test::StraightRoad road;
  const VehicleState ego = test::state_at(10.0, 0.0, 10.0);
  Planner planner(road.build(ego), test::analytic_params());
  const float before = planner.plan(ego, test::theta_default(), 0.0).features(0, kProximity);
  EXPECT_EQ(before, 0.0f);
  RoadUser user;
  user.id = 3;
  user.trajectory = {{0.0, 11.35, 4.0, 0.0, 10.0}};
  planner.set_road_users({user});
  EXPECT_GT(planner.plan(ego, test::theta_default(), 0.0).features(0, kProximity), 0.1f);
}

TEST(Planner, OraclePredictionFollowsTheRecordedFuture) {
  // A user that stands beside the ego for 1 s and then jumps away: constant velocity (v = 0)
  // keeps it there for the whole horizon, the oracle only for the first second.
  test::StraightRoad road;
  RoadUser user;
  user.id = 1;
  user.trajectory = {{0.0, 12.0, 4.0, 0.0, 0.0},
                     {1.0, 12.0, 4.0, 0.0, 0.0},
                     {1.1, 12.0, 40.0, 0.0, 0.0},
                     {10.0, 12.0, 40.0, 0.0, 0.0}};
  road.users.push_back(user);
  const VehicleState ego = test::state_at(10.0, 0.0, 0.0);
  PlannerParams params = test::analytic_params();
  Planner cv(road.build(ego), params);
  params.prediction = PredictionMode::kOracle;
  Planner oracle(road.build(ego), params);
  const float f_cv = cv.plan(ego, test::theta_default(), 0.0).features(0, kProximity);
  const float f_or = oracle.plan(ego, test::theta_default(), 0.0).features(0, kProximity);
  EXPECT_GT(f_or, 0.0f);
  EXPECT_LT(f_or, 0.5f * f_cv);
}

Scenario busy_road() {
  test::StraightRoad road;
  road.curb(-1.75).object(60.0, 3.5, 4.0, 1.8).stop_line(120.0);
  RoadUser user;
  user.id = 1;
  user.trajectory = {{0.0, 40.0, 3.5, 0.0, 8.0}};
  road.users.push_back(user);
  return road.build(test::state_at(10.0, 0.0, 10.0));
}

TEST(Planner, ACycleThatReusesTheWindowDoesNotAllocate) {
  const Scenario sc = busy_road();
  Planner planner(sc, small_params(1024, 2));
  const Eigen::VectorXd theta = test::theta_default();
  ASSERT_EQ(planner.plan(sc.ego, theta, 0.0).status, PlanStatus::kOk);
  // The first cycle asks the prefetch thread for the next window; OpenCV's own worker threads,
  // which that build may start, allocate (and are not the cycle's): measured under load, 1 run
  // in 60 counted their allocations when the build overlapped the measured cycle.
  planner.wait_for_prefetch();
  const long n =
      test::allocations_of([&] { planner.plan(test::state_at(11.0, 0.0, 10.0), theta, 0.1); });
  ASSERT_FALSE(planner.last().map_rebuilt);
  EXPECT_EQ(planner.last().status, PlanStatus::kOk);
  EXPECT_EQ(n, 0);
}

// A cycle that rasterises a window allocates inside OpenCV (documented in planner.hpp and
// feature_maps.hpp); one that takes the window built ahead on the prefetch thread does not.
TEST(Planner, ACycleThatTakesThePrefetchedWindowDoesNotAllocate) {
  const Scenario sc = busy_road();
  Planner planner(sc, small_params(1024, 2));
  const Eigen::VectorXd theta = test::theta_default();
  ASSERT_EQ(planner.plan(sc.ego, theta, 0.0).status, PlanStatus::kOk);
  bool took = false;
  for (int k = 1; k <= 40 && !took; ++k) {
    planner.wait_for_prefetch();
    const long n = test::allocations_of(
        [&] { planner.plan(test::state_at(10.0 + k, 0.0, 10.0), theta, 0.1 * k); });
    ASSERT_EQ(planner.last().status, PlanStatus::kOk) << "x = " << 10 + k;
    if (!planner.last().map_rebuilt) continue;
    ASSERT_TRUE(planner.last().map_prefetched) << "x = " << 10 + k;
    EXPECT_EQ(n, 0) << "x = " << 10 + k;
    took = true;
  }
  EXPECT_TRUE(took) << "no cycle moved to a new window in 40 m";
  EXPECT_GE(planner.prefetched_windows(), 1);
}

// FNV-1a over every feature, validity bit, invalid reason and value of a set, and its choice.
uint64_t fingerprint(const PolicySet& set) {
  uint64_t h = 1469598103934665603ull;
  auto mix = [&h](const void* data, size_t bytes) {
    const auto* b = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < bytes; ++i) h = (h ^ b[i]) * 1099511628211ull;
  };
  mix(set.features.data(), sizeof(float) * set.features.size());
  mix(set.valid.data(), set.valid.size());
  mix(set.invalid_reason.data(), set.invalid_reason.size());
  mix(set.value.data(), sizeof(float) * set.value.size());
  mix(&set.optimal_index, sizeof(set.optimal_index));
  return h;
}

enum class PrefetchTiming { kOff, kWait, kRace, kJitter };

struct Drive {
  std::vector<uint64_t> sets;
  int rebuilt{0}, prefetched{0};
};

// A closed-loop drive through the curve, one fingerprint per cycle. kWait lets every prefetch
// finish between cycles, kRace plans back to back, kJitter sleeps 0-12 ms between cycles, so the
// next cycle finds the window ready, half built or not yet started.
Drive drive_through_the_curve(PrefetchTiming timing) {
  const Scenario sc = Scenario::load(test::data_path("curve.json"));
  PlannerParams params = small_params(1024, 2);
  params.prefetch_maps = timing != PrefetchTiming::kOff;
  Planner planner(sc, params);
  ClosedLoopParams loop;
  loop.cycles = 120;
  std::mt19937 rng(7);
  Drive d;
  drive_closed_loop(planner, sc.ego, test::theta_default(), loop, [&](const CycleRecord& r) {
    d.sets.push_back(fingerprint(planner.last()));
    d.rebuilt += r.map_rebuilt;
    d.prefetched += r.map_prefetched;
    if (timing == PrefetchTiming::kWait) planner.wait_for_prefetch();
    if (timing == PrefetchTiming::kJitter) {
      std::this_thread::sleep_for(std::chrono::milliseconds(rng() % 13));
    }
  });
  return d;
}

TEST(Planner, PrefetchedWindowsGiveBitIdenticalDrivesWhateverTheTiming) {
  const Drive off = drive_through_the_curve(PrefetchTiming::kOff);
  ASSERT_GE(off.rebuilt, 5) << "the drive must cross several windows";
  EXPECT_EQ(off.prefetched, 0);
  const Drive wait = drive_through_the_curve(PrefetchTiming::kWait);
  EXPECT_EQ(wait.sets, off.sets);
  EXPECT_EQ(wait.rebuilt, off.rebuilt);
  // Every window after the first was guessed and ready: the route ahead predicts the drive.
  EXPECT_GE(wait.prefetched, (off.rebuilt - 1) * 8 / 10) << off.rebuilt << " rebuilds";
  for (PrefetchTiming t : {PrefetchTiming::kRace, PrefetchTiming::kJitter}) {
    const Drive d = drive_through_the_curve(t);
    EXPECT_EQ(d.sets, off.sets) << "timing " << static_cast<int>(t);
    EXPECT_EQ(d.rebuilt, off.rebuilt);
  }
}

TEST(Planner, AnyValidInputPlansWithoutError) {
  const Scenario sc = straight();
  Planner planner(sc, small_params(64));
  std::mt19937 rng(1234);
  auto uniform = [&](double lo, double hi) {
    return std::uniform_real_distribution<>(lo, hi)(rng);
  };
  for (int i = 0; i < 60; ++i) {
    VehicleState s;
    s.x = uniform(0.0, 290.0);
    s.y = uniform(-1.0, 4.5);
    s.yaw = uniform(-0.5, 0.5);
    s.v = i % 7 == 0 ? 0.0 : uniform(0.0, 20.0);
    s.a = uniform(-8.0, 5.0);      // beyond the limits too: the root command is clamped
    s.steer = uniform(-0.7, 0.7);  // likewise
    Eigen::VectorXd theta(kNumFeatures);
    for (int j = 0; j < kNumFeatures; ++j) theta[j] = uniform(0.0, 10.0);
    const double t = uniform(0.0, 100.0);
    planner.reset();  // each state is a teleport
    const PolicySet* set = nullptr;
    ASSERT_NO_THROW(set = &planner.plan(s, theta, t));
    EXPECT_TRUE(set->status == PlanStatus::kOk || set->status == PlanStatus::kNoValidPolicy)
        << i << ": " << set->message;
    EXPECT_GE(set->optimal_index, 0) << i;
    EXPECT_TRUE(set->features.allFinite()) << i;
    EXPECT_GE(set->features.minCoeff(), 0.0f) << i;
    for (float v : set->value) EXPECT_TRUE(std::isfinite(v)) << i;
  }
}

// Issue 17: every vectorised kernel this CPU runs gives the scalar reference's set bit for bit
// (features, validity bits, values, actions, states), on roads where every validity bit occurs:
// curbs, an object, a road user, red stop lines, policies that leave the map, steering past the
// lateral-acceleration limit, and branchings that leave lanes of a sibling block empty.
TEST(Planner, VectorisedRolloutsGiveTheScalarSetBitForBit) {
  std::vector<RolloutKernel> kernels = {RolloutKernel::kSse2};
  if (cpu_supports(RolloutKernel::kAvx2)) kernels.push_back(RolloutKernel::kAvx2);
  test::StraightRoad busy;
  busy.length_m = 150.0;  // the policies of a state near the end leave the map
  busy.curb(-1.75).curb(5.25).object(45.0, 3.5, 4.0, 1.8).stop_line(70.0).stop_line(100.0);
  RoadUser user;
  user.id = 1;
  user.trajectory = {{0.0, 30.0, 0.2, 0.0, 6.0}};  // ahead in the ego's lane, slower
  busy.users.push_back(user);
  RoadUser oncoming;
  oncoming.id = 2;
  oncoming.trajectory = {{0.0, 90.0, 3.5, M_PI, 8.0}};
  busy.users.push_back(oncoming);
  const std::vector<Scenario> scenarios = {busy.build(test::state_at(10.0, 0.0, 10.0)), straight(),
                                           Scenario::load(test::data_path("curve.json"))};
  std::mt19937 rng(17);
  auto uniform = [&](double lo, double hi) {
    return std::uniform_real_distribution<>(lo, hi)(rng);
  };
  uint8_t seen = 0;
  int compared = 0;
  for (const int policies : {64, 1024, 4096}) {
    for (size_t si = 0; si < scenarios.size(); ++si) {
      const Scenario& sc = scenarios[si];
      PlannerParams params = small_params(policies, 2, 3);
      params.rollout = RolloutKernel::kScalar;
      Planner scalar(sc, params);
      ASSERT_EQ(scalar.rollout_kernel(), RolloutKernel::kScalar);
      std::vector<std::unique_ptr<Planner>> vectorised;
      for (RolloutKernel k : kernels) {
        params.rollout = k;
        vectorised.push_back(std::make_unique<Planner>(sc, params));
        ASSERT_EQ(vectorised.back()->rollout_kernel(), k);
      }
      for (int i = 0; i < 6; ++i) {
        VehicleState s = sc.ego;
        if (i > 0) {
          s.x += uniform(-5.0, si == 0 ? 120.0 : 60.0);
          s.y += uniform(-1.5, 1.5);
          s.yaw += uniform(-0.3, 0.3);
          s.v = i == 1 ? 0.0 : uniform(0.0, 25.0);
          s.a = uniform(-6.0, 3.0);
          s.steer = uniform(-0.4, 0.4);
        }
        const double t = 0.1 * i;
        scalar.reset();
        const PolicySet ref = scalar.plan(s, test::theta_default(), t);
        if (ref.status == PlanStatus::kOffMap) continue;
        ASSERT_TRUE(ref.status == PlanStatus::kOk || ref.status == PlanStatus::kNoValidPolicy)
            << ref.message;
        for (uint8_t r : ref.invalid_reason) seen |= r;
        std::vector<int> all(policies);
        for (int p = 0; p < policies; ++p) all[p] = p;
        const size_t rows = static_cast<size_t>(scalar.num_steps() + 1) * kStateDim;
        std::vector<float> ref_states(all.size() * rows), states(all.size() * rows);
        scalar.policy_states(all, ref_states.data());
        for (size_t v = 0; v < vectorised.size(); ++v) {
          Planner& planner = *vectorised[v];
          planner.reset();
          const PolicySet& got = planner.plan(s, test::theta_default(), t);
          const std::string where = std::string(to_string(kernels[v])) + ", P " +
                                    std::to_string(policies) + ", scenario " + std::to_string(si) +
                                    ", state " + std::to_string(i);
          ASSERT_EQ(got.status, ref.status) << where;
          EXPECT_EQ(got.features, ref.features) << where;
          EXPECT_EQ(got.invalid_reason, ref.invalid_reason) << where;
          EXPECT_EQ(got.valid, ref.valid) << where;
          EXPECT_EQ(got.value, ref.value) << where;
          EXPECT_EQ(got.actions, ref.actions) << where;
          EXPECT_EQ(got.optimal_index, ref.optimal_index) << where;
          planner.policy_states(all, states.data());
          // NaN-safe bitwise comparison (a rollout past the map keeps finite states anyway).
          EXPECT_EQ(std::memcmp(states.data(), ref_states.data(), states.size() * sizeof(float)), 0)
              << where;
          ++compared;
        }
      }
    }
  }
  EXPECT_GE(compared, 30);
  for (uint8_t bit :
       {kCurbContact, kObjectContact, kRedLight, kLatAccelLimit, kOffMap, kRoadUserContact}) {
    EXPECT_TRUE(seen & bit) << "no policy had invalid bit " << int(bit) << ": the cases do not "
                            << "cover it";
  }
}

TEST(Planner, AStateRowHoldsTheCommandedAccelerationAtItsStepsEnd) {
  // The rows' acceleration is the command's linear ramp at each step's end (what the next
  // cycle starts from), and a step's speed change is the mean of its two rows: a closed loop
  // that executes a row goes on from its own plan's command, not half a step behind it.
  const Scenario sc = straight();
  Planner planner(sc, small_params(1024, 2, 4));
  VehicleState s = sc.ego;
  s.v = 10.0;
  s.a = -3.0;
  const PolicySet& set = planner.plan(s, test::theta_default(), 0.0);
  ASSERT_EQ(set.status, PlanStatus::kOk) << set.message;
  const int steps = 12;  // the first segment of 50 steps: 1 + 50 / 4 - 1
  const double dt = 0.1;
  for (const int p : {set.optimal_index, 0, 511, 1023}) {
    const RowMatrixXd rows = test::policy_states(planner, p);
    const double accel1 = set.actions(p, 1);
    EXPECT_DOUBLE_EQ(rows(0, 4), -3.0);
    for (int k = 1; k <= steps; ++k) {
      const double ramp = -3.0 + (accel1 + 3.0) * k / steps;
      EXPECT_NEAR(rows(k, 4), ramp, 1e-5) << "policy " << p << ", step " << k;
      const double mean = 0.5 * (rows(k - 1, 4) + rows(k, 4));
      EXPECT_NEAR((rows(k, 3) - rows(k - 1, 3)) / dt, mean, 1e-3) << "policy " << p;
    }
  }
  // Standing with a braking command: the car holds, and its rows say 0.
  s.v = 0.0;
  s.a = -2.0;
  const PolicySet& standing = planner.plan(s, test::theta_default(), 0.1);
  ASSERT_NE(standing.status, PlanStatus::kInvalidInput) << standing.message;
  int held = 0;
  for (int p = 0; p < planner.num_policies(); p += 37) {
    const RowMatrixXd rows = test::policy_states(planner, p);
    const double accel1 = standing.actions(p, 1);
    for (int k = 1; k <= steps; ++k) {
      const double ramp = -2.0 + (accel1 + 2.0) * k / steps;
      if (rows(k, 3) > 0.0 || ramp >= 0.0) break;
      EXPECT_EQ(rows(k, 4), 0.0) << "policy " << p << ", step " << k;
      ++held;
    }
  }
  EXPECT_GT(held, 0);
}

TEST(Planner, CullingTheRoadUsersPerSegmentChangesNoFeature) {
  // Road users in the band the culling decides on: 12-90 m from the ego, standing or driving
  // towards it, across or away, one of them leaving the recording mid-horizon (the oracle's
  // NaN). Nothing else is near, so a user that a policy passes at the edge of its cutoff is
  // all the proximity there is: a user culled that comes within its reach changes the feature.
  test::StraightRoad road;
  road.length_m = 500.0;
  std::mt19937 rng(5);
  auto uniform = [&](double lo, double hi) {
    return std::uniform_real_distribution<>(lo, hi)(rng);
  };
  for (int u = 0; u < 40; ++u) {
    const double bearing = uniform(-M_PI, M_PI), dist = uniform(12.0, 90.0);
    const double x = 200.0 + dist * std::cos(bearing), y = dist * std::sin(bearing);
    const double speed = u % 3 == 0 ? 0.0 : uniform(0.0, 20.0);
    const double yaw = u % 2 == 0 ? bearing + M_PI + uniform(-0.5, 0.5) : uniform(-M_PI, M_PI);
    RoadUser user;
    user.id = u + 1;
    const double end = u == 7 ? 2.0 : 20.0;  // user 8 leaves after 2 s
    user.trajectory = {
        {0.0, x, y, yaw, speed},
        {end, x + speed * end * std::cos(yaw), y + speed * end * std::sin(yaw), yaw, speed}};
    road.users.push_back(user);
  }
  const Scenario sc = road.build(test::state_at(200.0, 0.0, 10.0));
  int tails = 0;
  for (const PredictionMode mode : {PredictionMode::kConstantVelocity, PredictionMode::kOracle}) {
    for (const RolloutKernel kernel : {RolloutKernel::kScalar, RolloutKernel::kSse2}) {
      PlannerParams params = small_params(4096, 2, 1);
      params.prediction = mode;
      params.rollout = kernel;
      params.cull_users = false;
      Planner all(sc, params);
      params.cull_users = true;
      Planner culled(sc, params);
      for (int i = 0; i < 5; ++i) {
        VehicleState s = sc.ego;
        s.v = i == 0 ? 0.0 : uniform(0.0, 25.0);
        s.a = uniform(-6.0, 3.0);
        s.steer = uniform(-0.3, 0.3);
        s.yaw = uniform(-0.2, 0.2);
        const double t = 0.1 * i;
        all.reset();
        culled.reset();
        const PolicySet ref = all.plan(s, test::theta_default(), t);
        ASSERT_TRUE(ref.status == PlanStatus::kOk || ref.status == PlanStatus::kNoValidPolicy)
            << ref.message;
        const PolicySet& got = culled.plan(s, test::theta_default(), t);
        EXPECT_EQ(got.status, ref.status);
        const std::string where = std::string(to_string(kernel)) + ", mode " +
                                  std::to_string(static_cast<int>(mode)) + ", state " +
                                  std::to_string(i);
        EXPECT_EQ(got.features, ref.features) << where;
        EXPECT_EQ(got.invalid_reason, ref.invalid_reason) << where;
        EXPECT_EQ(got.optimal_index, ref.optimal_index) << where;
        for (int p = 0; p < ref.features.rows(); ++p) {
          const float prox = ref.features(p, kProximity);
          tails += prox > 0.0f && prox < 1e-4f ? 1 : 0;
        }
      }
    }
  }
  // The band was exercised: policies whose only proximity is a user at the edge of its cutoff.
  EXPECT_GT(tails, 100);
}

TEST(Planner, ARolloutKernelTheCpuCannotRunIsRefusedByName) {
  PlannerParams params = small_params();
  params.rollout = static_cast<RolloutKernel>(9);
  EXPECT_THAT([&] { params.validate(); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("PlannerParams: rollout must be")));
  if (!cpu_supports(RolloutKernel::kAvx2)) {
    params.rollout = RolloutKernel::kAvx2;
    EXPECT_THAT([&] { params.validate(); },
                ThrowsMessage<std::invalid_argument>(HasSubstr("avx2 needs AVX2")));
  }
  EXPECT_STREQ(to_string(RolloutKernel::kAvx2), "avx2");
}

TEST(PlanStatus, HasNames) {
  EXPECT_STREQ(to_string(PlanStatus::kOk), "ok");
  EXPECT_STREQ(to_string(PlanStatus::kNoValidPolicy), "no_valid_policy");
  EXPECT_STREQ(to_string(PlanStatus::kDeadline), "deadline");
  EXPECT_STREQ(to_string(PlanStatus::kInvalidInput), "invalid_input");
  EXPECT_STREQ(to_string(PlanStatus::kOffMap), "off_map");
}

}  // namespace
}  // namespace dse
