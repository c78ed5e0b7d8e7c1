// calib rig model: the kinematic chain of calibration.md §2.2 against hand-computed geometry,
// the paper's eq. 1, the identities between parameters, the gauges and the round trips.
#include "r2d/calib/rig_model.hpp"
#include "r2d/common/units.hpp"

#include <catch2/catch.hpp>
#include <unsupported/Eigen/AutoDiff>

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <vector>

using r2d::calib::RigInstallation;
using r2d::calib::ScanGeometry;
using Eigen::Vector3d;

namespace {

using r2d::units::kPi;
constexpr double kExact = 1e-12;  // m or rad: what "exact" means after a few flops on ~30 m

// The paper's eq. 1, written out independently of the library: the ideal rotating 2D LIDAR,
// p = R_z(φ)·ρ·(sin θ, 0, cos θ).
Vector3d eq1(double range_m, double theta_rad, double pan_rad) {
    return {range_m * std::sin(theta_rad) * std::cos(pan_rad),
            range_m * std::sin(theta_rad) * std::sin(pan_rad), range_m * std::cos(theta_rad)};
}

double max_abs_diff(const Vector3d& a, const Vector3d& b) { return (a - b).cwiseAbs().maxCoeff(); }

// A deliberately non-trivial installation, every parameter set.
RigInstallation busy_rig() {
    RigInstallation rig;
    rig.alpha_rad = r2d::units::deg_to_rad(1.7);
    rig.gamma_rad = r2d::units::deg_to_rad(-0.6);
    rig.psi_rad = r2d::units::deg_to_rad(0.4);
    rig.t_m = {0.021, -0.013, 0.034};
    rig.range_offset_m = 0.012;
    rig.latency_s = 0.0031;
    rig.tilt_lever_arm_m = {0.004, -0.002, 0.055};
    rig.tilt_zero_error_rad = r2d::units::deg_to_rad(0.3);
    rig.tilt_axis = Vector3d(0.01, 1.0, -0.02);  // a slightly misaligned tilt axis
    return rig;
}

struct Reading {
    double range_m, theta_rad, pan_rad;
};
std::vector<Reading> readings() {
    std::vector<Reading> out;
    for (double range : {0.1, 1.0, 2.5, 29.9})
        for (double theta : {-135.0, -90.0, -30.0, -0.25, 0.0, 12.5, 60.0, 90.0, 135.0})
            for (double pan : {0.0, 37.0, 90.0, 180.0, -123.0, 359.5})
                out.push_back({range, r2d::units::deg_to_rad(theta), r2d::units::deg_to_rad(pan)});
    return out;
}

}  // namespace

TEST_CASE("all parameters zero is the paper's eq. 1", "[calib][rig]") {
    RigInstallation rig;
    for (const Reading& r : readings()) {
        const Vector3d p = r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, 0.0, rig);
        REQUIRE(max_abs_diff(p, eq1(r.range_m, r.theta_rad, r.pan_rad)) < kExact);
    }
    // A lever arm does nothing while the tilt stage sits at its true zero.
    rig.tilt_lever_arm_m = {0.01, 0.02, 0.07};
    for (const Reading& r : readings())
        REQUIRE(max_abs_diff(r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, 0.0, rig),
                             eq1(r.range_m, r.theta_rad, r.pan_rad)) < kExact);
}

TEST_CASE("hand-computed point of the ideal rig", "[calib][rig]") {
    // By hand: ρ = 2 m, θ = 30°, φ = 90°. In L: 2·(sin 30°, 0, cos 30°) = (1, 0, √3).
    // R_z(90°) takes (x, y, z) to (−y, x, z): (0, 1, √3) = (0, 1, 1.7320508075688772).
    const Vector3d p = r2d::calib::point_in_pan(2.0, r2d::units::deg_to_rad(30), r2d::units::deg_to_rad(90), 0.0, RigInstallation{});
    CHECK(std::abs(p.x() - 0.0) < kExact);
    CHECK(std::abs(p.y() - 1.0) < kExact);
    CHECK(std::abs(p.z() - std::sqrt(3.0)) < kExact);
}

