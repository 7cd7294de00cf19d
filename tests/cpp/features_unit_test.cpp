// The 15 feature formulas of features_internal.hpp, each from a hand-made feature-map sample and
// step state, without a Planner: one step's running features (0-11) and the end features
// (12-14) against their closed forms, and the invalidity bits each step sets.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "features_internal.hpp"
#include "test_scenarios.hpp"

namespace dse::internal {
namespace {

using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

constexpr int kSteps = 50;    // 5 s at 0.1 s
constexpr double kDt = 0.1;   // s
constexpr int kStep = 7;      // the step the tests accumulate
constexpr float kS = 100.0f;  // route s of the sample, m

class FeatureUnit : public ::testing::Test {
 protected:
  FeatureUnit() {
    ctx_.configure(FeatureParams{}, VehicleParams{}, kDt, kSteps);
    ctx_.set_start(kS, 0.0f);
    // A benign sample: on the centreline of a 3.5 m lane heading +x at the speed limit, far
    // from curbs and objects, inside the drivable area.
    ch_[kChLateral] = 0.0f;
    ch_[kChDirCos] = 1.0f;
    ch_[kChDirSin] = 0.0f;
    ch_[kChRouteS] = kS;
    ch_[kChCurb] = 30.0f;
    ch_[kChObject] = 100.0f;
    ch_[kChDrivable] = 1.0f;
    ch_[kChSpeedLimit] = 10.0f;
    ch_[kChHalfWidth] = 1.75f;
    kin_ = {10.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0};
  }

  // Features of one step k from zero (f) and its invalidity bits (invalid_).
  std::vector<float> step(int k = kStep) {
    std::vector<float> f(kNumFeatures, 0.0f);
    invalid_ = kValid;
    s_front_prev_ = ch_[kChRouteS] + ctx_.half_length - 1.0f;
    accumulate_step(ctx_, k, kin_, ch_, f.data(), invalid_, s_front_prev_);
    return f;
  }
  // The end features from zero.
  std::vector<float> end(double v_end, double yaw_end, bool off_map = false) {
    std::vector<float> f(kNumFeatures, 0.0f);
    end_features(ctx_, ch_, v_end, yaw_end, ch_[kChRouteS] + ctx_.half_length, off_map, f.data());
    return f;
  }
  float w(int k = kStep) const { return ctx_.weight[k]; }
  // Every feature but `keep` is zero.
  void expect_only(const std::vector<float>& f, std::initializer_list<int> keep) {
    for (int i = 0; i < kNumFeatures; ++i) {
      if (std::find(keep.begin(), keep.end(), i) != keep.end()) continue;
      EXPECT_EQ(f[i], 0.0f) << feature_names()[i];
    }
  }

