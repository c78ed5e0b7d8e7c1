#include "r2d/calib/correction.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace r2d::calib {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The tilt stage as a matrix whose columns are the images of the unit vectors under the
// templated chain, so the vectorised path and point_in_pan share one definition of the rotation.
Eigen::Matrix3d head_from_mount(double tilt_rad, const RigInstallation& rig) {
    Eigen::Matrix3d m;
    m.col(0) = mount_vector_in_head<double>(Eigen::Vector3d::UnitX(), tilt_rad, rig);
    m.col(1) = mount_vector_in_head<double>(Eigen::Vector3d::UnitY(), tilt_rad, rig);
    m.col(2) = mount_vector_in_head<double>(Eigen::Vector3d::UnitZ(), tilt_rad, rig);
    return m;
}

// cos and sin of a small angle (|d| <= kSmallAngleRad) by their Taylor series: the truncation
// error is below 1e-22 there, so with the angle-addition step the result differs from std::cos /
// std::sin by a few ulp (1e-15 m at 30 m). A polynomial the compiler can vectorise instead of two
// library calls per ray is what makes the correction fast; pan angles within one scan differ by
// ~0.01 rad at 20°/s, so nearly every ray takes this path.
constexpr double kSmallAngleRad = 0.125;

inline void small_angle_cos_sin(double d, double& c, double& s) {
    const double d2 = d * d;
    s = d * (1.0 + d2 * (-1.0 / 6.0 + d2 * (1.0 / 120.0 + d2 * (-1.0 / 5040.0 + d2 * (1.0 / 362880.0 +
                                                                                        d2 * (-1.0 / 39916800.0))))));
    c = 1.0 + d2 * (-0.5 + d2 * (1.0 / 24.0 + d2 * (-1.0 / 720.0 + d2 * (1.0 / 40320.0 + d2 * (-1.0 / 3628800.0 +
                                                                                              d2 / 479001600.0)))));
}

// Rays are processed in chunks so the per-ray pan terms live in small stack arrays.
constexpr Eigen::Index kChunk = 256;

// One run of rays sharing a tilt: p_P = R_z(φ)·(ρ'·A·b + c), with A·b the head-frame beam of the
// step (b the mount-frame fan) and c = R_tilt·(t + ℓ) − ℓ the optical centre in H.
// `pan_at(j)` gives the ray's true pan angle. Invalid readings (NaN, ≤ 0, a non-finite pan) give
// NaN columns, so the output keeps the sweep's grid.
template <typename PanAt>
void project_run(const Eigen::Matrix3Xd& fan_in_mount, const Eigen::Matrix3d& head_rotation,
                 const Eigen::Vector3d& centre_in_head, double range_offset_m, const double* ranges_m,
                 Eigen::Index count, PanAt&& pan_at, double* out) {
    const double a00 = head_rotation(0, 0), a01 = head_rotation(0, 1), a02 = head_rotation(0, 2);
    const double a10 = head_rotation(1, 0), a11 = head_rotation(1, 1), a12 = head_rotation(1, 2);
    const double a20 = head_rotation(2, 0), a21 = head_rotation(2, 1), a22 = head_rotation(2, 2);
    const double cx = centre_in_head.x(), cy = centre_in_head.y(), cz = centre_in_head.z();
    alignas(64) double pan[kChunk], cos_pan[kChunk], sin_pan[kChunk];
    for (Eigen::Index begin = 0; begin < count; begin += kChunk) {
        const Eigen::Index n = std::min(kChunk, count - begin);
        for (Eigen::Index j = 0; j < n; ++j) pan[j] = pan_at(begin + j);
        // Reference angle: the chunk's middle ray (any finite pan; 0 when none is).
        double reference = 0.0;
        for (Eigen::Index j = n / 2; j < n; ++j)
            if (std::isfinite(pan[j])) {
                reference = pan[j];
                break;
            }
        const double c0 = std::cos(reference), s0 = std::sin(reference);
        for (Eigen::Index j = 0; j < n; ++j) {
            double cd, sd;
            small_angle_cos_sin(pan[j] - reference, cd, sd);
            cos_pan[j] = c0 * cd - s0 * sd;
            sin_pan[j] = s0 * cd + c0 * sd;
        }
        // Arbitrary pan angles (correct_scan does not assume smooth motion), and NaN: the library.
        for (Eigen::Index j = 0; j < n; ++j)
            if (!(std::abs(pan[j] - reference) <= kSmallAngleRad)) {
                cos_pan[j] = std::cos(pan[j]);
                sin_pan[j] = std::sin(pan[j]);
            }
        const double* fan = fan_in_mount.data() + 3 * begin;
        const double* range = ranges_m + begin;
        double* p = out + 3 * begin;
        for (Eigen::Index j = 0; j < n; ++j) {
            const double r = range[j] + range_offset_m;
            const double bx = r * fan[3 * j], by = r * fan[3 * j + 1], bz = r * fan[3 * j + 2];
            const double hx = a00 * bx + a01 * by + a02 * bz + cx;
            const double hy = a10 * bx + a11 * by + a12 * bz + cy;
            const double hz = a20 * bx + a21 * by + a22 * bz + cz;
            p[3 * j] = cos_pan[j] * hx - sin_pan[j] * hy;
            p[3 * j + 1] = sin_pan[j] * hx + cos_pan[j] * hy;
            p[3 * j + 2] = hz;
        }
        for (Eigen::Index j = 0; j < n; ++j)
            if (!(range[j] > 0.0) || !std::isfinite(range[j]) || !std::isfinite(pan[j]))
                p[3 * j] = p[3 * j + 1] = p[3 * j + 2] = kNaN;
    }
}

}  // namespace

