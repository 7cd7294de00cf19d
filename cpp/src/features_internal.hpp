// The feature formulas of features.hpp as one unit (Drake's rrt_internal.h pattern): the
// per-cycle context they read, the per-step accumulation of the running features 0-11 (inline:
// the planner's hot loop runs it once per step of every tree node) and the end features 12-14
// (features.cpp). The Planner only steps the vehicle, looks the step up in the feature map and
// calls these; tests/cpp/features_unit_test.cpp checks each formula from hand-made map samples.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

#include "dse/feature_maps.hpp"
#include "dse/features.hpp"
#include "dse/footprint.hpp"
#include "dse/predictor.hpp"
#include "dse/types.hpp"
#include "dse/vehicle_model.hpp"

namespace dse::internal {

/// Stop lines a cycle tracks ahead of the ego (the nearest within reach): a fixed count keeps
/// their per-step light flags one flat array, sized once.
inline constexpr int kMaxStops = 4;
/// Bits of FeatureContext::stop_flags.
inline constexpr uint8_t kStopRequired = 1;  ///< the light is not green: a stop is due
inline constexpr uint8_t kStopRed = 2;       ///< the light is red: crossing is invalid

/// A static object or a road user adds to proximity only while its clearance is below this
/// many proximity_sigma_m: beyond it exp(-c / sigma) < e^-8 ~ 3e-4, and skipping the exp (and,
/// for a road user, the square root) there is most of what the feature costs: in open road for
/// objects, among recorded traffic for road users (feature definition 3; before it a road user
/// counted out to 50 m between centres, and its terms were two thirds of a cycle on NGSIM).
inline constexpr double kProximityCutoffSigmas = 8.0;
/// Stop lines and route obstacles concern a state within this many route-lane half widths of
/// the centreline (the route lane and the near half of a neighbour): a car in the next lane over
/// neither stops at the route's line nor waits behind the route's obstacle.
inline constexpr float kNearRouteHalfWidths = 2.0f;
/// Norm below which the sampled lane direction (cos, sin) means "no lane heading here": bilinear
/// interpolation across opposite headings or past the rasterised route shrinks it towards 0,
/// and the direction features skip the step instead of dividing by it.
inline constexpr float kMinDirectionNorm = 1e-3f;
/// FeatureContext::ahead_s where nothing is ahead: the cap on the reference speed is far above
/// any speed limit there.
inline constexpr float kNothingAheadM = 1.0e6f;

/// Per-cycle inputs of the feature formulas, shared read-only by every rollout of a cycle. The
/// planner sizes it once (configure) and fills the cycle's parts (stop lines, obstacles, start)
/// before the rollouts; a test fills it by hand.
struct FeatureContext {
  FeatureParams params;
  // From the parameters (configure).
  std::vector<float> weight;  ///< (N + 1) gamma^(k dt) * dt: the weight of step k
  float radius{0};            ///< ego circle radius (half the width), m
  float half_length{0};       ///< vehicle centre to front bumper, m
  double half_width{0};       ///< of the ego's box, m
  double box_radius{0};       ///< half the ego box's diagonal, m
  double wheelbase_m{0};
  float max_lat_accel{0};  ///< |a_lat| above this is invalid, m/s^2
  float inv_sigma{0}, inv_sigma_stop{0}, curb_margin{0};
  double proximity_cutoff_m{0};  ///< kProximityCutoffSigmas * proximity_sigma_m
  // The cycle's stop lines ahead (ascending route s) and their light per step.
  std::array<float, kMaxStops> stop_s{};
  int num_stops{0};
  std::vector<uint8_t> stop_flags;  ///< (N + 1) x kMaxStops kStopRequired / kStopRed bits
  /// Route s of obstacle rears (static objects and road users at the end of the horizon in the
  /// route lane), ascending.
  std::vector<float> obstacles;
  /// Per step k: where the reference speed's cap must stop the front bumper (route s of the
  /// nearest road user's or object's rear less follow_gap, or of a stop line whose light is
  /// not green less stop_standoff; kNothingAheadM for none) and the square of that thing's
  /// speed along the route (0 for objects and stop lines). Set by the planner each cycle.
  std::vector<float> ahead_s, ahead_v2;
  float two_follow_decel{0};  ///< 2 * follow_decel_mps2 (0: no cap)
  /// Per predicted user: the squared distance between centres below which step_proximity looks
  /// at it, the larger of its proximity cutoff (clearance proximity_cutoff_m) and its contact
  /// reach (the two boxes' half diagonals). set_users.
  std::vector<double> user_reach2;
  /// The footprint margin at or below which a step is in contact with a curb / an object:
  /// 0 (touching), or for a root already overlapping one, its margin less one raster cell (a
  /// policy may leave the contact or keep it, not deepen it; the same contact reads up to a
  /// cell differently as the box moves along it).
  float curb_allowance{0.0f};
  float object_allowance{0.0f};
  /// The root overlaps a curb or an object: this cycle measures every step's depth, the root's
  /// included, with the fixed cover of contact_margins (one scale for the root and its policies),
  /// and a policy must have left the contact by its last step (footprint_step).
  bool contact_start{false};
  /// Per predicted user: 1 when a policy overlapping its predicted box is invalid; 0 for a user
  /// behind the ego's rear bumper at planning time (the follower's to avoid) or already in
  /// contact then (unavoidable). Users past its size are not checked.
  std::vector<uint8_t> user_checked;
  // The start of the cycle.
  float s0{0};        ///< route s of the root's vehicle centre
  float s_front0{0};  ///< ... of its front bumper
  float side{0};      ///< sign of the root's lateral offset, 0 inside the overshoot deadband
  float p_min{0};     ///< minimum progress over the horizon (min_progress), m

