// The calibration's data model: one 360° sweep of the rig, scan by scan, every ray with its own
// time and the pan angle (and its uncertainty) at that time. Produced by the daemon's pipeline
// (rays joined with the PTU's pan model), by the simulator's sweep synthesiser, or read from a
// sweep file; consumed by every estimator. Eigen only: no I/O.
#pragma once

#include "r2d/calib/scan_geometry.hpp"
#include "r2d/common/result.hpp"

#include <Eigen/Core>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace r2d::calib {

/// One scan of a sweep: what is common to its rays.
struct SweepScan {
    std::uint64_t seq = 0;   ///< scan counter of the source (gaps show lost scans)
    double stamp_s = 0.0;    ///< the scan's timestamp (step 0) on the host clock, s after Sweep::epoch_ns
};

/// A sweep stored scan-major as a dense grid: ray (scan s, step i) is at index
/// s * steps_per_scan() + (i - geometry.first_step()). Every step of every scan has a slot; a slot
/// without a usable return has range_m = NaN (error codes, clusters the source did not send).
///
/// Per ray: range_m is the reading as the sensor reported it (before δρ), time_s the ray's firing
/// time on the host clock (s after epoch_ns) as the source knows it, pan_rad the pan angle at that
/// time — unwrapped, continuous over the whole sweep, so a 360° sweep spans 2π — with its 1σ
/// uncertainty, tilt_rad the commanded tilt at that time.
struct Sweep {
    ScanGeometry geometry = ScanGeometry::utm30lx();
    std::int64_t epoch_ns = 0;  ///< host time (CLOCK_MONOTONIC ns) that time_s counts from
    std::vector<SweepScan> scans;
    Eigen::ArrayXd range_m;
    Eigen::Array<std::uint16_t, Eigen::Dynamic, 1> intensity;
    Eigen::ArrayXd time_s;
    Eigen::ArrayXd pan_rad;
    Eigen::ArrayXd pan_sigma_rad;
    Eigen::ArrayXd tilt_rad;
    /// Whether every scan's time holds to well under a millisecond: the source's clock model
    /// had settled (a UTM-30LX's whole-millisecond stamps are pinned, its timer's drift known).
    /// Times that are not can be off by a varying fraction of a millisecond, which a timing
    /// offset δt estimated across pan speeds would take in several times over: estimators hold δt.
    bool scan_times_settled = true;

    [[nodiscard]] Eigen::Index steps_per_scan() const noexcept { return geometry.step_count(); }
    [[nodiscard]] Eigen::Index scan_count() const noexcept { return static_cast<Eigen::Index>(scans.size()); }
    [[nodiscard]] Eigen::Index ray_count() const noexcept { return scan_count() * steps_per_scan(); }
    [[nodiscard]] Eigen::Index index(Eigen::Index scan, std::int32_t step) const noexcept {
        return scan * steps_per_scan() + (step - geometry.first_step());
    }
    /// Nominal beam angle θ of `step` (0 = centreline), radians.
    [[nodiscard]] double theta_rad(std::int32_t step) const noexcept { return geometry.angle_rad(step); }
    /// Whether ray `k` carries a usable reading (finite range > 0, finite time and pan).
    [[nodiscard]] bool valid(Eigen::Index k) const noexcept;

    /// Allocates the per-ray arrays for `scan_count` scans (ranges NaN, the rest zero) and
    /// `scans` default entries.
    void resize(Eigen::Index scan_count);
    /// Appends the scans of `other` (same geometry and epoch), e.g. to join two half-sweeps.
    void append(const Sweep& other);

    /// dφ/dt per ray (rad/s), one value per scan from the centre rays of its neighbours: what a
    /// latency δt does to the pan angle is −δt·dφ/dt. Zero for a sweep of fewer than 2 scans.
    [[nodiscard]] Eigen::ArrayXd pan_rate_rad_per_s() const;

    /// Checks the invariants every estimator relies on: array sizes match the grid, scan stamps
    /// and ray times are finite, the centre rays' pan is monotonic scan to scan (either direction), sigmas
    /// are finite and >= 0, ranges are NaN or finite and > 0. The error is the first violation,
    /// naming the array and the ray.
    [[nodiscard]] Result<> check() const;

private:
    [[nodiscard]] std::optional<std::string> first_violation() const;
};

/// The two halves of a sweep (the paper's Algorithm 1, "Separate"): scan_front holds the scans whose
/// centre ray (step AFRT) lies in the first 180° of pan travel from the sweep's first centre ray,
/// scan_followed those in the next 180°. Whole scans are assigned, so every symmetric ray pair stays
/// within one half; scans beyond 360° of travel are in neither. Indices are scan indices, in order.
struct SweepHalves {
    std::vector<Eigen::Index> front;
    std::vector<Eigen::Index> followed;
    double travel_rad = 0.0;  ///< |pan| travelled between the first and last centre rays
};
[[nodiscard]] SweepHalves separate(const Sweep& sweep);

/// All scan indices 0..n-1 (a whole sweep as one set).
[[nodiscard]] std::vector<Eigen::Index> all_scans(const Sweep& sweep);

}  // namespace r2d::calib
