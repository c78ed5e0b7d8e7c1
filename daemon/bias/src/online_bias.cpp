#include "r2d/daemon/online_bias.hpp"

#include "r2d/common/units.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace r2d::daemon {

namespace {
constexpr double kArcsecPerRad = 180.0 * 3600.0 / units::kPi;
}  // namespace

std::string deg_text(double rad, int decimals) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f°", decimals, units::rad_to_deg(rad));
    return buf;
}

namespace {

/// The bias stage's failure as a reason that starts with its class.
std::string failure_reason(const calib::BiasResult& r) {
    const std::string& f = r.failure.empty() ? std::string("the bias stage failed without a reason") : r.failure;
    if (f.find("too few ceiling pairs") != std::string::npos) return "no ceiling: " + f;
    if (f.rfind("validation failed", 0) == 0) return f;
    if (f.rfind("scan_followed", 0) == 0) return "validation failed: " + f;
    return "bias stage failed: " + f;
}
}  // namespace

std::string_view to_string(BiasCorrectionMode m) noexcept {
    switch (m) {
        case BiasCorrectionMode::software: return "software";
        case BiasCorrectionMode::tilt: return "tilt";
    }
    return "?";
}

std::string_view to_string(BiasVerdict v) noexcept {
    switch (v) {
        case BiasVerdict::applied: return "applied";
        case BiasVerdict::rate_limited: return "rate_limited";
        case BiasVerdict::within_deadband: return "within_deadband";
        case BiasVerdict::rejected: return "rejected";
    }
    return "?";
}

std::int64_t tilt_command_counts(double alpha_rad, double tilt_resolution_arcsec) noexcept {
    if (!(tilt_resolution_arcsec > 0.0) || !std::isfinite(alpha_rad)) return 0;
    const double counts = std::round(-alpha_rad * kArcsecPerRad / tilt_resolution_arcsec);
    // Far outside any tilt range; the clamp in quantise_tilt brings it to a limit.
    return static_cast<std::int64_t>(std::clamp(counts, -1e12, 1e12));
}

std::optional<TiltCommand> quantise_tilt(double alpha_rad, const TiltAxisUnit& unit) noexcept {
    if (!(unit.resolution_arcsec > 0.0) || !std::isfinite(unit.resolution_arcsec) || unit.min_counts > unit.max_counts ||
        !std::isfinite(alpha_rad))
        return std::nullopt;
    TiltCommand c;
    const std::int64_t ideal = tilt_command_counts(alpha_rad, unit.resolution_arcsec);
    c.counts = std::clamp(ideal, unit.min_counts, unit.max_counts);
    c.clamped = c.counts != ideal;
    c.tilt_rad = static_cast<double>(c.counts) * unit.resolution_arcsec / kArcsecPerRad;
    c.residual_rad = alpha_rad + c.tilt_rad;
    return c;
}

Result<> validate(const OnlineBiasOptions& o) {
    if (!(o.deadband_rad >= 0.0) || !std::isfinite(o.deadband_rad)) return r2d::fail("deadband must be >= 0");
    if (!(o.k_sigma >= 0.0) || !std::isfinite(o.k_sigma)) return r2d::fail("k_sigma must be >= 0");
    if (!(o.max_step_rad > 0.0) || !std::isfinite(o.max_step_rad)) return r2d::fail("max_step must be > 0");
    if (!(o.max_sigma_rad > 0.0) || !std::isfinite(o.max_sigma_rad)) return r2d::fail("max_sigma must be > 0");
    if (!std::isfinite(o.tilt_zero_rad)) return r2d::fail("tilt_zero must be finite");
    return {};
}

std::string BiasDecision::describe() const {
    std::string s = std::string(to_string(verdict)) + ": α " + deg_text(alpha_before_rad) + " -> " + deg_text(alpha_rad);
    if (verdict != BiasVerdict::rejected || alpha_measured_sigma_rad > 0.0)
        s += ", measured " + deg_text(alpha_measured_rad) + " ± " + deg_text(alpha_measured_sigma_rad);
    if (tilt) s += ", tilt " + std::to_string(tilt->counts) + " positions (residual " + deg_text(tilt->residual_rad) + ")";
    if (!reason.empty()) s += " (" + reason + ")";
    return s;
}

OnlineBias::OnlineBias(OnlineBiasOptions options, double alpha_rad, double alpha_sigma_rad)
    : options_(options), alpha_rad_(0.0), alpha_sigma_rad_(0.0) {
    reset(alpha_rad, alpha_sigma_rad);
}

