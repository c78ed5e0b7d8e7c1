#include "r2d/ptu_d48e/driver.hpp"

#include "r2d/common/log.hpp"
#include "r2d/common/text.hpp"
#include "r2d/common/units.hpp"
#include "r2d/transport/connection.hpp"

#include <boost/asio/steady_timer.hpp>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <deque>
#include <mutex>
#include <variant>
#include <vector>

namespace r2d::ptu_d48e {
namespace asio = boost::asio;
using transport::Error;
using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

namespace {
/// Arc-seconds in a turn.
constexpr double kArcsecPerTurn = 360.0 * units::kArcsecPerDeg;
constexpr auto kDrainTick = milliseconds(25);

std::int64_t to_ns(milliseconds d) { return std::chrono::duration_cast<std::chrono::nanoseconds>(d).count(); }

/// Radians per count from PR. The unit prints the resolution rounded (23.142857 for 162/7);
/// when a whole number of counts makes one turn, that exact value is used so that the count
/// wrap at one turn unwraps without a residue.
double rad_per_count_of(double arcsec) {
    const double per_turn = kArcsecPerTurn / arcsec;
    const double whole = std::round(per_turn);
    if (whole > 0 && std::abs(per_turn - whole) < 1e-3) return 2.0 * units::kPi / whole;
    return units::arcsec_to_rad(arcsec);
}

std::string strip_delimiter(std::string s) {
    while (!s.empty() && (s.back() == ' ' || s.back() == '\r' || s.back() == '\n')) s.pop_back();
    return s;
}
}  // namespace

std::string_view to_string(State s) noexcept {
    switch (s) {
        case State::absent: return "absent";
        case State::opening: return "opening";
        case State::identifying: return "identifying";
        case State::ready: return "ready";
        case State::backoff: return "backoff";
        case State::stopped: return "stopped";
    }
    return "?";
}

std::string_view to_string(CommandErrorKind k) noexcept {
    switch (k) {
        case CommandErrorKind::none: return "none";
        case CommandErrorKind::device: return "device";
        case CommandErrorKind::timeout: return "timeout";
        case CommandErrorKind::disconnected: return "disconnected";
        case CommandErrorKind::bad_reply: return "bad_reply";
        case CommandErrorKind::invalid: return "invalid";
        case CommandErrorKind::stopped: return "stopped";
    }
    return "?";
}

std::string CommandResult::describe() const {
    switch (error) {
        case CommandErrorKind::none: return command + " ok" + (text.empty() ? "" : ": " + text);
        case CommandErrorKind::device: return command + " refused by the unit: " + text;
        case CommandErrorKind::timeout: return command + ": no reply (" + text + ")";
        case CommandErrorKind::disconnected: return command + ": connection lost (" + text + ")";
        case CommandErrorKind::bad_reply: return command + ": unusable reply: " + text;
        case CommandErrorKind::invalid: return command + ": not sent: " + text;
        case CommandErrorKind::stopped: return command + ": driver stopped";
    }
    return command;
}

Result<> validate(const DriverOptions& o) {
    if (o.query_timeout.count() <= 0 || o.poll_timeout.count() <= 0 || o.await_timeout.count() <= 0 || o.reset_timeout.count() <= 0)
        return fail("timeouts must be positive");
    if (o.banner_quiet.count() < 0 || o.banner_max < o.banner_quiet) return fail("banner drain: need 0 <= quiet <= max");
    if (o.poll_period.count() < 0 || o.min_poll_interval.count() < 0) return fail("poll period and interval must be >= 0");
    if (o.max_sample_rtt.count() <= 0) return fail("max sample RTT must be positive");
    if (o.backoff_initial.count() <= 0 || o.backoff_max < o.backoff_initial)
        return fail("backoff must be positive with max >= initial");
    if (o.pan_count_modulus < 0) return fail("pan count modulus must be >= 0");
    if (o.model.degree < 1 || o.model.degree > 2) return fail("model degree must be 1 or 2");
    if (o.model.fit_samples < static_cast<std::size_t>(o.model.degree) + 1) return fail("model needs degree+1 fit samples");
    for (const auto& v : {o.pan_speed, o.tilt_speed, o.pan_base_speed, o.tilt_base_speed})
        if (v && *v < 0) return fail("speeds must be >= 0");
    for (const auto& v : {o.pan_acceleration, o.tilt_acceleration})
        if (v && *v < 1) return fail("accelerations must be >= 1");
    return {};
}

namespace {
/// 8N1: ten bit times per byte.
std::int64_t byte_ns_at(unsigned baud) { return baud > 0 ? 10'000'000'000LL / baud : 0; }

/// Whether `bytes` that began arriving at `first_ns` and ended at `done_ns` crossed a line paced
/// at `baud`: a paced reply spreads over its wire time (its bytes arrive in several reads), one
/// sent whole arrives all at once. Unknown start: taken as paced.
bool arrived_paced(std::optional<std::int64_t> first_ns, std::int64_t done_ns, std::size_t bytes, unsigned baud) {
    if (baud == 0) return false;
    if (!first_ns) return true;
    return 2 * (done_ns - *first_ns) >= (static_cast<std::int64_t>(bytes) - 1) * byte_ns_at(baud);
}
}  // namespace

PollStamp poll_stamp(std::int64_t write_start_ns, std::int64_t reply_done_ns, std::size_t request_bytes,
                     std::size_t reply_bytes, unsigned request_baud, unsigned reply_baud,
                     std::optional<std::int64_t> reply_first_ns) noexcept {
    std::int64_t lo = write_start_ns, hi = reply_done_ns;
    lo += static_cast<std::int64_t>(request_bytes) * byte_ns_at(request_baud);
    // A reply sent whole was made just before it arrived: no wire time to remove.
    if (arrived_paced(reply_first_ns, reply_done_ns, reply_bytes, reply_baud))
        hi -= static_cast<std::int64_t>(reply_bytes) * byte_ns_at(reply_baud);
    // The link was a little faster than assumed: the bounds crossed. Their midpoint is still the
    // best estimate; there is no interval left.
    if (hi < lo) {
        const std::int64_t mid = lo + (hi - lo) / 2;
        return {mid, 0};
    }
    return {lo + (hi - lo) / 2, (hi - lo) / 2};
}

struct PtuDriver::Impl : transport::Connection<PtuDriver::Impl, Status> {
    /// resync: the marker query sent after a reply timeout (see Resync).
    enum class Origin : std::uint8_t { user, handshake, poll, resync };
    enum class Phase : std::uint8_t { idle, opening, drain, handshake, ready, backoff, stopped };