TEST_CASE("alpha rotates the fan within the scan plane", "[calib][rig]") {
    RigInstallation rig;
    rig.alpha_rad = 0.1;
    // θ = 0, ρ = 1: u = (sin 0.1, 0, cos 0.1).
    const Vector3d u = r2d::calib::beam_direction_in_lidar(0.0, rig);
    CHECK(std::abs(u.x() - std::sin(0.1)) < kExact);
    CHECK(u.y() == 0.0);
    CHECK(std::abs(u.z() - std::cos(0.1)) < kExact);
    for (const Reading& r : readings())
        REQUIRE(max_abs_diff(r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, 0.0, rig),
                             eq1(r.range_m, r.theta_rad + 0.1, r.pan_rad)) < kExact);
}

TEST_CASE("gamma tilts the scan plane about x_L", "[calib][rig]") {
    RigInstallation rig;
    rig.gamma_rad = 0.2;
    // The beam along x_L (θ = 90°) lies on the rotation axis: unmoved.
    const Vector3d along_x = r2d::calib::point_in_pan(1.0, r2d::units::deg_to_rad(90), 0.0, 0.0, rig);
    CHECK(max_abs_diff(along_x, Vector3d(1, 0, 0)) < kExact);
    // The centreline (θ = 0): R_x(0.2)·(0, 0, 1) = (0, −sin 0.2, cos 0.2).
    const Vector3d up = r2d::calib::point_in_pan(1.0, 0.0, 0.0, 0.0, rig);
    CHECK(max_abs_diff(up, Vector3d(0, -std::sin(0.2), std::cos(0.2))) < kExact);
    // θ = 45°, ρ = √2: (1, 0, 1) → (1, −sin 0.2, cos 0.2); then pan 90°: (sin 0.2, 1, cos 0.2).
    const Vector3d p = r2d::calib::point_in_pan(std::sqrt(2.0), r2d::units::deg_to_rad(45), r2d::units::deg_to_rad(90), 0.0, rig);
    CHECK(max_abs_diff(p, Vector3d(std::sin(0.2), 1, std::cos(0.2))) < kExact);
}

TEST_CASE("the mount applies psi about z_L first, then gamma about x_M (§2.2 order)", "[calib][rig]") {
    // By hand, γ = ψ = 90°, θ = 90° (u = x_L), ρ = 1: R_z(90°)·x = y, then R_x(90°)·y = z, so the
    // point is (0, 0, 1). The other order would give R_z(90°)·R_x(90°)·x = y = (0, 1, 0).
    RigInstallation rig;
    rig.gamma_rad = r2d::units::deg_to_rad(90);
    rig.psi_rad = r2d::units::deg_to_rad(90);
    CHECK(max_abs_diff(r2d::calib::point_in_pan(1.0, r2d::units::deg_to_rad(90), 0.0, 0.0, rig), Vector3d(0, 0, 1)) <
          kExact);
}

TEST_CASE("t offsets the optical centre and pans with it", "[calib][rig]") {
    RigInstallation rig;
    rig.t_m = {0.02, 0.01, 0.0};
    // Pan 90°: R_z(90°)·(0.02, 0.01, 0) = (−0.01, 0.02, 0) added to eq. 1.
    for (const Reading& r : readings()) {
        const Vector3d shift = Eigen::AngleAxisd(r.pan_rad, Vector3d::UnitZ()) * rig.t_m;
        REQUIRE(max_abs_diff(r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, 0.0, rig),
                             eq1(r.range_m, r.theta_rad, r.pan_rad) + shift) < kExact);
    }
    const Vector3d p = r2d::calib::point_in_pan(1.0, 0.0, r2d::units::deg_to_rad(90), 0.0, rig);
    CHECK(max_abs_diff(p, Vector3d(-0.01, 0.02, 1.0)) < kExact);
}

TEST_CASE("the range offset adds to every reading", "[calib][rig]") {
    RigInstallation rig;
    rig.range_offset_m = 0.015;
    for (const Reading& r : readings())
        REQUIRE(max_abs_diff(r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, 0.0, rig),
                             eq1(r.range_m + 0.015, r.theta_rad, r.pan_rad)) < kExact);
    CHECK(r2d::calib::measured_range_m(2.0, rig) == 2.0 - 0.015);
}

