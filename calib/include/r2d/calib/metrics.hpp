// Quality metrics of a corrected cloud (the paper's Figure 11 and calibration.md §7): deviation of
// every point from its plane, its distribution (histogram and kernel density), the share within
// ±15 mm, the systematic error (RMS of 10 cm cell means, which averages the noise away), and wall
// thickness. No I/O.
#pragma once

#include "r2d/calib/planes.hpp"

#include <Eigen/Core>

#include <span>
#include <utility>
#include <vector>

namespace r2d::calib {

struct MetricsOptions {
    double within_m = 0.015;        ///< the paper's ±15 mm band
    double cell_m = 0.10;           ///< systematic error: cells of this size in the plane
    int min_points_per_cell = 5;
    double histogram_bin_m = 0.002;
    double histogram_half_width_m = 0.10;  ///< histogram and density span ±this
    int density_samples = 201;      ///< kernel density evaluated at this many points
};

/// Signed deviations (m) of the member points from a plane, and what they say.
struct DeviationStats {
    int points = 0;
    double mean_m = 0.0;
    double mean_abs_m = 0.0;
    double rms_m = 0.0;
    double within_fraction = 0.0;     ///< share with |dev| <= within_m
    double systematic_rms_m = 0.0;    ///< RMS over cells of the cell mean deviation
    int cells = 0;
    double thickness_m = 0.0;         ///< P97.5 − P2.5 of the deviation (a wall's apparent thickness)
};

struct Histogram {
    double min_m = 0.0;
    double bin_m = 0.0;
    std::vector<int> counts;          ///< bin i covers [min + i·bin, min + (i+1)·bin)
    int below = 0, above = 0;         ///< outside the span
};

struct KernelDensity {
    double bandwidth_m = 0.0;         ///< Gaussian kernel, Silverman's rule
    std::vector<double> x_m;
    std::vector<double> density;      ///< per metre; integrates to ~1 over the span
};

/// The deviation of `members` of `points_m` from `plane` (any plane: fitted or the truth).
/// Columns that are not finite (NaN rays) are skipped; no members give points = 0. A member index
/// outside the cloud throws std::invalid_argument (a caller's bug, not bad data). The cells of the
/// systematic error tile the plane in the 2D coordinates of plane_basis().
[[nodiscard]] DeviationStats deviation_stats(const Eigen::Ref<const Eigen::Matrix3Xd>& points_m,
                                             std::span<const Eigen::Index> members, const FittedPlane& plane,
                                             const MetricsOptions& options = {});

/// The signed distances of the finite `members` of `points_m` from `plane`, in member order.
[[nodiscard]] std::vector<double> deviations_m(const Eigen::Ref<const Eigen::Matrix3Xd>& points_m,
                                              std::span<const Eigen::Index> members, const FittedPlane& plane);

/// Two unit vectors that complete `normal` to a right-handed orthonormal basis (e1, e2, n): the
/// plane's 2D coordinates. Deterministic for a normal.
[[nodiscard]] std::pair<Eigen::Vector3d, Eigen::Vector3d> plane_basis(const Eigen::Vector3d& normal);

/// Counts of the finite `values_m` in `bins` bins of `bin_m` from `min_m` (bin_m > 0 and bins >= 1,
/// else every value is counted below or above).
[[nodiscard]] Histogram histogram(std::span<const double> values_m, double min_m, double bin_m, int bins);

/// The Gaussian kernel density of the finite `values_m` (Silverman's rule:
/// h = 0.9·min(s, IQR/1.34)·n^(−1/5)) at `samples` points spanning [min_m, max_m]. The density is
/// normalised by the count of all finite values, so it integrates to the share inside the span.
/// Evaluated through a histogram of bins ≤ h/10 (a relative error ~1e-3, at
/// O(bins·samples) instead of O(n·samples)). Fewer than 2 values or a zero spread: an empty result.
[[nodiscard]] KernelDensity kernel_density(std::span<const double> values_m, double min_m, double max_m,
                                           int samples);

struct PlaneMetrics {
    FittedPlane plane;
    DeviationStats stats;
};

struct QualityMetrics {
    std::vector<PlaneMetrics> planes;  ///< every segment, in the segmentation's order
    bool has_ceiling = false;
    PlaneMetrics ceiling;              ///< the largest ceiling segment
    Histogram ceiling_histogram;
    KernelDensity ceiling_density;
    double wall_thickness_m = 0.0;     ///< mean over walls (0 when none)
};

/// Metrics of a cloud over its segmentation (segment_planes).
[[nodiscard]] QualityMetrics quality_metrics(const Eigen::Ref<const Eigen::Matrix3Xd>& points_m,
                                             std::span<const PlaneSegment> segments,
                                             const MetricsOptions& options = {});

}  // namespace r2d::calib
