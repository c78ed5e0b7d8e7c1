#include "r2d/calib/alismail.hpp"

#include "cloud_tools.hpp"
#include "estimator.hpp"
#include "r2d/calib/planes.hpp"
#include "r2d/common/units.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

namespace r2d::calib {

namespace {

/// A correspondence between a point of cloud 2 and its unique nearest neighbour of cloud 1,
/// with the cloud-1 normal and planarity weight frozen for the inner solve.
struct Pair {
    Eigen::Index i1 = 0;
    Eigen::Index i2 = 0;
    Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
    double weight = 0.0;
    Eigen::Vector3d offset = Eigen::Vector3d::Zero();  // plane point − x1, frozen
};

/// Unique nearest-neighbour pairs: each point of cloud 2 proposes its nearest cloud-1 point;
/// each cloud-1 point keeps only its closest proposer, within the distance gate.
std::vector<Pair> associate(const Eigen::Matrix3Xd& x1, const Eigen::Matrix3Xd& x2, const detail::CloudIndex& index1,
                            const std::vector<detail::NormalEstimate>& normals1, double max_dist_sq,
                            bool at_centroid) {
    const Eigen::Index n1 = x1.cols();
    std::vector<Eigen::Index> best2(static_cast<std::size_t>(n1), -1);
    std::vector<double> best_d2(static_cast<std::size_t>(n1), std::numeric_limits<double>::infinity());
    for (Eigen::Index j = 0; j < x2.cols(); ++j) {
        std::uint32_t i = 0;
        double d2 = 0.0;
        if (index1.knn(x2.col(j).data(), 1, &i, &d2) != 1) continue;
        if (d2 > max_dist_sq) continue;
        if (d2 < best_d2[i]) {
            best_d2[i] = d2;
            best2[i] = j;
        }
    }
    std::vector<Pair> pairs;
    pairs.reserve(static_cast<std::size_t>(n1));
    for (Eigen::Index i = 0; i < n1; ++i) {
        const Eigen::Index j = best2[static_cast<std::size_t>(i)];
        const detail::NormalEstimate& ne = normals1[static_cast<std::size_t>(i)];
        if (j < 0 || !(ne.planarity > 0.0)) continue;
        pairs.push_back(Pair{i, j, ne.normal, ne.planarity,
                             at_centroid ? Eigen::Vector3d(ne.centroid - x1.col(i)) : Eigen::Vector3d::Zero()});
    }
    return pairs;
}

/// Columns of kAllParams for `params`.
std::vector<int> columns_of(std::span<const Param> params) {
    std::vector<int> cols;
    for (Param p : params) cols.push_back(static_cast<int>(p));
    return cols;
}

/// JᵀJ of the pair residuals when the per-pair normals are replaced by `normals` (pairs whose
/// entry is zero are skipped): the observability of the scene, free of the noise that
/// per-point normals put into the Jacobian.
Eigen::MatrixXd pair_information(const std::vector<Pair>& pairs, const std::vector<Eigen::Vector3d>& normals,
                                 const detail::RaySet& r1, const detail::RaySet& r2, const RigInstallation& rig,
                                 std::span<const Param> params, Eigen::Index& count) {
    const auto p = static_cast<Eigen::Index>(params.size());
    const std::vector<int> cols = columns_of(params);
    const detail::RayChain chain(rig);
    Eigen::MatrixXd jtj = Eigen::MatrixXd::Zero(p, p);
    Eigen::Matrix<double, 3, 6> j1, j2;
    Eigen::VectorXd row(p);
    count = 0;
    for (std::size_t k = 0; k < pairs.size(); ++k) {
        const Eigen::Vector3d& n = normals[k];
        if (n.isZero()) continue;
        const Pair& pr = pairs[k];
        (void)chain.point(r1.range_m[pr.i1], r1.theta_rad[pr.i1], r1.pan_rad[pr.i1], r1.tilt_rad[pr.i1],
                          r1.rate_rad_per_s[pr.i1], j1);
        (void)chain.point(r2.range_m[pr.i2], r2.theta_rad[pr.i2], r2.pan_rad[pr.i2], r2.tilt_rad[pr.i2],
                          r2.rate_rad_per_s[pr.i2], j2);
        const Eigen::Matrix<double, 1, 6> full = n.transpose() * (j1 - j2);
        for (Eigen::Index c = 0; c < p; ++c) row[c] = full[cols[static_cast<std::size_t>(c)]];
        jtj.noalias() += row * row.transpose();
        ++count;
    }
    return jtj;
}

/// What the scene can determine, from the pairs with the normals of its planes: a per-point
/// normal carries noise, which would lend a ceiling-only scene spurious information about γ and t.
detail::Observability observability_on_planes(const Eigen::Matrix3Xd& x1, const std::vector<Pair>& pairs,
                                              const detail::RaySet& r1, const detail::RaySet& r2,
                                              const RigInstallation& rig, std::span<const Param> params,
                                              CalibrationResult& result) {
    SegmentOptions so;
    so.min_points = std::max(200, static_cast<int>(x1.cols() / 200));
    const std::vector<PlaneSegment> segs = segment_planes(x1, so);
    std::vector<Eigen::Vector3d> plane_normal(static_cast<std::size_t>(x1.cols()), Eigen::Vector3d::Zero());
    for (const PlaneSegment& s : segs)
        for (Eigen::Index m : s.members) plane_normal[static_cast<std::size_t>(m)] = s.plane.normal;
    std::vector<Eigen::Vector3d> pair_normals(pairs.size(), Eigen::Vector3d::Zero());
    for (std::size_t k = 0; k < pairs.size(); ++k) pair_normals[k] = plane_normal[static_cast<std::size_t>(pairs[k].i1)];
    Eigen::Index used = 0;
    const Eigen::MatrixXd info = pair_information(pairs, pair_normals, r1, r2, rig, params, used);
    result.diagnostics.emplace_back("planes_for_observability", static_cast<double>(segs.size()));
    return detail::assess_observability(info, used, params, 0.5);
}

/// The LM problem of the parameters `active` around `base`: the weighted point-to-plane distances
/// of the pairs, with their normals and weights frozen.
LmFunction pair_problem(const std::vector<Pair>& pairs, const detail::RaySet& r1, const detail::RaySet& r2,
                        const std::vector<Param>& active, const RigInstallation& base) {
    const std::vector<int> cols = columns_of(active);
    const auto p = static_cast<Eigen::Index>(active.size());
    return [&pairs, &r1, &r2, active, base, cols, p](const Eigen::VectorXd& x, bool with_jacobian, LmEvaluation& out) {
        RigInstallation trial = base;
        unpack(trial, active, x);
        const detail::RayChain chain(trial);
        Eigen::Matrix<double, 3, 6> j1, j2;
        Eigen::VectorXd row(p);
        double cost = 0.0;
        for (const Pair& pr : pairs) {
            if (!with_jacobian) {
                const Eigen::Vector3d p1 = chain.point(r1.range_m[pr.i1], r1.theta_rad[pr.i1], r1.pan_rad[pr.i1],
                                                       r1.tilt_rad[pr.i1], r1.rate_rad_per_s[pr.i1]);
                const Eigen::Vector3d p2 = chain.point(r2.range_m[pr.i2], r2.theta_rad[pr.i2], r2.pan_rad[pr.i2],
                                                       r2.tilt_rad[pr.i2], r2.rate_rad_per_s[pr.i2]);
                const double e = pr.weight * pr.normal.dot(p1 + pr.offset - p2);
                cost += e * e;
                continue;
            }
            const Eigen::Vector3d p1 = chain.point(r1.range_m[pr.i1], r1.theta_rad[pr.i1], r1.pan_rad[pr.i1],
                                                   r1.tilt_rad[pr.i1], r1.rate_rad_per_s[pr.i1], j1);
            const Eigen::Vector3d p2 = chain.point(r2.range_m[pr.i2], r2.theta_rad[pr.i2], r2.pan_rad[pr.i2],
                                                   r2.tilt_rad[pr.i2], r2.rate_rad_per_s[pr.i2], j2);
            const double e = pr.weight * pr.normal.dot(p1 + pr.offset - p2);
            cost += e * e;
            const Eigen::Matrix<double, 1, 6> full = pr.weight * pr.normal.transpose() * (j1 - j2);
            for (Eigen::Index c = 0; c < p; ++c) row[c] = full[cols[static_cast<std::size_t>(c)]];
            out.jtj.noalias() += row * row.transpose();
            out.jtr.noalias() += row * e;
        }
        out.cost = cost;
        out.residuals = static_cast<Eigen::Index>(pairs.size());
        return std::isfinite(cost);
    };
}

/// §5.6: stop when the rotation and the translation both change less than their tolerances — or
/// every parameter less than sigma_tolerance·σ, where re-association only re-draws the noise.
struct RoundChange {
    bool settled = true;       ///< every parameter within its absolute tolerance
    bool within_sigma = true;  ///< every parameter within sigma_tolerance·σ
    double worst_sigmas = 0.0;
};

RoundChange change_of(const LmResult& lm, const Eigen::VectorXd& before, const std::vector<Param>& active,
                 const AlismailOptions& options) {
    const Eigen::MatrixXd cov_now = lm.covariance();
    RoundChange change;
    for (Eigen::Index c = 0; c < static_cast<Eigen::Index>(active.size()); ++c) {
        const double d = std::abs(lm.x[c] - before[c]);
        const double sigma = std::sqrt(std::max(cov_now(c, c), 0.0));
        double tolerance = options.translation_tolerance_m;
        switch (active[static_cast<std::size_t>(c)]) {
            case Param::alpha:
            case Param::gamma: tolerance = options.rotation_tolerance_deg / units::kDegPerRad; break;
            case Param::latency: tolerance = 1e-6; break;
            default: break;
        }
        if (d >= tolerance) change.settled = false;
        if (!(d < options.sigma_tolerance * sigma)) change.within_sigma = false;
        change.worst_sigmas = std::max(change.worst_sigmas, sigma > 0 ? d / sigma : 0.0);
    }
    return change;
}

/// The outer iterations: associate the halves, LM on the pairs, until the parameters settle.
class Iterations {
public:
    Iterations(const detail::RaySet& r1, const detail::RaySet& r2, const AlismailOptions& options,
               CalibrationResult& result)
        : active(options.params), observable(options.params.size(), true),
          sensitivity(Eigen::VectorXd::Zero(static_cast<Eigen::Index>(options.params.size()))), r1_(r1), r2_(r2),
          options_(options), result_(result) {}

