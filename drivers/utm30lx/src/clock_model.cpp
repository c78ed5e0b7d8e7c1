#include "r2d/utm30lx/clock_model.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace r2d::utm30lx {

namespace {
/// The offset (sensor − host, ns) every kept round trip allows, the middle of their common range;
/// nullopt when they allow none (a reading outside its round trip) or a millisecond or more (too
/// little of the timer's phase seen for the bounds to say more than the median).
std::optional<std::int64_t> pinned_offset_ns(std::span<const ClockSample> samples, std::int64_t max_rtt_ns) {
    std::int64_t lo = std::numeric_limits<std::int64_t>::min(), hi = std::numeric_limits<std::int64_t>::max();
    std::size_t used = 0;
    for (const auto& s : samples) {
        const std::int64_t rtt = s.host_receive_ns - s.host_send_ns;
        if (rtt < 0 || rtt > max_rtt_ns) continue;
        const auto sensor_ns = static_cast<std::int64_t>(s.sensor_ms) * 1'000'000;
        lo = std::max(lo, sensor_ns - s.host_receive_ns);
        hi = std::min(hi, sensor_ns + 1'000'000 - s.host_send_ns);
        ++used;
    }
    if (used == 0 || hi < lo || hi - lo >= 1'000'000) return std::nullopt;
    return lo + (hi - lo) / 2;
}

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
    e.offset_ns = median(offsets);
    // Each round trip bounds the offset: the timer read value..value+1 ms somewhere between the
    // send and the receive. Round trips spread over more than a millisecond of the timer's phase
    // pin it to about a round trip, free of the truncation that the median keeps.
    if (const auto pinned = pinned_offset_ns(samples, limit)) e.offset_ns = *pinned;
    e.samples_used = offsets.size();
    e.samples_rejected = samples.size() - offsets.size();
    e.min_rtt_ns = min_rtt;
    const auto [lo, hi] = std::minmax_element(offsets.begin(), offsets.end());
    e.spread_ns = *hi - *lo;
    e.host_ns = median(mids);
    history_.push_back(e);
    if (history_.size() > std::max<std::size_t>(options_.history, 2))
        history_.erase(history_.begin());
    fit();
    return e;
}

std::optional<double> ClockModel::drift_standard_error(double slope, double intercept, double sxx_centred) const {
    if (history_.size() < std::max<std::size_t>(options_.min_sigma_bursts, 3) || !(sxx_centred > 0.0))
        return std::nullopt;
    const std::int64_t ref = history_.back().host_ns;
    double sum_sq = 0.0;
    for (const auto& h : history_) {
        const double x = static_cast<double>(h.host_ns - ref);
        const double r = static_cast<double>(h.offset_ns - history_.back().offset_ns) - (intercept + slope * x);
        sum_sq += r * r;
    }
    const double floor = static_cast<double>(options_.offset_sigma_floor_ns);
    const double scatter = std::max(std::sqrt(sum_sq / static_cast<double>(history_.size() - 2)), floor);
    return scatter / std::sqrt(sxx_centred);
}

void ClockModel::fit() noexcept {
    have_drift_ = false;
    drift_sigma_.reset();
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
    drift_sigma_ = drift_standard_error(slope, intercept, sxx - sx * sx / n);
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
    return sensor_ns_to_host_ns(static_cast<std::int64_t>(sensor_ms) * 1'000'000);
}

std::int64_t ClockModel::sensor_ns_to_host_ns(std::int64_t sensor_ns) const noexcept {
    if (history_.empty()) return 0;
    if (!have_drift_) return sensor_ns - history_.back().offset_ns;
    // host = sensor - (a + b (host - r))  =>  host = r + (sensor - r - a) / (1 + b)
    const double rel = static_cast<double>(sensor_ns - fit_ref_host_ns_) - fit_ref_offset_ns_;
    return fit_ref_host_ns_ + static_cast<std::int64_t>(std::llround(rel / (1.0 + drift_)));
}

std::optional<double> ClockModel::drift_ppm() const noexcept {
    if (!have_drift_) return std::nullopt;
    return drift_ * 1e6;
}

std::optional<double> ClockModel::drift_sigma_ppm() const noexcept {
    if (!have_drift_ || !drift_sigma_) return std::nullopt;
    return *drift_sigma_ * 1e6;
}

void ClockModel::reset() noexcept {
    history_.clear();
    drift_sigma_.reset();
    have_drift_ = false;
    drift_ = 0.0;
}

bool ScanTimeline::pinned() const noexcept {
    return line_ && points_.size() >= options_.min_scans && width_ms() <= options_.pinned_width_ms;
}

void ScanTimeline::reset() noexcept {
    points_.clear();
    line_.reset();
    since_fit_ = 0;
}

bool ScanTimeline::allows(const Line& line, const Point& p) const noexcept {
    const double at = line.at_ms + line.per_scan_ms * static_cast<double>(p.scan - line.scan) +
                      (static_cast<double>(line.stamp_ms) - static_cast<double>(p.stamp_ms));
    return at >= -1e-9 && at < 1.0 + 1e-9;
}