TEST_CASE("tilt about the tilt axis with a lever arm", "[calib][rig]") {
    RigInstallation rig;
    rig.tilt_lever_arm_m = {0.0, 0.0, 0.05};  // mount origin 5 cm above the tilt axis
    // By hand, τ = 90° about +y, θ = 0, ρ = 1, φ = 0: p_M = (0, 0, 1); p_M + ℓ = (0, 0, 1.05);
    // R_y(90°) takes z to x: (1.05, 0, 0); minus ℓ: (1.05, 0, −0.05).
    const Vector3d p = r2d::calib::point_in_pan(1.0, 0.0, 0.0, r2d::units::deg_to_rad(90), rig);
    CHECK(max_abs_diff(p, Vector3d(1.05, 0, -0.05)) < kExact);
    // The optical centre swings on the lever arm: R_y(90°)·(0, 0, 0.05) − ℓ = (0.05, 0, −0.05).
    const auto ray = r2d::calib::ray_in_pan(0.0, 0.0, r2d::units::deg_to_rad(90), rig);
    CHECK(max_abs_diff(ray.origin_m, Vector3d(0.05, 0, -0.05)) < kExact);
    CHECK(max_abs_diff(ray.direction, Vector3d(1, 0, 0)) < kExact);
    // The same at pan 90°: everything turns with the head, (x, y) → (−y, x).
    CHECK(max_abs_diff(r2d::calib::point_in_pan(1.0, 0.0, r2d::units::deg_to_rad(90), r2d::units::deg_to_rad(90), rig),
                       Vector3d(0, 1.05, -0.05)) < kExact);
    // A small tilt, general reading, against the chain written out with Eigen's own rotations.
    rig.t_m = {0.02, -0.01, 0.03};
    const double tau = r2d::units::deg_to_rad(7), theta = r2d::units::deg_to_rad(-40), pan = r2d::units::deg_to_rad(200), range = 3.0;
    const Vector3d p_m = 3.0 * Vector3d(std::sin(theta), 0, std::cos(theta)) + rig.t_m;
    const Vector3d p_h =
        Eigen::AngleAxisd(tau, Vector3d::UnitY()) * (p_m + rig.tilt_lever_arm_m) - rig.tilt_lever_arm_m;
    const Vector3d expected = Eigen::AngleAxisd(pan, Vector3d::UnitZ()) * p_h;
    CHECK(max_abs_diff(r2d::calib::point_in_pan(range, theta, pan, tau, rig), expected) < kExact);
}