void OnlineBias::reset(double alpha_rad, double alpha_sigma_rad) {
    alpha_rad_ = std::isfinite(alpha_rad) ? alpha_rad : 0.0;
    alpha_sigma_rad_ = std::isfinite(alpha_sigma_rad) && alpha_sigma_rad >= 0.0 ? alpha_sigma_rad : 0.0;
}

double OnlineBias::alpha_from_effective(double alpha_effective_rad, double commanded_tilt_rad) const noexcept {
    // rig_model.hpp: the beam is u = R_y(α)·n(θ) in L, then the tilt stage turns M about its
    // axis k by τ + τ₀. With k = +y (the default) and γ = ψ = 0, L's y axis is k, so the two
    // rotations compose about one axis: R_y(τ + τ₀)·R_y(α)·n(θ) = R_y(α + τ + τ₀)·n(θ) =
    // (sin(θ + α + τ + τ₀), 0, cos(θ + α + τ + τ₀)). The bias stage sees only the fan's angle to
    // the pan axis, i.e. α_eff = α + τ + τ₀, hence α = α_eff − τ − τ₀. (The lever arm only moves
    // the optical centre, which the symmetric-pair residual does not depend on; a small γ makes
    // the composition approximate to second order.)
    return alpha_effective_rad - commanded_tilt_rad - options_.tilt_zero_rad;
}

std::optional<TiltCommand> OnlineBias::tilt_command() const noexcept {
    if (options_.mode != BiasCorrectionMode::tilt || !tilt_unit_) return std::nullopt;
    // The centreline is on the pan axis when α + τ + τ₀ = 0.
    return quantise_tilt(alpha_rad_ + options_.tilt_zero_rad, *tilt_unit_);
}

BiasDecision OnlineBias::update(const calib::BiasResult& result, double commanded_tilt_rad) {
    BiasDecision d;
    d.alpha_before_rad = alpha_rad_;
    d.alpha_rad = alpha_rad_;
    const auto finish = [&](BiasVerdict v, std::string reason) {
        d.verdict = v;
        d.reason = std::move(reason);
        d.tilt = tilt_command();
        return d;
    };
    if (const auto valid = validate(options_); !valid) return finish(BiasVerdict::rejected, "bad options: " + valid.error().message);
    if (!result.ok) return finish(BiasVerdict::rejected, failure_reason(result));
    if (!std::isfinite(result.alpha_rad) || !std::isfinite(result.alpha_sigma_rad) || result.alpha_sigma_rad < 0.0)
        return finish(BiasVerdict::rejected, "bias stage gave a non-finite α or σ");
    if (!std::isfinite(commanded_tilt_rad)) return finish(BiasVerdict::rejected, "the sweep's commanded tilt is not finite");

    const double sigma_new = result.alpha_sigma_rad;
    d.alpha_measured_rad = alpha_from_effective(result.alpha_rad, commanded_tilt_rad);
    d.alpha_measured_sigma_rad = sigma_new;
    if (sigma_new > options_.max_sigma_rad)
        return finish(BiasVerdict::rejected, "σ too large: " + deg_text(sigma_new) + " > " + deg_text(options_.max_sigma_rad));

    const double difference = d.alpha_measured_rad - alpha_rad_;
    d.threshold_rad = std::max(options_.deadband_rad, options_.k_sigma * std::hypot(sigma_new, alpha_sigma_rad_));
    if (std::abs(difference) < d.threshold_rad)
        return finish(BiasVerdict::within_deadband, "within the deadband: |" + deg_text(difference) + "| < " +
                                                        deg_text(d.threshold_rad));

    // A step bigger than the threshold is taken at once (a knocked mount converges on the next
    // good sweep), bounded by max_step.
    alpha_sigma_rad_ = sigma_new;
    if (std::abs(difference) > options_.max_step_rad) {
        alpha_rad_ += std::copysign(options_.max_step_rad, difference);
        d.alpha_rad = alpha_rad_;
        return finish(BiasVerdict::rate_limited,
                      "rate-limited: applied " + deg_text(alpha_rad_ - d.alpha_before_rad) + " of " + deg_text(difference));
    }
    alpha_rad_ = d.alpha_measured_rad;
    d.alpha_rad = alpha_rad_;
    return finish(BiasVerdict::applied, {});
}

}  // namespace r2d::daemon
