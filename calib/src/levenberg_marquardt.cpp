#include "r2d/calib/levenberg_marquardt.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>

namespace r2d::calib {

std::string_view to_string(LmStop s) noexcept {
    switch (s) {
        case LmStop::gradient: return "gradient";
        case LmStop::step: return "step";
        case LmStop::cost: return "cost";
        case LmStop::max_iterations: return "max_iterations";
        case LmStop::no_progress: return "no_progress";
        case LmStop::invalid_start: return "invalid_start";
    }
    return "unknown";
}

namespace {

bool evaluate(const LmFunction& f, const Eigen::VectorXd& x, bool with_jacobian, LmEvaluation& out, int& count) {
    const Eigen::Index p = x.size();
    out.cost = 0.0;
    out.residuals = 0;
    if (with_jacobian) {
        out.jtj.setZero(p, p);
        out.jtr.setZero(p);
    }
    ++count;
    return f(x, with_jacobian, out) && std::isfinite(out.cost) &&
           (!with_jacobian || (out.jtj.allFinite() && out.jtr.allFinite()));
}

Eigen::MatrixXd pseudo_inverse_spd(const Eigen::MatrixXd& a) {
    const Eigen::Index p = a.rows();
    if (p == 0) return a;
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(a);
    const Eigen::VectorXd& l = eig.eigenvalues();
    const double cutoff = std::max(l.cwiseAbs().maxCoeff(), 1e-300) * 1e-12 * static_cast<double>(p);
    Eigen::VectorXd inv(p);
    for (Eigen::Index i = 0; i < p; ++i) inv[i] = l[i] > cutoff ? 1.0 / l[i] : 0.0;
    return eig.eigenvectors() * inv.asDiagonal() * eig.eigenvectors().transpose();
}

}  // namespace

double LmResult::residual_variance() const noexcept {
    const Eigen::Index dof = residuals - x.size();
    return dof > 0 ? cost / static_cast<double>(dof) : 0.0;
}

Eigen::MatrixXd LmResult::covariance() const { return covariance_unscaled() * residual_variance(); }

Eigen::MatrixXd LmResult::covariance_unscaled() const { return pseudo_inverse_spd(jtj); }

LmResult levenberg_marquardt(const LmFunction& problem, const Eigen::VectorXd& x0, const LmOptions& options) {
    LmResult r;
    r.x = x0;
    const Eigen::Index p = x0.size();
    LmEvaluation current;
    if (!evaluate(problem, r.x, true, current, r.evaluations)) {
        r.stop = LmStop::invalid_start;
        return r;
    }
    r.initial_cost = current.cost;
    double lambda = options.initial_lambda;
    double nu = 2.0;
    r.stop = LmStop::max_iterations;
    LmEvaluation trial;
    for (r.iterations = 0; r.iterations < options.max_iterations;) {
        // Marquardt scaling: damp each parameter relative to its own curvature, so parameters in
        // radians and metres are treated alike. A parameter no residual touches keeps a unit
        // diagonal and simply does not move.
        Eigen::VectorXd diag = current.jtj.diagonal().cwiseMax(1e-300);
        for (Eigen::Index i = 0; i < p; ++i)
            if (current.jtj(i, i) <= 0.0) diag[i] = 1.0;
        const Eigen::VectorXd scale = diag.cwiseSqrt().cwiseInverse();
        if ((current.jtr.cwiseProduct(scale)).cwiseAbs().maxCoeff() <= options.gradient_tolerance *
                                                                        std::max(1.0, std::sqrt(current.cost))) {
            r.stop = LmStop::gradient;
            break;
        }
        bool accepted = false;
        while (!accepted) {
            Eigen::MatrixXd a = current.jtj;
            a.diagonal() += lambda * diag;
            const Eigen::LDLT<Eigen::MatrixXd> ldlt(a);
            Eigen::VectorXd delta = ldlt.solve(-current.jtr);
            if (ldlt.info() != Eigen::Success || !delta.allFinite()) delta.setZero();
            if (delta.norm() <= options.step_tolerance * (r.x.norm() + options.step_tolerance)) {
                r.stop = LmStop::step;
                break;
            }
            const Eigen::VectorXd x_new = r.x + delta;
            const bool ok = evaluate(problem, x_new, false, trial, r.evaluations);
            // Gain ratio: actual decrease over the decrease the linear model predicts.
            const double predicted = -(delta.dot(current.jtr) * 2.0 + delta.dot(current.jtj * delta));
            if (ok && trial.cost < current.cost) {
                const double rho = predicted > 0 ? (current.cost - trial.cost) / predicted : 1.0;
                const double relative_decrease = (current.cost - trial.cost) / std::max(current.cost, 1e-300);
                r.x = x_new;
                ++r.iterations;
                if (!evaluate(problem, r.x, true, current, r.evaluations)) {
                    r.stop = LmStop::no_progress;
                    return r;
                }
                lambda *= std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * rho - 1.0, 3));
                nu = 2.0;
                accepted = true;
                if (relative_decrease < options.cost_tolerance) {
                    r.stop = LmStop::cost;
                    break;
                }
            } else {
                // At the minimum a step can only fail to pay by rounding: when even the linear
                // model promises no meaningful decrease, that is convergence, not a failure.
                if (predicted >= 0 && predicted <= options.cost_tolerance * std::max(current.cost, 1e-300)) {
                    r.stop = LmStop::cost;
                    break;
                }
                lambda *= nu;
                nu *= 2.0;
                if (lambda > options.max_lambda) {
                    r.stop = LmStop::no_progress;
                    break;
                }
            }
        }
        if (!accepted || r.stop == LmStop::cost) break;
    }
    r.cost = current.cost;
    r.residuals = current.residuals;
    r.jtj = current.jtj;
    r.jtr = current.jtr;
    return r;
}

Eigen::VectorXd weak_parameter_shares(const Eigen::MatrixXd& jtj, double relative_tolerance) {
    const Eigen::Index p = jtj.rows();
    Eigen::VectorXd share = Eigen::VectorXd::Zero(p);
    if (p == 0) return share;
    Eigen::VectorXd d(p);
    for (Eigen::Index i = 0; i < p; ++i) d[i] = jtj(i, i) > 0 ? 1.0 / std::sqrt(jtj(i, i)) : 0.0;
    const Eigen::MatrixXd c = d.asDiagonal() * jtj * d.asDiagonal();
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(c);
    const double lmax = std::max(eig.eigenvalues().maxCoeff(), 1e-300);
    for (Eigen::Index k = 0; k < p; ++k) {
        if (eig.eigenvalues()[k] > relative_tolerance * lmax) continue;
        for (Eigen::Index i = 0; i < p; ++i) {
            const double v = eig.eigenvectors()(i, k);
            share[i] = std::max(share[i], v * v);
        }
    }
    for (Eigen::Index i = 0; i < p; ++i)
        if (jtj(i, i) <= 0) share[i] = 1.0;
    return share;
}

}  // namespace r2d::calib