namespace {

/// Ternary search over [left, right] for the maximum of a concave f (for a minimum, pass −f).
/// 60 rounds shrink the slopes' band of 0.1 ms per scan to 3e-12: a few nanoseconds over the
/// window's 2,400 scans.
template <class F>
double argmax_concave(F f, double left, double right) {
    for (int k = 0; k < 60; ++k) {
        const double a = left + (right - left) / 3.0, c = right - (right - left) / 3.0;
        if (f(a) < f(c))
            left = a;
        else
            right = c;
    }
    return 0.5 * (left + right);
}

/// Bisection for the edge of {b : f(b) >= 0} between `inside` (f >= 0) and `outside` (f < 0).
template <class F>
double feasible_edge(F f, double inside, double outside) {
    for (int k = 0; k < 45; ++k) {  // as fine as argmax_concave's 60 rounds
        const double mid = 0.5 * (inside + outside);
        (f(mid) >= 0.0 ? inside : outside) = mid;
    }
    return inside;
}

}  // namespace

std::optional<ScanTimeline::Line> ScanTimeline::fit() const {
    // Relative to the newest point: every stamp allows the lines with
    // y_i <= p + b·m_i < y_i + 1 (m_i <= 0 its scan count back, y_i its stamp difference), so for
    // a slope b the value p at the newest lies in [L(b), U(b)]: L the largest of y_i − b·m_i
    // (convex), U the smallest of y_i + 1 − b·m_i (concave). U − L is concave: its maximum is the
    // middle line, used. The values p that some allowed line gives lie in
    // [min L, max U] over the slopes where U >= L: that range says how well p is known.
    const Point& last = points_.back();
    std::vector<double> m, y;
    m.reserve(points_.size());
    y.reserve(points_.size());
    for (const Point& p : points_) {
        m.push_back(static_cast<double>(p.scan - last.scan));
        y.push_back(static_cast<double>(p.stamp_ms) - static_cast<double>(last.stamp_ms));
    }
    const auto lower = [&](double b) {
        double lo = -1e300;
        for (std::size_t i = 0; i < m.size(); ++i) lo = std::max(lo, y[i] - b * m[i]);
        return lo;
    };
    const auto upper = [&](double b) {
        double hi = 1e300;
        for (std::size_t i = 0; i < m.size(); ++i) hi = std::min(hi, y[i] + 1.0 - b * m[i]);
        return hi;
    };
    const auto room = [&](double b) { return upper(b) - lower(b); };
    // The slope is near the stamps' own: search a band of 0.05 ms per scan around it.
    const double span = m.front() - m.back();
    const double b0 = span < 0.0 ? (y.front() - y.back()) / span : 0.0;
    const double band_lo = b0 - 0.05, band_hi = b0 + 0.05;
    const double b = argmax_concave(room, band_lo, band_hi);
    const double lo = lower(b), hi = upper(b);
    if (hi < lo - 1e-9) return std::nullopt;
    const double b_lo = room(band_lo) >= 0.0 ? band_lo : feasible_edge(room, b, band_lo);
    const double b_hi = room(band_hi) >= 0.0 ? band_hi : feasible_edge(room, b, band_hi);
    const double p_min = lower(argmax_concave([&](double x) { return -lower(x); }, b_lo, b_hi));
    const double p_max = upper(argmax_concave(upper, b_lo, b_hi));
    return Line{last.scan, last.stamp_ms, 0.5 * (lo + hi), b, std::max(p_max - p_min, hi - lo), b_hi - b_lo};
}

double ScanTimeline::width_ms() const noexcept {
    if (!line_ || points_.empty()) return 1.0;
    // Away from the fit's newest scan the allowed values fan out by the slopes' spread.
    return line_->width_ms + line_->slope_width_ms * static_cast<double>(points_.back().scan - line_->scan);
}

std::int64_t ScanTimeline::place_ns(std::int64_t scan, std::uint64_t stamp_ms) {
    if (!points_.empty() && scan <= points_.back().scan) reset();
    const Point point{scan, stamp_ms};
    points_.push_back(point);
    while (points_.size() > std::max<std::size_t>(options_.window, 2)) points_.pop_front();
    const bool fitted_well = line_ && allows(*line_, point) && ++since_fit_ < options_.refit_every;
    if (!fitted_well && points_.size() >= std::max<std::size_t>(options_.min_scans, 2)) {
        line_ = fit();
        // A stamp no line allows with the others (a timer that jumped): start again from it.
        if (!line_) {
            points_.erase(points_.begin(), points_.end() - 1);
            line_.reset();
        }
        since_fit_ = 0;
    }
    if (!line_ || points_.size() < options_.min_scans)
        return static_cast<std::int64_t>(stamp_ms) * 1'000'000 + 500'000;
    const double at_ms = line_->at_ms + line_->per_scan_ms * static_cast<double>(scan - line_->scan) +
                         (static_cast<double>(line_->stamp_ms) - static_cast<double>(stamp_ms));
    return static_cast<std::int64_t>(stamp_ms) * 1'000'000 + std::llround(at_ms * 1e6);
}

}  // namespace r2d::utm30lx
