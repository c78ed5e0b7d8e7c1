#include "r2d/calib/joint.hpp"

#include "cloud_tools.hpp"
#include "estimator.hpp"
#include "r2d/common/units.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <nlopt.hpp>

#include <algorithm>
#include <cmath>
#include <string>

namespace r2d::calib {

namespace {

/// The self-consistency cost of the global start: the two half sweeps, thinned, must describe
/// the same surfaces, so each point of the second half should have a close neighbour in the
/// first. Cost: the mean squared nearest-neighbour distance, truncated at `cap_m` (a half's
/// point beyond the other's coverage adds a constant). It grows with any misalignment from the
/// sampling floor, without the saturation of a voxel test, and needs no normals.
class HalfConsistency {
public:
    HalfConsistency(const detail::RaySet& first, const detail::RaySet& second, const RigInstallation& base,
                    std::vector<Param> vars, double cap_m)
        : first_(first), second_(second), base_(base), vars_(std::move(vars)), cap_sq_(cap_m * cap_m) {}

    double operator()(const std::vector<double>& x) {
        ++evaluations;
        RigInstallation rig = base_;
        for (std::size_t i = 0; i < vars_.size(); ++i) set(rig, vars_[i], x[i]);
        detail::project(first_, rig, x1_);
        detail::project(second_, rig, x2_);
        const detail::CloudIndex index(x1_);
        double total = 0.0;
        for (Eigen::Index j = 0; j < x2_.cols(); ++j) {
            std::uint32_t i = 0;
            double d2 = cap_sq_;
            if (index.knn(x2_.col(j).data(), 1, &i, &d2) != 1) d2 = cap_sq_;
            total += std::min(d2, cap_sq_);
        }
        return total / static_cast<double>(std::max<Eigen::Index>(x2_.cols(), 1));
    }
    int evaluations = 0;

private:
    const detail::RaySet& first_;
    const detail::RaySet& second_;
    RigInstallation base_;
    std::vector<Param> vars_;
    double cap_sq_;
    Eigen::Matrix3Xd x1_, x2_;
};

/// One plane of the LM: a reference normal with a tangent basis (the unknowns are two tangent
/// components and an offset change) and the rays that belong to it.
struct PlaneUnknown {
    Eigen::Vector3d n0, e1, e2;
    double d0 = 0.0;
    std::vector<Eigen::Index> members;  // indices into the RaySet
    PlaneKind kind = PlaneKind::other;
};

/// The plane block eliminated: S = A − B·D⁻¹·Bᵀ for the first `pc` rows of `jtj`.
Eigen::MatrixXd schur_calibration(const Eigen::MatrixXd& jtj, Eigen::Index pc) {
    const Eigen::Index np = jtj.rows() - pc;
    if (np == 0) return jtj;
    const Eigen::MatrixXd a = jtj.topLeftCorner(pc, pc);
    const Eigen::MatrixXd b = jtj.topRightCorner(pc, np);
    const Eigen::MatrixXd d = jtj.bottomRightCorner(np, np);
    // D is block diagonal and positive definite for planes with ≥ 3 spread points; a tiny ridge
    // keeps a degenerate plane from poisoning the calibration block.
    Eigen::MatrixXd dr = d;
    dr.diagonal().array() += 1e-12 * (d.diagonal().array().abs().maxCoeff() + 1.0);
    const Eigen::LDLT<Eigen::MatrixXd> ldlt(dr);
    return a - b * ldlt.solve(b.transpose());
}

Eigen::MatrixXd pinv_spd(const Eigen::MatrixXd& a) {
    if (a.rows() == 0) return a;
    Eigen::VectorXd d(a.rows());
    for (Eigen::Index i = 0; i < a.rows(); ++i) d[i] = a(i, i) > 0 ? 1.0 / std::sqrt(a(i, i)) : 0.0;
    const Eigen::MatrixXd c = d.asDiagonal() * a * d.asDiagonal();
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(c);
    const double lmax = std::max(eig.eigenvalues().maxCoeff(), 1e-300);
    Eigen::VectorXd inv(a.rows());
    for (Eigen::Index i = 0; i < a.rows(); ++i)
        inv[i] = eig.eigenvalues()[i] > 1e-12 * lmax ? 1.0 / eig.eigenvalues()[i] : 0.0;
    return d.asDiagonal() * (eig.eigenvectors() * inv.asDiagonal() * eig.eigenvectors().transpose()) * d.asDiagonal();
}

/// The parameters to estimate: δt is a gauge under a constant pan speed (it only shifts the pan
/// zero), so it is dropped, and reported, when the rays' pan rates do not vary; and it is held
/// when the scan times are not settled (Sweep::scan_times_settled).
std::vector<Param> candidates_of(const detail::RaySet& rays, bool scan_times_settled, const JointOptions& options,
                                 CalibrationResult& result) {
    std::vector<Param> candidates;
    for (Param p : options.params) {
        if (p == Param::latency && !scan_times_settled) {
            result.diagnostics.emplace_back("latency_unsettled_times", 1.0);
            continue;
        }
        if (p == Param::latency) {
            const double lo = rays.rate_rad_per_s.minCoeff(), hi = rays.rate_rad_per_s.maxCoeff();
            const double scale = std::max(std::abs(lo), std::abs(hi));
            if (!(scale > 0.0) || hi - lo <= 0.01 * scale) {
                result.diagnostics.emplace_back("latency_gauge", 1.0);
                continue;
            }
        }
        candidates.push_back(p);
    }
    return candidates;
}

/// The variables of the global start: the candidates with a positive bound, and their box
/// around `rig`.
struct GlobalVariables {
    std::vector<Param> vars;
    std::vector<double> lower, upper, x;
};

GlobalVariables global_variables(const std::vector<Param>& candidates, const RigInstallation& rig,
                                 const JointOptions& options) {
    GlobalVariables g;
    for (Param p : candidates) {
        double bound = 0.0;
        switch (p) {
            case Param::alpha: bound = options.alpha_bound_deg / units::kDegPerRad; break;
            case Param::gamma: bound = options.gamma_bound_deg / units::kDegPerRad; break;
            case Param::tx:
            case Param::ty: bound = options.t_bound_m; break;
            default: break;
        }
        if (!(bound > 0.0)) continue;
        g.vars.push_back(p);
        g.x.push_back(get(rig, p));
        g.lower.push_back(get(rig, p) - bound);
        g.upper.push_back(get(rig, p) + bound);
    }
    return g;
}

/// NLopt DIRECT-L, then BOBYQA from its best point, on `cost` within the box of `g`; `rig` moves
/// to the last point.
void minimise_consistency(HalfConsistency& cost, const GlobalVariables& g, const JointOptions& options,
                          RigInstallation& rig, CalibrationResult& result) {
    auto f = [](const std::vector<double>& v, std::vector<double>& /*grad*/, void* data) {
        return (*static_cast<HalfConsistency*>(data))(v);
    };
    const auto n = static_cast<unsigned>(g.vars.size());
    try {
        nlopt::opt global(nlopt::GN_DIRECT_L, n);
        global.set_lower_bounds(g.lower);
        global.set_upper_bounds(g.upper);
        global.set_min_objective(f, &cost);
        global.set_maxeval(options.global_evaluations);
        double best = 0.0;
        std::vector<double> xg = g.x;
        (void)global.optimize(xg, best);
        for (std::size_t i = 0; i < g.vars.size(); ++i) set(rig, g.vars[i], xg[i]);
        nlopt::opt local(nlopt::LN_BOBYQA, n);
        local.set_lower_bounds(g.lower);
        local.set_upper_bounds(g.upper);
        local.set_min_objective(f, &cost);
        std::vector<double> steps;
        for (std::size_t i = 0; i < g.vars.size(); ++i) steps.push_back(0.02 * (g.upper[i] - g.lower[i]));
        local.set_initial_step(steps);
        local.set_maxeval(options.local_evaluations);
        local.set_xtol_abs(1e-5);
        (void)local.optimize(xg, best);
        for (std::size_t i = 0; i < g.vars.size(); ++i) set(rig, g.vars[i], xg[i]);
    } catch (const std::exception&) {
        // NLopt stops by exception on roundoff-limited progress; its last point stands.
        result.diagnostics.emplace_back("global_start_exception", 1.0);
    }
}

/// 1. Bounded global start on the self-consistency cost of the two half sweeps.
void global_start(const Sweep& sweep, const Eigen::ArrayXd& rate, const std::vector<Param>& candidates,
                  const JointOptions& options, RigInstallation& rig, CalibrationResult& result) {
    const GlobalVariables g = global_variables(candidates, rig, options);
    if (g.vars.empty()) return;
    const SweepHalves halves = separate(sweep);
    const detail::RaySet h1 = detail::select_rays(sweep, halves.front, options.min_range_m, options.max_range_m,
                                                  options.global_points_per_half, rate);
    const detail::RaySet h2 = detail::select_rays(sweep, halves.followed, options.min_range_m, options.max_range_m,
                                                  options.global_points_per_half, rate);
    // The consistency cost needs both halves of a 360° pan; without them the LM starts from
    // `initial` (reported as global_start_skipped).
    if (h1.size() < 100 || h2.size() < 100) {
        result.diagnostics.emplace_back("global_start_skipped", 1.0);
        return;
    }
    HalfConsistency cost(h1, h2, rig, g.vars, 0.5);
    minimise_consistency(cost, g, options, rig, result);
    result.diagnostics.emplace_back("global_start_evaluations", cost.evaluations);
}

/// The plane unknowns of the segments `segs` of the cloud that `rig` makes of `rays`.
std::vector<PlaneUnknown> plane_unknowns(const detail::RaySet& rays, const RigInstallation& rig,
                                         const std::vector<PlaneSegment>& segs, double edge_gate) {
    // Rays along the room's edges belong to two planes within the gate, and which one the noisy
    // point lands nearer is decided by its own range noise: a selection that biases δρ. Decide it
    // from the ray instead: where the ray meets its own plane, noise-free, is that spot within the
    // gate of another plane?
    const detail::RayChain edge_chain(rig);
    auto near_edge = [&](Eigen::Index r, const FittedPlane& own) {
        const Eigen::Vector3d p0 = edge_chain.point(rays.range_m[r], rays.theta_rad[r], rays.pan_rad[r],
                                                    rays.tilt_rad[r], rays.rate_rad_per_s[r]);
        const Eigen::Vector3d p1 = edge_chain.point(rays.range_m[r] + 1.0, rays.theta_rad[r], rays.pan_rad[r],
                                                    rays.tilt_rad[r], rays.rate_rad_per_s[r]);
        const Eigen::Vector3d u = p1 - p0;  // unit beam direction (the chain is affine in range)
        const double nu = own.normal.dot(u);
        if (std::abs(nu) < 1e-6) return true;
        const Eigen::Vector3d q = p0 + u * ((own.offset_m - own.normal.dot(p0)) / nu);
        for (const PlaneSegment& other : segs)
            if (&other.plane != &own && std::abs(other.plane.distance_m(q)) <= edge_gate) return true;
        return false;
    };
    std::vector<PlaneUnknown> planes;
    for (const PlaneSegment& s : segs) {
        PlaneUnknown u;
        u.n0 = s.plane.normal;
        u.e1 = u.n0.unitOrthogonal();
        u.e2 = u.n0.cross(u.e1);
        u.d0 = s.plane.offset_m;
        u.members.reserve(s.members.size());
        for (Eigen::Index r : s.members)
            if (!near_edge(r, s.plane)) u.members.push_back(r);
        u.kind = s.plane.kind;
        planes.push_back(std::move(u));
    }
    return planes;
}

/// The LM problem of the calibration parameters `calib` (around `base`) and the planes (three
/// unknowns each after them): point-to-plane residuals under a Huber loss of scale `huber`.
LmFunction plane_problem(const detail::RaySet& rays, const std::vector<PlaneUnknown>& planes,
                         const std::vector<Param>& calib, const RigInstallation& base, double huber) {
    const auto pc = static_cast<Eigen::Index>(calib.size());
    const auto nplanes = static_cast<Eigen::Index>(planes.size());
    std::vector<int> cols;
    for (Param p : calib) cols.push_back(static_cast<int>(p));
    return [&rays, &planes, calib, cols, pc, nplanes, base, huber](const Eigen::VectorXd& x, bool with_jacobian,
                                                                   LmEvaluation& ev) {
        RigInstallation trial = base;
        unpack(trial, calib, x.head(pc));
        const detail::RayChain chain(trial);
        Eigen::Matrix<double, 3, 6> j;
        double cost = 0.0;
        Eigen::Index count = 0;
        Eigen::VectorXd row(pc + 3);
        std::vector<Eigen::Index> idx(static_cast<std::size_t>(pc + 3));
        for (Eigen::Index c = 0; c < pc; ++c) idx[static_cast<std::size_t>(c)] = c;
        for (Eigen::Index k = 0; k < nplanes; ++k) {
            const PlaneUnknown& pl = planes[static_cast<std::size_t>(k)];
            const Eigen::Index o = pc + 3 * k;
            const double a = x[o], b = x[o + 1];
            const Eigen::Vector3d m = pl.n0 + a * pl.e1 + b * pl.e2;
            const double mn = m.norm();
            const Eigen::Vector3d n = m / mn;
            const double d = pl.d0 + x[o + 2];
            const Eigen::Vector3d dna = (pl.e1 - n * n.dot(pl.e1)) / mn;
            const Eigen::Vector3d dnb = (pl.e2 - n * n.dot(pl.e2)) / mn;
            for (int q = 0; q < 3; ++q) idx[static_cast<std::size_t>(pc + q)] = o + q;
            for (Eigen::Index r : pl.members) {
                const Eigen::Vector3d p =
                    with_jacobian ? chain.point(rays.range_m[r], rays.theta_rad[r], rays.pan_rad[r],
                                                rays.tilt_rad[r], rays.rate_rad_per_s[r], j)
                                  : chain.point(rays.range_m[r], rays.theta_rad[r], rays.pan_rad[r],
                                                rays.tilt_rad[r], rays.rate_rad_per_s[r]);
                const double res = n.dot(p) - d;
                const double ares = std::abs(res);
                // Huber: quadratic within the scale, linear beyond (IRLS weight h/|r|).
                const double w = ares <= huber ? 1.0 : huber / ares;
                cost += ares <= huber ? res * res : 2.0 * huber * ares - huber * huber;
                ++count;
                if (!with_jacobian) continue;
                const Eigen::Matrix<double, 1, 6> full = n.transpose() * j;
                for (Eigen::Index c = 0; c < pc; ++c) row[c] = full[cols[static_cast<std::size_t>(c)]];
                row[pc] = dna.dot(p);
                row[pc + 1] = dnb.dot(p);
                row[pc + 2] = -1.0;
                for (Eigen::Index u = 0; u < pc + 3; ++u) {
                    const Eigen::Index iu = idx[static_cast<std::size_t>(u)];
                    ev.jtr[iu] += w * row[u] * res;
                    for (Eigen::Index v = 0; v <= u; ++v) ev.jtj(iu, idx[static_cast<std::size_t>(v)]) += w * row[u] * row[v];
                }
            }
        }
        if (with_jacobian) ev.jtj = ev.jtj.selfadjointView<Eigen::Lower>();
        ev.cost = cost;
        ev.residuals = count;
        return count > 0 && std::isfinite(cost);
    };
}

/// How far one segmentation's LM moved the parameters.
struct SegmentationChange {
    bool settled = false;       ///< by less than a tenth of σ or the absolute tolerances
    double worst_sigmas = 0.0;  ///< the largest move, in σ
    Eigen::MatrixXd covariance;
};

/// 2. Planes on the improved cloud, then LM on every candidate and the planes; re-segment and
///    repeat while the parameters still move.
class Refinement {
public:
    static constexpr int kOuter = 8;

