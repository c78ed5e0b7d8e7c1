// The UTM-30LX driver: a thin Asio adapter that reads bytes from a Transport, feeds the SCIP
// codec, times out and reconnects. Handshake QT/VV/PP/II, a TM0/TM1/TM2 clock model, ME or MD
// streaming into a sink.
#pragma once

#include "r2d/common/result.hpp"
#include "r2d/scan/scan_geometry.hpp"
#include "r2d/scip/commands.hpp"
#include "r2d/transport/transport.hpp"
#include "r2d/utm30lx/clock_model.hpp"

#include <boost/asio/io_context.hpp>

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace r2d::utm30lx {

/// Driver settings.
struct DriverOptions {
    /// Streaming command: Command::me (distance + intensity) or Command::md (distance only).
    scip::Command scan_command = scip::Command::me;
    /// Step range; nullopt = AMIN / AMAX from PP.
    std::optional<std::uint16_t> start_step;
    std::optional<std::uint16_t> end_step;
    std::uint8_t cluster = 1;   ///< steps merged per value (1..99)
    std::uint8_t interval = 0;  ///< scans skipped between transmitted scans (0..9)

    /// TM1 round trips per clock burst against a unit that answers at once (round trips well
    /// under a scan period): a burst then lasts some 40 ms and its offset is known to a few tens
    /// of microseconds.
    int tm_round_trips = 40;
    /// TM1 round trips per burst against a unit that answers on its scan grid (round trips of
    /// about a scan period): each TM1 after the first is sent to arrive shortly before the next
    /// boundary, so that short round trips bound the offset error; each costs a scan period.
    int tm_round_trips_grid = 10;
    /// Re-estimate the clock this often while streaming (pauses the stream: QT, TM0/TM1/TM2,
    /// restart, about one scan); zero disables. Measured on the transport's host clock, so a
    /// replay re-estimates exactly where the recording did.
    std::chrono::milliseconds clock_period{60'000};
    /// The first re-estimations of a connection come sooner: a tenth of the time since its first
    /// burst, but at least this and at most clock_period. The timer's drift is then known to a
    /// few ppm within half a minute instead of not at all for the first clock_period.
    std::chrono::milliseconds clock_period_first{2'000};
    /// A scan's time is `timing_settled` once the drift's σ is at most this and the stamps' line
    /// is pinned (ScanTimeline): its host time then holds to well under a millisecond, as a
    /// timing-offset calibration needs.
    double settled_drift_sigma_ppm = 3.0;
    ClockModelOptions clock;
    /// The scan timestamp marks step 0 (spec p.12, default) or the sensor's rear, -180 deg
    /// (urg_node's reading, reference §6.2).
    bool stamp_at_rear = false;

    /// Time allowed for each handshake reply.
    std::chrono::milliseconds request_timeout{1000};
    /// While streaming: no byte for this long is a timeout (device loss).
    std::chrono::milliseconds stream_timeout{250};
    /// Reconnect backoff: first delay, doubled after each failure up to the maximum, reset to
    /// the first after `good_stream` of uninterrupted streaming.
    std::chrono::milliseconds backoff_initial{100};
    std::chrono::milliseconds backoff_max{5000};
    std::chrono::milliseconds good_stream{2000};
    /// Reconnect after a loss. When false (or when the transport is not reopenable, e.g. a
    /// finished replay) the driver stops instead.
    bool reconnect = true;
};

/// Connection state.
enum class State : std::uint8_t {
    absent,       ///< not started, or stopped by the host
    opening,      ///< transport open in progress
    identifying,  ///< handshake: QT drain, VV, PP, II, clock burst, stream start
    streaming,    ///< scans flowing (also during a clock re-estimation pause)
    backoff,      ///< waiting before the next open attempt
    stopped,      ///< gave up: the source ended and cannot reopen, or reconnect is off
};
[[nodiscard]] std::string_view to_string(State s) noexcept;

/// What VV and PP/II said about the unit.
struct Identity {
    std::string vendor, product, firmware, protocol, serial;  ///< VV
    std::string model;                                        ///< PP MODL
    std::string sensor_status;                                ///< II STAT
};

/// Counters since the driver was constructed. Every dropped block is counted exactly once.
struct Counters {
    std::uint64_t scans_ok = 0;              ///< scans delivered to the sink
    std::uint64_t dropped_checksum = 0;      ///< blocks dropped: bad checksum
    std::uint64_t dropped_malformed = 0;     ///< blocks dropped: malformed line
    std::uint64_t dropped_truncated = 0;     ///< blocks dropped: ended before their data was complete
    std::uint64_t garbage_errors = 0;        ///< unexpected echo, oversize line or endless info block: bytes that are no block
    std::uint64_t hw_fault_blocks = 0;       ///< stream blocks with status 50-97
    std::uint64_t recovery_blocks = 0;       ///< stream blocks with status 98
    std::uint64_t other_status_blocks = 0;   ///< stream blocks with any other status than 99
    std::uint64_t stuck_stamps = 0;          ///< scans dropped because their stamp repeated the previous one
    std::uint64_t missed_scans = 0;          ///< scan periods skipped between consecutive delivered scans
    std::uint64_t timeouts = 0;              ///< reply or stream timeouts
    std::uint64_t connection_losses = 0;     ///< established connections lost (timeout, EOF, EIO, ...)
    std::uint64_t open_failures = 0;         ///< transport open attempts that failed
    std::uint64_t handshake_failures = 0;    ///< opened, but the handshake did not reach streaming
    std::uint64_t reconnects = 0;            ///< times streaming resumed after a loss or failure
    std::uint64_t clock_bursts = 0;          ///< successful clock estimates
    /// Re-estimations whose round trips were too slow to trust (a loaded host, a congested
    /// link): the previous estimate was kept.
    std::uint64_t clock_bursts_rejected = 0;
    std::uint64_t info_checksum_variants = 0;///< VV/PP/II lines with a tolerated checksum variant
    std::uint64_t bytes_received = 0;
};

/// A snapshot of the driver, readable from any thread.
struct Status {
    State state = State::absent;
    std::string device;      ///< transport name
    std::string last_error;  ///< why the last connection or attempt ended
    Identity identity;
    std::optional<scan::PpValues> pp;
    Counters counters;
    bool clock_valid = false;
    std::int64_t clock_offset_ns = 0;  ///< sensor - host, latest burst
    std::int64_t clock_spread_ns = 0;  ///< max - min over the latest burst's kept round trips
    std::int64_t clock_min_rtt_ns = 0;
    std::optional<double> drift_ppm;   ///< sensor clock gain - 1, once the history is long enough
    std::optional<double> drift_sigma_ppm;  ///< the drift's standard error, once known
    /// Where in its millisecond the latest scan's step 0 fell is known to this (ms,
    /// ScanTimeline::width_ms): about 1 until the scans' phase has crossed two millisecond
    /// boundaries, a few µs after.
    double stamp_width_ms = 1.0;
    bool timing_settled = false;       ///< the latest scan's Scan::timing_settled
    std::uint64_t connection = 0;      ///< number of the current connection (1 = first)
};

/// One scan as delivered to the sink. Host times are CLOCK_MONOTONIC nanoseconds
/// (transport::monotonic_now_ns()).
struct Scan {
    std::uint64_t seq = 0;                ///< delivered-scan counter, from 0
    std::uint64_t connection = 0;         ///< Status::connection when received
    scip::Command command = scip::Command::me;
    std::uint32_t sensor_stamp_raw_ms = 0;///< the 24-bit timer as sent
    std::uint64_t sensor_stamp_ms = 0;    ///< extended across wraps (per connection)
    std::int64_t host_receive_ns = 0;     ///< when the read completing the block returned
    std::int64_t host_step0_ns = 0;       ///< host time of step 0, from the clock model
    /// host_step0_ns holds to well under a millisecond (DriverOptions::settled_drift_sigma_ppm):
    /// the timer's drift is known and the stamps' line is pinned. Until then it can be off by
    /// up to a millisecond, varying from scan to scan.
    bool timing_settled = false;
    double step_period_ns = 0;            ///< time between adjacent steps
    std::uint16_t start_step = 0;
    std::uint16_t end_step = 0;
    std::uint8_t cluster = 1;             ///< >= 1
    std::vector<std::uint32_t> ranges_mm;   ///< one per cluster: mm, or an error code 1-5 (< DMIN)
    std::vector<std::uint32_t> intensities; ///< ME only, one per cluster
    std::shared_ptr<const scan::ScanGeometry> geometry;  ///< from this connection's PP

    /// Step at the centre of value `i`'s cluster.
    [[nodiscard]] double step_of(std::size_t i) const noexcept {
        return start_step + static_cast<double>(i) * cluster + (cluster - 1) / 2.0;
    }
    /// Host time at which value `i` was measured (centre of its cluster).
    [[nodiscard]] std::int64_t ray_host_ns(std::size_t i) const noexcept {
        return host_step0_ns + static_cast<std::int64_t>(step_of(i) * step_period_ns + 0.5);
    }
    /// Beam angle of value `i` (centre of its cluster), radians, 0 straight ahead.
    [[nodiscard]] double ray_angle_rad(std::size_t i) const noexcept {
        return geometry ? geometry->angle_rad(step_of(i)) : 0.0;
    }
};

/// The driver. Construct, start(), stop() and destroy it on the io_context's thread (or while
/// the io_context is not running); status() may be called from any thread. The sink runs on the
/// io_context's thread; the Scan it receives is reused, so copy what you keep.
class Utm30lxDriver {
public:
    using ScanSink = std::function<void(const Scan&)>;
    /// Called on every state change (optional).
    using StateSink = std::function<void(State, const std::string& reason)>;

    Utm30lxDriver(boost::asio::io_context& io, std::unique_ptr<transport::Transport> transport,
                  DriverOptions options, ScanSink on_scan, StateSink on_state = {});
    ~Utm30lxDriver();
    Utm30lxDriver(const Utm30lxDriver&) = delete;
    Utm30lxDriver& operator=(const Utm30lxDriver&) = delete;

    /// Opens the transport and starts the handshake (asynchronously).
    void start();
    /// Stops streaming (sends QT when connected, best effort), closes the transport.
    void stop();
    /// Skips the reconnect wait: in State::backoff, opens the transport now (e.g. when a USB
    /// hotplug event says the device is back) and resets the backoff to its first delay. No
    /// effect in any other state. Returns true when it started an open. Use on the io thread.
    bool retry_now();
    [[nodiscard]] Status status() const;
    /// The transport (e.g. to read a ReplayTransport's stats). Use on the io thread.
    [[nodiscard]] transport::Transport& transport() noexcept;

    struct Impl;

private:
    std::shared_ptr<Impl> impl_;
};

/// Checks the options that do not depend on the sensor.
[[nodiscard]] Result<> validate(const DriverOptions& options);

}  // namespace r2d::utm30lx
