#include "dse/scenario.hpp"

#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include "common.hpp"
#include "dse/check.hpp"

namespace py = pybind11;
using namespace dse;
using dse::bindings::as_array;
using dse::bindings::require_finite;

void init_scenario(py::module_& m) {
  m.attr("SCENARIO_FORMAT_VERSION") = kScenarioFormatVersion;
  m.attr("MAX_COORDINATE_M") = kMaxCoordinateM;

  py::enum_<PredictionMode>(m, "PredictionMode")
      .value("CONSTANT_VELOCITY", PredictionMode::kConstantVelocity)
      .value("ORACLE", PredictionMode::kOracle)
      .value("CONSTANT_ACCELERATION", PredictionMode::kConstantAcceleration);

  py::class_<RoadUser>(m, "RoadUser", "Another road user: a box with a recorded trajectory.")
      .def(py::init([](int id, double length_m, double width_m, const py::handle& trajectory) {
             const auto arr = as_array(trajectory, "RoadUser()", "trajectory", {-1, 5});
             require_finite(arr, "RoadUser()", "trajectory");
             RoadUser u{id, length_m, width_m, {}};
             for (py::ssize_t i = 0; i < arr.shape(0); ++i) {
               if (i > 0 && !(arr.at(i, 0) > arr.at(i - 1, 0))) {
                 throw py::value_error("RoadUser(): trajectory[" + std::to_string(i) +
                                       ", 0] (t) must increase strictly");
               }
               u.trajectory.push_back(
                   {arr.at(i, 0), arr.at(i, 1), arr.at(i, 2), arr.at(i, 3), arr.at(i, 4)});
             }
             if (u.trajectory.empty()) {
               throw py::value_error("RoadUser(): trajectory must hold at least one row");
             }
             return u;
           }),
           py::arg("id"), py::arg("length_m"), py::arg("width_m"), py::arg("trajectory"),
           "trajectory: (M, 5) rows (t, x, y, yaw, v), t strictly increasing.")
      .def_readonly("id", &RoadUser::id)
      .def_readonly("length_m", &RoadUser::length_m)
      .def_readonly("width_m", &RoadUser::width_m)
      .def("past_acceleration", &RoadUser::past_acceleration, py::arg("t"),
           "The acceleration at time t read from the recorded past only (Theil-Sen over the "
           "second before t, clamped): what the constant-acceleration predictor extrapolates.");

  py::class_<Segment>(m, "Segment", "A situation label over a route interval.")
      .def(py::init([](int id, double s0, double s1, int situation) {
             return Segment{id, s0, s1, situation};
           }),
           py::arg("id"), py::arg("s_start_m"), py::arg("s_end_m"), py::arg("situation"))
      .def_readwrite("id", &Segment::id)
      .def_readwrite("s_start_m", &Segment::s_start_m)
      .def_readwrite("s_end_m", &Segment::s_end_m)
      .def_readwrite("situation", &Segment::situation);

  py::class_<Scenario>(m, "Scenario",
                       "Road model, route, initial ego state, road users, situation segments.")
      .def(py::init([](RoadModel road, std::vector<int> route, VehicleState ego,
                       std::vector<RoadUser> users, std::vector<Segment> segments,
                       std::string name) {
             Scenario sc{std::move(name),  std::move(road),    std::move(route), ego,
                         std::move(users), std::move(segments)};
             validate_state(ego, "Scenario()");
             (void)sc.route();  // validates the route against the road
             return sc;
           }),
           py::arg("road"), py::arg("route"), py::arg("ego"),
           py::arg("road_users") = std::vector<RoadUser>{},
           py::arg("segments") = std::vector<Segment>{}, py::arg("name") = "")
      .def_static("from_json", &Scenario::from_json, py::arg("text"),
                  "Parses scenario JSON (docs/scenario-format.md); ValueError naming the field.")
      .def_static("load", &Scenario::load, py::arg("path"), "Reads a scenario JSON file.")
      .def("to_json", &Scenario::to_json, "The scenario as JSON text (format version 1).")
      .def_readwrite("name", &Scenario::name)
      .def_readwrite("road", &Scenario::road)
      .def_readwrite("route_lanes", &Scenario::route_lanes)
      .def_readwrite("ego", &Scenario::ego)
      .def_readwrite("road_users", &Scenario::road_users)
      .def_readwrite("segments", &Scenario::segments)
      .def("route", &Scenario::route, "The Route of route_lanes.")
      .def("__repr__", [](const Scenario& s) {
        return "Scenario(name='" + s.name + "', lanes=" + std::to_string(s.road.lanes().size()) +
               ", route_length=" + format_value(s.route().length()) + " m)";
      });
}
