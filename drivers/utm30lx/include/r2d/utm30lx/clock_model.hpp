// Sensor-to-host clock model of the UTM-30LX: offset from bursts of TM1 round trips, drift from
// the history of offsets. Pure arithmetic: no I/O, no clock reads, so it is tested on synthetic
// data.
#pragma once

#include <cstddef>
#include <cstdint>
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
};

/// The result of one burst.
struct ClockEstimate {
    std::int64_t host_ns = 0;     ///< median host midpoint of the kept round trips
    std::int64_t offset_ns = 0;   ///< median of (sensor - host midpoint) over the kept round trips
    std::int64_t spread_ns = 0;   ///< max - min of (sensor - host midpoint) over the kept round trips
    std::int64_t min_rtt_ns = 0;
    std::size_t samples_used = 0;
    std::size_t samples_rejected = 0;
};

/// Definitions: offset = sensor time - host time at the same instant, both in ns (sensor ms x 1e6).
/// The TM1 value and the scan stamps are the same millisecond timer, truncated the same way, so
/// no half-millisecond correction is applied: the truncation bias cancels between them.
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
    /// Fitted drift in parts per million; nullopt until the history spans min_drift_span_ns.
    [[nodiscard]] std::optional<double> drift_ppm() const noexcept;
    [[nodiscard]] std::size_t estimates() const noexcept { return history_.size(); }
    /// Forgets everything (a new connection may be a power-cycled sensor with a reset timer).
    void reset() noexcept;

private:
    void fit() noexcept;

    ClockModelOptions options_;
    std::vector<ClockEstimate> history_;
    bool have_drift_ = false;
    double drift_ = 0.0;               ///< d(offset)/d(host), dimensionless
    std::int64_t fit_ref_host_ns_ = 0; ///< the line passes through (ref, fit_ref_offset_ns_)
    double fit_ref_offset_ns_ = 0.0;
};

}  // namespace r2d::utm30lx
