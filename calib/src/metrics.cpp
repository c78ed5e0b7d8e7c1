#include "r2d/calib/metrics.hpp"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>
#include <unordered_map>

namespace r2d::calib {
namespace {

// Linear interpolation between order statistics (the "type 7" quantile); `v` is reordered.
double quantile(std::vector<double>& v, double q) {
    if (v.empty()) return 0.0;
    const double pos = q * static_cast<double>(v.size() - 1);
    const auto lo = static_cast<std::size_t>(std::floor(pos));
    const double frac = pos - static_cast<double>(lo);
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(lo), v.end());
    const double a = v[lo];
    if (frac == 0.0 || lo + 1 >= v.size()) return a;
    // The next order statistic is the minimum of the part above lo.
    const double b = *std::min_element(v.begin() + static_cast<std::ptrdiff_t>(lo) + 1, v.end());
    return a + frac * (b - a);
}

void check_members(Eigen::Index columns, std::span<const Eigen::Index> members) {
    for (const Eigen::Index k : members)
        if (k < 0 || k >= columns)
            throw std::invalid_argument("metrics: member " + std::to_string(k) + " is outside the cloud of " +
                                        std::to_string(columns) + " points");
}

// A cell of the plane's 2D grid as one key (cell indices are far below 2^31 for any room).
std::int64_t cell_key(double u_m, double v_m, double cell_m) {
    const auto iu = static_cast<std::int64_t>(std::floor(u_m / cell_m));
    const auto iv = static_cast<std::int64_t>(std::floor(v_m / cell_m));
    return (iu << 32) ^ (iv & 0xffffffffLL);
}

}  // namespace

std::pair<Eigen::Vector3d, Eigen::Vector3d> plane_basis(const Eigen::Vector3d& normal) {
    const Eigen::Vector3d n = normal.normalized();
    // Start from the world axis least aligned with n, so the cross product is well conditioned;
    // for a ceiling (n ≈ ±z) e1 is then close to x and e2 to ±y.
    const Eigen::Vector3d a = n.cwiseAbs();
    Eigen::Vector3d axis = Eigen::Vector3d::UnitX();
    if (a.y() < a.x() && a.y() <= a.z()) axis = Eigen::Vector3d::UnitY();
    else if (a.z() < a.x() && a.z() < a.y()) axis = Eigen::Vector3d::UnitZ();
    const Eigen::Vector3d e1 = (axis - n * n.dot(axis)).normalized();
    return {e1, n.cross(e1)};
}

std::vector<double> deviations_m(const Eigen::Ref<const Eigen::Matrix3Xd>& points_m,
                                 std::span<const Eigen::Index> members, const FittedPlane& plane) {
    check_members(points_m.cols(), members);
    std::vector<double> out;
    out.reserve(members.size());
    for (const Eigen::Index k : members) {
        const auto p = points_m.col(k);
        if (!p.allFinite()) continue;
        out.push_back(plane.distance_m(p));
    }
    return out;
}

DeviationStats deviation_stats(const Eigen::Ref<const Eigen::Matrix3Xd>& points_m,
                               std::span<const Eigen::Index> members, const FittedPlane& plane,
                               const MetricsOptions& options) {
    check_members(points_m.cols(), members);
    DeviationStats stats;
    const auto [e1, e2] = plane_basis(plane.normal);
    struct Cell {
        double sum = 0.0;
        int count = 0;
    };
    std::unordered_map<std::int64_t, Cell> cells;
    const bool use_cells = options.cell_m > 0.0 && std::isfinite(options.cell_m);
    std::vector<double> dev;
    dev.reserve(members.size());
    double sum = 0.0, sum_abs = 0.0, sum_sq = 0.0;
    int within = 0;
    for (const Eigen::Index k : members) {
        const Eigen::Vector3d p = points_m.col(k);
        if (!p.allFinite()) continue;
        const double d = plane.distance_m(p);
        dev.push_back(d);
        sum += d;
        sum_abs += std::abs(d);
        sum_sq += d * d;
        within += std::abs(d) <= options.within_m ? 1 : 0;
        if (use_cells) {
            Cell& c = cells[cell_key(e1.dot(p), e2.dot(p), options.cell_m)];
            c.sum += d;
            ++c.count;
        }
    }
    stats.points = static_cast<int>(dev.size());
    if (stats.points == 0) return stats;
    const double n = stats.points;
    stats.mean_m = sum / n;
    stats.mean_abs_m = sum_abs / n;
    stats.rms_m = std::sqrt(sum_sq / n);
    stats.within_fraction = within / n;
    // The mean deviation of a cell averages the noise away (σ/√m for m points), so what is left
    // is the shape error a calibration leaves: a bent or doubled ceiling.
    double cell_sq = 0.0;
    for (const auto& [key, c] : cells) {
        if (c.count < std::max(1, options.min_points_per_cell)) continue;
        const double mean = c.sum / c.count;
        cell_sq += mean * mean;
        ++stats.cells;
    }
    stats.systematic_rms_m = stats.cells > 0 ? std::sqrt(cell_sq / stats.cells) : 0.0;
    const double p975 = quantile(dev, 0.975);
    const double p025 = quantile(dev, 0.025);
    stats.thickness_m = p975 - p025;
    return stats;
}

