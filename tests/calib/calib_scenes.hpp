// The calibration tests name the simulator's reference scenes test::..., and share kNaN.
#pragma once

#include "r2d/sim/reference_scenes.hpp"

#include <limits>

namespace r2d::calib::test {
using namespace r2d::sim::reference;

/// A missing or undefined figure, as the estimators report one.
inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
}  // namespace r2d::calib::test
