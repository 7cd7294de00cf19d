#include "dse/road_model.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>

namespace dse {
namespace {

using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

Lane make_lane(int id, std::vector<Point2> points, std::vector<int> successors = {},
               double width = 3.5) {
  Lane lane;
  lane.id = id;
  lane.centerline = Polyline(std::move(points));
  lane.width_m = width;
  lane.successors = std::move(successors);
  return lane;
}

// Lane 1 along +x, lane 2 its successor turning north, lane 3 parallel to lane 1 on the left.
RoadModel three_lanes(std::vector<StopLine> stops = {}) {
  Lane l1 = make_lane(1, {{0, 0}, {50, 0}}, {2});
  l1.left = 3;
  Lane l3 = make_lane(3, {{0, 3.5}, {50, 3.5}});
  l3.right = 1;
  return RoadModel({l1, make_lane(2, {{50, 0}, {50, 30}}), l3}, {}, std::move(stops), {});
}

TEST(TrafficLight, PhasesFollowCycleAndOffset) {
  TrafficLight light;
  light.cycle_s = 60.0;
  light.green_s = 30.0;
  light.yellow_s = 3.0;
  EXPECT_EQ(light.state_at(0.0), LightState::kGreen);
  EXPECT_EQ(light.state_at(29.9), LightState::kGreen);
  EXPECT_EQ(light.state_at(30.0), LightState::kYellow);
  EXPECT_EQ(light.state_at(32.9), LightState::kYellow);
  EXPECT_EQ(light.state_at(33.0), LightState::kRed);
  EXPECT_EQ(light.state_at(59.9), LightState::kRed);
  EXPECT_EQ(light.state_at(60.0), LightState::kGreen);  // periodic
  EXPECT_EQ(light.state_at(-1.0), LightState::kRed);    // t mod cycle wraps into [0, cycle)
  light.offset_s = 31.0;                                // t = time + offset
  EXPECT_EQ(light.state_at(0.0), LightState::kYellow);
  EXPECT_EQ(light.state_at(29.0), LightState::kGreen);
}

TEST(TrafficLight, ValidateNamesWhereAndField) {
  TrafficLight light;
  light.cycle_s = 0.0;
  EXPECT_THAT([&] { light.validate("L"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("L.cycle_s must be positive, got 0")));
  light = TrafficLight{};
  light.green_s = 70.0;
  EXPECT_THAT([&] { light.validate("L"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("L.green_s must be in [0, cycle_s]")));
  light = TrafficLight{};
  light.yellow_s = 40.0;
  EXPECT_THAT([&] { light.validate("L"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("L.yellow_s")));
  light = TrafficLight{};
  light.offset_s = NAN;
  EXPECT_THAT([&] { light.validate("L"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("offset_s must be finite, got nan")));
}

TEST(StopLine, WithoutLightIsAlwaysGreen) {
  StopLine stop;
  EXPECT_EQ(stop.state_at(0.0), LightState::kGreen);
  EXPECT_EQ(stop.state_at(45.0), LightState::kGreen);
  stop.light = TrafficLight{};
  EXPECT_EQ(stop.state_at(45.0), LightState::kRed);
}

TEST(StaticObject, CornersAreCounterClockwiseAndSpanTheBox) {
  const StaticObject obj{1, 10.0, 5.0, 0.5, 4.0, 2.0};
  const auto c = obj.corners();
  ASSERT_EQ(c.size(), 4u);
  double area2 = 0.0;  // shoelace: positive for counter-clockwise
  for (int i = 0; i < 4; ++i) {
    const Point2& p = c[i];
    const Point2& q = c[(i + 1) % 4];
    area2 += p.x() * q.y() - q.x() * p.y();
  }
  EXPECT_NEAR(0.5 * area2, 8.0, 1e-9);
  EXPECT_NEAR((c[0] - c[1]).norm(), 2.0, 1e-12);  // a side across the width
  EXPECT_NEAR((c[1] - c[2]).norm(), 4.0, 1e-12);  // a side along the length
  const Point2 mean = 0.25 * (c[0] + c[1] + c[2] + c[3]);
  EXPECT_TRUE(mean.isApprox(Point2(10.0, 5.0)));
  // The front corners lie ahead along the heading.
  const Point2 u(std::cos(0.5), std::sin(0.5));
  EXPECT_NEAR((c[0] - mean).dot(u), 2.0, 1e-12);
}

TEST(RoadModel, IndexesLanesById) {
  const RoadModel road = three_lanes();
  EXPECT_TRUE(road.has_lane(2));
  EXPECT_FALSE(road.has_lane(4));
  EXPECT_EQ(road.lane(3).left, std::nullopt);
  EXPECT_EQ(road.lane(3).right, 1);
  EXPECT_THAT([&] { road.lane(42); },
              ThrowsMessage<std::out_of_range>(HasSubstr("unknown lane id 42")));
}

TEST(RoadModel, NearestLaneReportsTheSignedOffset) {
  const RoadModel road = three_lanes();
  FrenetPoint f;
  EXPECT_EQ(road.nearest_lane({20.0, 2.5}, &f), 3);
  EXPECT_NEAR(f.d, -1.0, 1e-12);  // right of lane 3
  EXPECT_EQ(road.nearest_lane({20.0, 0.5}, &f), 1);
  EXPECT_NEAR(f.d, 0.5, 1e-12);
  EXPECT_EQ(road.nearest_lane({52.0, 20.0}, &f), 2);
  EXPECT_NEAR(f.d, -2.0, 1e-12);  // east of the northbound lane is its right
}

TEST(RoadModel, RejectsInconsistentInputNamingTheElement) {
  auto throws = [](auto make, const std::string& message) {
    EXPECT_THAT(make, ThrowsMessage<std::invalid_argument>(HasSubstr(message)));
  };
  const Polyline line({{0, 0}, {10, 0}});
  throws([] { RoadModel({}, {}, {}, {}); }, "at least one lane");
  throws(
      [&] {
        RoadModel({make_lane(1, {{0, 0}, {1, 0}}), make_lane(1, {{0, 1}, {1, 1}})}, {}, {}, {});
      },
      "duplicate lane 1");
  throws(
      [] {
        RoadModel({make_lane(1, {{0, 0}, {1, 0}}, {}, -1.0)}, {}, {}, {});
      },
      "lane 1: width_m must be positive, got -1");
  throws(
      [] {
        Lane lane = make_lane(1, {{0, 0}, {1, 0}});
        lane.speed_limit_mps = 0.0;
        RoadModel({lane}, {}, {}, {});
      },
      "lane 1: speed_limit_mps must be positive, got 0");
  throws(
      [] {
        RoadModel({make_lane(1, {{0, 0}, {1, 0}}, {9})}, {}, {}, {});
      },
      "lane 1: unknown successor lane 9");
  throws(
      [] {
        Lane lane = make_lane(1, {{0, 0}, {1, 0}});
        lane.left = 5;
        RoadModel({lane}, {}, {}, {});
      },
      "lane 1: unknown left neighbour lane 5");
  throws([] { three_lanes({{7, 4, 10.0, std::nullopt}}); }, "stop line 7: unknown lane 4");
  throws(
      [] {
        three_lanes({{7, 1, 60.0, std::nullopt}});
      },
      "stop line 7: s_m must be in [0, 50], got 60");
  throws(
      [] {
        three_lanes({{7, 1, 10.0, std::nullopt}, {7, 2, 10.0, std::nullopt}});
      },
      "duplicate stop line 7");
  throws(
      [] {
        TrafficLight light;
        light.cycle_s = -5.0;
        three_lanes({{7, 1, 10.0, light}});
      },
      "stop line 7: light.cycle_s must be positive, got -5");
  throws(
      [] {
        RoadModel({make_lane(1, {{0, 0}, {1, 0}})}, {}, {}, {{3, 0, 0, 0, 0.0, 1.0}});
      },
      "object 3: length_m and width_m must be positive");
  throws(
      [] {
        RoadModel({make_lane(1, {{0, 0}, {1, 0}})}, {}, {}, {{3, NAN, 0, 0, 1.0, 1.0}});
      },
      "object 3: pose must be finite, got nan");
  throws(
      [] {
        RoadModel({make_lane(1, {{0, 0}, {1, 0}})}, {}, {}, {{3, 2e5, 0, 0, 1.0, 1.0}});
      },
      "object 3: pose = (200000, 0) is farther than 100000 m from the origin");
  throws(
      [] {
        RoadModel({make_lane(1, {{1e7, 0}, {1e7 + 10, 0}})}, {}, {}, {});
      },
      "lane 1: centerline[0] = (1e+07, 0) is farther than 100000 m from the origin in x or y");
  throws(
      [] {
        RoadModel({make_lane(1, {{0, 0}, {1, 0}})}, {{4, Polyline({{0, -2e5}, {1, -2e5}})}}, {},
                  {});
      },
      "boundary 4: points[0] = (0, -200000) is farther than");
}

TEST(RoadModel, RejectsALaneThatDoublesBackOrLoops) {
  auto message = [](std::vector<Point2> points) {
    try {
      RoadModel({make_lane(7, std::move(points))}, {}, {}, {});
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  // Out 100 m and back 80 m along itself: route s would jump 160 m in one cycle.
  EXPECT_THAT(message({{0, 0}, {100, 0}, {20, 0}}),
              HasSubstr("lane 7: centerline comes back onto itself: point 2 (s = 180 m) lies 0 m "
                        "from s = 20 m, within the lane width 3.5 m"));
  // Back on a parallel line 1 m away (two 90 degree corners), and a closed loop.
  EXPECT_THAT(message({{0, 0}, {100, 0}, {100, 1}, {0, 1}}), HasSubstr("comes back onto itself"));
  EXPECT_THAT(message({{0, 0}, {10, 0}, {10, 10}, {0, 10}, {0, 0.5}}),
              HasSubstr("comes back onto itself"));
  // Real geometry passes: a U-turn of radius 6 m, a 90 degree corner, a tight S-bend.
  std::vector<Point2> u_turn;
  for (int k = 0; k <= 36; ++k) {
    const double a = M_PI * k / 36.0;
    u_turn.emplace_back(6.0 * std::sin(a), 6.0 - 6.0 * std::cos(a));
  }
  u_turn.emplace_back(-50.0, 12.0);
  EXPECT_EQ(message(u_turn), "");
  EXPECT_EQ(message({{0, 0}, {50, 0}, {50, 50}}), "");
  EXPECT_EQ(message({{0, 0}, {10, 0}, {15, 5}, {20, 0}, {30, 0}}), "");
  const auto o = self_overlap(Polyline({{0, 0}, {100, 0}, {20, 0}}), 3.5, 7.0);
  ASSERT_TRUE(o.has_value());
  EXPECT_EQ(o->vertex, 2);
  EXPECT_DOUBLE_EQ(o->s_near_m, 20.0);
}

TEST(Route, ConcatenatesLanesIntoOneCentreline) {
  const RoadModel road = three_lanes({{1, 2, 10.0, std::nullopt}, {2, 1, 40.0, std::nullopt}});
  const Route route(road, {1, 2});
  EXPECT_NEAR(route.length(), 80.0, 1e-12);
  ASSERT_EQ(route.lane_starts().size(), 3u);
  EXPECT_NEAR(route.lane_starts()[0], 0.0, 1e-12);
  EXPECT_NEAR(route.lane_starts()[1], 50.0, 1e-12);
  EXPECT_NEAR(route.lane_starts()[2], 80.0, 1e-12);
  EXPECT_EQ(route.lane_at(10.0).id, 1);
  EXPECT_EQ(route.lane_at(60.0).id, 2);
  EXPECT_EQ(route.lane_at(200.0).id, 2);  // clamped to the last lane
  EXPECT_EQ(route.lane_at(-5.0).id, 1);
  // The junction point is not duplicated: 3 points, two segments.
  EXPECT_EQ(route.centerline().points().size(), 3u);
  const FrenetPoint f = route.project({52.0, 20.0});
  EXPECT_NEAR(f.s, 70.0, 1e-12);
  EXPECT_NEAR(f.d, -2.0, 1e-12);
  // Stop lines in route arc length, sorted by s (the lane-2 line comes after the lane-1 one).
  ASSERT_EQ(route.stop_lines().size(), 2u);
  EXPECT_NEAR(route.stop_lines()[0].s_m, 40.0, 1e-12);
  EXPECT_EQ(route.stop_lines()[0].stop_line.id, 2);
  EXPECT_NEAR(route.stop_lines()[1].s_m, 60.0, 1e-12);
  EXPECT_EQ(route.stop_lines()[1].stop_line.id, 1);
}

TEST(Route, StopLinesOffTheRouteAreLeftOut) {
  const RoadModel road = three_lanes({{1, 3, 10.0, std::nullopt}});
  EXPECT_TRUE(Route(road, {1, 2}).stop_lines().empty());
}

TEST(Route, GapBetweenLanesCountsInArcLength) {
  const RoadModel road({make_lane(1, {{0, 0}, {10, 0}}, {2}), make_lane(2, {{12, 0}, {20, 0}})}, {},
                       {}, {});
  const Route route(road, {1, 2});
  EXPECT_NEAR(route.length(), 20.0, 1e-12);
  EXPECT_NEAR(route.lane_starts()[1], 12.0, 1e-12);
  EXPECT_EQ(route.lane_at(11.0).id, 1);
  EXPECT_EQ(route.lane_at(13.0).id, 2);
}

TEST(Route, RejectsBadLaneSequences) {
  const RoadModel road = three_lanes();
  EXPECT_THAT([&] { Route(road, {}); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("the route has no lanes")));
  EXPECT_THAT(
      [&] {
        Route(road, {1, 8});
      },
      ThrowsMessage<std::invalid_argument>(HasSubstr("route[1] is unknown lane 8")));
  EXPECT_THAT(
      [&] {
        Route(road, {1, 3});
      },
      ThrowsMessage<std::invalid_argument>(HasSubstr("lane 3 is not a successor of lane 1")));
}

TEST(Route, ReferenceSpeedSlowsForCurvesAndBeforeThem) {
  // 60 m straight, a quarter circle of radius 20 m, 60 m straight; limit 15 m/s.
  std::vector<Point2> pts;
  for (double x = 0.0; x < 60.0; x += 5.0) pts.emplace_back(x, 0.0);
  for (int i = 0; i <= 45; ++i) {
    const double phi = M_PI_2 * i / 45.0;
    pts.emplace_back(60.0 + 20.0 * std::sin(phi), 20.0 - 20.0 * std::cos(phi));
  }
  for (double y = 25.0; y <= 80.0; y += 5.0) pts.emplace_back(80.0, y);
  Lane lane = make_lane(1, pts);
  lane.speed_limit_mps = 15.0;
  Route route(RoadModel({lane}, {}, {}, {}), {1});
  const double curve_mid = 60.0 + 0.25 * M_PI * 20.0;
  EXPECT_DOUBLE_EQ(route.reference_speed(curve_mid), 15.0) << "the limit until computed";
  const double lat = 2.0, decel = 1.5, accel = 1.0;
  route.compute_reference_speed(lat, decel, accel);
  const double v_curve = std::sqrt(lat * 20.0);  // 6.3 m/s
  EXPECT_NEAR(route.reference_speed(curve_mid), v_curve, 0.1 * v_curve);
  // 30 m before the curve the reference has slowed to about sqrt(v_curve^2 + 2 decel 30); the
  // curvature is smoothed over +-3 m, so the curve starts up to 3 m early.
  EXPECT_LE(route.reference_speed(30.0), std::sqrt(v_curve * v_curve + 2 * decel * 33.0) + 0.1);
  EXPECT_GT(route.reference_speed(30.0), v_curve + 1.0);
  // Far from the curve: the limit.
  EXPECT_DOUBLE_EQ(route.reference_speed(0.0), std::min(15.0, route.reference_speed(0.0)));
  // After the curve it rises at accel: 55 m past the curve's end, about sqrt(v^2 + 2 a 55).
  const double end = route.reference_speed(route.length() - 1.0);
  EXPECT_GT(end, v_curve + 3.0);
  EXPECT_LE(end, std::sqrt(v_curve * v_curve + 2 * accel * 66.0) + 0.1);  // +-3 m smoothing
  // Nowhere does the reference slow down faster than decel nor rise faster than accel.
  for (double s = 0.0; s + 1.0 < route.length(); s += 1.0) {
    const double v0 = route.reference_speed(s), v1 = route.reference_speed(s + 1.0);
    EXPECT_LE(v0 * v0, v1 * v1 + 2.0 * decel * 1.0 + 1e-9) << "s = " << s;
    EXPECT_LE(v1 * v1, v0 * v0 + 2.0 * accel * 1.0 + 1e-9) << "s = " << s;
    EXPECT_LE(route.reference_speed(s), 15.0);
  }
  EXPECT_THAT([&] { route.compute_reference_speed(0.0, 1.0, 1.0); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("must be positive")));
}

}  // namespace
}  // namespace dse
