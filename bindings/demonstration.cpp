#include "dse/demonstration.hpp"

#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "common.hpp"

namespace py = pybind11;
using namespace dse;
using dse::bindings::as_array;

void init_demonstration(py::module_& m) {
  py::class_<DemonstrationParams>(m, "DemonstrationParams",
                                  "Weights of the distance d(zeta, pi) (README).")
      .def(py::init<>())
      .def_readwrite("weight_lon", &DemonstrationParams::weight_lon)
      .def_readwrite("weight_lat", &DemonstrationParams::weight_lat)
      .def_readwrite("weight_yaw", &DemonstrationParams::weight_yaw)
      .def_readwrite("discount_per_s", &DemonstrationParams::discount_per_s)
      .def("validate", &DemonstrationParams::validate)
      .def("__repr__", [](const DemonstrationParams& p) {
        return "DemonstrationParams(weight_lon=" + format_value(p.weight_lon) +
               ", weight_lat=" + format_value(p.weight_lat) +
               ", weight_yaw=" + format_value(p.weight_yaw) +
               ", discount_per_s=" + format_value(p.discount_per_s) + ")";
      });

  py::class_<DemonstrationResult>(m, "DemonstrationResult")
      .def_property_readonly(
          "distance",
          [](py::object self) {
            const auto& r = self.cast<const DemonstrationResult&>();
            return dse::bindings::view<float>(r.distance.data(),
                                              {static_cast<py::ssize_t>(r.distance.size())}, self);
          },
          "(P,) float32 d(zeta, pi), m (inf where not evaluated)")
      .def_readonly("index", &DemonstrationResult::index, "closest valid policy, -1 if none")
      .def_readonly("min_distance", &DemonstrationResult::min_distance)
      .def_readonly("covered_steps", &DemonstrationResult::covered_steps);

  py::class_<Demonstration>(m, "Demonstration", "Projects recorded drives into policy sets.")
      .def(py::init<DemonstrationParams>(), py::arg("params") = DemonstrationParams{})
      .def_property_readonly("params", &Demonstration::params)
      .def(
          "project",
          [](Demonstration& d, const Planner& planner, const py::handle& zeta) {
            const auto arr = as_array(zeta, "Demonstration.project()", "zeta", {-1, 5});
            const RowMatrixXd z = Eigen::Map<const RowMatrixXd>(arr.data(), arr.shape(0), 5);
            DemonstrationResult out;
            {
              py::gil_scoped_release release;  // walks the whole tree
              out = d.project(planner, z);
            }
            return out;
          },
          py::arg("planner"), py::arg("zeta"),
          "Distances of the planner's last policy set to zeta: (M, 5) rows (t, x, y, yaw, v).");
}
