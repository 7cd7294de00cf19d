// Situation labels known online (DESIGN.md "Situations"): what a cycle's label may read is the
// map along the route (its shape ahead, its signalised stop lines and their light schedule),
// the other road users' last recorded state at the cycle's time and the ego's own past. Never
// the ego's future: the same rule labels synthetic and imported drives, the buffer builder, the
// C++ closed loop and every per-situation switch.
#pragma once

#include <limits>
#include <vector>

#include "dse/geometry.hpp"
#include "dse/predictor.hpp"
#include "dse/road_model.hpp"

namespace dse {

/// The project's situation ids (1..4); a label is their combination of "turn" and "stop/start".
enum SituationId : int {
  kSituationTurn = 1,
  kSituationStopStartTurn = 2,
  kSituationStopStart = 3,
  kSituationLaneFollowing = 4,
};

/// Parameters of the online rule. All SI: m, s, m/s, m/s^2, degrees where named.
struct SituationParams {
  /// Route within reach ahead: max(min_reach_m, v * this); the planning horizon (5 s).
  double reach_time_s{5.0};
  double min_reach_m{15.0};  ///< Reach at low speed (standing at a stop line sees the junction).
  /// Route already driven that still counts: the exit of a turn or a junction.
  double behind_m{30.0};
  double turn_window_m{20.0};     ///< A turn: the route heading changes by more than ...
  double turn_heading_deg{30.0};  ///< ... this over a window of turn_window_m starting in reach.
  double stop_speed_mps{0.5};     ///< Slower than this: standing.
  double restart_s{3.0};          ///< Stood still within the last this many seconds: starting.
  double queue_speed_mps{2.0};    ///< A road user ahead in the lane this slow: a queue.
  double queue_lateral_m{2.0};    ///< |lateral offset| of a road user "in the lane".
  double brake_decel_mps2{2.0};   ///< Red / yellow: reach at least v^2 / (2 * this).
  /// Throws std::invalid_argument "SituationParams: <field> must ..., got <value>".
  void validate() const;
};

/// What the rule reads of the ego at the cycle's time.
struct SituationInput {
  double s_m{0.0};    ///< route arc length now
  double v_mps{0.0};  ///< speed now
  double t_s{0.0};    ///< scenario time now
  /// Time since the ego last stood (speed < stop_speed_mps), 0 when standing now, +inf when it
  /// has not stood (or its past is unknown). See StandingClock.
  double since_standing_s{std::numeric_limits<double>::infinity()};
};

/// The time since the ego last stood, from its past speeds only (fed in time order).
class StandingClock {
 public:
  explicit StandingClock(double stop_speed_mps = SituationParams{}.stop_speed_mps)
      : stop_speed_(stop_speed_mps) {}
  /// The speed v at time t (non-decreasing t). Returns the time since standing at t.
  double observe(double t_s, double v_mps);

 private:
  double stop_speed_;
  double last_standing_t_{-std::numeric_limits<double>::infinity()};
};

/// The online rule of one route. Holds copies of what it reads (a Route outlives no RoadModel);
/// `label` allocates nothing.
class SituationRule {
 public:
  /// Throws std::invalid_argument for invalid params or an empty route.
  explicit SituationRule(const Route& route, SituationParams params = {});

  const SituationParams& params() const { return params_; }
  /// max(min_reach_m, v * reach_time_s): how far ahead the label looks at speed v.
  double reach_m(double v_mps) const;
  /// A route window of turn_window_m starting inside [s - behind_m, s + reach_m] turns by more
  /// than turn_heading_deg (a turn counts once its start is within reach; near the route end
  /// the last window).
  bool turn_ahead(double s_m, double reach_m) const;
  /// A stop line (signalised or not: a junction) inside [s - behind_m, s + reach]; one whose
  /// light is red or yellow at t also up to the braking distance v^2 / (2 brake_decel_mps2).
  bool stop_line_ahead(double s_m, double v_mps, double t_s) const;
  /// A road user present at t (its last sample at or before t: nothing after t is read) within
  /// queue_lateral_m of the route, ahead of s by at most the reach, slower than queue_speed_mps.
  bool queue_ahead(double s_m, double v_mps, double t_s, const std::vector<RoadUser>& users) const;
  /// The label 1..4: stop/start when standing now, started within restart_s, a stop line or a
  /// queue ahead; turn when the route ahead turns (see above). Never throws: a non-finite
  /// position reads no map (lane following unless standing); callers validate their input.
  int label(const SituationInput& in, const std::vector<RoadUser>& users) const;

 private:
  SituationParams params_;
  Polyline centerline_;
  double length_m_{0.0};
  double grid_m_{1.0};
  int window_cells_{20};
  std::vector<int> turn_prefix_;  // prefix count of turning windows starting at grid cell i
  std::vector<RouteStopLine> stop_lines_;
};

/// The labels (n,) of one recorded drive, samples in time order: t (s), route arc length s (m)
/// and speed v (m/s) of each; sample i reads samples 0..i and the users' states at t[i] only.
/// Throws std::invalid_argument for mismatched sizes, non-finite values or decreasing t.
std::vector<int> label_drive(const SituationRule& rule, const std::vector<double>& t,
                             const std::vector<double>& s, const std::vector<double>& v,
                             const std::vector<RoadUser>& users);

}  // namespace dse
