#include "dse/planner.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "dse/check.hpp"
#include "dse/footprint.hpp"
#include "features_internal.hpp"
#include "map_prefetcher.hpp"

namespace dse {

namespace {
using internal::kMaxStops;
using internal::kStopRed;
using internal::kStopRequired;
using Clock = std::chrono::steady_clock;

// A cycle projects the ego onto the route near the last cycle's arc length, from this far behind
// it to this far ahead: wide enough for any motion between two cycles (and a replay's step back),
// narrow enough that a route passing close by itself (a hairpin, a loop) is not mistaken for
// the ego's part of it. A projection farther than max_route_offset_m retries on the whole route.
constexpr double kHintBehindM = 50.0;
constexpr double kHintAheadM = 100.0;
// Stop lines count this far beyond the distance the ego can reach in the horizon (at full
// acceleration): the front bumper is ahead of the centre, and a stop line just out of reach still
// caps min_progress and adds the tail of its proximity.
constexpr double kStopReachMarginM = 10.0;
// A stop line up to this far behind the front bumper is not yet passed: a car that stopped with
// its bumper just over the line keeps its light (and min_progress' cap) instead of being pushed
// through a red light.
constexpr double kPassedStopToleranceM = 0.5;
// Room for this many road users' obstacles beyond the static objects, reserved once, so that a
// cycle with up to that many users does not allocate.
constexpr size_t kReservedUserObstacles = 64;
// The sampling key changes with each millisecond of scenario time (cycles 0.1 s apart differ).
constexpr double kCycleKeyPerS = 1000.0;

// A vehicle that stands with a braking command holds: its acceleration is 0.
inline double held_accel(double a, double v) { return v <= 0.0 && a < 0.0 ? 0.0 : a; }

// The acceleration a policy's state row holds after a step, `end` the fraction of the segment
// done: the command's linear ramp there (the instant's acceleration; the step itself integrates
// the mean over it), and 0 once the vehicle stands with a braking command (it holds, and the
// next segment starts from 0). A cycle that executes the row goes on from this command, as the
// plan does; the mean would restart the ramp half a step back every cycle (a closed loop would
// then change its acceleration at half the rate its plans do) and differs from the steering,
// whose row is also the command at the step's end.
inline double row_accel(double accel0, double accel1, double end, double v) {
  return held_accel(accel0 + (accel1 - accel0) * end, v);
}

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

const char* to_string(RolloutKernel kernel) {
  switch (kernel) {
    case RolloutKernel::kAuto:
      return "auto";
    case RolloutKernel::kScalar:
      return "scalar";
    case RolloutKernel::kSse2:
      return "sse2";
    case RolloutKernel::kAvx2:
      return "avx2";
  }
  return "unknown";
}

bool cpu_supports(RolloutKernel kernel) {
  if (kernel == RolloutKernel::kAvx2) return __builtin_cpu_supports("avx2");
  return kernel == RolloutKernel::kAuto || kernel == RolloutKernel::kScalar ||
         kernel == RolloutKernel::kSse2;
}

void PlannerParams::validate() const {
  tree.validate();
  vehicle.validate();
  features.validate();
  maps.validate();
  require_int(num_threads >= 1 && num_threads <= 64, "PlannerParams", "num_threads",
              "be in [1, 64]", num_threads);
  require(deadline_ms >= 0.0, "PlannerParams", "deadline_ms", "be >= 0 (0 = none)", deadline_ms);
  if (!cpu_supports(rollout)) {
    throw std::invalid_argument(std::string("PlannerParams: rollout must be a kernel this CPU runs "
                                            "(auto, scalar, sse2; avx2 needs AVX2), got ") +
                                to_string(rollout));
  }
}

// What a node hands to its children: the state and command at the end of its segment and the
// features integrated so far.
struct Planner::Carry {
  double x{0}, y{0}, yaw{0}, v{0}, a{0}, steer{0};
  Heading heading;  // cos and sin of yaw, carried by rotation (integrate_step_carried)
  double cmd_steer{0}, cmd_accel{0};
  float f[kNumFeatures]{};
  float s_front{0};  // route arc length of the front bumper at the last step
  float ch[kNumChannels]{};
  uint8_t invalid{0};
};

// Per-cycle quantities shared by all rollouts; buffers sized once.
struct Planner::Context {
  internal::FeatureContext features;  // what the feature formulas read
  float center_offset{0};
  float theta[kNumFeatures]{};
  uint64_t cycle_key{0};
  bool has_deadline{false};
  Clock::time_point deadline;
  std::atomic<bool> deadline_hit{false};
  /// Per level and predicted user (level-major): the centre of the circle around the user's
  /// finite predicted centres over the level's segment steps, and `pad`, that circle's radius
  /// plus the user's reach (FeatureContext::user_reach2); pad < 0: none finite (bound_users).
  struct Extent {
    double x{0}, y{0}, pad{-1};
  };
  std::vector<Extent> user_extents;
  /// near_users' lists: per pool thread and level, room for every predicted user.
  std::vector<int> near;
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
  internal::FeatureContext& fc = ctx_->features;
  fc.configure(params_.features, params_.vehicle, params_.tree.dt_s, N);
  fc.obstacles.reserve(scenario_.road.objects().size() + kReservedUserObstacles);
  fc.user_checked.reserve(kReservedUserObstacles);
  ctx_->center_offset = static_cast<float>(params_.vehicle.center_offset_m());
  kernel_ = params_.rollout;
  if (kernel_ == RolloutKernel::kAuto) {
    kernel_ = cpu_supports(RolloutKernel::kAvx2) ? RolloutKernel::kAvx2 : RolloutKernel::kSse2;
  }
  if (params_.prefetch_maps) {
    plan_states_.assign(static_cast<size_t>(N + 1) * kStateDim, 0.0f);
    prefetch_ = std::make_unique<internal::MapPrefetcher>(scenario_.road, route_, params_.maps);
  }
}

Planner::~Planner() = default;

void Planner::reset() {
  s_hint_ = -1.0;
  if (prefetch_) prefetch_->clear();
  maps_ = FeatureMaps(params_.maps);
}

void Planner::wait_for_prefetch() {
  if (prefetch_) prefetch_->wait_idle();
}

int Planner::prefetched_windows() const { return prefetch_ ? prefetch_->builds() : 0; }

void Planner::request_prefetch(const FrenetPoint& fp) {
  if (!prefetch_) return;
  // The next window is the first placement that differs from the current one along where the
  // ego is going: the chosen policy's path (what the vehicle executes next), then, past its
  // horizon or without a chosen policy, the route ahead at the current lateral offset. A wrong
  // guess costs only the thread's time: the cycle that needs another window builds it itself.
  const FeatureMaps::Placement now = maps_.built_placement();
  const double c = params_.vehicle.center_offset_m();
  const Polyline& line = route_.centerline();
  double s = fp.s;
  if (result_.optimal_index >= 0) {
    tree_.policy_states(result_.optimal_index, result_.state, plan_states_.data());
    for (int k = 1; k <= tree_.num_steps(); ++k) {
      const float* st = plan_states_.data() + static_cast<size_t>(k) * kStateDim;
      const double x = st[0], y = st[1], yaw = st[2];
      if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(yaw)) break;  // never built
      const Point2 centre(x + c * std::cos(yaw), y + c * std::sin(yaw));
      s = line.project(centre, s - 5.0, s + 10.0).s;  // a step moves a few metres at most
      const FeatureMaps::Placement next = maps_.placement(x, y, yaw, s);
      if (next != now) {
        prefetch_->request(next);
        return;
      }
    }
  }
  const double g = params_.maps.recentre_distance_m;
  const double step = std::min(0.5, 0.05 * g);
  const double s_end = std::min(line.length(), s + 3.0 * g);
  for (s += step; s <= s_end; s += step) {
    const double h = line.heading_at(s);
    const double ch = std::cos(h), sh = std::sin(h);
    const Point2 p = line.point_at(s);
    const double x = p.x() - fp.d * sh - c * ch;
    const double y = p.y() + fp.d * ch - c * sh;
    const FeatureMaps::Placement next = maps_.placement(x, y, h, s);
    if (next != now) {
      prefetch_->request(next);
      return;
    }
  }
}

bool Planner::check_inputs(const VehicleState& state,
                           const Eigen::Ref<const Eigen::VectorXd>& theta) {
  try {
    validate_state(state, "Planner::plan()");
  } catch (const std::invalid_argument& e) {
    result_.message = e.what();
    return false;
  }
  std::string why = theta_error(theta);
  if (!why.empty()) {
    result_.message = "Planner::plan(): " + why;
    return false;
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
  r.map_prefetched = false;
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
  FrenetPoint fp = s_hint_ < 0.0 ? route_.project(centre)
                                 : route_.centerline().project(centre, s_hint_ - kHintBehindM,
                                                               s_hint_ + kHintAheadM);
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
    const auto map_start = Clock::now();
    const FeatureMaps::Placement want = maps_.placement(state.x, state.y, state.yaw, fp.s);
    using Take = internal::MapPrefetcher::Take;
    const Take how = prefetch_ ? prefetch_->take(want, &maps_) : Take::kMissed;
    if (how == Take::kMissed) maps_.build(scenario_.road, route_, want);
    r.map_rebuilt = true;
    r.map_prefetched = how != Take::kMissed;
    r.timing.map_ms = ms_since(map_start);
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
  root.heading = Heading::of(state.yaw);
  root.v = state.v;
  root.a = state.a;
  root.steer = state.steer;
  root.cmd_steer =
      std::clamp(state.steer, -params_.vehicle.max_steer_rad, params_.vehicle.max_steer_rad);
  root.cmd_accel =
      std::clamp(state.a, params_.vehicle.min_accel_mps2, params_.vehicle.max_accel_mps2);
  ctx_->features.set_start(root.ch[kChRouteS], root.ch[kChLateral]);
  set_contact_allowance(centre, state.yaw, root.ch);
  root.s_front = ctx_->features.s_front0;
  // min_progress' target reads the reference speed at the root, whose sample succeeded above
  // (there is no second lookup of the same point that could fail).
  prepare_context(time_s, root.ch[kChSpeedLimit]);

  // Level 0 and the sampling of level 1 are serial (few nodes); the rest runs in parallel units
  // of one level-1 node with its subtree.
  const auto rollout_start = Clock::now();
  tree_.sample_children(0, 0, root.cmd_steer, root.cmd_accel, root.v, ctx_->cycle_key);
  for (int n = 0; n < tree_.level_size(0); ++n) {
    int num_near = 0;
    const int* near = near_users(0, n, 1, root, 0, num_near);
    rollout(0, n, root, level0_[n], near, num_near);
    tree_.sample_children(1, n, level0_[n].cmd_steer, level0_[n].cmd_accel, level0_[n].v,
                          ctx_->cycle_key);
  }
  ctx_->deadline_hit.store(false);
  auto job = [this](int unit, int thread) { evaluate_unit(unit, thread); };
  pool_->parallel_for(tree_.level_size(1), job);
  r.timing.rollout_ms = ms_since(rollout_start);

  const auto select_start = Clock::now();
  select();
  r.timing.select_ms = ms_since(select_start);
  request_prefetch(fp);
  r.timing.total_ms = ms_since(start);
  return r;
}

void Planner::prepare_context(double time_s, float speed_limit0) {
  Context& ctx = *ctx_;
  internal::FeatureContext& fc = ctx.features;
  const int N = tree_.num_steps();
  const double dt = params_.tree.dt_s;
  for (int i = 0; i < kNumFeatures; ++i) ctx.theta[i] = static_cast<float>(theta_[i]);
  ctx.cycle_key = static_cast<uint64_t>(std::llround(time_s * kCycleKeyPerS));
  ctx.has_deadline = params_.deadline_ms > 0.0;
  ctx.deadline =
      Clock::now() + std::chrono::microseconds(static_cast<int64_t>(params_.deadline_ms * 1000.0));

  // Stop lines ahead within reach, with their light state per step.
  const double reach =
      result_.state.v * params_.tree.horizon_s +
      0.5 * params_.vehicle.max_accel_mps2 * params_.tree.horizon_s * params_.tree.horizon_s +
      kStopReachMarginM;
  fc.num_stops = 0;
  std::fill(fc.stop_flags.begin(), fc.stop_flags.end(), 0);
  for (const RouteStopLine& stop : route_.stop_lines()) {
    if (stop.s_m <= fc.s_front0 - kPassedStopToleranceM) continue;  // already passed
    if (stop.s_m > fc.s0 + reach || fc.num_stops == kMaxStops) break;
    const int i = fc.num_stops++;
    fc.stop_s[i] = static_cast<float>(stop.s_m);
    for (int k = 0; k <= N; ++k) {
      const LightState light = stop.stop_line.state_at(time_s + k * dt);
      uint8_t flags = 0;
      if (light != LightState::kGreen) flags |= kStopRequired;
      if (light == LightState::kRed) flags |= kStopRed;
      fc.stop_flags[k * kMaxStops + i] = flags;
    }
  }

  // Obstacles in the route lane at the end of the horizon, in route arc length.
  predictor_.predict(scenario_.road_users, time_s, dt, N);
  fc.set_users(&predictor_);
  mark_checked_users();
  bound_users();
  // Static objects, sampled once for both: min_progress's obstacles overlap the route lane;
  // the reference's cap (set_ahead) follows the nearest one ahead that the car driving along
  // the centreline would run into (its centre within the two half widths).
  fc.obstacles.clear();
  float object_ahead = internal::kNothingAheadM;
  float ch[kNumChannels];
  for (const StaticObject& obj : scenario_.road.objects()) {
    if (!maps_.sample(obj.x, obj.y, ch)) continue;
    const float rear = ch[kChRouteS] - static_cast<float>(0.5 * obj.length_m);
    const float lateral = std::abs(ch[kChLateral]);
    if (lateral < ch[kChHalfWidth] + 0.5 * obj.width_m) fc.obstacles.push_back(rear);
    if (lateral < fc.half_width + 0.5 * obj.width_m && ch[kChRouteS] > fc.s_front0) {
      object_ahead = std::min(object_ahead, rear);
    }
  }
  for (int u = 0; u < predictor_.num_users(); ++u) {
    const Point2& p = predictor_.position(N, u);
    if (!p.allFinite() || !maps_.sample(p.x(), p.y(), ch)) continue;
    const float r = static_cast<float>(predictor_.radius(u));
    if (std::abs(ch[kChLateral]) < ch[kChHalfWidth] + r) {
      fc.obstacles.push_back(ch[kChRouteS] - r);
    }
  }
  std::sort(fc.obstacles.begin(), fc.obstacles.end());
  fc.set_min_progress(speed_limit0, params_.tree.horizon_s);
  set_ahead(object_ahead);
}

void Planner::set_ahead(float object_rear) {
  internal::FeatureContext& fc = ctx_->features;
  const int N = tree_.num_steps();
  const double dt = params_.tree.dt_s;
  std::fill(fc.ahead_s.begin(), fc.ahead_s.end(), internal::kNothingAheadM);
  if (!(params_.features.follow_decel_mps2 > 0.0)) {  // no cap: far above any speed limit
    std::fill(fc.ahead_v2.begin(), fc.ahead_v2.end(), internal::kNothingAheadM);
    return;
  }
  std::fill(fc.ahead_v2.begin(), fc.ahead_v2.end(), 0.0f);
  const float gap = static_cast<float>(params_.features.follow_gap_m);
  const float standoff = static_cast<float>(params_.features.stop_standoff_m);
  // What is ahead is what a car driving along the route's centreline would run into: its
  // centre's lateral offset within the two half widths (a car beside the lane, or one across
  // its edge on a narrow lane, is not followed).
  // Standing things: the nearest static object, the first stop line a stop is due at.
  const float objects =
      object_rear < internal::kNothingAheadM ? object_rear - gap : internal::kNothingAheadM;
  float ch[kNumChannels];
  for (int k = 0; k <= N; ++k) {
    float at = objects;
    for (int i = 0; i < fc.num_stops; ++i) {
      if (fc.stop_flags[k * internal::kMaxStops + i] & internal::kStopRequired) {
        at = std::min(at, fc.stop_s[i] - standoff);
        break;
      }
    }
    fc.ahead_s[k] = at;
  }
  // Road users whose centre is ahead of the ego's front bumper now, where they are on the
  // route at each step; the nearest one's rear and speed along the lane.
  for (int u = 0; u < predictor_.num_users(); ++u) {
    const Point2& p0 = predictor_.position(0, u);
    if (!p0.allFinite() || !maps_.sample(p0.x(), p0.y(), ch) || !(ch[kChRouteS] > fc.s_front0)) {
      continue;
    }
    const float half_length = static_cast<float>(predictor_.half_length(u));
    const float half_width = static_cast<float>(predictor_.half_width(u));
    for (int k = 0; k <= N; ++k) {
      const Point2& p = predictor_.position(k, u);
      if (!p.allFinite() || !maps_.sample(p.x(), p.y(), ch)) continue;
      if (!(std::abs(ch[kChLateral]) < fc.half_width + half_width)) continue;
      const float at = ch[kChRouteS] - half_length - gap;
      if (!(at < fc.ahead_s[k])) continue;
      // Its speed along the lane at step k (the predicted step's displacement).
      const int k1 = k < N ? k : k - 1;
      const Point2 step = predictor_.position(k1 + 1, u) - predictor_.position(k1, u);
      const float dnorm = std::hypot(ch[kChDirCos], ch[kChDirSin]);
      const float along =
          step.allFinite() && dnorm > internal::kMinDirectionNorm
              ? static_cast<float>((step.x() * ch[kChDirCos] + step.y() * ch[kChDirSin]) /
                                   (dnorm * dt))
              : 0.0f;
      fc.ahead_s[k] = at;
      fc.ahead_v2[k] = along > 0.0f ? along * along : 0.0f;
    }
  }
}

void Planner::set_contact_allowance(const Point2& centre, double yaw, const float* ch) {
  // A root that already overlaps a curb or object (a recorded start, a map that is off by a
  // little) would make every policy invalid and the car brake for good: its policies may keep
  // that contact on their way out, not deepen it, and must have left it by their last step.
  // The root and its policies are measured on one scale: a root in contact switches the cycle
  // to contact_margins' fixed cover (four more map samples at every step of such a cycle).
  internal::FeatureContext& fc = ctx_->features;
  const double c = std::cos(yaw), s = std::sin(yaw);
  fc.contact_start = false;
  fc.curb_allowance = fc.object_allowance = 0.0f;
  const internal::FootprintMargins fast =
      internal::footprint_margins(fc, maps_, centre.x(), centre.y(), c, s, ch);
  if (fast.off_map || (fast.curb > 0.0f && fast.object > 0.0f)) return;
  fc.contact_start = true;
  const internal::FootprintMargins m =
      internal::footprint_margins(fc, maps_, centre.x(), centre.y(), c, s, ch);
  if (m.off_map) {  // an end circle off the window: the ordinary check (it reports off-map)
    fc.contact_start = false;
    return;
  }
  const float tol = static_cast<float>(params_.maps.resolution_m);
  fc.curb_allowance = m.curb <= 0.0f ? m.curb - tol : 0.0f;
  fc.object_allowance = m.object <= 0.0f ? m.object - tol : 0.0f;
}

void Planner::mark_checked_users() {
  internal::FeatureContext& fc = ctx_->features;
  const VehicleState& s = result_.state;
  const OrientedBox ego = vehicle_box(s, params_.vehicle);
  fc.user_checked.resize(predictor_.num_users());
  for (int u = 0; u < predictor_.num_users(); ++u) {
    const Point2& p = predictor_.position(0, u);
    const Point2& h = predictor_.heading(0, u);
    const OrientedBox other{
        p.x(), p.y(), h.x(), h.y(), predictor_.half_length(u), predictor_.half_width(u)};
    const double ahead = (p.x() - ego.cx) * ego.cos_yaw + (p.y() - ego.cy) * ego.sin_yaw;
    fc.user_checked[u] = ahead >= -ego.half_length && !boxes_overlap(ego, other) ? 1 : 0;
  }
}

void Planner::bound_users() {
  Context& ctx = *ctx_;
  const int users = predictor_.num_users();
  ctx.user_extents.resize(static_cast<size_t>(kNumControlPoints) * users);
  ctx.near.resize(static_cast<size_t>(pool_->num_threads()) * kNumControlPoints * users);
  for (int level = 0; level < kNumControlPoints; ++level) {
    const int k0 = tree_.segment_begin(level), k1 = k0 + tree_.segment_steps(level);
    for (int u = 0; u < users; ++u) {
      double x0 = std::numeric_limits<double>::infinity(), y0 = x0, x1 = -x0, y1 = -x0;
      for (int k = k0; k < k1; ++k) {  // the steps rollout() looks the users up at
        const Point2& p = predictor_.position(k, u);
        if (!p.allFinite()) continue;
        x0 = std::min(x0, p.x());
        x1 = std::max(x1, p.x());
        y0 = std::min(y0, p.y());
        y1 = std::max(y1, p.y());
      }
      Context::Extent& e = ctx.user_extents[static_cast<size_t>(level) * users + u];
      const double reach = std::sqrt(ctx.features.user_reach2[u]);
      e = x0 <= x1 ? Context::Extent{0.5 * (x0 + x1), 0.5 * (y0 + y1),
                                     0.5 * std::hypot(x1 - x0, y1 - y0) + reach}
                   : Context::Extent{};
    }
  }
}

const int* Planner::near_users(int level, int first, int count, const Carry& from, int thread,
                               int& n) {
  // A step's vehicle centre is within R of the segment's first centre c0: the rear axle
  // travels at most T * V (|ds| <= dt * max(|v|, |v'|) per step, step_travel, and a chord is
  // no longer than its arc), and the centre offset turns by at most twice its length. A user
  // whose extent circle (m, r) has |m - c0| >= reach + R + r is farther than its reach at every
  // step of the segment (FeatureContext::user_reach2), so step_proximity would skip it there.
  // 1 m covers rounding.
  if (!params_.cull_users) {
    n = 0;
    return nullptr;  // step_proximity: all of them
  }
  Context& ctx = *ctx_;
  const int users = predictor_.num_users();
  int* out = ctx.near.data() + (static_cast<size_t>(thread) * kNumControlPoints + level) * users;
  const double T = tree_.segment_steps(level) * params_.tree.dt_s;
  const float* ctrl = tree_.controls(level) + 2 * static_cast<size_t>(first);
  double up = std::max(0.0, from.cmd_accel);
  for (int i = 0; i < count; ++i) up = std::max(up, static_cast<double>(ctrl[2 * i + 1]));
  // Speeds are never negative (validate_state, step_travel stops at zero): within the segment
  // the speed stays in [0, v + up * T].
  const double V = from.v + up * T;
  const double offset = std::abs(ctx.center_offset);
  const double travel = T * V + 2.0 * offset + 1.0;
  const double cx = from.x + ctx.center_offset * from.heading.cos;
  const double cy = from.y + ctx.center_offset * from.heading.sin;
  const Context::Extent* e = ctx.user_extents.data() + static_cast<size_t>(level) * users;
  n = 0;
  for (int u = 0; u < users; ++u) {
    if (e[u].pad < 0.0) continue;
    const double lim = travel + e[u].pad;
    const double dx = e[u].x - cx, dy = e[u].y - cy;
    if (dx * dx + dy * dy < lim * lim) out[n++] = u;
  }
  return out;
}

void Planner::rollout(int level, int node, const Carry& from, Carry& to, const int* users,
                      int num_users) {
  const internal::FeatureContext& fc = ctx_->features;
  const double center_offset = ctx_->center_offset;
  const double dt = params_.tree.dt_s;
  const double L = params_.vehicle.wheelbase_m;
  const int steps = tree_.segment_steps(level);
  const int k0 = tree_.segment_begin(level);
  const int last_step = tree_.num_steps();
  const float* ctrl = tree_.controls(level) + 2 * static_cast<size_t>(node);
  const double steer0 = from.cmd_steer, accel0 = from.cmd_accel;
  const double steer1 = ctrl[0], accel1 = ctrl[1];
  const double T = steps * dt;
  const double steer_rate = (steer1 - steer0) / T;
  const double jerk = (accel1 - accel0) / T;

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
  Heading heading = from.heading;
  // tan of the mid-step steering, stepped by the tangent addition formula: the steering is
  // linear in time, so each step adds the same angle (two libm calls per segment, not one per
  // step).
  const double dsteer = (steer1 - steer0) / steps;
  const double tan_dsteer = std::tan(dsteer);
  double tan_mid = std::tan(steer0 + 0.5 * dsteer);
  for (int j = 0; j < steps; ++j) {
    // Step the vehicle.
    const double end = (j + 1.0) / steps;
    const double accel_mid = accel0 + (accel1 - accel0) * ((j + 0.5) / steps);
    const StepResult st = integrate_step_carried(x, y, yaw, heading, v, tan_mid, accel_mid, dt, L);
    tan_mid = (tan_mid + tan_dsteer) / (1.0 - tan_mid * tan_dsteer);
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
    out[4] = static_cast<float>(row_accel(accel0, accel1, end, v));
    out[5] = static_cast<float>(steer);
    out += kStateDim;
    if (invalid & kOffMap) continue;  // nothing to look up any more

    // Look the vehicle centre up in the feature map.
    const double sy = heading.sin, cy = heading.cos;
    const double px = x + center_offset * cy, py = y + center_offset * sy;
    if (!maps_.sample(px, py, to.ch)) {
      invalid |= kOffMap;
      continue;
    }
    // Accumulate the step's features.
    const internal::StepKinematics kin{v, a, st.kappa, steer_rate, jerk, cy, sy, px, py};
    internal::accumulate_step(fc, k0 + j, kin, to.ch, f, invalid, s_front_prev, users, num_users);
    internal::footprint_step(fc, maps_, px, py, cy, sy, to.ch, invalid, k0 + j == last_step);
  }
  // At standstill a braking command only holds the car: the next segment starts from zero
  // acceleration (otherwise "hold, then ramp up from the negative command" is cheaper than
  // starting, and the receding horizon never starts).
  to.cmd_accel = held_accel(to.cmd_accel, v);
  to.x = x;
  to.y = y;
  to.yaw = yaw;
  to.heading = heading;
  to.v = v;
  to.a = a;
  to.steer = steer;
  to.s_front = s_front_prev;
  to.invalid = invalid;
  std::copy(f, f + kNumFeatures, to.f);
}

// The vectorised rollout (PlannerParams::rollout, RolloutKernel): rollout() for up to kRolloutLanes
// siblings at once, each quantity an array over the siblings (lanes), so that the loops over
// lanes compile to vector instructions. The formulas are rollout()'s own functions, run in the
// same order on the same values: integrate_step_carried's parts (step_travel, the half-turn
// series, advance_arc), FeatureMaps::sample, accumulate_local, step_proximity and
// footprint_step. Without FMA contraction (the AVX2 build has no FMA) every lane gives
// rollout()'s numbers bit for bit. Proximity and the footprint check run lane by lane: their
// loops, exps and extra lookups vary by lane. Lanes past `count` repeat the last sibling and
// are dropped.
[[gnu::always_inline]] inline void Planner::rollout_block(int level, int first, int count,
                                                          const Carry& from, Carry* to,
                                                          const int* users, int num_users) {
  constexpr int W = kRolloutLanes;
  const internal::FeatureContext& fc = ctx_->features;
  const double center_offset = ctx_->center_offset;
  const double dt = params_.tree.dt_s;
  const double L = params_.vehicle.wheelbase_m;
  const int steps = tree_.segment_steps(level);
  const int k0 = tree_.segment_begin(level);
  const int last_step = tree_.num_steps();
  const double steer0 = from.cmd_steer, accel0 = from.cmd_accel;
  const double T = steps * dt;

  alignas(64) double steer1[W], accel1[W], steer_rate[W], jerk[W], tan_dsteer[W], tan_mid[W];
  alignas(64) double x[W], y[W], yaw[W], v[W], a[W], steer[W], hc[W], hs[W];
  alignas(64) double ds[W], kappa[W], half[W], sinc[W], cos_h[W], px[W], py[W];
  alignas(64) float f[kNumFeatures * W];
  alignas(64) float ch[kNumChannels * W];  // the lanes' last successful samples, channel-major
  float s_front[W];
  uint8_t invalid[W], live[W];
  float* out[W];
  for (int l = 0; l < W; ++l) {
    const int node = first + std::min(l, count - 1);
    const float* ctrl = tree_.controls(level) + 2 * static_cast<size_t>(node);
    steer1[l] = ctrl[0];
    accel1[l] = ctrl[1];
    steer_rate[l] = (steer1[l] - steer0) / T;
    jerk[l] = (accel1[l] - accel0) / T;
    const double dsteer = (steer1[l] - steer0) / steps;
    tan_dsteer[l] = std::tan(dsteer);
    tan_mid[l] = std::tan(steer0 + 0.5 * dsteer);
    x[l] = from.x;
    y[l] = from.y;
    yaw[l] = from.yaw;
    v[l] = from.v;
    a[l] = from.a;
    steer[l] = from.steer;
    hc[l] = from.heading.cos;
    hs[l] = from.heading.sin;
    for (int i = 0; i < kNumFeatures; ++i) f[i * W + l] = from.f[i];
    for (int c = 0; c < kNumChannels; ++c) ch[c * W + l] = from.ch[c];
    s_front[l] = from.s_front;
    invalid[l] = from.invalid;
    out[l] = tree_.states(level, node);
  }
  for (int j = 0; j < steps; ++j) {
    // Step the vehicles: integrate_step_carried, lane by lane.
    const double mid = (j + 0.5) / steps, end = (j + 1.0) / steps;
    int wide = 0;  // a lane whose half turn is past the series (half_turn's libm branch)
#pragma omp simd reduction(| : wide)
    for (int l = 0; l < W; ++l) {
      const double accel_mid = accel0 + (accel1[l] - accel0) * mid;
      const StepTravel t = step_travel(v[l], accel_mid, dt);
      ds[l] = t.ds;
      v[l] = t.v1;
      a[l] = t.accel;
      kappa[l] = tan_mid[l] / L;
      const double dyaw = t.ds * kappa[l];
      half[l] = 0.5 * dyaw;
      yaw[l] = yaw[l] + dyaw;
      half_turn_series(half[l] * half[l], &sinc[l], &cos_h[l]);
      wide |= !(std::abs(half[l]) <= kHalfTurnSeriesMax);
    }
    if (wide) {
      for (int l = 0; l < W; ++l) half_turn(half[l], &sinc[l], &cos_h[l]);
    }
#pragma omp simd
    for (int l = 0; l < W; ++l) {
      Heading h{hc[l], hs[l]};
      advance_arc(ds[l], half[l], sinc[l], cos_h[l], x[l], y[l], h);
      hc[l] = h.cos;
      hs[l] = h.sin;
      tan_mid[l] = (tan_mid[l] + tan_dsteer[l]) / (1.0 - tan_mid[l] * tan_dsteer[l]);
      steer[l] = steer0 + (steer1[l] - steer0) * end;
      px[l] = x[l] + center_offset * hc[l];
      py[l] = y[l] + center_offset * hs[l];
    }
    // The states, and the lanes' map samples at the vehicle centre (none once off the map).
    for (int l = 0; l < count; ++l) {
      float* o = out[l] + static_cast<size_t>(j) * kStateDim;
      o[0] = static_cast<float>(x[l]);
      o[1] = static_cast<float>(y[l]);
      o[2] = static_cast<float>(yaw[l]);
      o[3] = static_cast<float>(v[l]);
      o[4] = static_cast<float>(row_accel(accel0, accel1[l], end, v[l]));
      o[5] = static_cast<float>(steer[l]);
    }
    for (int l = 0; l < W; ++l) {
      live[l] = 0;
      if (l >= count || (invalid[l] & kOffMap)) continue;  // nothing to look up any more
      // Lane-major first: sample()'s loop over the channels is vectorised, a strided one is not
      // (1.26 against 1.22 x the scalar kernel, median CPU time of 60 alternating cycles).
      float sample[kNumChannels];
      if (maps_.sample(px[l], py[l], sample)) {
        live[l] = 1;
        for (int c = 0; c < kNumChannels; ++c) ch[c * W + l] = sample[c];
      } else {
        invalid[l] |= kOffMap;
      }
    }
    // The step's features: the lane-local ones vectorised, proximity and footprint per lane.
    const int k = k0 + j;
    const float w = fc.weight[k];
#pragma omp simd
    for (int l = 0; l < W; ++l) {
      const internal::StepKinematics kin{v[l],  a[l],  kappa[l], steer_rate[l], jerk[l],
                                         hc[l], hs[l], px[l],    py[l]};
      invalid[l] |= internal::accumulate_local<W>(fc, k, w, kin, ch + l, f + l, live[l] != 0);
    }
    for (int l = 0; l < count; ++l) {
      if (!live[l]) continue;
      const internal::StepKinematics kin{v[l],  a[l],  kappa[l], steer_rate[l], jerk[l],
                                         hc[l], hs[l], px[l],    py[l]};
      f[kProximity * W + l] += w * internal::step_proximity<W>(fc, k, kin, ch + l, invalid[l],
                                                               s_front[l], users, num_users);
      internal::footprint_step<W>(fc, maps_, px[l], py[l], hc[l], hs[l], ch + l, invalid[l],
                                  k == last_step);
    }
  }
  for (int l = 0; l < count; ++l) {
    Carry& c = to[l];
    c = from;
    c.cmd_steer = steer1[l];
    // At standstill a braking command only holds the car (rollout()).
    c.cmd_accel = held_accel(accel1[l], v[l]);
    c.x = x[l];
    c.y = y[l];
    c.yaw = yaw[l];
    c.heading = {hc[l], hs[l]};
    c.v = v[l];
    c.a = a[l];
    c.steer = steer[l];
    c.s_front = s_front[l];
    c.invalid = invalid[l];
    for (int i = 0; i < kNumFeatures; ++i) c.f[i] = f[i * W + l];
    for (int i = 0; i < kNumChannels; ++i) c.ch[i] = ch[i * W + l];
  }
}

// The kernel compiled for each instruction set (the ISA is the caller's: rollout_block and
// what it calls are inlined into each).
void Planner::rollout_block_sse2(int level, int first, int count, const Carry& from, Carry* to,
                                 const int* users, int num_users) {
  rollout_block(level, first, count, from, to, users, num_users);
}

[[gnu::target("avx2")]] void Planner::rollout_block_avx2(int level, int first, int count,
                                                         const Carry& from, Carry* to,
                                                         const int* users, int num_users) {
  rollout_block(level, first, count, from, to, users, num_users);
}

// The tree walk below the serial level 0: rolls out `count` sibling nodes of `level` from `first`
// (one kernel call, or rollout() node by node for the scalar kernel), then, depth first, samples
// each one's children and descends into them block by block, finishing the leaves. Works for any
// number of levels; `carries` holds kRolloutLanes carries per level.
void Planner::descend_block(int level, int first, int count, const Carry& parent, Carry* carries,
                            int thread) {
  Carry* c = carries + static_cast<size_t>(level) * kRolloutLanes;
  int num_near = 0;
  const int* near = near_users(level, first, count, parent, thread, num_near);
  if (kernel_ == RolloutKernel::kAvx2) {
    rollout_block_avx2(level, first, count, parent, c, near, num_near);
  } else if (kernel_ == RolloutKernel::kSse2) {
    rollout_block_sse2(level, first, count, parent, c, near, num_near);
  } else {
    for (int i = 0; i < count; ++i) rollout(level, first + i, parent, c[i], near, num_near);
  }
  for (int i = 0; i < count; ++i) {
    const int node = first + i;
    if (level == kNumControlPoints - 1) {
      finish_leaf(node, c[i]);
      continue;
    }
    tree_.sample_children(level + 1, node, c[i].cmd_steer, c[i].cmd_accel, c[i].v, ctx_->cycle_key);
    const int b = tree_.params().branching[level + 1];
    for (int child = node * b; child < (node + 1) * b; child += kRolloutLanes) {
      descend_block(level + 1, child, std::min(kRolloutLanes, (node + 1) * b - child), c[i],
                    carries, thread);
    }
  }
}

void Planner::finish_leaf(int leaf, const Carry& carry) {
  float f[kNumFeatures];
  std::copy(carry.f, carry.f + kNumFeatures, f);
  const uint8_t invalid = carry.invalid;
  internal::end_features(ctx_->features, carry.ch, carry.v, carry.yaw, carry.s_front,
                         (invalid & kOffMap) != 0, f);
  const float value = policy_value(f, ctx_->theta);
  PolicySet& r = result_;
  std::copy(f, f + kNumFeatures, r.features.row(leaf).data());
  tree_.actions(leaf, r.actions.row(leaf).data());
  r.valid[leaf] = invalid == kValid ? 1 : 0;
  r.invalid_reason[leaf] = invalid;
  r.value[leaf] = value;
}

void Planner::evaluate_unit(int unit, int thread) {
  static_assert(kNumControlPoints >= 2, "the parallel units are level-1 subtrees");
  // A unit is level-1 node `unit` and its subtree: a contiguous block of leaves.
  const int leaves = tree_.num_policies() / tree_.level_size(1);
  const int first_leaf = unit * leaves;
  if (ctx_->has_deadline && Clock::now() > ctx_->deadline) {
    ctx_->deadline_hit.store(true, std::memory_order_relaxed);
    for (int leaf = first_leaf; leaf < first_leaf + leaves; ++leaf) {
      result_.features.row(leaf).setZero();
      result_.actions.row(leaf).setZero();
      result_.valid[leaf] = 0;
      result_.invalid_reason[leaf] = kNotEvaluated;
      result_.value[leaf] = -std::numeric_limits<float>::infinity();
    }
    return;
  }
  std::array<Carry, kNumControlPoints * kRolloutLanes> carries;
  descend_block(1, unit, 1, level0_[tree_.parent(1, unit)], carries.data(), thread);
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
