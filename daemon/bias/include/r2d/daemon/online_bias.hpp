// The online bias controller of r2dlidard: after every complete 360° sweep the daemon runs
// calib::find_bias_angle on a worker and hands the result here together with the tilt the PTU was
// commanded to during that sweep and the sweep's time. Each usable sweep's α goes into the α
// filter (bias_filter.hpp: fusion, drift, change detection); the α in use follows the filter's
// when they differ by more than the filter's own σ (so that noise does not churn the correction),
// at most max_step per sweep (a safety net), and a rejected sweep (no ceiling, failed validation,
// a mixed sweep, σ too large) changes nothing and says why. In "tilt" correction mode it also gives
// the PTU tilt command that brings the biased centreline back onto the pan axis, quantised to the
// unit's tilt resolution. Pure logic: no I/O, no Asio, no clock.
#pragma once

#include "r2d/calib/bias.hpp"
#include "r2d/daemon/bias_filter.hpp"
#include "r2d/common/result.hpp"

#include <cstdint>
#include <optional>
#include <string>

namespace r2d::daemon {

/// `rad` in degrees with `decimals` decimals and a degree sign ("3.7500°"): angles in the daemon's logs.
[[nodiscard]] std::string deg_text(double rad, int decimals = 4);

/// How the estimated bias is corrected.
enum class BiasCorrectionMode : std::uint8_t {
    software,  ///< the tilt is left alone; α is applied in the projection
    tilt,      ///< the PTU tilt is commanded to −α (quantised); the residual goes to the projection
};
[[nodiscard]] std::string_view to_string(BiasCorrectionMode m) noexcept;

/// The tilt axis as the unit reports it (TR, TN, TX).
struct TiltAxisUnit {
    double resolution_arcsec = 0.0;  ///< arc-seconds per position (TR): 11.571429 at ⅛ step
    std::int64_t min_counts = 0;     ///< TN
    std::int64_t max_counts = 0;     ///< TX
};

/// The nearest tilt position to −α: round(−α / resolution), half-way away from zero. The tilt
/// axis of rig_model.hpp's default (+y) turns the centreline the same way as +α, so a commanded
/// tilt τ = −α cancels the bias. 0 when the resolution is not positive or α not finite.
[[nodiscard]] std::int64_t tilt_command_counts(double alpha_rad, double tilt_resolution_arcsec) noexcept;

/// A tilt command and what is left for software to correct.
struct TiltCommand {
    std::int64_t counts = 0;     ///< the position to command (within the unit's limits)
    double tilt_rad = 0.0;       ///< counts · resolution
    /// α + τ: the bias the centreline still has at this tilt (at most half a position unless
    /// clamped). The projection corrects it through the forward model, which is given both α
    /// and the commanded tilt.
    double residual_rad = 0.0;
    bool clamped = false;        ///< −α lay outside [TN, TX]; the command is the nearest limit
};

/// tilt_command_counts clamped to the unit's limits, with the residual. nullopt when the unit's
/// figures are unusable (resolution not positive, min > max) or α is not finite.
[[nodiscard]] std::optional<TiltCommand> quantise_tilt(double alpha_rad, const TiltAxisUnit& unit) noexcept;

struct OnlineBiasOptions {
    /// The filter: its innovation gate (k_sigma), drift and CUSUM.
    BiasFilterOptions filter;
    /// The α in use moves to the filter's when they differ by more than
    /// max(deadband, apply_k_sigma·σ_filter): a correction that changes with every sweep's noise
    /// would restamp every cloud for nothing.
    double deadband_rad = 0.0;
    double apply_k_sigma = 1.0;
    /// At most this change of the α in use per sweep (2°): a wild measurement cannot throw the PTU far.
    double max_step_rad = 2.0 * 3.14159265358979323846 / 180.0;
    /// Estimates with a larger σ are rejected (0.05°): too few or too noisy ceiling pairs.
    double max_sigma_rad = 0.05 * 3.14159265358979323846 / 180.0;
    /// τ₀, the tilt stage's zero error if known (calibration): the true tilt is the commanded
    /// one plus this. With the tilt axis along +y it is indistinguishable from α (rig_model.hpp),
    /// so it is normally 0 and absorbed in α.
    double tilt_zero_rad = 0.0;
    BiasCorrectionMode mode = BiasCorrectionMode::software;
};
/// Checks the options: the first one out of range, in words.
[[nodiscard]] Result<> validate(const OnlineBiasOptions& options);

/// What happened to one sweep's estimate.
enum class BiasVerdict : std::uint8_t {
    applied,          ///< used (fused, or a change detected), and the α in use moved to the filter's
    rate_limited,     ///< used, and the α in use moved by max_step toward the filter's
    within_deadband,  ///< fused, and the filter's α stays within its σ (or the deadband) of the α in use, which is kept
    held,             ///< beyond the filter's gate: held as a change candidate until the next sweep says
    rejected,         ///< not usable (stage failed, a mixed sweep, σ too large, bad input); α kept
};
[[nodiscard]] std::string_view to_string(BiasVerdict v) noexcept;

struct BiasDecision {
    BiasVerdict verdict = BiasVerdict::rejected;
    /// Empty for a plain `applied`; otherwise why: "no ceiling: …", "validation failed: …",
    /// "mixed sweep: …", "σ too large: …", "within …", "held: …", "change confirmed: …",
    /// "change (cusum): …", "rate-limited: applied X° of Y°".
    std::string reason;
    double alpha_measured_rad = 0.0;   ///< α_eff − τ_commanded − τ₀ (0 when rejected early)
    double alpha_measured_sigma_rad = 0.0;
    double alpha_before_rad = 0.0;     ///< the α in use before this sweep
    double alpha_rad = 0.0;            ///< the α in use now
    /// The filter's gate in α: k_sigma·√(σ_filter² + σ_new²) around its prediction (0 if rejected early).
    double threshold_rad = 0.0;
    /// What the filter did (nullopt when rejected before it) and its state after.
    std::optional<BiasFilterUpdate> filter_step;
    BiasFilterState filter;
    /// Tilt mode with a known tilt unit: the tilt to command for alpha_rad (+ τ₀).
    std::optional<TiltCommand> tilt;

