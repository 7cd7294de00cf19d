#include "dse/planner.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace dse {

namespace {
constexpr int kMaxStops = 4;
constexpr uint8_t kStopRequired = 1;  // light not green
constexpr uint8_t kStopRed = 2;
using Clock = std::chrono::steady_clock;

// -theta . f, summed in feature order (plan and revalue must agree bit for bit).
inline float policy_value(const float* f, const float* theta) {
  float value = 0.0f;
  for (int i = 0; i < kNumFeatures; ++i) value -= theta[i] * f[i];
  return value;
}

double ms_since(Clock::time_point t) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t).count();
}
}  // namespace

const char* to_string(PlanStatus status) {
  switch (status) {
    case PlanStatus::kOk:
      return "ok";
    case PlanStatus::kNoValidPolicy:
      return "no_valid_policy";
    case PlanStatus::kDeadline:
      return "deadline";
    case PlanStatus::kInvalidInput:
      return "invalid_input";
    case PlanStatus::kOffMap:
      return "off_map";
  }
  return "unknown";
}

void FeatureParams::validate() const {
  auto require = [](bool ok, const char* field, const char* rule, double value) {
    if (!ok || !std::isfinite(value)) {
      throw std::invalid_argument(std::string("FeatureParams: ") + field + " must " + rule +
                                  ", got " + format_value(value));
    }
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
}

void PlannerParams::validate() const {
  tree.validate();
  vehicle.validate();
  features.validate();
  maps.validate();
  if (num_threads < 1 || num_threads > 64) {
    throw std::invalid_argument("PlannerParams: num_threads must be in [1, 64], got " +
                                std::to_string(num_threads));
  }
  if (!(deadline_ms >= 0.0) || !std::isfinite(deadline_ms)) {
    throw std::invalid_argument("PlannerParams: deadline_ms must be >= 0 (0 = none), got " +
                                format_value(deadline_ms));
  }
}

// What a node hands to its children: the state and command at the end of its segment and the
// features integrated so far.
struct Planner::Carry {
  double x{0}, y{0}, yaw{0}, v{0}, a{0}, steer{0};
  double cmd_steer{0}, cmd_accel{0};
  float f[kNumFeatures]{};
  float s_front{0};  // route arc length of the front bumper at the last step
  float ch[kNumChannels]{};
  uint8_t invalid{0};
};

// Per-cycle quantities shared by all rollouts; buffers sized once.
struct Planner::Context {
  std::vector<float> weight;        // gamma^(k dt) * dt, k = 0..N
  std::vector<uint8_t> stop_flags;  // (N + 1) x kMaxStops
  std::array<float, kMaxStops> stop_s{};
  int num_stops{0};
  std::vector<float> obstacles;  // route s of obstacle rears at the end of the horizon, sorted
  float s0{0}, s_front0{0}, lat0{0}, side{0}, p_min{0};
  float half_length{0}, radius{0}, center_offset{0};
  float theta[kNumFeatures]{};
  uint64_t cycle_key{0};
  bool has_deadline{false};
  Clock::time_point deadline;
  std::atomic<bool> deadline_hit{false};
};

Planner::Planner(const Scenario& scenario, const PlannerParams& params)
    : scenario_(scenario),
      params_((params.validate(), params)),
      route_(scenario.route()),
      maps_(params.maps),
      tree_(params.tree, params.vehicle),
      predictor_(params.prediction),
      pool_(std::make_unique<ThreadPool>(params.num_threads)),
      ctx_(std::make_unique<Context>()),
      theta_(Eigen::VectorXd::Zero(kNumFeatures)) {
  route_.compute_reference_speed(params_.features.ref_lat_accel_mps2,
                                 params_.features.ref_decel_mps2, params_.features.ref_accel_mps2);
  const int P = tree_.num_policies();
  const int N = tree_.num_steps();
  result_.features.resize(P, kNumFeatures);
  result_.actions.resize(P, kNumActions);
  result_.valid.assign(P, 0);
  result_.invalid_reason.assign(P, 0);
  result_.value.assign(P, 0.0f);
  result_.message.reserve(256);
  level0_.resize(tree_.level_size(0));
  ctx_->weight.resize(N + 1);
  const double dt = params_.tree.dt_s;
  for (int k = 0; k <= N; ++k) {
    ctx_->weight[k] = static_cast<float>(std::pow(params_.features.discount_per_s, k * dt) * dt);
  }
  ctx_->stop_flags.assign(static_cast<size_t>(N + 1) * kMaxStops, 0);
  ctx_->obstacles.reserve(scenario_.road.objects().size() + 64);
  ctx_->half_length = static_cast<float>(0.5 * params_.vehicle.length_m);
  ctx_->radius = static_cast<float>(0.5 * params_.vehicle.width_m);
  ctx_->center_offset = static_cast<float>(params_.vehicle.center_offset_m());
}

Planner::~Planner() = default;

void Planner::reset() {
  s_hint_ = -1.0;
  maps_ = FeatureMaps(params_.maps);
}

bool Planner::check_inputs(const VehicleState& state,
                           const Eigen::Ref<const Eigen::VectorXd>& theta) {
  try {
    validate_state(state, "Planner::plan()");
  } catch (const std::invalid_argument& e) {
    result_.message = e.what();
    return false;
  }
  if (theta.size() != kNumFeatures) {
    result_.message =
        "Planner::plan(): theta must have 15 entries, got " + std::to_string(theta.size());
    return false;
  }
  for (int i = 0; i < kNumFeatures; ++i) {
    if (!std::isfinite(theta[i]) || theta[i] < 0.0) {
      result_.message = "Planner::plan(): theta[" + std::to_string(i) + "] (" + feature_names()[i] +
                        ") must be finite and >= 0, got " + format_value(theta[i]);
      return false;
    }
  }
  return true;
}

const PolicySet& Planner::plan(const VehicleState& state,
                               const Eigen::Ref<const Eigen::VectorXd>& theta, double time_s) {
  const auto start = Clock::now();
  PolicySet& r = result_;
  r.message.clear();
  r.timing = PlanTiming{};
  r.state = state;
  r.time_s = time_s;
  r.map_rebuilt = false;
  r.num_valid = r.num_evaluated = 0;
  r.optimal_index = -1;
  if (!std::isfinite(time_s)) {
    r.status = PlanStatus::kInvalidInput;
    r.message = "Planner::plan(): time_s must be finite, got " + format_value(time_s);
    return r;
  }
  if (!check_inputs(state, theta)) {
    r.status = PlanStatus::kInvalidInput;
    return r;
  }
  theta_ = theta;
  const double c = params_.vehicle.center_offset_m();
  const Point2 centre(state.x + c * std::cos(state.yaw), state.y + c * std::sin(state.yaw));
  FrenetPoint fp = s_hint_ < 0.0
                       ? route_.project(centre)
                       : route_.centerline().project(centre, s_hint_ - 50.0, s_hint_ + 100.0);
  // Far from the hinted part of the route: a jump along it, not necessarily off the map.
  if (s_hint_ >= 0.0 && std::abs(fp.d) > params_.features.max_route_offset_m) {
    fp = route_.project(centre);
  }
  if (std::abs(fp.d) > params_.features.max_route_offset_m) {
    r.status = PlanStatus::kOffMap;
    r.message = "Planner::plan(): state (x=" + format_value(state.x) +
                ", y=" + format_value(state.y) + ") is " + format_value(std::abs(fp.d)) +
                " m from the route, more than max_route_offset_m = " +
                format_value(params_.features.max_route_offset_m);
    s_hint_ = -1.0;
    return r;
  }
  s_hint_ = fp.s;
  if (maps_.needs_rebuild(state.x, state.y, state.yaw, fp.s)) {
    maps_.build(scenario_.road, route_, state.x, state.y, state.yaw, fp.s);
    r.map_rebuilt = true;
    r.timing.map_ms = maps_.build_ms();
  }
  Carry root;
  if (!maps_.sample(centre.x(), centre.y(), root.ch)) {
    r.status = PlanStatus::kOffMap;
    r.message = "Planner::plan(): state (x=" + format_value(state.x) +
                ", y=" + format_value(state.y) + ") is outside the feature map window";
    return r;
  }
  r.route_s_m = root.ch[kChRouteS];
  r.lateral_m = root.ch[kChLateral];
  root.x = state.x;
  root.y = state.y;
  root.yaw = state.yaw;
  root.v = state.v;
  root.a = state.a;
  root.steer = state.steer;
  root.cmd_steer =
      std::clamp(state.steer, -params_.vehicle.max_steer_rad, params_.vehicle.max_steer_rad);
  root.cmd_accel =
      std::clamp(state.a, params_.vehicle.min_accel_mps2, params_.vehicle.max_accel_mps2);
  ctx_->s0 = root.ch[kChRouteS];
  ctx_->s_front0 = ctx_->s0 + ctx_->half_length;
  root.s_front = ctx_->s_front0;
  prepare_context(time_s);

  // Level 0 and the sampling of level 1 are serial (few nodes); the rest runs in parallel units
  // of one level-1 node with its subtree.
  const auto rollout_start = Clock::now();
  tree_.sample_children(0, 0, root.cmd_steer, root.cmd_accel, root.v, ctx_->cycle_key);
  for (int n = 0; n < tree_.level_size(0); ++n) {
    rollout(0, n, root, level0_[n]);
    tree_.sample_children(1, n, level0_[n].cmd_steer, level0_[n].cmd_accel, level0_[n].v,
                          ctx_->cycle_key);
  }
  ctx_->deadline_hit.store(false);
  auto job = [this](int unit, int /*thread*/) { evaluate_unit(unit); };
  pool_->parallel_for(tree_.level_size(1), job);
  r.timing.rollout_ms = ms_since(rollout_start);

  const auto select_start = Clock::now();
  select();
  r.timing.select_ms = ms_since(select_start);
  r.timing.total_ms = ms_since(start);
  return r;
}

void Planner::prepare_context(double time_s) {
  Context& ctx = *ctx_;
  const int N = tree_.num_steps();
  const double dt = params_.tree.dt_s;
  const FeatureParams& fp = params_.features;
  for (int i = 0; i < kNumFeatures; ++i) ctx.theta[i] = static_cast<float>(theta_[i]);
  ctx.cycle_key = static_cast<uint64_t>(std::llround(time_s * 1000.0));
  ctx.has_deadline = params_.deadline_ms > 0.0;
  ctx.deadline =
      Clock::now() + std::chrono::microseconds(static_cast<int64_t>(params_.deadline_ms * 1000.0));
  // The start's lateral side decides what overshooting means.
  ctx.lat0 = static_cast<float>(result_.lateral_m);
  ctx.side = std::abs(ctx.lat0) > fp.overshoot_deadband_m ? (ctx.lat0 > 0 ? 1.0f : -1.0f) : 0.0f;

  // Stop lines ahead within reach, with their light state per step.
  const double reach =
      result_.state.v * params_.tree.horizon_s +
      0.5 * params_.vehicle.max_accel_mps2 * params_.tree.horizon_s * params_.tree.horizon_s + 10.0;
  ctx.num_stops = 0;
  std::fill(ctx.stop_flags.begin(), ctx.stop_flags.end(), 0);
  for (const RouteStopLine& stop : route_.stop_lines()) {
    if (stop.s_m <= ctx.s_front0 - 0.5) continue;  // already passed
    if (stop.s_m > ctx.s0 + reach || ctx.num_stops == kMaxStops) break;
    const int i = ctx.num_stops++;
    ctx.stop_s[i] = static_cast<float>(stop.s_m);
    for (int k = 0; k <= N; ++k) {
      const LightState light = stop.stop_line.state_at(time_s + k * dt);
      uint8_t flags = 0;
      if (light != LightState::kGreen) flags |= kStopRequired;
      if (light == LightState::kRed) flags |= kStopRed;
      ctx.stop_flags[k * kMaxStops + i] = flags;
    }
  }

  // Obstacles in the route lane at the end of the horizon, in route arc length.
  predictor_.predict(scenario_.road_users, time_s, dt, N);
  ctx.obstacles.clear();
  float ch[kNumChannels];
  for (const StaticObject& obj : scenario_.road.objects()) {
    if (!maps_.sample(obj.x, obj.y, ch)) continue;
    if (std::abs(ch[kChLateral]) < ch[kChHalfWidth] + 0.5 * obj.width_m) {
      ctx.obstacles.push_back(ch[kChRouteS] - static_cast<float>(0.5 * obj.length_m));
    }
  }
  for (int u = 0; u < predictor_.num_users(); ++u) {
    const Point2& p = predictor_.position(N, u);
    if (!p.allFinite() || !maps_.sample(p.x(), p.y(), ch)) continue;
    const float r = static_cast<float>(predictor_.radius(u));
    if (std::abs(ch[kChLateral]) < ch[kChHalfWidth] + r) {
      ctx.obstacles.push_back(ch[kChRouteS] - r);
    }
  }
  std::sort(ctx.obstacles.begin(), ctx.obstacles.end());

  // Minimum progress: a fraction of what the speed limit allows, capped where a stop is due.
  float ch0[kNumChannels];
  const double c = params_.vehicle.center_offset_m();
  const VehicleState& s = result_.state;
  maps_.sample(s.x + c * std::cos(s.yaw), s.y + c * std::sin(s.yaw), ch0);
  double p_min = fp.progress_fraction * ch0[kChSpeedLimit] * params_.tree.horizon_s;
  for (int i = 0; i < ctx.num_stops; ++i) {
    if (ctx.stop_flags[i] & kStopRequired) {
      p_min = std::min(p_min, std::max(0.0, ctx.stop_s[i] - ctx.s_front0 - fp.stop_standoff_m));
    }
  }
  for (float obs : ctx.obstacles) {
    if (obs > ctx.s_front0) {
      p_min = std::min(p_min, std::max(0.0, obs - ctx.s_front0 - fp.space_min_m));
      break;
    }
  }
  ctx.p_min = static_cast<float>(p_min);
}

void Planner::rollout(int level, int node, const Carry& from, Carry& to) {
  const Context& ctx = *ctx_;
  const VehicleParams& vp = params_.vehicle;
  const FeatureParams& fp = params_.features;
  const double dt = params_.tree.dt_s;
  const int steps = tree_.segment_steps(level);
  const int k0 = tree_.segment_begin(level);
  const float* ctrl = tree_.controls(level) + 2 * static_cast<size_t>(node);
  const double steer0 = from.cmd_steer, accel0 = from.cmd_accel;
  const double steer1 = ctrl[0], accel1 = ctrl[1];
  const double T = steps * dt;
  const double steer_rate = (steer1 - steer0) / T;
  const double jerk = (accel1 - accel0) / T;
  const double L = vp.wheelbase_m;
  const float inv_sigma = static_cast<float>(1.0 / fp.proximity_sigma_m);
  const float inv_sigma_stop = static_cast<float>(1.0 / fp.stop_sigma_m);
  const float curb_margin = static_cast<float>(fp.curb_margin_m);
  const float max_lat = static_cast<float>(vp.max_lat_accel_mps2);

  to = from;
  to.cmd_steer = steer1;
  to.cmd_accel = accel1;
  float* out = tree_.states(level, node);
  float f[kNumFeatures];
  std::copy(from.f, from.f + kNumFeatures, f);
  uint8_t invalid = from.invalid;
  float s_front_prev = from.s_front;
  double x = from.x, y = from.y, yaw = from.yaw, v = from.v;
  double a = from.a, steer = from.steer;
  for (int j = 0; j < steps; ++j) {
    const int k = k0 + j;
    const double mid = (j + 0.5) / steps, end = (j + 1.0) / steps;
    const double steer_mid = steer0 + (steer1 - steer0) * mid;
    const double accel_mid = accel0 + (accel1 - accel0) * mid;
    const StepResult st = integrate_step(x, y, yaw, v, steer_mid, accel_mid, dt, L);
    x = st.x;
    y = st.y;
    yaw = st.yaw;
    v = st.v;
    a = st.accel;
    steer = steer0 + (steer1 - steer0) * end;
    out[0] = static_cast<float>(x);
    out[1] = static_cast<float>(y);
    out[2] = static_cast<float>(yaw);
    out[3] = static_cast<float>(v);
    out[4] = static_cast<float>(a);
    out[5] = static_cast<float>(steer);
    out += kStateDim;
    if (invalid & kOffMap) continue;  // nothing to look up any more

    double sy, cy;
    ::sincos(yaw, &sy, &cy);
    const double px = x + ctx.center_offset * cy, py = y + ctx.center_offset * sy;
    float* ch = to.ch;
    if (!maps_.sample(px, py, ch)) {
      invalid |= kOffMap;
      continue;
    }
    const float w = ctx.weight[k];
    // Kinematics, with the step's curvature (mid-step steering): d kappa / dt =
    // steer_rate * (1 + tan^2) / L.
    const double kappa = st.kappa;
    const double tan_s = kappa * L;
    const double a_lat = v * v * kappa;
    const double j_lat = 2.0 * v * a * kappa + v * v * steer_rate * (1.0 + tan_s * tan_s) / L;
    // Applied jerk is zero while standing still.
    const double j_lon = (v > 0.0 || a != 0.0) ? jerk : 0.0;
    if (std::abs(a_lat) > max_lat) invalid |= kLatAccelLimit;
    const float dv = static_cast<float>(v) - ch[kChSpeedLimit];
    f[kLonAcceleration] += w * static_cast<float>(a * a);
    f[kLonJerk] += w * static_cast<float>(j_lon * j_lon);
    f[kLonVelocity] += w * dv * dv;
    f[kLatAcceleration] += w * static_cast<float>(a_lat * a_lat);
    f[kLatJerk] += w * static_cast<float>(j_lat * j_lat);
    // Lane geometry.
    const float lat = ch[kChLateral];
    f[kCenterline] += w * lat * lat;
    const float dnorm = std::sqrt(ch[kChDirCos] * ch[kChDirCos] + ch[kChDirSin] * ch[kChDirSin]);
    if (dnorm > 1e-3f) {
      const float cosd = static_cast<float>(cy * ch[kChDirCos] + sy * ch[kChDirSin]) / dnorm;
      f[kDirection] += w * (1.0f - cosd);
    }
    // Proximity: static objects, predicted road users, stop lines that demand a stop.
    float prox = 0.0f;
    const float c_obj = ch[kChObject] - ctx.radius;
    if (c_obj <= 0.0f) invalid |= kObjectContact;
    if (c_obj < 8.0f * fp.proximity_sigma_m) prox += std::exp(-std::max(0.0f, c_obj) * inv_sigma);
    for (int u = 0; u < predictor_.num_users(); ++u) {
      const Point2& q = predictor_.position(k, u);
      const double dx = q.x() - px, dy = q.y() - py;  // NaN where the user has left
      const double d2 = dx * dx + dy * dy;
      if (!(d2 < 2500.0)) continue;
      const float c_user = static_cast<float>(std::sqrt(d2) - predictor_.radius(u)) - ctx.radius;
      prox += std::exp(-std::max(0.0f, c_user) * inv_sigma);
    }
    const float s_front = ch[kChRouteS] + ctx.half_length;
    const bool near_route = std::abs(lat) < 2.0f * ch[kChHalfWidth];
    if (near_route) {
      bool next_counted = false;  // proximity sees only the next stop line ahead
      for (int i = 0; i < ctx.num_stops; ++i) {
        const uint8_t flags = ctx.stop_flags[k * kMaxStops + i];
        const float s_stop = ctx.stop_s[i];
        if (!next_counted && s_front < s_stop) {
          next_counted = true;
          if (flags & kStopRequired) prox += std::exp(-(s_stop - s_front) * inv_sigma_stop);
        }
        if ((flags & kStopRed) && s_front_prev < s_stop && s_front >= s_stop) {
          invalid |= kRedLight;
        }
      }
    }
    s_front_prev = s_front;
    f[kProximity] += w * prox;
    // Curbs.
    const float c_curb = ch[kChCurb] - ctx.radius;
    if (c_curb <= 0.0f) invalid |= kCurbContact;
    const float curb = std::max(0.0f, curb_margin - c_curb);
    f[kCurbs] += w * curb * curb;
    // Overshooting past the centreline, away from the start side.
    const float over = std::max(0.0f, -ctx.side * lat);
    f[kLatOvershooting] += w * over * over;
    f[kLaneChangeDelay] += (std::abs(lat) > ch[kChHalfWidth]) ? w : 0.0f;
    f[kStateClass] += w * (1.0f - std::clamp(ch[kChDrivable], 0.0f, 1.0f));
  }
  // At standstill a braking command only holds the car: the next segment starts from zero
  // acceleration (otherwise "hold, then ramp up from the negative command" is cheaper than
  // starting, and the receding horizon never starts).
  if (v <= 0.0 && to.cmd_accel < 0.0) to.cmd_accel = 0.0;
  to.x = x;
  to.y = y;
  to.yaw = yaw;
  to.v = v;
  to.a = a;
  to.steer = steer;
  to.s_front = s_front_prev;
  to.invalid = invalid;
  std::copy(f, f + kNumFeatures, to.f);
}

void Planner::finish_leaf(int leaf, const Carry& carry) {
  const Context& ctx = *ctx_;
  const FeatureParams& fp = params_.features;
  float f[kNumFeatures];
  std::copy(carry.f, carry.f + kNumFeatures, f);
  const float* ch = carry.ch;
  uint8_t invalid = carry.invalid;
  if (!(invalid & kOffMap)) {
    const float lat = ch[kChLateral];
    const bool near_route = std::abs(lat) < 2.0f * ch[kChHalfWidth];
    float free = std::numeric_limits<float>::infinity();
    for (float obs : ctx.obstacles) {
      if (obs > carry.s_front - ctx.half_length) {
        free = std::max(0.0f, obs - carry.s_front);
        break;
      }
    }
    const float required = static_cast<float>(std::max(fp.space_min_m, carry.v * fp.headway_s));
    const float space = near_route ? std::max(0.0f, 1.0f - free / required) : 0.0f;
    f[kManeuverSpace] = space * space;
    const float dnorm = std::sqrt(ch[kChDirCos] * ch[kChDirCos] + ch[kChDirSin] * ch[kChDirSin]);
    f[kEndDirection] = dnorm > 1e-3f
                           ? 1.0f - static_cast<float>(std::cos(carry.yaw) * ch[kChDirCos] +
                                                       std::sin(carry.yaw) * ch[kChDirSin]) /
                                        dnorm
                           : 0.0f;
    const float progress = (carry.s_front - ctx.half_length) - ctx.s0;
    const float shortfall = std::max(0.0f, ctx.p_min - progress);
    f[kMinProgress] = shortfall * shortfall;
  } else {
    f[kManeuverSpace] = f[kEndDirection] = f[kMinProgress] = 0.0f;
  }
  const float value = policy_value(f, ctx.theta);
  PolicySet& r = result_;
  std::copy(f, f + kNumFeatures, r.features.row(leaf).data());
  tree_.actions(leaf, r.actions.row(leaf).data());
  r.valid[leaf] = invalid == kValid ? 1 : 0;
  r.invalid_reason[leaf] = invalid;
  r.value[leaf] = value;
}

void Planner::evaluate_unit(int unit) {
  const int b2 = tree_.params().branching[2], b3 = tree_.params().branching[3];
  const int first_leaf = unit * b2 * b3;
  if (ctx_->has_deadline && Clock::now() > ctx_->deadline) {
    ctx_->deadline_hit.store(true, std::memory_order_relaxed);
    for (int leaf = first_leaf; leaf < first_leaf + b2 * b3; ++leaf) {
      result_.features.row(leaf).setZero();
      result_.actions.row(leaf).setZero();
      result_.valid[leaf] = 0;
      result_.invalid_reason[leaf] = kNotEvaluated;
      result_.value[leaf] = -std::numeric_limits<float>::infinity();
    }
    return;
  }
  Carry c1, c2, c3;
  rollout(1, unit, level0_[tree_.parent(1, unit)], c1);
  tree_.sample_children(2, unit, c1.cmd_steer, c1.cmd_accel, c1.v, ctx_->cycle_key);
  for (int n2 = unit * b2; n2 < (unit + 1) * b2; ++n2) {
    rollout(2, n2, c1, c2);
    tree_.sample_children(3, n2, c2.cmd_steer, c2.cmd_accel, c2.v, ctx_->cycle_key);
    for (int leaf = n2 * b3; leaf < (n2 + 1) * b3; ++leaf) {
      rollout(3, leaf, c2, c3);
      finish_leaf(leaf, c3);
    }
  }
}

void Planner::select() {
  PolicySet& r = result_;
  const int P = tree_.num_policies();
  int best = -1, fallback = -1;
  float best_value = -std::numeric_limits<float>::infinity();
  float fallback_value = -std::numeric_limits<float>::infinity();
  int valid = 0, evaluated = 0;
  for (int i = 0; i < P; ++i) {
    if (r.invalid_reason[i] & kNotEvaluated) continue;
    ++evaluated;
    if (r.value[i] > fallback_value || fallback < 0) {
      fallback_value = r.value[i];
      fallback = i;
    }
    if (!r.valid[i]) continue;
    ++valid;
    if (r.value[i] > best_value || best < 0) {
      best_value = r.value[i];
      best = i;
    }
  }
  r.num_valid = valid;
  r.num_evaluated = evaluated;
  if (best >= 0) {
    r.optimal_index = best;
    r.status = ctx_->deadline_hit.load() ? PlanStatus::kDeadline : PlanStatus::kOk;
    if (r.status == PlanStatus::kDeadline) {
      r.message = "Planner::plan(): deadline of " + format_value(params_.deadline_ms) +
                  " ms reached after " + std::to_string(evaluated) + " of " + std::to_string(P) +
                  " policies";
    }
  } else if (evaluated == 0 && ctx_->deadline_hit.load()) {
    r.optimal_index = -1;
    r.status = PlanStatus::kDeadline;
    r.message = "Planner::plan(): deadline of " + format_value(params_.deadline_ms) +
                " ms reached before any policy was evaluated; no policy to return";
  } else {
    r.optimal_index = fallback;
    r.status = PlanStatus::kNoValidPolicy;
    r.message = "Planner::plan(): no valid policy among " + std::to_string(evaluated) +
                " evaluated; optimal_index is the highest-valued invalid one";
  }
}

const PolicySet& Planner::revalue(const Eigen::Ref<const Eigen::VectorXd>& theta) {
  PolicySet& r = result_;
  if (r.status == PlanStatus::kInvalidInput || r.status == PlanStatus::kOffMap) return r;
  if (!check_inputs(r.state, theta)) {
    r.status = PlanStatus::kInvalidInput;
    return r;
  }
  theta_ = theta;
  for (int i = 0; i < kNumFeatures; ++i) ctx_->theta[i] = static_cast<float>(theta_[i]);
  for (int i = 0; i < tree_.num_policies(); ++i) {
    if (r.invalid_reason[i] & kNotEvaluated) continue;
    r.value[i] = policy_value(r.features.row(i).data(), ctx_->theta);
  }
  select();
  return r;
}

void Planner::policy_states(const std::vector<int>& indices, float* out) const {
  const int P = tree_.num_policies();
  const size_t rows = static_cast<size_t>(tree_.num_steps() + 1) * kStateDim;
  for (size_t i = 0; i < indices.size(); ++i) {
    if (indices[i] < 0 || indices[i] >= P) {
      throw std::out_of_range("Planner::policy_states(): index " + std::to_string(indices[i]) +
                              " outside [0, " + std::to_string(P) + ")");
    }
    tree_.policy_states(indices[i], result_.state, out + i * rows);
  }
}

}  // namespace dse