TEST_CASE("a tilt-zero error about y_L is indistinguishable from alpha", "[calib][rig]") {
    // Tilt axis ±y (parallel to y_L), γ = ψ = 0: the tilt-zero error τ₀ rotates the fan within
    // its plane exactly like α, and moves the optical centre to R_y(τ₀)·(t + ℓ) − ℓ.
    RigInstallation with_error;
    with_error.alpha_rad = r2d::units::deg_to_rad(0.8);
    with_error.t_m = {0.02, 0.01, 0.03};
    with_error.range_offset_m = 0.004;
    with_error.tilt_lever_arm_m = {0.0, 0.0, 0.05};
    with_error.tilt_zero_error_rad = r2d::units::deg_to_rad(0.5);
    for (double axis_sign : {1.0, -1.0}) {
        with_error.tilt_axis = Vector3d(0, axis_sign, 0);
        RigInstallation as_alpha = with_error;
        as_alpha.tilt_zero_error_rad = 0;
        as_alpha.alpha_rad = with_error.alpha_rad + axis_sign * with_error.tilt_zero_error_rad;
        as_alpha.t_m = Eigen::AngleAxisd(with_error.tilt_zero_error_rad, with_error.tilt_axis) *
                           (with_error.t_m + with_error.tilt_lever_arm_m) -
                       with_error.tilt_lever_arm_m;
        for (const Reading& r : readings())
            REQUIRE(max_abs_diff(
                        r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, 0.0, with_error),
                        r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, 0.0, as_alpha)) <
                    kExact);
    }
    // With the optical centre on the tilt axis (t = −ℓ) nothing but α changes.
    RigInstallation on_axis;
    on_axis.tilt_lever_arm_m = {0.0, 0.0, 0.05};
    on_axis.t_m = {0.0, 0.0, -0.05};
    on_axis.tilt_zero_error_rad = 0.01;
    RigInstallation plain = on_axis;
    plain.tilt_zero_error_rad = 0;
    plain.alpha_rad = 0.01;
    for (const Reading& r : readings())
        REQUIRE(max_abs_diff(r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, 0.0, on_axis),
                             r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, 0.0, plain)) <
                kExact);
    // ...and the commanded tilt compensates the bias: τ = −α puts the centreline on the pan axis.
    RigInstallation biased;
    biased.alpha_rad = r2d::units::deg_to_rad(2);
    CHECK(max_abs_diff(r2d::calib::ray_in_pan(0.0, 0.3, -r2d::units::deg_to_rad(2), biased).direction,
                       Vector3d::UnitZ()) < kExact);
    // The identity is exact only with γ = 0: an out-of-plane tilt makes the two differ (to
    // second order, ~ρ·γ·τ₀), which is what makes this test able to fail.
    RigInstallation tilted = with_error;
    tilted.tilt_axis = Vector3d::UnitY();
    tilted.gamma_rad = 0.05;
    tilted.tilt_zero_error_rad = 0.05;
    RigInstallation tilted_alpha = tilted;
    tilted_alpha.tilt_zero_error_rad = 0;
    tilted_alpha.alpha_rad = tilted.alpha_rad + 0.05;
    tilted_alpha.t_m = Eigen::AngleAxisd(0.05, Vector3d::UnitY()) * (tilted.t_m + tilted.tilt_lever_arm_m) -
                       tilted.tilt_lever_arm_m;
    CHECK(max_abs_diff(r2d::calib::point_in_pan(10.0, r2d::units::deg_to_rad(60), 0.0, 0.0, tilted),
                       r2d::calib::point_in_pan(10.0, r2d::units::deg_to_rad(60), 0.0, 0.0, tilted_alpha)) > 1e-3);
}

TEST_CASE("a tilt axis along x_L acts like gamma", "[calib][rig]") {
    RigInstallation rig;
    rig.alpha_rad = r2d::units::deg_to_rad(1.1);
    rig.gamma_rad = r2d::units::deg_to_rad(0.3);
    rig.tilt_axis = Vector3d::UnitX();
    rig.tilt_zero_error_rad = r2d::units::deg_to_rad(0.7);
    RigInstallation as_gamma = rig;
    as_gamma.tilt_zero_error_rad = 0;
    as_gamma.gamma_rad = rig.gamma_rad + rig.tilt_zero_error_rad;
    for (const Reading& r : readings())
        REQUIRE(max_abs_diff(r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, 0.0, rig),
                             r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, 0.0, as_gamma)) <
                kExact);
}

TEST_CASE("gauges: psi with the pan zero, t_z along the pan axis", "[calib][rig]") {
    RigInstallation rig;
    rig.alpha_rad = r2d::units::deg_to_rad(0.9);
    rig.psi_rad = r2d::units::deg_to_rad(3);
    rig.t_m = {0.02, 0.01, 0.04};
    rig.range_offset_m = 0.01;
    // (ψ, t, φ) ≡ (0, R_z(−ψ)·t, φ + ψ) when γ = 0 and the tilt is at its zero.
    RigInstallation no_psi = rig;
    no_psi.psi_rad = 0;
    no_psi.t_m = Eigen::AngleAxisd(-rig.psi_rad, Vector3d::UnitZ()) * rig.t_m;
    for (const Reading& r : readings())
        REQUIRE(max_abs_diff(r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, 0.0, rig),
                             r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad + rig.psi_rad,
                                                      0.0, no_psi)) < kExact);
    // t_z shifts every point along z_P by t_z, whatever the other parameters (tilt at zero).
    RigInstallation busy = busy_rig();
    busy.tilt_zero_error_rad = 0;
    RigInstallation raised = busy;
    raised.t_m.z() += 0.25;
    for (const Reading& r : readings())
        REQUIRE(max_abs_diff(r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, 0.0, raised),
                             r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, 0.0, busy) +
                                 Vector3d(0, 0, 0.25)) < kExact);
}

