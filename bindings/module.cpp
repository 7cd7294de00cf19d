// The private extension module dse._core: one init_<x> per header, in dependency order.
#include <pybind11/pybind11.h>

namespace py = pybind11;

void init_geometry(py::module_& m);
void init_vehicle_model(py::module_& m);
void init_road_model(py::module_& m);
void init_scenario(py::module_& m);
void init_feature_maps(py::module_& m);
void init_policy_tree(py::module_& m);
void init_features(py::module_& m);
void init_planner(py::module_& m);
void init_demonstration(py::module_& m);
void init_reward_model(py::module_& m);
void init_situation(py::module_& m);
void init_closed_loop(py::module_& m);
void init_footprint(py::module_& m);

PYBIND11_MODULE(_core, m) {
  m.doc() = "dse._core: the C++ planner core (private; use the dse package)";
  m.attr("__version__") = DSE_VERSION;
  init_geometry(m);
  init_vehicle_model(m);
  init_road_model(m);
  init_scenario(m);
  init_feature_maps(m);
  init_policy_tree(m);
  init_features(m);
  init_planner(m);
  init_demonstration(m);
  init_reward_model(m);
  init_situation(m);
  init_closed_loop(m);
  init_footprint(m);
}