Histogram histogram(std::span<const double> values_m, double min_m, double bin_m, int bins) {
    Histogram h;
    h.min_m = min_m;
    h.bin_m = bin_m;
    const bool usable = bins >= 1 && bin_m > 0.0 && std::isfinite(bin_m) && std::isfinite(min_m);
    h.counts.assign(usable ? static_cast<std::size_t>(bins) : 0U, 0);
    for (const double v : values_m) {
        if (!std::isfinite(v)) continue;
        if (v < min_m) {
            ++h.below;
            continue;
        }
        const double bin = usable ? std::floor((v - min_m) / bin_m) : 0.0;
        if (!usable || bin >= bins) ++h.above;
        else ++h.counts[static_cast<std::size_t>(bin)];
    }
    return h;
}

KernelDensity kernel_density(std::span<const double> values_m, double min_m, double max_m, int samples) {
    KernelDensity kd;
    std::vector<double> v;
    v.reserve(values_m.size());
    for (const double x : values_m)
        if (std::isfinite(x)) v.push_back(x);
    if (v.size() < 2 || samples < 2 || !(max_m > min_m) || !std::isfinite(min_m) || !std::isfinite(max_m)) return kd;
    const double n = static_cast<double>(v.size());
    double mean = 0.0;
    for (const double x : v) mean += x;
    mean /= n;
    double ss = 0.0;
    for (const double x : v) ss += (x - mean) * (x - mean);
    const double sd = std::sqrt(ss / (n - 1.0));
    std::vector<double> scratch = v;
    const double iqr = quantile(scratch, 0.75) - quantile(scratch, 0.25);
    const double spread = iqr > 0.0 ? std::min(sd, iqr / 1.34) : sd;
    const double h = 0.9 * spread * std::pow(n, -0.2);
    if (!(h > 0.0)) return kd;
    kd.bandwidth_m = h;

    // Values farther than 8h from the span add nothing measurable (e^-32) at the sample points.
    const double lo = min_m - 8.0 * h, hi = max_m + 8.0 * h;
    const double fine_bin = std::min(h / 10.0, (hi - lo) / 64.0);
    const auto bins = static_cast<std::size_t>(std::min(std::ceil((hi - lo) / fine_bin), 1e7));
    std::vector<double> counts(bins, 0.0);
    for (const double x : v) {
        if (x < lo || x >= hi) continue;
        counts[std::min(bins - 1, static_cast<std::size_t>((x - lo) / fine_bin))] += 1.0;
    }
    const double norm = 1.0 / (n * h * std::sqrt(2.0 * std::numbers::pi));
    kd.x_m.resize(static_cast<std::size_t>(samples));
    kd.density.resize(static_cast<std::size_t>(samples));
    for (int i = 0; i < samples; ++i) {
        const double x = min_m + (max_m - min_m) * i / (samples - 1);
        // Only bins within 8h of x matter.
        const auto first = static_cast<std::size_t>(std::max(0.0, std::floor((x - 8.0 * h - lo) / fine_bin)));
        const auto last = std::min(bins, static_cast<std::size_t>(std::ceil((x + 8.0 * h - lo) / fine_bin)) + 1);
        double f = 0.0;
        for (std::size_t b = first; b < last; ++b) {
            if (counts[b] == 0.0) continue;
            const double z = (x - (lo + (static_cast<double>(b) + 0.5) * fine_bin)) / h;
            f += counts[b] * std::exp(-0.5 * z * z);
        }
        kd.x_m[static_cast<std::size_t>(i)] = x;
        kd.density[static_cast<std::size_t>(i)] = f * norm;
    }
    return kd;
}

QualityMetrics quality_metrics(const Eigen::Ref<const Eigen::Matrix3Xd>& points_m,
                               std::span<const PlaneSegment> segments, const MetricsOptions& options) {
    QualityMetrics q;
    std::size_t ceiling_members = 0;
    const PlaneSegment* ceiling = nullptr;
    double wall_thickness_sum = 0.0;
    int walls = 0;
    for (const PlaneSegment& segment : segments) {
        PlaneMetrics m{segment.plane, deviation_stats(points_m, segment.members, segment.plane, options)};
        if (segment.plane.kind == PlaneKind::ceiling && segment.members.size() > ceiling_members) {
            ceiling = &segment;
            ceiling_members = segment.members.size();
            q.ceiling = m;
        }
        if (segment.plane.kind == PlaneKind::wall && m.stats.points > 0) {
            wall_thickness_sum += m.stats.thickness_m;
            ++walls;
        }
        q.planes.push_back(std::move(m));
    }
    q.wall_thickness_m = walls > 0 ? wall_thickness_sum / walls : 0.0;
    if (ceiling != nullptr && q.ceiling.stats.points > 0) {
        q.has_ceiling = true;
        const std::vector<double> dev = deviations_m(points_m, ceiling->members, ceiling->plane);
        const double half = options.histogram_half_width_m;
        const int bins = options.histogram_bin_m > 0.0
                             ? static_cast<int>(std::lround(2.0 * half / options.histogram_bin_m))
                             : 0;
        q.ceiling_histogram = histogram(dev, -half, options.histogram_bin_m, bins);
        q.ceiling_density = kernel_density(dev, -half, half, options.density_samples);
    }
    return q;
}

}  // namespace r2d::calib