    struct Step {
        std::function<ptu::Encoded()> build;
        milliseconds timeout;
        /// Reads what the reply says (handshake queries).
        std::function<void(const ptu::Reply&)> on_reply;
    };
    struct Cmd {
        std::vector<Step> steps;
        std::size_t next = 0;
        Completion done;
        /// Runs after the last step succeeded; returns true when it takes over the completion.
        std::function<bool(const CommandResult&)> finish;
        Origin origin = Origin::user;
        std::optional<Axis> poll_axis;
        bool essential = true;  ///< handshake: a failure ends the attempt
    };
    struct InFlight {
        std::shared_ptr<Cmd> cmd;
        std::string bytes;
        std::uint64_t seq = 0;
        int attempt = 1;
        std::optional<std::int64_t> write_start_ns;
        /// When the first byte after the request's write arrived (the response's start).
        std::optional<std::int64_t> first_rx_ns;
        /// Its reply came after its timeout: the instant the unit answered is unknown.
        bool late = false;
    };
    /// After a reply timeout the driver sends a marker query and reads up to its answer before
    /// anything else: the unit answers in order, so a reply before the marker's is the late
    /// answer to the command that timed out, and none can come after it. The marker is V, whose
    /// text no other reply resembles; when V itself timed out, PR.
    struct Resync {
        InFlight timed_out;
        bool marker_is_version = true;
        bool timed_out_is_reset = false;  ///< its late reply may bring !P/!T pieces
        bool answered = false;            ///< the late reply came
    };
    struct Waiter {
        Axis axis;
        std::int64_t target;
        Completion done;
        std::string command;
        Clock::time_point deadline;
    };

    Impl(asio::io_context& io_, std::unique_ptr<transport::Transport> t, DriverOptions o, StateSink ss, LimitSink ls)
        : Connection(io_, std::move(t), "ptu", {o.backoff_initial, o.backoff_max, o.reconnect}), io(io_),
          opt(std::move(o)), on_state(std::move(ss)), on_limit(std::move(ls)), drain_timer(io_), deadline_timer(io_),
          poll_timer(io_), hold_timer(io_) {
        rx.resize(4096);
        PanModelOptions mo = opt.model;
        mo.count_modulus = opt.pan_count_modulus;
        model = PanModel(mo);
    }

    asio::io_context& io;
    DriverOptions opt;
    StateSink on_state;
    LimitSink on_limit;
    ptu::Decoder decoder;
    std::vector<char> rx;
    asio::steady_timer drain_timer, deadline_timer, poll_timer;
    /// Holds the next send back: until the line end of a paced reply is off the line, or a
    /// due poll until min_poll_interval after the last one.
    asio::steady_timer hold_timer;
    std::optional<Clock::time_point> hold_armed_at;
    Clock::time_point line_clear_at{}, last_poll_sent{};
    std::optional<Resync> resync;
    std::uint64_t seq = 0;      ///< command sends
    Phase phase = Phase::idle;
    Clock::time_point open_time, last_rx_time, ready_time;

    std::deque<std::shared_ptr<Cmd>> handshake_queue, user_queue;
    std::optional<InFlight> in_flight;
    std::optional<Waiter> waiter;
    bool poll_due_pan = false, poll_due_tilt = false;
    Axis last_poll_axis = Axis::tilt;
    Clock::time_point next_poll;
    double pan_rad_per_count = 0.0, tilt_rad_per_count = 0.0;
    std::optional<std::int32_t> desired_pan_velocity;

    PanModel model;  ///< guarded by the mutex, like st
    TiltModel tilt_model;  ///< guarded by the mutex, like st

    template <class F, class... A>
    void call_user(const char* what, const F& f, A&&... a) noexcept {
        if (!f) return;
        try {
            f(std::forward<A>(a)...);
        } catch (const std::exception& e) {
            throttle.log(log, r2d::log::Level::error, what, std::string(what) + " callback threw: " + e.what());
        } catch (...) {
            throttle.log(log, r2d::log::Level::error, what, std::string(what) + " callback threw");
        }
    }

    // ---- lifecycle hooks (transport::Connection) -----------------------------------------------

    void notify_state(State s, const std::string& reason) { call_user("state", on_state, s, reason); }
    Result<> validate_options() const { return validate(opt); }
    void on_starting() {}
    bool connected() const { return phase == Phase::drain || phase == Phase::handshake || phase == Phase::ready; }
    void on_connection_ending() { cancel_timers(); }
    void on_given_up(const std::string& reason) { fail_all(CommandErrorKind::disconnected, reason); }

    void stop() {
        if (!begin_stop()) return;
        cancel_timers();
        tr->close();
        phase = Phase::idle;
        fail_all(CommandErrorKind::stopped, "stopped by host");
        set_state(State::absent, "stopped by host");
    }

    void cancel_timers() {
        drain_timer.cancel();
        deadline_timer.cancel();
        poll_timer.cancel();
        hold_timer.cancel();
        hold_armed_at.reset();
        retry_timer.cancel();
    }

    void fail_all(CommandErrorKind kind, const std::string& why) {
        fail_resync(kind, why);
        if (in_flight) {
            auto cmd = in_flight->cmd;
            const std::string text = strip_delimiter(in_flight->bytes);
            in_flight.reset();
            complete(cmd, failure(kind, text, why));
        }
        auto q = std::move(user_queue);
        user_queue.clear();
        handshake_queue.clear();
        for (auto& c : q) complete(c, failure(kind, describe_cmd(*c), why));
        if (waiter) {
            Waiter w = std::move(*waiter);
            waiter.reset();
            call_user("completion", w.done, failure(kind, w.command, why));
        }
    }

    static CommandResult failure(CommandErrorKind kind, std::string command, std::string text) {
        CommandResult r;
        r.error = kind;
        r.command = std::move(command);
        r.text = std::move(text);
        r.device.error = ptu::DeviceError::none;
        return r;
    }

    std::string describe_cmd(const Cmd& c) const {
        if (c.next < c.steps.size()) {
            try {
                auto e = c.steps[c.next].build();
                if (auto* s = std::get_if<std::string>(&e)) return strip_delimiter(*s);
            } catch (...) {}
        }
        return "command";
    }

    /// Opened: reset the per-connection state and drain the banner before the handshake.
    void on_opened(std::uint64_t g) {
        decoder.reset();
        resync.reset();
        forget_tilt();
        decoder.set_echo_mode(ptu::EchoMode::unknown);
        update([](Status& x) {
            ++x.connection;
            x.unit_valid = false;
        });
        set_state(State::identifying, {});
        phase = Phase::drain;
        open_time = last_rx_time = Clock::now();
        start_read(g);
        arm_drain(g);
    }

