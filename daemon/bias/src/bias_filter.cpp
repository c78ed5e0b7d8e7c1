#include "r2d/daemon/bias_filter.hpp"

#include "r2d/common/units.hpp"

#include <algorithm>
#include <cmath>

namespace r2d::daemon {

namespace {
constexpr double kSecondsPerHour = 3600.0;
/// Weight of the newest ν² in innovation_rms: about the last 20 fused sweeps.
constexpr double kInnovationWeight = 0.05;

double seconds_between(std::int64_t from_ns, std::int64_t to_ns) {
    return to_ns > from_ns ? static_cast<double>(to_ns - from_ns) * 1e-9 : 0.0;
}
}  // namespace

std::string_view to_string(BiasChangeKind k) noexcept {
    switch (k) {
        case BiasChangeKind::confirmed: return "confirmed";
        case BiasChangeKind::cusum: return "cusum";
        case BiasChangeKind::calibration: return "calibration";
    }
    return "?";
}

std::string_view to_string(BiasFilterStep s) noexcept {
    switch (s) {
        case BiasFilterStep::initialised: return "initialised";
        case BiasFilterStep::fused: return "fused";
        case BiasFilterStep::held: return "held";
        case BiasFilterStep::changed: return "changed";
    }
    return "?";
}

void BiasFilter::Window::add(const BiasMeasurement& m, double rate_rad_per_s) {
    // Carry the earlier measurements to this one's time along the drift, then add it.
    weighted_alpha_sum += weight_sum * rate_rad_per_s * seconds_between(stamp_ns, m.stamp_ns);
    const double w = 1.0 / (m.sigma_rad * m.sigma_rad);
    weight_sum += w;
    weighted_alpha_sum += w * m.alpha_rad;
    stamp_ns = std::max(stamp_ns, m.stamp_ns);
    ++count;
}

BiasFilter::BiasFilter(BiasFilterOptions options) : options_(options) {}

double BiasFilter::drift_rate_prior_rad_per_s() const noexcept {
    return units::deg_to_rad(options_.drift_deg_per_hour) / kSecondsPerHour;
}

double BiasFilter::alpha_sigma_rad() const noexcept { return initialised_ ? std::sqrt(p_aa_) : 0.0; }

void BiasFilter::reset(double alpha_rad, double alpha_sigma_rad, std::optional<BiasChangeRecord> change) {
    alpha_ = std::isfinite(alpha_rad) ? alpha_rad : 0.0;
    initialised_ = std::isfinite(alpha_sigma_rad) && alpha_sigma_rad > 0.0;
    rate_ = 0.0;
    p_aa_ = initialised_ ? alpha_sigma_rad * alpha_sigma_rad : 0.0;
    p_ar_ = 0.0;
    p_rr_ = std::pow(drift_rate_prior_rad_per_s(), 2);
    stamp_ns_.reset();
    fused_ = 0;
    nu2_mean_ = 1.0;
    clear_detection();
    last_change_ = change;
}

void BiasFilter::restore(double alpha_rad, double alpha_sigma_rad, double rate_rad_per_s, std::uint64_t sweeps_fused,
                         std::optional<BiasChangeRecord> last_change) {
    reset(alpha_rad, alpha_sigma_rad, std::move(last_change));
    if (!initialised_) return;
    rate_ = std::isfinite(rate_rad_per_s) ? rate_rad_per_s : 0.0;
    fused_ = sweeps_fused;
}

void BiasFilter::clear_detection() {
    cusum_up_ = cusum_down_ = 0.0;
    up_window_ = down_window_ = Window{};
    candidate_.reset();
}

void BiasFilter::predict_to(std::int64_t stamp_ns) {
    const double dt = stamp_ns_ ? seconds_between(*stamp_ns_, stamp_ns) : 0.0;
    if (!stamp_ns_ || dt > 0.0) stamp_ns_ = stamp_ns;
    if (dt <= 0.0) return;
    // The rate's random walk: its variance grows by q per second, so by drift² in an hour.
    const double q = std::pow(drift_rate_prior_rad_per_s(), 2) / kSecondsPerHour;
    alpha_ += rate_ * dt;
    p_aa_ += 2.0 * dt * p_ar_ + dt * dt * p_rr_ + q * dt * dt * dt / 3.0;
    p_ar_ += dt * p_rr_ + q * dt * dt / 2.0;
    p_rr_ += q * dt;
}

void BiasFilter::fuse(const BiasMeasurement& m, double nu) {
    const double s = p_aa_ + m.sigma_rad * m.sigma_rad;
    const double k_alpha = p_aa_ / s;
    const double k_rate = p_ar_ / s;
    const double y = m.alpha_rad - alpha_;
    alpha_ += k_alpha * y;
    rate_ += k_rate * y;
    p_rr_ -= k_rate * p_ar_;
    p_aa_ -= k_alpha * p_aa_;
    p_ar_ -= k_alpha * p_ar_;
    ++fused_;
    nu2_mean_ += kInnovationWeight * (nu * nu - nu2_mean_);
}

void BiasFilter::restart(double alpha_rad, double variance, std::uint64_t fused, BiasChangeKind kind,
                         std::uint64_t sweep) {
    last_change_ = BiasChangeRecord{kind, sweep, alpha_, alpha_rad};
    alpha_ = alpha_rad;
    p_aa_ = variance;
    p_ar_ = 0.0;  // the drift rate is the mount's, not the knock's: kept
    fused_ = fused;
    clear_detection();
}

int BiasFilter::track_cusum(const BiasMeasurement& m, double nu) {
    // ν clipped at the gate: one wild sweep adds at most gate − slack, so it cannot cross the
    // threshold alone (that is the candidate's job, which needs a second sweep to agree).
    nu = std::clamp(nu, -options_.gate_sigma, options_.gate_sigma);
    const auto side = [&](double& g, Window& window, double signed_nu) {
        const double next = std::max(0.0, g + signed_nu - options_.cusum_slack);
        if (next == 0.0) window = Window{};
        else window.add(m, rate_);
        g = next;
        return g > options_.cusum_threshold;
    };
    const bool up = side(cusum_up_, up_window_, nu);
    const bool down = side(cusum_down_, down_window_, -nu);
    return up ? +1 : down ? -1 : 0;
}

BiasFilterUpdate BiasFilter::update(const BiasMeasurement& m) {
    BiasFilterUpdate u;
    if (!initialised_) {
        reset(m.alpha_rad, m.sigma_rad, last_change_);
        stamp_ns_ = m.stamp_ns;
        fused_ = 1;
        u.step = BiasFilterStep::initialised;
        u.predicted_rad = m.alpha_rad;
        return u;
    }
    predict_to(m.stamp_ns);
    const double s = p_aa_ + m.sigma_rad * m.sigma_rad;
    u.predicted_rad = alpha_;
    u.innovation_sigma = (m.alpha_rad - alpha_) / std::sqrt(s);
    u.gate_rad = options_.gate_sigma * std::sqrt(s);
    const int alarm = track_cusum(m, u.innovation_sigma);
    const bool beyond = std::abs(u.innovation_sigma) > options_.gate_sigma;
    if (beyond && confirms_candidate(m, u.innovation_sigma)) {
        const double w_c = 1.0 / (candidate_->sigma_rad * candidate_->sigma_rad);
        const double w = 1.0 / (m.sigma_rad * m.sigma_rad);
        const double carried = candidate_at(m.stamp_ns);
        restart((w_c * carried + w * m.alpha_rad) / (w_c + w), 1.0 / (w_c + w), 2, BiasChangeKind::confirmed, m.sweep);
        u.step = BiasFilterStep::changed;
    } else if (alarm != 0) {
        const Window& window = alarm > 0 ? up_window_ : down_window_;
        restart(window.weighted_alpha_sum / window.weight_sum, 1.0 / window.weight_sum, window.count,
                BiasChangeKind::cusum, m.sweep);
        u.step = BiasFilterStep::changed;
    } else if (beyond) {
        candidate_ = m;
        candidate_nu_ = u.innovation_sigma;
        u.step = BiasFilterStep::held;
    } else {
        candidate_.reset();
        fuse(m, u.innovation_sigma);
        u.step = BiasFilterStep::fused;
    }
    return u;
}

double BiasFilter::candidate_at(std::int64_t stamp_ns) const {
    return candidate_->alpha_rad + rate_ * seconds_between(candidate_->stamp_ns, stamp_ns);
}

bool BiasFilter::confirms_candidate(const BiasMeasurement& m, double nu) const {
    if (!candidate_ || (nu > 0.0) != (candidate_nu_ > 0.0)) return false;
    return std::abs(m.alpha_rad - candidate_at(m.stamp_ns)) <= options_.gate_sigma * std::hypot(m.sigma_rad, candidate_->sigma_rad);
}

BiasFilterState BiasFilter::state() const {
    BiasFilterState s;
    s.initialised = initialised_;
    s.alpha_rad = alpha_;
    s.alpha_sigma_rad = alpha_sigma_rad();
    s.rate_rad_per_s = rate_;
    s.rate_sigma_rad_per_s = std::sqrt(std::max(0.0, p_rr_));
    s.sweeps_fused = fused_;
    s.innovation_rms = std::sqrt(nu2_mean_);
    s.cusum_up = cusum_up_;
    s.cusum_down = cusum_down_;
    s.candidate_held = candidate_.has_value();
    s.last_change = last_change_;
    return s;
}

}  // namespace r2d::daemon
