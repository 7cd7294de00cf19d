#include "dse/situation.hpp"

#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <cmath>
#include <string>
#include <vector>

#include "common.hpp"
#include "dse/check.hpp"

namespace py = pybind11;
using namespace dse;
using dse::bindings::as_array;

namespace {

std::vector<double> to_vector(const py::handle& obj, const char* name) {
  const auto a = as_array(obj, "label_drive()", name, {-1});
  return {a.data(), a.data() + a.size()};
}

std::string params_repr(const SituationParams& p) {
  return "SituationParams(reach_time_s=" + format_value(p.reach_time_s) +
         ", min_reach_m=" + format_value(p.min_reach_m) + ", behind_m=" + format_value(p.behind_m) +
         ", turn_window_m=" + format_value(p.turn_window_m) +
         ", turn_heading_deg=" + format_value(p.turn_heading_deg) +
         ", stop_speed_mps=" + format_value(p.stop_speed_mps) +
         ", restart_s=" + format_value(p.restart_s) +
         ", queue_speed_mps=" + format_value(p.queue_speed_mps) +
         ", queue_lateral_m=" + format_value(p.queue_lateral_m) +
         ", brake_decel_mps2=" + format_value(p.brake_decel_mps2) + ")";
}

}  // namespace

void init_situation(py::module_& m) {
  py::class_<SituationParams>(m, "SituationParams",
                              "Parameters of the online situation rule (SI units; degrees named).")
      .def(py::init<>())
      .def_readwrite("reach_time_s", &SituationParams::reach_time_s)
      .def_readwrite("min_reach_m", &SituationParams::min_reach_m)
      .def_readwrite("behind_m", &SituationParams::behind_m)
      .def_readwrite("turn_window_m", &SituationParams::turn_window_m)
      .def_readwrite("turn_heading_deg", &SituationParams::turn_heading_deg)
      .def_readwrite("stop_speed_mps", &SituationParams::stop_speed_mps)
      .def_readwrite("restart_s", &SituationParams::restart_s)
      .def_readwrite("queue_speed_mps", &SituationParams::queue_speed_mps)
      .def_readwrite("queue_lateral_m", &SituationParams::queue_lateral_m)
      .def_readwrite("brake_decel_mps2", &SituationParams::brake_decel_mps2)
      .def("validate", &SituationParams::validate, "Raises ValueError naming a bad field.")
      .def("__repr__", &params_repr);

  py::class_<SituationRule>(
      m, "SituationRule",
      "The online situation rule of one route: labels 1 turn, 2 stop/start + turn, 3 stop/start, "
      "4 lane following from the map, the road users' state at the cycle's time and the ego's "
      "past only.")
      .def(py::init<const Route&, SituationParams>(), py::arg("route"),
           py::arg("params") = SituationParams{})
      .def_property_readonly("params", &SituationRule::params)
      .def("reach_m", &SituationRule::reach_m, py::arg("v_mps"))
      .def("turn_ahead", &SituationRule::turn_ahead, py::arg("s_m"), py::arg("reach_m"))
      .def("stop_line_ahead", &SituationRule::stop_line_ahead, py::arg("s_m"), py::arg("v_mps"),
           py::arg("t_s"))
      .def("queue_ahead", &SituationRule::queue_ahead, py::arg("s_m"), py::arg("v_mps"),
           py::arg("t_s"), py::arg("users"))
      .def(
          "label",
          [](const SituationRule& r, double s_m, double v_mps, double t_s, double since_standing_s,
             const std::vector<RoadUser>& users) {
            require(std::isfinite(s_m), "SituationRule.label()", "s_m", "be finite", s_m);
            require(std::isfinite(v_mps), "SituationRule.label()", "v_mps", "be finite", v_mps);
            require(std::isfinite(t_s), "SituationRule.label()", "t_s", "be finite", t_s);
            return r.label({s_m, v_mps, t_s, since_standing_s}, users);
          },
          py::arg("s_m"), py::arg("v_mps"), py::arg("t_s"),
          py::arg("since_standing_s") = std::numeric_limits<double>::infinity(),
          py::arg("users") = std::vector<RoadUser>{},
          "The label 1..4 of one cycle; since_standing_s: time since the ego last stood "
          "(inf: never or unknown).");

  m.def(
      "label_drive",
      [](const SituationRule& rule, const py::handle& t, const py::handle& s, const py::handle& v,
         const std::vector<RoadUser>& users) {
        const std::vector<int> labels =
            label_drive(rule, to_vector(t, "t"), to_vector(s, "s"), to_vector(v, "v"), users);
        py::array_t<int> out(static_cast<py::ssize_t>(labels.size()));
        std::copy(labels.begin(), labels.end(), out.mutable_data());
        return out;
      },
      py::arg("rule"), py::arg("t"), py::arg("s"), py::arg("v"),
      py::arg("users") = std::vector<RoadUser>{},
      "Online labels (n,) int of one recorded drive: t (s), route arc length s (m), speed v "
      "(m/s) per sample in time order; sample i reads samples 0..i and the users' last "
      "recorded state at t[i] only. Raises ValueError naming a bad sample.");
}
