// The bias stage: Zeng et al. 2018, Algorithm 1 ("FindBiasAngle"), with its two flaws fixed
// (calibration.md §4). Pairs of rays at nominal −θ and +θ of one scan that both hit a flat
// ceiling satisfy f(α) = d1·cos(θ−α) − d2·cos(θ+α) = 0; α is found by LM (levenberg_marquardt.hpp)
// with the analytic Jacobian on scan_front and validated on scan_followed. No I/O.
#pragma once

#include "r2d/calib/levenberg_marquardt.hpp"
#include "r2d/calib/params.hpp"
#include "r2d/calib/sweep.hpp"

#include <Eigen/Core>

#include <span>
#include <string>
#include <vector>

namespace r2d::calib {

struct BiasOptions {
    /// ExtractRay's angle window: pairs with min <= |θ| <= max (the paper's analysis: 5°..60°).
    double min_abs_theta_deg = 5.0;
    double max_abs_theta_deg = 60.0;
    double min_range_m = 0.3;
    double max_range_m = 30.0;
    /// Ceiling gate: both rays must lie above the LIDAR (cos component > 0) and their heights
    /// (ρ·cos(θ±α) at the current α) must agree with the scan's robust ceiling height within this.
    double ceiling_gate_m = 0.15;
    /// Robust loss scale on f (Huber), in metres; the first pass, tightened on a recompute.
    double huber_m = 0.05;
    /// Validation: the line error E2 on scan_followed (RMS of f over its pairs at the estimated α)
    /// must not exceed epsilon_m; otherwise recompute with tighter gates.
    double epsilon_m = 0.03;
    int max_recomputes = 3;
    /// Fix of flaw 1: estimate the ceiling's tilt (β, φ₀) relative to the pan axis jointly with α,
    /// so a half sweep is unbiased. Off = the paper as published.
    bool fit_ceiling_tilt = true;
    /// Minimum pairs for an estimate (fewer: failure "too few ceiling pairs").
    int min_pairs = 200;
    LmOptions lm;
};

struct BiasEstimate {
    bool ok = false;
    std::string failure;          ///< why not ok: no ceiling, clutter, validation failed, ...
    double alpha_rad = 0.0;
    double alpha_sigma_rad = 0.0;
    double ceiling_tilt_rad = 0.0;          ///< β (fit_ceiling_tilt only)
    double ceiling_tilt_azimuth_rad = 0.0;  ///< φ₀, in the pan frame
    int pairs_used = 0;
    int pairs_rejected = 0;
    int recomputes = 0;
    int iterations = 0;
    double rms_f_m = 0.0;         ///< RMS of f on the estimation half at the solution
};

struct BiasResult {
    bool ok = false;              ///< estimated on scan_front and validated on scan_followed
    std::string failure;
    double alpha_rad = 0.0;       ///< the accepted α (the front estimate)
    double alpha_sigma_rad = 0.0;
    BiasEstimate front;           ///< on scan_front
    BiasEstimate followed;        ///< the same estimator on scan_followed (diagnostic)
    /// α_front − α_followed: with a tilted ceiling and fit_ceiling_tilt off it is −(4/π)·β·sin φ₀.
    double alpha_front_minus_followed_rad = 0.0;
    double e2_m = 0.0;            ///< validation line error on scan_followed at α_front
    int recomputes = 0;
};

/// One symmetric pair: the rays at nominal −θ (d1) and +θ (d2) of one scan.
struct RayPair {
    Eigen::Index scan = 0;
    double theta_rad = 0.0;       ///< > 0
    double d1_m = 0.0;            ///< range at −θ
    double d2_m = 0.0;            ///< range at +θ
    double pan_rad = 0.0;         ///< pan at the pair's mean ray time
};

/// ExtractRay: the symmetric pairs of `scans` that pass the angle, range and ceiling gates at
/// `alpha_rad`.
[[nodiscard]] std::vector<RayPair> extract_ceiling_pairs(const Sweep& sweep, std::span<const Eigen::Index> scans,
                                                         double alpha_rad, const BiasOptions& options);

/// f(α) and ∂f/∂α for one pair (the paper's residual).
[[nodiscard]] double pair_residual(const RayPair& p, double alpha_rad) noexcept;
[[nodiscard]] double pair_residual_derivative(const RayPair& p, double alpha_rad) noexcept;

/// The estimator on one set of scans (no validation).
[[nodiscard]] BiasEstimate estimate_bias(const Sweep& sweep, std::span<const Eigen::Index> scans,
                                         const BiasOptions& options = {});

/// Algorithm 1: Separate, estimate on scan_front, validate on scan_followed, recompute a bounded
/// number of times, then accept or report failure (never a wrong α silently).
[[nodiscard]] BiasResult find_bias_angle(const Sweep& sweep, const BiasOptions& options = {});

}  // namespace r2d::calib
