#include "r2d/calib/planes.hpp"

#include "cloud_tools.hpp"
#include "r2d/common/units.hpp"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <random>

namespace r2d::calib {

std::string_view to_string(PlaneKind k) noexcept {
    switch (k) {
        case PlaneKind::ceiling: return "ceiling";
        case PlaneKind::floor: return "floor";
        case PlaneKind::wall: return "wall";
        case PlaneKind::other: return "other";
    }
    return "unknown";
}

namespace {

/// Running first and second moments of a point set (shifted by a reference to keep the
/// scatter well conditioned far from the origin).
struct Moments {
    Eigen::Vector3d ref = Eigen::Vector3d::Zero();
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    Eigen::Matrix3d sum_sq = Eigen::Matrix3d::Zero();
    long long n = 0;
    void add(const Eigen::Vector3d& p) {
        if (n == 0) ref = p;
        const Eigen::Vector3d d = p - ref;
        sum += d;
        sum_sq.noalias() += d * d.transpose();
        ++n;
    }
};

FittedPlane plane_from_moments(const Moments& m) {
    FittedPlane f;
    if (m.n < 3) return f;
    const double n = static_cast<double>(m.n);
    const Eigen::Vector3d mean_d = m.sum / n;
    const Eigen::Matrix3d scatter = m.sum_sq / n - mean_d * mean_d.transpose();
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(scatter);
    const Eigen::Vector3d l = eig.eigenvalues().cwiseMax(0.0);
    // Collinear (or coincident) points do not define a plane.
    if (!(l[2] > 0.0) || l[1] <= 1e-12 * l[2]) return f;
    Eigen::Vector3d normal = eig.eigenvectors().col(0).normalized();
    const Eigen::Vector3d centroid = m.ref + mean_d;
    double offset = normal.dot(centroid);
    // Orient toward the origin (the rig): the origin is in front, n·0 − d > 0.
    if (offset > 0.0) {
        normal = -normal;
        offset = -offset;
    }
    f.normal = normal;
    f.offset_m = offset;
    f.points = static_cast<int>(m.n);
    f.rms_m = std::sqrt(l[0]);
    return f;
}

PlaneKind classify(const FittedPlane& plane, const SegmentOptions& o) {
    const double up = std::abs(plane.normal.z());
    const double horizontal_cos = std::cos(units::deg_to_rad(o.horizontal_tolerance_deg));
    const double vertical_sin = std::sin(units::deg_to_rad(o.vertical_tolerance_deg));
    if (up >= horizontal_cos) {
        // The foot of the perpendicular from the rig, −offset·n... the plane's closest point to
        // the origin is offset·n; above the rig means its z is positive.
        return plane.offset_m * plane.normal.z() > 0.0 ? PlaneKind::ceiling : PlaneKind::floor;
    }
    if (up <= vertical_sin) return PlaneKind::wall;
    return PlaneKind::other;
}

/// Deterministic integer draw in [0, n) from a 64-bit generator (no library distribution, so
/// the same seed gives the same planes everywhere).
std::size_t draw(std::mt19937_64& rng, std::size_t n) { return static_cast<std::size_t>(rng() % n); }

}  // namespace

FittedPlane fit_plane(const Eigen::Ref<const Eigen::Matrix3Xd>& points_m, std::span<const Eigen::Index> members) {
    Moments m;
    if (members.empty()) {
        for (Eigen::Index i = 0; i < points_m.cols(); ++i)
            if (points_m.col(i).allFinite()) m.add(points_m.col(i));
    } else {
        for (Eigen::Index i : members)
            if (i >= 0 && i < points_m.cols() && points_m.col(i).allFinite()) m.add(points_m.col(i));
    }
    return plane_from_moments(m);
}

namespace {

/// The planes hypothesised on a deterministic subsample of the cloud, with normals from a k-d
/// tree: hypotheses are (point, normal) pairs of planar neighbourhoods, so a small wall is found
/// as readily as the ceiling.
class PlaneSearch {
public:
    PlaneSearch(const Eigen::Ref<const Eigen::Matrix3Xd>& points_m, const std::vector<Eigen::Index>& valid,
                const SegmentOptions& options)
        : ns_(std::min(kSample, valid.size())), sample_(subsample(points_m, valid, ns_)), index_(sample_),
          normals_(detail::adaptive_normals(sample_, index_, 20)), gate_(options.inlier_distance_m),
          normal_cos_(std::cos(units::deg_to_rad(25.0))),
          min_sample_points_(std::max(3.0, options.min_points * (static_cast<double>(ns_) /
                                                                 static_cast<double>(valid.size())))),
          taken_(ns_, 0), rng_(options.seed) {}

