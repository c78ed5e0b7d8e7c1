#include "cloud_tools.hpp"

#include "r2d/calib/levenberg_marquardt.hpp"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>

namespace r2d::calib::detail {

std::vector<NormalEstimate> adaptive_normals(const Eigen::Matrix3Xd& points, const CloudIndex& index, int k) {
    const Eigen::Index n = points.cols();
    std::vector<NormalEstimate> out(static_cast<std::size_t>(n));
    const std::size_t kk = static_cast<std::size_t>(std::max(k, 3));
    std::vector<std::uint32_t> idx(kk + 1);
    std::vector<double> d2(kk + 1);
    for (Eigen::Index i = 0; i < n; ++i) {
        // The point's own neighbourhood without the point itself: its normal must not depend
        // on its own noise, which the residual n·(x1 − x2) also carries.
        const std::size_t found = index.knn(points.col(i).data(), kk + 1, idx.data(), d2.data());
        std::size_t m = 0;
        for (std::size_t j = 0; j < found; ++j)
            if (idx[j] != static_cast<std::uint32_t>(i)) {
                idx[m] = idx[j];
                d2[m] = d2[j];
                ++m;
            }
        if (m > kk) m = kk;
        if (m < 3) continue;
        // 1/distance weights (a coincident neighbour gets the weight of one at radius/k).
        const double radius = std::sqrt(d2[m - 1]);
        const double floor_m = std::max(radius / static_cast<double>(kk), 1e-9);
        double wsum = 0.0;
        Eigen::Vector3d mean = Eigen::Vector3d::Zero();
        for (std::size_t j = 0; j < m; ++j) {
            const double w = 1.0 / std::max(std::sqrt(d2[j]), floor_m);
            mean += w * points.col(idx[j]);
            wsum += w;
        }
        mean /= wsum;
        Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
        for (std::size_t j = 0; j < m; ++j) {
            const double w = 1.0 / std::max(std::sqrt(d2[j]), floor_m);
            const Eigen::Vector3d d = points.col(idx[j]) - mean;
            cov.noalias() += w * d * d.transpose();
        }
        cov /= wsum;
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
        eig.computeDirect(cov);
        const Eigen::Vector3d l = eig.eigenvalues().cwiseMax(0.0);
        const double total = l.sum();
        if (!(total > 0.0)) continue;
        NormalEstimate& e = out[static_cast<std::size_t>(i)];
        e.normal = eig.eigenvectors().col(0).normalized();
        e.planarity = 2.0 * (l[1] - l[0]) / total;
        e.centroid = mean;
    }
    return out;
}

RayChain::RayChain(const RigInstallation& rig) : rig_(rig) {
    mount_from_lidar_ = Eigen::AngleAxisd(rig.gamma_rad, Eigen::Vector3d::UnitX()).toRotationMatrix() *
                        Eigen::AngleAxisd(rig.psi_rad, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    cached_tilt_ = 0.0;
    head_from_mount_ =
        Eigen::AngleAxisd(rig.tilt_zero_error_rad, rig.tilt_axis.normalized()).toRotationMatrix();
}

void RayChain::update_tilt(double tilt_rad) const {
    if (tilt_rad == cached_tilt_) return;
    cached_tilt_ = tilt_rad;
    head_from_mount_ =
        Eigen::AngleAxisd(tilt_rad + rig_.tilt_zero_error_rad, rig_.tilt_axis.normalized()).toRotationMatrix();
}

Eigen::Vector3d RayChain::point(double range_m, double theta_rad, double pan_rad, double tilt_rad,
                                double pan_rate_rad_per_s) const {
    update_tilt(tilt_rad);
    const double a = theta_rad + rig_.alpha_rad;
    const double rho = range_m + rig_.range_offset_m;
    const Eigen::Vector3d w = mount_from_lidar_ * Eigen::Vector3d(rho * std::sin(a), 0.0, rho * std::cos(a));
    const Eigen::Vector3d h = head_from_mount_ * (w + rig_.t_m + rig_.tilt_lever_arm_m) - rig_.tilt_lever_arm_m;
    const double phi = pan_rad - rig_.latency_s * pan_rate_rad_per_s;
    const double c = std::cos(phi), s = std::sin(phi);
    return {c * h.x() - s * h.y(), s * h.x() + c * h.y(), h.z()};
}

Eigen::Vector3d RayChain::point(double range_m, double theta_rad, double pan_rad, double tilt_rad,
                                double pan_rate_rad_per_s, Eigen::Matrix<double, 3, 6>& jacobian) const {
    update_tilt(tilt_rad);
    const double a = theta_rad + rig_.alpha_rad;
    const double sa = std::sin(a), ca = std::cos(a);
    const double rho = range_m + rig_.range_offset_m;
    const Eigen::Vector3d u = mount_from_lidar_ * Eigen::Vector3d(sa, 0.0, ca);     // ∂w/∂δρ
    const Eigen::Vector3d du = mount_from_lidar_ * Eigen::Vector3d(ca, 0.0, -sa);   // ∂w/∂α / ρ'
    const Eigen::Vector3d w = rho * u;
    const Eigen::Vector3d h = head_from_mount_ * (w + rig_.t_m + rig_.tilt_lever_arm_m) - rig_.tilt_lever_arm_m;
    const double phi = pan_rad - rig_.latency_s * pan_rate_rad_per_s;
    const double c = std::cos(phi), s = std::sin(phi);
    Eigen::Matrix3d pan;
    pan << c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0;
    const Eigen::Matrix3d pan_head = pan * head_from_mount_;
    const Eigen::Vector3d p = pan * h;
    jacobian.col(0) = pan_head * (rho * du);                                  // α
    jacobian.col(1) = pan_head * Eigen::Vector3d(0.0, -w.z(), w.y());         // γ: e_x × w
    jacobian.col(2) = pan_head.col(0);                                        // t_x
    jacobian.col(3) = pan_head.col(1);                                        // t_y
    jacobian.col(4) = pan_head * u;                                           // δρ
    jacobian.col(5) = -pan_rate_rad_per_s * Eigen::Vector3d(-p.y(), p.x(), 0.0);  // δt: −rate·(e_z × p)
    return p;
}

RaySet select_rays(const Sweep& sweep, std::span<const Eigen::Index> scans, double min_range_m, double max_range_m,
                   Eigen::Index max_rays, const Eigen::ArrayXd& pan_rate) {
    std::vector<Eigen::Index> candidates;
    candidates.reserve(scans.size() * static_cast<std::size_t>(sweep.steps_per_scan()));
    const std::int32_t first = sweep.geometry.first_step();
    const Eigen::Index steps = sweep.steps_per_scan();
    for (Eigen::Index s : scans)
        for (Eigen::Index i = 0; i < steps; ++i) {
            const Eigen::Index k = sweep.index(s, static_cast<std::int32_t>(first + i));
            if (!sweep.valid(k)) continue;
            const double r = sweep.range_m[k];
            if (r < min_range_m || r > max_range_m) continue;
            candidates.push_back(k);
        }
    RaySet out;
    const std::size_t total = candidates.size();
    std::size_t keep = total;
    if (max_rays > 0 && total > static_cast<std::size_t>(max_rays)) keep = static_cast<std::size_t>(max_rays);
    out.ray.resize(keep);
    out.range_m.resize(static_cast<Eigen::Index>(keep));
    out.theta_rad.resize(static_cast<Eigen::Index>(keep));
    out.pan_rad.resize(static_cast<Eigen::Index>(keep));
    out.tilt_rad.resize(static_cast<Eigen::Index>(keep));
    out.rate_rad_per_s.resize(static_cast<Eigen::Index>(keep));
    for (std::size_t j = 0; j < keep; ++j) {
        // Evenly spaced picks over the candidates (deterministic, covers the whole pan).
        const std::size_t c = keep == total ? j : static_cast<std::size_t>((static_cast<double>(j) + 0.5) *
                                                                          static_cast<double>(total) /
                                                                          static_cast<double>(keep));
        const Eigen::Index k = candidates[std::min(c, total - 1)];
        const auto jj = static_cast<Eigen::Index>(j);
        out.ray[j] = k;
        out.range_m[jj] = sweep.range_m[k];
        out.theta_rad[jj] = sweep.theta_rad(static_cast<std::int32_t>(first + k % steps));
        out.pan_rad[jj] = sweep.pan_rad[k];
        out.tilt_rad[jj] = sweep.tilt_rad[k];
        out.rate_rad_per_s[jj] = pan_rate.size() > k ? pan_rate[k] : 0.0;
    }
    return out;
}

void project(const RaySet& rays, const RigInstallation& rig, Eigen::Matrix3Xd& points) {
    const RayChain chain(rig);
    points.resize(3, rays.size());
    for (Eigen::Index j = 0; j < rays.size(); ++j)
        points.col(j) = chain.point(rays.range_m[j], rays.theta_rad[j], rays.pan_rad[j], rays.tilt_rad[j],
                                    rays.rate_rad_per_s[j]);
}


double min_sensitivity(Param p) noexcept {
    switch (p) {
        case Param::alpha:
        case Param::gamma: return 0.05;   // m per rad: < ~1 mm per degree
        case Param::tx:
        case Param::ty:
        case Param::drho: return 0.05;    // m per m
        case Param::latency: return 0.05; // m per s: < 0.05 mm per ms
    }
    return 0.05;
}

Observability assess_observability(const Eigen::MatrixXd& jtj, Eigen::Index residuals, std::span<const Param> params,
                                   double unobservable_share) {
    const Eigen::Index p = jtj.rows();
    Observability o;
    o.observable.assign(static_cast<std::size_t>(p), true);
    o.weak_share = weak_parameter_shares(jtj, 1e-8);
    o.sensitivity = Eigen::VectorXd::Zero(p);
    if (p == 0 || residuals <= 0) return o;
    // Marginal information of each parameter with the others free: 1/(JᵀJ)⁻¹ᵢᵢ, through the
    // correlation form so metres and radians do not spoil the conditioning.
    Eigen::VectorXd d(p);
    for (Eigen::Index i = 0; i < p; ++i) d[i] = jtj(i, i) > 0 ? 1.0 / std::sqrt(jtj(i, i)) : 0.0;
    const Eigen::MatrixXd c = d.asDiagonal() * jtj * d.asDiagonal();
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(c);
    const double lmax = std::max(eig.eigenvalues().maxCoeff(), 1e-300);
    for (Eigen::Index i = 0; i < p; ++i) {
        double inv = 0.0;
        bool null = false;
        for (Eigen::Index k = 0; k < p; ++k) {
            const double v = eig.eigenvectors()(i, k);
            if (eig.eigenvalues()[k] <= 1e-12 * lmax) {
                if (v * v > 1e-6) null = true;
                continue;
            }
            inv += v * v / eig.eigenvalues()[k];
        }
        const double marginal_info = (null || d[i] == 0.0 || inv <= 0.0) ? 0.0 : 1.0 / (inv * d[i] * d[i]);
        o.sensitivity[i] = std::sqrt(marginal_info / static_cast<double>(residuals));
        const bool weak = o.weak_share[i] > unobservable_share;
        const bool insensitive = o.sensitivity[i] < min_sensitivity(params[static_cast<std::size_t>(i)]);
        o.observable[static_cast<std::size_t>(i)] = !weak && !insensitive;
    }
    return o;
}

void fill_estimates(CalibrationResult& result, std::span<const Param> params, const Eigen::MatrixXd& covariance,
                    const std::vector<bool>& observable) {
    result.covariance_params.assign(params.begin(), params.end());
    result.covariance = covariance;
    for (std::size_t i = 0; i < params.size(); ++i) {
        for (ParamEstimate& e : result.params) {
            if (e.param != params[i]) continue;
            const auto ii = static_cast<Eigen::Index>(i);
            e.estimated = observable[i];
            e.observable = observable[i];
            e.value = get(result.installation, params[i]);
            e.sigma = observable[i] && covariance.rows() > ii ? std::sqrt(std::max(covariance(ii, ii), 0.0)) : 0.0;
        }
    }
}

}  // namespace r2d::calib::detail
