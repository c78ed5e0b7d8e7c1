// The simulated FLIR PTU-D48E: a deterministic ASCII-protocol state machine with a motion model,
// no I/O and no clock (the same design as Utm30lxDevice).
//
// Simulated time (ns) is an input: receive(bytes, now), poll(now) -> the bytes that have finished
// crossing their link by `now`, next_event_ns() for the next byte or internal event. On the
// serial line every byte takes 10/baud s (8N1), so a reply of n bytes starting at T has its last
// byte at T + n*10/baud; the network interface sends a reply whole when it is made (unless
// configured to trickle like the line). Echo and feedback modes are kept per host link. The
// motion model is a pure function of time: pan_counts_at(t) etc. are exact
// (before encoder quantisation), valid for any t the core has advanced to or beyond with no
// command executed in between. Reference: shared/reference/ptu-d48e.md (§9 is the checklist).
#pragma once

#include "r2d/ptu/commands.hpp"

#include <cstdint>
#include <deque>
#include <optional>
#include <random>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::sim {

/// How the pan count reads under continuous pan (PCE) (§9.1; real behaviour unverified).
enum class PtuWrapMode : std::uint8_t {
    unbounded,  ///< counts without bound
    modulo,     ///< 0 .. turn-1 (turn = 56000 at 1/8 step)
    symmetric,  ///< -turn/2 .. turn/2-1
    int16,      ///< a 16-bit two's-complement counter
};

/// How the network interface sends a reply.
enum class PtuTcpReplies : std::uint8_t {
    whole,  ///< each piece of output in one write, when it is made
    paced,  ///< every byte 10/baud s after the previous, as on the serial line
};

/// When a TCP client is sent the banner.
enum class PtuBannerOn : std::uint8_t { every_connect, first_connect, never };

/// What PD<delta> adds to.
enum class PtuSpeedDelta : std::uint8_t {
    desired,  ///< the desired speed PS (D300 manual 4.4.3)
    current,  ///< the instantaneous speed (PTUFree's reading)
};

/// One axis. Counts, speeds and accelerations are in positions of `step_mode` (the resolution
/// is `eighth_arcsec` x 8, 4, 2, 1 for full, half, quarter, eighth/auto).
struct PtuAxisConfig {
    double eighth_arcsec = 23.142857;  ///< arc-seconds per position at 1/8 step
    ptu::StepMode step_mode = ptu::StepMode::eighth;
    std::int64_t min_counts = -27067;  ///< factory limits (PN/PX), enforced under LE
    std::int64_t max_counts = 27067;
    std::int64_t user_min_counts = -27067;  ///< PNU/PXU, enforced under LU
    std::int64_t user_max_counts = 27067;
    std::int64_t upper_speed = 12000;  ///< PU: the maximum speed
    std::int64_t lower_speed = 0;      ///< PL
    std::int64_t speed = 1000;         ///< PS
    std::int64_t acceleration = 2000;  ///< PA (also the deceleration)
    std::int64_t base_speed = 1000;    ///< PB: jumped to at once from rest, then ramped
    std::int64_t reset_speed = 4000;   ///< RPS/RTS: speed of the homing move of a reset
    /// A reset drives the axis to its home index this far beyond home, then back to 0.
    std::int64_t reset_seek_counts = 5600;

    /// Arc-seconds per position in `step_mode` (what PR/TR report at power-up).
    [[nodiscard]] double arcsec_per_position() const;
};

