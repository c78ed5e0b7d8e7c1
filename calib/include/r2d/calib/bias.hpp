// The bias stage: Zeng et al. 2018, Algorithm 1 ("FindBiasAngle"), with three flaws fixed
// (calibration.md §4). Pairs of rays at nominal −θ and +θ of one scan that both hit a flat
// ceiling satisfy f(α) = d1·cos(θ−α) − d2·cos(θ+α) = 0; α is found by LM (levenberg_marquardt.hpp)
// with the analytic Jacobian on scan_front and validated on scan_followed. Flaw 1 (a ceiling tilted
// relative to the pan axis biases a half sweep by −(2/π)·β·sin φ₀) is fixed by fitting the tilt;
// flaw 2 (one pan angle per scan) by taking each pair's pan at its rays' mean time; flaw 3 (the
// sensor's unknown range offset δρ puts −2·δρ·sin θ·sin α into f and moves α by
// ≈ δρ·sin α·cos θ / h) by fitting δρ and the ceiling height h from the same pairs' sums,
// (d1 + δρ)·cos(θ−α) + (d2 + δρ)·cos(θ+α) = 2h. No I/O.
#pragma once

#include "r2d/calib/levenberg_marquardt.hpp"
#include "r2d/calib/params.hpp"
#include "r2d/calib/sweep.hpp"

#include <Eigen/Core>

#include <span>
#include <string>
#include <vector>