    /// Up to `max_planes` planes, largest first, each taking its inliers out of the sample.
    std::vector<FittedPlane> find(int max_planes);

private:
    static constexpr std::size_t kSample = 30000;

    static Eigen::Matrix3Xd subsample(const Eigen::Ref<const Eigen::Matrix3Xd>& points_m,
                                      const std::vector<Eigen::Index>& valid, std::size_t ns) {
        Eigen::Matrix3Xd sample(3, static_cast<Eigen::Index>(ns));
        for (std::size_t j = 0; j < ns; ++j) {
            const std::size_t c = static_cast<std::size_t>((static_cast<double>(j) + 0.5) *
                                                           static_cast<double>(valid.size()) / static_cast<double>(ns));
            sample.col(static_cast<Eigen::Index>(j)) = points_m.col(valid[std::min(c, valid.size() - 1)]);
        }
        return sample;
    }

    int count_inliers(const Eigen::Vector3d& n, double d, bool use_normals, Moments* m) const {
        int count = 0;
        for (std::size_t j = 0; j < ns_; ++j) {
            if (taken_[j]) continue;
            const auto jj = static_cast<Eigen::Index>(j);
            if (std::abs(n.dot(sample_.col(jj)) - d) > gate_) continue;
            if (use_normals && std::abs(normals_[j].normal.dot(n)) < normal_cos_) continue;
            ++count;
            if (m) m->add(sample_.col(jj));
        }
        return count;
    }

    /// The best of a round of hypotheses from the untaken planar points; false when too few are left.
    bool best_hypothesis(std::vector<std::size_t>& candidates, int& best, Eigen::Vector3d& best_n, double& best_d);

