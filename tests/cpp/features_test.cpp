// The 15 path-integral features and the invalidity rules of features.hpp, checked on small
// scenarios built in code against closed forms or against the policy's own rollout.
#include "dse/features.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <tuple>

#include "dse/footprint.hpp"
#include "dse/planner.hpp"
#include "test_scenarios.hpp"

namespace dse {
namespace {

using test::state_at;
using test::StraightRoad;
using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

constexpr double kL = 2.7;         // default wheelbase
constexpr double kCentre = 1.35;   // rear axle to vehicle centre
constexpr double kHalfLen = 2.25;  // vehicle centre to front bumper
constexpr double kRadius = 0.9;    // half the vehicle width

// Relative tolerance for float accumulations.
double tol(double expected) { return 2e-4 * std::abs(expected) + 1e-5; }

class Features : public ::testing::Test {
 protected:
  const PolicySet& plan(const Scenario& sc, const PlannerParams& params, double time_s = 0.0) {
    planner_ = std::make_unique<Planner>(sc, params);
    params_ = params;
    const PolicySet& set = planner_->plan(sc.ego, test::theta_default(), time_s);
    EXPECT_TRUE(set.status == PlanStatus::kOk || set.status == PlanStatus::kNoValidPolicy)
        << to_string(set.status) << ": " << set.message;
    EXPECT_EQ(set.num_evaluated, planner_->num_policies());
    return set;
  }
  double f(int policy, int feature) const { return planner_->last().features(policy, feature); }
  RowMatrixXd states(int policy) const { return test::policy_states(*planner_, policy); }
  // Sum of the discount weights over the whole horizon.
  double W() const { return test::weight_sum(params_); }
  // Mid-step steering of policy p at steps 0..N (entry 0 unused): linear between the controls.
  std::vector<double> steer_mid(int p, double root_steer) const {
    const PolicyTree& tree = planner_->tree();
    std::vector<double> out(tree.num_steps() + 1, 0.0);
    double steer0 = root_steer;
    for (int level = 0; level < kNumControlPoints; ++level) {
      const double steer1 = planner_->last().actions(p, 2 * level);
      const int steps = tree.segment_steps(level);
      for (int j = 0; j < steps; ++j) {
        out[tree.segment_begin(level) + j] = steer0 + (steer1 - steer0) * (j + 0.5) / steps;
      }
      steer0 = steer1;
    }
    return out;
  }

