// The rig's kinematic chain (calibration.md §2.2): one range reading of the UTM-30LX, mounted on
// the PTU-D48E's tilt stage and panned about a vertical axis, to a point in the pan frame. This is
// the one forward model: the simulator casts its rays from it and the estimators invert it.
//
// Frames, innermost first:
//
//   N  the sensor's native step frame (ScanGeometry): step AFRT (540) along +x_N, steps counted
//      anticlockwise about +z_N, scan plane x_N–y_N. Beam angle a = (step − AFRT)·2π/ARES.
//   L  the LIDAR frame (§2.1), origin at the optical centre: θ = 0 is the centreline z_L, which
//      points at the ceiling along the pan axis; the scan plane is x_L–z_L; y_L is its normal.
//   M  the mount, fixed to the PTU's tilt stage. Its origin lies on the pan axis when the tilt
//      stage is at its true zero; there M coincides with H.
//   H  the PTU head: the pan-carried frame in which the tilt axis is fixed.
//   P  the pan frame: z_P is the pan axis (up), origin on it. P = R_z(φ)·H.
//
// Mounting convention N → L (fixed here, the paper's set-up): the UTM-30LX lies on its side with
// its front (step 540, +x_N) pointing up the pan axis and its top (+z_N) horizontal along +y_L:
//
//     x_L = y_N,   y_L = z_N,   z_L = x_N        (a cyclic permutation, a proper rotation)
//
// so the scan plane is vertical, θ = a exactly (θ = ScanGeometry::angle_rad(step)), and step
// 540 + k (k > 0, anticlockwise about z_N = y_L) tilts from the centreline toward +x_L:
// the native direction (cos a, sin a, 0) is (sin θ, 0, cos θ) in L. Step 0 (θ = −135°) fires
// toward −x_L and below the horizon, step 1080 toward +x_L.
//
// The chain (every rotation right-handed, angles in radians, lengths in metres):
//
//   n(θ)  = (sin θ, 0, cos θ)                               nominal beam in L
//   u     = R_y(α)·n(θ) = (sin(θ+α), 0, cos(θ+α))          bias α about y_L
//   ρ'    = ρ + δρ                                          true distance from the optical centre
//   p_M   = R_x(γ)·R_z(ψ)·(ρ'·u) + t                        mount (no separate R_y: that is α)
//   p_H   = R_k(τ + τ₀)·(p_M + ℓ) − ℓ                       tilt stage: k the tilt axis, ℓ the
//                                                           lever arm, τ₀ the tilt-zero error
//   p_P   = R_z(φ)·p_H                                      pan
//
// With every parameter zero (τ = 0) this is the paper's eq. 1: p = R_z(φ)·ρ·(sin θ, 0, cos θ).
//
// Identities the tests pin down (all exact):
//  - τ₀ (or a fixed τ) about k = ±y with γ = ψ = 0 is α: it rotates the fan within its plane; the
//    only other effect is to move the optical centre to R_k(τ₀)·(t + ℓ) − ℓ.
//  - ψ with γ = 0 and no tilt is a pan-zero shift: (ψ, t, φ) ≡ (0, R_z(−ψ)·t, φ + ψ). With the
//    §2.2 order R_x(γ)·R_z(ψ) and γ ≠ 0 it is so only to first order; estimators fix ψ = 0.
//  - t_z (no tilt) moves every point along the pan axis by t_z: a gauge.
//
// The core functions are templates on the scalar type so the estimators can differentiate them
// (Eigen's AutoDiffScalar, or a Jet); they only use +, −, ·, sin, cos and sqrt.
#pragma once

#include "r2d/calib/scan_geometry.hpp"

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <cmath>
#include <cstdint>

namespace r2d::calib {

template <typename Scalar>
using Vec3 = Eigen::Matrix<Scalar, 3, 1>;

/// The installation parameters of the rig (calibration.md §1, §2.3, §6). All zero is the ideal
/// rig of eq. 1, with the tilt axis along +y (parallel to y_L).
template <typename Scalar>
struct RigInstallationT {
    Scalar alpha_rad = Scalar(0);  ///< bias: rotation of the beam fan about y_L
    Scalar gamma_rad = Scalar(0);  ///< out-of-plane tilt of the scan plane, about x_M
    Scalar psi_rad = Scalar(0);    ///< rotation about the centreline z_L; a gauge (pan zero)
    /// Optical centre in M: offset from the pan axis (x, y) and along it (z, a gauge).
    Vec3<Scalar> t_m = Vec3<Scalar>::Zero();
    Scalar range_offset_m = Scalar(0);  ///< δρ: the true distance is the reading plus this
    /// δt: how much later the scan's timestamp is than the true firing of step 0.
    Scalar latency_s = Scalar(0);
    /// ℓ: where the mount origin sits relative to the tilt axis, in M (e.g. (0, 0, 0.05) for a
    /// payload 5 cm above the axis). Only the part perpendicular to the axis matters. The optical
    /// centre's own lever arm about the tilt axis is t_m + ℓ.
    Vec3<Scalar> tilt_lever_arm_m = Vec3<Scalar>::Zero();
    /// τ₀: the true tilt is the commanded tilt plus this.
    Scalar tilt_zero_error_rad = Scalar(0);
    /// k: direction of the tilt axis in H (normalised on use; must not be zero). +y: a positive
    /// tilt turns the centreline toward +x_L, the same sense as +α, so τ = −α brings the biased
    /// centreline back onto the pan axis. A PTU mounted the other way round is −y; a LIDAR whose
    /// scan plane contains the tilt axis is ±x (the tilt then acts like γ).
    Vec3<Scalar> tilt_axis = Vec3<Scalar>::UnitY();

