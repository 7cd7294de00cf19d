#include "dse/vehicle_model.hpp"

#include "dse/check.hpp"

namespace dse {

void VehicleParams::validate() const {
  auto require = [](bool ok, const char* field, const char* rule, double value) {
    dse::require(ok, "VehicleParams", field, rule, value);
  };
  require(wheelbase_m > 0.0, "wheelbase_m", "be positive", wheelbase_m);
  require(length_m > 0.0, "length_m", "be positive", length_m);
  require(width_m > 0.0, "width_m", "be positive", width_m);
  require(length_m >= width_m, "length_m", "be >= width_m (the footprint's long axis)", length_m);
  require(max_steer_rad > 0.0 && max_steer_rad < M_PI_2, "max_steer_rad", "be in (0, pi/2)",
          max_steer_rad);
  require(max_steer_rate_radps > 0.0, "max_steer_rate_radps", "be positive", max_steer_rate_radps);
  require(min_accel_mps2 < 0.0, "min_accel_mps2", "be negative", min_accel_mps2);
  require(max_accel_mps2 > 0.0, "max_accel_mps2", "be positive", max_accel_mps2);
  require(max_jerk_mps3 > 0.0, "max_jerk_mps3", "be positive", max_jerk_mps3);
  require(sample_jerk_mps3 > 0.0 && sample_jerk_mps3 <= max_jerk_mps3, "sample_jerk_mps3",
          "be in (0, max_jerk_mps3]", sample_jerk_mps3);
  require(sample_lat_accel_mps2 > 0.0, "sample_lat_accel_mps2", "be positive",
          sample_lat_accel_mps2);
  require(max_lat_accel_mps2 >= sample_lat_accel_mps2, "max_lat_accel_mps2",
          "be >= sample_lat_accel_mps2", max_lat_accel_mps2);
}

}  // namespace dse
