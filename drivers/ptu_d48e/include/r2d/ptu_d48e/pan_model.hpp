// The pan-angle model phi(t): a local polynomial fit over the host-stamped PP samples nearest
// to the asked time, in unwrapped radians, answering "pan angle and its 1-sigma uncertainty at
// host time t" for any ray time inside the sample history and a little beyond it.
// Pure computation: no I/O, no clock, no locking (the driver serialises access).
#pragma once

#include "r2d/common/units.hpp"

#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>

namespace r2d::ptu_d48e {

/// One position reading of the pan axis.
struct PanSample {
    /// Best estimate of the host time (CLOCK_MONOTONIC ns) at which the unit read its position.
    std::int64_t host_ns = 0;
    /// The position as the unit reported it, in counts (any wrap convention; see count_modulus).
    std::int64_t counts = 0;
    /// The true reading instant lies within host_ns +- this (uniformly, as far as we know).
    std::int64_t stamp_halfwidth_ns = 0;
};

/// Settings of the model.
struct PanModelOptions {
    /// Angle of one count (from PR). Default: 1/8 step, 23.142857 arc-seconds.
    double rad_per_count = units::arcsec_to_rad(23.142857142857142);
    /// The count the unit reports wraps modulo this many counts (65536 for a 16-bit count);
    /// 0 when it does not wrap other than by whole turns. Wraps by whole turns (+-180 deg,
    /// modulo 56000) are always handled: consecutive samples are unwrapped to the nearest
    /// angle, which assumes less than half a turn between two samples.
    std::int64_t count_modulus = 0;
    /// Polynomial degree of the local fit: 1 (constant speed) or 2 (constant acceleration).
    int degree = 1;
    /// Samples used per fit: the ones nearest in time to the asked instant.
    std::size_t fit_samples = 12;
    /// Samples kept, newest last. Sets how far into the past a ray can be answered.
    std::size_t history_samples = 512;
    /// A gap between samples longer than this restarts the model (the unwrap would be a guess).
    std::int64_t max_gap_ns = 1'000'000'000;
    /// How far before the oldest or after the newest sample an answer is still given.
    std::int64_t max_extrapolation_ns = 250'000'000;
    /// Standard deviation of one reading from the count quantisation, in counts (1/sqrt(12)).
    double count_sigma = 0.28867513459481287;
};

/// An answer of the model.
struct PanEstimate {
    double angle_rad = 0.0;      ///< wrapped to (-pi, pi]
    double unwrapped_rad = 0.0;  ///< continuous across wraps since the model (re)started
    double sigma_rad = 0.0;      ///< 1-sigma uncertainty of angle_rad
    double rate_rad_per_s = 0.0; ///< signed angular speed at that instant
    /// 1-sigma uncertainty of rate_rad_per_s, from the same fit (the stamps' common offset
    /// moves the angle, not the speed, so it is not in here).
    double rate_sigma_rad_per_s = 0.0;
    /// > 0: that far past the newest sample; < 0: before the oldest; 0 inside the history.
    std::int64_t extrapolation_ns = 0;
    std::size_t samples_used = 0;
    int degree = 0;              ///< degree actually fitted (lower with few samples)
};

/// Local weighted least-squares polynomial over unwrapped samples.
///
/// Uncertainty: each sample's variance is the quantisation variance plus (rate * stamp sigma)^2,
/// stamp sigma = halfwidth/sqrt(3) (uniform). The fit's parameter covariance, scaled up by the
/// reduced chi-square when the residuals are larger than that, gives the variance of the curve
/// at t (it grows with the distance from the samples, so extrapolation widens it). The stamp
/// error is mostly systematic (the same link latency on every poll) and does not average out over
/// the window, so (rate * mean stamp sigma)^2 is added on top.
class PanModel {
public:
    explicit PanModel(PanModelOptions options = {});

    enum class AddResult : std::uint8_t {
        added,
        restarted,  ///< the gap since the previous sample exceeded max_gap_ns: history cleared
        rejected,   ///< not newer than the previous sample
    };
    AddResult add(const PanSample& sample);

    /// The angle at host time `host_ns`; nullopt with fewer than two samples, or when `host_ns`
    /// is more than max_extrapolation_ns outside the history.
    [[nodiscard]] std::optional<PanEstimate> at(std::int64_t host_ns) const;

    void clear() noexcept;
    [[nodiscard]] std::size_t size() const noexcept { return history_.size(); }
    [[nodiscard]] const PanModelOptions& options() const noexcept { return options_; }
    /// Newest and oldest sample time; 0 when empty.
    [[nodiscard]] std::int64_t newest_ns() const noexcept { return history_.empty() ? 0 : history_.back().host_ns; }
    [[nodiscard]] std::int64_t oldest_ns() const noexcept { return history_.empty() ? 0 : history_.front().host_ns; }

private:
    struct Point {
        std::int64_t host_ns;
        double unwrapped_rad;
        double stamp_sigma_s;
    };
    PanModelOptions options_;
    std::deque<Point> history_;
    std::int64_t last_counts_ = 0;
};

/// Wraps an angle to (-pi, pi].
[[nodiscard]] double wrap_pi(double rad) noexcept;

}  // namespace r2d::ptu_d48e