TEST_CASE("round trip: point to range along the ray and back", "[calib][rig]") {
    const RigInstallation rig = busy_rig();
    const double tilt = r2d::units::deg_to_rad(-4);
    for (const Reading& r : readings()) {
        const auto ray = r2d::calib::ray_in_pan(r.theta_rad, r.pan_rad, tilt, rig);
        REQUIRE(std::abs(ray.direction.norm() - 1.0) < kExact);
        const Vector3d p = r2d::calib::point_in_pan(r.range_m, r.theta_rad, r.pan_rad, tilt, rig);
        // The point lies on the ray at the true distance ρ + δρ...
        REQUIRE(max_abs_diff(p, ray.origin_m + (r.range_m + rig.range_offset_m) * ray.direction) <
                kExact);
        // ...and the reading recovered from it is ρ, which projects back onto the same point.
        const double range = r2d::calib::range_along_ray_m(ray, p, rig);
        REQUIRE(std::abs(range - r.range_m) < kExact);
        REQUIRE(max_abs_diff(r2d::calib::point_in_pan(range, r.theta_rad, r.pan_rad, tilt, rig), p) <
                kExact);
    }
}

TEST_CASE("native step frame maps onto L as documented", "[calib][rig]") {
    const ScanGeometry g = ScanGeometry::utm30lx();
    const Eigen::Matrix3d r = r2d::calib::lidar_from_sensor_rotation();
    CHECK(std::abs(r.determinant() - 1.0) < kExact);
    CHECK(max_abs_diff(r * r2d::calib::beam_direction(g, 540), Vector3d::UnitZ()) < kExact);  // front: up the pan axis
    CHECK(max_abs_diff(r * r2d::calib::beam_direction(g, 900), Vector3d::UnitX()) < kExact);  // +90°: +x_L
    CHECK(max_abs_diff(r * r2d::calib::beam_direction(g, 180), -Vector3d::UnitX()) < kExact);  // −90°: −x_L
    // Step 0, θ = −135°: (sin(−135°), 0, cos(−135°)), below the horizon toward −x_L.
    CHECK(max_abs_diff(r * r2d::calib::beam_direction(g, 0), Vector3d(-std::sqrt(0.5), 0, -std::sqrt(0.5))) < kExact);
    CHECK(max_abs_diff(r * Vector3d::UnitZ(), Vector3d::UnitY()) < kExact);  // sensor top: y_L
    for (int step = g.first_step(); step <= g.last_step(); step += 7) {
        const double theta = g.angle_rad(step);
        REQUIRE(max_abs_diff(r * r2d::calib::beam_direction(g, step), Vector3d(std::sin(theta), 0, std::cos(theta))) <
                kExact);
    }
}

TEST_CASE("sensor pose fires ScanGeometry directions along the model's rays", "[calib][rig]") {
    const ScanGeometry g = ScanGeometry::utm30lx();
    const RigInstallation rig = busy_rig();
    for (double pan : {0.0, 1.0, -2.5})
        for (double tilt : {0.0, r2d::units::deg_to_rad(10)}) {
            const Eigen::Isometry3d sensor = r2d::calib::pan_from_sensor(pan, tilt, rig);
            const Eigen::Isometry3d lidar = r2d::calib::pan_from_lidar(pan, tilt, rig);
            REQUIRE(std::abs(sensor.linear().determinant() - 1.0) < kExact);
            REQUIRE((sensor.linear().transpose() * sensor.linear() - Eigen::Matrix3d::Identity())
                        .cwiseAbs()
                        .maxCoeff() < kExact);
            for (int step = 0; step <= 1080; step += 45) {
                const double theta = g.angle_rad(step);
                const auto ray = r2d::calib::ray_in_pan(theta, pan, tilt, rig);
                REQUIRE(max_abs_diff(sensor.translation(), ray.origin_m) < kExact);
                REQUIRE(max_abs_diff(sensor.linear() * r2d::calib::beam_direction(g, step), ray.direction) < kExact);
                const Vector3d u = r2d::calib::beam_direction_in_lidar(theta, rig);
                REQUIRE(max_abs_diff(lidar * ((2.0 + rig.range_offset_m) * u),
                                     r2d::calib::point_in_pan(2.0, theta, pan, tilt, rig)) < kExact);
            }
        }
}

