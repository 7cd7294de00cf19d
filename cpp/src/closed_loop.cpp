#include "dse/closed_loop.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "dse/check.hpp"

namespace dse {

void ClosedLoopParams::validate(double dt_s) const {
  constexpr const char* kWhere = "ClosedLoopParams";
  require_int(cycles >= 1, kWhere, "cycles", "be >= 1", cycles);
  const double steps = cycle_s / dt_s;
  require(cycle_s > 0.0 && std::abs(steps - std::round(steps)) <= 1e-6, kWhere, "cycle_s",
          "be a positive multiple of dt_s = " + format_value(dt_s), cycle_s);
  require(true, kWhere, "start_time_s", "be finite", start_time_s);
  situation.validate();
}

std::vector<CycleRecord> drive_closed_loop(
    Planner& planner, const VehicleState& start, const Eigen::Ref<const Eigen::VectorXd>& theta,
    const ClosedLoopParams& params, const std::function<void(const CycleRecord&)>& on_cycle) {
  OnlineReward reward(std::make_unique<LinearReward>(theta), theta);
  return drive_closed_loop(planner, start, reward, params, on_cycle);
}

namespace {

// Route arc length of `state` near the previous one (a local projection, no global search).
double route_position(const Route& route, const VehicleState& state, double s_prev) {
  if (!std::isfinite(state.x) || !std::isfinite(state.y)) return s_prev;
  const Point2 p{state.x, state.y};
  return s_prev < 0.0 ? route.project(p).s
                      : route.centerline().project(p, s_prev - 5.0, s_prev + 30.0).s;
}

}  // namespace

std::vector<CycleRecord> drive_closed_loop(
    Planner& planner, const VehicleState& start, OnlineReward& reward,
    const ClosedLoopParams& params, const std::function<void(const CycleRecord&)>& on_cycle) {
  const double dt = planner.params().tree.dt_s;
  params.validate(dt);
  const int exec_steps = static_cast<int>(std::lround(params.cycle_s / dt));
  if (exec_steps > planner.num_steps()) {
    throw std::invalid_argument("drive_closed_loop(): cycle_s must not exceed the horizon");
  }
  reward.model().check_planner(planner.num_policies());
  const VehicleParams& vp = planner.params().vehicle;
  const std::vector<Segment>& segments = planner.scenario().segments;
  std::vector<CycleRecord> log;
  log.reserve(params.cycles);
  std::vector<float> states(static_cast<size_t>(planner.num_steps() + 1) * kStateDim);
  VehicleState state = start;
  double s_now = route_position(planner.route(), state, -1.0);
  // The label of a cycle reads the map, the other road users now and the ego's past only.
  const SituationRule rule(planner.route(), params.situation);
  const std::vector<RoadUser>& users = planner.scenario().road_users;
  StandingClock clock(params.situation.stop_speed_mps);
  double t_next = params.start_time_s;
  RewardContext ctx{rule.label({s_now, state.v, t_next, clock.observe(t_next, state.v)}, users)};
  Eigen::VectorXd theta = reward.start(ctx);
  RewardStatus theta_status = reward.status();
  for (int cycle = 0; cycle < params.cycles; ++cycle) {
    const double t = params.start_time_s + cycle * params.cycle_s;
    const PolicySet* planned = &planner.plan(state, theta, t);
    // Invalid input or off the map: no policy set to learn from (its arrays are stale), so the
    // weights stay as they are.
    const bool has_set =
        planned->status != PlanStatus::kInvalidInput && planned->status != PlanStatus::kOffMap;
    bool inferred = false;
    if (cycle == 0 && has_set && reward.model().bootstraps()) {
      // The first cycle has no predecessor: its weights come from its own set.
      theta = reward.next(*planned, ctx);
      theta_status = reward.status();
      planned = &planner.revalue(theta);
      inferred = true;
    }
    const PolicySet& set = *planned;
    CycleRecord rec;
    rec.cycle = cycle;
    rec.time_s = t;
    rec.state = state;
    rec.status = set.status;
    rec.optimal_index = set.optimal_index;
    rec.num_valid = set.num_valid;
    rec.map_rebuilt = set.map_rebuilt;
    rec.map_prefetched = set.map_prefetched;
    rec.route_s_m = set.route_s_m;
    rec.lateral_m = set.lateral_m;
    rec.timing = set.timing;
    rec.situation = ctx.situation;
    rec.segment_situation = situation_at(segments, s_now);
    rec.reward_status = theta_status;
    for (int i = 0; i < kNumFeatures; ++i) rec.theta[i] = theta[i];
    if (set.optimal_index >= 0) rec.value = set.value[set.optimal_index];
    if (set.status == PlanStatus::kOk || set.status == PlanStatus::kDeadline) {
      planner.policy_states({set.optimal_index}, states.data());
      const float* s = states.data() + static_cast<size_t>(exec_steps) * kStateDim;
      state = {s[0], s[1], s[2], s[3], s[4], s[5]};
    } else {
      // No valid policy (or no set at all): never execute an invalid one. Brake with the
      // physical jerk limit towards the minimum acceleration, steering held.
      rec.fallback_brake = true;
      for (int k = 0; k < exec_steps; ++k) {
        const double a_cmd =
            std::max(vp.min_accel_mps2, std::min(state.a, 0.0) - vp.max_jerk_mps3 * dt);
        const StepResult st = integrate_step(state.x, state.y, state.yaw, state.v, state.steer,
                                             a_cmd, dt, vp.wheelbase_m);
        state = {st.x, st.y, st.yaw, st.v, st.accel, state.steer};
      }
    }
    // The next cycle's weights from this cycle's set (the bootstrapped first cycle already
    // holds them: theta_1 = theta_0).
    s_now = route_position(planner.route(), state,
                           std::isfinite(set.route_s_m) && set.status != PlanStatus::kOffMap &&
                                   set.status != PlanStatus::kInvalidInput
                               ? set.route_s_m
                               : -1.0);
    t_next = t + params.cycle_s;
    ctx.situation = rule.label({s_now, state.v, t_next, clock.observe(t_next, state.v)}, users);
    if (!inferred && has_set) {
      theta = reward.next(set, ctx);
      theta_status = reward.status();
    }
    // This cycle's inference (the bootstrap or the next theta), if any.
    rec.inference_ms = inferred || has_set ? reward.inference_ms() : 0.0;
    rec.timing.total_ms += rec.inference_ms;
    log.push_back(rec);
    if (on_cycle) on_cycle(rec);
    const bool finite = std::isfinite(state.x) && std::isfinite(state.y);
    if (!finite) break;
    if (set.status != PlanStatus::kInvalidInput && set.status != PlanStatus::kOffMap &&
        set.route_s_m > planner.route().length() - params.stop_before_end_m) {
      break;
    }
  }
  return log;
}

}  // namespace dse
