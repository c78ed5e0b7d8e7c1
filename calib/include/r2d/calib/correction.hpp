// Correction: raw rays plus an installation (and the pan angle of every ray) to 3D points in the
// pan frame, vectorised. The daemon runs this on every scan; the estimators and r2dcalib on
// sweeps. The result equals rig_model's point_in_pan ray by ray (to rounding: ~1e-14 m); the
// speed comes from computing the beam fan once per installation, one tilt rotation per distinct
// tilt, and the pan's cos/sin by angle addition from one library call per 256 rays (a short
// series for the small differences; any pan farther than 0.125 rad from the reference falls back
// to std::cos/std::sin, so arbitrary pan angles stay exact). No I/O.
#pragma once

#include "r2d/calib/rig_model.hpp"
#include "r2d/calib/sweep.hpp"

#include <Eigen/Core>

#include <cstdint>

namespace r2d::calib {

/// The fixed part of the chain for one installation and one scan geometry: the beam direction of
/// every step in M, so a ray costs a scale, a tilt and a pan rotation.
class Corrector {
public:
    Corrector(const ScanGeometry& geometry, const RigInstallation& rig);

    [[nodiscard]] const RigInstallation& installation() const noexcept { return rig_; }
    [[nodiscard]] const ScanGeometry& geometry() const noexcept { return geometry_; }

    /// One scan: column j of `points_m` is the point of step first_step + j with reading
    /// ranges_m[j] (NaN or <= 0: a NaN column), pan pan_rad[j] at the ray's true time, and
    /// commanded tilt `tilt_rad`. Sizes must equal the step count (std::invalid_argument).
    void correct_scan(const Eigen::Ref<const Eigen::ArrayXd>& ranges_m,
                      const Eigen::Ref<const Eigen::ArrayXd>& pan_rad, double tilt_rad,
                      Eigen::Ref<Eigen::Matrix3Xd> points_m) const;

    /// A whole sweep: one column per ray (NaN columns for rays without a valid reading). The pan
    /// angle of each ray is taken at its true firing time, pan_rad − δt·dφ/dt
    /// (Sweep::pan_rate_rad_per_s), so the installation's latency applies; tilt per scan (its
    /// centre ray's).
    void correct_sweep(const Sweep& sweep, Eigen::Ref<Eigen::Matrix3Xd> points_m) const;
    [[nodiscard]] Eigen::Matrix3Xd correct_sweep(const Sweep& sweep) const;

private:
    ScanGeometry geometry_;
    RigInstallation rig_;
    Eigen::Matrix3Xd beam_in_mount_;  ///< R_x(γ)·R_z(ψ)·u(θ+α) per step
};

}  // namespace r2d::calib
