#include "r2d/utm30lx/clock_model.hpp"

#include <algorithm>
#include <cmath>

namespace r2d::utm30lx {

namespace {
std::int64_t median(std::vector<std::int64_t>& v) {
    const std::size_t mid = v.size() / 2;
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid), v.end());
    const std::int64_t hi = v[mid];
    if (v.size() % 2 == 1) return hi;
    const std::int64_t lo = *std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid));
    return lo + (hi - lo) / 2;
}
}  // namespace

std::optional<ClockEstimate> ClockModel::add_burst(std::span<const ClockSample> samples) {
    std::int64_t min_rtt = options_.max_rtt_ns + 1;
    for (const auto& s : samples) {
        const std::int64_t rtt = s.host_receive_ns - s.host_send_ns;
        if (rtt >= 0 && rtt < min_rtt) min_rtt = rtt;
    }
    if (min_rtt > options_.max_rtt_ns) return std::nullopt;
    const double limit_d = static_cast<double>(min_rtt) * options_.rtt_keep_factor +
                           static_cast<double>(options_.rtt_slack_ns);
    const std::int64_t limit = std::min<std::int64_t>(static_cast<std::int64_t>(limit_d), options_.max_rtt_ns);

    std::vector<std::int64_t> offsets;
    std::vector<std::int64_t> mids;
    offsets.reserve(samples.size());
    mids.reserve(samples.size());
    for (const auto& s : samples) {
        const std::int64_t rtt = s.host_receive_ns - s.host_send_ns;
        if (rtt < 0 || rtt > limit) continue;
        const std::int64_t mid = s.host_send_ns + rtt / 2;
        offsets.push_back(static_cast<std::int64_t>(s.sensor_ms) * 1'000'000 - mid);
        mids.push_back(mid);
    }
    if (offsets.size() < std::max<std::size_t>(options_.min_samples, 1)) return std::nullopt;

    ClockEstimate e;
    e.samples_used = offsets.size();
    e.samples_rejected = samples.size() - offsets.size();
    e.min_rtt_ns = min_rtt;
    const auto [lo, hi] = std::minmax_element(offsets.begin(), offsets.end());
    e.spread_ns = *hi - *lo;
    e.offset_ns = median(offsets);
    e.host_ns = median(mids);
    history_.push_back(e);
    if (history_.size() > std::max<std::size_t>(options_.history, 2))
        history_.erase(history_.begin());
    fit();
    return e;
}

void ClockModel::fit() noexcept {
    have_drift_ = false;
    if (history_.size() < 2) return;
    const std::int64_t span = history_.back().host_ns - history_.front().host_ns;
    if (span < options_.min_drift_span_ns) return;
    // Least squares of offset against host time, relative to the latest estimate so that the
    // doubles stay small (host times are ~1e15 ns).
    const std::int64_t ref = history_.back().host_ns;
    double sx = 0, sy = 0, sxx = 0, sxy = 0;
    const double n = static_cast<double>(history_.size());
    for (const auto& h : history_) {
        const double x = static_cast<double>(h.host_ns - ref);
        const double y = static_cast<double>(h.offset_ns - history_.back().offset_ns);
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
    }
    const double den = n * sxx - sx * sx;
    if (!(std::fabs(den) > 0.0)) return;
    const double slope = (n * sxy - sx * sy) / den;
    const double intercept = (sy - slope * sx) / n;
    if (!std::isfinite(slope) || !std::isfinite(intercept)) return;
    drift_ = slope;
    fit_ref_host_ns_ = ref;
    fit_ref_offset_ns_ = static_cast<double>(history_.back().offset_ns) + intercept;
    have_drift_ = true;
}

std::int64_t ClockModel::offset_ns_at(std::int64_t host_ns) const noexcept {
    if (history_.empty()) return 0;
    if (!have_drift_) return history_.back().offset_ns;
    return static_cast<std::int64_t>(std::llround(
        fit_ref_offset_ns_ + drift_ * static_cast<double>(host_ns - fit_ref_host_ns_)));
}

std::int64_t ClockModel::sensor_to_host_ns(std::uint64_t sensor_ms) const noexcept {
    if (history_.empty()) return 0;
    const std::int64_t sensor_ns = static_cast<std::int64_t>(sensor_ms) * 1'000'000;
    if (!have_drift_) return sensor_ns - history_.back().offset_ns;
    // host = sensor - (a + b (host - r))  =>  host = r + (sensor - r - a) / (1 + b)
    const double rel = static_cast<double>(sensor_ns - fit_ref_host_ns_) - fit_ref_offset_ns_;
    return fit_ref_host_ns_ + static_cast<std::int64_t>(std::llround(rel / (1.0 + drift_)));
}

std::optional<double> ClockModel::drift_ppm() const noexcept {
    if (!have_drift_) return std::nullopt;
    return drift_ * 1e6;
}

void ClockModel::reset() noexcept {
    history_.clear();
    have_drift_ = false;
    drift_ = 0.0;
}

}  // namespace r2d::utm30lx
