#include "dse/vehicle_model.hpp"

#include <pybind11/stl.h>

#include "common.hpp"

namespace py = pybind11;
using namespace dse;

void init_vehicle_model(py::module_& m) {
  py::class_<VehicleState>(m, "VehicleState",
                           "Ego state; reference point: rear axle. Units m, rad, m/s, m/s^2.")
      .def(py::init([](double x, double y, double yaw, double v, double a, double steer) {
             return VehicleState{x, y, yaw, v, a, steer};
           }),
           py::arg("x") = 0.0, py::arg("y") = 0.0, py::arg("yaw") = 0.0, py::arg("v") = 0.0,
           py::arg("a") = 0.0, py::arg("steer") = 0.0)
      .def_readwrite("x", &VehicleState::x)
      .def_readwrite("y", &VehicleState::y)
      .def_readwrite("yaw", &VehicleState::yaw)
      .def_readwrite("v", &VehicleState::v)
      .def_readwrite("a", &VehicleState::a)
      .def_readwrite("steer", &VehicleState::steer)
      .def("to_array",
           [](const VehicleState& s) {
             return std::vector<double>{s.x, s.y, s.yaw, s.v, s.a, s.steer};
           })
      .def("__repr__", [](const VehicleState& s) {
        return "VehicleState(x=" + format_value(s.x) + ", y=" + format_value(s.y) +
               ", yaw=" + format_value(s.yaw) + ", v=" + format_value(s.v) +
               ", a=" + format_value(s.a) + ", steer=" + format_value(s.steer) + ")";
      });

  py::class_<VehicleParams>(m, "VehicleParams", "Vehicle geometry and dynamic limits.")
      .def(py::init<>())
      .def_readwrite("wheelbase_m", &VehicleParams::wheelbase_m)
      .def_readwrite("length_m", &VehicleParams::length_m)
      .def_readwrite("width_m", &VehicleParams::width_m)
      .def_readwrite("max_steer_rad", &VehicleParams::max_steer_rad)
      .def_readwrite("max_steer_rate_radps", &VehicleParams::max_steer_rate_radps)
      .def_readwrite("min_accel_mps2", &VehicleParams::min_accel_mps2)
      .def_readwrite("max_accel_mps2", &VehicleParams::max_accel_mps2)
      .def_readwrite("max_jerk_mps3", &VehicleParams::max_jerk_mps3)
      .def_readwrite("sample_jerk_mps3", &VehicleParams::sample_jerk_mps3)
      .def_readwrite("sample_lat_accel_mps2", &VehicleParams::sample_lat_accel_mps2)
      .def_readwrite("max_lat_accel_mps2", &VehicleParams::max_lat_accel_mps2)
      .def("validate", &VehicleParams::validate, "Raises ValueError naming a bad field.")
      .def("__repr__", [](const VehicleParams& p) {
        return "VehicleParams(wheelbase_m=" + format_value(p.wheelbase_m) +
               ", max_steer_rad=" + format_value(p.max_steer_rad) +
               ", max_steer_rate_radps=" + format_value(p.max_steer_rate_radps) + ", accel=[" +
               format_value(p.min_accel_mps2) + ", " + format_value(p.max_accel_mps2) +
               "], max_jerk_mps3=" + format_value(p.max_jerk_mps3) +
               ", max_lat_accel_mps2=" + format_value(p.max_lat_accel_mps2) + ")";
      });

  m.def(
      "integrate_step",
      [](double x, double y, double yaw, double v, double steer, double accel, double dt,
         double wheelbase_m) {
        const StepResult r = integrate_step(x, y, yaw, v, steer, accel, dt, wheelbase_m);
        return py::make_tuple(r.x, r.y, r.yaw, r.v, r.accel);
      },
      py::arg("x"), py::arg("y"), py::arg("yaw"), py::arg("v"), py::arg("steer"), py::arg("accel"),
      py::arg("dt"), py::arg("wheelbase_m") = 2.7,
      "One step of the kinematic single-track model with mid-step controls; returns "
      "(x, y, yaw, v, applied_accel).");
}