TEST_CASE("ray time from the scan stamp, the step and the latency", "[calib][rig]") {
    const ScanGeometry g = ScanGeometry::utm30lx();
    RigInstallation rig;
    rig.latency_s = 0.002;
    // Step 1080 fires 18.75 ms after step 0; the stamp is 2 ms late.
    CHECK(std::abs(r2d::calib::ray_time_s(10.0, 1080, g, rig) - (10.0 + 0.01875 - 0.002)) < kExact);
    CHECK(std::abs(r2d::calib::ray_time_s(10.0, 0, g, rig) - 9.998) < kExact);
}

TEST_CASE("project_scan matches the chain point by point", "[calib][rig]") {
    const ScanGeometry g = ScanGeometry::utm30lx();
    const RigInstallation rig = busy_rig();
    const Eigen::Index n = g.step_count();
    Eigen::ArrayXd ranges(n), thetas(n), pans(n), tilts(n);
    for (Eigen::Index j = 0; j < n; ++j) {
        ranges[j] = 0.5 + 0.02 * static_cast<double>(j % 300);
        thetas[j] = g.angle_rad(static_cast<double>(j));
        pans[j] = 0.3 + r2d::units::deg_to_rad(20) * g.step_time_offset_s(static_cast<double>(j));  // 20°/s skew
        tilts[j] = r2d::units::deg_to_rad(5) + 1e-4 * static_cast<double>(j);
    }
    Eigen::Matrix3Xd points(3, n);
    r2d::calib::project_scan(ranges, thetas, pans, r2d::units::deg_to_rad(5), rig, points);
    for (Eigen::Index j = 0; j < n; ++j)
        REQUIRE(max_abs_diff(points.col(j), r2d::calib::point_in_pan(ranges[j], thetas[j], pans[j],
                                                                     r2d::units::deg_to_rad(5), rig)) < kExact);
    r2d::calib::project_scan(ranges, thetas, pans, tilts, rig, points);
    for (Eigen::Index j = 0; j < n; ++j)
        REQUIRE(max_abs_diff(points.col(j), r2d::calib::point_in_pan(ranges[j], thetas[j], pans[j],
                                                                     tilts[j], rig)) < kExact);
    // Into a block of a larger matrix, no copy.
    Eigen::Matrix3Xd big = Eigen::Matrix3Xd::Zero(3, n + 10);
    r2d::calib::project_scan(ranges, thetas, pans, r2d::units::deg_to_rad(5), rig, big.middleCols(5, n));
    for (Eigen::Index j = 0; j < n; ++j)
        REQUIRE(max_abs_diff(big.col(5 + j), r2d::calib::point_in_pan(ranges[j], thetas[j], pans[j],
                                                                      r2d::units::deg_to_rad(5), rig)) < kExact);
    CHECK(big.col(4).isZero());
    CHECK(big.col(n + 5).isZero());
    Eigen::Matrix3Xd short_out(3, n - 1);
    CHECK_THROWS_AS(r2d::calib::project_scan(ranges, thetas, pans, 0.0, rig, short_out),
                    std::invalid_argument);
    CHECK_THROWS_AS(r2d::calib::project_scan(ranges, thetas.head(n - 1), pans, 0.0, rig, points),
                    std::invalid_argument);
}

