// One way to check user input: parameters and reward weights. Every check throws
// std::invalid_argument with a message that names where, the field, the rule and the value:
// "<where>: <field> must <rule>, got <value>" (CONVENTIONS.md, errors in two tiers).
#pragma once

#include <Eigen/Core>
#include <string>
#include <string_view>

namespace dse {

/// Throws "<where>: <field> must <rule>, got <value>" unless `ok` holds and `value` is finite
/// (a NaN fails every rule, whatever `ok` says).
void require(bool ok, std::string_view where, std::string_view field, std::string_view rule,
             double value);
/// The same for integer fields (counts, thread numbers): no finiteness test, the value printed
/// as an integer.
void require_int(bool ok, std::string_view where, std::string_view field, std::string_view rule,
                 long long value);

/// The largest |x| or |y| (m) of a scenario's map, ego and road users. The planner's states
/// and features are float32 (7 significant digits): at 1e5 m a position is rounded by up to
/// 4 mm, at 1e7 m by 0.5 m (route s shifted by 0.3 m was measured there). Maps in UTM or other
/// geographic coordinates must be recentred (subtract an origin) before they are written.
inline constexpr double kMaxCoordinateM = 1e5;

/// Throws std::invalid_argument "<where> = (x, y) is farther than 1e+05 m from the origin ..."
/// when |x| or |y| exceeds kMaxCoordinateM.
void check_coordinate(double x, double y, std::string_view where);

/// The largest reward weight the planner accepts. Rewards are sums of theta_i * f_i in float
/// arithmetic (max 3.4e38): a weight above it (1e39, 1e308) is inf as a float and turns rewards
/// into NaN. 1e20 lies above every weight training can produce (exp(LOG_THETA_CLAMP = 25) over
/// the smallest feature scale 1e-9: 7.2e19), and with it a sum over 15 features stays finite
/// for features up to 1e17 (the recorded NGSIM buffer's largest is below 2e3).
inline constexpr double kThetaMax = 1e20;

/// Why `theta` is no usable weight vector, or "" when it is: 15 entries, each finite, >= 0 and
/// <= kThetaMax.
/// The reason reads "<name> must have 15 entries, got 14" or
/// "<name>[3] (lat_acceleration) must be finite and >= 0, got -1". Allocates only on failure.
std::string theta_error(const Eigen::Ref<const Eigen::VectorXd>& theta,
                        std::string_view name = "theta");
/// Throws "<where>: " + theta_error(theta, name) when theta is not usable.
void check_theta(const Eigen::Ref<const Eigen::VectorXd>& theta, std::string_view where,
                 std::string_view name = "theta");

}  // namespace dse
