#include "dse/features.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "dse/check.hpp"
#include "features_internal.hpp"

namespace dse {

void FeatureParams::validate() const {
  auto require = [](bool ok, const char* field, const char* rule, double value) {
    dse::require(ok, "FeatureParams", field, rule, value);
  };
  require(discount_per_s > 0.0 && discount_per_s <= 1.0, "discount_per_s", "be in (0, 1]",
          discount_per_s);
  require(proximity_sigma_m > 0.0, "proximity_sigma_m", "be positive", proximity_sigma_m);
  require(stop_sigma_m > 0.0, "stop_sigma_m", "be positive", stop_sigma_m);
  require(curb_margin_m >= 0.0, "curb_margin_m", "be >= 0", curb_margin_m);
  require(overshoot_deadband_m >= 0.0, "overshoot_deadband_m", "be >= 0", overshoot_deadband_m);
  require(space_min_m > 0.0, "space_min_m", "be positive", space_min_m);
  require(headway_s >= 0.0, "headway_s", "be >= 0", headway_s);
  require(progress_fraction >= 0.0 && progress_fraction <= 1.0, "progress_fraction", "be in [0, 1]",
          progress_fraction);
  require(stop_standoff_m >= 0.0, "stop_standoff_m", "be >= 0", stop_standoff_m);
  require(max_route_offset_m > 0.0, "max_route_offset_m", "be positive", max_route_offset_m);
  require(ref_lat_accel_mps2 > 0.0, "ref_lat_accel_mps2", "be positive", ref_lat_accel_mps2);
  require(ref_decel_mps2 > 0.0, "ref_decel_mps2", "be positive", ref_decel_mps2);
  require(ref_accel_mps2 > 0.0, "ref_accel_mps2", "be positive", ref_accel_mps2);
  require(follow_decel_mps2 >= 0.0, "follow_decel_mps2", "be >= 0", follow_decel_mps2);
  require(follow_gap_m >= 0.0, "follow_gap_m", "be >= 0", follow_gap_m);
}

namespace internal {

void FeatureContext::configure(const FeatureParams& features, const VehicleParams& vehicle,
                               double dt_s, int num_steps) {
  features.validate();
  params = features;
  weight.resize(num_steps + 1);
  for (int k = 0; k <= num_steps; ++k) {
    weight[k] = static_cast<float>(std::pow(params.discount_per_s, k * dt_s) * dt_s);
  }
  stop_flags.assign(static_cast<size_t>(num_steps + 1) * kMaxStops, 0);
  num_stops = 0;
  ahead_s.assign(num_steps + 1, kNothingAheadM);
  ahead_v2.assign(num_steps + 1, 0.0f);
  two_follow_decel = static_cast<float>(2.0 * params.follow_decel_mps2);
  half_length = static_cast<float>(0.5 * vehicle.length_m);
  radius = static_cast<float>(0.5 * vehicle.width_m);
  half_width = 0.5 * vehicle.width_m;
  box_radius = std::hypot(0.5 * vehicle.length_m, half_width);

  wheelbase_m = vehicle.wheelbase_m;
  max_lat_accel = static_cast<float>(vehicle.max_lat_accel_mps2);
  inv_sigma = static_cast<float>(1.0 / params.proximity_sigma_m);
  inv_sigma_stop = static_cast<float>(1.0 / params.stop_sigma_m);
  curb_margin = static_cast<float>(params.curb_margin_m);
  proximity_cutoff_m = kProximityCutoffSigmas * params.proximity_sigma_m;
}

void FeatureContext::set_users(const Predictor* users) {
  users_ = users;
  const int n = users != nullptr ? users->num_users() : 0;
  user_reach2.resize(n);
  for (int u = 0; u < n; ++u) {
    const double cutoff = users->radius(u) + radius + proximity_cutoff_m;
    const double contact = box_radius + users->box_radius(u);
    const double reach = std::max(cutoff, contact);
    user_reach2[u] = reach * reach;
  }
}

void FeatureContext::set_start(float route_s, float lateral) {
  s0 = route_s;
  s_front0 = s0 + half_length;
  // The start's lateral side decides what overshooting means.
  side = std::abs(lateral) > params.overshoot_deadband_m ? (lateral > 0 ? 1.0f : -1.0f) : 0.0f;
}

void FeatureContext::set_min_progress(float speed_limit_mps, double horizon_s) {
  // A fraction of what the speed limit allows, capped where a stop is due.
  double target = params.progress_fraction * speed_limit_mps * horizon_s;
  for (int i = 0; i < num_stops; ++i) {
    if (stop_flags[i] & kStopRequired) {
      target = std::min(target, std::max(0.0, stop_s[i] - s_front0 - params.stop_standoff_m));
    }
  }
  for (float obs : obstacles) {
    if (obs > s_front0) {
      target = std::min(target, std::max(0.0, obs - s_front0 - params.space_min_m));
      break;
    }
  }
  p_min = static_cast<float>(target);
}

void end_features(const FeatureContext& ctx, const float* ch, double v_end, double yaw_end,
                  float s_front_end, bool off_map, float* f) {
  if (off_map) {
    f[kManeuverSpace] = f[kEndDirection] = f[kMinProgress] = 0.0f;
    return;
  }
  const FeatureParams& fp = ctx.params;
  const float lat = ch[kChLateral];
  const bool near_route = std::abs(lat) < kNearRouteHalfWidths * ch[kChHalfWidth];
  // Free space: to the first obstacle whose rear is ahead of the end state's centre.
  float free = std::numeric_limits<float>::infinity();
  for (float obs : ctx.obstacles) {
    if (obs > s_front_end - ctx.half_length) {
      free = std::max(0.0f, obs - s_front_end);
      break;
    }
  }
  const float required = static_cast<float>(std::max(fp.space_min_m, v_end * fp.headway_s));
  const float space = near_route ? std::max(0.0f, 1.0f - free / required) : 0.0f;
  f[kManeuverSpace] = space * space;
  const float dnorm = std::sqrt(ch[kChDirCos] * ch[kChDirCos] + ch[kChDirSin] * ch[kChDirSin]);
  f[kEndDirection] = dnorm > kMinDirectionNorm
                         ? 1.0f - static_cast<float>(std::cos(yaw_end) * ch[kChDirCos] +
                                                     std::sin(yaw_end) * ch[kChDirSin]) /
                                      dnorm
                         : 0.0f;
  const float progress = (s_front_end - ctx.half_length) - ctx.s0;
  const float shortfall = std::max(0.0f, ctx.p_min - progress);
  f[kMinProgress] = shortfall * shortfall;
}

}  // namespace internal
}  // namespace dse
