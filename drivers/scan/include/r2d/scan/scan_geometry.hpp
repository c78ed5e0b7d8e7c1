// Geometry and timing of one UTM-30LX scan, from the values the sensor reports in PP.
//
// Frame convention (sensor frame): z up, x straight ahead (the AFRT step), steps counted
// anticlockwise seen from above (spec p.5), so step AFRT-k points to the right (-y) and AFRT+k
// to the left (+y). The scan plane is the sensor's x-y plane.
//
// Below the driver and the calibration, which both use it: the standard library only (no Eigen;
// calib/scan_geometry.hpp adds the beam direction as an Eigen vector).
#pragma once

#include "r2d/common/result.hpp"

#include <cstdint>
#include <functional>
#include <string_view>

namespace r2d::scan {

/// The values of PP that define the geometry (the capture's values as defaults).
struct PpValues {
    std::int32_t dmin_mm = 23;
    std::int32_t dmax_mm = 60000;
    std::int32_t ares = 1440;   ///< steps per full turn
    std::int32_t amin = 0;      ///< first measurable step
    std::int32_t amax = 1080;   ///< last measurable step
    std::int32_t afrt = 540;    ///< step pointing straight ahead (+x)
    std::int32_t scan_rpm = 2400;
};

class ScanGeometry {
public:
    /// Validates `pp` (ARES > 0, 0 <= AMIN <= AFRT <= AMAX, AMAX-AMIN < ARES, SCAN > 0,
    /// 0 < DMIN < DMAX) and builds the geometry; the error text names the offending key.
    [[nodiscard]] static Result<ScanGeometry> from_pp(const PpValues& pp);

    /// Reads DMIN, DMAX, ARES, AMIN, AMAX, AFRT, SCAN through `lookup` (returns the PP value
    /// text for a key, empty when absent), e.g. from a decoded PP reply.
    [[nodiscard]] static Result<ScanGeometry> from_pp(
        const std::function<std::string_view(std::string_view key)>& lookup);

    /// The UTM-30LX of the capture (firmware P.1.05).
    [[nodiscard]] static ScanGeometry utm30lx();

    [[nodiscard]] const PpValues& pp() const noexcept { return pp_; }
    [[nodiscard]] std::int32_t first_step() const noexcept { return pp_.amin; }
    [[nodiscard]] std::int32_t last_step() const noexcept { return pp_.amax; }
    [[nodiscard]] std::int32_t step_count() const noexcept { return pp_.amax - pp_.amin + 1; }

    /// Beam angle of `step` about the sensor z axis: (step - AFRT) * 2*pi / ARES, radians. The
    /// beam's unit direction in the sensor frame is (cos a, sin a, 0).
    [[nodiscard]] double angle_rad(double step) const noexcept;

    /// One motor revolution: 60 / SCAN seconds (25 ms at 2400 rpm).
    [[nodiscard]] double scan_period_s() const noexcept { return scan_period_s_; }
    /// Time between two adjacent steps: scan period / ARES (17.36 us on the UTM-30LX).
    [[nodiscard]] double step_period_s() const noexcept { return scan_period_s_ / pp_.ares; }
    /// Firing time of `step` after step 0: step * period / ARES (step 1080: 18.75 ms).
    [[nodiscard]] double step_time_offset_s(double step) const noexcept {
        return step * step_period_s();
    }
    /// The same in nanoseconds, rounded to the nearest.
    [[nodiscard]] std::int64_t step_time_offset_ns(double step) const noexcept;
    /// Time of the sensor's rear (-180 deg) relative to step 0; negative (-3.125 ms on the
    /// UTM-30LX). urg_node reads the scan timestamp as this instant (reference §6.2).
    [[nodiscard]] double rear_time_offset_s() const noexcept {
        return step_time_offset_s(pp_.afrt - pp_.ares / 2.0);
    }

    /// A copy whose scan period is `period_s` instead of 60/SCAN, for a motor that does not run
    /// at exactly its nominal speed (25.05 ms is typical).
    [[nodiscard]] ScanGeometry with_scan_period_s(double period_s) const;

private:
    explicit ScanGeometry(const PpValues& pp);
    PpValues pp_;
    double scan_period_s_;
};

}  // namespace r2d::scan