namespace r2d::calib {

/// The test that α stayed one value through the sweep (bias_change.hpp).
struct BiasChangeOptions {
    /// |t| above this is a change. The largest of ~700 correlated |t| over a clean sweep exceeds
    /// 5 with a probability of the order of 10⁻⁴.
    double t_threshold = 5.0;
    /// A change point leaves at least this many usable scans on each side: a step in the last few
    /// scans moves α by a few per cent of itself, and the next sweep carries it.
    int min_scans_each_side = 20;
    /// A scan with fewer ceiling pairs gives no α_j.
    int min_pairs_per_scan = 10;
};

struct BiasChange {
    bool evaluated = false;       ///< enough usable scans on both sides of some change point
    std::string failure;          ///< why not evaluated
    bool detected = false;        ///< max_t > the threshold
    double max_t = 0.0;           ///< the largest |t_k| (after the scatter scaling)
    Eigen::Index change_scan = -1;  ///< the sweep's scan index where the most likely step starts
    double change_pan_rad = 0.0;  ///< the pan there
    double change_fraction = 0.0; ///< the share of the usable scans before it
    double step_rad = 0.0;        ///< α after minus α before at the most likely change point
    double step_sigma_rad = 0.0;
    int scans_used = 0;
    int pairs_used = 0;
    /// The noise-normalised pair residual's scale within scans (≈ the range noise σ), metres.
    double within_scan_sigma_m = 0.0;
    /// Between-scan χ²/dof after the best step (≈ 1 under the model; the t's are divided by
    /// √max(1, this)).
    double between_scan_chi2 = 0.0;
};

struct BiasOptions {
    /// ExtractRay's angle window: pairs with min <= |θ| <= max (the paper's analysis: 5°..60°).
    double min_abs_theta_deg = 5.0;
    double max_abs_theta_deg = 60.0;
    /// Range gate on both readings of a pair (as reported, before δρ).
    double min_range_m = 0.3;
    double max_range_m = 30.0;
    /// Ceiling gate: both rays must lie above the LIDAR (cos component > 0) and their heights
    /// (ρ·cos(θ±α) at the current α, and the current ceiling lean) must agree with the scan's
    /// median height within this. Lamps and clutter hanging below the ceiling fail it.
    double ceiling_gate_m = 0.15;
    /// Robust loss scale (Huber) on the noise-normalised pair residual f/√(cos²(θ−α)+cos²(θ+α)),
    /// which has the range noise σ as its standard deviation; metres. Halved on each recompute.
    double huber_m = 0.05;
    /// Validation on scan_followed. E2 (the paper's line error, RMS of f over scan_followed's
    /// pairs at the front's α and tilt) contains the range noise (≈ 1.2σ: 12 mm at σ 10 mm, 36 mm
    /// at σ 30 mm), so a fixed ε on it either rejects every noisy sensor or lets a wrong α through.
    /// The test is therefore on the line error α_front adds over scan_followed's own best fit on
    /// the same pairs, √(E2² − E_own²) ≈ |Δα|·RMS(∂f/∂α) (noise-free to first order): it must not
    /// exceed epsilon_m, otherwise recompute with tighter gates (ceiling_gate_m and huber_m
    /// halved) up to max_recomputes times, then fail. 5 mm is ≈ 0.1° of disagreement in the
    /// §3.1 room.
    double epsilon_m = 0.005;
    int max_recomputes = 3;
    /// Fix of flaw 1: estimate the ceiling's tilt (β, φ₀) relative to the pan axis jointly with α,
    /// so a half sweep is unbiased. Off = the paper as published.
    bool fit_ceiling_tilt = true;
    /// With the tilt fitted, the variance of α grows by the factor (JᵀJ)⁻¹₀₀·(JᵀJ)₀₀ over the
    /// (α, tilt) block (1 on a full revolution, ≈ 5.3 on a half); beyond this the scans' pan
    /// range cannot separate α from the tilt and the estimate is reported as unobservable.
    double max_variance_inflation = 100.0;
    /// Fix of flaw 3: estimate the range offset δρ and the ceiling height h jointly with α (and
    /// the tilt). The pairs' differences f carry α (and δρ through −2·δρ·sin θ·sin α); their sums
    /// (d1 + δρ)·cos(θ−α) + (d2 + δρ)·cos(θ+α) − 2h carry δρ and h: the ceiling-tilt terms are odd
    /// in ±θ and cancel there, and δρ is told from h by the variation of cos(θ−α) + cos(θ+α) ≈
    /// 2·cos θ over the angle window (so α ≈ 0 is no degeneracy). Both residuals are normalised
    /// by their noise, σ·√(cos²(θ−α) + cos²(θ+α)), and Huber-robust; their correlation within a
    /// pair, (cos²(θ−α) − cos²(θ+α))/(cos²(θ−α) + cos²(θ+α)) (≤ 0.17 at |α| = 5°), is neglected,
    /// which changes the reported σ_α by about a percent. Off = the paper as published (δρ is
    /// then range_offset_m, and α carries its bias).
    bool fit_range_offset = true;
    /// With δρ and h fitted, the variance of δρ grows by the factor (JᵀJ)⁻¹·(JᵀJ) on its
    /// diagonal (h and everything else free over h known): ≈ 25 for the default 5°–60° window
    /// under an open ceiling, ≈ 45 in the §3.1 room (its walls cut the window at ≈ 51°), ≈ 34000
    /// for 5°–12°. Beyond this the window cannot separate δρ from the ceiling height and the
    /// estimate is reported as unobservable, not given. σ_δρ is then σ/√(2N)·√inflation: ≈ 0.18 mm
    /// from scan_front of the §3.1 room at σ 10 mm.
    ///
    /// Known limit: the sums assume one ceiling distance h for all scans. A pan axis off the
    /// optical centre (t) under a tilted ceiling, or γ with a tilted ceiling, makes h vary with
    /// the pan by up to ≈ β·|t| + β·γ·h (≈ 0.5 mm for β 0.5°, |t| 40 mm, γ 1°), and flat clutter
    /// within the ceiling gate looks like a height that varies with θ; both can move δρ by more
    /// than its σ, far less than α would notice (bench/calib_montecarlo measures it;
    /// docs/r2dcalib.md).
    double max_range_offset_variance_inflation = 1000.0;
    /// Minimum pairs for an estimate (fewer: failure "too few ceiling pairs").
    int min_pairs = 200;
    /// Where the first ceiling gate is applied (the closed-form start takes over from there);
    /// |α| up to ~10° converges from 0.
    double initial_alpha_rad = 0.0;
    /// The range offset δρ added to every reading (the true distance is reading + δρ, as in
    /// rig_model.hpp). With fit_range_offset off it is taken as known; unknown and left at 0 the
    /// pair residual then carries −2·δρ·sin θ·sin α, which moves α by ≈ δρ·sin α·cos θ / h
    /// (0.04° for δρ = 20 mm, α = 5°, h = 2 m). With fit_range_offset on it is only where the
    /// first ceiling gate is applied (like initial_alpha_rad); the estimate does not depend on it.
    double range_offset_m = 0.0;
    /// The solver's settings: the closed-form start is already within 0.01° of the solution.
    /// The gradient test stops when the remaining Newton step, scaled, is below 1e-6·√cost, i.e.
    /// below 1e-6·√N·σ_α (N pairs; 0.0003σ_α at 70k pairs): far below the noise, two iterations.
    LmOptions lm = default_lm_options();
    /// After validation, find_bias_angle tests every scan for a change of α during the sweep
    /// (test_bias_change) and fails a sweep with one ("mixed sweep: …"): its front and followed
    /// halves may agree while neither is the α before or after.
    bool detect_change = true;
    BiasChangeOptions change;

