// The calibration tests name the simulator's reference scenes test::..., and share kNaN and head().
#pragma once

#include "r2d/sim/reference_scenes.hpp"

#include <limits>

namespace r2d::calib::test {
using namespace r2d::sim::reference;

/// A missing or undefined figure, as the estimators report one.
inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

/// The first `n` scans of a sweep.
inline Sweep head(const Sweep& sweep, Eigen::Index n) {
    Sweep out;
    out.geometry = sweep.geometry;
    out.epoch_ns = sweep.epoch_ns;
    out.resize(n);
    const Eigen::Index rays = n * sweep.steps_per_scan();
    for (Eigen::Index s = 0; s < n; ++s) out.scans[static_cast<std::size_t>(s)] = sweep.scans[static_cast<std::size_t>(s)];
    out.range_m = sweep.range_m.head(rays);
    out.intensity = sweep.intensity.head(rays);
    out.time_s = sweep.time_s.head(rays);
    out.pan_rad = sweep.pan_rad.head(rays);
    out.pan_sigma_rad = sweep.pan_sigma_rad.head(rays);
    out.tilt_rad = sweep.tilt_rad.head(rays);
    return out;
}
}  // namespace r2d::calib::test