    void on_connection_lost(const std::string& reason) {
        decoder.reset();
        forget_tilt();
        fail_resync(CommandErrorKind::disconnected, reason);
        // The command in flight is lost with the connection; queued user commands wait for the
        // next one. A wait for a tilt target goes on (its own deadline still applies).
        if (in_flight) {
            auto cmd = in_flight->cmd;
            const std::string cmd_text = strip_delimiter(in_flight->bytes);
            in_flight.reset();
            if (cmd->origin == Origin::user) complete(cmd, failure(CommandErrorKind::disconnected, cmd_text, reason));
        }
        handshake_queue.clear();
    }

    // ---- banner drain -------------------------------------------------------------------------

    void arm_drain(std::uint64_t g) {
        drain_timer.expires_after(kDrainTick);
        drain_timer.async_wait([self = shared_from_this(), g](const boost::system::error_code& ec) {
            if (ec || g != self->gen || !self->running || self->phase != Phase::drain) return;
            self->guarded("drain", [&] {
                const auto now = Clock::now();
                if (now - self->last_rx_time >= self->opt.banner_quiet || now - self->open_time >= self->opt.banner_max)
                    self->begin_handshake();
                else
                    self->arm_drain(g);
            });
        });
    }

    void begin_handshake() {
        phase = Phase::handshake;
        // A banner line cut short must not swallow the first reply.
        decoder.reset();
        using namespace ptu;
        auto q = [this](std::function<Encoded()> b, std::function<void(const Reply&)> on_reply, bool essential) {
            auto c = std::make_shared<Cmd>();
            c->steps.push_back({std::move(b), opt.query_timeout, std::move(on_reply)});
            c->origin = Origin::handshake;
            c->essential = essential;
            handshake_queue.push_back(std::move(c));
        };
        // Echo may still be on: the decoder strips it, so ED's own reply is read normally.
        q([] { return encode_echo(false); }, {}, false);
        q([] { return encode_feedback(Feedback::terse); }, {}, false);
        q([] { return encode_control_mode(ControlMode::independent); }, {}, false);
        q([] { return query_version(); }, [this](const Reply& r) { update([&](Status& x) { x.unit.version = r.text; }); }, false);
        auto res = [this](Axis a) {
            return [this, a](const Reply& r) {
                const double arcsec = *r.resolution_arcsec_per_position;
                if (a == Axis::pan) pan_rad_per_count = rad_per_count_of(arcsec);
                else tilt_rad_per_count = rad_per_count_of(arcsec);
                if (a == Axis::tilt) {
                    std::lock_guard lock(mutex);
                    tilt_model.set_rad_per_count(tilt_rad_per_count);
                }
                update([&](Status& x) {
                    (a == Axis::pan ? x.unit.pan_resolution_arcsec : x.unit.tilt_resolution_arcsec) = arcsec;
                });
            };
        };
        q([] { return query_resolution(Axis::pan); }, res(Axis::pan), true);
        q([] { return query_resolution(Axis::tilt); }, res(Axis::tilt), true);
        auto field = [this](std::int64_t UnitInfo::*member, bool speed) {
            return [this, member, speed](const Reply& r) {
                const auto v = speed ? r.speed_pos_per_s : r.position_counts;
                update([&](Status& x) { x.unit.*member = v.value_or(0); });
            };
        };
        q([] { return query_min_position(Axis::pan); }, field(&UnitInfo::pan_min, false), true);
        q([] { return query_max_position(Axis::pan); }, field(&UnitInfo::pan_max, false), true);
        q([] { return query_min_position(Axis::tilt); }, field(&UnitInfo::tilt_min, false), true);
        q([] { return query_max_position(Axis::tilt); }, field(&UnitInfo::tilt_max, false), true);
        q([] { return query_upper_speed(Axis::pan); }, field(&UnitInfo::pan_speed_max, true), true);
        q([] { return query_upper_speed(Axis::tilt); }, field(&UnitInfo::tilt_speed_max, true), true);
        q([] { return query_lower_speed(Axis::pan); }, field(&UnitInfo::pan_speed_min, true), true);
        q([] { return query_lower_speed(Axis::tilt); }, field(&UnitInfo::tilt_speed_min, true), true);
        if (opt.pan_acceleration) q([v = *opt.pan_acceleration] { return encode_acceleration(Axis::pan, v); }, {}, false);
        if (opt.tilt_acceleration) q([v = *opt.tilt_acceleration] { return encode_acceleration(Axis::tilt, v); }, {}, false);
        if (opt.pan_base_speed) q([v = *opt.pan_base_speed] { return encode_base_speed(Axis::pan, v); }, {}, false);
        if (opt.tilt_base_speed) q([v = *opt.tilt_base_speed] { return encode_base_speed(Axis::tilt, v); }, {}, false);
        if (opt.pan_speed) q([v = *opt.pan_speed] { return encode_speed(Axis::pan, v); }, {}, false);
        if (opt.tilt_speed) q([v = *opt.tilt_speed] { return encode_speed(Axis::tilt, v); }, {}, false);
        if (opt.continuous_pan || desired_pan_velocity) q([] { return encode_continuous_pan(true); }, {}, false);
        if (desired_pan_velocity) {
            // The unit keeps turning through a link loss, but a power cycle would not: re-apply.
            q([] { return encode_control_mode(ControlMode::velocity); }, {}, false);
            q([v = *desired_pan_velocity] { return encode_velocity(Axis::pan, v); }, {}, false);
        }
        pump();
    }

    void become_ready() {
        phase = Phase::ready;
        ready_time = Clock::now();
        update([](Status& x) { x.unit_valid = true; });
        note_established();
        // A new resolution (first connect, or another unit) restarts the model.
        {
            std::lock_guard lock(mutex);
            if (model.options().rad_per_count != pan_rad_per_count) {
                PanModelOptions mo = opt.model;
                mo.count_modulus = opt.pan_count_modulus;
                mo.rad_per_count = pan_rad_per_count;
                model = PanModel(mo);
            }
        }
        const Status s = snapshot();
        log.info("ready on " + tr->name() + ": PR " + std::to_string(s.unit.pan_resolution_arcsec) + " TR " +
                 std::to_string(s.unit.tilt_resolution_arcsec) + " pan " + std::to_string(s.unit.pan_min) + ".." +
                 std::to_string(s.unit.pan_max) + " tilt " + std::to_string(s.unit.tilt_min) + ".." +
                 std::to_string(s.unit.tilt_max));
        set_state(State::ready, {});
        next_poll = Clock::now();
        poll_due_pan = opt.poll;
        arm_poll(gen);
        pump();
    }

    // ---- polling ------------------------------------------------------------------------------

    bool spinning() const { return desired_pan_velocity && *desired_pan_velocity != 0; }