    Refinement(const detail::RaySet& rays, const std::vector<Param>& candidates, const RigInstallation& initial,
               const JointOptions& options, CalibrationResult& result)
        : active(candidates), observable(candidates.size(), true),
          sensitivity(Eigen::VectorXd::Zero(static_cast<Eigen::Index>(candidates.size()))), rays_(rays),
          candidates_(candidates), initial_(initial), options_(options), result_(result), huber_(options.huber_m) {}

    /// Refines `rig`; fails when the scene gives no planes or residuals. A loop that runs its
    /// course without settling succeeds (see `converged`).
    Result<> run(RigInstallation& rig);

    std::vector<Param> active;
    std::vector<bool> observable;  ///< per candidate
    Eigen::VectorXd sensitivity;   ///< per candidate
    LmResult lm;
    std::vector<PlaneUnknown> planes;
    int total_iterations = 0;
    bool converged = false;

private:
    bool probe_observability(RigInstallation& rig);
    bool solve(RigInstallation& rig);
    [[nodiscard]] SegmentationChange change_since(const Eigen::VectorXd& before) const;
    [[nodiscard]] bool back_to(const Eigen::VectorXd& two_ago, const SegmentationChange& change) const;

    const detail::RaySet& rays_;
    const std::vector<Param>& candidates_;
    const RigInstallation& initial_;
    const JointOptions& options_;
    CalibrationResult& result_;
    double huber_;
};

Result<> Refinement::run(RigInstallation& rig) {
    Eigen::Matrix3Xd points;
    Eigen::VectorXd two_ago;  // the calibration parameters two segmentations back
    for (int outer = 0; outer < kOuter; ++outer) {
        detail::project(rays_, rig, points);
        SegmentOptions so;
        so.inlier_distance_m = outer == 0 ? 0.08 : std::max(3.0 * huber_, 0.04);
        so.min_points = std::max(500, static_cast<int>(rays_.size() / 400));
        const std::vector<PlaneSegment> segs = segment_planes(points, so);
        if (segs.empty()) return fail("no planes found in the scene");
        planes = plane_unknowns(rays_, rig, segs, so.inlier_distance_m);
        if (outer == 0) {
            if (!probe_observability(rig)) return fail("the residuals cannot be evaluated at the start");
            if (active.empty()) break;
        }
        const Eigen::VectorXd before = pack(rig, active);
        if (!solve(rig)) return fail("the residuals cannot be evaluated at the start");
        const SegmentationChange change = change_since(before);
        result_.diagnostics.emplace_back("outer_" + std::to_string(outer) + "_change_sigmas", change.worst_sigmas);
        if (outer > 0 && change.settled) {
            converged = true;
            break;
        }
        // Edge rays can flip between two planes from one segmentation to the next, so the fixed
        // point may be a 2-cycle: back within a tenth of σ of the solution two segmentations ago,
        // the two alternatives a fraction of σ apart. The choice between them is below the
        // estimate's own uncertainty: accept, and say how far apart they are.
        if (outer > 1 && lm.converged() && two_ago.size() == static_cast<Eigen::Index>(active.size()) &&
            back_to(two_ago, change)) {
            result_.diagnostics.emplace_back("resegmentation_cycle_sigmas", change.worst_sigmas);
            converged = true;
            break;
        }
        two_ago = before;
    }
    return {};
}

/// Observability at the start of the LM, the planes eliminated; false when the residuals cannot
/// be evaluated there.
bool Refinement::probe_observability(RigInstallation& rig) {
    const LmFunction probe = plane_problem(rays_, planes, candidates_, rig, huber_);
    const auto pc = static_cast<Eigen::Index>(candidates_.size());
    const auto nplanes = static_cast<Eigen::Index>(planes.size());
    LmEvaluation ev;
    Eigen::VectorXd x0 = Eigen::VectorXd::Zero(pc + 3 * nplanes);
    x0.head(pc) = pack(rig, candidates_);
    ev.jtj.setZero(x0.size(), x0.size());
    ev.jtr.setZero(x0.size());
    if (!probe(x0, true, ev)) return false;
    const detail::Observability obs = detail::assess_observability(schur_calibration(ev.jtj, pc), ev.residuals,
                                                                   candidates_, options_.unobservable_share);
    observable = obs.observable;
    sensitivity = obs.sensitivity;
    active.clear();
    for (std::size_t i = 0; i < candidates_.size(); ++i) {
        if (observable[i]) active.push_back(candidates_[i]);
        // What the scene cannot determine keeps the prior's value, whatever the global start did
        // with it.
        else set(rig, candidates_[i], get(initial_, candidates_[i]));
    }
    result_.diagnostics.emplace_back("planes", static_cast<double>(nplanes));
    return true;
}

/// One LM on the active parameters and the planes; moves `rig` and the planes to its solution
/// and the robust scale to its residuals. False when the residuals cannot be evaluated.
bool Refinement::solve(RigInstallation& rig) {
    const auto pc = static_cast<Eigen::Index>(active.size());
    const auto nplanes = static_cast<Eigen::Index>(planes.size());
    Eigen::VectorXd x0 = Eigen::VectorXd::Zero(pc + 3 * nplanes);
    x0.head(pc) = pack(rig, active);
    const LmFunction problem = plane_problem(rays_, planes, active, rig, huber_);
    lm = levenberg_marquardt(problem, x0, options_.lm);
    total_iterations += lm.iterations;
    if (lm.stop == LmStop::invalid_start) return false;
    unpack(rig, active, lm.x.head(pc));
    // Refine the planes for the report.
    for (Eigen::Index k = 0; k < nplanes; ++k) {
        PlaneUnknown& pl = planes[static_cast<std::size_t>(k)];
        const Eigen::Index o = pc + 3 * k;
        const Eigen::Vector3d m = pl.n0 + lm.x[o] * pl.e1 + lm.x[o + 1] * pl.e2;
        pl.n0 = m.normalized();
        pl.d0 += lm.x[o + 2];
    }
    // The robust scale follows the residuals (1.345σ̂ is Huber's 95%-efficiency choice), never
    // above the configured scale.
    huber_ = std::min(options_.huber_m, std::max(1.345 * std::sqrt(lm.residual_variance()), 1e-4));
    return true;
}

/// Converged when re-segmenting no longer moves any parameter by more than a tenth of its σ (or
/// by less than the absolute tolerances of §5.6).
SegmentationChange Refinement::change_since(const Eigen::VectorXd& before) const {
    const auto pc = static_cast<Eigen::Index>(active.size());
    SegmentationChange change;
    change.covariance = pinv_spd(schur_calibration(lm.jtj, pc)) * lm.residual_variance();
    change.settled = lm.converged();
    for (Eigen::Index c = 0; c < pc; ++c) {
        const double d = std::abs(lm.x[c] - before[c]);
        const double sigma = std::sqrt(std::max(change.covariance(c, c), 0.0));
        double absolute = 1e-5;
        switch (active[static_cast<std::size_t>(c)]) {
            case Param::alpha:
            case Param::gamma: absolute = 1e-4 / units::kDegPerRad; break;
            case Param::latency: absolute = 1e-6; break;
            default: break;
        }
        change.worst_sigmas = std::max(change.worst_sigmas, sigma > 0 ? d / sigma : 0.0);
        if (d > std::max(0.1 * sigma, absolute)) change.settled = false;
    }
    return change;
}

/// Whether the solution is back within a tenth of σ of `two_ago`, having moved less than σ/2.
bool Refinement::back_to(const Eigen::VectorXd& two_ago, const SegmentationChange& change) const {
    if (!(change.worst_sigmas < 0.5)) return false;
    for (Eigen::Index c = 0; c < static_cast<Eigen::Index>(active.size()); ++c) {
        const double sigma = std::sqrt(std::max(change.covariance(c, c), 0.0));
        if (std::abs(lm.x[c] - two_ago[c]) > 0.1 * sigma) return false;
    }
    return true;
}

/// The estimate with its covariance over the candidates, and the diagnostics of both steps.
void report_estimates(const Refinement& ref, const std::vector<Param>& candidates, const JointOptions& options,
                      const RigInstallation& after_global, CalibrationResult& result) {
    Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(candidates.size()),
                                                static_cast<Eigen::Index>(candidates.size()));
    if (!ref.active.empty()) {
        const auto pc = static_cast<Eigen::Index>(ref.active.size());
        const Eigen::Index dof = ref.lm.residuals - ref.lm.x.size();
        const double variance = dof > 0 ? ref.lm.cost / static_cast<double>(dof) : 0.0;
        cov = detail::spread_covariance(pinv_spd(schur_calibration(ref.lm.jtj, pc)) * variance, ref.observable);
        result.diagnostics.emplace_back("rms_residual_mm", 1000.0 * std::sqrt(variance));
        result.diagnostics.emplace_back("residuals", static_cast<double>(ref.lm.residuals));
    }
    detail::fill_estimates(result, candidates, cov, ref.observable);
    for (Param p : options.params)
        if (std::find(candidates.begin(), candidates.end(), p) == candidates.end())
            for (ParamEstimate& e : result.params)
                if (e.param == p) e.observable = false;
    detail::add_sensitivities(result, candidates, ref.sensitivity);
    for (Param p : {Param::alpha, Param::gamma, Param::tx, Param::ty})
        result.diagnostics.emplace_back("global_start_" + std::string(name(p)) + "_" + std::string(display_unit(p)),
                                        get(after_global, p) * display_scale(p));
}

/// The planes at the solution, with the RMS distance of their members in `points`.
std::vector<FittedPlane> fitted_planes(const std::vector<PlaneUnknown>& planes, const Eigen::Matrix3Xd& points) {
    std::vector<FittedPlane> out;
    for (const PlaneUnknown& pl : planes) {
        FittedPlane f;
        f.normal = pl.n0;
        f.offset_m = pl.d0;
        f.points = static_cast<int>(pl.members.size());
        f.kind = pl.kind;
        double ss = 0.0;
        for (Eigen::Index r : pl.members) {
            const double e = f.distance_m(points.col(r));
            ss += e * e;
        }
        f.rms_m = pl.members.empty() ? 0.0 : std::sqrt(ss / static_cast<double>(pl.members.size()));
        out.push_back(f);
    }
    return out;
}

/// The input checks of every estimator, then the joint stage's own.
Result<> check_options(const Sweep& sweep, const JointOptions& options) {
    if (Result<> ok = detail::check_input(sweep, options.params); !ok) return ok;
    if (Result<> ok = detail::check_range_gates(options.min_range_m, options.max_range_m); !ok) return ok;
    if (!(options.huber_m > 0.0)) return fail("huber_m must be positive");
    return {};
}

}  // namespace

