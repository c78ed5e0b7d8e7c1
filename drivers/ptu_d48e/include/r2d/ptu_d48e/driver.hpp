// The PTU-D48E driver: a thin Asio adapter over a Transport and the PTU codec (r2d_ptu). One
// command in flight, per-command timeouts, a marker query after a timeout so that a late reply is
// never taken for a later command's, retry once then reconnect with backoff, position
// polling with host stamps feeding the pan-angle model phi(t).
// Reference: shared/reference/ptu-d48e.md §2, §4, §7, §8.
#pragma once

#include "r2d/common/result.hpp"
#include "r2d/ptu/commands.hpp"
#include "r2d/ptu/decoder.hpp"
#include "r2d/ptu_d48e/pan_model.hpp"
#include "r2d/ptu_d48e/tilt_model.hpp"
#include "r2d/transport/transport.hpp"

#include <boost/asio/io_context.hpp>

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

namespace r2d::ptu_d48e {

using ptu::Axis;

/// Driver settings.
struct DriverOptions {
    /// Opening: the banner (TCP) or power-up text (serial) is drained until the link has been
    /// quiet this long...
    std::chrono::milliseconds banner_quiet{300};
    /// ...or this long has passed since the open.
    std::chrono::milliseconds banner_max{2500};

    /// Reply timeouts: queries and set commands / A (await) and moves / resets (§8.5).
    std::chrono::milliseconds query_timeout{1000};
    std::chrono::milliseconds await_timeout{40'000};
    std::chrono::milliseconds reset_timeout{20'000};
    // After a reply timeout the driver asks V (PR if V timed out) and reads up to its answer
    // before sending anything else, for query_timeout plus the command's own timeout (a unit
    // late with one reply may be late with the next): the unit answers in order, so a reply
    // before the marker's is the late answer to the command that timed out (taken as its
    // answer, its instant unknown), and none can come later to be taken for another command's.
    // No reply before the marker's: the command is sent once more. No reply to the marker, or
    // to that second sending: the connection is re-established.

    /// Position polling (PP) while ready. Zero polls back to back (as fast as the link allows).
    bool poll = true;
    std::chrono::milliseconds poll_period{20};
    /// Two polls are never sent closer together than this. Back-to-back polling on a link that
    /// answers at once (a network interface sending whole replies) would otherwise poll
    /// thousands of times a second: the model's fit_samples would then span a few milliseconds,
    /// its rate noisy with the count quantisation, and its history less than the rays' delay.
    std::chrono::milliseconds min_poll_interval{5};
    /// Reply timeout of a poll: short, so that a lost reply costs little of the model's samples.
    std::chrono::milliseconds poll_timeout{300};
    /// Also poll TP each cycle (it halves the pan sample rate on a 9600 baud link).
    bool poll_tilt = false;
    /// A poll whose round trip, less the wire times of request and reply, is longer than this is
    /// not used for the model (a stalled reply arriving late would be stamped far from its true
    /// instant).
    std::chrono::milliseconds max_sample_rtt{100};

    /// Link rate used to remove the wire time from the stamp interval: the request is on the
    /// wire (bytes*10/baud) after its write completes, the reply was on it before its read
    /// completed. A reply whose bytes arrive faster than this rate could carry them was sent
    /// whole (a network interface): none is removed from it. 0: no correction (an unpaced link).
    unsigned link_baud = 9600;
    /// Whether the request also crosses the link at link_baud before the unit can read it (a
    /// real serial line: yes; r2dsim paces only what the unit sends, so its driver sets false).
    bool request_paced = true;

    /// Configuration applied after every connect (nullopt: leave the unit's value). Speeds in
    /// positions/s, accelerations in positions/s^2.
    std::optional<std::int32_t> pan_speed, tilt_speed;
    std::optional<std::int32_t> pan_acceleration, tilt_acceleration;
    std::optional<std::int32_t> pan_base_speed, tilt_base_speed;
    /// Send PCE (continuous pan, slip ring) during the handshake.
    bool continuous_pan = true;

    /// The pan count wraps modulo this (PanModelOptions::count_modulus); 0: whole turns only.
    std::int64_t pan_count_modulus = 0;
    /// The model; rad_per_count is replaced by the unit's PR.
    PanModelOptions model;

    /// Reconnect backoff: first delay, doubled after each failure up to the maximum, reset after
    /// `good_connection` of being ready.
    std::chrono::milliseconds backoff_initial{200};
    std::chrono::milliseconds backoff_max{5000};
    std::chrono::milliseconds good_connection{3000};
    /// Reconnect after a loss; when false (or the transport cannot reopen) the driver stops.
    bool reconnect = true;
};

/// Checks the options that do not depend on the unit.
[[nodiscard]] Result<> validate(const DriverOptions& options);

/// Connection state.
enum class State : std::uint8_t {
    absent,       ///< not started, or stopped by the host
    opening,      ///< transport open in progress
    identifying,  ///< banner drain, ED/FT/CI, PR/TR, limits, configuration
    ready,        ///< accepting commands, polling
    backoff,      ///< waiting before the next open attempt
    stopped,      ///< gave up: the source cannot reopen, or reconnect is off
};
[[nodiscard]] std::string_view to_string(State s) noexcept;

/// What the unit said about itself (every number read from it, never assumed).
struct UnitInfo {
    double pan_resolution_arcsec = 0.0;   ///< PR
    double tilt_resolution_arcsec = 0.0;  ///< TR
    std::int64_t pan_min = 0, pan_max = 0, tilt_min = 0, tilt_max = 0;  ///< PN PX TN TX, counts
    std::int64_t pan_speed_max = 0, tilt_speed_max = 0;                 ///< PU TU, positions/s
    std::int64_t pan_speed_min = 0, tilt_speed_min = 0;                 ///< PL TL, positions/s
    std::string version;                                               ///< V
};

/// Counters since the driver was constructed.
struct Counters {
    std::uint64_t commands_ok = 0;          ///< commands answered `*` / `* value`
    std::uint64_t device_errors = 0;        ///< `!` replies
    std::uint64_t timeouts = 0;             ///< reply timeouts (each attempt, and the markers')
    std::uint64_t retries = 0;              ///< commands sent a second time after a timeout
    std::uint64_t resyncs = 0;              ///< timeouts after which the marker's answer came
    std::uint64_t late_replies = 0;         ///< replies that came after their command's timeout
    std::uint64_t connection_losses = 0;    ///< ready connections lost (timeout, EOF, EIO, ...)
    std::uint64_t open_failures = 0;
    std::uint64_t handshake_failures = 0;   ///< opened but never ready
    std::uint64_t reconnects = 0;           ///< times ready again after a loss or failure
    std::uint64_t pan_limit_events = 0;     ///< `!P` outside a reset
    std::uint64_t tilt_limit_events = 0;    ///< `!T` outside a reset
    std::uint64_t banner_lines = 0;
    std::uint64_t unsolicited_lines = 0;    ///< other text lines and replies nothing asked for
    std::uint64_t decode_errors = 0;        ///< garbage, oversize lines, bad or mismatched values
    std::uint64_t polls = 0;                ///< position polls answered
    std::uint64_t samples_used = 0;         ///< pan samples given to the model
    std::uint64_t samples_rejected = 0;     ///< pan samples not used (late, slow, out of order)
    std::uint64_t model_restarts = 0;       ///< gaps that restarted the model
    std::uint64_t bytes_received = 0;
};

/// Latest position readings.
struct Positions {
    std::optional<std::int64_t> pan_counts, tilt_counts;
    std::int64_t pan_host_ns = 0, tilt_host_ns = 0;  ///< their stamps
};

/// A snapshot of the driver, readable from any thread.
struct Status {
    State state = State::absent;
    std::string device;
    std::string last_error;
    UnitInfo unit;
    bool unit_valid = false;  ///< `unit` was read on the current connection
    Positions positions;
    Counters counters;
    std::uint64_t connection = 0;
    /// Last pan velocity commanded through pan_continuous(), positions/s (signed).
    std::optional<std::int32_t> pan_velocity;
};

/// Why a command failed.
enum class CommandErrorKind : std::uint8_t {
    none,
    device,        ///< the unit answered `! <text>`
    timeout,       ///< no reply, twice: the connection is being re-established
    disconnected,  ///< the connection ended while the command was in flight
    bad_reply,     ///< the reply did not parse as the command's answer
    invalid,       ///< refused before sending (bad argument, unknown resolution...)
    stopped,       ///< the driver was stopped
};
[[nodiscard]] std::string_view to_string(CommandErrorKind k) noexcept;

/// The outcome of a command.
struct CommandResult {
    CommandErrorKind error = CommandErrorKind::none;
    std::string command;  ///< the request as sent, without delimiter ("PP4000")
    std::string text;     ///< the unit's text (error message or value), or what went wrong
    ptu::DeviceErrorInfo device;  ///< typed `!` text (DeviceError::none otherwise)
    std::optional<std::int64_t> value;  ///< the numeric value of a query
    [[nodiscard]] bool ok() const noexcept { return error == CommandErrorKind::none; }
    /// "PP99999 refused by the unit: Maximum allowable Pan position is 27067".
    [[nodiscard]] std::string describe() const;
};

/// The driver. Construct, call commands, start(), stop() and destroy it on the io_context's
/// thread (or while it is not running; post() from other threads). status() and pan_at() may be
/// called from any thread. Callbacks run on the io thread and must not throw (they are caught).
class PtuDriver {
public:
    using Completion = std::function<void(const CommandResult&)>;
    using StateSink = std::function<void(State, const std::string& reason)>;
    using LimitSink = std::function<void(Axis)>;

    PtuDriver(boost::asio::io_context& io, std::unique_ptr<transport::Transport> transport,
              DriverOptions options, StateSink on_state = {}, LimitSink on_limit = {});
    ~PtuDriver();
    PtuDriver(const PtuDriver&) = delete;
    PtuDriver& operator=(const PtuDriver&) = delete;

    void start();
    /// Fails queued commands with `stopped`, closes the transport.
    void stop();
    /// Skips the reconnect wait: in State::backoff, opens the transport now (e.g. when a USB
    /// hotplug event says a USB-serial adapter arrived) and resets the backoff to its first
    /// delay. No effect in any other state. Returns true when it started an open.
    bool retry_now();
    [[nodiscard]] Status status() const;

    /// Pan angle at host time `host_ns` (CLOCK_MONOTONIC ns): nullopt before enough samples or
    /// too far outside them.
    [[nodiscard]] std::optional<PanEstimate> pan_at(std::int64_t host_ns) const;
    /// Tilt angle at host time `host_ns`, from the TP readings and the moves sent (tilt_model.hpp;
    /// the driver reads TP while a tilt move has not been seen to end): nullopt while it is not
    /// known, e.g. during a move awaited with A (the link is blocked), or before any reading.
    [[nodiscard]] std::optional<TiltEstimate> tilt_at(std::int64_t host_ns) const;

    // Commands. Each is queued and sent when the link is free and the unit ready; the
    // completion (optional) gets the outcome. Commands queued during a reconnect wait for it.

    /// Absolute position target in counts; with `await`, completes when the axis is there.
    /// While the pan axis spins (pan_continuous) the wait polls the axis position instead of
    /// sending A, which would block the link (and never end while pan turns).
    void move_to(Axis axis, std::int32_t counts, bool await, Completion done = {});
    /// The same in degrees, converted with the unit's PR/TR when sent.
    void move_to_deg(Axis axis, double degrees, bool await, Completion done = {});
    /// PS/TS speed magnitude (independent mode) and PA/TA.
    void set_speed(Axis axis, std::int32_t pos_per_s, Completion done = {});
    void set_acceleration(Axis axis, std::int32_t pos_per_s2, Completion done = {});
    /// Continuous pan in pure velocity mode: PCE, CV, PS<signed speed>. Re-applied after a
    /// reconnect. Zero stops the pan (speed 0) and stays in velocity mode.
    void pan_continuous(double deg_per_s, Completion done = {});
    /// Halts both axes (H), back to independent mode (CI); forgets the pan velocity.
    void halt(Completion done = {});
    /// Reset (R/RP/RT/RS) with reset_timeout; the reply's `!P`/`!T` pieces are part of it.
    void reset(ptu::ResetTarget target, Completion done = {});
    /// Any other command, e.g. "PP" or "RS"; its reply value (if numeric) lands in value.
    void raw(const std::string& request, std::chrono::milliseconds timeout, Completion done = {});

    /// The transport (e.g. for its stats). Use on the io thread.
    [[nodiscard]] transport::Transport& transport() noexcept;

    struct Impl;

private:
    std::shared_ptr<Impl> impl_;
};

/// Stamp of a poll: the interval in which the unit read its position, from the start of the
/// request's write (the transport's write time) and the completion of the read that ended the
/// reply, with the wire times of request and reply removed at `baud` (0: not removed). The
/// stamp is the midpoint, the halfwidth half the interval. Why the midpoint: the unit reads the position somewhere
/// between the arrival of the delimiter and the start of its reply, with no way to tell where;
/// the midpoint is unbiased for a symmetric split, and the halfwidth bounds the error.
struct PollStamp {
    std::int64_t host_ns = 0;
    std::int64_t halfwidth_ns = 0;
};
/// `request_baud` / `reply_baud`: the rates at which each direction is paced (0: not paced).
/// `reply_first_ns`: when the first byte of the response (echo or reply) arrived, if known. A
/// response whose `reply_bytes` all arrived in less than half the time `reply_baud` needs to
/// carry them was not paced at that rate (e.g. a network interface that sends each reply in one
/// segment): its wire time is not removed. Unknown: the reply is taken as paced.
[[nodiscard]] PollStamp poll_stamp(std::int64_t write_start_ns, std::int64_t reply_done_ns,
                                   std::size_t request_bytes, std::size_t reply_bytes, unsigned request_baud,
                                   unsigned reply_baud, std::optional<std::int64_t> reply_first_ns = std::nullopt) noexcept;

}  // namespace r2d::ptu_d48e