    /// Refines `rig`; fails when the halves give too few pairs or residuals. Iterations that run
    /// their course without settling succeed (see `converged`).
    Result<> run(RigInstallation& rig);

    std::vector<Param> active;
    std::vector<bool> observable;  ///< per requested parameter
    Eigen::VectorXd sensitivity;   ///< per requested parameter
    LmResult lm;
    std::size_t pair_count = 0;
    bool converged = false;
    int outer = 0;
    double last_change_sigmas = 0.0;

private:
    const detail::RaySet& r1_;
    const detail::RaySet& r2_;
    const AlismailOptions& options_;
    CalibrationResult& result_;
};

Result<> Iterations::run(RigInstallation& rig) {
    Eigen::Matrix3Xd x1, x2;
    for (outer = 0; outer < std::max(1, options_.max_outer_iterations); ++outer) {
        detail::project(r1_, rig, x1);
        detail::project(r2_, rig, x2);
        const detail::CloudIndex index1(x1);
        const std::vector<detail::NormalEstimate> normals1 = detail::adaptive_normals(x1, index1, options_.normals_k);
        const std::vector<Pair> pairs = associate(x1, x2, index1, normals1, options_.max_neighbor_dist_sq_m2,
                                                  options_.residual_at_centroid);
        pair_count = pairs.size();
        const std::size_t min_pairs = std::max<std::size_t>(200, 20 * options_.params.size());
        if (pairs.size() < min_pairs)
            return fail("too few correspondences between the half sweeps: " + std::to_string(pairs.size()) +
                        " (need " + std::to_string(min_pairs) + "); is the scene within max_neighbor_dist?");
        if (outer == 0) {
            const detail::Observability obs =
                observability_on_planes(x1, pairs, r1_, r2_, rig, options_.params, result_);
            observable = obs.observable;
            sensitivity = obs.sensitivity;
            active.clear();
            for (std::size_t i = 0; i < options_.params.size(); ++i)
                if (observable[i]) active.push_back(options_.params[i]);
            if (active.empty()) break;
        }
        lm = levenberg_marquardt(pair_problem(pairs, r1_, r2_, active, rig), pack(rig, active), options_.lm);
        if (lm.stop == LmStop::invalid_start) return fail("the residuals cannot be evaluated at the start");
        const Eigen::VectorXd before = pack(rig, active);
        unpack(rig, active, lm.x);
        const RoundChange change = change_of(lm, before, active, options_);
        last_change_sigmas = change.worst_sigmas;
        if (change.settled || change.within_sigma) {
            converged = true;
            ++outer;
            break;
        }
    }
    return {};
}

/// The estimate with its covariance over the requested parameters, and the diagnostics.
void report(const Iterations& it, const AlismailOptions& options, Eigen::Index points_per_half,
            CalibrationResult& result) {
    const auto n = static_cast<Eigen::Index>(options.params.size());
    if (!it.active.empty()) {
        detail::fill_estimates(result, options.params, detail::spread_covariance(it.lm.covariance(), it.observable),
                               it.observable);
        result.diagnostics.emplace_back("rms_residual_mm", 1000.0 * std::sqrt(it.lm.residual_variance()));
        result.diagnostics.emplace_back("inner_lm_stop", static_cast<double>(it.lm.stop));
    } else {
        detail::fill_estimates(result, options.params, Eigen::MatrixXd::Zero(n, n), it.observable);
    }
    detail::add_sensitivities(result, options.params, it.sensitivity);
    result.diagnostics.emplace_back("pairs", static_cast<double>(it.pair_count));
    result.diagnostics.emplace_back("points_per_half", static_cast<double>(points_per_half));
    result.diagnostics.emplace_back("converged", it.converged ? 1.0 : 0.0);
}

/// The input checks of every estimator, then the Alismail stage's own.
Result<> check_options(const Sweep& sweep, const AlismailOptions& options) {
    if (Result<> ok = detail::check_input(sweep, options.params); !ok) return ok;
    if (options.normals_k < 3) return fail("normals_k must be at least 3");
    if (!(options.max_neighbor_dist_sq_m2 > 0.0)) return fail("max_neighbor_dist_sq_m2 must be positive");
    return detail::check_range_gates(options.min_range_m, options.max_range_m);
}

}  // namespace

CalibrationResult alismail_calibrate(const Sweep& sweep, const RigInstallation& initial,
                                     const AlismailOptions& options) {
    CalibrationResult result;
    detail::EstimatorRun run(result, "alismail", initial);
    auto failed = [&](std::string why) {
        run.fail(std::move(why));
        return result;
    };
    if (Result<> ok = check_options(sweep, options); !ok) return failed(ok.error().message);

    const SweepHalves halves = separate(sweep);
    if (halves.front.empty() || halves.followed.empty())
        return failed("the method needs two half sweeps (a 360° pan); the sweep travels " +
                    std::to_string(units::rad_to_deg(halves.travel_rad)) + "°");
    const Eigen::ArrayXd rate = sweep.pan_rate_rad_per_s();
    const detail::RaySet r1 = detail::select_rays(sweep, halves.front, options.min_range_m, options.max_range_m,
                                                  options.max_points_per_half, rate);
    const detail::RaySet r2 = detail::select_rays(sweep, halves.followed, options.min_range_m, options.max_range_m,
                                                  options.max_points_per_half, rate);
    const Eigen::Index min_points = std::max<Eigen::Index>(1000, 10 * options.normals_k);
    if (r1.size() < min_points || r2.size() < min_points)
        return failed("too few valid rays within the range gates: " + std::to_string(r1.size()) + " and " +
                    std::to_string(r2.size()) + " in the two halves (need " + std::to_string(min_points) + ")");

    RigInstallation rig = initial;
    Iterations it(r1, r2, options, result);
    if (Result<> ok = it.run(rig); !ok) return failed(ok.error().message);
    result.installation = rig;
    result.iterations = it.outer;
    report(it, options, std::min(r1.size(), r2.size()), result);
    if (it.active.empty()) return failed(detail::none_observable(options.params));
    if (!it.converged)
        return failed("no convergence in " + std::to_string(it.outer) + " outer iterations (last change " +
                    std::to_string(it.last_change_sigmas) + " sigma; inner stop: " + std::string(to_string(it.lm.stop)) +
                    ")");
    run.succeed();
    return result;
}

}  // namespace r2d::calib