JointResult joint_calibrate(const Sweep& sweep, const RigInstallation& initial, const JointOptions& options) {
    JointResult out;
    detail::EstimatorRun run(out.result, "joint", initial);
    CalibrationResult& result = out.result;
    auto failed = [&](std::string why) {
        run.fail(std::move(why));
        return out;
    };
    if (Result<> ok = check_options(sweep, options); !ok) return failed(ok.error().message);

    const Eigen::ArrayXd rate = sweep.pan_rate_rad_per_s();
    const detail::RaySet rays =
        detail::select_rays(sweep, all_scans(sweep), options.min_range_m, options.max_range_m, options.max_points, rate);
    constexpr Eigen::Index kMinRays = 2000;
    if (rays.size() < kMinRays)
        return failed("too few valid rays within the range gates: " + std::to_string(rays.size()) + " (need " +
                    std::to_string(kMinRays) + ")");
    const std::vector<Param> candidates = candidates_of(rays, sweep.scan_times_settled, options, result);

    RigInstallation rig = initial;
    if (options.global_start) global_start(sweep, rate, candidates, options, rig, result);
    const RigInstallation after_global = rig;
    Refinement refinement(rays, candidates, initial, options, result);
    if (Result<> ok = refinement.run(rig); !ok) return failed(ok.error().message);

    result.installation = rig;
    result.iterations = refinement.total_iterations;
    Eigen::Matrix3Xd points;
    detail::project(rays, rig, points);
    report_estimates(refinement, candidates, options, after_global, result);
    out.planes = fitted_planes(refinement.planes, points);
    std::vector<Param> unobservable;
    for (const ParamEstimate& e : result.params)
        if (!e.observable && std::find(options.params.begin(), options.params.end(), e.param) != options.params.end())
            unobservable.push_back(e.param);
    if (refinement.active.empty()) return failed(detail::none_observable(unobservable));
    if (!refinement.converged)
        return failed("no convergence after re-segmenting " + std::to_string(Refinement::kOuter) +
                    " times (last LM stop: " + std::string(to_string(refinement.lm.stop)) + ")");
    run.succeed();
    return out;
}

}  // namespace r2d::calib