    void arm_poll(std::uint64_t g) {
        const auto period = opt.poll_period.count() > 0 ? opt.poll_period : milliseconds(20);
        next_poll += period;
        const auto now = Clock::now();
        if (next_poll < now) next_poll = now + period;
        poll_timer.expires_at(next_poll);
        poll_timer.async_wait([self = shared_from_this(), g](const boost::system::error_code& ec) {
            if (ec || g != self->gen || !self->running || self->phase != Phase::ready) return;
            self->guarded("poll", [&] {
                self->on_poll_tick();
                self->arm_poll(g);
            });
        });
    }

    void on_poll_tick() {
        if (waiter && Clock::now() >= waiter->deadline) {
            Waiter w = std::move(*waiter);
            waiter.reset();
            call_user("completion", w.done, failure(CommandErrorKind::timeout, w.command, "axis not at its target in time"));
        }
        if (opt.poll) poll_due_pan = true;
        if (opt.poll_tilt || (waiter && waiter->axis == Axis::tilt) || tilt_moving()) poll_due_tilt = true;
        if (waiter && waiter->axis == Axis::pan) poll_due_pan = true;
        pump();
    }

    /// The tilt's position is not known any more (a new connection, a limit hit).
    void forget_tilt() {
        std::lock_guard lock(mutex);
        tilt_model.reset();
    }

    bool tilt_moving() const {
        std::lock_guard lock(mutex);
        return tilt_model.moving();
    }

    /// Every command that can move the tilt goes through here when sent, and through
    /// note_tilt_answered when answered: the tilt model knows when the tilt may be moving.
    void note_tilt_sent(const std::string& bytes) {
        using ptu::Command;
        const ptu::Request r = ptu::parse_request(strip_delimiter(bytes));
        const std::int64_t now_ns = transport::monotonic_now_ns();
        std::optional<std::optional<std::int64_t>> target;  // outer: moves the tilt; inner: where to
        if (r.command == Command::tp && r.argument) target = std::optional<std::int64_t>(*r.argument);
        else if ((r.command == Command::to && r.argument) || ptu::resets_tilt(r.command))
            target = std::optional<std::int64_t>();
        std::lock_guard lock(mutex);
        if (r.command == Command::h || r.command == Command::ht) tilt_model.halted(now_ns);
        else if (target) tilt_model.commanded(now_ns, *target);
    }

    void note_tilt_answered(const ptu::Request& r, std::int64_t host_ns) {
        using ptu::Command;
        if (r.command != Command::a && !ptu::resets_tilt(r.command)) return;
        std::lock_guard lock(mutex);
        tilt_model.ended(host_ns);
    }

    // ---- sending ------------------------------------------------------------------------------

    void pump() {
        if (in_flight || resync || !running) return;
        if (Clock::now() < line_clear_at) {
            arm_hold(line_clear_at);
            return;
        }
        if (phase == Phase::handshake) {
            if (handshake_queue.empty()) {
                become_ready();
                return;
            }
            send(handshake_queue.front());
            return;
        }
        if (phase != Phase::ready) return;
        if (!user_queue.empty()) {
            send(user_queue.front());
            return;
        }
        if (poll_due_pan || poll_due_tilt) {
            if (const auto next = last_poll_sent + opt.min_poll_interval; Clock::now() < next) {
                arm_hold(next);
                return;
            }
            last_poll_sent = Clock::now();
            // Alternate when both are due: back-to-back pan polls must not starve tilt.
            const Axis a = poll_due_pan && (!poll_due_tilt || last_poll_axis == Axis::tilt) ? Axis::pan : Axis::tilt;
            last_poll_axis = a;
            (a == Axis::pan ? poll_due_pan : poll_due_tilt) = false;
            auto c = std::make_shared<Cmd>();
            c->steps.push_back({[a] { return ptu::query_position(a); }, opt.poll_timeout, {}});
            c->origin = Origin::poll;
            c->poll_axis = a;
            send(c);
        }
    }

    /// pump() again at `at` (or earlier, if an earlier hold is already armed).
    void arm_hold(Clock::time_point at) {
        if (hold_armed_at && *hold_armed_at <= at) return;
        hold_armed_at = at;
        hold_timer.expires_at(at);  // a later wait still pending ends with operation_aborted
        hold_timer.async_wait([self = shared_from_this(), g = gen](const boost::system::error_code& ec) {
            if (ec || g != self->gen || !self->running) return;
            self->guarded("hold", [&] {
                self->hold_armed_at.reset();
                self->pump();
            });
        });
    }

    void send(const std::shared_ptr<Cmd>& cmd) {
        ptu::Encoded enc;
        try {
            enc = cmd->steps[cmd->next].build();
        } catch (const std::exception& e) {
            enc = ptu::EncodeError::bad_enum;
            log.error(std::string("building a command failed: ") + e.what());
        }
        if (auto* err = std::get_if<ptu::EncodeError>(&enc)) {
            pop_front_of(cmd);
            complete(cmd, failure(CommandErrorKind::invalid, "command", std::string(ptu::to_string(*err))));
            pump();
            return;
        }
        InFlight f;
        f.cmd = cmd;
        f.bytes = std::get<std::string>(std::move(enc));
        f.seq = ++seq;
        note_tilt_sent(f.bytes);
        in_flight = std::move(f);
        transmit();
    }

    void transmit() {
        InFlight& f = *in_flight;
        f.write_start_ns.reset();
        f.first_rx_ns.reset();
        decoder.expect(f.bytes);
        arm_deadline(f.cmd->steps[f.cmd->next].timeout);
        tr->async_write(f.bytes, [self = shared_from_this(), g = gen, s = f.seq, a = f.attempt](
                                     const Error& e, std::size_t, std::int64_t host_ns) {
            if (g != self->gen || !self->running) return;
            self->guarded("write", [&] { self->on_written(s, a, e, host_ns); });
        });
    }

    void arm_deadline(Clock::duration after) {
        deadline_timer.expires_after(after);
        deadline_timer.async_wait([self = shared_from_this(), g = gen, s = in_flight->seq, a = in_flight->attempt](
                                      const boost::system::error_code& ec) {
            if (ec || g != self->gen || !self->running) return;
            self->guarded("timeout", [&] { self->on_timeout(s, a); });
        });
    }

    /// At the reply timeout: how much longer to wait because a reply is still arriving on a paced
    /// line (its bytes keep coming), up to the time the longest line takes; nullopt: it is lost.
    std::optional<Clock::duration> reply_still_arriving() const {
        if (!in_flight->first_rx_ns || opt.link_baud == 0) return std::nullopt;
        const std::int64_t byte_ns = byte_ns_at(opt.link_baud);
        const Clock::duration gap = std::max<Clock::duration>(milliseconds(20), std::chrono::nanoseconds(8 * byte_ns));
        if (Clock::now() - last_rx_time >= gap) return std::nullopt;
        const auto longest = static_cast<std::int64_t>(ptu::Decoder::kMaxLineBytes + in_flight->bytes.size() + 2);
        if (transport::monotonic_now_ns() > *in_flight->first_rx_ns + longest * byte_ns) return std::nullopt;
        return gap;
    }

