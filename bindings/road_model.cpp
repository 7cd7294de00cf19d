#include "dse/road_model.hpp"

#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include "common.hpp"

namespace py = pybind11;
using namespace dse;

void init_road_model(py::module_& m) {
  py::class_<Lane>(m, "Lane", "A directed lane: centreline, width, speed limit, links.")
      .def(py::init([](int id, Polyline centerline, double width_m, double speed_limit_mps,
                       std::vector<int> successors, std::optional<int> left,
                       std::optional<int> right) {
             return Lane{
                 id,   std::move(centerline), width_m, speed_limit_mps, std::move(successors), left,
                 right};
           }),
           py::arg("id"), py::arg("centerline"), py::arg("width_m") = 3.5,
           py::arg("speed_limit_mps") = 13.89, py::arg("successors") = std::vector<int>{},
           py::arg("left") = py::none(), py::arg("right") = py::none())
      .def_readwrite("id", &Lane::id)
      .def_readwrite("centerline", &Lane::centerline)
      .def_readwrite("width_m", &Lane::width_m)
      .def_readwrite("speed_limit_mps", &Lane::speed_limit_mps)
      .def_readwrite("successors", &Lane::successors)
      .def_readwrite("left", &Lane::left)
      .def_readwrite("right", &Lane::right)
      .def("__repr__", [](const Lane& l) {
        return "Lane(id=" + std::to_string(l.id) +
               ", length=" + format_value(l.centerline.length()) +
               " m, width_m=" + format_value(l.width_m) + ")";
      });

  py::class_<Boundary>(m, "Boundary", "A road boundary (curb) polyline.")
      .def(py::init([](int id, Polyline points) {
             return Boundary{id, std::move(points)};
           }),
           py::arg("id"), py::arg("points"))
      .def_readwrite("id", &Boundary::id)
      .def_readwrite("points", &Boundary::points);

  py::enum_<LightState>(m, "LightState")
      .value("GREEN", LightState::kGreen)
      .value("YELLOW", LightState::kYellow)
      .value("RED", LightState::kRed);

  py::class_<TrafficLight>(m, "TrafficLight",
                           "Fixed-time light: green [0, green), yellow, then red, of t + offset.")
      .def(py::init([](double cycle_s, double offset_s, double green_s, double yellow_s) {
             TrafficLight l{cycle_s, offset_s, green_s, yellow_s};
             l.validate("TrafficLight()");
             return l;
           }),
           py::arg("cycle_s") = 60.0, py::arg("offset_s") = 0.0, py::arg("green_s") = 30.0,
           py::arg("yellow_s") = 3.0)
      .def_readwrite("cycle_s", &TrafficLight::cycle_s)
      .def_readwrite("offset_s", &TrafficLight::offset_s)
      .def_readwrite("green_s", &TrafficLight::green_s)
      .def_readwrite("yellow_s", &TrafficLight::yellow_s)
      .def("state_at", &TrafficLight::state_at, py::arg("time_s"));

  py::class_<StopLine>(m, "StopLine", "A stop line across a lane at arc length s_m.")
      .def(py::init([](int id, int lane, double s_m, std::optional<TrafficLight> light) {
             return StopLine{id, lane, s_m, light};
           }),
           py::arg("id"), py::arg("lane"), py::arg("s_m"), py::arg("light") = py::none())
      .def_readwrite("id", &StopLine::id)
      .def_readwrite("lane", &StopLine::lane)
      .def_readwrite("s_m", &StopLine::s_m)
      .def_readwrite("light", &StopLine::light)
      .def("state_at", &StopLine::state_at, py::arg("time_s"));

  py::class_<StaticObject>(m, "StaticObject", "A static object as an oriented box.")
      .def(py::init([](int id, double x, double y, double yaw, double length_m, double width_m) {
             return StaticObject{id, x, y, yaw, length_m, width_m};
           }),
           py::arg("id"), py::arg("x"), py::arg("y"), py::arg("yaw") = 0.0,
           py::arg("length_m") = 4.5, py::arg("width_m") = 1.8)
      .def_readwrite("id", &StaticObject::id)
      .def_readwrite("x", &StaticObject::x)
      .def_readwrite("y", &StaticObject::y)
      .def_readwrite("yaw", &StaticObject::yaw)
      .def_readwrite("length_m", &StaticObject::length_m)
      .def_readwrite("width_m", &StaticObject::width_m)
      .def("corners", &StaticObject::corners, "The four corners, counter-clockwise.");

  py::class_<RoadModel>(m, "RoadModel", "Lanes, boundaries, stop lines and static objects.")
      .def(py::init<std::vector<Lane>, std::vector<Boundary>, std::vector<StopLine>,
                    std::vector<StaticObject>>(),
           py::arg("lanes"), py::arg("boundaries") = std::vector<Boundary>{},
           py::arg("stop_lines") = std::vector<StopLine>{},
           py::arg("objects") = std::vector<StaticObject>{})
      .def_property_readonly("lanes", &RoadModel::lanes)
      .def_property_readonly("boundaries", &RoadModel::boundaries)
      .def_property_readonly("stop_lines", &RoadModel::stop_lines)
      .def_property_readonly("objects", &RoadModel::objects)
      .def("lane", &RoadModel::lane, py::arg("id"), "The lane with this id (IndexError if none).",
           py::return_value_policy::copy)
      .def("has_lane", &RoadModel::has_lane, py::arg("id"))
      .def(
          "nearest_lane",
          [](const RoadModel& r, const Point2& p) {
            FrenetPoint f;
            const int id = r.nearest_lane(p, &f);
            return py::make_tuple(id, f);
          },
          py::arg("point"), "(lane id, FrenetPoint) of the lane whose centreline is nearest.");

  py::class_<Route>(m, "Route", "The route lanes concatenated into one centreline.")
      .def(py::init<const RoadModel&, std::vector<int>>(), py::arg("road"), py::arg("lane_ids"))
      .def_property_readonly("centerline", &Route::centerline)
      .def_property_readonly("lane_ids", &Route::lane_ids)
      .def_property_readonly("length", &Route::length)
      .def_property_readonly("lane_starts", &Route::lane_starts)
      .def("project", &Route::project, py::arg("point"))
      .def("reference_speed", &Route::reference_speed, py::arg("s"),
           "Reference speed at arc length s, m/s (the planner's route has its profile computed)")
      .def(
          "stop_line_s",
          [](const Route& r) {
            std::vector<double> s;
            for (const auto& st : r.stop_lines()) s.push_back(st.s_m);
            return s;
          },
          "Route arc length of each stop line on the route, sorted.");
}
