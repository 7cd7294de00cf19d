#include "dse/policy_tree.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace dse {
namespace {

using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

PolicyTreeParams params_with(std::array<int, kNumControlPoints> branching, bool jitter = true) {
  PolicyTreeParams p;
  p.branching = branching;
  p.jitter = jitter;
  return p;
}

// The (steer, accel) controls of the children of node `parent` at `level`.
std::vector<std::pair<float, float>> children(const PolicyTree& tree, int level, int parent) {
  const int b = tree.params().branching[level];
  std::vector<std::pair<float, float>> out;
  for (int i = 0; i < b; ++i) {
    const float* c = tree.controls(level) + 2 * (parent * b + i);
    out.emplace_back(c[0], c[1]);
  }
  return out;
}

TEST(PolicyTreeParams, CountsPoliciesAndSteps) {
  const PolicyTreeParams p = params_with({4, 3, 2, 5});
  EXPECT_EQ(p.num_policies(), 120);
  EXPECT_EQ(p.num_steps(), 50);
  PolicyTreeParams q;
  q.horizon_s = 3.0;
  q.dt_s = 0.2;
  EXPECT_EQ(q.num_steps(), 15);
}

TEST(PolicyTreeParams, BranchingForIsAPowerOfTwoSplitMostChildrenFirst) {
  EXPECT_EQ(PolicyTreeParams::branching_for(16384), (std::array<int, 4>{16, 16, 8, 8}));
  EXPECT_EQ(PolicyTreeParams::branching_for(16), (std::array<int, 4>{2, 2, 2, 2}));
  EXPECT_EQ(PolicyTreeParams::branching_for(32), (std::array<int, 4>{4, 2, 2, 2}));
  for (int bits = 4; bits <= 20; ++bits) {
    const auto b = PolicyTreeParams::branching_for(1 << bits);
    EXPECT_EQ(b[0] * b[1] * b[2] * b[3], 1 << bits);
    EXPECT_TRUE(std::is_sorted(b.rbegin(), b.rend())) << "earlier levels get more children";
  }
  for (int bad : {0, 8, 100, 1 << 21}) {
    EXPECT_THAT(
        [&] { PolicyTreeParams::branching_for(bad); },
        ThrowsMessage<std::invalid_argument>(HasSubstr(
            "policies must be a power of two in [16, 1048576], got " + std::to_string(bad))));
  }
}

TEST(PolicyTreeParams, ValidateNamesTheField) {
  auto check = [](auto mutate, const std::string& message) {
    PolicyTreeParams p;
    mutate(p);
    EXPECT_THAT([&] { p.validate(); }, ThrowsMessage<std::invalid_argument>(HasSubstr(message)));
  };
  EXPECT_NO_THROW(PolicyTreeParams().validate());
  check([](PolicyTreeParams& p) { p.branching[2] = 0; },
        "PolicyTreeParams: branching[2] must be >= 1, got 0");
  check([](PolicyTreeParams& p) { p.horizon_s = -1.0; }, "horizon_s must be positive, got -1");
  check([](PolicyTreeParams& p) { p.dt_s = NAN; }, "dt_s must be positive, got nan");
  check([](PolicyTreeParams& p) { p.dt_s = 2.5; }, "must give at least 4 steps, got 2");
  check([](PolicyTreeParams& p) { p.steer_concentration = 0.5; },
        "steer_concentration must be >= 1, got 0.5");
  check([](PolicyTreeParams& p) { p.accel_concentration = 0.0; },
        "accel_concentration must be >= 1, got 0");
  check([](PolicyTreeParams& p) { p.branching = {64, 64, 64, 64}; }, "at most 4194304 policies");
  // Sizes the tree is allocated by: refused by their limits, not by std::bad_alloc.
  check([](PolicyTreeParams& p) { p.horizon_s = 1e6; },
        "PolicyTreeParams: horizon_s / dt_s must give at most 1000 steps, got 10000000");
  check([](PolicyTreeParams& p) { p.dt_s = 1e-300; }, "must give at most 1000 steps");
  check(
      [](PolicyTreeParams& p) {
        p.branching = {64, 64, 64, 16};
        p.horizon_s = 10.0;
      },
      "policies x steps must be at most 209715200 (the states of 4194304 policies over 50 "
      "steps), got 419430400");
  PolicyTreeParams longest;
  longest.horizon_s = 100.0;
  EXPECT_NO_THROW(longest.validate());
}

TEST(PolicyTree, SegmentsTileTheHorizon) {
  for (int steps : {4, 7, 50, 51}) {
    PolicyTreeParams p = params_with({2, 2, 2, 2});
    p.dt_s = 0.1;
    p.horizon_s = 0.1 * steps;
    const PolicyTree tree(p, VehicleParams{});
    ASSERT_EQ(tree.num_steps(), steps);
    int next = 1;  // step k ends at k * dt, k = 1..N
    for (int level = 0; level < kNumControlPoints; ++level) {
      EXPECT_EQ(tree.segment_begin(level), next);
      EXPECT_GE(tree.segment_steps(level), 1);
      EXPECT_NEAR(tree.segment_duration_s(level), tree.segment_steps(level) * 0.1, 1e-12);
      next += tree.segment_steps(level);
    }
    EXPECT_EQ(next, steps + 1);
  }
}

TEST(PolicyTree, LevelSizesAndParents) {
  const PolicyTree tree(params_with({4, 3, 2, 5}), VehicleParams{});
  EXPECT_EQ(tree.level_size(0), 4);
  EXPECT_EQ(tree.level_size(1), 12);
  EXPECT_EQ(tree.level_size(2), 24);
  EXPECT_EQ(tree.level_size(3), 120);
  EXPECT_EQ(tree.num_policies(), 120);
  EXPECT_EQ(tree.parent(3, 119), 23);
  EXPECT_EQ(tree.parent(2, 23), 11);
  EXPECT_EQ(tree.parent(1, 11), 3);
  EXPECT_EQ(tree.parent(0, 3), 0);
}

TEST(PolicyTree, ChildrenRespectSamplingJerkSteerRateAndLateralLimits) {
  const VehicleParams vp;
  PolicyTree tree(params_with({64, 1, 1, 1}), vp);
  const double T = tree.segment_duration_s(0);  // 1.2 s
  for (double speed : {0.0, 5.0, 15.0, 30.0}) {
    for (double steer0 : {-0.3, 0.0, 0.05}) {
      for (double accel0 : {-5.5, 0.0, 2.0}) {
        tree.sample_children(0, 0, steer0, accel0, speed, 1);
        const double v = std::max(speed, 1.0);
        const double lat = std::min(vp.max_steer_rad,
                                    std::atan(vp.wheelbase_m * vp.sample_lat_accel_mps2 / (v * v)));
        const double s_lo = std::max(steer0 - vp.max_steer_rate_radps * T, -lat);
        const double s_hi = std::min(steer0 + vp.max_steer_rate_radps * T, lat);
        const double a_lo = std::max(accel0 - vp.sample_jerk_mps3 * T, vp.min_accel_mps2);
        const double a_hi = std::min(accel0 + vp.sample_jerk_mps3 * T, vp.max_accel_mps2);
        const double emergency = std::max(vp.min_accel_mps2, accel0 - vp.max_jerk_mps3 * T);
        int brakes = 0;
        for (const auto& [s, a] : children(tree, 0, 0)) {
          // One child is the emergency brake at the physical jerk limit, steering held.
          if (std::abs(a - emergency) < 1e-5 &&
              std::abs(s - std::clamp(steer0, s_lo, s_hi)) < 1e-5) {
            ++brakes;  // at most one, checked below
            continue;
          }
          EXPECT_GE(a, a_lo - 1e-5);
          EXPECT_LE(a, a_hi + 1e-5);
          ASSERT_LE(s_lo, s_hi);
          EXPECT_GE(s, s_lo - 1e-5) << "speed " << speed << " steer0 " << steer0;
          EXPECT_LE(s, s_hi + 1e-5) << "speed " << speed << " steer0 " << steer0;
        }
        EXPECT_LE(brakes, 1);
      }
    }
  }
}

TEST(PolicyTree, TheSteerRateLimitWinsOverTheLateralLimit) {
  VehicleParams vp;
  vp.max_steer_rate_radps = 0.1;
  PolicyTree tree(params_with({16, 1, 1, 1}), vp);
  // At 30 m/s the sampler aims within |steer| < 0.012; from 0.3 the rate limit allows only
  // [0.18, 0.42]: every child steers back as far as it can.
  tree.sample_children(0, 0, 0.3, 0.0, 30.0, 0);
  for (const auto& c : children(tree, 0, 0)) EXPECT_NEAR(c.first, 0.3 - 0.1 * 1.2, 1e-6);
  tree.sample_children(0, 0, -0.3, 0.0, 30.0, 0);
  for (const auto& c : children(tree, 0, 0)) EXPECT_NEAR(c.first, -0.3 + 0.1 * 1.2, 1e-6);
}

TEST(PolicyTree, SteeringSpansTheFeasibleIntervalAndConcentratesNearTheParent) {
  const VehicleParams vp;
  auto spread = [&](double concentration) {
    PolicyTreeParams p = params_with({64, 1, 1, 1}, false);
    p.steer_concentration = concentration;
    PolicyTree tree(p, vp);
    tree.sample_children(0, 0, 0.0, 0.0, 10.0, 0);
    std::vector<double> steer;
    for (const auto& c : children(tree, 0, 0)) steer.push_back(c.first);
    return steer;
  };
  const double lat = std::atan(vp.wheelbase_m * vp.sample_lat_accel_mps2 / 100.0);
  const auto uniform = spread(1.0), concentrated = spread(3.0);
  auto near_zero = [&](const std::vector<double>& s) {
    return std::count_if(s.begin(), s.end(), [&](double x) { return std::abs(x) < 0.25 * lat; });
  };
  EXPECT_GT(near_zero(concentrated), near_zero(uniform));
  for (const auto* s : {&uniform, &concentrated}) {
    const auto [lo, hi] = std::minmax_element(s->begin(), s->end());
    EXPECT_LT(*lo, -0.5 * lat);  // both still reach towards the interval's ends
    EXPECT_GT(*hi, 0.5 * lat);
    EXPECT_GE(*lo, -lat - 1e-6);
    EXPECT_LE(*hi, lat + 1e-6);
  }
}

TEST(PolicyTree, AParentAtALimitSpreadsEveryChildOverTheOpenSide) {
  // A measured steering beyond the sampler's lateral limit (noisy yaw rate: -0.1 rad at
  // 9 m/s, where the limit is 0.095) clamps the grid's centre onto the limit: the children
  // must still span the interval instead of stacking half of them on its end.
  const VehicleParams vp;
  PolicyTree tree(params_with({8, 1, 1, 1}, false), vp);
  const double v = 9.2;
  const double lat = std::atan(vp.wheelbase_m * vp.sample_lat_accel_mps2 / (v * v));
  tree.sample_children(0, 0, -0.1, 0.0, v, 0);
  std::vector<double> steer;
  for (const auto& c : children(tree, 0, 0)) steer.push_back(c.first);
  // Only the emergency brake holds the (clamped) steering; before, 4 of the 8 children did.
  EXPECT_EQ(
      std::count_if(steer.begin(), steer.end(), [&](double s) { return std::abs(s + lat) < 1e-6; }),
      1);
  const auto [lo, hi] = std::minmax_element(steer.begin(), steer.end());
  EXPECT_GE(*lo, -lat - 1e-6);
  EXPECT_GT(*hi, 0.3 * lat) << "some children steer back past straight ahead";
  // The same for the acceleration: a parent at the 3 m/s^2 limit spreads below it.
  tree.sample_children(0, 0, 0.0, vp.max_accel_mps2, v, 0);
  int at_limit = 0;
  for (const auto& c : children(tree, 0, 0)) at_limit += std::abs(c.second - 3.0) < 1e-5;
  EXPECT_EQ(at_limit, 0);
}

TEST(PolicyTree, WithoutJitterASingleChildKeepsTheParentsCommand) {
  VehicleParams vp;
  PolicyTree tree(params_with({1, 1, 1, 1}, false), vp);
  for (double accel0 : {0.0, 2.0, -5.5}) {
    tree.sample_children(0, 0, 0.04, accel0, 10.0, 3);
    const auto c = children(tree, 0, 0);
    EXPECT_NEAR(c[0].first, 0.04, 1e-7);
    EXPECT_NEAR(c[0].second, accel0, 1e-6);
  }
  // A parent command outside the feasible interval is clamped into it: from 4 m/s^2, above the
  // 3 m/s^2 limit, the interval ends at 3.
  tree.sample_children(0, 0, 0.0, 4.0, 10.0, 3);
  EXPECT_NEAR(children(tree, 0, 0)[0].second, 3.0, 1e-6);
}

TEST(PolicyTree, AccelerationSamplesConcentrateNearTheParentsCommand) {
  const VehicleParams vp;
  double a_lo = 0.0, a_hi = 0.0;
  auto accels = [&](double concentration) {
    PolicyTreeParams p = params_with({64, 1, 1, 1}, false);
    p.accel_concentration = concentration;
    PolicyTree tree(p, vp);
    const double T = tree.segment_duration_s(0);
    a_lo = std::max(1.0 - vp.sample_jerk_mps3 * T, vp.min_accel_mps2);
    a_hi = std::min(1.0 + vp.sample_jerk_mps3 * T, vp.max_accel_mps2);
    tree.sample_children(0, 0, 0.0, 1.0, 10.0, 0);
    std::vector<double> a;
    const double emergency = std::max(vp.min_accel_mps2, 1.0 - vp.max_jerk_mps3 * T);
    for (const auto& c : children(tree, 0, 0)) {
      if (std::abs(c.second - emergency) > 1e-5) a.push_back(c.second);  // skip the brake
    }
    return a;
  };
  const auto uniform = accels(1.0), concentrated = accels(3.0);
  auto near_parent = [&](const std::vector<double>& a) {
    return std::count_if(a.begin(), a.end(),
                         [&](double x) { return std::abs(x - 1.0) < 0.25 * (a_hi - a_lo); });
  };
  EXPECT_GT(near_parent(concentrated), near_parent(uniform));
  for (const auto* a : {&uniform, &concentrated}) {
    const auto [lo, hi] = std::minmax_element(a->begin(), a->end());
    EXPECT_LT(*lo, 1.0 - 0.5 * (1.0 - a_lo));  // still reaching towards both ends
    EXPECT_GT(*hi, 1.0 + 0.5 * (a_hi - 1.0));
    EXPECT_GE(*lo, a_lo - 1e-6);
    EXPECT_LE(*hi, a_hi + 1e-6);
  }
}

TEST(PolicyTree, SamplingIsDeterministicInSeedKeyLevelAndParent) {
  auto sample = [](uint64_t seed, uint64_t key, int parent) {
    PolicyTreeParams p = params_with({4, 16, 1, 1});
    p.seed = seed;
    PolicyTree tree(p, VehicleParams{});
    tree.sample_children(1, parent, 0.0, 0.0, 10.0, key);
    return children(tree, 1, parent);
  };
  EXPECT_EQ(sample(1, 2, 3), sample(1, 2, 3));
  EXPECT_NE(sample(1, 2, 3), sample(2, 2, 3));
  EXPECT_NE(sample(1, 2, 3), sample(1, 5, 3));
  EXPECT_NE(sample(1, 2, 3), sample(1, 2, 1));
}

TEST(PolicyTree, ActionsAndStatesFollowTheRootToLeafPath) {
  PolicyTree tree(params_with({2, 3, 2, 2}), VehicleParams{});
  // Fill every node's controls and states with recognisable values.
  for (int level = 0; level < kNumControlPoints; ++level) {
    for (int n = 0; n < tree.level_size(level); ++n) {
      tree.controls(level)[2 * n] = 10.0f * level + n;
      tree.controls(level)[2 * n + 1] = -(10.0f * level + n);
      float* s = tree.states(level, n);
      for (int j = 0; j < tree.segment_steps(level) * kStateDim; ++j) s[j] = 100.0f * level + n;
    }
  }
  const int leaf = 17;  // level-3 node 17 -> level 2 node 8 -> level 1 node 4 -> level 0 node 1
  float actions[kNumActions];
  tree.actions(leaf, actions);
  const int path[] = {1, 4, 8, 17};
  for (int k = 0; k < kNumControlPoints; ++k) {
    EXPECT_EQ(actions[2 * k], 10.0f * k + path[k]);
    EXPECT_EQ(actions[2 * k + 1], -(10.0f * k + path[k]));
  }
  std::vector<float> states((tree.num_steps() + 1) * kStateDim);
  VehicleState root;
  root.x = 1.0;
  root.y = 2.0;
  root.v = 3.0;
  tree.policy_states(leaf, root, states.data());
  EXPECT_EQ(states[0], 1.0f);
  EXPECT_EQ(states[1], 2.0f);
  EXPECT_EQ(states[3], 3.0f);
  for (int k = 0; k < kNumControlPoints; ++k) {
    const int first = tree.segment_begin(k), last = first + tree.segment_steps(k) - 1;
    EXPECT_EQ(states[first * kStateDim], 100.0f * k + path[k]) << "level " << k;
    EXPECT_EQ(states[last * kStateDim + 5], 100.0f * k + path[k]) << "level " << k;
  }
}

}  // namespace
}  // namespace dse