    [[nodiscard]] bool accepted() const noexcept { return verdict != BiasVerdict::rejected; }
    [[nodiscard]] bool changed() const noexcept { return alpha_rad != alpha_before_rad; }
    /// One line for the log and STATUS.
    [[nodiscard]] std::string describe() const;
};

/// The controller. Not thread-safe: use it from one thread (the daemon's io thread).
class OnlineBias {
public:
    /// `alpha_rad`, `alpha_sigma_rad`: the α in use at start (the last full calibration's, or 0
    /// with σ 0 when there is none: the first good sweep then sets it).
    explicit OnlineBias(OnlineBiasOptions options = {}, double alpha_rad = 0.0, double alpha_sigma_rad = 0.0);

    /// One sweep's bias stage, run on sweep `sweep_id` taken at commanded tilt
    /// `commanded_tilt_rad` (the one the capture pipeline stamped its rays with; a sweep during
    /// which the tilt moved must not be passed) and ending at `stamp_ns` (monotonic). Updates the
    /// filter and the α in use and returns the decision. Never throws.
    BiasDecision update(const calib::BiasResult& result, double commanded_tilt_rad, std::int64_t stamp_ns,
                        std::uint64_t sweep_id);

    /// α from the sweep's effective bias: α_measured = α_eff − τ − τ₀ (see the .cpp for why).
    [[nodiscard]] double alpha_from_effective(double alpha_effective_rad, double commanded_tilt_rad) const noexcept;

    /// After a full calibration (or a restart from the state file): α and its σ, as given; the
    /// filter restarts there.
    void reset(double alpha_rad, double alpha_sigma_rad, std::optional<BiasChangeRecord> change = std::nullopt);
    /// A restart from the state file: the α in use and the filter as saved.
    void restore(double alpha_rad, const BiasFilterState& filter);
    /// New options (a reload): the filter's state and the α in use carry on.
    void set_options(const OnlineBiasOptions& options);
    /// The tilt unit as the PTU reported it (on every connect); nullopt: unknown (no tilt commands).
    void set_tilt_unit(std::optional<TiltAxisUnit> unit) { tilt_unit_ = unit; }
    void set_mode(BiasCorrectionMode mode) { options_.mode = mode; }

    /// The α in use.
    [[nodiscard]] double alpha_rad() const noexcept { return alpha_rad_; }
    /// Its σ: the filter's, or the σ given at reset before any sweep.
    [[nodiscard]] double alpha_sigma_rad() const noexcept;
    [[nodiscard]] BiasFilterState filter_state() const { return filter_.state(); }
    /// The tilt command for the current α (tilt mode and a known unit), else nullopt.
    [[nodiscard]] std::optional<TiltCommand> tilt_command() const noexcept;
    [[nodiscard]] const OnlineBiasOptions& options() const noexcept { return options_; }
    [[nodiscard]] const std::optional<TiltAxisUnit>& tilt_unit() const noexcept { return tilt_unit_; }

private:
    /// Moves the α in use toward the filter's after a used measurement; sets verdict and reason.
    void follow_filter(BiasDecision& d, const BiasFilterUpdate& step);

    OnlineBiasOptions options_;
    BiasFilter filter_;
    double alpha_rad_ = 0.0;
    std::optional<TiltAxisUnit> tilt_unit_;
};

}  // namespace r2d::daemon
