#include "dse/footprint.hpp"

#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "common.hpp"

namespace py = pybind11;
using namespace dse;
using dse::bindings::as_array;

namespace {

// (cx, cy, yaw, length, width) as an OrientedBox; ValueError naming `name` otherwise.
OrientedBox to_box(const py::handle& obj, const char* where, const char* name) {
  const auto a = as_array(obj, where, name, {5});
  for (int i = 0; i < 5; ++i) {
    if (!std::isfinite(a.at(i))) {
      throw py::value_error(std::string(where) + ": " + name + "[" + std::to_string(i) +
                            "] must be finite, got " + format_value(a.at(i)));
    }
  }
  if (!(a.at(3) > 0.0 && a.at(4) > 0.0)) {
    throw py::value_error(std::string(where) + ": " + name +
                          " length and width must be positive, got " + format_value(a.at(3)) +
                          ", " + format_value(a.at(4)));
  }
  return OrientedBox::make(a.at(0), a.at(1), a.at(2), a.at(3), a.at(4));
}

}  // namespace

void init_footprint(py::module_& m) {
  m.def(
      "boxes_overlap",
      [](const py::handle& a, const py::handle& b) {
        return boxes_overlap(to_box(a, "boxes_overlap()", "a"), to_box(b, "boxes_overlap()", "b"));
      },
      py::arg("a"), py::arg("b"),
      "True when two oriented boxes (cx, cy, yaw, length, width) overlap or touch (separating "
      "axes).");
  m.def(
      "box_meets_segment",
      [](const py::handle& box, const py::handle& p, const py::handle& q) {
        const auto pa = as_array(p, "box_meets_segment()", "p", {2});
        const auto qa = as_array(q, "box_meets_segment()", "q", {2});
        return box_meets_segment(to_box(box, "box_meets_segment()", "box"),
                                 Point2(pa.at(0), pa.at(1)), Point2(qa.at(0), qa.at(1)));
      },
      py::arg("box"), py::arg("p"), py::arg("q"),
      "True when the segment [p, q] meets the box (cx, cy, yaw, length, width).");
  m.def(
      "end_circles",
      [](double clearance, double half_length, double half_width) {
        const EndCircles e = end_circles(clearance, half_length, half_width);
        py::dict out;
        out["contact"] = e.contact;
        out["clear"] = e.clear;
        out["offset"] = e.offset;
        out["radius"] = e.radius;
        return out;
      },
      py::arg("clearance"), py::arg("half_length"), py::arg("half_width"),
      "What a clearance at a box's centre leaves to check: {contact, clear, offset, radius} of "
      "the two end circles (the planner's curb / object contact check).");
  m.def(
      "drive_contacts",
      [](const Scenario& scenario, const py::handle& t, const py::handle& states,
         const VehicleParams& vehicle, double ttc_horizon_s, double stop_speed_mps) {
        const auto ta = as_array(t, "drive_contacts()", "t", {-1});
        const auto sa = as_array(states, "drive_contacts()", "states", {ta.shape(0), kStateDim});
        std::vector<double> tv(ta.data(), ta.data() + ta.shape(0));
        std::vector<VehicleState> sv(static_cast<size_t>(ta.shape(0)));
        for (py::ssize_t i = 0; i < ta.shape(0); ++i) {
          sv[i] = {sa.at(i, 0), sa.at(i, 1), sa.at(i, 2), sa.at(i, 3), sa.at(i, 4), sa.at(i, 5)};
        }
        DriveContacts c;
        {
          py::gil_scoped_release release;
          c = drive_contacts(scenario, tv, sv, vehicle, ttc_horizon_s, stop_speed_mps);
        }
        const py::ssize_t n = static_cast<py::ssize_t>(tv.size());
        py::array_t<bool> curb(n), object(n);
        py::array_t<double> ttc(n);
        for (py::ssize_t i = 0; i < n; ++i) {
          curb.mutable_at(i) = c.curb[i] != 0;
          object.mutable_at(i) = c.object[i] != 0;
          ttc.mutable_at(i) = c.ttc_s[i];
        }
        py::array_t<int> users({static_cast<py::ssize_t>(c.users.size()), py::ssize_t{2}});
        for (size_t k = 0; k < c.users.size(); ++k) {
          users.mutable_at(k, 0) = c.users[k].step;
          users.mutable_at(k, 1) = c.users[k].user;
        }
        py::dict out;
        out["curb"] = curb;
        out["object"] = object;
        out["user_contacts"] = users;
        out["ttc_s"] = ttc;
        return out;
      },
      py::arg("scenario"), py::arg("t"), py::arg("states"), py::arg("vehicle"),
      py::arg("ttc_horizon_s") = 3.0, py::arg("stop_speed_mps") = 0.05,
      "Contacts of a drive (times t (T,), rear-axle states (T, 6)) with the scenario, the ego as "
      "its rectangle: curb (T,) meets a road boundary, object (T,) overlaps a static object, "
      "user_contacts (K, 2) [sample, road_users index] pairs of overlapping boxes (road users at "
      "their recorded state then), ttc_s (T,) the time to collision at constant velocity within "
      "ttc_horizon_s (inf: none; not while standing, nor for users behind the rear bumper).");
}
