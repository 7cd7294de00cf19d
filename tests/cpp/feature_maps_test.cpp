#include "dse/feature_maps.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <array>
#include <cmath>

#include "test_scenarios.hpp"

namespace dse {
namespace {

using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

using Channels = std::array<float, kNumChannels>;

// A straight lane (y = 0, width 3.5, 10 m/s) with curbs at y = -1.75 and y = 5.25 and a 4 x 2 m
// object centred at (60, 3).
class StraightMaps : public ::testing::Test {
 protected:
  StraightMaps() {
    test::StraightRoad road;
    road.curb(-1.75).curb(5.25).object(60.0, 3.0, 4.0, 2.0);
    scenario_ = road.build(test::state_at(10.0, 0.0, 10.0));
    route_ = scenario_.route();
    maps_.build(scenario_.road, route_, 10.0, 0.0, 0.0, 10.0);
  }
  Channels at(double x, double y) const {
    Channels c{};
    EXPECT_TRUE(maps_.sample(x, y, c.data())) << "(" << x << ", " << y << ") outside the window";
    return c;
  }
  double res() const { return maps_.params().resolution_m; }

  Scenario scenario_;
  Route route_;
  FeatureMaps maps_;
};

TEST_F(StraightMaps, WindowIsCentredAheadOfTheEgoOnTheRecentringGrid) {
  EXPECT_TRUE(maps_.built());
  EXPECT_EQ(maps_.builds(), 1);
  EXPECT_EQ(maps_.cells(), 600);  // 120 m at 0.2 m
  // The wanted centre lies look_ahead_m = 35 m ahead of the ego at (10, 0): (45, 0). The window
  // centre is snapped to the recentre_distance_m = 10 m grid, so it lies within 5 m of it.
  const double g = maps_.params().recentre_distance_m;
  const double cx = maps_.origin_x() + 60.0, cy = maps_.origin_y() + 60.0;
  EXPECT_LE(std::abs(cx - 45.0), 0.5 * g + res());
  EXPECT_LE(std::abs(cy - 0.0), 0.5 * g + res());
  EXPECT_NEAR(std::remainder(cx, g), 0.0, res());
  EXPECT_NEAR(std::remainder(cy, g), 0.0, res());
}

TEST_F(StraightMaps, LateralChannelIsTheSignedOffsetLeftPositive) {
  for (double x = 0.0; x <= 100.0; x += 7.3) {
    for (double y = -5.0; y <= 5.0; y += 0.37) {
      EXPECT_NEAR(at(x, y)[kChLateral], y, res()) << "at (" << x << ", " << y << ")";
      EXPECT_NEAR(at(x, y)[kChRouteS], x, res()) << "at (" << x << ", " << y << ")";
    }
  }
}

TEST_F(StraightMaps, DirectionSpeedAndWidthChannelsDescribeTheRouteLane) {
  const Channels c = at(30.0, 1.2);
  EXPECT_NEAR(c[kChDirCos], 1.0, 1e-6);
  EXPECT_NEAR(c[kChDirSin], 0.0, 1e-6);
  EXPECT_NEAR(c[kChSpeedLimit], 10.0, 1e-5);
  EXPECT_NEAR(c[kChHalfWidth], 1.75, 1e-6);
}

TEST_F(StraightMaps, CurbChannelIsTheDistanceToTheNearestCurb) {
  for (double y = -1.5; y <= 5.0; y += 0.23) {
    const double expected = std::min(std::abs(y + 1.75), std::abs(y - 5.25));
    EXPECT_NEAR(at(25.0, y)[kChCurb], expected, res()) << "at y = " << y;
  }
}

TEST_F(StraightMaps, ObjectChannelIsZeroInsideAndTheDistanceOutside) {
  EXPECT_NEAR(at(60.0, 3.0)[kChObject], 0.0, 1e-6);
  EXPECT_NEAR(at(61.5, 2.5)[kChObject], 0.0, 1e-6);
  // The box spans x in [58, 62], y in [2, 4].
  EXPECT_NEAR(at(60.0, 0.0)[kChObject], 2.0, res());
  EXPECT_NEAR(at(65.0, 3.0)[kChObject], 3.0, res());
  EXPECT_NEAR(at(65.0, 7.0)[kChObject], std::hypot(3.0, 3.0), res());  // to the corner (62, 4)
}

TEST_F(StraightMaps, DrivableChannelMarksTheLaneArea) {
  for (double y : {-1.4, -0.5, 0.0, 0.9, 1.4}) EXPECT_EQ(at(40.0, y)[kChDrivable], 1.0f) << y;
  for (double y : {-2.2, 2.2, 4.0}) EXPECT_EQ(at(40.0, y)[kChDrivable], 0.0f) << y;
}

TEST_F(StraightMaps, SampleOutsideTheWindowIsFalseAndLeavesOutUntouched) {
  Channels c;
  c.fill(-7.0f);
  EXPECT_FALSE(maps_.sample(-20.0, 0.0, c.data()));
  EXPECT_FALSE(maps_.sample(45.0, 61.0, c.data()));
  EXPECT_FALSE(maps_.sample(1e4, 0.0, c.data()));
  EXPECT_FALSE(maps_.sample(NAN, 0.0, c.data()));
  for (float v : c) EXPECT_EQ(v, -7.0f);
}

TEST_F(StraightMaps, ChannelImagesHaveRowsAlongY) {
  const cv::Mat lateral = maps_.channel(kChLateral);
  ASSERT_EQ(lateral.rows, maps_.cells());
  ASSERT_EQ(lateral.cols, maps_.cells());
  ASSERT_EQ(lateral.type(), CV_32F);
  // Row iy holds y = origin_y + (iy + 0.5) * res.
  for (int iy : {100, 300, 310}) {
    const double y = maps_.origin_y() + (iy + 0.5) * res();
    EXPECT_NEAR(lateral.at<float>(iy, 200), y, 1e-3);
  }
  EXPECT_THAT([&] { maps_.channel(kNumChannels); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("channel must be in [0, 9), got 9")));
  EXPECT_EQ(map_channel_names()[kChCurb], "curb");
}

TEST(FeatureMaps, NeedsRebuildOnlyWhenTheSnappedWindowChanges) {
  test::StraightRoad road;
  const Scenario sc = road.build(test::state_at(12.0, 0.0, 10.0));
  const Route route = sc.route();
  FeatureMaps maps;
  EXPECT_TRUE(maps.needs_rebuild(12.0, 0.0, 0.0, 12.0)) << "an unbuilt map needs a build";
  // Ego at x = 12: wanted centre (47, 0), snapped to (50, 0); route from snap(12 - 40) = 0.
  maps.build(sc.road, route, 12.0, 0.0, 0.0, 12.0);
  EXPECT_FALSE(maps.needs_rebuild(12.0, 0.0, 0.0, 12.0));
  EXPECT_FALSE(maps.needs_rebuild(14.0, 0.3, 0.0, 14.0));  // still (50, 0), still from 0
  EXPECT_TRUE(maps.needs_rebuild(22.0, 0.0, 0.0, 22.0));   // (57, 0) snaps to (60, 0)
  EXPECT_TRUE(maps.needs_rebuild(12.0, 0.0, 0.5, 12.0));   // turning moves the centre
  EXPECT_TRUE(maps.needs_rebuild(12.0, 0.0, 0.0, 55.0));   // another route range
  maps.build(sc.road, route, 22.0, 0.0, 0.0, 22.0);
  EXPECT_EQ(maps.builds(), 2);
  EXPECT_FALSE(maps.needs_rebuild(22.0, 0.0, 0.0, 22.0));
  float c[kNumChannels];
  ASSERT_TRUE(maps.sample(100.0, -0.6, c));
  EXPECT_NEAR(c[kChLateral], -0.6, maps.params().resolution_m);
}

TEST(FeatureMaps, TheWindowIsAFunctionOfTheEgoStateAlone) {
  // Two egos whose snapped windows agree give bit-identical rasters, whatever was built before.
  test::StraightRoad road;
  road.curb(-1.75).object(60.0, 3.0, 4.0, 2.0);
  const Scenario sc = road.build(test::state_at(12.0, 0.0, 10.0));
  const Route route = sc.route();
  FeatureMaps a, b;
  a.build(sc.road, route, 12.0, 0.0, 0.0, 12.0);
  b.build(sc.road, route, 40.0, 0.0, 0.0, 40.0);  // some other window first
  b.build(sc.road, route, 14.0, 0.3, 0.0, 14.0);
  EXPECT_EQ(a.origin_x(), b.origin_x());
  EXPECT_EQ(a.origin_y(), b.origin_y());
  for (int ch = 0; ch < kNumChannels; ++ch) {
    EXPECT_EQ(cv::norm(a.channel(ch), b.channel(ch), cv::NORM_INF), 0.0) << map_channel_names()[ch];
  }
}

TEST(FeatureMaps, DirectionChannelFollowsACurvedRoute) {
  const Scenario sc = Scenario::load(test::data_path("curve.json"));
  const Route route = sc.route();
  FeatureMaps maps;
  maps.build(sc.road, route, 30.0, 0.0, 0.0, 30.0);
  int checked = 0;
  for (double s = 20.0; s < std::min(route.length(), 90.0); s += 3.0) {
    const double h = route.centerline().heading_at(s);
    for (double d : {-1.0, 0.0, 1.0}) {
      const Point2 p = route.centerline().point_at(s) + d * Point2(-std::sin(h), std::cos(h));
      Channels c{};
      if (!maps.sample(p.x(), p.y(), c.data())) continue;
      const FrenetPoint f = route.project(p);
      EXPECT_NEAR(std::atan2(c[kChDirSin], c[kChDirCos]), f.yaw, 0.06) << "s = " << s;
      EXPECT_NEAR(c[kChLateral], f.d, 2 * maps.params().resolution_m) << "s = " << s;
      ++checked;
    }
  }
  EXPECT_GT(checked, 20);
}

TEST(FeatureMaps, OnlyTheRoutePartNearTheEgoIsRasterised) {
  // A U-turn: out along y = 0, back along y = 8. The return leg is nearer to (20, 7), but it lies
  // more than route_ahead_m ahead of the ego, so the lateral channel refers to the first leg.
  Lane out, turn, back;
  out.id = 1;
  out.centerline = Polyline({{0, 0}, {100, 0}});
  out.successors = {2};
  turn.id = 2;
  turn.centerline = Polyline({{100, 0}, {100, 8}});
  turn.successors = {3};
  back.id = 3;
  back.centerline = Polyline({{100, 8}, {0, 8}});
  const RoadModel road({out, turn, back}, {}, {}, {});
  const Route route(road, {1, 2, 3});
  FeatureMapParams params;
  params.route_ahead_m = 60.0;
  FeatureMaps near(params);
  near.build(road, route, 10.0, 0.0, 0.0, 10.0);
  Channels c{};
  ASSERT_TRUE(near.sample(20.0, 7.0, c.data()));
  EXPECT_NEAR(c[kChLateral], 7.0, 0.2);
  EXPECT_NEAR(c[kChRouteS], 20.0, 0.2);
  params.route_ahead_m = 400.0;
  FeatureMaps all(params);
  all.build(road, route, 10.0, 0.0, 0.0, 10.0);
  ASSERT_TRUE(all.sample(20.0, 7.0, c.data()));
  EXPECT_NEAR(c[kChLateral], 1.0, 0.2);  // left of the westbound leg
  EXPECT_NEAR(c[kChRouteS], 188.0, 0.2);
}

TEST(FeatureMapParams, ValidateNamesTheField) {
  auto check = [](auto mutate, const std::string& message) {
    FeatureMapParams p;
    mutate(p);
    EXPECT_THAT([&] { p.validate(); }, ThrowsMessage<std::invalid_argument>(HasSubstr(message)));
    EXPECT_THAT([&] { FeatureMaps maps(p); },
                ThrowsMessage<std::invalid_argument>(HasSubstr(message)));
  };
  EXPECT_NO_THROW(FeatureMapParams().validate());
  check([](FeatureMapParams& p) { p.resolution_m = 0.0; },
        "FeatureMapParams: resolution_m must be positive, got 0");
  check([](FeatureMapParams& p) { p.size_m = 1.0; }, "size_m must be at least 10 resolutions");
  check([](FeatureMapParams& p) { p.look_ahead_m = 60.0; },
        "look_ahead_m must be in [0, size_m / 2)");
  check([](FeatureMapParams& p) { p.recentre_distance_m = -1.0; }, "recentre_distance_m");
  check([](FeatureMapParams& p) { p.route_behind_m = NAN; },
        "route_behind_m must be >= 0, got nan");
  check([](FeatureMapParams& p) { p.route_ahead_m = 0.0; }, "route_ahead_m must be positive");
}

}  // namespace
}  // namespace dse
