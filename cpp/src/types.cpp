#include "dse/types.hpp"

#include <cmath>
#include <sstream>
#include <stdexcept>

namespace dse {

std::string format_value(double value) {
  if (std::isnan(value)) return "nan";
  if (std::isinf(value)) return value > 0 ? "inf" : "-inf";
  std::ostringstream out;
  out << value;
  return out.str();
}

void validate_state(const VehicleState& state, const std::string& where) {
  const std::pair<const char*, double> fields[] = {{"x", state.x},     {"y", state.y},
                                                   {"yaw", state.yaw}, {"v", state.v},
                                                   {"a", state.a},     {"steer", state.steer}};
  for (const auto& [name, value] : fields) {
    if (!std::isfinite(value)) {
      throw std::invalid_argument(where + ": state." + name + " must be finite, got " +
                                  format_value(value));
    }
  }
  if (state.v < 0.0) {
    throw std::invalid_argument(where + ": state.v must be >= 0, got " + format_value(state.v));
  }
}

}  // namespace dse