TEST_CASE("PTU positions and radians", "[calib][rig][ptu]") {
    using r2d::calib::kPtuPanArcsecPerPosition;
    using r2d::calib::kPtuTiltArcsecPerPosition;
    // 56000 pan positions per turn at 23.142857″ (the reported PR is rounded: 0.008″ short).
    CHECK(std::abs(r2d::calib::ptu_positions_to_rad(56000, kPtuPanArcsecPerPosition) - 2 * kPi) <
          1e-7);
    CHECK(std::abs(r2d::calib::ptu_positions_to_rad(1, kPtuPanArcsecPerPosition) -
                   r2d::units::deg_to_rad(23.142857 / 3600)) < 1e-15);
    // Tilt limit −27999 ≈ −90° (PANTHYR), 9333 ≈ +30°.
    CHECK(std::abs(r2d::calib::ptu_positions_to_rad(-27999, kPtuTiltArcsecPerPosition) - r2d::units::deg_to_rad(-90)) <
          r2d::units::deg_to_rad(0.01));
    CHECK(std::abs(r2d::calib::ptu_positions_to_rad(9333, kPtuTiltArcsecPerPosition) - r2d::units::deg_to_rad(30)) <
          r2d::units::deg_to_rad(0.01));
    const double step = r2d::calib::ptu_positions_to_rad(1, kPtuPanArcsecPerPosition);
    CHECK(r2d::calib::ptu_rad_to_positions(0.4 * step, kPtuPanArcsecPerPosition) == 0);
    CHECK(r2d::calib::ptu_rad_to_positions(0.6 * step, kPtuPanArcsecPerPosition) == 1);
    CHECK(r2d::calib::ptu_rad_to_positions(-0.6 * step, kPtuPanArcsecPerPosition) == -1);
    for (std::int64_t p : {std::int64_t{0}, std::int64_t{1}, std::int64_t{-27067}, std::int64_t{123456}})
        CHECK(r2d::calib::ptu_rad_to_positions(
                  r2d::calib::ptu_positions_to_rad(p, kPtuPanArcsecPerPosition),
                  kPtuPanArcsecPerPosition) == p);
}

TEST_CASE("the chain differentiates with AutoDiffScalar", "[calib][rig]") {
    // Derivatives with respect to the 11 installation parameters that shape a point, against
    // central differences of the double chain; and one closed form at the ideal rig.
    using Der = Eigen::Matrix<double, 11, 1>;
    using Ad = Eigen::AutoDiffScalar<Der>;
    const auto seeded = [](const RigInstallation& rig) {
        r2d::calib::RigInstallationT<Ad> a = rig.cast<Ad>();
        int k = 0;
        const auto seed = [&k](Ad& x) { x.derivatives() = Der::Unit(k++); };
        seed(a.alpha_rad);
        seed(a.gamma_rad);
        seed(a.psi_rad);
        for (int i = 0; i < 3; ++i) seed(a.t_m[i]);
        seed(a.range_offset_m);
        for (int i = 0; i < 3; ++i) seed(a.tilt_lever_arm_m[i]);
        seed(a.tilt_zero_error_rad);
        return a;
    };
    const auto perturbed = [](RigInstallation rig, int k, double h) {
        double* fields[] = {&rig.alpha_rad,          &rig.gamma_rad,          &rig.psi_rad,
                            &rig.t_m[0],             &rig.t_m[1],             &rig.t_m[2],
                            &rig.range_offset_m,     &rig.tilt_lever_arm_m[0], &rig.tilt_lever_arm_m[1],
                            &rig.tilt_lever_arm_m[2], &rig.tilt_zero_error_rad};
        *fields[k] += h;
        return rig;
    };
    const RigInstallation rig = busy_rig();
    const double range = 4.0, theta = r2d::units::deg_to_rad(35), pan = r2d::units::deg_to_rad(120), tilt = r2d::units::deg_to_rad(8);
    const auto ad = r2d::calib::point_in_pan<Ad>(Ad(range), Ad(theta), Ad(pan), Ad(tilt), seeded(rig));
    for (int k = 0; k < 11; ++k) {
        const double h = 1e-6;
        const Vector3d numeric =
            (r2d::calib::point_in_pan(range, theta, pan, tilt, perturbed(rig, k, h)) -
             r2d::calib::point_in_pan(range, theta, pan, tilt, perturbed(rig, k, -h))) /
            (2 * h);
        for (int i = 0; i < 3; ++i) REQUIRE(ad[i].derivatives()[k] == Approx(numeric[i]).margin(1e-7));
    }
    // At the ideal rig, ∂p/∂α = R_z(φ)·ρ·(cos θ, 0, −sin θ).
    const auto ideal = r2d::calib::point_in_pan<Ad>(Ad(range), Ad(theta), Ad(pan), Ad(0.0),
                                                    seeded(RigInstallation{}));
    const Vector3d dalpha = Eigen::AngleAxisd(pan, Vector3d::UnitZ()) *
                            (range * Vector3d(std::cos(theta), 0, -std::sin(theta)));
    for (int i = 0; i < 3; ++i) CHECK(std::abs(ideal[i].derivatives()[0] - dalpha[i]) < kExact);
}