  /// Sizes the buffers for `num_steps` steps of `dt_s` and derives the per-step constants.
  /// Throws std::invalid_argument for invalid params (FeatureParams::validate).
  void configure(const FeatureParams& features, const VehicleParams& vehicle, double dt_s,
                 int num_steps);
  /// The cycle's predicted road users (null: none): sets users() and user_reach2, which only
  /// change together.
  void set_users(const Predictor* users);
  /// The cycle's road users (null: none).
  const Predictor* users() const { return users_; }
  /// The root: its vehicle centre's route s and lateral offset (sets s0, s_front0, side).
  void set_start(float route_s, float lateral);
  /// min_progress's target p_min = progress_fraction * v_ref * horizon, capped at the stop lines
  /// whose light is not green at step 0 (stop_standoff_m before them) and at the first obstacle
  /// ahead (space_min_m before it). Needs the stop lines, obstacles and start set.
  void set_min_progress(float speed_limit_mps, double horizon_s);

 private:
  const Predictor* users_{nullptr};
};

/// What the features read of one step's vehicle state: the state after the step, the step's
/// curvature and the segment's control rates.
struct StepKinematics {
  double v;           ///< speed after the step, m/s
  double a;           ///< applied acceleration, m/s^2
  double kappa;       ///< curvature of the step (mid-step steering), 1/m
  double steer_rate;  ///< of the segment, rad/s
  double jerk;        ///< commanded jerk of the segment, m/s^3
  double cos_yaw, sin_yaw;
  double px, py;  ///< vehicle centre (where `ch` was sampled), m
};

/// The running features of step k (k >= 1) that read only the step and its map sample: 0-5
/// (kinematics, centreline, direction) and 7-11 (curbs, overshoot, lane change, state class),
/// each times `w` added to f[i * Stride]; returns the step's kLatAccelLimit bit (or 0). A lane
/// that is not `live` (off the map) adds nothing: selects, not branches.
/// Arithmetic without calls or loops, so that the vectorised rollout runs it across sibling
/// policies (`Stride` lanes apart in `ch` and `f`); the scalar rollout uses Stride 1.
template <int Stride>
[[gnu::always_inline]] inline uint8_t accumulate_local(const FeatureContext& ctx, int k, float w,
                                                       const StepKinematics& st, const float* ch,
                                                       float* f, bool live = true) {
  const double v = st.v, a = st.a, kappa = st.kappa, L = ctx.wheelbase_m;
  // Kinematics: d kappa / dt = steer_rate * (1 + tan^2) / L.
  const double tan_s = kappa * L;
  const double a_lat = v * v * kappa;
  const double j_lat = 2.0 * v * a * kappa + v * v * st.steer_rate * (1.0 + tan_s * tan_s) / L;
  // Applied jerk is zero while standing still.
  const double j_lon = (v > 0.0 || a != 0.0) ? st.jerk : 0.0;
  // The reference: the route's, capped by the speed that still stops behind what is ahead.
  const float to_ahead = ctx.ahead_s[k] - (ch[kChRouteS * Stride] + ctx.half_length);
  const float v_cap = std::sqrt(std::max(0.0f, ctx.ahead_v2[k] + ctx.two_follow_decel * to_ahead));
  const float dv = static_cast<float>(v) - std::min(ch[kChSpeedLimit * Stride], v_cap);
  f[kLonAcceleration * Stride] += live ? w * static_cast<float>(a * a) : 0.0f;
  f[kLonJerk * Stride] += live ? w * static_cast<float>(j_lon * j_lon) : 0.0f;
  f[kLonVelocity * Stride] += live ? w * dv * dv : 0.0f;
  f[kLatAcceleration * Stride] += live ? w * static_cast<float>(a_lat * a_lat) : 0.0f;
  f[kLatJerk * Stride] += live ? w * static_cast<float>(j_lat * j_lat) : 0.0f;
  // Lane geometry.
  const float lat = ch[kChLateral * Stride];
  f[kCenterline * Stride] += live ? w * lat * lat : 0.0f;
  const float dir_cos = ch[kChDirCos * Stride], dir_sin = ch[kChDirSin * Stride];
  const float dnorm = std::sqrt(dir_cos * dir_cos + dir_sin * dir_sin);
  const bool has_direction = dnorm > kMinDirectionNorm;
  const float cosd = static_cast<float>(st.cos_yaw * dir_cos + st.sin_yaw * dir_sin) /
                     (has_direction ? dnorm : 1.0f);
  f[kDirection * Stride] += live && has_direction ? w * (1.0f - cosd) : 0.0f;
  // Curbs.
  const float c_curb = ch[kChCurb * Stride] - ctx.radius;
  const float curb = std::max(0.0f, ctx.curb_margin - c_curb);
  f[kCurbs * Stride] += live ? w * curb * curb : 0.0f;
  // Overshooting past the centreline, away from the start side.
  const float over = std::max(0.0f, -ctx.side * lat);
  f[kLatOvershooting * Stride] += live ? w * over * over : 0.0f;
  const float half_width = ch[kChHalfWidth * Stride];
  f[kLaneChangeDelay * Stride] += live && std::abs(lat) > half_width ? w : 0.0f;
  f[kStateClass * Stride] +=
      live ? w * (1.0f - std::clamp(ch[kChDrivable * Stride], 0.0f, 1.0f)) : 0.0f;
  return live && std::abs(a_lat) > ctx.max_lat_accel ? kLatAccelLimit : 0;
}

/// The proximity of step k (k >= 1), feature 6 before its weight: static objects, predicted
/// road users, the next stop line that demands a stop. Adds the step's kRoadUserContact and
/// kRedLight bits to `invalid`. `ch`: the feature-map sample at the vehicle centre (kNumChannels,
/// MapChannel order). `s_front_prev`: the front bumper's route s after the previous step,
/// updated to this step's (a red stop line is crossed between two steps). `Stride`: channel c
/// is ch[c * Stride] (the vectorised rollout's channel-major lanes). `users`: the predicted
/// users to look at, ascending indices, `num_users` of them (the planner's per-segment list of
/// those that can come within their user_reach2, Planner::near_users); null: all of them. A
/// user left out adds nothing here that it would have added in the list.
template <int Stride = 1>
[[gnu::always_inline]] inline float step_proximity(const FeatureContext& ctx, int k,
                                                   const StepKinematics& st, const float* ch,
                                                   uint8_t& invalid, float& s_front_prev,
                                                   const int* users = nullptr, int num_users = 0) {
  float prox = 0.0f;
  const float c_obj = ch[kChObject * Stride] - ctx.radius;
  if (c_obj < ctx.proximity_cutoff_m) prox += std::exp(-std::max(0.0f, c_obj) * ctx.inv_sigma);
  if (ctx.users() != nullptr) {
    const Predictor& pred = *ctx.users();
    const int n = users != nullptr ? num_users : pred.num_users();
    for (int i = 0; i < n; ++i) {
      const int u = users != nullptr ? users[i] : i;
      const Point2& q = pred.position(k, u);
      const double dx = q.x() - st.px, dy = q.y() - st.py;  // NaN where the user has left
      const double d2 = dx * dx + dy * dy;
      if (!(d2 < ctx.user_reach2[u])) continue;
      const float c_user = static_cast<float>(std::sqrt(d2) - pred.radius(u)) - ctx.radius;
      prox += std::exp(-std::max(0.0f, c_user) * ctx.inv_sigma);
      // Contact: the ego's box against the user's predicted box (near ones only).
      if (static_cast<size_t>(u) < ctx.user_checked.size() && ctx.user_checked[u]) {
        const double reach = ctx.box_radius + pred.box_radius(u);
        if (d2 <= reach * reach) {
          const Point2& h = pred.heading(k, u);
          const OrientedBox ego{st.px,      st.py,           st.cos_yaw,
                                st.sin_yaw, ctx.half_length, ctx.half_width};
          const OrientedBox other{
              q.x(), q.y(), h.x(), h.y(), pred.half_length(u), pred.half_width(u)};
          if (boxes_overlap(ego, other)) invalid |= kRoadUserContact;
        }
      }
    }
  }
  const float lat = ch[kChLateral * Stride];
  const float s_front = ch[kChRouteS * Stride] + ctx.half_length;
  const bool near_route = std::abs(lat) < kNearRouteHalfWidths * ch[kChHalfWidth * Stride];
  if (near_route) {
    bool next_counted = false;  // proximity sees only the next stop line ahead
    for (int i = 0; i < ctx.num_stops; ++i) {
      const uint8_t flags = ctx.stop_flags[k * kMaxStops + i];
      const float s_stop = ctx.stop_s[i];
      if (!next_counted && s_front < s_stop) {
        next_counted = true;
        if (flags & kStopRequired) prox += std::exp(-(s_stop - s_front) * ctx.inv_sigma_stop);
      }
      if ((flags & kStopRed) && s_front_prev < s_stop && s_front >= s_stop) {
        invalid |= kRedLight;
      }
    }
  }
  s_front_prev = s_front;
  return prox;
}

/// Adds step k's (k >= 1) running features 0-11, times weight[k], to `f` (15) and its
/// InvalidReason bits to `invalid` (accumulate_local, then step_proximity). Always inlined:
/// GCC's heuristics keep it out of line at -O3 (it is large), and a call per step with f,
/// invalid and s_front_prev through memory is measurable in the rollout loop.
[[gnu::always_inline]] inline void accumulate_step(const FeatureContext& ctx, int k,
                                                   const StepKinematics& st, const float* ch,
                                                   float* f, uint8_t& invalid, float& s_front_prev,
                                                   const int* users = nullptr, int num_users = 0) {
  const float w = ctx.weight[k];
  invalid |= accumulate_local<1>(ctx, k, w, st, ch, f);
  f[kProximity] += w * step_proximity(ctx, k, st, ch, invalid, s_front_prev, users, num_users);
}

/// How deep the ego's box (centre (px, py), heading (cos_yaw, sin_yaw)) overlaps curbs and
/// static objects at a step, from the distance maps (end_circles): negative is an overlap of
/// about that depth, positive a clearance (a lower bound). The centre's sample `ch` decides most
/// steps; a box near a curb or object looks up the two end circles.
struct FootprintMargins {
  float curb{0.0f}, object{0.0f};
  bool off_map{false};  ///< an end circle is outside the window
};

/// Circles of contact_margins' cover (odd: the middle one is at the centre, its sample `ch`).
inline constexpr int kContactCircles = 5;

/// How deep a box overlaps curbs and objects, measured by a fixed cover: kContactCircles circles
/// along the heading, one per equal piece of the box, each of radius hypot(piece / 2,
/// half_width) (0.1 m over the sides of a 4.5 x 1.8 m car, 0.56 m past its ends). For a root in
/// contact and its policies (FeatureContext::contact_start). footprint_margins' cover changes with
/// the centre's clearance and stops at the centre once the centre's circle touches: a root whose
/// centre circle just touched read 0.02 m deep, its policies' next steps, their centres clear,
/// read their front circles over the same curb (0.3 m), every policy "deepened" the contact and
/// the car braked for good.
template <int Stride = 1>
[[gnu::always_inline]] inline FootprintMargins contact_margins(const FeatureContext& ctx,
                                                               const FeatureMaps& maps, double px,
                                                               double py, double cos_yaw,
                                                               double sin_yaw, const float* ch) {
  const double hl = ctx.half_length, hw = ctx.half_width;
  const double piece = 2.0 * hl / kContactCircles;
  const float radius = static_cast<float>(std::sqrt(0.25 * piece * piece + hw * hw));
  FootprintMargins m;
  m.curb = ch[kChCurb * Stride] - radius;
  m.object = ch[kChObject * Stride] - radius;
  for (int i = 0; i < kContactCircles; ++i) {
    if (2 * i + 1 == kContactCircles) continue;  // the centre: `ch`
    const double off = -hl + (i + 0.5) * piece;
    float c_curb = 0.0f, c_object = 0.0f;
    if (!maps.sample_clearance(px + off * cos_yaw, py + off * sin_yaw, &c_curb, &c_object)) {
      m.off_map = true;
      return m;
    }
    m.curb = std::min(m.curb, c_curb - radius);
    m.object = std::min(m.object, c_object - radius);
  }
  return m;
}

template <int Stride = 1>
[[gnu::always_inline]] inline FootprintMargins footprint_margins(const FeatureContext& ctx,
                                                                 const FeatureMaps& maps, double px,
                                                                 double py, double cos_yaw,
                                                                 double sin_yaw, const float* ch) {
  if (ctx.contact_start) return contact_margins<Stride>(ctx, maps, px, py, cos_yaw, sin_yaw, ch);
  const double hl = ctx.half_length, hw = ctx.half_width;
  const float hwf = static_cast<float>(hw);
  FootprintMargins m;
  m.curb = ch[kChCurb * Stride] - hwf;  // <= 0: the centre's inscribed circle touches
  m.object = ch[kChObject * Stride] - hwf;
  const EndCircles curb = end_circles(ch[kChCurb * Stride], hl, hw);
  const EndCircles object = end_circles(ch[kChObject * Stride], hl, hw);
  const bool check_curb = !curb.contact && !curb.clear;
  const bool check_object = !object.contact && !object.clear;
  if (!check_curb && !check_object) return m;
  for (const double sign : {1.0, -1.0}) {
    float c_curb = 0.0f, c_object = 0.0f;
    const double oc = sign * curb.offset, oo = sign * object.offset;
    if (check_curb) {
      if (!maps.sample_clearance(px + oc * cos_yaw, py + oc * sin_yaw, &c_curb, &c_object)) {
        m.off_map = true;
        return m;
      }
      m.curb = std::min(m.curb, c_curb - static_cast<float>(curb.radius));
    }
    if (check_object) {
      // The same point when both need it (the common offset case costs one lookup).
      if (!(check_curb && oo == oc) &&
          !maps.sample_clearance(px + oo * cos_yaw, py + oo * sin_yaw, &c_curb, &c_object)) {
        m.off_map = true;
        return m;
      }
      m.object = std::min(m.object, c_object - static_cast<float>(object.radius));
    }
  }
  // The end circles over-cover the box's sides (by radius - half_width, up to 0.54 m); where
  // they report contact, contact_margins' cover (0.1 m over the sides, exact at the corners) may
  // clear it. Both margins bound the box's clearance from below: the larger holds. A car passing
  // a curb's corner 0.3 m off its side read as touching it, so every policy through a tight
  // NGSIM intersection was invalid and the car stopped in front of it.
  if ((check_curb && m.curb <= 0.0f) || (check_object && m.object <= 0.0f)) {
    const FootprintMargins cover = contact_margins<Stride>(ctx, maps, px, py, cos_yaw, sin_yaw, ch);
    if (!cover.off_map) {
      if (check_curb) m.curb = std::max(m.curb, cover.curb);
      if (check_object) m.object = std::max(m.object, cover.object);
    }
  }
  return m;
}

/// The contact check of the ego's box at a step (footprint_margins): kCurbContact /
/// kObjectContact when the box overlaps deeper than the cycle allows (touching, or, for a root
/// already in contact, deeper than the root; at the `last` step of such a cycle, touching: a
/// policy may keep the contact on its way out of it, not drive along it), kOffMap when an end
/// circle is outside the window.
template <int Stride = 1>
[[gnu::always_inline]] inline void footprint_step(const FeatureContext& ctx,
                                                  const FeatureMaps& maps, double px, double py,
                                                  double cos_yaw, double sin_yaw, const float* ch,
                                                  uint8_t& invalid, bool last = false) {
  const FootprintMargins m = footprint_margins<Stride>(ctx, maps, px, py, cos_yaw, sin_yaw, ch);
  if (m.off_map) {
    invalid |= kOffMap;
    return;
  }
  if (last && ctx.contact_start) {
    if (!(m.curb > 0.0f)) invalid |= kCurbContact;
    if (!(m.object > 0.0f)) invalid |= kObjectContact;
  }
  if (m.curb <= ctx.curb_allowance) invalid |= kCurbContact;
  if (m.object <= ctx.object_allowance) invalid |= kObjectContact;
}

/// Sets the end features 12-14 of `f` from the last state: `ch` its map sample, `v_end` its
/// speed, `yaw_end` its heading, `s_front_end` its front bumper's route s. All three are 0 when
/// the rollout left the map (`off_map`: there is no end sample).
void end_features(const FeatureContext& ctx, const float* ch, double v_end, double yaw_end,
                  float s_front_end, bool off_map, float* f);

}  // namespace dse::internal