    std::size_t ns_;
    Eigen::Matrix3Xd sample_;
    detail::CloudIndex index_;
    std::vector<detail::NormalEstimate> normals_;
    double gate_;
    double normal_cos_;
    double min_sample_points_;
    std::vector<char> taken_;
    std::mt19937_64 rng_;
};

bool PlaneSearch::best_hypothesis(std::vector<std::size_t>& candidates, int& best, Eigen::Vector3d& best_n,
                                  double& best_d) {
    candidates.clear();
    for (std::size_t j = 0; j < ns_; ++j)
        if (!taken_[j] && normals_[j].planarity > 0.5) candidates.push_back(j);
    if (candidates.size() < 3) return false;
    constexpr int kHypotheses = 48;
    for (int h = 0; h < kHypotheses; ++h) {
        const std::size_t j = candidates[draw(rng_, candidates.size())];
        const Eigen::Vector3d n = normals_[j].normal;
        const double d = n.dot(sample_.col(static_cast<Eigen::Index>(j)));
        const int c = count_inliers(n, d, true, nullptr);
        if (c > best) {
            best = c;
            best_n = n;
            best_d = d;
        }
    }
    return true;
}

std::vector<FittedPlane> PlaneSearch::find(int max_planes) {
    std::vector<FittedPlane> planes;
    std::vector<std::size_t> candidates;
    while (static_cast<int>(planes.size()) < max_planes) {
        int best = 0;
        Eigen::Vector3d best_n = Eigen::Vector3d::UnitZ();
        double best_d = 0.0;
        if (!best_hypothesis(candidates, best, best_n, best_d)) break;
        if (best < min_sample_points_) break;
        // Refine: refit on the inliers (TLS), recount, twice.
        FittedPlane f;
        for (int it = 0; it < 2; ++it) {
            Moments m;
            count_inliers(best_n, best_d, true, &m);
            f = plane_from_moments(m);
            if (f.points == 0) break;
            best_n = f.normal;
            best_d = f.offset_m;
        }
        if (f.points < min_sample_points_) {
            // A degenerate refit: retire the hypothesis' inliers so the loop moves on.
            break;
        }
        for (std::size_t j = 0; j < ns_; ++j) {
            if (taken_[j]) continue;
            if (std::abs(f.distance_m(sample_.col(static_cast<Eigen::Index>(j)))) <= gate_) taken_[j] = 1;
        }
        planes.push_back(f);
    }
    return planes;
}

/// Every valid point joins its nearest plane within the gate (none where `exclude_ambiguous` and
/// two are within it); the planes are refitted on their points; once more. The owner per point.
std::vector<int> assign_points(const Eigen::Ref<const Eigen::Matrix3Xd>& points_m, const std::vector<Eigen::Index>& valid,
                               const SegmentOptions& options, std::vector<FittedPlane>& planes) {
    const double gate = options.inlier_distance_m;
    std::vector<int> owner(static_cast<std::size_t>(points_m.cols()), -1);
    for (int pass = 0; pass < 2; ++pass) {
        std::vector<Moments> moments(planes.size());
        for (Eigen::Index i : valid) {
            const Eigen::Vector3d p = points_m.col(i);
            int best = -1, within = 0;
            double best_dist = gate;
            for (std::size_t k = 0; k < planes.size(); ++k) {
                const double dist = std::abs(planes[k].distance_m(p));
                within += dist <= gate ? 1 : 0;
                if (dist <= best_dist) {
                    best_dist = dist;
                    best = static_cast<int>(k);
                }
            }
            if (options.exclude_ambiguous && within > 1) best = -1;
            owner[static_cast<std::size_t>(i)] = best;
            if (best >= 0) moments[static_cast<std::size_t>(best)].add(p);
        }
        for (std::size_t k = 0; k < planes.size(); ++k) {
            const FittedPlane f = plane_from_moments(moments[k]);
            if (f.points > 0) planes[k] = f;
            else planes[k].points = 0;
        }
    }
    return owner;
}

}  // namespace

std::vector<PlaneSegment> segment_planes(const Eigen::Ref<const Eigen::Matrix3Xd>& points_m,
                                         const SegmentOptions& options) {
    std::vector<PlaneSegment> out;
    std::vector<Eigen::Index> valid;
    valid.reserve(static_cast<std::size_t>(points_m.cols()));
    for (Eigen::Index i = 0; i < points_m.cols(); ++i)
        if (points_m.col(i).allFinite()) valid.push_back(i);
    if (valid.size() < 3 || options.max_planes <= 0 || !(options.inlier_distance_m > 0.0)) return out;

    // 1. Planes from hypotheses on a subsample; 2. every point to its plane.
    std::vector<FittedPlane> planes = PlaneSearch(points_m, valid, options).find(options.max_planes);
    if (planes.empty()) return out;
    const std::vector<int> owner = assign_points(points_m, valid, options, planes);

    std::vector<PlaneSegment> segments(planes.size());
    for (std::size_t k = 0; k < planes.size(); ++k) segments[k].plane = planes[k];
    for (Eigen::Index i : valid) {
        const int o = owner[static_cast<std::size_t>(i)];
        if (o >= 0) segments[static_cast<std::size_t>(o)].members.push_back(i);
    }
    for (PlaneSegment& s : segments) {
        if (static_cast<int>(s.members.size()) < options.min_points || s.plane.points == 0) continue;
        s.plane = fit_plane(points_m, s.members);
        if (s.plane.points == 0) continue;
        s.plane.kind = classify(s.plane, options);
        out.push_back(std::move(s));
    }
    std::stable_sort(out.begin(), out.end(),
                     [](const PlaneSegment& a, const PlaneSegment& b) { return a.members.size() > b.members.size(); });
    return out;
}

}  // namespace r2d::calib
