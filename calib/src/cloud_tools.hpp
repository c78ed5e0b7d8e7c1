// Internal to r2d_calib: the pieces the plane segmentation, the Alismail stage and the joint stage
// share — a nanoflann k-d tree over a 3×N cloud, adaptive normals with planarity weights, the
// rig chain with its analytic Jacobian, and the observability test. Not installed. No I/O.
#pragma once

#include "r2d/calib/params.hpp"
#include "r2d/calib/rig_model.hpp"
#include "r2d/calib/sweep.hpp"

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <nanoflann.hpp>

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace r2d::calib::detail {

/// nanoflann's view of the columns of a 3×N matrix (kept alive by the caller).
struct CloudAdaptor {
    const double* data = nullptr;
    std::size_t count = 0;
    [[nodiscard]] std::size_t kdtree_get_point_count() const { return count; }
    [[nodiscard]] double kdtree_get_pt(std::size_t i, std::size_t dim) const { return data[3 * i + dim]; }
    template <class Box>
    bool kdtree_get_bbox(Box& /*bb*/) const {
        return false;
    }
};

using KdTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, CloudAdaptor>, CloudAdaptor,
                                                   3, std::uint32_t>;

/// A k-d tree over `points` (which must outlive it and not move).
class CloudIndex {
public:
    explicit CloudIndex(const Eigen::Matrix3Xd& points)
        : adaptor_{points.data(), static_cast<std::size_t>(points.cols())},
          tree_(3, adaptor_, nanoflann::KDTreeSingleIndexAdaptorParams(16)) {
        tree_.buildIndex();
    }
    /// The `k` nearest columns to `query` (fewer when the cloud is smaller), nearest first;
    /// returns how many were found.
    std::size_t knn(const double* query, std::size_t k, std::uint32_t* indices, double* dist_sq) const {
        return tree_.knnSearch(query, k, indices, dist_sq);
    }

private:
    CloudAdaptor adaptor_;
    KdTree tree_;
};

/// A normal with its planarity weight s = 2(λ2 − λ1)/(λ1 + λ2 + λ3) (calibration.md §5.4).
struct NormalEstimate {
    Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
    double planarity = 0.0;  ///< 0: no normal (too few neighbours)
    Eigen::Vector3d centroid = Eigen::Vector3d::Zero();  ///< weighted mean of the neighbourhood
};

/// Adaptive normals (calidar's compute_adaptive_normals): the neighbourhood of each point is its
/// k nearest neighbours, each weighted by 1/distance in the mean and the covariance; the normal
/// is the eigenvector of the smallest eigenvalue.
[[nodiscard]] std::vector<NormalEstimate> adaptive_normals(const Eigen::Matrix3Xd& points, const CloudIndex& index,
                                                           int k);

/// The rig chain of rig_model.hpp for one ray, with its derivative in every Param of kAllParams
/// (columns in that order). `pan_rad` is the pan the sweep reports for the ray (at its reported
/// time); the chain uses pan_rad − δt·rate, so latency enters as ∂p/∂δt = −rate·(e_z × p).
class RayChain {
public:
    explicit RayChain(const RigInstallation& rig);
    [[nodiscard]] Eigen::Vector3d point(double range_m, double theta_rad, double pan_rad, double tilt_rad,
                                        double pan_rate_rad_per_s) const;
    [[nodiscard]] Eigen::Vector3d point(double range_m, double theta_rad, double pan_rad, double tilt_rad,
                                        double pan_rate_rad_per_s, Eigen::Matrix<double, 3, 6>& jacobian) const;

private:
    void update_tilt(double tilt_rad) const;
    RigInstallation rig_;
    Eigen::Matrix3d mount_from_lidar_;  // R_x(γ)·R_z(ψ)
    mutable double cached_tilt_ = 0.0;
    mutable Eigen::Matrix3d head_from_mount_;  // R_k(τ + τ₀)
};

/// The rays of a sweep an estimator uses: valid, within the range gates, from the given scans,
/// thinned to at most `max_rays` by a deterministic stride.
struct RaySet {
    std::vector<Eigen::Index> ray;  ///< ray index into the sweep
    Eigen::ArrayXd range_m, theta_rad, pan_rad, tilt_rad, rate_rad_per_s;
    [[nodiscard]] Eigen::Index size() const { return range_m.size(); }
};
[[nodiscard]] RaySet select_rays(const Sweep& sweep, std::span<const Eigen::Index> scans, double min_range_m,
                                 double max_range_m, Eigen::Index max_rays, const Eigen::ArrayXd& pan_rate);
/// Projects every ray of `rays` with `rig` into the columns of `points` (resized).
void project(const RaySet& rays, const RigInstallation& rig, Eigen::Matrix3Xd& points);


/// The observability verdict on a normal matrix of `params` (after any nuisance parameters have
/// been eliminated): a parameter is unobservable when a near-null direction carries most of it
/// (weak_parameter_shares) or when, with the others free, moving it by one unit (1 rad, 1 m,
/// 1 s) moves the residuals by less than `min_sensitivity` RMS per residual: the scene then
/// reflects it only through noise.
struct Observability {
    std::vector<bool> observable;
    Eigen::VectorXd weak_share;
    Eigen::VectorXd sensitivity;  ///< RMS residual change per unit of the parameter, others free
};
[[nodiscard]] Observability assess_observability(const Eigen::MatrixXd& jtj, Eigen::Index residuals,
                                                 std::span<const Param> params, double unobservable_share);

/// The minimum RMS sensitivity (residual metres per unit) below which a parameter counts as
/// unobservable: 1 mm per degree for angles, 1 mm per 10 mm for lengths, 1 mm per ms for δt.
[[nodiscard]] double min_sensitivity(Param p) noexcept;

/// Marks `params` estimated in `result` with values from `rig` and σ from the diagonal of
/// `covariance`, and the observability; fills covariance_params/covariance.
void fill_estimates(CalibrationResult& result, std::span<const Param> params, const Eigen::MatrixXd& covariance,
                    const std::vector<bool>& observable);

}  // namespace r2d::calib::detail
