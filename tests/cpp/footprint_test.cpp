#include "dse/footprint.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "dse/planner.hpp"
#include "test_scenarios.hpp"

namespace dse {
namespace {

using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

constexpr double kPi = 3.14159265358979323846;

TEST(Footprint, BoxesThatTouchOverlapAndAGapSeparates) {
  const OrientedBox a = OrientedBox::make(0.0, 0.0, 0.0, 4.0, 2.0);
  // Front of a at x = 2, rear of b at x = 2: touching counts as contact.
  EXPECT_TRUE(boxes_overlap(a, OrientedBox::make(4.0, 0.0, 0.0, 4.0, 2.0)));
  EXPECT_FALSE(boxes_overlap(a, OrientedBox::make(4.001, 0.0, 0.0, 4.0, 2.0)));
  // Side by side: touching at y = 1, apart just beyond.
  EXPECT_TRUE(boxes_overlap(a, OrientedBox::make(0.5, 2.0, 0.0, 4.0, 2.0)));
  EXPECT_FALSE(boxes_overlap(a, OrientedBox::make(0.5, 2.001, 0.0, 4.0, 2.0)));
  // Symmetric.
  const OrientedBox b = OrientedBox::make(3.0, 1.5, 0.7, 4.5, 1.8);
  EXPECT_EQ(boxes_overlap(a, b), boxes_overlap(b, a));
}

TEST(Footprint, CrossingBoxesOverlap) {
  // A T: b crosses a's front at right angles, and a box fully inside another.
  const OrientedBox a = OrientedBox::make(0.0, 0.0, 0.0, 4.5, 1.8);
  EXPECT_TRUE(boxes_overlap(a, OrientedBox::make(2.5, 0.0, kPi / 2, 4.5, 1.8)));
  EXPECT_TRUE(boxes_overlap(a, OrientedBox::make(0.0, 0.0, 0.3, 1.0, 0.5)));
}

TEST(Footprint, RotatedBoxesAreSeparatedWhereTheirBoundingBoxesOverlap) {
  // Two boxes at 45 degrees whose axis-aligned bounds overlap but whose edges do not meet: the
  // diagonal gap between them is found on a rotated axis.
  const OrientedBox a = OrientedBox::make(0.0, 0.0, kPi / 4, 4.0, 1.0);
  const OrientedBox b = OrientedBox::make(1.2, -1.2, kPi / 4, 4.0, 1.0);
  // Centres 1.7 m apart across the boxes' width axis: more than the summed half widths (1.0).
  EXPECT_FALSE(boxes_overlap(a, b));
  const OrientedBox c = OrientedBox::make(0.6, -0.6, kPi / 4, 4.0, 1.0);  // 0.85 m apart
  EXPECT_TRUE(boxes_overlap(a, c));
  // A corner of a rotated box into the side of another.
  const OrientedBox d = OrientedBox::make(0.0, 0.0, 0.0, 4.0, 2.0);
  const double corner = std::sqrt(2.0);  // half diagonal of a 2 x 2 box turned by 45 degrees
  EXPECT_TRUE(boxes_overlap(d, OrientedBox::make(2.0 + corner - 0.01, 0.0, kPi / 4, 2.0, 2.0)));
  EXPECT_FALSE(boxes_overlap(d, OrientedBox::make(2.0 + corner + 0.01, 0.0, kPi / 4, 2.0, 2.0)));
}

TEST(Footprint, CornersAreCounterClockwiseFromTheFrontLeft) {
  const auto c = OrientedBox::make(1.0, 2.0, kPi / 2, 4.0, 2.0).corners();
  EXPECT_NEAR(c[0].x(), 0.0, 1e-12);  // front left: 2 m ahead (+y), 1 m left (-x)
  EXPECT_NEAR(c[0].y(), 4.0, 1e-12);
  EXPECT_NEAR(c[2].x(), 2.0, 1e-12);  // rear right
  EXPECT_NEAR(c[2].y(), 0.0, 1e-12);
}

TEST(Footprint, SegmentsInsideCrossingTouchingOrMissing) {
  const OrientedBox box = OrientedBox::make(0.0, 0.0, kPi / 6, 4.0, 2.0);
  const Point2 u(std::cos(kPi / 6), std::sin(kPi / 6)), v(-u.y(), u.x());
  EXPECT_TRUE(box_meets_segment(box, Point2(0.1, 0.1), Point2(0.2, -0.1)));   // inside
  EXPECT_TRUE(box_meets_segment(box, -5.0 * v, 5.0 * v));                     // crossing
  EXPECT_TRUE(box_meets_segment(box, 1.0 * v - 3.0 * u, 1.0 * v + 3.0 * u));  // along the side
  EXPECT_FALSE(box_meets_segment(box, 1.01 * v - 3.0 * u, 1.01 * v + 3.0 * u));
  EXPECT_FALSE(box_meets_segment(box, 3.0 * u + 2.0 * v, 5.0 * u - 2.0 * v));  // ahead of it
  EXPECT_TRUE(box_meets_segment(box, 2.0 * u, 2.0 * u));  // a point on the front edge
}

TEST(Footprint, EndCirclesAndTheCentreClearanceCoverTheWholeBox) {
  const double hl = 2.25, hw = 0.9;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> x(-hl, hl), y(-hw, hw);
  for (const double c : {0.95, 1.2, 1.7, 2.0, 2.4}) {
    const EndCircles e = end_circles(c, hl, hw);
    ASSERT_FALSE(e.contact || e.clear) << c;
    for (int k = 0; k < 3000; ++k) {
      const double px = k < 4 ? (k % 2 ? hl : -hl) : x(rng);
      const double py = k < 4 ? (k < 2 ? hw : -hw) : y(rng);
      const bool in_middle = std::hypot(px, py) <= c + 1e-9;
      const bool in_end = std::hypot(std::abs(px) - e.offset, py) <= e.radius + 1e-9;
      EXPECT_TRUE(in_middle || in_end) << "clearance " << c << ", point " << px << ", " << py;
    }
  }
  // Centred in a lane 1.7 m from the curb: the end circles over-cover the sides by < 0.1 m.
  EXPECT_LT(end_circles(1.7, hl, hw).radius - hw, 0.1);
  EXPECT_TRUE(end_circles(0.9, hl, hw).contact);
  EXPECT_TRUE(end_circles(std::nan(""), hl, hw).contact);
  EXPECT_TRUE(end_circles(std::hypot(hl, hw), hl, hw).clear);
}

// A straight road with one road user: drives along +x at the given speeds.
Scenario with_user(double user_x, double user_v, double user_yaw = 0.0) {
  Scenario sc = Scenario::load(test::data_path("straight.json"));
  RoadUser u;
  u.id = 7;
  u.length_m = 4.5;
  u.width_m = 1.8;
  for (int k = 0; k <= 100; ++k) {
    const double t = 0.1 * k;
    u.trajectory.push_back({t, user_x + user_v * t * std::cos(user_yaw),
                            sc.ego.y + user_v * t * std::sin(user_yaw), user_yaw, user_v});
  }
  sc.road_users = {u};
  return sc;
}

std::vector<VehicleState> straight_drive(const Scenario& sc, double v, int n,
                                         std::vector<double>* t) {
  std::vector<VehicleState> out;
  for (int k = 0; k < n; ++k) {
    t->push_back(0.1 * k);
    out.push_back({sc.ego.x + v * 0.1 * k, sc.ego.y, 0.0, v, 0.0, 0.0});
  }
  return out;
}

TEST(Footprint, DriveContactsFindTheRoadUserAndTheTimeToCollision) {
  // The ego at 10 m/s behind a user standing 30 m ahead (centre to centre; boxes meet at 25.5 m
  // of the ego's centre travel, that is the rear axle's x + 1.35 + 2.25 + 2.25).
  const VehicleParams vp;
  Scenario sc = with_user(0.0, 0.0);
  const double x_user = sc.ego.x + vp.center_offset_m() + 30.0;
  sc = with_user(x_user, 0.0);
  std::vector<double> t;
  const auto states = straight_drive(sc, 10.0, 40, &t);
  const DriveContacts c = drive_contacts(sc, t, states, vp, 3.0);
  ASSERT_FALSE(c.users.empty());
  // First contact: the front bumper (centre + 2.25) reaches the user's rear (x_user - 2.25).
  const int first = c.users.front().step;
  EXPECT_EQ(first, static_cast<int>(std::ceil((30.0 - 4.5) / 1.0 - 1e-9)));
  EXPECT_EQ(c.users.front().user, 0);
  // 0.5 s before: the time to collision is 0.5 s (0.1 s resolution).
  EXPECT_NEAR(c.ttc_s[first - 5], 0.5, 1e-9);
  // At the start the gap is 25.5 m at 10 m/s: 2.55 s, first overlapping on the 0.1 s grid at 2.6.
  EXPECT_NEAR(c.ttc_s[0], 2.6, 1e-9);
  // Beyond the horizon, or standing: no time to collision.
  EXPECT_TRUE(std::isinf(drive_contacts(sc, t, states, vp, 2.0).ttc_s[0]));
  std::vector<double> t_stand;
  const auto standing = straight_drive(sc, 0.0, 5, &t_stand);
  for (double ttc : drive_contacts(sc, t_stand, standing, vp).ttc_s) EXPECT_TRUE(std::isinf(ttc));
  // Bad input is named.
  std::vector<double> short_t(t.begin(), t.begin() + 3);
  EXPECT_THAT([&] { drive_contacts(sc, short_t, states, vp); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("t has 3 samples, states 40")));
  auto bad = states;
  bad[2].x = std::nan("");
  EXPECT_THAT([&] { drive_contacts(sc, t, bad, vp); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("sample 2")));
}

PlannerParams params_for(int policies) {
  PlannerParams p;
  p.tree.branching = PolicyTreeParams::branching_for(policies);
  return p;
}

// The boxes of policy i's states against the user's (standing or constant velocity) at each step.
bool policy_meets_user(const Planner& planner, int i, const RoadUser& user) {
  const int n = planner.num_steps() + 1;
  std::vector<float> st(static_cast<size_t>(n) * kStateDim);
  planner.policy_states({i}, st.data());
  const double dt = planner.params().tree.dt_s;
  for (int k = 1; k < n; ++k) {
    const float* s = st.data() + static_cast<size_t>(k) * kStateDim;
    const VehicleState vs{s[0], s[1], s[2], s[3], s[4], s[5]};
    RoadUserSample u;
    if (!user.state_at(k * dt, &u)) continue;
    if (boxes_overlap(vehicle_box(vs, planner.params().vehicle),
                      OrientedBox::make(u.x, u.y, u.yaw, user.length_m, user.width_m))) {
      return true;
    }
  }
  return false;
}

TEST(Footprint, PlannerInvalidatesExactlyThePoliciesIntoAPredictedUser) {
  Scenario sc = with_user(0.0, 0.0);
  sc = with_user(sc.ego.x + 30.0, 0.0);  // standing in the ego's lane, 30 m ahead
  sc.ego.v = 10.0;
  Planner planner(sc, params_for(1024));
  const PolicySet& set = planner.plan(sc.ego, test::theta_default(), 0.0);
  ASSERT_EQ(set.status, PlanStatus::kOk) << set.message;
  int contacts = 0;
  for (int i = 0; i < planner.num_policies(); ++i) {
    const bool flagged = set.invalid_reason[i] & kRoadUserContact;
    contacts += flagged;
    // The constant-velocity prediction of a standing user is exact: the flag is the box test.
    EXPECT_EQ(flagged, policy_meets_user(planner, i, sc.road_users[0])) << "policy " << i;
  }
  EXPECT_GT(contacts, 0);
  EXPECT_FALSE(set.invalid_reason[set.optimal_index] & kRoadUserContact);
}

TEST(Footprint, PlannerIgnoresAUserBehind) {
  // A faster user 9 m behind the ego's centre: it would run into the ego; the follower's job.
  const VehicleParams vp;
  Scenario sc = with_user(0.0, 0.0);
  sc = with_user(sc.ego.x + vp.center_offset_m() - 9.0, 15.0);
  sc.ego.v = 5.0;
  Planner planner(sc, params_for(1024));
  const PolicySet& set = planner.plan(sc.ego, test::theta_default(), 0.0);
  ASSERT_EQ(set.status, PlanStatus::kOk) << set.message;
  for (int i = 0; i < planner.num_policies(); ++i) {
    EXPECT_FALSE(set.invalid_reason[i] & kRoadUserContact) << "policy " << i;
  }
}

TEST(Footprint, NoValidPolicyTouchesACurbWithItsRectangle) {
  // Start close to the road's edge so that many policies reach the curb.
  Scenario sc = Scenario::load(test::data_path("straight.json"));
  Planner planner(sc, params_for(1024));
  const PolicySet& set = planner.plan(sc.ego, test::theta_default(), 0.0);
  ASSERT_EQ(set.status, PlanStatus::kOk) << set.message;
  const int n = planner.num_steps() + 1;
  std::vector<float> st(static_cast<size_t>(n) * kStateDim);
  int curb_invalid = 0;
  for (int i = 0; i < planner.num_policies(); ++i) {
    curb_invalid += (set.invalid_reason[i] & kCurbContact) != 0;
    if (!set.valid[i]) continue;
    planner.policy_states({i}, st.data());
    std::vector<double> t;
    std::vector<VehicleState> states;
    for (int k = 0; k < n; ++k) {
      const float* s = st.data() + static_cast<size_t>(k) * kStateDim;
      t.push_back(0.1 * k);
      states.push_back({s[0], s[1], s[2], s[3], s[4], s[5]});
    }
    const DriveContacts c = drive_contacts(sc, t, states, planner.params().vehicle, 0.0);
    for (int k = 0; k < n; ++k) EXPECT_FALSE(c.curb[k]) << "valid policy " << i << " step " << k;
  }
  EXPECT_GT(curb_invalid, 0);
}

TEST(Footprint, ARootOverACurbStillHasValidPoliciesThatLeaveIt) {
  // The rectangle starts 0.1 m over the curb at y = -1.75 (a recorded start, a map a little
  // off): every policy touches it at first, yet the car must not brake for good.
  Scenario sc = Scenario::load(test::data_path("straight.json"));
  sc.ego.y = -0.95;
  Planner planner(sc, params_for(1024));
  const PolicySet& set = planner.plan(sc.ego, test::theta_default(), 0.0);
  ASSERT_EQ(set.status, PlanStatus::kOk) << set.message;
  EXPECT_GT(set.num_valid, 0);
  int deeper = 0;
  for (int i = 0; i < planner.num_policies(); ++i) {
    std::vector<float> st(static_cast<size_t>(planner.num_steps() + 1) * kStateDim);
    planner.policy_states({i}, st.data());
    double lowest = 0.0;
    for (int k = 0; k <= planner.num_steps(); ++k) {
      const float* x = st.data() + static_cast<size_t>(k) * kStateDim;
      const OrientedBox b = vehicle_box({x[0], x[1], x[2], x[3], x[4], x[5]}, VehicleParams{});
      for (const Point2& c : b.corners()) lowest = std::min(lowest, c.y());
    }
    // A policy 0.4 m deeper (one 0.2 m raster cell allowed) than the start is invalid.
    if (lowest < -1.85 - 0.4) {
      ++deeper;
      EXPECT_TRUE(set.invalid_reason[i] & kCurbContact) << "policy " << i << ": " << lowest;
    }
  }
  EXPECT_GT(deeper, 0);
}

}  // namespace
}  // namespace dse
