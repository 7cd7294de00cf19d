#include "dse/check.hpp"

#include <cmath>
#include <stdexcept>

#include "dse/types.hpp"

namespace dse {

namespace {
[[noreturn]] void fail(std::string_view where, std::string_view field, std::string_view rule,
                       const std::string& value) {
  std::string message;
  message.append(where).append(": ").append(field).append(" must ").append(rule);
  message.append(", got ").append(value);
  throw std::invalid_argument(message);
}
}  // namespace

void require(bool ok, std::string_view where, std::string_view field, std::string_view rule,
             double value) {
  if (!ok || !std::isfinite(value)) fail(where, field, rule, format_value(value));
}

void require_int(bool ok, std::string_view where, std::string_view field, std::string_view rule,
                 long long value) {
  if (!ok) fail(where, field, rule, std::to_string(value));
}

std::string theta_error(const Eigen::Ref<const Eigen::VectorXd>& theta, std::string_view name) {
  std::string why;
  if (theta.size() != kNumFeatures) {
    why.append(name).append(" must have ").append(std::to_string(kNumFeatures));
    why.append(" entries, got ").append(std::to_string(theta.size()));
    return why;
  }
  for (int i = 0; i < kNumFeatures; ++i) {
    if (!std::isfinite(theta[i]) || theta[i] < 0.0) {
      why.append(name).append("[").append(std::to_string(i)).append("] (");
      why.append(feature_names()[i]).append(") must be finite and >= 0, got ");
      why.append(format_value(theta[i]));
      return why;
    }
    if (theta[i] > kThetaMax) {
      why.append(name).append("[").append(std::to_string(i)).append("] (");
      why.append(feature_names()[i]).append(") must be <= ").append(format_value(kThetaMax));
      why.append(" (rewards are summed in float arithmetic), got ");
      why.append(format_value(theta[i]));
      return why;
    }
  }
  return why;
}

void check_theta(const Eigen::Ref<const Eigen::VectorXd>& theta, std::string_view where,
                 std::string_view name) {
  std::string why = theta_error(theta, name);
  if (!why.empty()) throw std::invalid_argument(std::string(where) + ": " + why);
}

void check_coordinate(double x, double y, std::string_view where) {
  if (std::abs(x) <= kMaxCoordinateM && std::abs(y) <= kMaxCoordinateM) return;
  std::string message(where);
  message.append(" = (").append(format_value(x)).append(", ").append(format_value(y));
  message.append(") is farther than ").append(format_value(kMaxCoordinateM));
  message.append(" m from the origin in x or y: the planner's float32 states would round it by ");
  message.append("more than 4 mm; recentre the map (subtract an origin from every coordinate)");
  throw std::invalid_argument(message);
}

}  // namespace dse