    [[nodiscard]] static LmOptions default_lm_options() {
        LmOptions lm;
        lm.gradient_tolerance = 1e-6;
        lm.step_tolerance = 1e-10;
        lm.cost_tolerance = 1e-12;
        lm.max_iterations = 200;
        return lm;
    }
};

struct BiasEstimate {
    bool ok = false;
    std::string failure;          ///< why not ok: no ceiling, clutter, validation failed, ...
    double alpha_rad = 0.0;
    double alpha_sigma_rad = 0.0;
    /// β and φ₀ (fit_ceiling_tilt only): the ceiling's upward normal leans by β toward azimuth φ₀
    /// of the pan frame (the ceiling descends toward φ₀), so the scan at pan φ sees its ceiling
    /// line turned by −β·cos(φ − φ₀) — calibration.md §4.4's convention: unfixed, a half sweep
    /// from pan 0 is biased by −(2/π)·β·sin φ₀.
    double ceiling_tilt_rad = 0.0;
    double ceiling_tilt_azimuth_rad = 0.0;
    double ceiling_tilt_sigma_rad = 0.0;    ///< 1σ of β from the same covariance
    /// δρ (fit_range_offset: estimated, with its 1σ from the same covariance; otherwise the
    /// given range_offset_m and σ 0).
    bool range_offset_fitted = false;
    double range_offset_m = 0.0;
    double range_offset_sigma_m = 0.0;
    /// The ceiling's distance from the optical centre within the scan plane (≈ its height above
    /// the LIDAR: 1/cos γ larger for an out-of-plane tilt γ), from the pairs' sums at δρ; fitted
    /// with fit_range_offset, otherwise their weighted mean. Its 1σ alike.
    double ceiling_height_m = 0.0;
    double ceiling_height_sigma_m = 0.0;
    /// σ_δρ² with h (and the rest) free over σ_δρ² were they known (fit_range_offset only; 1
    /// otherwise): see max_range_offset_variance_inflation.
    double range_offset_variance_inflation = 1.0;
    int pairs_used = 0;
    int pairs_rejected = 0;
    int recomputes = 0;
    int iterations = 0;
    double rms_f_m = 0.0;         ///< RMS of f on the estimation half at the solution
    double rms_sum_m = 0.0;       ///< RMS of the pair sums minus 2h there (fit_range_offset only)
    /// σ_α² with the tilt fitted over σ_α² were it known (fit_ceiling_tilt only; 1 otherwise),
    /// from the (α, tilt) block alone: δρ's share is in alpha_sigma_rad, not here.
    double alpha_variance_inflation = 1.0;
};

struct BiasResult {
    bool ok = false;              ///< estimated on scan_front and validated on scan_followed
    std::string failure;
    double alpha_rad = 0.0;       ///< the accepted α (the front estimate)
    double alpha_sigma_rad = 0.0;
    /// The accepted δρ (the front's; σ 0 when it was given, not fitted).
    double range_offset_m = 0.0;
    double range_offset_sigma_m = 0.0;
    BiasEstimate front;           ///< on scan_front
    BiasEstimate followed;        ///< the same estimator on scan_followed (diagnostic)
    /// α_front − α_followed: with a tilted ceiling and fit_ceiling_tilt off it is −(4/π)·β·sin φ₀.
    double alpha_front_minus_followed_rad = 0.0;
    /// δρ_front − δρ_followed (fit_range_offset; a diagnostic like the α one, 0 otherwise).
    double range_offset_front_minus_followed_m = 0.0;
    /// The paper's E2: RMS of f on scan_followed at α_front (and the front's tilt and δρ).
    double e2_m = 0.0;
    /// What α_front adds to the line error on scan_followed: √(E2² − E_own²), the validated value.
    double e2_excess_m = 0.0;
    int recomputes = 0;
    /// The change test (detect_change), on every scan at the front's α and δρ.
    BiasChange change;
};

/// One symmetric pair: the rays at nominal −θ (d1) and +θ (d2) of one scan (steps AFRT − k and
/// AFRT + k; θ = ScanGeometry::angle_rad). With the chain of rig_model.hpp the ray at −θ fires at
/// θ − α from the centreline, so under a level ceiling d1·cos(θ − α) = d2·cos(θ + α).
struct RayPair {
    Eigen::Index scan = 0;
    double theta_rad = 0.0;       ///< > 0
    double d1_m = 0.0;            ///< reading at −θ (plus BiasOptions::range_offset_m)
    double d2_m = 0.0;            ///< reading at +θ (plus BiasOptions::range_offset_m)
    double pan_rad = 0.0;         ///< pan at the pair's mean ray time (the mean of its two rays')
};

/// ExtractRay: the symmetric pairs of `scans` that pass the angle, range and ceiling gates at
/// `alpha_rad` (level ceiling assumed): per scan, both heights within ceiling_gate_m of the scan's
/// median height, and neither ray within gate/(2·h·Δθ) + 1 steps of a ray that fails the gate (a
/// wall's or a lamp's first points lie just under the ceiling and would pass it). Empty when the
/// sweep, the options or the scan indices are invalid (estimate_bias says why).
[[nodiscard]] std::vector<RayPair> extract_ceiling_pairs(const Sweep& sweep, std::span<const Eigen::Index> scans,
                                                         double alpha_rad, const BiasOptions& options);

/// f(α) and ∂f/∂α for one pair (the paper's residual).
[[nodiscard]] double pair_residual(const RayPair& p, double alpha_rad) noexcept;
[[nodiscard]] double pair_residual_derivative(const RayPair& p, double alpha_rad) noexcept;

/// The estimator on one set of scans (no validation): ExtractRay at the current angle and δρ,
/// the closed-form start, re-gating until they settle, then Huber-robust LM on α (and, with
/// fit_ceiling_tilt, the ceiling lean b_x, b_y; with fit_range_offset, δρ and the ceiling
/// height h) with the analytic Jacobian; σ from the LM covariance (JᵀWJ)⁻¹·σ̂². On a half
/// sweep with the tilt fitted σ_α is ≈ 2.3× the tilt-known value (alpha_variance_inflation ≈
/// 5.3), which is §3.3's 180° bound with the plane free; fitting δρ adds a few percent to it.
[[nodiscard]] BiasEstimate estimate_bias(const Sweep& sweep, std::span<const Eigen::Index> scans,
                                         const BiasOptions& options = {});

/// Algorithm 1: Separate, estimate on scan_front, validate on scan_followed (the same estimator
/// there gives α_followed and the pairs for E2), recompute with halved gates a bounded number of
/// times, then accept α_front (and δρ_front) or report failure with the reason (never a wrong
/// α silently). The validation uses the front's α, tilt and δρ. With fit_range_offset off, an
/// unknown range offset δρ moves α by ≈ δρ·sin α·cos θ / h (BiasOptions::range_offset_m).
[[nodiscard]] BiasResult find_bias_angle(const Sweep& sweep, const BiasOptions& options = {});

}  // namespace r2d::calib
