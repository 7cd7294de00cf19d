#include "dse/features.hpp"

#include <pybind11/stl.h>

#include "common.hpp"
#include "dse/check.hpp"

namespace py = pybind11;
using namespace dse;

void init_features(py::module_& m) {
  m.attr("NUM_FEATURES") = kNumFeatures;
  m.attr("FEATURE_NAMES") = feature_names();
  m.attr("FEATURE_DEFINITION_VERSION") = kFeatureDefinitionVersion;
  m.attr("THETA_MAX") = kThetaMax;
  m.def("default_theta", &default_theta, "The hand-tuned baseline weights (15,) for raw features.");
  py::class_<FeatureParams>(m, "FeatureParams", "Constants of the 15 PI features (README).")
      .def(py::init<>())
      .def_readwrite("discount_per_s", &FeatureParams::discount_per_s)
      .def_readwrite("proximity_sigma_m", &FeatureParams::proximity_sigma_m)
      .def_readwrite("stop_sigma_m", &FeatureParams::stop_sigma_m)
      .def_readwrite("curb_margin_m", &FeatureParams::curb_margin_m)
      .def_readwrite("overshoot_deadband_m", &FeatureParams::overshoot_deadband_m)
      .def_readwrite("space_min_m", &FeatureParams::space_min_m)
      .def_readwrite("headway_s", &FeatureParams::headway_s)
      .def_readwrite("progress_fraction", &FeatureParams::progress_fraction)
      .def_readwrite("stop_standoff_m", &FeatureParams::stop_standoff_m)
      .def_readwrite("max_route_offset_m", &FeatureParams::max_route_offset_m)
      .def_readwrite("ref_lat_accel_mps2", &FeatureParams::ref_lat_accel_mps2)
      .def_readwrite("ref_decel_mps2", &FeatureParams::ref_decel_mps2)
      .def_readwrite("ref_accel_mps2", &FeatureParams::ref_accel_mps2)
      .def_readwrite("follow_decel_mps2", &FeatureParams::follow_decel_mps2)
      .def_readwrite("follow_gap_m", &FeatureParams::follow_gap_m)
      .def("validate", &FeatureParams::validate)
      .def("__repr__", [](const FeatureParams& p) {
        return "FeatureParams(discount_per_s=" + format_value(p.discount_per_s) +
               ", proximity_sigma_m=" + format_value(p.proximity_sigma_m) +
               ", curb_margin_m=" + format_value(p.curb_margin_m) +
               ", progress_fraction=" + format_value(p.progress_fraction) + ")";
      });
  py::enum_<InvalidReason>(m, "InvalidReason", py::arithmetic(), "Bits of invalid_reason.")
      .value("VALID", kValid)
      .value("CURB_CONTACT", kCurbContact)
      .value("OBJECT_CONTACT", kObjectContact)
      .value("RED_LIGHT", kRedLight)
      .value("LAT_ACCEL_LIMIT", kLatAccelLimit)
      .value("OFF_MAP", kOffMap)
      .value("NOT_EVALUATED", kNotEvaluated)
      .value("ROAD_USER_CONTACT", kRoadUserContact);
}
