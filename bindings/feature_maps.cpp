#include "dse/feature_maps.hpp"

#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include "common.hpp"

namespace py = pybind11;
using namespace dse;

void init_feature_maps(py::module_& m) {
  py::class_<FeatureMapParams>(m, "FeatureMapParams", "Raster window parameters.")
      .def(py::init<>())
      .def_readwrite("resolution_m", &FeatureMapParams::resolution_m)
      .def_readwrite("size_m", &FeatureMapParams::size_m)
      .def_readwrite("look_ahead_m", &FeatureMapParams::look_ahead_m)
      .def_readwrite("recentre_distance_m", &FeatureMapParams::recentre_distance_m)
      .def_readwrite("route_behind_m", &FeatureMapParams::route_behind_m)
      .def_readwrite("route_ahead_m", &FeatureMapParams::route_ahead_m)
      .def("validate", &FeatureMapParams::validate)
      .def("__repr__", [](const FeatureMapParams& p) {
        return "FeatureMapParams(resolution_m=" + format_value(p.resolution_m) +
               ", size_m=" + format_value(p.size_m) +
               ", look_ahead_m=" + format_value(p.look_ahead_m) +
               ", recentre_distance_m=" + format_value(p.recentre_distance_m) + ")";
      });

  m.attr("MAP_CHANNELS") = map_channel_names();

  py::class_<FeatureMaps>(m, "FeatureMaps",
                          "The planner's local rasters (read-only view for plots and checks).")
      .def_property_readonly("cells", &FeatureMaps::cells, "cells per side")
      .def_property_readonly("resolution_m",
                             [](const FeatureMaps& f) { return f.params().resolution_m; })
      .def_property_readonly(
          "origin", [](const FeatureMaps& f) { return py::make_tuple(f.origin_x(), f.origin_y()); },
          "world (x, y) of the window's lower-left corner")
      .def_property_readonly("built", &FeatureMaps::built)
      .def_property_readonly("build_ms", &FeatureMaps::build_ms, "last build's wall time, ms")
      .def_property_readonly("builds", &FeatureMaps::builds, "builds so far")
      .def(
          "channel",
          [](const FeatureMaps& f, const std::string& name) {
            const auto& names = map_channel_names();
            const auto it = std::find(names.begin(), names.end(), name);
            if (it == names.end()) {
              throw py::value_error("FeatureMaps.channel(): unknown channel '" + name +
                                    "', expected one of MAP_CHANNELS");
            }
            const cv::Mat img = f.channel(static_cast<int>(it - names.begin()));
            py::array_t<float> out({img.rows, img.cols});
            std::memcpy(out.mutable_data(), img.ptr<float>(), sizeof(float) * img.total());
            return out;
          },
          py::arg("name"),
          "One channel as a (cells, cells) float32 copy; row i is y = origin_y + (i + 0.5) * res.")
      .def(
          "sample",
          [](const FeatureMaps& f, double x, double y) -> py::object {
            float out[kNumChannels];
            if (!f.sample(x, y, out)) return py::none();
            return py::array_t<float>(kNumChannels, out);
          },
          py::arg("x"), py::arg("y"),
          "Bilinear sample of all channels at (x, y) as (9,) float32, or None outside.");
}