struct PtuConfig {
    PtuAxisConfig pan;
    PtuAxisConfig tilt{11.571429, ptu::StepMode::eighth, -27999, 9333, -27999, 9333,
                       12000, 0, 1000, 2000, 1000, 4000, 2800};
    double baud = 9600.0;            ///< 10 bits per byte on the serial line
    bool echo = true;                ///< factory echo (EE) of the serial link
    ptu::Feedback feedback = ptu::Feedback::verbose;  ///< factory feedback (FV) of the serial link
    bool tcp_echo = false;           ///< factory echo of the network interface
    ptu::Feedback tcp_feedback = ptu::Feedback::verbose;
    PtuTcpReplies tcp_replies = PtuTcpReplies::whole;
    PtuBannerOn banner_on = PtuBannerOn::every_connect;
    PtuSpeedDelta pd_adds_to = PtuSpeedDelta::desired;
    /// The words after the number in a verbose PA/TA reply ("" for none): digit-free by
    /// default, which every client accepts (PTUFree reads from the first to the last digit).
    std::string acceleration_units = "positions/sec/sec";
    /// The power-up text goes out this long after the pty appears (power-up or re-plug); 0: it
    /// went out while the port was being made, so no program ever receives it.
    double power_up_text_delay_ms = 0.0;
    ptu::LimitMode limits = ptu::LimitMode::factory;
    PtuWrapMode wrap = PtuWrapMode::symmetric;        ///< the pan count under PCE
    bool pce_enforces_pan_limits = false;             ///< PN/PX still apply under PCE
    bool po_from_target = false;  ///< PO adds to the target (true) or the actual position (false)
    double encoder_quantum_counts = 1.0;  ///< PP/TP report round(p / q) * q
    double latency_ms = 0.0;         ///< from a command's delimiter to its execution
    double latency_jitter_ms = 0.0;  ///< uniform +- around latency_ms
    /// Sent on every TCP connect (< 0.6 s at 9600 baud: keep it under ~500 bytes).
    std::string banner = "FLIR PAN-TILT UNIT PTU-D48E * Teledyne FLIR\r\n"
                         "Pan-Tilt Controller v3.5.2, (C)2010-2022 Teledyne FLIR\r\n"
                         "Initializing...\r\n";
    /// Sent on the pty at power-up and after a re-plug.
    std::string power_up_text = "FLIR PAN-TILT UNIT PTU-D48E\r\nInitializing...\r\n";
    std::string version = "Pan-Tilt Controller v3.5.2, (C)2010-2022 Teledyne FLIR, All Rights Reserved";
    std::string unit_status = "13.2,99,97,104";  ///< O: volts, head, pan motor, tilt motor degF
    std::string network_info = "IP: 127.0.0.1";  ///< NI
    std::uint64_t seed = 1;
};

struct PtuCounters {
    std::uint64_t commands = 0;        ///< tokens executed (including refused ones)
    std::uint64_t replies_lost = 0;    ///< responses (echo and reply) never sent
    std::uint64_t replies_late = 0;    ///< replies sent late by the late_reply fault
    std::uint64_t garbage_bytes = 0;   ///< injected bytes, closing CR LF included
    std::uint64_t stalls = 0;
    std::uint64_t unplugs = 0;
    std::uint64_t limit_events = 0;    ///< !P/!T sent on their own (real or spurious)
    std::uint64_t commands_ignored = 0;///< arrived while stalled or unplugged
    std::uint64_t input_discarded = 0; ///< oversize tokens
};

enum class PtuChunkKind : std::uint8_t {
    data,    ///< bytes to write
    unplug,  ///< no bytes: close the pty / drop the TCP client, refuse new ones
    replug,  ///< no bytes: the link is back
};

/// Which host link bytes came from or are for. A reply goes to the link its command came from;
/// the unit's own messages (limit events, garbage) go out on each link as its own chunk.
/// `both` is a command from an unnamed host (in-process tests): served with the serial link's
/// modes and timing, and its reply is for both links.
enum class PtuLink : std::uint8_t { both, serial, tcp };

struct PtuChunk {
    PtuChunkKind kind = PtuChunkKind::data;
    PtuLink link = PtuLink::both;
    std::int64_t emit_ns = 0;  ///< when the last byte of `bytes` finished on the line
    std::string bytes;
};