  FeatureContext ctx_;
  float ch_[kNumChannels]{};
  StepKinematics kin_{};
  uint8_t invalid_{kValid};
  float s_front_prev_{0.0f};
};

TEST_F(FeatureUnit, ConfigureDerivesTheDiscountWeightsAndTheVehicleConstants) {
  ASSERT_EQ(ctx_.weight.size(), static_cast<size_t>(kSteps + 1));
  for (int k = 0; k <= kSteps; ++k) {
    EXPECT_FLOAT_EQ(ctx_.weight[k], std::pow(0.9, k * kDt) * kDt) << k;
  }
  EXPECT_FLOAT_EQ(ctx_.radius, 0.9f);
  EXPECT_FLOAT_EQ(ctx_.half_length, 2.25f);
  EXPECT_EQ(ctx_.stop_flags.size(), static_cast<size_t>(kSteps + 1) * kMaxStops);
  EXPECT_DOUBLE_EQ(ctx_.proximity_cutoff_m, kProximityCutoffSigmas * 1.0);
}

TEST_F(FeatureUnit, ABenignStepCostsNothingAndIsValid) {
  const std::vector<float> f = step();
  expect_only(f, {});
  EXPECT_EQ(invalid_, kValid);
  EXPECT_FLOAT_EQ(s_front_prev_, kS + 2.25f) << "the front's route s after the step";
}

TEST_F(FeatureUnit, StepsAddToTheFeaturesSoFar) {
  kin_.a = 1.0;
  std::vector<float> f(kNumFeatures, 2.0f);
  accumulate_step(ctx_, kStep, kin_, ch_, f.data(), invalid_, s_front_prev_);
  EXPECT_FLOAT_EQ(f[kLonAcceleration], 2.0f + w());
  EXPECT_FLOAT_EQ(f[kCenterline], 2.0f);
}

// --- 0 lon_acceleration, 1 lon_jerk, 2 lon_velocity ---------------------------------------------

TEST_F(FeatureUnit, LonAccelerationIsTheSquaredAccelerationTimesTheWeight) {
  kin_.a = -2.5;
  const std::vector<float> f = step();
  EXPECT_FLOAT_EQ(f[kLonAcceleration], w() * 6.25f);
  expect_only(f, {kLonAcceleration});
}

TEST_F(FeatureUnit, LonJerkIsTheSquaredSegmentJerkAndZeroAtStandstill) {
  kin_.jerk = 3.0;
  EXPECT_FLOAT_EQ(step()[kLonJerk], w() * 9.0f);
  kin_.v = 0.0;  // standing, no acceleration applied: the commanded jerk does nothing
  kin_.a = 0.0;
  EXPECT_EQ(step()[kLonJerk], 0.0f);
  kin_.a = 0.5;  // starting from standstill: the jerk counts
  EXPECT_FLOAT_EQ(step()[kLonJerk], w() * 9.0f);
}

TEST_F(FeatureUnit, LonVelocityIsTheSquaredErrorToTheSampledReferenceSpeed) {
  kin_.v = 13.0;
  ch_[kChSpeedLimit] = 10.0f;
  EXPECT_FLOAT_EQ(step()[kLonVelocity], w() * 9.0f);
  kin_.v = 6.0;
  EXPECT_FLOAT_EQ(step()[kLonVelocity], w() * 16.0f);
}

// --- 3 lat_acceleration, 4 lat_jerk -------------------------------------------------------------

TEST_F(FeatureUnit, LatAccelerationIsTheSquaredVSquaredKappa) {
  kin_.kappa = 0.02;  // a_lat = 100 * 0.02 = 2
  const std::vector<float> f = step();
  EXPECT_FLOAT_EQ(f[kLatAcceleration], w() * 4.0f);
  EXPECT_EQ(invalid_, kValid);
}

TEST_F(FeatureUnit, LatJerkIsTheTimeDerivativeOfVSquaredKappaSquared) {
  kin_.a = 1.0;
  kin_.kappa = 0.01;
  kin_.steer_rate = 0.1;
  const double L = 2.7, tan_s = 0.01 * L;
  // d/dt (v^2 kappa) = 2 v a kappa + v^2 d kappa/dt, d kappa/dt = steer_rate (1 + tan^2) / L.
  const double j = 2.0 * 10.0 * 1.0 * 0.01 + 100.0 * 0.1 * (1.0 + tan_s * tan_s) / L;
  EXPECT_FLOAT_EQ(step()[kLatJerk], w() * static_cast<float>(j * j));
}

TEST_F(FeatureUnit, LatAccelerationPastTheVehicleLimitIsInvalid) {
  kin_.kappa = 0.061;  // a_lat = 6.1 > 6
  step();
  EXPECT_EQ(invalid_, kLatAccelLimit);
  kin_.kappa = -0.061;  // either side
  step();
  EXPECT_EQ(invalid_, kLatAccelLimit);
  kin_.kappa = 0.059;
  step();
  EXPECT_EQ(invalid_, kValid);
}

// --- 5 centerline, 6 direction ------------------------------------------------------------------

TEST_F(FeatureUnit, CenterlineIsTheSquaredLateralOffset) {
  ch_[kChLateral] = -0.8f;
  const std::vector<float> f = step();
  EXPECT_FLOAT_EQ(f[kCenterline], w() * 0.64f);
  expect_only(f, {kCenterline});
}

TEST_F(FeatureUnit, DirectionIsOneMinusCosOfTheHeadingErrorToTheNormalisedLaneDirection) {
  const double lane = 0.4, yaw = 0.1;
  kin_.cos_yaw = std::cos(yaw);
  kin_.sin_yaw = std::sin(yaw);
  // An interpolated direction vector shorter than 1: the formula normalises it.
  ch_[kChDirCos] = static_cast<float>(0.5 * std::cos(lane));
  ch_[kChDirSin] = static_cast<float>(0.5 * std::sin(lane));
  EXPECT_NEAR(step()[kDirection], w() * (1.0 - std::cos(yaw - lane)), 1e-7);
}

TEST_F(FeatureUnit, DirectionIsSkippedWhereTheLaneHasNoHeading) {
  kin_.cos_yaw = 0.0;
  kin_.sin_yaw = 1.0;
  ch_[kChDirCos] = 0.5f * kMinDirectionNorm;
  ch_[kChDirSin] = 0.0f;
  EXPECT_EQ(step()[kDirection], 0.0f);
}

// --- 7 proximity --------------------------------------------------------------------------------

TEST_F(FeatureUnit, ProximityToAStaticObjectIsExpOfMinusTheCircleClearance) {
  ch_[kChObject] = 0.9f + 1.5f;  // clearance of the ego circle (radius 0.9): 1.5 m
  const std::vector<float> f = step();
  EXPECT_FLOAT_EQ(f[kProximity], w() * std::exp(-1.5f));
  EXPECT_EQ(invalid_, kValid);
  expect_only(f, {kProximity});
}

TEST_F(FeatureUnit, ProximityIgnoresObjectsBeyondTheCutoffAndTouchingOneIsInvalid) {
  ch_[kChObject] = 0.9f + static_cast<float>(kProximityCutoffSigmas) + 0.01f;
  EXPECT_EQ(step()[kProximity], 0.0f);
  ch_[kChObject] = 0.9f + static_cast<float>(kProximityCutoffSigmas) - 0.01f;
  EXPECT_GT(step()[kProximity], 0.0f);
  ch_[kChObject] = 0.5f;  // inside the circle: clearance clamped at 0, exp(0) = 1
  EXPECT_FLOAT_EQ(step()[kProximity], w());
  // Contact is the footprint's check (footprint_step), not the feature's.
  EXPECT_EQ(invalid_, kValid);
}

// One user standing 6 m left of the ego's centre (x = 0, y = 6), predicted over the horizon.
Predictor standing_user_6m_left() {
  RoadUser user;
  user.trajectory = {{0.0, 0.0, 6.0, 0.0, 0.0}};
  Predictor predictor;
  predictor.predict({user}, 0.0, kDt, kSteps);
  return predictor;
}

TEST_F(FeatureUnit, ProximityToARoadUserAtTheSameStepIsExpOfMinusItsClearance) {
  // Its circle has radius 0.9 + 4.5 / 4.
  const Predictor predictor = standing_user_6m_left();
  ctx_.set_users(&predictor);
  const double r_user = 0.9 + 4.5 / 4.0;
  ASSERT_DOUBLE_EQ(predictor.radius(0), r_user);
  const float clearance = static_cast<float>(6.0 - r_user) - 0.9f;
  EXPECT_FLOAT_EQ(step()[kProximity], w() * std::exp(-clearance));
  // Up to a clearance of kProximityCutoffSigmas sigmas (1 m) it counts, beyond it not.
  const double edge = r_user + 0.9 + kProximityCutoffSigmas;  // between the centres
  kin_.py = 6.0 - (edge - 0.01);
  EXPECT_FLOAT_EQ(step()[kProximity],
                  w() * std::exp(-static_cast<float>(kProximityCutoffSigmas - 0.01)));
  kin_.py = 6.0 - (edge + 0.01);
  EXPECT_EQ(step()[kProximity], 0.0f);
}

TEST_F(FeatureUnit, ARoadUserIsLookedAtWithinTheLargerOfItsCutoffAndItsContactReach) {
  const Predictor predictor = standing_user_6m_left();
  ctx_.set_users(&predictor);
  ASSERT_EQ(ctx_.user_reach2.size(), 1u);
  const double cutoff = predictor.radius(0) + ctx_.radius + kProximityCutoffSigmas;
  EXPECT_DOUBLE_EQ(ctx_.user_reach2[0], cutoff * cutoff);
  // A sigma so small that the cutoff ends inside the boxes' reach: the contact check still
  // sees a user whose box the ego's could touch.
  FeatureParams sharp;
  sharp.proximity_sigma_m = 0.05;
  ctx_.configure(sharp, VehicleParams{}, kDt, kSteps);
  ctx_.set_users(&predictor);
  const double contact = ctx_.box_radius + predictor.box_radius(0);
  ASSERT_GT(contact, predictor.radius(0) + ctx_.radius + kProximityCutoffSigmas * 0.05);
  EXPECT_DOUBLE_EQ(ctx_.user_reach2[0], contact * contact);
  ctx_.set_users(nullptr);
  EXPECT_TRUE(ctx_.user_reach2.empty());
  EXPECT_EQ(ctx_.users(), nullptr);
}

TEST_F(FeatureUnit, ProximityToTheNextStopLineAheadWhileItsLightIsNotGreen) {
  const float s_front = kS + ctx_.half_length;
  ctx_.num_stops = 2;
  ctx_.stop_s = {s_front + 6.0f, s_front + 9.0f};
  ctx_.stop_flags[kStep * kMaxStops + 0] = kStopRequired;  // yellow: a stop is due
  ctx_.stop_flags[kStep * kMaxStops + 1] = kStopRequired | kStopRed;
  // Only the next line counts: exp(-gap / stop_sigma_m), stop_sigma_m = 3.
  EXPECT_FLOAT_EQ(step()[kProximity], w() * std::exp(-6.0f * static_cast<float>(1.0 / 3.0)));
  ctx_.stop_flags[kStep * kMaxStops + 0] = 0;  // the next one turns green: nothing, although the
  EXPECT_EQ(step()[kProximity], 0.0f);         // one after it is red
  ctx_.stop_flags[kStep * kMaxStops + 0] = kStopRequired;
  ch_[kChLateral] = 2.0f * 1.75f + 0.01f;  // far from the route: its stop lines do not concern us
  EXPECT_EQ(step()[kProximity], 0.0f);
}

TEST_F(FeatureUnit, CrossingAStopLineAtRedIsInvalidAtNotGreenIsNot) {
  const float s_front = kS + ctx_.half_length;
  ctx_.num_stops = 1;
  ctx_.stop_s = {s_front - 0.5f};  // between the previous front (s_front - 1) and this one
  ctx_.stop_flags[kStep * kMaxStops] = kStopRequired;
  step();
  EXPECT_EQ(invalid_, kValid) << "yellow";
  ctx_.stop_flags[kStep * kMaxStops] = kStopRequired | kStopRed;
  step();
  EXPECT_EQ(invalid_, kRedLight);
  ctx_.stop_s = {s_front + 0.5f};  // not reached yet
  step();
  EXPECT_EQ(invalid_, kValid);
}

// --- 8 curbs ------------------------------------------------------------------------------------

TEST_F(FeatureUnit, CurbsIsTheSquaredShortfallOfTheClearanceBelowTheMargin) {
  ch_[kChCurb] = 0.9f + 0.4f;  // clearance 0.4 m, margin 1 m
  const std::vector<float> f = step();
  EXPECT_NEAR(f[kCurbs], w() * 0.36f, 1e-7);
  expect_only(f, {kCurbs});
  ch_[kChCurb] = 0.9f + 1.5f;  // past the margin
  EXPECT_EQ(step()[kCurbs], 0.0f);
  ch_[kChCurb] = 0.8f;  // the circle touches the curb: contact is the footprint's check
  step();
  EXPECT_EQ(invalid_, kValid);
}

// --- footprint contact --------------------------------------------------------------------------

TEST_F(FeatureUnit, TheFootprintTouchesWhereTheCentreClearanceIsHalfTheWidth) {
  const FeatureMaps maps;  // not built: a case that needs no end-circle lookup
  uint8_t invalid = 0;
  ch_[kChCurb] = 0.9f;     // the box's side touches
  ch_[kChObject] = 10.0f;  // clear: beyond half the box's diagonal (2.42 m)
  footprint_step(ctx_, maps, 0.0, 0.0, 1.0, 0.0, ch_, invalid);
  EXPECT_EQ(invalid, kCurbContact);
  const FootprintMargins m = footprint_margins(ctx_, maps, 0.0, 0.0, 1.0, 0.0, ch_);
  EXPECT_FLOAT_EQ(m.curb, 0.0f);
  EXPECT_FALSE(m.off_map);
  // Near a curb the end circles are looked up: outside the (unbuilt) window that is off the map.
  invalid = 0;
  ch_[kChCurb] = 1.5f;
  footprint_step(ctx_, maps, 0.0, 0.0, 1.0, 0.0, ch_, invalid);
  EXPECT_EQ(invalid, kOffMap);
  // An object 0.4 m into the box.
  invalid = 0;
  ch_[kChCurb] = 10.0f;
  ch_[kChObject] = 0.5f;
  footprint_step(ctx_, maps, 0.0, 0.0, 1.0, 0.0, ch_, invalid);
  EXPECT_EQ(invalid, kObjectContact);
}

TEST_F(FeatureUnit, ARootInContactAllowsPoliciesThatDoNotDeepenIt) {
  const FeatureMaps maps;
  ch_[kChObject] = 10.0f;
  ctx_.curb_allowance = -0.3f - 0.2f;  // the root overlaps by 0.3 m; one 0.2 m raster cell
  uint8_t invalid = 0;
  ch_[kChCurb] = 0.45f;  // 0.15 m deeper than the root: within a cell
  footprint_step(ctx_, maps, 0.0, 0.0, 1.0, 0.0, ch_, invalid);
  EXPECT_EQ(invalid, kValid);
  ch_[kChCurb] = 0.35f;  // 0.25 m deeper
  footprint_step(ctx_, maps, 0.0, 0.0, 1.0, 0.0, ch_, invalid);
  EXPECT_EQ(invalid, kCurbContact);
}

TEST_F(FeatureUnit, ABoxBesideACurbIsInContactOnlyWhereItTouches) {
  // A curb along y = -1.75; the box runs along it, its right side `gap` m from it. The end
  // circles alone (radius 1.18 m at a 1.15 m centre clearance) read a 0.25 m gap as touching;
  // the finer cover they fall back on does not.
  test::StraightRoad road;
  road.curb(-1.75);
  const Scenario sc = road.build(test::state_at(10.0, 0.0, 10.0));
  FeatureMaps maps;
  maps.build(sc.road, sc.route(), 10.0, 0.0, 0.0, 10.0);
  for (const double gap : {0.25, 0.5, 1.0}) {
    const double y = -1.75 + 0.9 + gap;
    ASSERT_TRUE(maps.sample(20.0, y, ch_));
    uint8_t invalid = 0;
    footprint_step(ctx_, maps, 20.0, y, 1.0, 0.0, ch_, invalid);
    EXPECT_EQ(invalid, kValid) << "gap " << gap;
    EXPECT_GT(footprint_margins(ctx_, maps, 20.0, y, 1.0, 0.0, ch_).curb, 0.0f) << "gap " << gap;
  }
  // Turned 0.2 rad towards the curb, 0.3 m off it at the centre's side: the front corner is over.
  const double y = -1.75 + 0.9 + 0.3;
  ASSERT_TRUE(maps.sample(20.0, y, ch_));
  uint8_t invalid = 0;
  footprint_step(ctx_, maps, 20.0, y, std::cos(-0.2), std::sin(-0.2), ch_, invalid);
  EXPECT_EQ(invalid, kCurbContact);
}

// --- 9 lat_overshooting -------------------------------------------------------------------------

TEST_F(FeatureUnit, OvershootingCountsTheOffsetPastTheCentrelineAwayFromTheStartSide) {
  ctx_.set_start(kS, 0.5f);  // started left of the centreline
  ASSERT_EQ(ctx_.side, 1.0f);
  ch_[kChLateral] = -0.3f;
  EXPECT_FLOAT_EQ(step()[kLatOvershooting], w() * 0.09f);
  ch_[kChLateral] = 0.3f;
  EXPECT_EQ(step()[kLatOvershooting], 0.0f);
  ctx_.set_start(kS, -0.5f);  // started right
  EXPECT_FLOAT_EQ(step()[kLatOvershooting], w() * 0.09f);
  ctx_.set_start(kS, 0.1f);  // inside the 0.2 m deadband: no side, no overshooting
  EXPECT_EQ(ctx_.side, 0.0f);
  EXPECT_EQ(step()[kLatOvershooting], 0.0f);
}

// --- 10 lane_change_delay, 11 state_class -------------------------------------------------------

TEST_F(FeatureUnit, LaneChangeDelayIsTheWeightWhileOutsideTheRouteLane) {
  ch_[kChLateral] = -1.8f;  // past the 1.75 m half width
  EXPECT_EQ(step()[kLaneChangeDelay], w());
  ch_[kChLateral] = 1.7f;
  EXPECT_EQ(step()[kLaneChangeDelay], 0.0f);
}

TEST_F(FeatureUnit, StateClassIsTheWeightTimesTheUndrivableFraction) {
  ch_[kChDrivable] = 0.25f;  // bilinear: a quarter of the sample inside a lane
  EXPECT_FLOAT_EQ(step()[kStateClass], w() * 0.75f);
  ch_[kChDrivable] = 1.2f;  // clamped
  EXPECT_EQ(step()[kStateClass], 0.0f);
  ch_[kChDrivable] = 0.0f;
  EXPECT_EQ(step()[kStateClass], w());
}

// --- 12 maneuver_space --------------------------------------------------------------------------

TEST_F(FeatureUnit, ManeuverSpaceIsTheSquaredShortfallOfFreeOverRequiredSpace) {
  const float s_front = kS + ctx_.half_length;
  ctx_.obstacles = {kS - 5.0f, s_front + 5.0f};  // the first is behind the centre: ignored
  // required = max(space_min 10, v 10 * headway 2) = 20, free = 5.
  EXPECT_FLOAT_EQ(end(10.0, 0.0)[kManeuverSpace], 0.75f * 0.75f);
  // Slow: required = space_min_m = 10.
  EXPECT_FLOAT_EQ(end(2.0, 0.0)[kManeuverSpace], 0.5f * 0.5f);
  ctx_.obstacles = {s_front + 25.0f};
  EXPECT_EQ(end(10.0, 0.0)[kManeuverSpace], 0.0f);
  ctx_.obstacles.clear();
  EXPECT_EQ(end(10.0, 0.0)[kManeuverSpace], 0.0f);
  ctx_.obstacles = {s_front - 1.0f};  // overlapping the front: no free space at all
  EXPECT_EQ(end(10.0, 0.0)[kManeuverSpace], 1.0f);
  ch_[kChLateral] = 2.0f * 1.75f + 0.1f;  // not near the route: route obstacles do not count
  EXPECT_EQ(end(10.0, 0.0)[kManeuverSpace], 0.0f);
}

// --- 13 end_direction ---------------------------------------------------------------------------

TEST_F(FeatureUnit, EndDirectionIsOneMinusCosOfTheEndHeadingError) {
  const double lane = -0.2;
  ch_[kChDirCos] = static_cast<float>(std::cos(lane));
  ch_[kChDirSin] = static_cast<float>(std::sin(lane));
  EXPECT_NEAR(end(10.0, 0.3)[kEndDirection], 1.0 - std::cos(0.5), 1e-6);
  EXPECT_NEAR(end(10.0, lane)[kEndDirection], 0.0, 1e-6);
  ch_[kChDirCos] = ch_[kChDirSin] = 0.0f;  // no lane heading
  EXPECT_EQ(end(10.0, 0.3)[kEndDirection], 0.0f);
}

// --- 14 min_progress ----------------------------------------------------------------------------

TEST_F(FeatureUnit, MinProgressIsTheSquaredShortfallOfAFractionOfTheSpeedLimitTimesHorizon) {
  ctx_.set_min_progress(10.0f, 5.0);
  EXPECT_FLOAT_EQ(ctx_.p_min, 0.4f * 10.0f * 5.0f);  // 20 m
  ch_[kChRouteS] = kS + 12.0f;                       // 12 m progress
  EXPECT_FLOAT_EQ(end(10.0, 0.0)[kMinProgress], 8.0f * 8.0f);
  ch_[kChRouteS] = kS + 25.0f;
  EXPECT_EQ(end(10.0, 0.0)[kMinProgress], 0.0f);
}

TEST_F(FeatureUnit, MinProgressIsCappedBeforeAStopDueAndBeforeTheFirstObstacle) {
  ctx_.num_stops = 2;
  ctx_.stop_s = {ctx_.s_front0 + 6.0f, ctx_.s_front0 + 3.0f};
  ctx_.stop_flags[1] = kStopRequired;  // the second is not green at step 0
  ctx_.set_min_progress(10.0f, 5.0);
  EXPECT_FLOAT_EQ(ctx_.p_min, 3.0f - 1.0f) << "stop_standoff_m before the line";
  ctx_.stop_flags[1] = 0;
  ctx_.obstacles = {ctx_.s0, ctx_.s_front0 + 25.0f};  // the first is not ahead of the front
  ctx_.set_min_progress(10.0f, 5.0);
  EXPECT_FLOAT_EQ(ctx_.p_min, 25.0f - 10.0f) << "space_min_m before the obstacle";
  ctx_.stop_flags[0] = kStopRequired;
  ctx_.stop_s = {ctx_.s_front0 + 0.5f};  // nearer than the standoff: no progress required
  ctx_.num_stops = 1;
  ctx_.set_min_progress(10.0f, 5.0);
  EXPECT_EQ(ctx_.p_min, 0.0f);
}

TEST_F(FeatureUnit, EndFeaturesAreZeroWhenTheRolloutLeftTheMap) {
  ctx_.set_min_progress(10.0f, 5.0);
  ctx_.obstacles = {kS + 3.0f};
  std::vector<float> f(kNumFeatures, 7.0f);
  end_features(ctx_, ch_, 10.0, 1.0, kS, /*off_map=*/true, f.data());
  for (int i : {kManeuverSpace, kEndDirection, kMinProgress}) EXPECT_EQ(f[i], 0.0f) << i;
  EXPECT_EQ(f[kCenterline], 7.0f) << "running features are left alone";
}

TEST(FeatureContext, ConfigureValidatesTheParameters) {
  FeatureContext ctx;
  FeatureParams params;
  params.stop_sigma_m = -1.0;
  EXPECT_THAT([&] { ctx.configure(params, VehicleParams{}, kDt, kSteps); },
              ThrowsMessage<std::invalid_argument>(
                  HasSubstr("FeatureParams: stop_sigma_m must be positive, got -1")));
}

}  // namespace
}  // namespace dse::internal
