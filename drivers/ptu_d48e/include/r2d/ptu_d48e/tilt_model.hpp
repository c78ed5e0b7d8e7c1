// The tilt model tau(t): the tilt angle at a host instant, from the unit's host-stamped TP readings
// and the tilt moves the driver commanded. A tilt at rest is known at any instant until the next
// move; while it moves, the readings are interpolated (and extrapolated a little past the newest,
// clamped to the move's target), and an instant too far from any reading has no answer.
// Pure computation: no I/O, no clock, no locking (the driver serialises access).
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>

namespace r2d::ptu_d48e {

struct TiltModelOptions {
    /// Angle of one count (from TR); 0 until the unit said it (every answer is nullopt).
    double rad_per_count = 0.0;
    /// Readings of a moving tilt further apart than this are not interpolated (a trapezoidal move
    /// is far from linear over that long), and an instant this far past the newest has no answer.
    std::int64_t max_gap_ns = 150'000'000;
    /// Readings kept, newest last.
    std::size_t history_samples = 256;
};

/// An answer of the model.
struct TiltEstimate {
    double angle_rad = 0.0;
    /// 1-sigma uncertainty: the count quantisation, and while moving the distance to the
    /// readings times the speed between them.
    double sigma_rad = 0.0;
    /// At rest at that instant: no move in progress (the readings around it are equal and no
    /// move was commanded between them).
    bool still = false;
};

class TiltModel {
public:
    explicit TiltModel(TiltModelOptions options = {});

    void set_rad_per_count(double rad_per_count) noexcept { options_.rad_per_count = rad_per_count; }

    /// A TP reading: the unit read `counts` at host_ns +- halfwidth_ns. Readings not newer than
    /// the newest are ignored.
    void add(std::int64_t host_ns, std::int64_t counts, std::int64_t halfwidth_ns = 0);
    /// A move to `target_counts` was sent at host_ns (nullopt: unknown, e.g. a reset, a halt, a
    /// relative move). The tilt may move from that instant until a reading shows the target, or,
    /// with no known target, until two readings in a row agree.
    void commanded(std::int64_t host_ns, std::optional<std::int64_t> target_counts);
    /// A halt sent at host_ns: a move in progress stops short of its target (where, the readings
    /// will say); a tilt at rest stays where it is.
    void halted(std::int64_t host_ns);
    /// The unit said at host_ns that the motion has ended (its A or reset reply): at rest from
    /// then on, at the target if it is known, else at the next reading.
    void ended(std::int64_t host_ns);
    /// Forgets everything (a new connection, an axis that lost its position).
    void reset() noexcept;

    /// The tilt at `host_ns`; nullopt when unknown.
    [[nodiscard]] std::optional<TiltEstimate> at(std::int64_t host_ns) const;
    /// A commanded move has not been seen to end: the driver keeps reading TP.
    [[nodiscard]] bool moving() const noexcept { return pending_; }

private:
    struct Sample {
        std::int64_t host_ns;
        std::int64_t counts;
        std::int64_t halfwidth_ns;
        /// At rest from this sample on, until the next sample or move.
        bool rest;
    };
    void push(Sample s);
    [[nodiscard]] std::optional<TiltEstimate> between(const Sample& a, const Sample& b, std::int64_t host_ns) const;
    [[nodiscard]] std::optional<TiltEstimate> after(const Sample& last, std::int64_t host_ns) const;
    [[nodiscard]] TiltEstimate rest_at(std::int64_t counts) const;

    TiltModelOptions options_;
    std::deque<Sample> samples_;
    bool pending_ = false;                 ///< a move whose end has not been seen
    bool rest_from_next_ = false;          ///< ended with no known target: the next reading rests
    std::optional<std::int64_t> target_;   ///< its target (nullopt: unknown, e.g. a reset)
    std::int64_t move_ns_ = 0;             ///< when it was sent
};

}  // namespace r2d::ptu_d48e
