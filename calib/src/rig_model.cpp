#include "r2d/calib/rig_model.hpp"

#include "r2d/common/units.hpp"

#include <stdexcept>
#include <string>

namespace r2d::calib {
namespace {

// The rotation part of a linear map given as a function of a vector, as a matrix: its columns
// are the images of the unit vectors, so the matrix agrees with the template chain exactly.
template <typename Map>
Eigen::Matrix3d matrix_of(Map&& map) {
    Eigen::Matrix3d m;
    m.col(0) = map(Eigen::Vector3d::UnitX());
    m.col(1) = map(Eigen::Vector3d::UnitY());
    m.col(2) = map(Eigen::Vector3d::UnitZ());
    return m;
}

Eigen::Matrix3d mount_from_lidar_rotation(const RigInstallation& rig) {
    return matrix_of([&](const Eigen::Vector3d& v) { return lidar_vector_in_mount(v, rig); });
}

Eigen::Matrix3d head_from_mount_rotation(double tilt_rad, const RigInstallation& rig) {
    return matrix_of(
        [&](const Eigen::Vector3d& v) { return mount_vector_in_head(v, tilt_rad, rig); });
}

void check_sizes(Eigen::Index ranges, Eigen::Index thetas, Eigen::Index pans, Eigen::Index tilts,
                 Eigen::Index points) {
    if (thetas != ranges || pans != ranges || tilts != ranges || points != ranges)
        throw std::invalid_argument(
            "project_scan: sizes differ (ranges " + std::to_string(ranges) + ", theta " +
            std::to_string(thetas) + ", pan " + std::to_string(pans) + ", tilt " +
            std::to_string(tilts) + ", points " + std::to_string(points) + ")");
}

}  // namespace

Eigen::Matrix3d lidar_from_sensor_rotation() {
    Eigen::Matrix3d r;
    // Columns: x_N, y_N, z_N expressed in L.
    r << 0, 1, 0,  //
        0, 0, 1,   //
        1, 0, 0;
    return r;
}

Ray ray_in_pan(double theta_rad, double pan_rad, double tilt_rad, const RigInstallation& rig) {
    const Eigen::Vector3d u = beam_direction_in_lidar(theta_rad, rig);
    Ray ray;
    ray.origin_m = rotate_z(pan_rad, mount_point_in_head<double>(rig.t_m, tilt_rad, rig));
    ray.direction = rotate_z(
        pan_rad, mount_vector_in_head<double>(lidar_vector_in_mount<double>(u, rig), tilt_rad, rig));
    return ray;
}

double range_along_ray_m(const Ray& ray, const Eigen::Vector3d& point_m,
                         const RigInstallation& rig) {
    return measured_range_m((point_m - ray.origin_m).dot(ray.direction), rig);
}

Eigen::Isometry3d pan_from_lidar(double pan_rad, double tilt_rad, const RigInstallation& rig) {
    Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
    const Eigen::Matrix3d pan = matrix_of([&](const Eigen::Vector3d& v) {
        return rotate_z(pan_rad, v);
    });
    pose.linear() = pan * head_from_mount_rotation(tilt_rad, rig) * mount_from_lidar_rotation(rig);
    pose.translation() = rotate_z(pan_rad, mount_point_in_head<double>(rig.t_m, tilt_rad, rig));
    return pose;
}

Eigen::Isometry3d pan_from_sensor(double pan_rad, double tilt_rad, const RigInstallation& rig) {
    Eigen::Isometry3d pose = pan_from_lidar(pan_rad, tilt_rad, rig);
    const Eigen::Matrix3d bias = matrix_of([&](const Eigen::Vector3d& v) {
        return rotate_y(rig.alpha_rad, v);
    });
    pose.linear() = pose.linear() * bias * lidar_from_sensor_rotation();
    return pose;
}

double ray_time_s(double scan_stamp_s, double step, const ScanGeometry& geometry,
                  const RigInstallation& rig) {
    return scan_stamp_s + geometry.step_time_offset_s(step) - rig.latency_s;
}

void project_scan(const Eigen::Ref<const Eigen::ArrayXd>& ranges_m,
                  const Eigen::Ref<const Eigen::ArrayXd>& theta_rad,
                  const Eigen::Ref<const Eigen::ArrayXd>& pan_rad, double tilt_rad,
                  const RigInstallation& rig, Eigen::Ref<Eigen::Matrix3Xd> points_m) {
    const Eigen::Index n = ranges_m.size();
    check_sizes(n, theta_rad.size(), pan_rad.size(), n, points_m.cols());
    // With the tilt fixed, p_H = A·(ρ'·u) + b for the whole scan: A = R_tilt·R_ML and
    // b = R_tilt·(t + ℓ) − ℓ; u has no y component, so only columns 0 and 2 of A are used.
    const Eigen::Matrix3d a = head_from_mount_rotation(tilt_rad, rig) * mount_from_lidar_rotation(rig);
    const Eigen::Vector3d b = mount_point_in_head<double>(rig.t_m, tilt_rad, rig);
    const Eigen::Vector3d a0 = a.col(0), a2 = a.col(2);
    for (Eigen::Index j = 0; j < n; ++j) {
        const double beam = theta_rad[j] + rig.alpha_rad;
        const double r = ranges_m[j] + rig.range_offset_m;
        const Eigen::Vector3d head = (r * std::sin(beam)) * a0 + (r * std::cos(beam)) * a2 + b;
        const double c = std::cos(pan_rad[j]), s = std::sin(pan_rad[j]);
        points_m.col(j) << c * head.x() - s * head.y(), s * head.x() + c * head.y(), head.z();
    }
}

void project_scan(const Eigen::Ref<const Eigen::ArrayXd>& ranges_m,
                  const Eigen::Ref<const Eigen::ArrayXd>& theta_rad,
                  const Eigen::Ref<const Eigen::ArrayXd>& pan_rad,
                  const Eigen::Ref<const Eigen::ArrayXd>& tilt_rad, const RigInstallation& rig,
                  Eigen::Ref<Eigen::Matrix3Xd> points_m) {
    const Eigen::Index n = ranges_m.size();
    check_sizes(n, theta_rad.size(), pan_rad.size(), tilt_rad.size(), points_m.cols());
    for (Eigen::Index j = 0; j < n; ++j)
        points_m.col(j) = point_in_pan(ranges_m[j], theta_rad[j], pan_rad[j], tilt_rad[j], rig);
}

double ptu_positions_to_rad(std::int64_t positions, double arcsec_per_position) {
    return units::arcsec_to_rad(static_cast<double>(positions) * arcsec_per_position);
}

std::int64_t ptu_rad_to_positions(double angle_rad, double arcsec_per_position) {
    return std::llround(units::rad_to_arcsec(angle_rad) / arcsec_per_position);
}

}  // namespace r2d::calib