    void on_written(std::uint64_t s, int attempt, const Error& e, std::int64_t host_ns) {
        if (e) {
            if (!transport::is_aborted(e.code)) lose(e.message);
            return;
        }
        if (!in_flight || in_flight->seq != s || in_flight->attempt != attempt) {
            if (pending_sample && pending_sample->seq == s) finish_sample(host_ns);
            return;
        }
        in_flight->write_start_ns = host_ns;
    }

    void pop_front_of(const std::shared_ptr<Cmd>& cmd) {
        auto& q = cmd->origin == Origin::handshake ? handshake_queue : user_queue;
        if (!q.empty() && q.front() == cmd) q.pop_front();
    }

    void on_timeout(std::uint64_t s, int attempt) {
        if (!in_flight || in_flight->seq != s || in_flight->attempt != attempt) return;
        // A slow line is no lost reply: V's ~80 bytes take 1.3 s at 600 baud.
        if (const auto more = reply_still_arriving()) {
            arm_deadline(*more);
            return;
        }
        update([](Status& x) { ++x.counters.timeouts; });
        const std::string text = strip_delimiter(in_flight->bytes);
        if (in_flight->cmd->origin == Origin::resync) {
            const std::string what = strip_delimiter(resync->timed_out.bytes);
            in_flight.reset();
            fail_resync(CommandErrorKind::timeout, "no reply, nor to the " + text + " sent after it");
            lose("no reply to " + what + ", nor to the " + text + " sent after it");
            return;
        }
        if (attempt == 1) {
            begin_resync();
            return;
        }
        auto cmd = in_flight->cmd;
        in_flight.reset();
        pop_front_of(cmd);
        if (cmd->origin == Origin::user) complete(cmd, failure(CommandErrorKind::timeout, text, "no reply, twice"));
        lose("no reply to " + text + " (twice)");
    }

    // ---- resynchronisation after a timeout -----------------------------------------------------

    void begin_resync() {
        Resync rs;
        rs.timed_out = std::move(*in_flight);
        in_flight.reset();
        const ptu::Command c = ptu::parse_request(strip_delimiter(rs.timed_out.bytes)).command;
        rs.marker_is_version = c != ptu::Command::v;
        rs.timed_out_is_reset = ptu::is_reset(c);
        const bool version = rs.marker_is_version;
        // A unit late with one reply may be late with the next: the marker's wait covers both.
        const milliseconds wait = opt.query_timeout + rs.timed_out.cmd->steps[rs.timed_out.cmd->next].timeout;
        throttle.log(log, r2d::log::Level::warn, "timeout",
                     "no reply to " + strip_delimiter(rs.timed_out.bytes) + ": asking " + (version ? "V" : "PR") +
                         " to find where the replies stand");
        resync = std::move(rs);
        decoder.clear_expected();
        auto marker = std::make_shared<Cmd>();
        marker->origin = Origin::resync;
        marker->steps.push_back({[version] { return version ? ptu::query_version() : ptu::query_resolution(Axis::pan); },
                                 wait, {}});
        send(marker);
    }

    bool in_resync() const { return resync && in_flight && in_flight->cmd->origin == Origin::resync; }

    /// Whether `text` (a reply's, or a line's) is the marker's answer rather than the late one.
    bool answers_marker(std::string_view text) const {
        static constexpr std::string_view kVersionWord = "controller";  // every known V text has it
        const auto it = std::search(text.begin(), text.end(), kVersionWord.begin(), kVersionWord.end(),
                                    [](char a, char b) { return std::tolower(static_cast<unsigned char>(a)) == b; });
        return (it != text.end()) == resync->marker_is_version;
    }

    /// A reply while the marker is out (also one the decoder could not type as the marker's: the
    /// decoder keeps its text, and it is read again as the late command's).
    void on_resync_reply(std::string_view text, std::int64_t host_ns) {
        if (answers_marker(text)) {
            end_resync(host_ns);
            return;
        }
        decoder.expect(in_flight->bytes);  // this reply used up the marker's expectation
        if (resync->answered) {
            update([](Status& x) { ++x.counters.unsolicited_lines; });
            throttle.log(log, r2d::log::Level::info, "unsolicited", "a second reply before the marker's: " + std::string(text));
            return;
        }
        resync->answered = true;
        update([](Status& x) { ++x.counters.late_replies; });
        InFlight f = resync->timed_out;
        f.late = true;
        const auto outcome = decoder.retype_last_reply(f.bytes);
        if (outcome == ptu::Decoder::Outcome::reply) answer(std::move(f), decoder.reply(), host_ns);
        else if (outcome == ptu::Decoder::Outcome::error) reply_unusable(f, decoder.error());
    }

    void end_resync(std::int64_t host_ns) {
        InFlight marker = std::move(*in_flight);
        finish_in_flight();
        hold_line_after(marker, host_ns, marker.bytes.size() + 2);
        Resync rs = std::move(*resync);
        resync.reset();
        update([](Status& x) { ++x.counters.resyncs; });
        if (rs.answered) {
            pump();
            return;
        }
        // Lost on the way there or back: the replies are in step, send it again.
        update([](Status& x) { ++x.counters.retries; });
        InFlight again;
        again.cmd = rs.timed_out.cmd;
        again.bytes = std::move(rs.timed_out.bytes);
        again.seq = ++seq;
        again.attempt = 2;
        in_flight = std::move(again);
        transmit();
    }

    /// The connection or the driver ends during a resynchronisation: the command that timed out
    /// fails unless its late reply came.
    void fail_resync(CommandErrorKind kind, const std::string& why) {
        if (!resync) return;
        Resync rs = std::move(*resync);
        resync.reset();
        if (in_flight && in_flight->cmd->origin == Origin::resync) in_flight.reset();
        if (rs.answered) return;
        pop_front_of(rs.timed_out.cmd);
        complete(rs.timed_out.cmd, failure(kind, strip_delimiter(rs.timed_out.bytes), why));
    }

    // ---- reading ------------------------------------------------------------------------------

    struct Sink {
        Impl& d;
        std::int64_t host_ns;
        void on_reply(const ptu::Reply& r) { d.on_reply(r, host_ns); }
        void on_event(const ptu::Event& e) { d.on_event(e); }
        void on_error(const ptu::DecodeError& e) { d.on_decode_error(e); }
    };

    void on_bytes_arrived(std::int64_t host_ns) {
        last_rx_time = Clock::now();
        if (in_flight && !in_flight->first_rx_ns) in_flight->first_rx_ns = host_ns;
    }

