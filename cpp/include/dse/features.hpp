// The 15 path-integral features (DESIGN.md, the paper's table). Each running feature is the
// discounted integral f_i = sum_k gamma^(t_k) * g_i(s_k, a_k) * dt over the rollout's steps
// k = 1..N (t_k = k * dt); the end features (12, 13, 14) are evaluated once at the last state.
// All g_i are non-negative costs; the planner's reward is R = -theta . f with theta >= 0.
//
//  #  name               g_i
//  0  lon_acceleration   a^2                                         [m^2/s^4]
//  1  lon_jerk           j^2, j = da/dt of the segment               [m^2/s^6]
//  2  lon_velocity       (v - v_ref)^2, v_ref = the route's reference speed: the speed limit,
//                        lowered in curves to sqrt(ref_lat_accel / kappa) and before them at
//                        ref_decel, rising after them at ref_accel
//                        (Route::compute_reference_speed), and capped by what lies ahead
//                        on the route at the step's time: v_ref <= sqrt(v_ahead^2 +
//                        2 follow_decel (s_ahead - s_front)), s_ahead the rear of the nearest
//                        predicted road user or static object whose centre is within the
//                        two half widths of the route centreline (what driving along it
//                        would run into) less follow_gap (v_ahead its speed along the route,
//                        0 for an object), or a stop line whose light is not green less
//                        stop_standoff (v_ahead 0): the speed from which the car could still
//                        stop behind it. Standing in a queue or at a red light costs
//                        nothing; follow_decel 0 turns the cap off.    [m^2/s^2]
//  3  lat_acceleration   (v^2 kappa)^2, kappa = tan(steer) / wheelbase [m^2/s^4]
//  4  lat_jerk           (d/dt v^2 kappa)^2 = (2 v a kappa + v^2 steer_rate / (L cos^2 steer))^2
//  5  centerline         D_center^2, signed lateral offset to the route centreline [m^2]
//  6  direction          1 - cos(yaw - yaw_lane)
//  7  proximity          exp(-c_obj / sigma) for the nearest static object (c = clearance of the
//                        ego's circle), + sum over predicted road users at the same time of
//                        exp(-c_user / sigma), + exp(-c_stop / sigma_stop) for the next stop line
//                        ahead while its light is not green (c_stop: front bumper to line)
//  8  curbs              max(0, curb_margin - c_curb)^2, c_curb = clearance to a road boundary
//  9  lat_overshooting   max(0, -side * d)^2: lateral offset d past the route centreline, away
//                        from the side (side = sign d_0) the policy started on; 0 if |d_0| is
//                        below the deadband
// 10  lane_change_delay  1 while |d| > half the route lane's width (outside the required lane)
// 11  state_class        1 - drivable(x, y): time outside every lane's area
// 12  maneuver_space     (end) max(0, 1 - free / required)^2, free = route distance from the end
//                        state's front to the next static object or predicted road user in the
//                        route lane, required = max(space_min, v_end * headway)
// 13  end_direction      (end) 1 - cos(yaw_end - yaw_lane(end))
// 14  min_progress       (end) max(0, p_min - (s_end - s_0))^2 with p_min = progress_fraction *
//                        v_ref * horizon, capped at the distance to a stop line whose light is
//                        not green at planning time and to a route obstacle (zero when a stop
//                        is required right ahead)
//
// Map lookups use the vehicle centre (rear axle + wheelbase / 2); the features' ego circle has
// radius width / 2 there. A policy is invalid when its footprint touches a curb or a static
// object (its rectangle against the distance maps: the centre's clearance, then two circles
// covering the ends beyond it, footprint.hpp end_circles, then where those touch a finer cover of
// five circles; a start in contact may keep its depth on the way out, not deepen it, and must
// be clear by the last step: features_internal.hpp contact_margins), when its box overlaps a
// road user's predicted box (users behind the ego's rear bumper or already in contact at
// planning time excepted), when its front crosses a stop line while the light is red, when
// |a_lat| exceeds the vehicle's physical limit, or when it leaves the feature-map window.
#pragma once

#include <array>
#include <cstdint>
#include <string>

#include "dse/types.hpp"

namespace dse {

/// The version of the features' definitions, raised whenever what a feature computes changes:
/// a buffer and a model record it, so features of another definition are never mixed with
/// these. 2: lon_velocity's reference capped by what is ahead (follow_decel_mps2). 3: a road
/// user's proximity cut off where its clearance passes 8 proximity sigmas, as a static object's
/// (it was 50 m between centres).
inline constexpr int kFeatureDefinitionVersion = 3;

struct FeatureParams {
  double discount_per_s{0.9};        ///< gamma per second, in (0, 1].
  double proximity_sigma_m{1.0};     ///< Must be positive.
  double stop_sigma_m{3.0};          ///< Must be positive.
  double curb_margin_m{1.0};         ///< Must be >= 0.
  double overshoot_deadband_m{0.2};  ///< Must be >= 0.
  double space_min_m{10.0};          ///< Must be positive.
  double headway_s{2.0};             ///< Must be >= 0.
  double progress_fraction{0.4};     ///< In [0, 1].
  double stop_standoff_m{1.0};       ///< Distance before a stop line a stop aims at; >= 0.
  double max_route_offset_m{15.0};   ///< A state farther from the route is off the map; > 0.
  double ref_lat_accel_mps2{2.0};    ///< Curve speed of the reference: sqrt(this / kappa); > 0.
  double ref_decel_mps2{1.5};        ///< The reference slows before curves at this rate; > 0.
  double ref_accel_mps2{1.0};        ///< ... and speeds up after them at this rate; > 0.
  /// The reference is capped by the speed that stops behind what is ahead at this rate
  /// (lon_velocity above); >= 0, 0: no cap (the route's reference alone).
  double follow_decel_mps2{2.0};
  double follow_gap_m{2.0};  ///< Gap kept behind a road user or object ahead by the cap; >= 0.
  void validate() const;
};

/// A hand-tuned weight vector for the raw (unnormalised) features: the baseline a planning
/// engineer would start from, and the planner's default until a learned reward replaces it.
inline std::array<double, kNumFeatures> default_theta() {
  return {1.0, 0.5, 1.0, 1.0, 0.5, 4.0, 20.0, 5.0, 10.0, 4.0, 2.0, 20.0, 5.0, 10.0, 0.2};
}

/// Why a policy is invalid: a bit mask.
enum InvalidReason : uint8_t {
  kValid = 0,
  kCurbContact = 1,
  kObjectContact = 2,
  kRedLight = 4,
  kLatAccelLimit = 8,
  kOffMap = 16,
  kNotEvaluated = 32,     ///< the deadline came first
  kRoadUserContact = 64,  ///< the ego's box overlaps a road user's predicted box
};

}  // namespace dse
