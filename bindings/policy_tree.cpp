#include "dse/policy_tree.hpp"

#include <pybind11/stl.h>

#include "common.hpp"

namespace py = pybind11;
using namespace dse;

void init_policy_tree(py::module_& m) {
  m.attr("NUM_CONTROL_POINTS") = kNumControlPoints;
  m.attr("NUM_ACTIONS") = kNumActions;
  m.attr("STATE_DIM") = kStateDim;
  py::class_<PolicyTreeParams>(m, "PolicyTreeParams",
                               "Policy tree: branching per level, horizon, step, seed.")
      .def(py::init<>())
      .def_readwrite("branching", &PolicyTreeParams::branching,
                     "children per node at each of the 4 levels; P = product")
      .def_readwrite("horizon_s", &PolicyTreeParams::horizon_s)
      .def_readwrite("dt_s", &PolicyTreeParams::dt_s)
      .def_readwrite("seed", &PolicyTreeParams::seed)
      .def_readwrite("jitter", &PolicyTreeParams::jitter)
      .def_readwrite("steer_concentration", &PolicyTreeParams::steer_concentration)
      .def_readwrite("accel_concentration", &PolicyTreeParams::accel_concentration)
      .def_property_readonly("num_policies", &PolicyTreeParams::num_policies)
      .def_property_readonly("num_steps", &PolicyTreeParams::num_steps)
      .def_static("branching_for", &PolicyTreeParams::branching_for, py::arg("policies"),
                  "A branching whose product is `policies` (a power of two, 16 .. 2^20).")
      .def("validate", &PolicyTreeParams::validate)
      .def("__repr__", [](const PolicyTreeParams& p) {
        return "PolicyTreeParams(branching=[" + std::to_string(p.branching[0]) + ", " +
               std::to_string(p.branching[1]) + ", " + std::to_string(p.branching[2]) + ", " +
               std::to_string(p.branching[3]) + "], horizon_s=" + format_value(p.horizon_s) +
               ", dt_s=" + format_value(p.dt_s) + ", seed=" + std::to_string(p.seed) + ")";
      });
}
