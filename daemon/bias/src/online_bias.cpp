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
    // A change of α explains whatever else failed on the sweep: it comes first.
    if (f.rfind("mixed sweep", 0) == 0) return f;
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
        case BiasVerdict::held: return "held";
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
    const auto finite_at_least = [](double v, double min) { return std::isfinite(v) && v >= min; };
    if (!finite_at_least(o.deadband_rad, 0.0)) return r2d::fail("deadband must be >= 0");
    if (!finite_at_least(o.apply_k_sigma, 0.0)) return r2d::fail("apply_k_sigma must be >= 0");
    if (!finite_at_least(o.filter.gate_sigma, 0.0) || o.filter.gate_sigma == 0.0) return r2d::fail("k_sigma must be > 0");
    if (!finite_at_least(o.filter.drift_deg_per_hour, 0.0)) return r2d::fail("drift must be >= 0");
    if (!finite_at_least(o.filter.cusum_slack, 0.0)) return r2d::fail("cusum_slack must be >= 0");
    if (!finite_at_least(o.filter.cusum_threshold, 0.0) || o.filter.cusum_threshold == 0.0)
        return r2d::fail("cusum_threshold must be > 0");
    if (!(o.max_step_rad > 0.0) || !std::isfinite(o.max_step_rad)) return r2d::fail("max_step must be > 0");
    if (!(o.max_sigma_rad > 0.0) || !std::isfinite(o.max_sigma_rad)) return r2d::fail("max_sigma must be > 0");
    if (!std::isfinite(o.tilt_zero_rad)) return r2d::fail("tilt_zero must be finite");
    return {};
}

std::string BiasDecision::describe() const {
    std::string s = std::string(to_string(verdict)) + ": α " + deg_text(alpha_before_rad) + " -> " + deg_text(alpha_rad);
    if (verdict != BiasVerdict::rejected || alpha_measured_sigma_rad > 0.0)
        s += ", measured " + deg_text(alpha_measured_rad) + " ± " + deg_text(alpha_measured_sigma_rad);
    if (filter.initialised)
        s += ", filter " + deg_text(filter.alpha_rad) + " ± " + deg_text(filter.alpha_sigma_rad) + " over " +
             std::to_string(filter.sweeps_fused) + " sweeps";
    if (tilt) s += ", tilt " + std::to_string(tilt->counts) + " positions (residual " + deg_text(tilt->residual_rad) + ")";
    if (!reason.empty()) s += " (" + reason + ")";
    return s;
}

OnlineBias::OnlineBias(OnlineBiasOptions options, double alpha_rad, double alpha_sigma_rad)
    : options_(options), filter_(options.filter) {
    reset(alpha_rad, alpha_sigma_rad);
}

void OnlineBias::reset(double alpha_rad, double alpha_sigma_rad, std::optional<BiasChangeRecord> change) {
    alpha_rad_ = std::isfinite(alpha_rad) ? alpha_rad : 0.0;
    filter_.reset(alpha_rad_, alpha_sigma_rad, change);
}

void OnlineBias::restore(double alpha_rad, const BiasFilterState& filter) {
    alpha_rad_ = std::isfinite(alpha_rad) ? alpha_rad : 0.0;
    filter_.restore(filter.alpha_rad, filter.alpha_sigma_rad, filter.rate_rad_per_s, filter.sweeps_fused,
                    filter.last_change);
}

void OnlineBias::set_options(const OnlineBiasOptions& options) {
    options_ = options;
    filter_.set_options(options.filter);
}

double OnlineBias::alpha_sigma_rad() const noexcept { return filter_.alpha_sigma_rad(); }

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

BiasDecision OnlineBias::update(const calib::BiasResult& result, double commanded_tilt_rad, std::int64_t stamp_ns,
                                std::uint64_t sweep_id) {
    BiasDecision d;
    d.alpha_before_rad = alpha_rad_;
    d.alpha_rad = alpha_rad_;
    const auto snapshot = [&] {
        d.filter = filter_.state();
        d.tilt = tilt_command();
        return d;
    };
    const auto finish = [&](BiasVerdict v, std::string reason) {
        d.verdict = v;
        d.reason = std::move(reason);
        return snapshot();
    };
    if (const auto valid = validate(options_); !valid) return finish(BiasVerdict::rejected, "bad options: " + valid.error().message);
    if (!result.ok) return finish(BiasVerdict::rejected, failure_reason(result));
    if (!std::isfinite(result.alpha_rad) || !std::isfinite(result.alpha_sigma_rad) || !(result.alpha_sigma_rad > 0.0))
        return finish(BiasVerdict::rejected, "bias stage gave a non-finite α or a σ that is not positive");
    if (!std::isfinite(commanded_tilt_rad)) return finish(BiasVerdict::rejected, "the sweep's commanded tilt is not finite");

    const double sigma_new = result.alpha_sigma_rad;
    d.alpha_measured_rad = alpha_from_effective(result.alpha_rad, commanded_tilt_rad);
    d.alpha_measured_sigma_rad = sigma_new;
    if (sigma_new > options_.max_sigma_rad)
        return finish(BiasVerdict::rejected, "σ too large: " + deg_text(sigma_new) + " > " + deg_text(options_.max_sigma_rad));

    const BiasFilterUpdate step = filter_.update({d.alpha_measured_rad, sigma_new, stamp_ns, sweep_id});
    d.filter_step = step;
    d.threshold_rad = step.gate_rad;
    follow_filter(d, step);
    return snapshot();
}

namespace {
std::string change_text(const BiasFilterState& f) {
    if (!f.last_change) return {};
    const BiasChangeRecord& c = *f.last_change;
    return std::string(c.kind == BiasChangeKind::cusum ? "change (cusum)" : "change confirmed") + ": the filter's α " +
           deg_text(c.from_rad) + " -> " + deg_text(c.to_rad);
}
}  // namespace

void OnlineBias::follow_filter(BiasDecision& d, const BiasFilterUpdate& step) {
    if (step.step == BiasFilterStep::held) {
        d.verdict = BiasVerdict::held;
        d.reason = "held: " + deg_text(d.alpha_measured_rad - step.predicted_rad) + " from the filter's " +
                   deg_text(step.predicted_rad) + " is beyond its gate " + deg_text(step.gate_rad) +
                   "; a change if the next sweep agrees";
        return;
    }
    const double target = filter_.alpha_rad();
    const double difference = target - alpha_rad_;
    const bool restarted = step.step != BiasFilterStep::fused;
    const double hold = std::max(options_.deadband_rad, options_.apply_k_sigma * filter_.alpha_sigma_rad());
    if (!restarted && std::abs(difference) <= hold) {
        d.verdict = BiasVerdict::within_deadband;
        d.reason = "within the filter's σ: |" + deg_text(difference) + "| <= " + deg_text(hold);
        return;
    }
    std::string why = step.step == BiasFilterStep::changed       ? change_text(filter_.state())
                      : step.step == BiasFilterStep::initialised ? "first estimate"
                                                                 : std::string();
    if (std::abs(difference) > options_.max_step_rad) {
        alpha_rad_ += std::copysign(options_.max_step_rad, difference);
        d.verdict = BiasVerdict::rate_limited;
        d.reason = "rate-limited: applied " + deg_text(alpha_rad_ - d.alpha_before_rad) + " of " + deg_text(difference) +
                   (why.empty() ? "" : "; " + why);
    } else {
        alpha_rad_ = target;
        d.verdict = BiasVerdict::applied;
        d.reason = std::move(why);
    }
    d.alpha_rad = alpha_rad_;
}

}  // namespace r2d::daemon
