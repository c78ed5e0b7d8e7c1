// Sensor-to-host clock model of the UTM-30LX: offset from bursts of TM1 round trips, drift from
// the history of offsets. Pure arithmetic: no I/O, no clock reads, so it is tested on synthetic
// data.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>
#include <span>
#include <vector>

namespace r2d::utm30lx {

/// One TM1 round trip.
struct ClockSample {
    std::int64_t host_send_ns = 0;     ///< host time (CLOCK_MONOTONIC) when "TM1" was written
    std::int64_t host_receive_ns = 0;  ///< host time when the reply was read
    std::uint64_t sensor_ms = 0;       ///< the reply's timer, extended past the 24-bit wrap
};

/// Tuning of the estimator.
struct ClockModelOptions {
    /// Fewest round trips that must survive the RTT filter for a burst to count.
    std::size_t min_samples = 3;
    /// A round trip is kept when its RTT <= min RTT of the burst * factor + slack: long round
    /// trips were delayed somewhere (scheduler, USB), and their midpoint is then biased.
    double rtt_keep_factor = 2.0;
    std::int64_t rtt_slack_ns = 1'000'000;
    /// Round trips longer than this are never used.
    std::int64_t max_rtt_ns = 100'000'000;
    /// Burst estimates kept for the drift fit.
    std::size_t history = 32;
    /// Host-time span the history must cover before a drift is reported (and used).
    std::int64_t min_drift_span_ns = 4'000'000'000;
    /// Fewest bursts in the history before the drift's σ is known (its residuals need a few).
    std::size_t min_sigma_bursts = 4;
    /// The burst offsets' scatter is taken as at least this, so that a few lucky bursts do not
    /// claim a drift known better than the timer's own granularity allows.
    std::int64_t offset_sigma_floor_ns = 10'000;
};

/// The result of one burst.
struct ClockEstimate {
    std::int64_t host_ns = 0;     ///< median host midpoint of the kept round trips
    /// sensor - host: the middle of the range every kept round trip allows when that range is
    /// under a millisecond (the round trips saw enough of the timer's phase), else the median
    /// of (sensor - host midpoint)
    std::int64_t offset_ns = 0;
    std::int64_t spread_ns = 0;   ///< max - min of (sensor - host midpoint) over the kept round trips
    std::int64_t min_rtt_ns = 0;
    std::size_t samples_used = 0;
    std::size_t samples_rejected = 0;
};

/// Definitions: offset = sensor time - host time at the same instant, both in ns (sensor ms x 1e6).
/// TM1's value is the timer truncated to the millisecond; round trips spread across the
/// millisecond pin the untruncated offset (ClockEstimate::offset_ns), which ScanTimeline's
/// untruncated scan times need. Bursts of back-to-back round trips give the median instead,
/// biased by the truncation as the raw scan stamps are.
/// drift = d(offset)/d(host time): the sensor clock's gain minus one (50 ppm for a gain of
/// 1.00005), fitted by least squares over the offset history.
class ClockModel {
public:
    explicit ClockModel(ClockModelOptions options = {}) : options_(options) {}

    /// Adds a burst; returns its estimate, or nullopt (model unchanged) when too few round trips
    /// pass the RTT filter.
    std::optional<ClockEstimate> add_burst(std::span<const ClockSample> samples);

    [[nodiscard]] bool valid() const noexcept { return !history_.empty(); }
    /// The latest burst estimate (valid() must be true).
    [[nodiscard]] const ClockEstimate& last() const noexcept { return history_.back(); }
    /// Offset in ns at host time `host_ns`: the drift line when a drift is known, else the latest
    /// estimate.
    [[nodiscard]] std::int64_t offset_ns_at(std::int64_t host_ns) const noexcept;
    /// The host time at which the sensor timer read `sensor_ms` (valid() must be true).
    [[nodiscard]] std::int64_t sensor_to_host_ns(std::uint64_t sensor_ms) const noexcept;
    /// The same for a sensor time in ns (ScanTimeline's, between the milliseconds).
    [[nodiscard]] std::int64_t sensor_ns_to_host_ns(std::int64_t sensor_ns) const noexcept;
    /// Fitted drift in parts per million; nullopt until the history spans min_drift_span_ns.
    [[nodiscard]] std::optional<double> drift_ppm() const noexcept;
    /// The drift's standard error in ppm, from the scatter of the burst offsets about the fitted
    /// line; nullopt until a drift is known from at least min_sigma_bursts bursts.
    [[nodiscard]] std::optional<double> drift_sigma_ppm() const noexcept;
    [[nodiscard]] std::size_t estimates() const noexcept { return history_.size(); }
    /// Forgets everything (a new connection may be a power-cycled sensor with a reset timer).
    void reset() noexcept;

private:
    void fit() noexcept;
    [[nodiscard]] std::optional<double> drift_standard_error(double slope, double intercept, double sxx_centred) const;