Corrector::Corrector(const ScanGeometry& geometry, const RigInstallation& rig)
    : geometry_(geometry), rig_(rig), beam_in_mount_(3, geometry.step_count()) {
    for (std::int32_t i = 0; i < geometry.step_count(); ++i) {
        const double theta = geometry.angle_rad(geometry.first_step() + i);
        beam_in_mount_.col(i) = lidar_vector_in_mount<double>(beam_direction_in_lidar(theta, rig), rig);
    }
}

void Corrector::correct_scan(const Eigen::Ref<const Eigen::ArrayXd>& ranges_m,
                             const Eigen::Ref<const Eigen::ArrayXd>& pan_rad, double tilt_rad,
                             Eigen::Ref<Eigen::Matrix3Xd> points_m) const {
    const Eigen::Index n = geometry_.step_count();
    if (ranges_m.size() != n || pan_rad.size() != n || points_m.cols() != n)
        throw std::invalid_argument("Corrector::correct_scan: " + std::to_string(n) + " steps per scan, got ranges " +
                                    std::to_string(ranges_m.size()) + ", pan " + std::to_string(pan_rad.size()) +
                                    ", points " + std::to_string(points_m.cols()));
    if (points_m.outerStride() != 3) {
        // A strided view (e.g. a block of a larger matrix): compute into a dense buffer.
        Eigen::Matrix3Xd dense(3, n);
        correct_scan(ranges_m, pan_rad, tilt_rad, dense);
        points_m = dense;
        return;
    }
    const Eigen::Matrix3d a = head_from_mount(tilt_rad, rig_);
    const Eigen::Vector3d c = mount_point_in_head<double>(rig_.t_m, tilt_rad, rig_);
    const double* pan = pan_rad.data();
    project_run(beam_in_mount_, a, c, rig_.range_offset_m, ranges_m.data(), n,
                [pan](Eigen::Index j) { return pan[j]; }, points_m.data());
}

void Corrector::correct_sweep(const Sweep& sweep, Eigen::Ref<Eigen::Matrix3Xd> points_m) const {
    const Eigen::Index steps = geometry_.step_count();
    const Eigen::Index n = sweep.ray_count();
    if (sweep.steps_per_scan() != steps)
        throw std::invalid_argument("Corrector::correct_sweep: the sweep has " + std::to_string(sweep.steps_per_scan()) +
                                    " steps per scan, the corrector " + std::to_string(steps));
    if (sweep.range_m.size() != n || sweep.pan_rad.size() != n || sweep.tilt_rad.size() != n ||
        sweep.time_s.size() != n)
        throw std::invalid_argument("Corrector::correct_sweep: the sweep's arrays do not match its " +
                                    std::to_string(n) + " rays (Sweep::check)");
    if (points_m.cols() != n)
        throw std::invalid_argument("Corrector::correct_sweep: " + std::to_string(n) + " rays, " +
                                    std::to_string(points_m.cols()) + " output columns");
    if (points_m.outerStride() != 3) {
        Eigen::Matrix3Xd dense(3, n);
        correct_sweep(sweep, dense);
        points_m = dense;
        return;
    }
    // The latency moves each ray back to its true firing time: φ_true = φ(t_reported − δt)
    // ≈ pan − δt·dφ/dt. Only computed when there is a latency (it allocates one value per ray).
    const bool latency = rig_.latency_s != 0.0;
    const Eigen::ArrayXd rate = latency ? sweep.pan_rate_rad_per_s() : Eigen::ArrayXd();
    const double dt = rig_.latency_s;
    const std::int32_t centre = geometry_.pp().afrt;

    double last_tilt = kNaN;
    Eigen::Matrix3d a = Eigen::Matrix3d::Identity();
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (Eigen::Index s = 0; s < sweep.scan_count(); ++s) {
        const Eigen::Index first = s * steps;
        const double tilt = sweep.tilt_rad[sweep.index(s, centre)];
        // One tilt rotation per distinct tilt (a held tilt: one for the whole sweep).
        if (!(tilt == last_tilt)) {
            a = head_from_mount(tilt, rig_);
            c = mount_point_in_head<double>(rig_.t_m, tilt, rig_);
            last_tilt = tilt;
        }
        const double* pan = sweep.pan_rad.data() + first;
        double* out = points_m.data() + 3 * first;
        if (latency) {
            const double* w = rate.data() + first;
            project_run(beam_in_mount_, a, c, rig_.range_offset_m, sweep.range_m.data() + first, steps,
                        [pan, w, dt](Eigen::Index j) { return pan[j] - dt * w[j]; }, out);
        } else {
            project_run(beam_in_mount_, a, c, rig_.range_offset_m, sweep.range_m.data() + first, steps,
                        [pan](Eigen::Index j) { return pan[j]; }, out);
        }
        // A ray whose time is not finite is not valid (Sweep::valid) even with a finite pan.
        const double* time = sweep.time_s.data() + first;
        for (Eigen::Index j = 0; j < steps; ++j)
            if (!std::isfinite(time[j])) out[3 * j] = out[3 * j + 1] = out[3 * j + 2] = kNaN;
    }
}

Eigen::Matrix3Xd Corrector::correct_sweep(const Sweep& sweep) const {
    Eigen::Matrix3Xd points(3, sweep.ray_count());
    correct_sweep(sweep, points);
    return points;
}

}  // namespace r2d::calib