    void on_decoded(ptu::Decoder::Outcome outcome, std::int64_t host_ns) {
        Sink sink{*this, host_ns};
        if (outcome == ptu::Decoder::Outcome::reply) sink.on_reply(decoder.reply());
        else if (outcome == ptu::Decoder::Outcome::event) sink.on_event(decoder.event());
        else if (outcome == ptu::Decoder::Outcome::error) sink.on_error(decoder.error());
    }

    void on_event(const ptu::Event& e) {
        if (in_resync() && absorbed_by_resync(e)) return;
        switch (e.kind) {
            case ptu::EventKind::pan_limit:
            case ptu::EventKind::tilt_limit: {
                const Axis a = e.kind == ptu::EventKind::pan_limit ? Axis::pan : Axis::tilt;
                update([a](Status& x) { ++(a == Axis::pan ? x.counters.pan_limit_events : x.counters.tilt_limit_events); });
                if (a == Axis::tilt) forget_tilt();
                throttle.log(log, r2d::log::Level::warn, a == Axis::pan ? "limitP" : "limitT",
                             std::string(a == Axis::pan ? "pan" : "tilt") +
                                 " axis hit a limit (!" + (a == Axis::pan ? "P" : "T") +
                                 "): its position may be lost until a reset");
                call_user("limit", on_limit, a);
                return;
            }
            case ptu::EventKind::banner:
                update([](Status& x) { ++x.counters.banner_lines; });
                log.debug("banner: " + e.text);
                return;
            case ptu::EventKind::text:
                update([](Status& x) { ++x.counters.unsolicited_lines; });
                throttle.log(log, r2d::log::Level::info, "text", "unsolicited text from the unit: " + e.text);
                return;
        }
    }

    /// While the marker is out, a late reset's !P/!T pieces are part of its reply. (A text line
    /// is never taken for the marker's answer: the banner of a unit that restarted has V's text.)
    bool absorbed_by_resync(const ptu::Event& e) const {
        const bool limit = e.kind == ptu::EventKind::pan_limit || e.kind == ptu::EventKind::tilt_limit;
        return limit && resync->timed_out_is_reset && !resync->answered;
    }

    void on_decode_error(const ptu::DecodeError& e) {
        if (in_resync() && !e.request.text.empty()) {
            // Not the marker's answer, or the late reply read as the marker's: which, its text says.
            on_resync_reply(e.text, transport::monotonic_now_ns());
            return;
        }
        update([](Status& x) { ++x.counters.decode_errors; });
        throttle.log(log, r2d::log::Level::warn, "decode",
                     std::string(ptu::to_string(e.kind)) +
                         (e.request.text.empty() ? "" : " in the reply to " + e.request.text) + ": " +
                         text::escaped_preview(e.text, 64));
        // bad_value and mismatched_reply used up the in-flight command's expectation (so does an
        // oversize reply line): that command got its only reply, unusable.
        if (in_flight && !e.request.text.empty() && decoder.expected_count() == 0 &&
            e.request.text == strip_delimiter(in_flight->bytes)) {
            InFlight f = std::move(*in_flight);
            finish_in_flight();
            reply_unusable(f, e);
        }
    }

    void reply_unusable(const InFlight& f, const ptu::DecodeError& e) {
        // A late reply's error comes from reading it again (on_resync_reply), past the count above.
        if (f.late) update([](Status& x) { ++x.counters.decode_errors; });
        step_failed(f.cmd, failure(CommandErrorKind::bad_reply, e.request.text, std::string(ptu::to_string(e.kind)) + ": " + e.text));
    }

    void finish_in_flight() {
        in_flight.reset();
        deadline_timer.cancel();
    }

    struct PendingSample {
        std::uint64_t seq;
        std::int64_t reply_ns;
        std::int64_t counts;
        std::size_t request_bytes, reply_bytes;
        std::optional<std::int64_t> first_rx_ns;
    };
    std::optional<PendingSample> pending_sample;

    void on_reply(const ptu::Reply& r, std::int64_t host_ns) {
        if (in_resync() && r.solicited) {
            on_resync_reply(r.text, host_ns);
            return;
        }
        if (!r.solicited || !in_flight) {
            update([](Status& x) { ++x.counters.unsolicited_lines; });
            throttle.log(log, r2d::log::Level::info, "unsolicited",
                         "reply nothing was waiting for: " + std::string(r.kind == ptu::ReplyKind::error ? "! " : "* ") + r.text);
            return;
        }
        // A connection that has answered for `good_connection` earns the next loss a fresh,
        // short backoff, as the UTM-30LX driver does after a good stream.
        if (phase == Phase::ready && Clock::now() - ready_time >= opt.good_connection) backoff.reset();
        InFlight f = std::move(*in_flight);
        finish_in_flight();
        answer(std::move(f), r, host_ns);
    }

    /// On a paced line the LF behind a reply's CR is still on the wire when the decoder completes
    /// the reply, and the unit can answer the next command only once it is out: that reply would
    /// start up to a byte late, widening a poll's stamp interval by a byte. The next send waits
    /// for the line to clear.
    void hold_line_after(const InFlight& f, std::int64_t host_ns, std::size_t reply_bytes) {
        if (!f.late && arrived_paced(f.first_rx_ns, host_ns, reply_bytes, opt.link_baud))
            line_clear_at = Clock::now() + std::chrono::nanoseconds(byte_ns_at(opt.link_baud) * 9 / 8);
    }

    /// `r` answers `f`: the command's outcome, its position sample, its next step.
    void answer(InFlight f, const ptu::Reply& r, std::int64_t host_ns) {
        // The bytes on the wire up to the reply's CR, where the decoder completes it ("*\r",
        // "* <text>\r", after the echo if there was one).
        const std::size_t reply_bytes = (r.text.empty() ? 2 : r.text.size() + 3) + (r.echoed ? f.bytes.size() : 0);
        hold_line_after(f, host_ns, reply_bytes);
        auto cmd = f.cmd;
        CommandResult res;
        res.command = strip_delimiter(f.bytes);
        res.text = r.text;
        res.device = r.error;
        if (r.kind == ptu::ReplyKind::error) {
            res.error = CommandErrorKind::device;
            update([](Status& x) { ++x.counters.device_errors; });
            throttle.log(log, r2d::log::Level::warn, "device:" + res.command, res.describe());
            step_failed(cmd, res);
            return;
        }
        if (r.request.is_query() && r.kind != ptu::ReplyKind::value) {
            res.error = CommandErrorKind::bad_reply;
            res.text = "a bare '*' where a value was expected";
            update([](Status& x) { ++x.counters.decode_errors; });
            step_failed(cmd, res);
            return;
        }
        update([](Status& x) { ++x.counters.commands_ok; });
        note_tilt_answered(r.request, host_ns);
        if (r.position_counts) res.value = r.position_counts;
        else if (r.speed_pos_per_s) res.value = r.speed_pos_per_s;
        else if (r.acceleration_pos_per_s2) res.value = r.acceleration_pos_per_s2;

        // Positions: the latest readings, the waiter, and the model's samples.
        if (r.position_counts && (r.request.command == ptu::Command::pp || r.request.command == ptu::Command::tp)) {
            const Axis a = r.request.command == ptu::Command::pp ? Axis::pan : Axis::tilt;
            on_position(a, *r.position_counts, f, host_ns, reply_bytes);
        }
        const auto& step = cmd->steps[cmd->next];
        if (step.on_reply) step.on_reply(r);
        step_succeeded(cmd, res);
    }

