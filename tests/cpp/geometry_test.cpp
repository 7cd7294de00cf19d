#include "dse/geometry.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>

namespace dse {
namespace {

using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

TEST(Polyline, ProjectsWithSignedOffsetLeftPositive) {
  const Polyline line({{0, 0}, {10, 0}, {10, 10}});
  EXPECT_DOUBLE_EQ(line.length(), 20.0);
  const FrenetPoint left = line.project({5, 2});
  EXPECT_NEAR(left.s, 5.0, 1e-12);
  EXPECT_NEAR(left.d, 2.0, 1e-12);
  const FrenetPoint right = line.project({12, 5});  // right of the northbound leg
  EXPECT_NEAR(right.s, 15.0, 1e-12);
  EXPECT_NEAR(right.d, -2.0, 1e-12);
  EXPECT_NEAR(right.yaw, M_PI_2, 1e-12);
}

TEST(Polyline, RangeRestrictedProjectionIgnoresFarParts) {
  // A U-turn: the point is closest to the return leg, but the range asks for the first leg.
  const Polyline line({{0, 0}, {50, 0}, {50, 4}, {0, 4}});
  EXPECT_NEAR(line.project({10, 3}).d, 1.0, 1e-12);  // left of the westbound leg
  EXPECT_NEAR(line.project({10, 3}, 0.0, 40.0).d, 3.0, 1e-12);
}

TEST(Polyline, PointAndHeadingAtArcLength) {
  const Polyline line({{0, 0}, {3, 4}});
  EXPECT_TRUE(line.point_at(2.5).isApprox(Point2(1.5, 2.0)));
  EXPECT_TRUE(line.point_at(99.0).isApprox(Point2(3, 4)));
  EXPECT_NEAR(line.heading_at(1.0), std::atan2(4, 3), 1e-12);
}

TEST(Polyline, RejectsDegenerateInput) {
  EXPECT_THAT(
      [] {
        Polyline({{0, 0}});
      },
      ThrowsMessage<std::invalid_argument>(HasSubstr("at least 2 points")));
  EXPECT_THAT(
      [] {
        Polyline({{0, 0}, {0, 0}});
      },
      ThrowsMessage<std::invalid_argument>(HasSubstr("coincide")));
  EXPECT_THAT(
      [] {
        Polyline({{0, 0}, {NAN, 1}});
      },
      ThrowsMessage<std::invalid_argument>(HasSubstr("must be finite, got (nan")));
}

TEST(WrapAngle, MapsIntoHalfOpenInterval) {
  EXPECT_NEAR(wrap_angle(3 * M_PI), M_PI, 1e-12);
  EXPECT_NEAR(wrap_angle(-M_PI), M_PI, 1e-12);
  EXPECT_NEAR(wrap_angle(0.5), 0.5, 1e-12);
  EXPECT_NEAR(wrap_angle(-7.0), -7.0 + 2 * M_PI, 1e-12);
}

}  // namespace
}  // namespace dse