  std::unique_ptr<Planner> planner_;
  PlannerParams params_;
};

// --- 2 lon_velocity -----------------------------------------------------------------------------

TEST_F(Features, LonVelocityAtConstantSpeedIsTheSquaredErrorTimesTheWeightSum) {
  StraightRoad road;  // v_ref = 10
  for (double v : {6.0, 12.0}) {
    plan(road.build(state_at(10.0, 0.0, v)), test::analytic_params());
    const RowMatrixXd s = states(0);
    for (int k = 0; k < s.rows(); ++k) ASSERT_NEAR(s(k, 3), v, 1e-6) << "constant speed";
    EXPECT_NEAR(f(0, kLonVelocity), (v - 10.0) * (v - 10.0) * W(), tol(16.0 * W())) << v;
    // Nothing else of a straight, constant-speed drive on the centreline costs anything.
    for (int i : {kLonAcceleration, kLonJerk, kLatAcceleration, kLatJerk, kCenterline, kDirection,
                  kLatOvershooting, kLaneChangeDelay, kStateClass, kEndDirection, kMinProgress}) {
      EXPECT_NEAR(f(0, i), 0.0, 1e-6) << feature_names()[i];
    }
  }
}

TEST_F(Features, LonVelocityUsesTheRouteLanesSpeedLimit) {
  StraightRoad road;
  road.speed_limit_mps = 15.0;
  plan(road.build(state_at(10.0, 0.0, 12.0)), test::analytic_params());
  EXPECT_NEAR(f(0, kLonVelocity), 9.0 * W(), tol(9.0 * W()));
}

// features.hpp: the reference is capped by sqrt(v_ahead^2 + 2 follow_decel (s_ahead - s_front)),
// s_ahead a stop line whose light is not green less stop_standoff (v_ahead 0).
TEST_F(Features, LonVelocityReferenceIsCappedByTheSpeedThatStopsAtARedLine) {
  const double front = 10.0 + kCentre + kHalfLen;  // 13.6, standing
  const VehicleState standing = state_at(10.0, 0.0, 0.0);
  PlannerParams params = test::analytic_params();  // follow_decel 2, stop_standoff 1
  plan(StraightRoad().stop_line(30.0).build(standing), params);
  const double cap = std::sqrt(2.0 * 2.0 * (30.0 - 1.0 - front));  // 7.85 < v_ref 10
  EXPECT_NEAR(f(0, kLonVelocity), cap * cap * W(), tol(cap * cap * W()));
  // Standing at the line costs nothing; green or no cap: the speed limit again.
  plan(StraightRoad().stop_line(front + 0.5).build(standing), params);
  EXPECT_NEAR(f(0, kLonVelocity), 0.0, 1e-6);
  plan(StraightRoad().stop_line(30.0, /*red=*/false).build(standing), params);
  EXPECT_NEAR(f(0, kLonVelocity), 100.0 * W(), tol(100.0 * W()));
  params.features.follow_decel_mps2 = 0.0;
  plan(StraightRoad().stop_line(front + 0.5).build(standing), params);
  EXPECT_NEAR(f(0, kLonVelocity), 100.0 * W(), tol(100.0 * W()));
  // Green for the first 2 s, red after: the speed limit until then, capped from then on.
  StraightRoad later;
  later.stop_line(front + 0.5);
  later.stop_lines[0].light->green_s = 2.0;
  params.features.follow_decel_mps2 = 2.0;
  plan(later.build(standing), params);
  const double green = test::weight_sum(params, 1, 19);
  EXPECT_NEAR(f(0, kLonVelocity), 100.0 * green, tol(100.0 * green));
}

TEST_F(Features, LonVelocityReferenceFollowsTheRoadUserAheadInTheRouteLane) {
  // A car 4.5 m long driving at 6 m/s, its rear 10 m ahead of the ego's front bumper; the ego
  // at 6 m/s keeps the gap: cap = sqrt(6^2 + 2 * 2 * (10 - follow_gap 2)) = 8.25 < 10.
  const double front = 10.0 + kCentre + kHalfLen;
  auto road_with = [&](double y, double rear_s, double v) {
    StraightRoad road;
    RoadUser user;
    user.id = 1;
    user.length_m = 4.5;
    user.width_m = 1.8;
    user.trajectory = {{0.0, rear_s + 2.25, y, 0.0, v}};
    road.users.push_back(user);
    return road.build(state_at(10.0, 0.0, 6.0));
  };
  const PlannerParams params = test::analytic_params();
  plan(road_with(0.0, front + 10.0, 6.0), params);
  const double cap = std::sqrt(36.0 + 4.0 * 8.0);
  EXPECT_NEAR(f(0, kLonVelocity), std::pow(6.0 - cap, 2) * W(),
              2e-2 * std::pow(6.0 - cap, 2) * W());
  // A faster car ahead, one in the next lane, one behind: the speed limit (16 W).
  for (const auto& [y, rear_s, v] :
       {std::tuple{0.0, front + 10.0, 14.0}, std::tuple{3.5, front + 10.0, 6.0},
        std::tuple{0.0, front - 20.0, 6.0}}) {
    plan(road_with(y, rear_s, v), params);
    EXPECT_NEAR(f(0, kLonVelocity), 16.0 * W(), tol(16.0 * W())) << y << " " << rear_s << " " << v;
  }
  // Standing closer than the gap behind a standing car costs no velocity.
  StraightRoad queue;
  queue.object(front + 1.0 + 2.25, 0.0, 4.5, 1.8);
  plan(queue.build(state_at(10.0, 0.0, 0.0)), params);
  EXPECT_NEAR(f(0, kLonVelocity), 0.0, 1e-3);
}

TEST_F(Features, TheWeightsAreTheDiscountOverTheStepsOfTheHorizon) {
  // f = sum_{k=1..N} gamma^(k dt) dt * g for a constant g: check the discount, the step and the
  // horizon each change the sum as documented.
  const Scenario sc = StraightRoad().build(state_at(10.0, 0.0, 8.0));
  for (const auto& [gamma, horizon, dt] : {std::tuple{0.9, 5.0, 0.1}, std::tuple{0.5, 5.0, 0.1},
                                           std::tuple{1.0, 5.0, 0.1}, std::tuple{0.9, 3.0, 0.2}}) {
    PlannerParams params = test::analytic_params();
    params.features.discount_per_s = gamma;
    params.tree.horizon_s = horizon;
    params.tree.dt_s = dt;
    plan(sc, params);
    double w = 0.0;
    const int N = static_cast<int>(std::lround(horizon / dt));
    for (int k = 1; k <= N; ++k) w += std::pow(gamma, k * dt) * dt;
    EXPECT_NEAR(f(0, kLonVelocity), 4.0 * w, tol(4.0 * w)) << gamma << " " << horizon << " " << dt;
  }
}

// --- 0, 1, 2, 3, 4, 5, 6, 9 on the policy's own rollout ------------------------------------------

TEST_F(Features, RunningFeaturesMatchTheirDefinitionOnEachPolicysRollout) {
  StraightRoad road;
  VehicleState ego = state_at(10.0, 0.5, 8.0, 0.02, 0.01);
  ego.a = 0.5;
  PlannerParams params;
  params.tree.branching = {4, 4, 2, 2};
  params.tree.seed = 3;
  params.num_threads = 1;
  const PolicySet& set = plan(road.build(ego), params);
  const PolicyTree& tree = planner_->tree();
  const double dt = params.tree.dt_s;
  const double side = 1.0;  // starts at d = +0.5 (plus the heading's share): left of the centre
  int swerving = 0;
  for (int p = 0; p < set.features.rows(); ++p) {
    const RowMatrixXd s = states(p);
    double e[kNumFeatures] = {};
    double steer0 = ego.steer, accel0 = ego.a;
    for (int level = 0; level < kNumControlPoints; ++level) {
      const double steer1 = set.actions(p, 2 * level), accel1 = set.actions(p, 2 * level + 1);
      const int steps = tree.segment_steps(level);
      const double T = steps * dt;
      const double rate = (steer1 - steer0) / T, jerk = (accel1 - accel0) / T;
      for (int j = 0; j < steps; ++j) {
        const int k = tree.segment_begin(level) + j;
        const double w = test::weight(params, k);
        // The step's acceleration is the command's mean over it (the rows hold the command at
        // each step's end); a car standing with a braking command holds (step_travel).
        const double v = s(k, 3), yaw = s(k, 2), v_prev = s(k - 1, 3);
        const double a_mid = accel0 + (accel1 - accel0) * (j + 0.5) / steps;
        const double a = v_prev + a_mid * dt < 0.0 && !(v_prev > 0.0) ? 0.0 : a_mid;
        const double steer_mid = steer0 + (steer1 - steer0) * (j + 0.5) / steps;
        const double kappa = std::tan(steer_mid) / kL;
        const double lat = test::centre_of(s, k, kL).y();  // the route is the x axis
        const double j_lon = (v > 0.0 || a != 0.0) ? jerk : 0.0;
        const double j_lat =
            2.0 * v * a * kappa + v * v * rate / (kL * std::cos(steer_mid) * std::cos(steer_mid));
        e[kLonAcceleration] += w * a * a;
        e[kLonJerk] += w * j_lon * j_lon;
        e[kLonVelocity] += w * (v - 10.0) * (v - 10.0);
        e[kLatAcceleration] += w * std::pow(v * v * kappa, 2);
        e[kLatJerk] += w * j_lat * j_lat;
        e[kCenterline] += w * lat * lat;
        e[kDirection] += w * (1.0 - std::cos(yaw));
        e[kLatOvershooting] += w * std::pow(std::max(0.0, -side * lat), 2);
      }
      steer0 = steer1;
      // At standstill a braking command only holds the car: the next segment starts from 0.
      const int last = tree.segment_begin(level) + steps - 1;
      accel0 = (s(last, 3) <= 0.0 && accel1 < 0.0) ? 0.0 : accel1;
    }
    for (int i : {kLonAcceleration, kLonJerk, kLonVelocity, kLatAcceleration, kLatJerk, kCenterline,
                  kDirection, kLatOvershooting}) {
      EXPECT_NEAR(f(p, i), e[i], 1e-3 * e[i] + 1e-4)
          << "policy " << p << ": " << feature_names()[i];
    }
    swerving += e[kLatOvershooting] > 0.01;
  }
  EXPECT_GT(swerving, 0) << "some policies should cross the centreline";
}

// --- 0, 1 lon_acceleration, lon_jerk -------------------------------------------------------------

TEST_F(Features, BrakingWhileStandingCostsNoAccelerationOrJerk) {
  // A single child keeps the parent's command: -2 m/s^2 while standing still.
  VehicleState ego = state_at(10.0, 0.0, 0.0);
  ego.a = -2.0;
  PlannerParams params;
  params.tree.branching = {1, 1, 1, 1};
  params.tree.jitter = false;
  plan(StraightRoad().build(ego), params);
  EXPECT_LT(planner_->last().actions(0, 1), -1.0f) << "a braking command";
  EXPECT_EQ(f(0, kLonAcceleration), 0.0);
  EXPECT_EQ(f(0, kLonJerk), 0.0);
  const RowMatrixXd s = states(0);
  for (int k = 0; k < s.rows(); ++k) EXPECT_EQ(s(k, 3), 0.0) << "the vehicle must not reverse";
}

TEST_F(Features, LonAccelerationAndJerkOfAnAccelerationRampAreTheClosedForm) {
  // 3 x 3 level-0 children at cell centres; the middle steering column (children 3, 4, 5)
  // accelerates at a_mid - a1, a_mid = 0, a_mid + a1 (symmetric limits), each then held. The ramp
  // over steps 1..12 (1.2 s) has jerk a1 / 1.2 s.
  StraightRoad road;
  const PolicySet& set =
      plan(road.build(state_at(10.0, 0.0, 10.0)), test::analytic_params({9, 1, 1, 1}));
  const double a1 = set.actions(5, 1);
  ASSERT_GT(a1, 0.5);
  // Child 3 (steering cell 1, acceleration cell 0) is the emergency brake at the jerk limit.
  const VehicleParams& vp = params_.vehicle;
  EXPECT_NEAR(set.actions(3, 1), std::max(vp.min_accel_mps2, -vp.max_jerk_mps3 * 1.2), 1e-6);
  EXPECT_NEAR(set.actions(4, 1), 0.0, 1e-7);
  for (int p : {3, 4, 5}) {
    EXPECT_NEAR(set.actions(p, 0), 0.0, 1e-7) << "straight ahead";
    for (int level = 1; level < kNumControlPoints; ++level) {
      EXPECT_EQ(set.actions(p, 2 * level + 1), set.actions(p, 1)) << "the acceleration is held";
    }
  }
  const double jerk = a1 / 1.2;
  const double f1 = jerk * jerk * test::weight_sum(params_, 1, 12);
  double f0 = a1 * a1 * test::weight_sum(params_, 13, 50);
  for (int k = 1; k <= 12; ++k) f0 += test::weight(params_, k) * std::pow(a1 * (k - 0.5) / 12, 2);
  for (int p : {5}) {
    EXPECT_NEAR(f(p, kLonJerk), f1, tol(f1)) << "policy " << p;
    EXPECT_NEAR(f(p, kLonAcceleration), f0, tol(f0)) << "policy " << p;
  }
  EXPECT_EQ(f(4, kLonJerk), 0.0);
  EXPECT_EQ(f(4, kLonAcceleration), 0.0);
  // Faster than v_ref costs velocity; slower too, by the same closed form's sign-free square.
  EXPECT_GT(f(5, kLonVelocity), f(4, kLonVelocity));
  EXPECT_GT(f(3, kLonVelocity), f(4, kLonVelocity));
  EXPECT_GT(f(3, kLonJerk), f1) << "the brake ramps harder than the sampled children";
}

// --- 3, 4 lat_acceleration, lat_jerk -------------------------------------------------------------

TEST_F(Features, LatAccelerationOfAConstantCurvaturePolicyIsTheClosedForm) {
  StraightRoad road;
  const double steer = 0.02, v = 10.0;
  plan(road.build(state_at(10.0, 0.0, v, 0.0, steer)), test::analytic_params());
  const double a_lat = v * v * std::tan(steer) / kL;
  EXPECT_NEAR(f(0, kLatAcceleration), a_lat * a_lat * W(), 1e-3 * a_lat * a_lat * W());
  EXPECT_NEAR(f(0, kLatJerk), 0.0, 1e-4) << "constant curvature at constant speed";
}

TEST_F(Features, LatJerkOfASteeringRampIsTheClosedForm) {
  // Three level-0 children steering -s, 0, +s (cell centres), each then held: the ramp over the
  // first 12 steps has steer rate s / 1.2 s at constant speed, so j_lat = v^2 rate / (L cos^2).
  StraightRoad road;
  const double v = 10.0;
  const PolicySet& set =
      plan(road.build(state_at(10.0, 0.0, v)), test::analytic_params({3, 1, 1, 1}));
  ASSERT_EQ(set.actions.rows(), 3);
  const double s1 = set.actions(2, 0);
  ASSERT_GT(s1, 0.02);
  EXPECT_NEAR(set.actions(0, 0), -s1, 1e-6);
  EXPECT_NEAR(set.actions(1, 0), 0.0, 1e-7);
  for (int level = 1; level < kNumControlPoints; ++level) {
    EXPECT_NEAR(set.actions(2, 2 * level), s1, 1e-6) << "the steering is held";
  }
  const double rate = s1 / 1.2;
  double lat_jerk = 0.0, lat_acc = 0.0;
  for (int k = 1; k <= 50; ++k) {
    const double steer_mid = k <= 12 ? s1 * (k - 0.5) / 12.0 : s1;
    const double c = std::cos(steer_mid);
    const double w = test::weight(params_, k);
    if (k <= 12) lat_jerk += w * std::pow(v * v * rate / (kL * c * c), 2);
    lat_acc += w * std::pow(v * v * std::tan(steer_mid) / kL, 2);
  }
  EXPECT_NEAR(f(2, kLatJerk), lat_jerk, tol(lat_jerk));
  EXPECT_NEAR(f(0, kLatJerk), lat_jerk, tol(lat_jerk)) << "the mirror image costs the same";
  EXPECT_NEAR(f(2, kLatAcceleration), lat_acc, tol(lat_acc));
  EXPECT_EQ(f(1, kLatJerk), 0.0);
  EXPECT_EQ(f(1, kLatAcceleration), 0.0);
}

// --- 5 centerline ------------------------------------------------------------------------------

TEST_F(Features, CenterlineOfAnOffsetParallelDriveIsTheSquaredOffsetTimesTheWeightSum) {
  StraightRoad road;
  for (double d : {1.0, -1.0, 0.5}) {
    plan(road.build(state_at(10.0, d, 10.0)), test::analytic_params());
    EXPECT_NEAR(f(0, kCenterline), d * d * W(), tol(d * d * W())) << "d = " << d;
  }
}

TEST_F(Features, ASwervingPolicyCostsMoreCenterlineThanOneKeepingTheLane) {
  StraightRoad road;
  const PolicySet& set =
      plan(road.build(state_at(10.0, 0.0, 10.0)), test::analytic_params({3, 1, 1, 1}));
  EXPECT_NEAR(f(1, kCenterline), 0.0, 1e-6);  // straight ahead on the centreline
  EXPECT_GT(f(0, kCenterline), 1.0);
  EXPECT_GT(f(2, kCenterline), 1.0);
  // Left and right swerves are mirror images.
  EXPECT_NEAR(f(0, kCenterline), f(2, kCenterline), 1e-3 * f(2, kCenterline));
  EXPECT_GT(set.value[1], set.value[0]);
}

// --- 6, 13 direction, end_direction --------------------------------------------------------------

TEST_F(Features, DirectionAndEndDirectionOfAHeadingOffsetAreOneMinusCos) {
  StraightRoad road;
  for (double yaw : {0.1, -0.1, 0.3}) {
    plan(road.build(state_at(10.0, 0.0, 10.0, yaw)), test::analytic_params());
    const double g = 1.0 - std::cos(yaw);
    EXPECT_NEAR(f(0, kDirection), g * W(), tol(g * W())) << "yaw = " << yaw;
    EXPECT_NEAR(f(0, kEndDirection), g, 1e-3 * g) << "yaw = " << yaw;
  }
}

TEST_F(Features, DirectionIsMeasuredAgainstTheLaneHeading) {
  // A lane heading north-east: driving along it costs no direction, driving along +x does.
  Lane lane;
  lane.id = 1;
  lane.speed_limit_mps = 10.0;
  lane.centerline = Polyline({{0, 0}, {200, 200}});
  Scenario sc;
  sc.road = RoadModel({lane}, {}, {}, {});
  sc.route_lanes = {1};
  sc.ego = state_at(10.0, 10.0, 10.0, M_PI_4);
  plan(sc, test::analytic_params());
  EXPECT_NEAR(f(0, kDirection), 0.0, 1e-5);
  EXPECT_NEAR(f(0, kEndDirection), 0.0, 1e-5);
  sc.ego = state_at(10.0, 10.0, 2.0, 0.0);
  plan(sc, test::analytic_params());
  const double g = 1.0 - std::cos(M_PI_4);
  EXPECT_NEAR(f(0, kDirection), g * W(), 2e-3 * g * W());
}

// --- 7 proximity -------------------------------------------------------------------------------

TEST_F(Features, ProximityToARoadUserAlongsideIsExpOfMinusClearance) {
  StraightRoad road;
  RoadUser user;  // drives alongside the ego's centre, 5 m to the left, at the same speed
  user.id = 1;
  user.length_m = 4.5;
  user.width_m = 1.8;
  user.trajectory = {{0.0, 10.0 + kCentre, 5.0, 0.0, 10.0}};
  road.users.push_back(user);
  const double clearance = 5.0 - (0.9 + 0.25 * 4.5) - kRadius;
  for (double sigma : {1.0, 2.0}) {
    PlannerParams params = test::analytic_params();
    params.features.proximity_sigma_m = sigma;
    plan(road.build(state_at(10.0, 0.0, 10.0)), params);
    const double expected = std::exp(-clearance / sigma) * W();
    EXPECT_NEAR(f(0, kProximity), expected, 1e-3 * expected) << "sigma = " << sigma;
    EXPECT_EQ(f(0, kManeuverSpace), 0.0) << "a user in the next lane is no route obstacle";
  }
}

TEST_F(Features, ProximityToAStaticObjectRecoversItsClearance) {
  // A long 1 m wide object beside the road, its edge at y = -3.5: clearance 3.5 - 0.9 = 2.6.
  StraightRoad road;
  road.object(75.0, -4.0, 150.0, 1.0);
  PlannerParams params = test::analytic_params();
  plan(road.build(state_at(10.0, 0.0, 10.0)), params);
  ASSERT_GT(f(0, kProximity), 0.0);
  const double clearance = -std::log(f(0, kProximity) / W());
  EXPECT_NEAR(clearance, 2.6, params.maps.resolution_m);
  EXPECT_EQ(planner_->last().invalid_reason[0], kValid);
}

TEST_F(Features, ProximityToARedStopLineAheadIsExpOfMinusGapOverSigmaStop) {
  // Standing at x = 10: the front bumper is at s = 10 + 1.35 + 2.25 = 13.6, the line at 20.
  const double gap = 20.0 - (10.0 + kCentre + kHalfLen);
  for (double sigma : {3.0, 1.5}) {
    PlannerParams params = test::analytic_params();
    params.features.stop_sigma_m = sigma;
    plan(StraightRoad().stop_line(20.0).build(state_at(10.0, 0.0, 0.0)), params);
    const double expected = std::exp(-gap / sigma) * W();
    EXPECT_NEAR(f(0, kProximity), expected, 1e-3 * expected) << "sigma = " << sigma;
  }
  plan(StraightRoad().stop_line(20.0, /*red=*/false).build(state_at(10.0, 0.0, 0.0)),
       test::analytic_params());
  EXPECT_EQ(f(0, kProximity), 0.0) << "a green light demands no stop";
  plan(StraightRoad().stop_line(5.0).build(state_at(10.0, 0.0, 0.0)), test::analytic_params());
  EXPECT_EQ(f(0, kProximity), 0.0) << "a stop line behind the ego is passed";
}

// features.hpp: proximity holds exp(-c_stop / sigma_stop) "for the next stop line ahead".
// DISABLED: the planner sums the term over every stop line within reach whose light is not green
// (planner.cpp, Planner::rollout(), the loop over ctx.num_stops), so a second red line 3 m behind
// the first adds exp(-9.4 / 3) ~ 37% of the first's term.
TEST_F(Features, ProximityCountsOnlyTheNextStopLineAhead) {
  const VehicleState ego = state_at(10.0, 0.0, 0.0);
  plan(StraightRoad().stop_line(20.0).build(ego), test::analytic_params());
  const double one = f(0, kProximity);
  plan(StraightRoad().stop_line(20.0).stop_line(23.0).build(ego), test::analytic_params());
  EXPECT_NEAR(f(0, kProximity), one, 1e-3 * one);
}

// --- 8 curbs -----------------------------------------------------------------------------------

TEST_F(Features, CurbsRecoverTheClearanceAndFallWithDistance) {
  PlannerParams params = test::analytic_params();
  params.features.curb_margin_m = 2.0;
  StraightRoad road;
  road.curb(-1.75);
  double previous = 1e9;
  for (double y : {-0.3, 0.0, 0.5}) {
    plan(road.build(state_at(10.0, y, 10.0)), params);
    const double clearance = (y + 1.75) - kRadius;
    const double recovered = params.features.curb_margin_m - std::sqrt(f(0, kCurbs) / W());
    EXPECT_NEAR(recovered, clearance, params.maps.resolution_m) << "y = " << y;
    EXPECT_LT(f(0, kCurbs), previous);
    previous = f(0, kCurbs);
    EXPECT_EQ(planner_->last().invalid_reason[0], kValid);
  }
  // Beyond the margin a curb costs nothing.
  plan(road.build(state_at(10.0, 1.5, 10.0)), params);
  EXPECT_EQ(f(0, kCurbs), 0.0);
  plan(StraightRoad().build(state_at(10.0, 0.0, 10.0)), params);
  EXPECT_EQ(f(0, kCurbs), 0.0) << "no curb at all";
}

// --- 9 lat_overshooting ------------------------------------------------------------------------

TEST_F(Features, OvershootingCountsOnlyThePartPastTheCentrelineAwayFromTheStartSide) {
  StraightRoad road;
  const PlannerParams params = test::analytic_params();
  auto expected_over = [&](double side) {
    const RowMatrixXd s = states(0);
    double e = 0.0;
    for (int k = 1; k < s.rows(); ++k) {
      const double lat = test::centre_of(s, k, kL).y();
      e += test::weight(params, k) * std::pow(std::max(0.0, -side * lat), 2);
    }
    return e;
  };
  // From the left (d0 = 0.5) drifting right across the centre: overshoots.
  plan(road.build(state_at(10.0, 0.5, 10.0, -0.05)), params);
  const double e = expected_over(1.0);
  EXPECT_GT(e, 0.5);
  EXPECT_NEAR(f(0, kLatOvershooting), e, tol(e));
  // From the left drifting further left: never past the centre.
  plan(road.build(state_at(10.0, 0.5, 10.0, 0.05)), params);
  EXPECT_EQ(f(0, kLatOvershooting), 0.0);
  // From the right (d0 = -0.5) drifting left across the centre: overshoots to the left.
  plan(road.build(state_at(10.0, -0.5, 10.0, 0.05)), params);
  const double e_left = expected_over(-1.0);
  EXPECT_GT(e_left, 0.5);
  EXPECT_NEAR(f(0, kLatOvershooting), e_left, tol(e_left));
  // Within the dead band (|d0| = 0.1 < 0.2) the start side is undefined: no overshooting.
  plan(road.build(state_at(10.0, 0.1, 10.0, -0.05)), params);
  EXPECT_EQ(f(0, kLatOvershooting), 0.0);
}

// --- 10 lane_change_delay, 11 state_class --------------------------------------------------------

TEST_F(Features, LaneChangeDelayCountsTimeOutsideTheRouteLanesHalfWidth) {
  StraightRoad road;  // half width 1.75
  plan(road.build(state_at(10.0, 2.0, 10.0)), test::analytic_params());
  EXPECT_NEAR(f(0, kLaneChangeDelay), W(), tol(W()));
  plan(road.build(state_at(10.0, -2.0, 10.0)), test::analytic_params());
  EXPECT_NEAR(f(0, kLaneChangeDelay), W(), tol(W()));
  plan(road.build(state_at(10.0, 1.5, 10.0)), test::analytic_params());
  EXPECT_EQ(f(0, kLaneChangeDelay), 0.0);
  road.width_m = 5.0;  // half width 2.5
  plan(road.build(state_at(10.0, 2.0, 10.0)), test::analytic_params());
  EXPECT_EQ(f(0, kLaneChangeDelay), 0.0);
}

TEST_F(Features, StateClassCountsTimeOutsideEveryLane) {
  StraightRoad road;
  plan(road.build(state_at(10.0, 3.0, 10.0)), test::analytic_params());
  EXPECT_NEAR(f(0, kStateClass), W(), tol(W()));
  plan(road.build(state_at(10.0, 0.5, 10.0)), test::analytic_params());
  EXPECT_EQ(f(0, kStateClass), 0.0);
}

// --- 12 maneuver_space -------------------------------------------------------------------------

TEST_F(Features, ManeuverSpaceComparesTheFreeSpaceWithTheRequiredSpace) {
  // Standing: required = space_min = 10 m; an object whose rear is 5 m ahead of the front bumper.
  const double front = 10.0 + kCentre + kHalfLen;
  plan(StraightRoad().object(front + 5.0 + 2.0, 0.0, 4.0, 1.8).build(state_at(10.0, 0.0, 0.0)),
       test::analytic_params());
  EXPECT_NEAR(f(0, kManeuverSpace), 0.25, 1e-3);
  // At 10 m/s the end front is 50 m further; the object's rear 10 m beyond it. Required is
  // max(10, v * headway) = 20 m with headway 2 s, 10 m with headway 1 s.
  const Scenario moving = StraightRoad()
                              .object(front + 50.0 + 10.0 + 2.0, 0.0, 4.0, 1.8)
                              .build(state_at(10.0, 0.0, 10.0));
  PlannerParams params = test::analytic_params();
  plan(moving, params);
  EXPECT_NEAR(f(0, kManeuverSpace), 0.25, 1e-3);
  params.features.headway_s = 1.0;
  plan(moving, params);
  EXPECT_NEAR(f(0, kManeuverSpace), 0.0, 1e-4);
  params.features.headway_s = 4.0;  // required 40 m: (1 - 10 / 40)^2
  plan(moving, params);
  EXPECT_NEAR(f(0, kManeuverSpace), 0.5625, 1e-3);
  // An object beside the lane is no route obstacle.
  plan(StraightRoad().object(front + 5.0 + 2.0, 4.5, 4.0, 1.8).build(state_at(10.0, 0.0, 0.0)),
       test::analytic_params());
  EXPECT_EQ(f(0, kManeuverSpace), 0.0);
}

// --- 14 min_progress ---------------------------------------------------------------------------

TEST_F(Features, MinProgressIsTheSquaredShortfallOfAFractionOfTheSpeedLimit) {
  PlannerParams params = test::analytic_params();
  plan(StraightRoad().build(state_at(10.0, 0.0, 0.0)), params);
  EXPECT_NEAR(f(0, kMinProgress), 400.0, 1e-2);  // p_min = 0.4 * 10 m/s * 5 s = 20 m, 0 driven
  params.features.progress_fraction = 0.2;
  plan(StraightRoad().build(state_at(10.0, 0.0, 0.0)), params);
  EXPECT_NEAR(f(0, kMinProgress), 100.0, 1e-2);
  // 2 m/s for 5 s: 10 m of 10 m.
  plan(StraightRoad().build(state_at(10.0, 0.0, 2.0)), params);
  EXPECT_NEAR(f(0, kMinProgress), 0.0, 1e-3);
  plan(StraightRoad().build(state_at(10.0, 0.0, 1.0)), params);
  EXPECT_NEAR(f(0, kMinProgress), 25.0, 1e-2);
}

TEST_F(Features, MinProgressIsCappedAtAStopLineWhoseLightIsNotGreen) {
  const double front = 10.0 + kCentre + kHalfLen;  // 13.6
  const VehicleState standing = state_at(10.0, 0.0, 0.0);
  PlannerParams params = test::analytic_params();
  params.features.stop_standoff_m = 0.0;
  plan(StraightRoad().stop_line(30.0).build(standing), params);
  EXPECT_NEAR(f(0, kMinProgress), std::pow(30.0 - front, 2), 1e-2);
  params.features.stop_standoff_m = 1.0;  // the stop aims 1 m before the line
  plan(StraightRoad().stop_line(30.0).build(standing), params);
  EXPECT_NEAR(f(0, kMinProgress), std::pow(30.0 - front - 1.0, 2), 1e-2);
  // A stop required right ahead: nothing to make up.
  plan(StraightRoad().stop_line(front + 0.4).build(standing), params);
  EXPECT_EQ(f(0, kMinProgress), 0.0);
  // Green: no cap.
  plan(StraightRoad().stop_line(30.0, /*red=*/false).build(standing), params);
  EXPECT_NEAR(f(0, kMinProgress), 400.0, 1e-2);
  // Green at planning time, red 2 s later: the cap looks at planning time only.
  StraightRoad later;
  later.stop_line(30.0);
  later.stop_lines[0].light->green_s = 2.0;
  plan(later.build(standing), params);
  EXPECT_NEAR(f(0, kMinProgress), 400.0, 1e-2);
}

TEST_F(Features, MinProgressIsCappedByARouteObstacle) {
  // features.hpp: p_min is "capped at the distance ... to a route obstacle". The object's rear is
  // 15 m ahead of the front bumper, less than the uncapped p_min of 20 m.
  const double front = 10.0 + kCentre + kHalfLen;
  plan(StraightRoad().object(front + 15.0 + 2.0, 0.0, 4.0, 1.8).build(state_at(10.0, 0.0, 0.0)),
       test::analytic_params());
  const double p_min = std::sqrt(f(0, kMinProgress));
  EXPECT_LE(p_min, 15.0 + 1e-3);
  EXPECT_LT(p_min, 20.0 - 1.0);
}

// --- invalidity --------------------------------------------------------------------------------

TEST_F(Features, CrossingARedStopLineIsInvalid) {
  const double stop_s = 40.0;
  // Where the front bumper first reaches the line (the route is the x axis): the lateral offset
  // of the vehicle centre there, or NaN if it never does.
  auto crossing_lateral = [&](int p) {
    const RowMatrixXd s = states(p);
    for (int k = 1; k < s.rows(); ++k) {
      const Point2 c = test::centre_of(s, k, kL);
      if (c.x() + kHalfLen >= stop_s) return c.y();
    }
    return std::nan("");
  };
  auto front_max = [&](int p) {
    const RowMatrixXd s = states(p);
    double m = -1e9;
    for (int k = 0; k < s.rows(); ++k) m = std::max(m, test::centre_of(s, k, kL).x() + kHalfLen);
    return m;
  };
  PlannerParams params;
  params.tree.branching = {16, 4, 2, 1};
  const PolicySet& set =
      plan(StraightRoad().stop_line(stop_s).build(state_at(10.0, 0.0, 10.0)), params);
  int crossed = 0, stopped = 0;
  for (int p = 0; p < set.features.rows(); ++p) {
    const double lat = crossing_lateral(p);
    const bool red = set.invalid_reason[p] & kRedLight;
    if (std::isnan(lat)) {
      EXPECT_FALSE(red) << "policy " << p << " stops before the line";
      stopped += front_max(p) < stop_s - 0.3;
    } else if (std::abs(lat) < 1.5) {
      // Crossing within the lane (the planner looks at the line within two half widths).
      EXPECT_TRUE(red) << "policy " << p << " crosses at lateral " << lat;
      EXPECT_FALSE(set.valid[p]);
      ++crossed;
    }
  }
  EXPECT_GT(crossed, 0);
  EXPECT_GT(stopped, 0);
  ASSERT_GE(set.optimal_index, 0);
  EXPECT_LT(front_max(set.optimal_index), stop_s) << "the optimal policy stops at the red light";
  // The same drive under a green or a yellow light is never a red-light violation.
  for (const double green : {60.0, 0.0}) {
    StraightRoad road;
    road.stop_line(stop_s);
    road.stop_lines[0].light->green_s = green;
    road.stop_lines[0].light->yellow_s = 60.0 - green;
    const PolicySet& other = plan(road.build(state_at(10.0, 0.0, 10.0)), params);
    for (int p = 0; p < other.features.rows(); ++p) {
      EXPECT_FALSE(other.invalid_reason[p] & kRedLight) << "policy " << p << ", green " << green;
    }
  }
}

TEST_F(Features, TouchingACurbIsInvalid) {
  PlannerParams params;
  params.tree.branching = {8, 4, 2, 1};
  StraightRoad road;
  road.curb(-1.75);
  // The centre starts 1.55 m from the curb: a clearance of 0.65 m for the car's rectangle.
  const PolicySet& set = plan(road.build(state_at(10.0, -0.2, 5.0)), params);
  int touching = 0, clear = 0;
  for (int p = 0; p < set.features.rows(); ++p) {
    const RowMatrixXd s = states(p);
    double clearance = 1e9;
    for (int k = 1; k < s.rows(); ++k) {
      // The rectangle's lowest corner above the curb at y = -1.75.
      const double yaw = s(k, 2);
      const double low =
          test::centre_of(s, k, kL).y() - 2.25 * std::abs(std::sin(yaw)) - kRadius * std::cos(yaw);
      clearance = std::min(clearance, low + 1.75);
    }
    const bool contact = set.invalid_reason[p] & kCurbContact;
    // The check covers the rectangle's ends with circles: it may flag a turned car up to their
    // over-cover (< 0.3 m) early, and the raster is 0.2 m.
    if (clearance < -0.2) {
      EXPECT_TRUE(contact) << "policy " << p << ", clearance " << clearance;
      ++touching;
    } else if (clearance > 0.5) {
      EXPECT_FALSE(contact) << "policy " << p << ", clearance " << clearance;
      ++clear;
    }
  }
  EXPECT_GT(touching, 0);
  EXPECT_GT(clear, 0);
}

TEST_F(Features, TouchingAStaticObjectIsInvalid) {
  PlannerParams params;
  params.tree.branching = {8, 4, 2, 1};
  // A 4 x 1.8 m box in the lane, centred at (40, 0).
  const PolicySet& set =
      plan(StraightRoad().object(40.0, 0.0, 4.0, 1.8).build(state_at(10.0, 0.0, 10.0)), params);
  int hit = 0, missed = 0;
  const OrientedBox object = OrientedBox::make(40.0, 0.0, 0.0, 4.0, 1.8);
  for (int p = 0; p < set.features.rows(); ++p) {
    const RowMatrixXd s = states(p);
    // The car's rectangle shrunk and grown by 0.2 m on every side: certainly in contact, or
    // certainly clear (the distance maps are rasterised at 0.2 m).
    bool deep = false, near = false;
    for (int k = 1; k < s.rows(); ++k) {
      const Point2 c = test::centre_of(s, k, kL);
      deep |= boxes_overlap(OrientedBox::make(c.x(), c.y(), s(k, 2), 4.1, 1.4), object);
      near |= boxes_overlap(OrientedBox::make(c.x(), c.y(), s(k, 2), 4.9, 2.2), object);
    }
    const bool contact = set.invalid_reason[p] & kObjectContact;
    if (deep) {
      EXPECT_TRUE(contact) << "policy " << p;
      ++hit;
    } else if (!near) {
      EXPECT_FALSE(contact) << "policy " << p;
      ++missed;
    }
  }
  EXPECT_GT(hit, 0);
  EXPECT_GT(missed, 0);
}

TEST_F(Features, ExceedingTheLateralAccelerationLimitIsInvalid) {
  PlannerParams params;
  params.tree.branching = {4, 2, 2, 2};
  // 10 m/s with 0.3 rad of steering: a_lat = 100 tan(0.3) / 2.7 = 11.4 m/s^2 > 6 at once, and the
  // steering rate limit cannot undo it within the first step.
  const PolicySet& set = plan(StraightRoad().build(state_at(10.0, 0.0, 10.0, 0.0, 0.3)), params);
  EXPECT_EQ(set.status, PlanStatus::kNoValidPolicy);
  EXPECT_EQ(set.num_valid, 0);
  for (int p = 0; p < set.features.rows(); ++p) {
    EXPECT_TRUE(set.invalid_reason[p] & kLatAccelLimit) << "policy " << p;
  }
  // The fallback is the highest-valued invalid policy.
  ASSERT_GE(set.optimal_index, 0);
  for (int p = 0; p < set.features.rows(); ++p)
    EXPECT_LE(set.value[p], set.value[set.optimal_index]);
  EXPECT_THAT(set.message, HasSubstr("no valid policy"));
  // From straight ahead the bit marks exactly the policies whose |v^2 kappa| exceeds 6 m/s^2 (the
  // sampler aims within 4 m/s^2 at the parent's speed; accelerating policies can still exceed 6).
  const PolicySet& calm = plan(StraightRoad().build(state_at(10.0, 0.0, 10.0)), params);
  int flagged = 0;
  for (int p = 0; p < calm.features.rows(); ++p) {
    const RowMatrixXd s = states(p);
    const std::vector<double> steer = steer_mid(p, 0.0);
    double a_max = 0.0;
    for (int k = 1; k < s.rows(); ++k) {
      a_max = std::max(a_max, std::abs(s(k, 3) * s(k, 3) * std::tan(steer[k]) / kL));
    }
    const bool bit = calm.invalid_reason[p] & kLatAccelLimit;
    if (a_max > 6.05) EXPECT_TRUE(bit) << "policy " << p << ", max a_lat " << a_max;
    if (a_max < 5.95) EXPECT_FALSE(bit) << "policy " << p << ", max a_lat " << a_max;
    flagged += bit;
  }
  EXPECT_LT(flagged, calm.features.rows() / 4);
}

TEST_F(Features, LeavingTheFeatureMapWindowIsInvalidAndZeroesTheEndFeatures) {
  PlannerParams params = test::analytic_params({4, 1, 1, 1});
  params.maps.size_m = 30.0;
  params.maps.look_ahead_m = 10.0;
  // The window spans x in [5, 35]; 10 m/s for 5 s ends near x = 60.
  const PolicySet& set = plan(StraightRoad().build(state_at(10.0, 0.0, 10.0)), params);
  EXPECT_EQ(set.status, PlanStatus::kNoValidPolicy);
  for (int p = 0; p < set.features.rows(); ++p) {
    EXPECT_TRUE(set.invalid_reason[p] & kOffMap) << "policy " << p;
    EXPECT_EQ(f(p, kManeuverSpace), 0.0);
    EXPECT_EQ(f(p, kEndDirection), 0.0);
    EXPECT_EQ(f(p, kMinProgress), 0.0);
  }
  // Standing inside the window is fine.
  const PolicySet& standing = plan(StraightRoad().build(state_at(10.0, 0.0, 0.0)), params);
  for (int p = 0; p < standing.features.rows(); ++p)
    EXPECT_FALSE(standing.invalid_reason[p] & kOffMap);
}

TEST_F(Features, EveryFeatureIsANonNegativeCost) {
  const Scenario sc = Scenario::load(test::data_path("curve.json"));
  PlannerParams params;
  params.tree.branching = PolicyTreeParams::branching_for(256);
  const PolicySet& set = plan(sc, params);
  EXPECT_GE(set.features.minCoeff(), 0.0f);
  EXPECT_TRUE(set.features.allFinite());
}

// --- parameters --------------------------------------------------------------------------------

TEST(FeatureParams, DefaultThetaHasFifteenNonNegativeWeights) {
  const auto theta = default_theta();
  ASSERT_EQ(theta.size(), static_cast<size_t>(kNumFeatures));
  for (double t : theta) EXPECT_GE(t, 0.0);
  EXPECT_EQ(feature_names()[kMinProgress], "min_progress");
  EXPECT_EQ(feature_names()[kCenterline], "centerline");
}

TEST(FeatureParams, ValidateNamesTheField) {
  auto check = [](auto mutate, const std::string& message) {
    FeatureParams p;
    mutate(p);
    EXPECT_THAT([&] { p.validate(); }, ThrowsMessage<std::invalid_argument>(HasSubstr(message)));
  };
  EXPECT_NO_THROW(FeatureParams().validate());
  check([](FeatureParams& p) { p.discount_per_s = 0.0; },
        "FeatureParams: discount_per_s must be in (0, 1], got 0");
  check([](FeatureParams& p) { p.discount_per_s = 1.5; }, "discount_per_s must be in (0, 1]");
  check([](FeatureParams& p) { p.proximity_sigma_m = -1.0; }, "proximity_sigma_m must be positive");
  check([](FeatureParams& p) { p.stop_sigma_m = 0.0; }, "stop_sigma_m must be positive");
  check([](FeatureParams& p) { p.curb_margin_m = -0.1; }, "curb_margin_m must be >= 0");
  check([](FeatureParams& p) { p.overshoot_deadband_m = NAN; }, "overshoot_deadband_m");
  check([](FeatureParams& p) { p.space_min_m = 0.0; }, "space_min_m must be positive");
  check([](FeatureParams& p) { p.headway_s = -2.0; }, "headway_s must be >= 0, got -2");
  check([](FeatureParams& p) { p.progress_fraction = 1.2; }, "progress_fraction must be in [0, 1]");
  check([](FeatureParams& p) { p.stop_standoff_m = -1.0; }, "stop_standoff_m must be >= 0");
  check([](FeatureParams& p) { p.max_route_offset_m = 0.0; },
        "max_route_offset_m must be positive");
  check([](FeatureParams& p) { p.follow_decel_mps2 = -1.0; }, "follow_decel_mps2 must be >= 0");
  check([](FeatureParams& p) { p.follow_gap_m = NAN; }, "follow_gap_m must be >= 0");
}

}  // namespace
}  // namespace dse