    template <typename Other>
    [[nodiscard]] RigInstallationT<Other> cast() const {
        RigInstallationT<Other> o;
        o.alpha_rad = Other(alpha_rad);
        o.gamma_rad = Other(gamma_rad);
        o.psi_rad = Other(psi_rad);
        o.t_m = t_m.template cast<Other>();
        o.range_offset_m = Other(range_offset_m);
        o.latency_s = Other(latency_s);
        o.tilt_lever_arm_m = tilt_lever_arm_m.template cast<Other>();
        o.tilt_zero_error_rad = Other(tilt_zero_error_rad);
        o.tilt_axis = tilt_axis.template cast<Other>();
        return o;
    }
};
using RigInstallation = RigInstallationT<double>;

// ---- rotations applied to a vector, written out so any scalar type works -------------------

template <typename T>
[[nodiscard]] Vec3<T> rotate_x(const T& angle_rad, const Vec3<T>& v) {
    using std::cos, std::sin;
    const T c = cos(angle_rad), s = sin(angle_rad);
    return {v.x(), c * v.y() - s * v.z(), s * v.y() + c * v.z()};
}
template <typename T>
[[nodiscard]] Vec3<T> rotate_y(const T& angle_rad, const Vec3<T>& v) {
    using std::cos, std::sin;
    const T c = cos(angle_rad), s = sin(angle_rad);
    return {c * v.x() + s * v.z(), v.y(), -s * v.x() + c * v.z()};
}
template <typename T>
[[nodiscard]] Vec3<T> rotate_z(const T& angle_rad, const Vec3<T>& v) {
    using std::cos, std::sin;
    const T c = cos(angle_rad), s = sin(angle_rad);
    return {c * v.x() - s * v.y(), s * v.x() + c * v.y(), v.z()};
}
/// Rodrigues: `v` rotated by `angle_rad` about the direction `axis` (any non-zero length).
template <typename T>
[[nodiscard]] Vec3<T> rotate_about(const Vec3<T>& axis, const T& angle_rad, const Vec3<T>& v) {
    using std::cos, std::sin;
    const Vec3<T> k = axis / axis.norm();
    const T c = cos(angle_rad), s = sin(angle_rad);
    return v * c + k.cross(v) * s + k * (k.dot(v) * (T(1) - c));
}

// ---- the chain, step by step ------------------------------------------------------------------

/// Fixed rotation N → L of the mounting convention above: x_L = y_N, y_L = z_N, z_L = x_N.
[[nodiscard]] Eigen::Matrix3d lidar_from_sensor_rotation();

/// u: the unit beam direction in L for nominal beam angle θ, (sin(θ+α), 0, cos(θ+α)).
template <typename T>
[[nodiscard]] Vec3<T> beam_direction_in_lidar(const T& theta_rad, const RigInstallationT<T>& rig) {
    using std::cos, std::sin;
    const T a = theta_rad + rig.alpha_rad;
    return {sin(a), T(0), cos(a)};
}

/// A vector of L expressed in M (rotation only: R_x(γ)·R_z(ψ)·v).
template <typename T>
[[nodiscard]] Vec3<T> lidar_vector_in_mount(const Vec3<T>& v_lidar, const RigInstallationT<T>& rig) {
    return rotate_x(rig.gamma_rad, rotate_z(rig.psi_rad, v_lidar));
}

/// p_M for a reading `range_m` (as reported, before δρ) at nominal beam angle θ.
template <typename T>
[[nodiscard]] Vec3<T> point_in_mount(const T& range_m, const T& theta_rad,
                                     const RigInstallationT<T>& rig) {
    const Vec3<T> u = beam_direction_in_lidar(theta_rad, rig);
    return lidar_vector_in_mount<T>(u * (range_m + rig.range_offset_m), rig) + rig.t_m;
}

/// A point of M in H at commanded tilt `tilt_rad`: R_k(τ + τ₀)·(p + ℓ) − ℓ.
template <typename T>
[[nodiscard]] Vec3<T> mount_point_in_head(const Vec3<T>& p_mount, const T& tilt_rad,
                                          const RigInstallationT<T>& rig) {
    return rotate_about<T>(rig.tilt_axis, tilt_rad + rig.tilt_zero_error_rad,
                           p_mount + rig.tilt_lever_arm_m) -
           rig.tilt_lever_arm_m;
}
/// A direction of M in H (rotation only).
template <typename T>
[[nodiscard]] Vec3<T> mount_vector_in_head(const Vec3<T>& v_mount, const T& tilt_rad,
                                           const RigInstallationT<T>& rig) {
    return rotate_about<T>(rig.tilt_axis, tilt_rad + rig.tilt_zero_error_rad, v_mount);
}

/// The point in P of reading `range_m` at nominal beam angle θ, pan φ and commanded tilt τ.
template <typename T>
[[nodiscard]] Vec3<T> point_in_pan(const T& range_m, const T& theta_rad, const T& pan_rad,
                                   const T& tilt_rad, const RigInstallationT<T>& rig) {
    return rotate_z(pan_rad,
                    mount_point_in_head<T>(point_in_mount(range_m, theta_rad, rig), tilt_rad, rig));
}

/// A ray in P: the optical centre and the unit beam direction.
struct Ray {
    Eigen::Vector3d origin_m = Eigen::Vector3d::Zero();
    Eigen::Vector3d direction = Eigen::Vector3d::UnitZ();
};

/// The ray of nominal beam angle θ at pan φ and commanded tilt τ, from the same chain: the point
/// of reading ρ is origin_m + (ρ + δρ)·direction. The simulator casts this against its scene.
[[nodiscard]] Ray ray_in_pan(double theta_rad, double pan_rad, double tilt_rad,
                             const RigInstallation& rig);

/// The reading the sensor reports for a surface at true distance `distance_m` along a ray:
/// distance − δρ.
[[nodiscard]] inline double measured_range_m(double distance_m, const RigInstallation& rig) {
    return distance_m - rig.range_offset_m;
}
/// The reading that would place the point on `ray` at `point_m` (its projection onto the ray);
/// the inverse of point_in_pan along one ray.
[[nodiscard]] double range_along_ray_m(const Ray& ray, const Eigen::Vector3d& point_m,
                                       const RigInstallation& rig);

/// Pose of L in P at pan φ and commanded tilt τ: a reading ρ at θ is pose·((ρ + δρ)·u).
[[nodiscard]] Eigen::Isometry3d pan_from_lidar(double pan_rad, double tilt_rad,
                                               const RigInstallation& rig);
/// Pose in P of the sensor's native frame N as the installation actually turns it, α included:
/// α is a rotation about y_L = z_N, i.e. a turn of the native frame about its own z, so
/// pose·beam_direction(geometry, step) is exactly the beam of θ = angle_rad(step) and the pose's
/// translation is the optical centre. This is the pose a simulator fires ScanGeometry
/// directions from (then the reading is distance − δρ).
[[nodiscard]] Eigen::Isometry3d pan_from_sensor(double pan_rad, double tilt_rad,
                                                const RigInstallation& rig);

/// tᵢ: the true firing time of `step` of a scan stamped `scan_stamp_s` (the reported time of
/// step 0): stamp + step·T/ARES − δt.
[[nodiscard]] double ray_time_s(double scan_stamp_s, double step, const ScanGeometry& geometry,
                                const RigInstallation& rig);

/// Projects a whole scan into P: column j of `points_m` is point_in_pan(ranges_m[j],
/// theta_rad[j], pan_rad[j], tilt_rad, rig). Readings are projected as given (filter error codes
/// first). No allocation; throws std::invalid_argument when the sizes differ.
void project_scan(const Eigen::Ref<const Eigen::ArrayXd>& ranges_m,
                  const Eigen::Ref<const Eigen::ArrayXd>& theta_rad,
                  const Eigen::Ref<const Eigen::ArrayXd>& pan_rad, double tilt_rad,
                  const RigInstallation& rig, Eigen::Ref<Eigen::Matrix3Xd> points_m);
/// The same with a tilt per ray (a tilt stage moving during the scan).
void project_scan(const Eigen::Ref<const Eigen::ArrayXd>& ranges_m,
                  const Eigen::Ref<const Eigen::ArrayXd>& theta_rad,
                  const Eigen::Ref<const Eigen::ArrayXd>& pan_rad,
                  const Eigen::Ref<const Eigen::ArrayXd>& tilt_rad, const RigInstallation& rig,
                  Eigen::Ref<Eigen::Matrix3Xd> points_m);

// ---- PTU positions ↔ radians (ptu-d48e.md §5.1) ---------------------------------------------

/// PR and TR of a D48E in ⅛-step (and auto) mode, arc-seconds per position, as the unit reports.
inline constexpr double kPtuPanArcsecPerPosition = 23.142857;
inline constexpr double kPtuTiltArcsecPerPosition = 11.571429;

/// The angle of `positions` counts at `arcsec_per_position` (from PR or TR), radians.
[[nodiscard]] double ptu_positions_to_rad(std::int64_t positions, double arcsec_per_position);
/// The nearest position count to `angle_rad` (half-way rounds away from zero); this is the
/// encoder quantisation (at most half a position of error).
[[nodiscard]] std::int64_t ptu_rad_to_positions(double angle_rad, double arcsec_per_position);

}  // namespace r2d::calib