/// Exact state of one axis at an instant.
struct PtuAxisSample {
    double counts = 0.0;          ///< unwrapped, unquantised
    double velocity_pos_per_s = 0.0;
};

class PtuDevice {
public:
    static constexpr std::size_t kMaxTokenBytes = 64;

    explicit PtuDevice(PtuConfig config, std::int64_t power_up_ns = 0);

    /// Bytes from the host at `now_ns` (non-decreasing).
    /// Bytes from the host. A command is answered on the link it came from (`both` when the
    /// caller does not say), so a TCP client's replies never reach a pty reader and back.
    void receive(std::string_view bytes, std::int64_t now_ns, PtuLink from = PtuLink::both);
    /// Output that has crossed the line by `now_ns`, in order.
    [[nodiscard]] std::vector<PtuChunk> poll(std::int64_t now_ns);
    [[nodiscard]] std::optional<std::int64_t> next_event_ns() const;
    /// A TCP client connected: the banner goes out.
    void connect(std::int64_t now_ns);
    /// The pty appeared (power-up or re-plug): the power-up text goes out.
    void serial_attached(std::int64_t now_ns);
    /// The TCP client went away: its pending input and unsent output are dropped; motion
    /// continues, and the serial link is untouched.
    void disconnect(std::int64_t now_ns);

    // Faults.
    void set_lost_reply_rate(double fraction);
    /// The next `count` replies go out `delay_ms` late (the echo does not). The unit answers in
    /// order, so the commands behind a late reply are answered after it: a host that has given
    /// up on a command meets its reply later, where the next command's belongs.
    void delay_replies(std::uint32_t count, std::int64_t delay_ms);
    void inject_garbage(std::size_t bytes, std::int64_t now_ns);
    void stall(std::int64_t duration_ms, std::int64_t now_ns);
    void unplug(std::int64_t duration_ms, std::int64_t now_ns);
    void limit_event(ptu::Axis axis, std::int64_t now_ns);
    void clear_faults(std::int64_t now_ns);

    /// Executes everything due by `now_ns` (commands, limit stops, a re-plug) without draining
    /// output: poll() still returns it. A pose source calls this before sampling the motion at a
    /// ray's instant, so a command due before that instant has taken effect.
    void advance_to(std::int64_t now_ns) { advance(now_ns); }

    // The motion model, exact, in counts of the axis's current step mode.
    [[nodiscard]] PtuAxisSample sample(ptu::Axis axis, std::int64_t t_ns) const;
    [[nodiscard]] double pan_counts_at(std::int64_t t_ns) const { return sample(ptu::Axis::pan, t_ns).counts; }
    [[nodiscard]] double tilt_counts_at(std::int64_t t_ns) const { return sample(ptu::Axis::tilt, t_ns).counts; }
    [[nodiscard]] double pan_rad_at(std::int64_t t_ns) const;
    [[nodiscard]] double tilt_rad_at(std::int64_t t_ns) const;
    /// Arc-seconds per position now.
    [[nodiscard]] double resolution_arcsec(ptu::Axis axis) const;
    /// What PP/TP would report at `t_ns` (quantised, wrapped).
    [[nodiscard]] std::int64_t reported_position(ptu::Axis axis, std::int64_t t_ns) const;

    [[nodiscard]] const PtuCounters& counters() const noexcept { return counters_; }
    [[nodiscard]] const PtuConfig& config() const noexcept { return config_; }
    [[nodiscard]] bool plugged() const noexcept { return !unplugged_; }
    /// The echo and feedback modes of a link (`both` reads the serial link's).
    [[nodiscard]] bool echo_on(PtuLink link = PtuLink::serial) const noexcept { return modes(link).echo; }
    [[nodiscard]] ptu::Feedback feedback(PtuLink link = PtuLink::serial) const noexcept { return modes(link).feedback; }
    [[nodiscard]] bool continuous_pan() const noexcept { return continuous_; }
    [[nodiscard]] ptu::ControlMode control_mode() const noexcept { return control_; }
    [[nodiscard]] double lost_reply_rate() const noexcept { return lost_rate_; }
    [[nodiscard]] std::uint32_t late_replies_pending() const noexcept { return late_left_; }

