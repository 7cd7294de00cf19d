#include "dse/closed_loop.hpp"

#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "common.hpp"
#include "common_state.hpp"

namespace py = pybind11;
using namespace dse;
using dse::bindings::as_array;

namespace {

// The per-cycle records as a dict of arrays (one row per cycle).
py::dict records_to_dict(const std::vector<CycleRecord>& log) {
  const py::ssize_t n = static_cast<py::ssize_t>(log.size());
  py::array_t<double> state({n, static_cast<py::ssize_t>(kStateDim)});
  py::array_t<double> theta({n, static_cast<py::ssize_t>(kNumFeatures)});
  py::array_t<double> time(n), route_s(n), lateral(n), total_ms(n), map_ms(n), value(n);
  py::array_t<double> inference_ms(n);
  py::array_t<int> status(n), optimal(n), num_valid(n), situation(n), reward_status(n);
  py::array_t<int> segment_situation(n);
  py::array_t<bool> fallback(n);
  for (py::ssize_t i = 0; i < n; ++i) {
    const CycleRecord& r = log[i];
    const double row[kStateDim] = {r.state.x, r.state.y, r.state.yaw,
                                   r.state.v, r.state.a, r.state.steer};
    std::copy(row, row + kStateDim, state.mutable_data(i, 0));
    std::copy(r.theta.begin(), r.theta.end(), theta.mutable_data(i, 0));
    time.mutable_at(i) = r.time_s;
    route_s.mutable_at(i) = r.route_s_m;
    lateral.mutable_at(i) = r.lateral_m;
    total_ms.mutable_at(i) = r.timing.total_ms;
    map_ms.mutable_at(i) = r.timing.map_ms;
    value.mutable_at(i) = r.value;
    inference_ms.mutable_at(i) = r.inference_ms;
    status.mutable_at(i) = static_cast<int>(r.status);
    optimal.mutable_at(i) = r.optimal_index;
    num_valid.mutable_at(i) = r.num_valid;
    situation.mutable_at(i) = r.situation;
    segment_situation.mutable_at(i) = r.segment_situation;
    reward_status.mutable_at(i) = static_cast<int>(r.reward_status);
    fallback.mutable_at(i) = r.fallback_brake;
  }
  py::dict out;
  out["time_s"] = time;
  out["state"] = state;
  out["status"] = status;
  out["optimal_index"] = optimal;
  out["value"] = value;
  out["num_valid"] = num_valid;
  out["fallback_brake"] = fallback;
  out["route_s_m"] = route_s;
  out["lateral_m"] = lateral;
  out["total_ms"] = total_ms;
  out["map_ms"] = map_ms;
  out["theta"] = theta;
  out["situation"] = situation;
  out["segment_situation"] = segment_situation;
  out["reward_status"] = reward_status;
  out["inference_ms"] = inference_ms;
  return out;
}

// Both overloads' docstrings end with these keys (pybind11 copies a docstring when it defines a
// function, so a temporary std::string's c_str() is enough).
constexpr const char* kRecordKeys =
    "time_s, state (C, 6), status, optimal_index, value, num_valid, fallback_brake, route_s_m, "
    "lateral_m, total_ms, map_ms, theta (C, 15) the weights each cycle planned with, situation "
    "(the online label), "
    "segment_situation (the scenario segment's, 0: none; analysis only), reward_status "
    "(RewardStatus values), inference_ms";

}  // namespace

void init_closed_loop(py::module_& m) {
  py::class_<ClosedLoopParams>(m, "ClosedLoopParams", "Closed-loop drive parameters.")
      .def(py::init<>())
      .def_readwrite("cycles", &ClosedLoopParams::cycles)
      .def_readwrite("cycle_s", &ClosedLoopParams::cycle_s)
      .def_readwrite("start_time_s", &ClosedLoopParams::start_time_s)
      .def_readwrite("stop_before_end_m", &ClosedLoopParams::stop_before_end_m)
      .def_readwrite("situation", &ClosedLoopParams::situation,
                     "SituationParams of the online rule labelling each cycle")
      .def("__repr__", [](const ClosedLoopParams& p) {
        return "ClosedLoopParams(cycles=" + std::to_string(p.cycles) +
               ", cycle_s=" + format_value(p.cycle_s) +
               ", start_time_s=" + format_value(p.start_time_s) + ")";
      });

  // The learned-reward overload first: the fixed-theta one takes any array-like theta.
  m.def(
      "drive_closed_loop",
      [](Planner& planner, const py::handle& start, OnlineReward& reward,
         const ClosedLoopParams& params) {
        const VehicleState s = dse::bindings::to_state(start, "drive_closed_loop()");
        std::vector<CycleRecord> log;
        {
          py::gil_scoped_release release;  // the whole drive, inferences included, runs in C++
          log = drive_closed_loop(planner, s, reward, params);
        }
        return records_to_dict(log);
      },
      py::arg("planner"), py::arg("start"), py::arg("reward"),
      py::arg("params") = ClosedLoopParams{},
      (std::string("Drives closed loop with a learned reward (OnlineReward): plans with theta_k, "
                   "executes, infers theta_{k+1} from cycle k's set, as dse-plan --reward. The "
                   "reward's counters (failures, last_error) are those of the drive. Returns a "
                   "dict of per-cycle arrays (") +
       kRecordKeys + ").")
          .c_str());

  m.def(
      "drive_closed_loop",
      [](Planner& planner, const py::handle& start, const py::handle& theta,
         const ClosedLoopParams& params) {
        const VehicleState s = dse::bindings::to_state(start, "drive_closed_loop()");
        const auto t = as_array(theta, "drive_closed_loop()", "theta", {kNumFeatures});
        const Eigen::VectorXd th = Eigen::Map<const Eigen::VectorXd>(t.data(), kNumFeatures);
        std::vector<CycleRecord> log;
        {
          py::gil_scoped_release release;  // the whole drive runs in C++
          log = drive_closed_loop(planner, s, th, params);
        }
        return records_to_dict(log);
      },
      py::arg("planner"), py::arg("start"), py::arg("theta"),
      py::arg("params") = ClosedLoopParams{},
      (std::string("Drives closed loop under fixed weights theta (15,); returns a dict of "
                   "per-cycle arrays (") +
       kRecordKeys + ").")
          .c_str());
}
