#include "dse/planner.hpp"

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "common.hpp"
#include "common_state.hpp"

namespace py = pybind11;
using namespace dse;
using dse::bindings::as_array;
using dse::bindings::to_state;

namespace {

Eigen::VectorXd to_theta(const py::handle& theta, const char* where) {
  const auto arr = as_array(theta, where, "theta", {kNumFeatures});
  return Eigen::Map<const Eigen::VectorXd>(arr.data(), kNumFeatures);
}

// Python sees invalid input and off-map states as ValueError (it is not the real-time loop).
void raise_on_input_error(const PolicySet& set) {
  if (set.status == PlanStatus::kInvalidInput || set.status == PlanStatus::kOffMap) {
    throw py::value_error(set.message);
  }
}

}  // namespace

void init_planner(py::module_& m) {
  py::enum_<PlanStatus>(m, "PlanStatus")
      .value("OK", PlanStatus::kOk)
      .value("NO_VALID_POLICY", PlanStatus::kNoValidPolicy)
      .value("DEADLINE", PlanStatus::kDeadline)
      .value("INVALID_INPUT", PlanStatus::kInvalidInput)
      .value("OFF_MAP", PlanStatus::kOffMap);

  py::enum_<RolloutKernel>(m, "RolloutKernel",
                           "How the policy tree is rolled out: SCALAR one policy at a time (the "
                           "reference), SSE2 / AVX2 sibling policies vectorised, AUTO the widest "
                           "this CPU runs. Every kernel gives the same policy set.")
      .value("AUTO", RolloutKernel::kAuto)
      .value("SCALAR", RolloutKernel::kScalar)
      .value("SSE2", RolloutKernel::kSse2)
      .value("AVX2", RolloutKernel::kAvx2);
  m.def("cpu_supports", &cpu_supports, py::arg("kernel"),
        "True when this CPU can run the rollout kernel (AVX2 needs AVX2).");

  py::class_<PlannerParams>(m, "PlannerParams", "All planner parameters.")
      .def(py::init<>())
      .def_readwrite("tree", &PlannerParams::tree)
      .def_readwrite("vehicle", &PlannerParams::vehicle)
      .def_readwrite("features", &PlannerParams::features)
      .def_readwrite("maps", &PlannerParams::maps)
      .def_readwrite("num_threads", &PlannerParams::num_threads)
      .def_readwrite("deadline_ms", &PlannerParams::deadline_ms, "0 = no deadline")
      .def_readwrite("prediction", &PlannerParams::prediction)
      .def_readwrite("prefetch_maps", &PlannerParams::prefetch_maps,
                     "build the next feature-map window ahead, on a background thread")
      .def_readwrite("cull_users", &PlannerParams::cull_users,
                     "each rollout segment looks only at the road users it can come near "
                     "(identical features; False: all of them, the reference)")
      .def_readwrite("rollout", &PlannerParams::rollout,
                     "the rollout kernel (RolloutKernel; AUTO: the widest this CPU runs)")
      .def("validate", &PlannerParams::validate)
      .def("__repr__", [](const PlannerParams& p) {
        return "PlannerParams(policies=" + std::to_string(p.tree.num_policies()) +
               ", horizon_s=" + format_value(p.tree.horizon_s) +
               ", dt_s=" + format_value(p.tree.dt_s) +
               ", num_threads=" + std::to_string(p.num_threads) +
               ", deadline_ms=" + format_value(p.deadline_ms) + ")";
      });

  py::class_<PlanTiming>(m, "PlanTiming", "Wall time of a cycle's parts, ms.")
      .def_readonly("map_ms", &PlanTiming::map_ms)
      .def_readonly("rollout_ms", &PlanTiming::rollout_ms)
      .def_readonly("select_ms", &PlanTiming::select_ms)
      .def_readonly("total_ms", &PlanTiming::total_ms)
      .def("__repr__", [](const PlanTiming& t) {
        return "PlanTiming(map_ms=" + format_value(t.map_ms) +
               ", rollout_ms=" + format_value(t.rollout_ms) +
               ", select_ms=" + format_value(t.select_ms) +
               ", total_ms=" + format_value(t.total_ms) + ")";
      });

  // A PolicySet returned to Python is its own copy; its array properties are views into that
  // copy, each keeping the PolicySet alive (base object = self).
  py::class_<PolicySet>(m, "PolicySet", "One planning cycle's policy set (P policies).")
      .def_property_readonly(
          "features",
          [](py::object self) {
            const auto& s = self.cast<const PolicySet&>();
            return dse::bindings::view<float>(s.features.data(), {s.features.rows(), kNumFeatures},
                                              self);
          },
          "(P, 15) float32 PI features")
      .def_property_readonly(
          "actions",
          [](py::object self) {
            const auto& s = self.cast<const PolicySet&>();
            return dse::bindings::view<float>(s.actions.data(), {s.actions.rows(), kNumActions},
                                              self);
          },
          "(P, 8) float32 (steer_1, accel_1, ..., steer_4, accel_4), rad and m/s^2")
      .def_property_readonly(
          "valid",
          [](py::object self) {
            const auto& s = self.cast<const PolicySet&>();
            auto raw = dse::bindings::view<uint8_t>(
                s.valid.data(), {static_cast<py::ssize_t>(s.valid.size())}, self);
            return raw.attr("astype")("bool");
          },
          "(P,) bool")
      .def_property_readonly(
          "invalid_reason",
          [](py::object self) {
            const auto& s = self.cast<const PolicySet&>();
            return dse::bindings::view<uint8_t>(
                s.invalid_reason.data(), {static_cast<py::ssize_t>(s.invalid_reason.size())}, self);
          },
          "(P,) uint8 InvalidReason bit mask")
      .def_property_readonly(
          "value",
          [](py::object self) {
            const auto& s = self.cast<const PolicySet&>();
            return dse::bindings::view<float>(s.value.data(),
                                              {static_cast<py::ssize_t>(s.value.size())}, self);
          },
          "(P,) float32 -theta . f (-inf where not evaluated)")
      .def_readonly("optimal_index", &PolicySet::optimal_index)
      .def_readonly("status", &PolicySet::status)
      .def_readonly("message", &PolicySet::message)
      .def_readonly("num_valid", &PolicySet::num_valid)
      .def_readonly("num_evaluated", &PolicySet::num_evaluated)
      .def_readonly("time_s", &PolicySet::time_s)
      .def_readonly("state", &PolicySet::state)
      .def_readonly("route_s_m", &PolicySet::route_s_m)
      .def_readonly("lateral_m", &PolicySet::lateral_m)
      .def_readonly("map_rebuilt", &PolicySet::map_rebuilt)
      .def_readonly("map_prefetched", &PolicySet::map_prefetched,
                    "the new window was built ahead on the prefetch thread")
      .def_readonly("timing", &PolicySet::timing)
      .def_property_readonly("num_policies",
                             [](const PolicySet& s) { return static_cast<int>(s.valid.size()); })
      .def("__repr__", [](const PolicySet& s) {
        return "PolicySet(P=" + std::to_string(s.valid.size()) + ", status=" + to_string(s.status) +
               ", valid=" + std::to_string(s.num_valid) +
               ", optimal_index=" + std::to_string(s.optimal_index) + ")";
      });

  // Planner keeps its own copy of the scenario: nothing outside needs to stay alive.
  py::class_<Planner>(m, "Planner", "The sampling MPC planner.")
      .def(py::init<const Scenario&, const PlannerParams&>(), py::arg("scenario"),
           py::arg("params") = PlannerParams{})
      .def_property_readonly("params", &Planner::params)
      .def_property_readonly("num_policies", &Planner::num_policies)
      .def_property_readonly("num_steps", &Planner::num_steps)
      .def_property_readonly("rollout_kernel", &Planner::rollout_kernel,
                             "the kernel in use (PlannerParams.rollout, AUTO resolved)")
      .def_property_readonly("route", &Planner::route)
      .def(
          "plan",
          [](Planner& p, const py::handle& state, const py::handle& theta, double time_s) {
            const VehicleState s = to_state(state, "Planner.plan()");
            const Eigen::VectorXd t = to_theta(theta, "Planner.plan()");
            PolicySet out;
            {
              py::gil_scoped_release release;  // a cycle takes milliseconds: let Python run
              out = p.plan(s, t, time_s);
            }
            raise_on_input_error(out);
            return out;
          },
          py::arg("state"), py::arg("theta"), py::arg("time_s") = 0.0,
          "Plans one cycle. state: VehicleState or (4,)/(6,) array; theta: (15,) >= 0. Raises "
          "ValueError for NaN/inf/negative input or a state off the map; other outcomes are in "
          "PolicySet.status.")
      .def(
          "revalue",
          [](Planner& p, const py::handle& theta) {
            const Eigen::VectorXd t = to_theta(theta, "Planner.revalue()");
            PolicySet out;
            {
              py::gil_scoped_release release;  // P x 15 products: release for long sets
              out = p.revalue(t);
            }
            raise_on_input_error(out);
            return out;
          },
          py::arg("theta"), "Re-values the last cycle's set under other weights.")
      .def(
          "policy_states",
          [](const Planner& p, std::optional<std::vector<int>> indices) {
            std::vector<int> idx;
            if (indices) {
              idx = *indices;
            } else {
              idx.resize(p.num_policies());
              for (int i = 0; i < p.num_policies(); ++i) idx[i] = i;
            }
            py::array_t<float> out({static_cast<py::ssize_t>(idx.size()),
                                    static_cast<py::ssize_t>(p.num_steps() + 1),
                                    static_cast<py::ssize_t>(kStateDim)});
            float* data = out.mutable_data();
            {
              py::gil_scoped_release release;  // up to P x (N + 1) x 6 floats
              p.policy_states(idx, data);
            }
            return out;
          },
          py::arg("indices") = py::none(),
          "States (K, N + 1, 6) (x, y, yaw, v, a, steer) of the last cycle's policies `indices` "
          "(default: all). Row 0 is the root state.")
      .def("feature_maps", &Planner::feature_maps, py::return_value_policy::reference_internal,
           "The planner's rasters; the returned view is kept valid by the planner "
           "(reference_internal keeps the planner alive) and changes when it replans.")
      .def("reset", &Planner::reset, "Drops the route hint and the map window.")
      .def("wait_for_prefetch", &Planner::wait_for_prefetch,
           py::call_guard<py::gil_scoped_release>(),
           "Blocks until the map prefetch thread is idle; results never depend on it.")
      .def_property_readonly("prefetched_windows", &Planner::prefetched_windows)
      .def("set_road_users", &Planner::set_road_users, py::arg("users"));
}
