// The simulated UTM-30LX: a deterministic SCIP 2.0 state machine with no I/O and no clock.
//
// Simulated time (nanoseconds, any origin) is an input: feed requests with receive(bytes, now),
// drain output with poll(now), and arm a timer for next_event_ns(). Each output chunk is one
// whole reply block, to be written in one write(). The same config, seed, requests and times
// give the same bytes, however often poll() is called: internal events (scan starts, block
// emissions, re-plug) are processed in time order up to `now` before anything else happens.
#pragma once

#include "r2d/calib/scan_geometry.hpp"
#include "r2d/scip/commands.hpp"
#include "r2d/sim/scene.hpp"

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace r2d::sim {

/// What VV, PP and II report (the capture's unit, firmware P.1.05, by default).
struct Identity {
    std::string vendor = "Hokuyo Automatic Co.,Ltd.";
    std::string product = "SOKUIKI Sensor TOP-URG UTM-30LX";
    std::string firmware = "P.1.05(17/Apr./2009)";
    std::string protocol = "SCIP 2.0";
    std::string serial = "00903971";
    std::string model = "UTM-30LX(Hokuyo Automatic Co.,Ltd.)";
    calib::PpValues pp;  ///< DMIN, DMAX, ARES, AMIN, AMAX, AFRT, SCAN
    std::string ii_scsp = "Initial(2400[rpm])<-Default setting by user";
    std::string ii_mesm = "CLASSIC";
    std::string ii_sbps = "USB Full Speed";
    std::string ii_stat = "Sensor works well.";
    std::string ii_trouble_stat = "Trouble!! Error No. =[00->33]";
};

/// Which instant of the scan its timestamp marks (reference §6.2).
enum class TimestampReference : std::uint8_t {
    step0,  ///< the firing time of step 0 (spec p.12)
    rear,   ///< the sensor's rear, -180 deg: 3.125 ms before step 0 (urg_node's reading)
};

/// When a reply goes out (sim/README.md gives the evidence for each).
enum class ReplyTiming : std::uint8_t {
    immediate,  ///< reply_delay_ms +- reply_jitter_ms after the request (urg_sim's UTM model)
    scan_grid,  ///< at the first scan-period boundary (step 0 of a scan) at least reply_delay_ms
                ///< after the request, one reply per boundary, as the real unit answers; the
                ///< reply's state (TM1 and II TIME values) is read at that instant
};

/// Which clock paces the motor, and so the scan grid (sim/README.md: neither is documented).
enum class ScanClock : std::uint8_t {
    true_time,  ///< scan_period_ms of true time, from power-up + boot delay
    timer,      ///< scan_period_ms of timer time (the timer's crystal drives the motor), step 0
                ///< at scan_timer_phase_ms within a timer millisecond, so stamps step evenly
};

struct Timing {
    double scan_period_ms = 25.0;     ///< one scan per period; 25.05 is more realistic
    double clock_gain = 1.00005;      ///< sensor timer ms per true ms
    ScanClock scan_clock = ScanClock::true_time;
    /// timer only: the fraction of the timer's millisecond at which step 0 fires, 0 <= phase < 1.
    double scan_timer_phase_ms = 0.5;
    ReplyTiming reply_timing = ReplyTiming::immediate;
    /// immediate: mean delay between a request and its reply; scan_grid: the least time before
    /// the boundary that answers it (0 answers a request arriving on a boundary at once).
    double reply_delay_ms = 0.5;
    double reply_jitter_ms = 0.4;     ///< immediate only: uniform +- around the mean
    double boot_delay_ms = 0.0;       ///< requests before power-up + this are ignored
    std::uint32_t timer_start_ms = 0; ///< timer value at power-up (near 2^24 to test the wrap)
    TimestampReference timestamp_reference = TimestampReference::step0;
    /// δt: the stamp is taken this much after the instant it names (calibration.md §2.2: the
    /// true firing of step 0 is stamp − δt). Negative values stamp early.
    double stamp_latency_ms = 0.0;
};

/// The scan period in true milliseconds: on the timer's crystal, scan_period_ms of timer time.
[[nodiscard]] inline double true_scan_period_ms(const Timing& t) noexcept {
    return t.scan_clock == ScanClock::timer ? t.scan_period_ms / t.clock_gain : t.scan_period_ms;
}

/// Behaviours where the real sensor is unsure (reference §10.1).
struct ProtocolOptions {
    scip::Status scip20_status = scip::Status::of('0', '0');      ///< SCIP2.0 when already in 2.0
    scip::Status tm_mode_status = scip::Status::of('0', 'E');     ///< other commands in TM adjust mode
    bool tm1_answers_outside_adjust = false;  ///< false: TM1 outside adjust mode gets 04 (spec)
    bool two_char_supported = true;           ///< GS/MS accepted (values above 4095 saturate)
    bool ge_supported = true;                 ///< GE accepted
    scip::Status unsupported_status = scip::Status::of('0', 'E');  ///< refused GS/MS/GE/RT/DB
    scip::Status hs_status = scip::Status::of('0', '0');           ///< reply to HS0/HS1
    scip::Status ss_already_set_status = scip::Status::of('0', '0');  ///< SS at the current rate
    std::uint32_t initial_bit_rate = 115200;
    bool rt_supported = false;
    bool db_supported = false;
    scip::Status repeated_command_status = scip::Status::of('0', 'B');  ///< same scan command again
    bool cluster_floor = false;      ///< false: ceil((end-start+1)/cluster) values; true: floor
    bool scsp_checksum_truncated = false;  ///< true: SCSP checksum over the text before "<-" ('K')
    bool ii_time_scip4 = false;            ///< true: II TIME as 4 SCIP characters, not 6 hex digits
};

/// The kinds of line whose checksum a fault can alter.
enum class LineKind : std::uint8_t {
    data,       ///< one data line of a scan block (the `corrupt` fault)
    status,     ///< the status line of any reply or scan block
    timestamp,  ///< the timestamp line of a scan data block or a TM1 reply
    info,       ///< one KEY:value line of a VV, PP or II reply
};

/// The timed faults a start-up schedule can trigger.
enum class TimedFault : std::uint8_t { stall, unplug, hwfault, freeze };

/// One entry of the start-up fault schedule: `kind` for `duration_ms`, `at_ms` after power-up
/// (the device's construction, not a later re-plug).
struct ScheduledFault {
    std::int64_t at_ms = 0;
    TimedFault kind = TimedFault::stall;
    std::int64_t duration_ms = 0;
    int code = 0;  ///< hwfault only: status 21..97
};

/// Old USB firmware glitched in intensity mode when a cluster spanned too wide an angle
/// (reference §5.3). hokuyo_node's rule: the scan's span (end - start steps) must not exceed
/// cluster x max_span_per_cluster_deg (cluster 0 counts as 1). When enabled, ME/GE requests
/// breaking it are refused with `status`.
struct IntensityQuirk {
    bool enabled = false;
    double max_span_per_cluster_deg = 95.0;  ///< 190 for firmware 1.16.01(16/Nov./2009)
    scip::Status status = scip::Status::of('0', 'A');  ///< "unable to create the data"
};

/// Faults active from power-up.
struct InitialFaults {
    double corrupt_rate = 0.0;            ///< data lines (LineKind::data)
    double drop_rate = 0.0;
    bool trouble = false;
    double corrupt_status_rate = 0.0;     ///< fraction of blocks with the status checksum altered
    double corrupt_timestamp_rate = 0.0;  ///< fraction of timestamped blocks, timestamp checksum
    double corrupt_info_rate = 0.0;       ///< fraction of VV/PP/II replies, one info line
    double truncate_rate = 0.0;           ///< fraction of scan blocks cut inside a data line
    double missing_empty_line_rate = 0.0; ///< fraction of scan blocks ending "\n", not "\n\n"
    IntensityQuirk intensity_quirk;
    std::vector<ScheduledFault> schedule;  ///< applied in at_ms order (file order on ties)
};

struct DeviceConfig {
    Identity identity;
    Timing timing;
    ProtocolOptions protocol;
    RangeModel range;  ///< dmin_mm/dmax_mm are overwritten from identity.pp
    InitialFaults faults;
    std::uint64_t seed = 1;
};

/// Exact fault and traffic counts since construction.
struct Counters {
    std::uint64_t scans_sent = 0;            ///< data blocks (99, or 00 for GD/GS/GE) emitted
    std::uint64_t scans_corrupted = 0;       ///< of those, with one data-line checksum altered
    std::uint64_t scans_damaged_by_drop = 0; ///< of those, with at least one byte dropped
    std::uint64_t bytes_dropped = 0;
    std::uint64_t garbage_bytes = 0;         ///< including each burst's closing LF
    std::uint64_t garbage_bursts = 0;
    std::uint64_t scans_stalled = 0;         ///< scans due during a stall, never emitted
    std::uint64_t unplugs = 0;
    std::uint64_t hw_fault_blocks = 0;       ///< blocks with status 21-98 and no data
    std::uint64_t requests = 0;              ///< request lines answered
    std::uint64_t requests_ignored = 0;      ///< while booting, stalled or unplugged
    std::uint64_t input_lines_discarded = 0; ///< longer than kMaxRequestBytes
    std::uint64_t status_lines_corrupted = 0;    ///< blocks (replies and scans) with a bad status checksum
    std::uint64_t timestamp_lines_corrupted = 0; ///< blocks with a bad timestamp checksum
    std::uint64_t info_lines_corrupted = 0;      ///< VV/PP/II replies with one bad info line
    std::uint64_t scans_truncated = 0;           ///< scan blocks cut inside a data line
    std::uint64_t bytes_truncated = 0;           ///< bytes of those blocks never sent
    std::uint64_t scans_missing_empty_line = 0;  ///< scan blocks sent without their final LF
    std::uint64_t intensity_requests_refused = 0;///< ME/GE refused by the intensity quirk
    std::uint64_t scheduled_faults_applied = 0;  ///< start-up schedule entries carried out
};

/// A scan block as emitted, for the ground-truth file and tests.
struct ScanRecord {
    std::uint64_t seq = 0;            ///< 0, 1, ... over all data blocks
    std::uint32_t timestamp_ms = 0;   ///< the 24-bit stamp sent
    scip::Command command = scip::Command::md;
    int start_step = 0;
    int end_step = 0;
    int cluster = 1;
    std::vector<std::uint32_t> ranges_mm;    ///< as encoded (before any fault on the bytes)
    std::vector<std::uint32_t> intensities;  ///< ME/GE only
    std::vector<std::optional<double>> truth_range_m;  ///< noiseless, per cluster
    std::int64_t step0_ns = 0;        ///< firing time of step 0
    bool corrupted = false;           ///< one data-line checksum altered
    bool damaged_by_drop = false;
    bool status_corrupted = false;    ///< the status-line checksum altered
    bool timestamp_corrupted = false; ///< the timestamp-line checksum altered
    bool truncated = false;           ///< cut inside a data line, the rest not sent
    bool missing_empty_line = false;  ///< the block's final LF not sent
};

enum class ChunkKind : std::uint8_t {
    reply,    ///< a reply block (including MD/MS/ME acknowledgements)
    scan,     ///< a scan data block (or a hardware-fault status block of a stream)
    garbage,  ///< an injected garbage burst
    unplug,   ///< no bytes: the device was unplugged; drop the connection / close the pty
    replug,   ///< no bytes: the device is back (powered up again)
};

struct OutputChunk {
    ChunkKind kind = ChunkKind::reply;
    std::int64_t emit_ns = 0;
    std::string bytes;                ///< write in ONE write()
    std::optional<ScanRecord> scan;   ///< data blocks only
};

class Utm30lxDevice {
public:
    /// Longest request line kept (a tagged MD is 32 bytes); longer ones are discarded.
    static constexpr std::size_t kMaxRequestBytes = 256;

    /// Powers up at `power_up_ns`. `poses` gives the sensor pose at each beam's firing time.
    /// Throws std::invalid_argument when identity.pp is not a valid geometry.
    Utm30lxDevice(DeviceConfig config, Scene scene, std::shared_ptr<PoseSource> poses,
                  std::int64_t power_up_ns = 0);

    /// Bytes from the host at `now_ns` (non-decreasing across calls).
    void receive(std::string_view bytes, std::int64_t now_ns);
    /// Output due at or before `now_ns`, in order.
    [[nodiscard]] std::vector<OutputChunk> poll(std::int64_t now_ns);
    /// When poll() next has something to do; nullopt when idle.
    [[nodiscard]] std::optional<std::int64_t> next_event_ns() const;
    /// The host went away (TCP disconnect): stream stopped, laser off, queued output dropped.
    void disconnect(std::int64_t now_ns);

    // Fault injection, switchable at any time.
    void set_corrupt_rate(double fraction_of_scans);
    void set_drop_rate(double fraction_of_bytes);
    void inject_garbage(std::size_t bytes, std::int64_t now_ns);
    void stall(std::int64_t duration_ms, std::int64_t now_ns);
    void unplug(std::int64_t duration_ms, std::int64_t now_ns);
    /// Stream blocks carry `code` (21-97) and no data for `duration_ms`, then one 98 block.
    void hw_fault(int code, std::int64_t duration_ms, std::int64_t now_ns);
    void freeze_timestamp(std::int64_t duration_ms, std::int64_t now_ns);
    void set_trouble(bool on);
    /// Fraction 0..1 of eligible blocks with one checksum of `kind` altered (data is the same
    /// rate as set_corrupt_rate).
    void set_line_corrupt_rate(LineKind kind, double fraction_of_blocks);
    /// Fraction 0..1 of scan data blocks cut inside a data line, the rest of the block unsent.
    void set_truncate_rate(double fraction_of_scans);
    /// Fraction 0..1 of scan data blocks (not truncated) sent without their final LF.
    void set_missing_empty_line_rate(double fraction_of_scans);
    /// Switches the intensity-mode quirk (its limit and status stay as configured).
    void set_intensity_quirk(bool on);
    /// All faults off (a pending re-plug still happens).
    void clear_faults(std::int64_t now_ns);

    [[nodiscard]] const Counters& counters() const noexcept { return counters_; }
    [[nodiscard]] bool laser_on() const noexcept { return laser_on_; }
    [[nodiscard]] bool streaming() const noexcept { return stream_.active; }
    [[nodiscard]] bool plugged() const noexcept { return !unplugged_; }
    [[nodiscard]] bool in_adjust_mode() const noexcept { return tm_mode_; }
    /// The 24-bit sensor timer at `t_ns` (ms, wraps at 2^24).
    [[nodiscard]] std::uint32_t timer_ms(std::int64_t t_ns) const;
    /// Firing time of step 0 of scan k since power-up, on the grid of `[timing] scan_clock`.
    [[nodiscard]] std::int64_t scan_start_ns(std::int64_t k) const;
    [[nodiscard]] const calib::ScanGeometry& geometry() const noexcept { return geometry_; }
    [[nodiscard]] const DeviceConfig& config() const noexcept { return config_; }
    [[nodiscard]] double corrupt_rate() const noexcept { return corrupt_rate_; }
    [[nodiscard]] double drop_rate() const noexcept { return drop_rate_; }
    [[nodiscard]] double line_corrupt_rate(LineKind kind) const noexcept;
    [[nodiscard]] double truncate_rate() const noexcept { return truncate_rate_; }
    [[nodiscard]] double missing_empty_line_rate() const noexcept { return missing_empty_line_rate_; }
    [[nodiscard]] bool intensity_quirk() const noexcept { return intensity_quirk_; }

private:
    /// Which lines besides echo and status a block carries, for the line checksum faults.
    enum class Shape : std::uint8_t { plain, timestamped, info };
    struct Stream {
        bool active = false;
        scip::Command command = scip::Command::md;
        std::string echo;
        int start = 0, end = 0, cluster = 1, interval = 0, count = 0;
        int consumed = 0;  ///< scans taken so far (sent, stalled or faulted)
        std::int64_t next_k = 0;
    };
    struct PendingScan {
        scip::Command command = scip::Command::md;
        std::string echo;  ///< block echo (remaining count already in place)
        int start = 0, end = 0, cluster = 1;
        std::int64_t step0_ns = 0, emit_ns = 0;
        bool single = false;     ///< GD/GS/GE: status 00
        bool last_of_stream = false;
    };

    void power_up(std::int64_t t_ns);
    void advance(std::int64_t now_ns);
    [[nodiscard]] std::int64_t next_internal_event_ns() const;
    void start_stream_scan(std::int64_t t_ns);
    void emit_scan(const PendingScan& p);
    /// One beam per step of `p`, each from the pose at its own firing time.
    [[nodiscard]] std::vector<Measurement> cast_beams(const PendingScan& p);
    /// The record of `p`'s scan: each cluster's value from `beams`, the timestamp.
    [[nodiscard]] ScanRecord scan_record(const PendingScan& p, const std::vector<Measurement>& beams);
    /// The configured scan faults applied to `bytes` (its data lines in [data_begin, data_end)).
    void damage_scan(std::string& bytes, std::size_t data_begin, std::size_t data_end, ScanRecord& rec);
    void drop_bytes(std::string& bytes, ScanRecord& rec);
    void handle_line(std::string_view line, std::int64_t now_ns);
    void handle_scan_command(const scip::ParsedRequest& req, std::string_view line, std::int64_t now_ns);
    void handle_tm(const scip::ParsedRequest& req, std::string_view line, std::int64_t now_ns);
    void handle_bm(std::string_view line, std::int64_t now_ns);
    void handle_ss(const scip::ParsedRequest& req, std::string_view line, std::int64_t now_ns);
    void handle_db(const scip::ParsedRequest& req, std::string_view line, std::int64_t now_ns);
    void stop_stream(std::string_view line, std::int64_t now_ns);
    std::string info_reply(std::string_view line, scip::Command c, std::int64_t now_ns) const;
    void reply(std::string_view line, scip::Status status, std::int64_t now_ns,
               std::int64_t not_before_ns = 0);
    /// The emission instant of a reply to a request received at `now_ns` (in order after every
    /// reply before it, and not before `not_before_ns`); reserves it.
    std::int64_t next_reply_ns(std::int64_t now_ns, std::int64_t not_before_ns);
    /// The instant the device reads its state for a reply emitted at `emit_ns`.
    [[nodiscard]] std::int64_t handled_ns(std::int64_t now_ns, std::int64_t emit_ns) const noexcept;
    void schedule_reply_at(std::string bytes, std::int64_t emit_ns, Shape shape = Shape::plain);
    void push(OutputChunk chunk);
    /// Status, timestamp and info checksum faults on a block; returns {status, timestamp} hit.
    std::pair<bool, bool> corrupt_lines(std::string& bytes, Shape shape);
    [[nodiscard]] std::int64_t next_schedule_ns() const;
    void apply_scheduled(const ScheduledFault& f, std::int64_t t_ns);
    // The timed faults without advance(), for the schedule (called from within advance()).
    void do_stall(std::int64_t duration_ms, std::int64_t now_ns);
    void do_unplug(std::int64_t duration_ms, std::int64_t now_ns);
    void do_hw_fault(int code, std::int64_t duration_ms, std::int64_t now_ns);
    void do_freeze(std::int64_t duration_ms, std::int64_t now_ns);
    [[nodiscard]] std::int64_t first_scan_after(std::int64_t t_ns) const;
    /// Timer milliseconds (unwrapped, fractional) the crystal counts from `from_ns` to `t_ns`.
    [[nodiscard]] double timer_elapsed_ms(std::int64_t from_ns, std::int64_t t_ns) const noexcept;
    /// The first whole nanosecond at which the crystal has counted `elapsed_ms` since power-up.
    [[nodiscard]] std::int64_t crystal_instant_ns(double elapsed_ms) const;
    /// The timer clock's scan 0: the first instant at or after `ready_ns_` at the scan phase.
    [[nodiscard]] double first_phase_locked_scan_ms() const;
    [[nodiscard]] std::int64_t in_flight_emit_ns() const;
    [[nodiscard]] bool stalled_at(std::int64_t t_ns) const noexcept {
        return t_ns >= stall_from_ns_ && t_ns < stall_until_ns_;
    }
    /// Hardware-fault status for a block emitted at `t_ns`: 0 none, else 21..98.
    int hw_status_for_block(std::int64_t t_ns);
    void reset_timer(std::int64_t t_ns, std::uint32_t value_ms);

    DeviceConfig config_;
    calib::ScanGeometry geometry_;
    Scene scene_;
    std::shared_ptr<PoseSource> poses_;
    Noise noise_;
    Counters counters_;

    // Device state.
    std::int64_t ready_ns_ = 0;       ///< requests before this are ignored (booting)
    std::int64_t scan_origin_ns_ = 0; ///< step 0 of scan 0
    double scan_period_ns_ = 25e6;    ///< in true time
    /// The last power-up: the timer's crystal counts from here, whatever TM/RS do to its value.
    std::int64_t crystal_origin_ns_ = 0;
    double first_scan_timer_ms_ = 0;  ///< timer clock only: crystal ms from crystal_origin_ns_ to scan 0
    std::int64_t sweep_ns_ = 0;       ///< step 0 -> AMAX firing time (18.75 ms)
    std::int64_t timer_base_ns_ = 0;
    std::uint32_t timer_base_ms_ = 0;
    bool laser_on_ = false;
    bool tm_mode_ = false;
    std::uint32_t bit_rate_ = 115200;
    Stream stream_;
    std::vector<PendingScan> pending_;  ///< scans started (or GD scheduled), not yet emitted
    std::string input_;
    bool discarding_line_ = false;
    std::int64_t last_reply_emit_ns_ = 0;
    std::int64_t last_received_ns_ = 0;
    /// Output sorted by emit time; insertion order among equal times (multimap guarantees it).
    std::multimap<std::int64_t, OutputChunk> out_;
    std::uint64_t scan_seq_ = 0;

    // Faults.
    double corrupt_rate_ = 0.0;
    double drop_rate_ = 0.0;
    bool trouble_ = false;
    std::int64_t stall_from_ns_ = 0, stall_until_ns_ = 0;
    bool unplugged_ = false;
    std::int64_t replug_ns_ = 0;
    std::int64_t freeze_from_ns_ = 0, freeze_until_ns_ = 0;
    std::uint32_t frozen_ms_ = 0;
    int hw_code_ = 0;                  ///< active fault status, 0 when none
    std::int64_t hw_until_ns_ = 0;     ///< end of the active fault
    int hw_then_code_ = 0;             ///< status after hw_until_ns_ (0: recover with 98)
    bool hw_recovery_pending_ = false; ///< next block carries 98
    double corrupt_status_rate_ = 0.0;
    double corrupt_timestamp_rate_ = 0.0;
    double corrupt_info_rate_ = 0.0;
    double truncate_rate_ = 0.0;
    double missing_empty_line_rate_ = 0.0;
    bool intensity_quirk_ = false;
    std::vector<ScheduledFault> schedule_;  ///< sorted by at_ms
    std::size_t schedule_next_ = 0;
    std::int64_t schedule_origin_ns_ = 0;   ///< the first power-up
};

/// Text of a scip::Command for logs and the truth file ("MD").
[[nodiscard]] std::string command_name(scip::Command c);

}  // namespace r2d::sim
