#include "dse/vehicle_model.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>

namespace dse {
namespace {

using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

TEST(IntegrateStep, ConstantSteeringAtConstantSpeedTracesTheAnalyticCircle) {
  const double L = 2.7, steer = 0.3, v = 5.0, dt = 0.1;
  const double R = L / std::tan(steer);
  // Starting at the origin heading +x, the circle of a left turn is centred at (0, R).
  double x = 0.0, y = 0.0, yaw = 0.0, speed = v;
  for (int k = 1; k <= 200; ++k) {
    const StepResult st = integrate_step(x, y, yaw, speed, steer, 0.0, dt, L);
    x = st.x;
    y = st.y;
    yaw = st.yaw;
    speed = st.v;
    ASSERT_NEAR(std::hypot(x, y - R), R, 1e-9) << "step " << k;
    ASSERT_NEAR(yaw, k * v * dt / R, 1e-9) << "step " << k;
    ASSERT_DOUBLE_EQ(speed, v);
    ASSERT_NEAR(st.kappa, 1.0 / R, 1e-12);
  }
  // 200 steps of 0.5 m: the car has gone 100 m around the circle; its heading is tangent.
  const double phi = 100.0 / R;
  EXPECT_NEAR(x, R * std::sin(phi), 1e-8);
  EXPECT_NEAR(y, R * (1.0 - std::cos(phi)), 1e-8);
}

TEST(IntegrateStep, RightTurnCurvesToNegativeY) {
  const StepResult st = integrate_step(0, 0, 0, 10.0, -0.2, 0.0, 0.5, 2.7);
  EXPECT_LT(st.y, 0.0);
  EXPECT_LT(st.yaw, 0.0);
  EXPECT_NEAR(st.kappa, std::tan(-0.2) / 2.7, 1e-12);
}

TEST(IntegrateStep, StraightConstantAccelerationMatchesKinematics) {
  const StepResult st = integrate_step(1.0, 2.0, 0.0, 4.0, 0.0, 1.5, 0.2, 2.7);
  EXPECT_NEAR(st.x, 1.0 + 4.0 * 0.2 + 0.5 * 1.5 * 0.04, 1e-12);
  EXPECT_NEAR(st.y, 2.0, 1e-12);
  EXPECT_NEAR(st.v, 4.0 + 1.5 * 0.2, 1e-12);
  EXPECT_DOUBLE_EQ(st.accel, 1.5);
  // Heading north: the motion is along +y.
  const StepResult north = integrate_step(0.0, 0.0, M_PI_2, 4.0, 0.0, 0.0, 0.5, 2.7);
  EXPECT_NEAR(north.x, 0.0, 1e-12);
  EXPECT_NEAR(north.y, 2.0, 1e-12);
}

TEST(IntegrateStep, BrakingStopsAtTheAnalyticDistanceAndNeverReverses) {
  const double v0 = 3.0, a = -6.0, dt = 0.1;
  double x = 0.0, v = v0;
  for (int k = 0; k < 30; ++k) {
    const StepResult st = integrate_step(x, 0.0, 0.0, v, 0.0, a, dt, 2.7);
    ASSERT_GE(st.v, 0.0);
    ASSERT_GE(st.x, x) << "the vehicle must not reverse";
    if (v == 0.0) EXPECT_EQ(st.accel, 0.0) << "no deceleration is applied while standing";
    x = st.x;
    v = st.v;
  }
  EXPECT_EQ(v, 0.0);
  EXPECT_NEAR(x, v0 * v0 / (2.0 * -a), 1e-12);
}

TEST(IntegrateStep, StoppingWithinAStepTravelsOnlyToStandstill) {
  // 1 m/s at -4 m/s^2 stops after 0.25 s and 0.125 m, well inside a 1 s step.
  const StepResult st = integrate_step(0.0, 0.0, 0.0, 1.0, 0.0, -4.0, 1.0, 2.7);
  EXPECT_EQ(st.v, 0.0);
  EXPECT_NEAR(st.x, 0.125, 1e-12);
  EXPECT_DOUBLE_EQ(st.accel, -4.0);
}

TEST(HalfTurn, SeriesMatchesLibmAcrossItsRangeAndLibmBeyond) {
  for (double h = -0.7; h <= 0.7; h += 1e-3) {
    double sinc = 0.0, c = 0.0;
    half_turn(h, &sinc, &c);
    const double want_sinc = h == 0.0 ? 1.0 : std::sin(h) / h;
    ASSERT_NEAR(sinc, want_sinc, 2e-16) << "h = " << h;
    ASSERT_NEAR(c, std::cos(h), 2e-16) << "h = " << h;
  }
  double sinc = 0.0, c = 0.0;
  half_turn(0.0, &sinc, &c);
  EXPECT_EQ(sinc, 1.0);
  EXPECT_EQ(c, 1.0);
}

// The rollout's stepper against the reference over a 50-step horizon of changing steering and
// acceleration, through a stop and a restart, at several speeds and headings.
TEST(IntegrateStepCarried, AgreesWithIntegrateStepOverAHorizon) {
  const double L = 2.7, dt = 0.1;
  for (const double yaw0 : {0.0, 1.0, -2.5, 3.1}) {
    for (const double v0 : {0.0, 3.0, 15.0, 35.0}) {
      double x = 10.0, y = -5.0, yaw = yaw0, v = v0;
      double cx = x, cy = y, cyaw = yaw, cv = v;
      Heading heading = Heading::of(yaw0);
      for (int k = 0; k < 50; ++k) {
        const double steer = 0.55 * std::sin(0.13 * k + yaw0);
        const double accel = k < 25 ? -4.0 : 2.5;
        const StepResult ref = integrate_step(x, y, yaw, v, steer, accel, dt, L);
        const StepResult got =
            integrate_step_carried(cx, cy, cyaw, heading, cv, std::tan(steer), accel, dt, L);
        ASSERT_NEAR(got.x, ref.x, 1e-11) << "step " << k;
        ASSERT_NEAR(got.y, ref.y, 1e-11) << "step " << k;
        ASSERT_NEAR(got.yaw, ref.yaw, 1e-13) << "step " << k;
        ASSERT_NEAR(heading.cos, std::cos(ref.yaw), 1e-13) << "step " << k;
        ASSERT_NEAR(heading.sin, std::sin(ref.yaw), 1e-13) << "step " << k;
        ASSERT_EQ(got.v, ref.v);
        ASSERT_EQ(got.accel, ref.accel);
        ASSERT_NEAR(got.kappa, ref.kappa, 1e-15);
        x = ref.x, y = ref.y, yaw = ref.yaw, v = ref.v;
        cx = got.x, cy = got.y, cyaw = got.yaw, cv = got.v;
      }
    }
  }
}

TEST(VehicleParams, CentreOffsetIsHalfTheWheelbase) {
  VehicleParams p;
  p.wheelbase_m = 3.1;
  EXPECT_DOUBLE_EQ(p.center_offset_m(), 1.55);
}

TEST(VehicleParams, DefaultsAreValid) { EXPECT_NO_THROW(VehicleParams().validate()); }

TEST(VehicleParams, ValidateNamesTheFieldAndValue) {
  auto check = [](auto mutate, const std::string& message) {
    VehicleParams p;
    mutate(p);
    EXPECT_THAT([&] { p.validate(); }, ThrowsMessage<std::invalid_argument>(HasSubstr(message)));
  };
  check([](VehicleParams& p) { p.wheelbase_m = -1.0; },
        "VehicleParams: wheelbase_m must be positive, got -1");
  check([](VehicleParams& p) { p.length_m = 0.0; }, "length_m must be positive, got 0");
  check([](VehicleParams& p) { p.width_m = NAN; }, "width_m must be positive, got nan");
  check([](VehicleParams& p) { p.max_steer_rad = 1.6; }, "max_steer_rad must be in (0, pi/2)");
  check([](VehicleParams& p) { p.max_steer_rate_radps = 0.0; }, "max_steer_rate_radps");
  check([](VehicleParams& p) { p.min_accel_mps2 = 1.0; }, "min_accel_mps2 must be negative, got 1");
  check([](VehicleParams& p) { p.max_accel_mps2 = -1.0; }, "max_accel_mps2 must be positive");
  check([](VehicleParams& p) { p.max_jerk_mps3 = INFINITY; }, "max_jerk_mps3");
  check([](VehicleParams& p) { p.sample_lat_accel_mps2 = 0.0; }, "sample_lat_accel_mps2");
  check([](VehicleParams& p) { p.sample_jerk_mps3 = p.max_jerk_mps3 + 1.0; },
        "sample_jerk_mps3 must be in (0, max_jerk_mps3]");
  check(
      [](VehicleParams& p) {
        p.sample_lat_accel_mps2 = 3.0;
        p.max_lat_accel_mps2 = 2.5;
      },
      "max_lat_accel_mps2 must be >= sample_lat_accel_mps2, got 2.5");
}

}  // namespace
}  // namespace dse