    /// One phase of a motion: from `t_s` (s after the motion's start) the axis is at `p`,
    /// moving at `v` with constant acceleration `a`. The last phase has a == 0 and lasts forever.
    struct Phase {
        double t_s = 0.0, p = 0.0, v = 0.0, a = 0.0;
    };
    struct Motion {
        std::int64_t t0_ns = 0;
        std::vector<Phase> phases{Phase{}};
        [[nodiscard]] PtuAxisSample at(std::int64_t t_ns) const;
        /// End of the last accelerated phase (t0 when still); nullopt if it keeps moving.
        [[nodiscard]] std::optional<std::int64_t> end_ns() const;
    };
    /// A trapezoidal move from (p0, v0) to `target` at cruise speed `speed`, acceleration
    /// `accel`, base speed `base` (jumped to from below, and from which the axis stops).
    [[nodiscard]] static Motion plan_move(std::int64_t t0_ns, double p0, double v0, double target,
                                          double speed, double accel, double base);
    /// A ramp at `accel` from v0 to the signed velocity `velocity`, held afterwards.
    [[nodiscard]] static Motion plan_velocity(std::int64_t t0_ns, double p0, double v0, double velocity,
                                              double accel);

private:
    friend struct PtuCommands;  // the command table (ptu_device.cpp)

    struct AxisState {
        PtuAxisConfig cfg;
        std::deque<Motion> history;  ///< motions by start time; back() is the current one
        std::deque<double> arcsec;   ///< arc-seconds per count of each history entry
        double target = 0.0;            ///< the position target (PO query), unwrapped counts
        std::int64_t velocity_cmd = 0;  ///< signed PS in CV mode
        std::optional<double> slaved_target;  ///< S mode: held until A or I
        std::optional<std::int64_t> limit_hit_ns;  ///< when the motion crosses a limit
        std::int64_t limit_hit_bound = 0;
        char hold_power = 'R', move_power = 'R';
    };
    struct LinkModes {
        bool echo = true;
        ptu::Feedback feedback = ptu::Feedback::verbose;
    };
    /// Input being tokenised on one link.
    struct LinkInput {
        std::string text;
        bool discarding = false;
    };
    struct TxByte {
        char c;
        std::int64_t done_ns;
        PtuLink link;
    };
    /// The bytes waiting to cross one link, in order; the serial lane also carries `both`.
    struct TxLane {
        std::deque<TxByte> bytes;
        double free_ns = 0.0;  ///< when the last queued byte finishes
        double byte_ns = 0.0;  ///< 0: a piece of output goes out whole
    };
    struct Token {
        std::string text;  ///< as received, without delimiter
        char delimiter = ' ';
        std::int64_t exec_ns = 0;
        PtuLink link = PtuLink::both;  ///< where the command came from, and its reply goes
    };

