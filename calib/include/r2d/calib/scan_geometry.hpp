// The scan geometry as the calibration and the simulator use it: drivers/scan's ScanGeometry
// and PpValues under their calib names, and each beam's direction as an Eigen vector.
#pragma once

#include "r2d/scan/scan_geometry.hpp"

#include <Eigen/Core>

#include <cmath>

namespace r2d::calib {

using scan::PpValues;
using scan::ScanGeometry;

/// Unit beam direction of `step` in the sensor frame: (cos a, sin a, 0), a = angle_rad(step).
[[nodiscard]] inline Eigen::Vector3d beam_direction(const ScanGeometry& geometry, double step) noexcept {
    const double a = geometry.angle_rad(step);
    return {std::cos(a), std::sin(a), 0.0};
}

}  // namespace r2d::calib
