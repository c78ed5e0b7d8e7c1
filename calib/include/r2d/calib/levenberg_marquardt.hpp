// Levenberg–Marquardt on Eigen, in normal-equation form: the problem accumulates JᵀWJ and JᵀWr
// itself, so a million residuals never materialise a Jacobian matrix (the bias stage's 780k rays,
// the joint stage's planes). Every estimator of calib/ uses this one solver. No I/O.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <functional>
#include <string_view>

namespace r2d::calib {

/// What a problem reports at one parameter vector.
struct LmEvaluation {
    double cost = 0.0;             ///< Σ wᵢ·rᵢ² (robust losses: their IRLS weights wᵢ)
    Eigen::Index residuals = 0;    ///< number of residuals that entered the cost
    Eigen::MatrixXd jtj;           ///< JᵀWJ (p×p); filled only when asked for
    Eigen::VectorXd jtr;           ///< JᵀWr (p); filled only when asked for
};

/// Evaluates the problem at `x`. Fills `out.cost` and `out.residuals` always, and `out.jtj` /
/// `out.jtr` (already sized p×p and p, zeroed) when `with_jacobian`. Returns false when the cost
/// cannot be evaluated there (NaN, no residual left): the solver then treats the step as rejected.
using LmFunction = std::function<bool(const Eigen::VectorXd& x, bool with_jacobian, LmEvaluation& out)>;

struct LmOptions {
    int max_iterations = 50;
    double initial_lambda = 1e-3;      ///< relative to diag(JᵀJ) (Marquardt scaling)
    double gradient_tolerance = 1e-12; ///< stop when max |JᵀWr|·scale is below this
    double step_tolerance = 1e-12;     ///< stop when |δ| <= tol·(|x| + tol)
    double cost_tolerance = 1e-14;     ///< stop when the relative cost decrease is below this
    /// Damping bounds: beyond max_lambda no step can reduce the cost (a local minimum or a
    /// problem that is wrong at x).
    double max_lambda = 1e16;
};

enum class LmStop : std::uint8_t {
    gradient,        ///< converged: gradient small
    step,            ///< converged: step small
    cost,            ///< converged: cost no longer decreases
    max_iterations,  ///< ran out of iterations (not converged)
    no_progress,     ///< damping at max_lambda without a decrease (not converged)
    invalid_start,   ///< the problem cannot be evaluated at x0
};
[[nodiscard]] std::string_view to_string(LmStop s) noexcept;

struct LmResult {
    Eigen::VectorXd x;
    double initial_cost = 0.0;
    double cost = 0.0;
    Eigen::Index residuals = 0;
    int iterations = 0;
    int evaluations = 0;
    LmStop stop = LmStop::invalid_start;
    Eigen::MatrixXd jtj;  ///< JᵀWJ at x
    Eigen::VectorXd jtr;

    [[nodiscard]] bool converged() const noexcept {
        return stop == LmStop::gradient || stop == LmStop::step || stop == LmStop::cost;
    }
    /// σ̂² = cost / (N − p): the residual variance (1 when the residuals are already whitened).
    [[nodiscard]] double residual_variance() const noexcept;
    /// (JᵀWJ)⁻¹·σ̂²: the parameter covariance with the noise estimated from the residuals.
    /// Pseudo-inverse on a rank-deficient JᵀJ (see weak_directions()).
    [[nodiscard]] Eigen::MatrixXd covariance() const;
    /// (JᵀWJ)⁻¹: the covariance when the residuals are whitened by a known σ (the CRB at truth).
    [[nodiscard]] Eigen::MatrixXd covariance_unscaled() const;
};

/// Minimises the problem from `x0`.
[[nodiscard]] LmResult levenberg_marquardt(const LmFunction& problem, const Eigen::VectorXd& x0,
                                           const LmOptions& options = {});

/// Observability of a normal matrix: eigen-decomposes the correlation form of JᵀJ
/// (D^-1/2·JᵀJ·D^-1/2, D = diag) and returns, per parameter, the largest share any eigenvector whose
/// eigenvalue is below `relative_tolerance`·λmax puts on it (0: well determined, near 1: that
/// parameter alone is undetermined). A parameter with a zero diagonal (no residual depends on it)
/// gets 1.
[[nodiscard]] Eigen::VectorXd weak_parameter_shares(const Eigen::MatrixXd& jtj,
                                                    double relative_tolerance = 1e-8);

}  // namespace r2d::calib