    void on_position(Axis a, std::int64_t counts, const InFlight& f, std::int64_t reply_ns, std::size_t reply_bytes) {
        if (f.cmd->origin == Origin::poll) update([](Status& x) { ++x.counters.polls; });
        if (a == Axis::tilt) {
            update([&](Status& x) {
                x.positions.tilt_counts = counts;
                x.positions.tilt_host_ns = reply_ns;
            });
            add_tilt_sample(counts, f, reply_ns, reply_bytes);
        }
        if (waiter && waiter->axis == a && counts == waiter->target) {
            Waiter w = std::move(*waiter);
            waiter.reset();
            CommandResult ok;
            ok.command = w.command;
            ok.value = counts;
            ok.device.error = ptu::DeviceError::none;
            call_user("completion", w.done, ok);
        }
        if (a == Axis::tilt) return;
        if (f.late) {
            // It came after its timeout: when the unit read the position is unknown.
            update([](Status& x) { ++x.counters.samples_rejected; });
            return;
        }
        pending_sample = PendingSample{f.seq, reply_ns, counts, f.bytes.size(), reply_bytes, f.first_rx_ns};
        if (f.write_start_ns) finish_sample(*f.write_start_ns);
        // else: the write completion has not run yet; it finishes the sample.
    }

    /// A position poll's stamp on this link (the wire times at its rates removed).
    PollStamp stamp_of_poll(std::int64_t write_start_ns, std::int64_t reply_ns, std::size_t request_bytes,
                            std::size_t reply_bytes, std::optional<std::int64_t> first_rx_ns) const {
        return poll_stamp(write_start_ns, reply_ns, request_bytes, reply_bytes, opt.request_paced ? opt.link_baud : 0,
                          opt.link_baud, first_rx_ns);
    }
    /// What the wire times leave of the round trip bounds the stamp's error; the round trip
    /// itself would reject every poll on a slow line (10 bytes take 167 ms at 600 baud).
    bool too_uncertain(const PollStamp& stamp) const { return 2 * stamp.halfwidth_ns > to_ns(opt.max_sample_rtt); }

    /// A TP reading for the tilt model, stamped as a pan poll is; one whose instant is unknown
    /// (late, or its write time not yet known) is left out.
    void add_tilt_sample(std::int64_t counts, const InFlight& f, std::int64_t reply_ns, std::size_t reply_bytes) {
        if (f.late || !f.write_start_ns) return;
        const PollStamp stamp = stamp_of_poll(*f.write_start_ns, reply_ns, f.bytes.size(), reply_bytes, f.first_rx_ns);
        if (too_uncertain(stamp)) return;
        std::lock_guard lock(mutex);
        tilt_model.add(stamp.host_ns, counts, stamp.halfwidth_ns);
    }

    void finish_sample(std::int64_t write_start_ns) {
        const PendingSample p = *pending_sample;
        pending_sample.reset();
        const std::int64_t rtt = p.reply_ns - write_start_ns;
        const PollStamp stamp = stamp_of_poll(write_start_ns, p.reply_ns, p.request_bytes, p.reply_bytes, p.first_rx_ns);
        std::lock_guard lock(mutex);
        st.positions.pan_counts = p.counts;
        st.positions.pan_host_ns = stamp.host_ns;
        if (rtt < 0 || too_uncertain(stamp)) {
            ++st.counters.samples_rejected;
            return;
        }
        const auto added = model.add({stamp.host_ns, p.counts, stamp.halfwidth_ns});
        if (added == PanModel::AddResult::rejected) {
            ++st.counters.samples_rejected;
            return;
        }
        if (added == PanModel::AddResult::restarted) ++st.counters.model_restarts;
        ++st.counters.samples_used;
    }

    void step_succeeded(const std::shared_ptr<Cmd>& cmd, const CommandResult& res) {
        if (++cmd->next < cmd->steps.size()) {
            pump();
            return;
        }
        pop_front_of(cmd);
        if (cmd->origin == Origin::poll && opt.poll_period.count() == 0 && opt.poll) poll_due_pan = true;
        bool taken = false;
        if (cmd->finish) {
            try {
                taken = cmd->finish(res);
            } catch (...) {
                taken = false;
            }
        }
        if (!taken) complete(cmd, res);
        pump();
    }

    void step_failed(const std::shared_ptr<Cmd>& cmd, const CommandResult& res) {
        pop_front_of(cmd);
        if (cmd->origin == Origin::handshake) {
            if (cmd->essential) {
                lose("handshake: " + res.describe());
                return;
            }
            log.warn("handshake: " + res.describe() + " (continuing)");
            update([&](Status& x) { x.last_error = res.describe(); });
        }
        complete(cmd, res);
        pump();
    }

    void complete(const std::shared_ptr<Cmd>& cmd, const CommandResult& res) {
        if (cmd->origin == Origin::user) call_user("completion", cmd->done, res);
    }

    // ---- commands -----------------------------------------------------------------------------

    void enqueue(std::shared_ptr<Cmd> c) {
        if (phase == Phase::stopped) {
            complete(c, failure(CommandErrorKind::stopped, describe_cmd(*c), "driver stopped"));
            return;
        }
        user_queue.push_back(std::move(c));
        pump();
    }

    std::shared_ptr<Cmd> make(std::vector<Step> steps, Completion done) {
        auto c = std::make_shared<Cmd>();
        c->steps = std::move(steps);
        c->done = std::move(done);
        return c;
    }

    std::optional<std::int32_t> counts_of(Axis a, double degrees) const {
        const double rpc = a == Axis::pan ? pan_rad_per_count : tilt_rad_per_count;
        if (!(rpc > 0.0)) return std::nullopt;
        const double c = std::round(units::deg_to_rad(degrees) / rpc);
        if (!(std::abs(c) < 2e9)) return std::nullopt;
        return static_cast<std::int32_t>(c);
    }

