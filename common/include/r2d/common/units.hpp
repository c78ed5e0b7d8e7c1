// Angle constants and conversions, in one place: radians inside the project, degrees at the
// user's edges (configuration, logs, tables), arc-seconds at the PTU's.
#pragma once

#include <numbers>

namespace r2d::units {

inline constexpr double kPi = std::numbers::pi;
inline constexpr double kDegPerRad = 180.0 / kPi;
inline constexpr double kRadPerDeg = kPi / 180.0;
inline constexpr double kArcsecPerDeg = 3600.0;

[[nodiscard]] constexpr double deg_to_rad(double deg) { return deg * kRadPerDeg; }
[[nodiscard]] constexpr double rad_to_deg(double rad) { return rad * kDegPerRad; }
[[nodiscard]] constexpr double arcsec_to_deg(double arcsec) { return arcsec / kArcsecPerDeg; }
[[nodiscard]] constexpr double deg_to_arcsec(double deg) { return deg * kArcsecPerDeg; }
[[nodiscard]] constexpr double arcsec_to_rad(double arcsec) { return deg_to_rad(arcsec_to_deg(arcsec)); }
[[nodiscard]] constexpr double rad_to_arcsec(double rad) { return deg_to_arcsec(rad_to_deg(rad)); }

}  // namespace r2d::units