    void advance(std::int64_t now_ns);
    void execute(const Token& t, std::int64_t now_ns);
    /// The response text (without echo / leading LF); empty optional = no response.
    std::string respond(const Token& t, std::int64_t now_ns, std::int64_t& busy_until_ns);
    std::string respond_extra(std::string_view upper, std::int64_t now_ns);
    /// Queues `bytes` for `link`; `both` from the unit itself goes out on each link.
    void send(std::string_view bytes, std::int64_t now_ns, PtuLink link);
    void send_unsolicited(std::string_view bytes, std::int64_t now_ns);
    TxLane& lane(PtuLink link) { return link == PtuLink::tcp ? tx_tcp_ : tx_serial_; }
    LinkModes& modes(PtuLink link) { return link == PtuLink::tcp ? tcp_modes_ : serial_modes_; }
    const LinkModes& modes(PtuLink link) const { return link == PtuLink::tcp ? tcp_modes_ : serial_modes_; }
    LinkInput& input(PtuLink link) { return link == PtuLink::tcp ? tcp_input_ : serial_input_; }
    void retime_after_stall(TxLane& lane, std::int64_t now_ns);
    /// PP/TP with an argument: checks and starts the move; returns an error text or "".
    std::string set_position(ptu::Axis a, std::int64_t counts, std::int64_t now_ns);
    /// B<p>,<t>,<ps>,<ts> and its query.
    std::string respond_b(std::string_view upper, std::int64_t now_ns, ptu::Feedback fb);
    /// The homing move of one axis: to its index and back to 0, starting at `start_ns`.
    std::int64_t home(ptu::Axis a, std::int64_t now_ns, std::int64_t start_ns);
    AxisState& axis(ptu::Axis a) { return a == ptu::Axis::pan ? pan_ : tilt_; }
    const AxisState& axis(ptu::Axis a) const { return a == ptu::Axis::pan ? pan_ : tilt_; }
    [[nodiscard]] bool limits_apply(ptu::Axis a) const;
    [[nodiscard]] std::int64_t min_bound(ptu::Axis a) const;
    [[nodiscard]] std::int64_t max_bound(ptu::Axis a) const;
    [[nodiscard]] double turn_counts() const;
    [[nodiscard]] std::int64_t wrap(double counts) const;
    /// Checks and starts a position move; returns an error text or "".
    std::string move_to(ptu::Axis a, double target, std::int64_t now_ns);
    void replan(ptu::Axis a, std::int64_t now_ns);
    void halt(ptu::Axis a, std::int64_t now_ns);
    void set_motion(ptu::Axis a, Motion m);
    void set_step_mode(ptu::Axis a, ptu::StepMode mode, std::int64_t now_ns);
    std::string set_speed(ptu::Axis a, std::int64_t value, std::int64_t now_ns);
    [[nodiscard]] std::int64_t motion_end_ns(std::int64_t now_ns) const;
    std::int64_t reset(ptu::ResetTarget target, std::int64_t now_ns);
    double uniform01();

    PtuConfig config_;
    PtuCounters counters_;
    std::mt19937_64 rng_;
    double byte_ns_ = 0.0;

    AxisState pan_, tilt_;
    LinkModes serial_modes_, tcp_modes_;
    ptu::LimitMode limits_ = ptu::LimitMode::factory;
    ptu::ControlMode control_ = ptu::ControlMode::independent;
    bool continuous_ = false;
    bool slaved_ = false;

    LinkInput serial_input_, tcp_input_;
    std::deque<Token> pending_;       ///< parsed, not yet executed (exec_ns non-decreasing)
    std::int64_t busy_until_ns_ = 0;  ///< A / reset in progress: later commands wait
    TxLane tx_serial_, tx_tcp_;
    bool banner_sent_ = false;

    double lost_rate_ = 0.0;
    std::uint32_t late_left_ = 0;     ///< replies still to delay
    std::int64_t late_delay_ns_ = 0;
    std::int64_t stall_until_ns_ = 0;
    bool unplugged_ = false;
    std::int64_t replug_ns_ = 0;
    std::vector<PtuChunk> events_out_;  ///< unplug/replug markers due, in order
    std::int64_t last_now_ns_ = 0;
};

/// Names for configs and docs ("whole", "every_connect", "desired").
[[nodiscard]] std::string_view to_string(PtuTcpReplies m) noexcept;
[[nodiscard]] std::string_view to_string(PtuBannerOn m) noexcept;
[[nodiscard]] std::string_view to_string(PtuSpeedDelta m) noexcept;

/// Name of a wrap mode for configs and docs ("symmetric").
[[nodiscard]] std::string_view to_string(PtuWrapMode m) noexcept;

}  // namespace r2d::sim
