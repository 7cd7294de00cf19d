// Conversion of a Python state argument (VehicleState or array-like) to VehicleState.
#pragma once

#include "common.hpp"

namespace dse::bindings {

/// Accepts a VehicleState, or an array of 4 (x, y, yaw, v) or 6 (x, y, yaw, v, a, steer)
/// numbers. Raises ValueError naming `where` and the bad entry.
inline VehicleState to_state(const py::handle& obj, const char* where) {
  if (py::isinstance<VehicleState>(obj)) {
    VehicleState s = obj.cast<VehicleState>();
    validate_state(s, where);
    return s;
  }
  py::array arr = py::array::ensure(obj);
  const py::ssize_t n = arr ? arr.size() : 0;
  if (!arr || arr.ndim() != 1 || (n != 4 && n != 6)) {
    throw py::value_error(std::string(where) +
                          ": state must be a VehicleState or an array of 4 (x, y, yaw, v) or 6 "
                          "(x, y, yaw, v, a, steer) numbers");
  }
  const auto a = as_array(obj, where, "state", {n});
  VehicleState s{
      a.at(0), a.at(1), a.at(2), a.at(3), n == 6 ? a.at(4) : 0.0, n == 6 ? a.at(5) : 0.0};
  validate_state(s, where);
  return s;
}

}  // namespace dse::bindings
