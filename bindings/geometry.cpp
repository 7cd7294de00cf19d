#include "dse/geometry.hpp"

#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include "common.hpp"

namespace py = pybind11;
using namespace dse;
using dse::bindings::as_array;

void init_geometry(py::module_& m) {
  py::class_<FrenetPoint>(m, "FrenetPoint", "Projection of a point onto a polyline.")
      .def_readonly("s", &FrenetPoint::s, "arc length of the foot point, m")
      .def_readonly("d", &FrenetPoint::d, "signed lateral offset, m (left positive)")
      .def_readonly("yaw", &FrenetPoint::yaw, "heading of the polyline there, rad")
      .def_readonly("segment", &FrenetPoint::segment, "segment index of the foot point")
      .def("__repr__", [](const FrenetPoint& f) {
        return "FrenetPoint(s=" + format_value(f.s) + ", d=" + format_value(f.d) +
               ", yaw=" + format_value(f.yaw) + ")";
      });

  py::class_<Polyline>(m, "Polyline", "A planar polyline with arc length and Frenet projection.")
      .def(py::init([](const py::handle& points) {
             const auto arr = as_array(points, "Polyline()", "points", {-1, 2});
             std::vector<Point2> pts;
             for (py::ssize_t i = 0; i < arr.shape(0); ++i) {
               pts.emplace_back(arr.at(i, 0), arr.at(i, 1));
             }
             return Polyline(std::move(pts));
           }),
           py::arg("points"), "points: (N, 2) array, N >= 2, consecutive points distinct.")
      .def_property_readonly(
          "points",
          [](const Polyline& p) {
            Eigen::Matrix<double, Eigen::Dynamic, 2, Eigen::RowMajor> out(p.points().size(), 2);
            for (size_t i = 0; i < p.points().size(); ++i) out.row(i) = p.points()[i];
            return out;
          },
          "(N, 2) float64 points")
      .def_property_readonly("length", &Polyline::length, "total arc length, m")
      .def("project", py::overload_cast<const Point2&>(&Polyline::project, py::const_),
           py::arg("point"), "Closest point on the polyline to point (x, y).")
      .def(
          "project_many",
          [](const Polyline& line, const py::handle& points) {
            const auto arr = as_array(points, "Polyline.project_many()", "points", {-1, 2});
            Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> out(arr.shape(0), 3);
            for (py::ssize_t i = 0; i < arr.shape(0); ++i) {
              const FrenetPoint f = line.project(Point2(arr.at(i, 0), arr.at(i, 1)));
              out.row(i) << f.s, f.d, f.yaw;
            }
            return out;
          },
          py::arg("points"), "Projects (M, 2) points; returns (M, 3) rows (s, d, yaw).")
      .def("point_at", &Polyline::point_at, py::arg("s"), "Point at arc length s (clamped).")
      .def("heading_at", &Polyline::heading_at, py::arg("s"), "Heading at arc length s, rad.");

  m.def("wrap_angle", &wrap_angle, py::arg("angle"), "Wraps an angle to (-pi, pi].");
}