    void move_to(Axis axis, std::function<std::optional<std::int32_t>()> target, bool await, Completion done) {
        auto c = std::make_shared<Cmd>();
        auto target_counts = std::make_shared<std::int32_t>(0);
        c->steps.push_back({[axis, target, target_counts]() -> ptu::Encoded {
                                const auto t = target();
                                if (!t) return ptu::EncodeError::bad_enum;
                                *target_counts = *t;
                                return ptu::encode_position(axis, *t);
                            },
                            opt.query_timeout, {}});
        c->done = std::move(done);
        if (await) {
            c->finish = [this, c_weak = std::weak_ptr<Cmd>(c), axis, target_counts](const CommandResult& r) {
                auto self_cmd = c_weak.lock();
                if (!self_cmd) return false;
                if (spinning()) {
                    // A would block the link, and never answer while pan turns: wait by polling.
                    if (waiter) {
                        Waiter old = std::move(*waiter);
                        waiter.reset();
                        call_user("completion", old.done, failure(CommandErrorKind::invalid, old.command, "superseded by " + r.command));
                    }
                    waiter = Waiter{axis, *target_counts, self_cmd->done, r.command, Clock::now() + opt.await_timeout};
                    (axis == Axis::pan ? poll_due_pan : poll_due_tilt) = true;
                    return true;
                }
                auto a = make({{[] { return ptu::encode_await(); }, opt.await_timeout, {}}}, self_cmd->done);
                user_queue.push_front(a);
                return true;
            };
        }
        enqueue(std::move(c));
    }
};

PtuDriver::PtuDriver(asio::io_context& io, std::unique_ptr<transport::Transport> transport, DriverOptions options,
                     StateSink on_state, LimitSink on_limit)
    : impl_(std::make_shared<Impl>(io, std::move(transport), std::move(options), std::move(on_state),
                                   std::move(on_limit))) {}

PtuDriver::~PtuDriver() {
    impl_->guarded("destructor", [&] { impl_->stop(); });
    impl_->on_state = nullptr;
    impl_->on_limit = nullptr;
}

void PtuDriver::start() {
    impl_->guarded("start", [&] { impl_->start(); });
}
void PtuDriver::stop() {
    impl_->guarded("stop", [&] { impl_->stop(); });
}

bool PtuDriver::retry_now() {
    bool opened = false;
    impl_->guarded("retry_now", [&] { opened = impl_->retry_now(); });
    return opened;
}

Status PtuDriver::status() const { return impl_->snapshot(); }

std::optional<PanEstimate> PtuDriver::pan_at(std::int64_t host_ns) const {
    std::lock_guard lock(impl_->mutex);
    return impl_->model.at(host_ns);
}

std::optional<TiltEstimate> PtuDriver::tilt_at(std::int64_t host_ns) const {
    std::lock_guard lock(impl_->mutex);
    return impl_->tilt_model.at(host_ns);
}

transport::Transport& PtuDriver::transport() noexcept { return *impl_->tr; }

void PtuDriver::move_to(Axis axis, std::int32_t counts, bool await, Completion done) {
    impl_->guarded("move_to", [&] {
        impl_->move_to(axis, [counts]() -> std::optional<std::int32_t> { return counts; }, await, std::move(done));
    });
}

void PtuDriver::move_to_deg(Axis axis, double degrees, bool await, Completion done) {
    impl_->guarded("move_to_deg", [&] {
        auto* d = impl_.get();
        impl_->move_to(axis, [d, axis, degrees] { return d->counts_of(axis, degrees); }, await, std::move(done));
    });
}

void PtuDriver::set_speed(Axis axis, std::int32_t v, Completion done) {
    impl_->guarded("set_speed", [&] {
        impl_->enqueue(impl_->make({{[axis, v] { return ptu::encode_speed(axis, v); }, impl_->opt.query_timeout, {}}},
                                   std::move(done)));
    });
}

void PtuDriver::set_acceleration(Axis axis, std::int32_t v, Completion done) {
    impl_->guarded("set_acceleration", [&] {
        impl_->enqueue(impl_->make(
            {{[axis, v] { return ptu::encode_acceleration(axis, v); }, impl_->opt.query_timeout, {}}}, std::move(done)));
    });
}

void PtuDriver::pan_continuous(double deg_per_s, Completion done) {
    impl_->guarded("pan_continuous", [&] {
        auto* d = impl_.get();
        const auto t = d->opt.query_timeout;
        auto velocity = std::make_shared<std::int32_t>(0);
        auto c = d->make({{[] { return ptu::encode_continuous_pan(true); }, t, {}},
                          {[] { return ptu::encode_control_mode(ptu::ControlMode::velocity); }, t, {}},
                          {[d, deg_per_s, velocity]() -> ptu::Encoded {
                               const auto v = d->counts_of(Axis::pan, deg_per_s);
                               if (!v) return ptu::EncodeError::bad_enum;
                               *velocity = *v;
                               return ptu::encode_velocity(Axis::pan, *v);
                           },
                           t, {}}},
                         std::move(done));
        c->finish = [d, velocity](const CommandResult&) {
            d->desired_pan_velocity = *velocity;
            d->update([&](Status& x) { x.pan_velocity = *velocity; });
            return false;
        };
        d->enqueue(std::move(c));
    });
}

void PtuDriver::halt(Completion done) {
    impl_->guarded("halt", [&] {
        auto* d = impl_.get();
        const auto t = d->opt.query_timeout;
        auto c = d->make({{[] { return ptu::encode_halt(); }, t, {}},
                          {[] { return ptu::encode_control_mode(ptu::ControlMode::independent); }, t, {}}},
                         std::move(done));
        // Forget the velocity at once: a reconnect before H goes out must not restart the spin.
        d->desired_pan_velocity.reset();
        d->update([](Status& x) { x.pan_velocity.reset(); });
        d->enqueue(std::move(c));
    });
}

void PtuDriver::reset(ptu::ResetTarget target, Completion done) {
    impl_->guarded("reset", [&] {
        impl_->enqueue(impl_->make({{[target] { return ptu::encode_reset(target); }, impl_->opt.reset_timeout, {}}},
                                   std::move(done)));
    });
}

void PtuDriver::raw(const std::string& request, milliseconds timeout, Completion done) {
    impl_->guarded("raw", [&] {
        std::string bytes = request;
        while (!bytes.empty() && (bytes.back() == ' ' || bytes.back() == '\r' || bytes.back() == '\n')) bytes.pop_back();
        const bool valid = !bytes.empty() && bytes.find_first_of(" \r\n") == std::string::npos;
        bytes += ' ';
        impl_->enqueue(impl_->make({{[bytes, valid]() -> ptu::Encoded {
                                         if (!valid) return ptu::EncodeError::bad_mnemonic;
                                         return bytes;
                                     },
                                     timeout, {}}},
                                   std::move(done)));
    });
}

}  // namespace r2d::ptu_d48e
