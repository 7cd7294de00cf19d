// The online situation rule: turns from the route's shape ahead, stop / start from standing,
// the ego's own past, signalised stop lines and queues ahead; never from anything after the
// cycle's time.
#include "dse/situation.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include "alloc_counter.hpp"
#include "test_scenarios.hpp"

namespace dse {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

/// Parameters the expectations below are worked out for: 3 s reach, 10 m behind.
SituationParams params() {
  SituationParams p;
  p.reach_time_s = 3.0;
  p.behind_m = 10.0;
  return p;
}

/// A route: 100 m straight along +x, a left arc of `radius` turning `turn_deg`, 100 m straight.
Route curve_route(double radius, double turn_deg) {
  std::vector<Point2> pts;
  for (double x = 0.0; x < 100.0; x += 1.0) pts.emplace_back(x, 0.0);
  const double turn = turn_deg * M_PI / 180.0;
  const int n = std::max(2, static_cast<int>(radius * turn));
  for (int i = 0; i <= n; ++i) {
    const double a = turn * i / n;
    pts.emplace_back(100.0 + radius * std::sin(a), radius * (1.0 - std::cos(a)));
  }
  const Point2 end = pts.back();
  for (double d = 1.0; d <= 100.0; d += 1.0) {
    pts.emplace_back(end.x() + d * std::cos(turn), end.y() + d * std::sin(turn));
  }
  Lane lane;
  lane.id = 1;
  lane.centerline = Polyline(pts);
  RoadModel road({lane}, {}, {}, {});
  return Route(road, {1});
}

TEST(SituationRule, TurnsOnlyWhereTheRouteAheadTurns) {
  const SituationRule rule(curve_route(15.0, 90.0), params());
  // The arc starts at s = 100 m. At 5 m/s the reach is 15 m.
  EXPECT_EQ(rule.label({20.0, 5.0, 0.0, kInf}, {}), kSituationLaneFollowing);
  EXPECT_EQ(rule.label({80.0, 5.0, 0.0, kInf}, {}), kSituationTurn);   // the arc within reach
  EXPECT_EQ(rule.label({110.0, 5.0, 0.0, kInf}, {}), kSituationTurn);  // inside it
  EXPECT_EQ(rule.label({170.0, 5.0, 0.0, kInf}, {}), kSituationLaneFollowing);  // long past
  // Faster: the reach grows (3 s at 10 m/s: 30 m), the arc is seen earlier.
  EXPECT_EQ(rule.label({65.0, 5.0, 0.0, kInf}, {}), kSituationLaneFollowing);
  EXPECT_EQ(rule.label({65.0, 10.0, 0.0, kInf}, {}), kSituationTurn);
}

TEST(SituationRule, AGentleCurveIsLaneFollowing) {
  const SituationRule rule(curve_route(80.0, 40.0), params());  // 14 deg per 20 m
  for (double s = 0.0; s < 250.0; s += 5.0) {
    EXPECT_EQ(rule.label({s, 14.0, 0.0, kInf}, {}), kSituationLaneFollowing) << "s " << s;
  }
}

TEST(SituationRule, StandingAndStartingAreStopStart) {
  const SituationRule rule(curve_route(15.0, 90.0), params());
  EXPECT_EQ(rule.label({20.0, 0.2, 0.0, kInf}, {}), kSituationStopStart);  // standing now
  EXPECT_EQ(rule.label({20.0, 3.0, 0.0, 2.0}, {}), kSituationStopStart);   // stood 2 s ago
  EXPECT_EQ(rule.label({20.0, 3.0, 0.0, 4.0}, {}), kSituationLaneFollowing);
  EXPECT_EQ(rule.label({90.0, 0.0, 0.0, 0.0}, {}), kSituationStopStartTurn);
}

TEST(SituationRule, SignalisedStopLinesWithinReach) {
  test::StraightRoad road;
  road.stop_line(150.0, /*red=*/true).stop_line(250.0, /*red=*/false);
  const Scenario sc = road.build(test::state_at(0.0, 0.0, 0.0));
  const SituationRule rule(sc.route(), params());
  EXPECT_EQ(rule.label({100.0, 5.0, 0.0, kInf}, {}), kSituationLaneFollowing);  // 50 m away
  EXPECT_EQ(rule.label({140.0, 5.0, 0.0, kInf}, {}), kSituationStopStart);      // 10 m
  EXPECT_EQ(rule.label({155.0, 5.0, 0.0, kInf}, {}), kSituationStopStart);      // just past it
  EXPECT_EQ(rule.label({170.0, 5.0, 0.0, kInf}, {}), kSituationLaneFollowing);  // 20 m past
  // Red: the braking distance counts too: 40 m short of the red line at 13 m/s (39 m reach,
  // 42 m to brake at 2 m/s^2) is a stop; a green line counts within the reach only.
  EXPECT_EQ(rule.label({110.0, 13.0, 0.0, kInf}, {}), kSituationStopStart);
  EXPECT_EQ(rule.label({212.0, 13.0, 0.0, kInf}, {}), kSituationStopStart);      // 38 of 39 m
  EXPECT_EQ(rule.label({200.0, 13.0, 0.0, kInf}, {}), kSituationLaneFollowing);  // 50 m
}

TEST(SituationRule, UnsignalisedStopLinesCountWithinReachOnly) {
  // A junction whether or not it has a light (an importer may drop one); without a light the
  // braking distance does not extend the reach.
  test::StraightRoad road;
  road.stop_lines.push_back({1, 1, 150.0, std::nullopt});
  const SituationRule rule(road.build(test::state_at(0.0, 0.0, 0.0)).route(), params());
  EXPECT_EQ(rule.label({140.0, 5.0, 0.0, kInf}, {}), kSituationStopStart);
  EXPECT_EQ(rule.label({110.0, 13.0, 0.0, kInf}, {}), kSituationLaneFollowing);  // 40 > 39 m
}

TEST(SituationRule, QueuesAheadInTheLaneOnly) {
  test::StraightRoad road;
  const SituationRule rule(road.build(test::state_at(0.0, 0.0, 0.0)).route(), params());
  RoadUser standing{1, 4.5, 1.8, {{0.0, 110.0, 0.3, 0.0, 0.0}, {10.0, 110.0, 0.3, 0.0, 0.0}}};
  RoadUser beside{2, 4.5, 1.8, {{0.0, 110.0, 5.0, 0.0, 0.0}, {10.0, 110.0, 5.0, 0.0, 0.0}}};
  RoadUser behind{3, 4.5, 1.8, {{0.0, 90.0, 0.0, 0.0, 0.0}, {10.0, 90.0, 0.0, 0.0, 0.0}}};
  RoadUser moving{4, 4.5, 1.8, {{0.0, 105.0, 0.0, 0.0, 8.0}, {10.0, 185.0, 0.0, 0.0, 8.0}}};
  EXPECT_EQ(rule.label({100.0, 5.0, 1.0, kInf}, {standing}), kSituationStopStart);
  EXPECT_EQ(rule.label({100.0, 5.0, 1.0, kInf}, {beside, behind, moving}), kSituationLaneFollowing);
  EXPECT_EQ(rule.label({80.0, 5.0, 1.0, kInf}, {standing}), kSituationLaneFollowing);    // 30 m
  EXPECT_EQ(rule.label({100.0, 5.0, 11.0, kInf}, {standing}), kSituationLaneFollowing);  // gone
}

TEST(SituationRule, ReadsNothingAfterTheCycleTime) {
  test::StraightRoad road;
  const SituationRule rule(road.build(test::state_at(0.0, 0.0, 0.0)).route(), params());
  // The user stands at t = 1.0 and drives off by t = 1.1: at t = 1.05 the last recorded state
  // (standing) is what the rule reads, not an interpolation towards the future sample.
  RoadUser user{1, 4.5, 1.8, {{1.0, 110.0, 0.0, 0.0, 0.0}, {1.1, 111.0, 0.0, 0.0, 10.0}}};
  EXPECT_EQ(rule.label({100.0, 5.0, 1.05, kInf}, {user}), kSituationStopStart);
  RoadUser future = user;
  future.trajectory[1].v = 0.0;
  EXPECT_EQ(rule.label({100.0, 5.0, 1.05, kInf}, {future}), kSituationStopStart);
  // A drive: labels of samples 0..i are the same whatever samples i+1.. hold.
  std::vector<double> t, s, v;
  for (int i = 0; i < 100; ++i) {
    t.push_back(0.1 * i);
    v.push_back(i < 40 ? 0.0 : 6.0);
    s.push_back(i < 40 ? 50.0 : 50.0 + 6.0 * 0.1 * (i - 40));
  }
  const std::vector<int> labels = label_drive(rule, t, s, v, {});
  for (int cut = 0; cut < 100; cut += 7) {
    std::vector<double> v2 = v, s2 = s;
    for (int j = cut + 1; j < 100; ++j) {
      v2[j] = 0.0;
      s2[j] = s[cut];
    }
    const std::vector<int> l2 = label_drive(rule, t, s2, v2, {});
    for (int j = 0; j <= cut; ++j) ASSERT_EQ(l2[j], labels[j]) << "cut " << cut << " j " << j;
  }
  EXPECT_EQ(labels[10], kSituationStopStart);
  EXPECT_EQ(labels[65], kSituationStopStart);      // 2.5 s after it started
  EXPECT_EQ(labels[80], kSituationLaneFollowing);  // 4 s after
}

TEST(SituationRule, LabelAllocatesNothing) {
  const SituationRule rule(curve_route(15.0, 90.0), params());
  std::vector<RoadUser> users{
      {1, 4.5, 1.8, {{0.0, 95.0, 0.0, 0.0, 0.0}, {9.0, 95.0, 0.0, 0.0, 0.0}}}};
  int sum = 0;
  const long n = test::allocations_of([&] {
    for (double s = 0.0; s < 250.0; s += 0.5) sum += rule.label({s, 5.0, 1.0, kInf}, users);
  });
  EXPECT_EQ(n, 0);
  EXPECT_GT(sum, 0);
}

TEST(SituationRule, BadInputIsRefusedByName) {
  SituationParams p = params();
  p.turn_heading_deg = 200.0;
  EXPECT_THROW(
      {
        try {
          SituationRule rule(curve_route(15.0, 90.0), p);
        } catch (const std::invalid_argument& e) {
          EXPECT_NE(std::string(e.what()).find("turn_heading_deg"), std::string::npos) << e.what();
          throw;
        }
      },
      std::invalid_argument);
  const SituationRule rule(curve_route(15.0, 90.0), params());
  const std::vector<double> t{0.0, 0.1}, s{0.0, 1.0}, bad_v{0.0, std::nan("")};
  try {
    label_drive(rule, t, s, bad_v, {});
    FAIL() << "no throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("v[1]"), std::string::npos) << e.what();
  }
  EXPECT_THROW(label_drive(rule, {0.1, 0.0}, s, {0.0, 0.0}, {}), std::invalid_argument);
  // The real-time call never throws: no position, no map.
  EXPECT_EQ(rule.label({std::nan(""), 5.0, 0.0, kInf}, {}), kSituationLaneFollowing);
  EXPECT_EQ(rule.label({100.0, std::nan(""), 0.0, kInf}, {}), kSituationTurn);
  EXPECT_THROW(label_drive(rule, t, {0.0}, {0.0, 0.0}, {}), std::invalid_argument);
}

}  // namespace
}  // namespace dse
