#include "r2d/ptu_d48e/tilt_model.hpp"

#include <algorithm>
#include <cmath>

namespace r2d::ptu_d48e {

namespace {
/// Standard deviation of a reading from the count quantisation, in counts (1/sqrt(12)).
constexpr double kCountSigma = 0.28867513459481287;
constexpr double kInvSqrt3 = 0.57735026918962576;
}  // namespace

TiltModel::TiltModel(TiltModelOptions options) : options_(options) {}

void TiltModel::push(Sample s) {
    if (!samples_.empty() && s.host_ns <= samples_.back().host_ns) return;
    samples_.push_back(s);
    while (samples_.size() > std::max<std::size_t>(options_.history_samples, 2)) samples_.pop_front();
}

void TiltModel::add(std::int64_t host_ns, std::int64_t counts, std::int64_t halfwidth_ns) {
    if (!samples_.empty() && host_ns <= samples_.back().host_ns) return;
    bool rest = !pending_ || rest_from_next_;
    if (pending_ && host_ns >= move_ns_) {
        const bool at_target = target_ && counts == *target_;
        // No known target: it has stopped once two readings since the command agree.
        const bool stopped = !target_ && !samples_.empty() && samples_.back().host_ns >= move_ns_ &&
                             samples_.back().counts == counts;
        if (at_target || stopped) rest = true;
    }
    if (rest) {
        pending_ = false;
        rest_from_next_ = false;
    }
    push({host_ns, counts, std::max<std::int64_t>(halfwidth_ns, 0), rest});
}

void TiltModel::commanded(std::int64_t host_ns, std::optional<std::int64_t> target_counts) {
    // At rest until the command: a sample at its instant ends the rest segment there.
    if (!samples_.empty() && samples_.back().rest && host_ns > samples_.back().host_ns)
        push({host_ns, samples_.back().counts, 0, false});
    else if (!samples_.empty() && samples_.back().rest)
        samples_.back().rest = false;
    pending_ = true;
    rest_from_next_ = false;
    target_ = target_counts;
    move_ns_ = host_ns;
}

void TiltModel::halted(std::int64_t host_ns) {
    if (pending_) commanded(host_ns, std::nullopt);
}

void TiltModel::ended(std::int64_t host_ns) {
    if (!pending_) return;
    if (!target_) {
        rest_from_next_ = true;
        return;
    }
    pending_ = false;
    if (!samples_.empty() && host_ns <= samples_.back().host_ns) {
        if (samples_.back().counts == *target_) samples_.back().rest = true;
        return;
    }
    push({host_ns, *target_, 0, true});
}

void TiltModel::reset() noexcept {
    samples_.clear();
    pending_ = false;
    rest_from_next_ = false;
    target_.reset();
}

TiltEstimate TiltModel::rest_at(std::int64_t counts) const {
    return {static_cast<double>(counts) * options_.rad_per_count, kCountSigma * options_.rad_per_count, true};
}

std::optional<TiltEstimate> TiltModel::between(const Sample& a, const Sample& b, std::int64_t host_ns) const {
    if (a.rest && a.counts == b.counts) return rest_at(a.counts);
    const auto span_ns = static_cast<double>(b.host_ns - a.host_ns);
    if (b.host_ns - a.host_ns > options_.max_gap_ns) return std::nullopt;
    const double f = static_cast<double>(host_ns - a.host_ns) / span_ns;
    const double delta = static_cast<double>(b.counts - a.counts);
    const double counts = static_cast<double>(a.counts) + delta * f;
    // Off the chord by up to the change between the readings, most in the middle; the stamps'
    // own uncertainty moves the chord by the speed times it.
    const double chord = std::abs(delta) * std::min(f, 1.0 - f) * kInvSqrt3;
    const double stamps = std::abs(delta) / span_ns * static_cast<double>(std::max(a.halfwidth_ns, b.halfwidth_ns)) * kInvSqrt3;
    const double sigma = std::sqrt(kCountSigma * kCountSigma + chord * chord + stamps * stamps);
    return TiltEstimate{counts * options_.rad_per_count, sigma * options_.rad_per_count, false};
}

std::optional<TiltEstimate> TiltModel::after(const Sample& last, std::int64_t host_ns) const {
    if (last.rest) return rest_at(last.counts);
    const std::int64_t ahead_ns = host_ns - last.host_ns;
    if (ahead_ns > options_.max_gap_ns) return std::nullopt;
    double rate_per_ns = 0.0;
    if (samples_.size() >= 2) {
        const Sample& prev = samples_[samples_.size() - 2];
        if (last.host_ns - prev.host_ns <= options_.max_gap_ns)
            rate_per_ns = static_cast<double>(last.counts - prev.counts) / static_cast<double>(last.host_ns - prev.host_ns);
    }
    double counts = static_cast<double>(last.counts) + rate_per_ns * static_cast<double>(ahead_ns);
    // A move ends at its target: the extrapolation stops there.
    if (target_) {
        const auto lo = static_cast<double>(std::min(last.counts, *target_));
        const auto hi = static_cast<double>(std::max(last.counts, *target_));
        counts = std::clamp(counts, lo, hi);
    }
    const double travel = std::abs(counts - static_cast<double>(last.counts));
    const double sigma = std::sqrt(kCountSigma * kCountSigma + travel * travel * 0.25);
    return TiltEstimate{counts * options_.rad_per_count, sigma * options_.rad_per_count, false};
}

std::optional<TiltEstimate> TiltModel::at(std::int64_t host_ns) const {
    if (!(options_.rad_per_count > 0.0) || samples_.empty() || host_ns < samples_.front().host_ns) return std::nullopt;
    const auto next = std::upper_bound(samples_.begin(), samples_.end(), host_ns,
                                       [](std::int64_t t, const Sample& s) { return t < s.host_ns; });
    const Sample& a = *(next - 1);
    if (next == samples_.end()) return after(a, host_ns);
    return between(a, *next, host_ns);
}

}  // namespace r2d::ptu_d48e
