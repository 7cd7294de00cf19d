#include "dse/predictor.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace dse {
namespace {

// A user driving along +x from x = 0 at 10 Hz whose speed is v(t) (the positions integrate it).
RoadUser user_with_speed(double (*v)(double), double t_end) {
  RoadUser u{7, 4.0, 2.0, {}};
  double x = 0.0;
  for (int i = 0; i * 0.1 <= t_end + 1e-9; ++i) {
    const double t = i * 0.1;
    if (i > 0) x += 0.5 * (v(t - 0.1) + v(t)) * 0.1;
    u.trajectory.push_back({t, x, 0.0, 0.0, v(t)});
  }
  return u;
}

double braking(double t) { return std::max(0.0, 12.0 - 2.0 * t); }

TEST(Predictor, PastAccelerationReadsTheRecordedPastOnly) {
  const RoadUser u = user_with_speed(&braking, 10.0);
  EXPECT_NEAR(u.past_acceleration(3.0), -2.0, 1e-9);
  // The first sample has no past; one sample later the slope of two points.
  EXPECT_EQ(u.past_acceleration(0.0), 0.0);
  EXPECT_NEAR(u.past_acceleration(0.1), -2.0, 1e-9);
  // What the user does after t does not change what is read at t: the same past with another
  // future gives the same acceleration.
  RoadUser other = u;
  for (auto& s : other.trajectory) {
    if (s.t > 3.0 + 1e-9) s.v = 30.0;
  }
  EXPECT_EQ(other.past_acceleration(3.0), u.past_acceleration(3.0));
  // A single-sample trajectory (no past) and a standing user read 0.
  const RoadUser one{1, 4.0, 2.0, {{0.0, 0.0, 0.0, 0.0, 5.0}}};
  EXPECT_EQ(one.past_acceleration(2.0), 0.0);
}

TEST(Predictor, PastAccelerationIgnoresAOneSampleGlitchAndIsClamped) {
  RoadUser u = user_with_speed(
      +[](double) { return 10.0; }, 5.0);
  // One recorded sample 3 m/s low (NGSIM's kind of noise): the median of the pairwise slopes
  // does not read it; a two-point difference over the second would read -3 m/s^2.
  u.trajectory[30].v = 7.0;  // t = 3.0
  EXPECT_NEAR(u.past_acceleration(3.5), 0.0, 1e-9);
  // A recorded 20 m/s^2 is clamped to the prediction limits.
  RoadUser hard = user_with_speed(
      +[](double t) { return std::max(0.0, 30.0 - 20.0 * t); }, 1.5);
  EXPECT_EQ(hard.past_acceleration(1.0), -kPredictionMaxDecel);
  RoadUser fast = user_with_speed(
      +[](double t) { return 5.0 * t; }, 3.0);
  EXPECT_EQ(fast.past_acceleration(2.0), kPredictionMaxAccel);
}

TEST(Predictor, ConstantAccelerationStopsABrakingUserAndNeverReverses) {
  const RoadUser u = user_with_speed(&braking, 10.0);
  Predictor cv(PredictionMode::kConstantVelocity), ca(PredictionMode::kConstantAcceleration);
  const double t0 = 3.0, dt = 0.1;
  const int steps = 50;
  cv.predict({u}, t0, dt, steps);
  ca.predict({u}, t0, dt, steps);
  ASSERT_EQ(ca.num_users(), 1);
  RoadUserSample now;
  ASSERT_TRUE(u.state_at(t0, &now));  // v = 6 m/s, braking at 2 m/s^2: stops after 3 s, 9 m
  for (int k = 0; k <= steps; ++k) {
    const double tau = k * dt;
    const double expected = now.x + (tau < 3.0 ? 6.0 * tau - tau * tau : 9.0);
    EXPECT_NEAR(ca.position(k, 0).x(), expected, 1e-9) << k;
    EXPECT_NEAR(ca.position(k, 0).y(), 0.0, 1e-12);
    EXPECT_NEAR(cv.position(k, 0).x(), now.x + 6.0 * tau, 1e-9) << k;
    if (k > 0) EXPECT_GE(ca.position(k, 0).x(), ca.position(k - 1, 0).x());
  }
  // The user's recorded future (it stops at 6 s, 9 m on) is what the prediction says here.
  RoadUserSample end;
  ASSERT_TRUE(u.state_at(t0 + 5.0, &end));
  EXPECT_NEAR(ca.position(steps, 0).x(), end.x, 1e-6);
}

TEST(Predictor, ConstantAccelerationOfASteadyUserIsConstantVelocity) {
  const RoadUser u = user_with_speed(
      +[](double) { return 8.0; }, 6.0);
  Predictor cv(PredictionMode::kConstantVelocity), ca(PredictionMode::kConstantAcceleration);
  cv.predict({u}, 2.0, 0.1, 30);
  ca.predict({u}, 2.0, 0.1, 30);
  for (int k = 0; k <= 30; ++k) {
    EXPECT_NEAR(ca.position(k, 0).x(), cv.position(k, 0).x(), 1e-9);
    EXPECT_EQ(ca.heading(k, 0), cv.heading(k, 0));
  }
}

}  // namespace
}  // namespace dse