    ClockModelOptions options_;
    std::vector<ClockEstimate> history_;
    bool have_drift_ = false;
    double drift_ = 0.0;               ///< d(offset)/d(host), dimensionless
    std::int64_t fit_ref_host_ns_ = 0; ///< the line passes through (ref, fit_ref_offset_ns_)
    double fit_ref_offset_ns_ = 0.0;
    std::optional<double> drift_sigma_;  ///< dimensionless, as drift_
};

/// The scans' untruncated stamps. A scan's stamp is the timer at its step 0 truncated to the
/// millisecond, and the scans are periodic: the stamps are a digital straight line,
/// s_n = floor(a + b·n). When the scans' phase within the millisecond drifts (the motor paced by
/// another clock than the timer's, or a timer gain), the stamps step by an extra millisecond
/// every so often, and a stamp-by-stamp host time would jump by it; the line (a, b) that every
/// recent stamp allows does not. With a fixed phase the line is known only to within the
/// millisecond: its middle is used, a constant error (a timing offset the calibration
/// estimates). Pure arithmetic.
class ScanTimeline {
public:
    struct Options {
        std::size_t window = 2400;     ///< stamps the line must allow (a minute at 40 Hz)
        std::size_t min_scans = 8;     ///< fewer: the stamp itself, plus half a millisecond
        std::size_t refit_every = 40;  ///< scans between two fits while the line still fits
        /// The line is pinned when the untruncated stamps allowed at the newest scan span at
        /// most this (width_ms()): the scans' phase has crossed millisecond boundaries within
        /// the window.
        double pinned_width_ms = 0.05;
    };
    explicit ScanTimeline(Options options) : options_(options) {}
    ScanTimeline() : ScanTimeline(Options{}) {}

    /// The next scan: its count since the line started (from the stamps, so lost scans and
    /// stream pauses keep it; not above the previous count: a new line) and its stamp (ms,
    /// extended past the wrap). Returns its time on the line, sensor ns.
    [[nodiscard]] std::int64_t place_ns(std::int64_t scan, std::uint64_t stamp_ms);
    /// Whether the latest line pins the stamps well under their millisecond. A unit whose scans
    /// keep one phase of the millisecond never pins: its stamps do not say where in the
    /// millisecond step 0 fell.
    [[nodiscard]] bool pinned() const noexcept;
    /// Width (ms) of the untruncated stamps that the lines every recent stamp allows give the
    /// newest scan; 1 or more before a line is known. One millisecond step in the window pins
    /// the scans next to it; the slope, and so the scans further on, needs a second.
    [[nodiscard]] double width_ms() const noexcept;
    /// Forgets the line (a new connection).
    void reset() noexcept;

private:
    struct Point {
        std::int64_t scan;
        std::uint64_t stamp_ms;
    };
    /// A line: the untruncated stamp at `scan`, in ms from `stamp_ms` of that scan, and its slope.
    struct Line {
        std::int64_t scan = 0;
        std::uint64_t stamp_ms = 0;
        double at_ms = 0.5;
        double per_scan_ms = 0.0;
        double width_ms = 1.0;        ///< of the allowed values at `scan`
        double slope_width_ms = 0.0;  ///< of the allowed slopes, ms per scan
    };
    [[nodiscard]] bool allows(const Line& line, const Point& p) const noexcept;
    /// The line in the middle of those every point allows, at the newest point; nullopt when
    /// none fits them all.
    [[nodiscard]] std::optional<Line> fit() const;

    Options options_;
    std::deque<Point> points_;
    std::optional<Line> line_;
    std::size_t since_fit_ = 0;
};

}  // namespace r2d::utm30lx
