#include "r2d/utm30lx/driver.hpp"

#include "r2d/common/log.hpp"
#include "r2d/scip/decoder.hpp"
#include "r2d/scip/encoding.hpp"
#include "r2d/transport/connection.hpp"

#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>

#include <cmath>
#include <mutex>
#include <variant>

namespace r2d::utm30lx {
namespace asio = boost::asio;
using transport::Error;
using Clock = std::chrono::steady_clock;

std::string_view to_string(State s) noexcept {
    switch (s) {
        case State::absent: return "absent";
        case State::opening: return "opening";
        case State::identifying: return "identifying";
        case State::streaming: return "streaming";
        case State::backoff: return "backoff";
        case State::stopped: return "stopped";
    }
    return "?";
}

Result<> validate(const DriverOptions& o) {
    if (o.scan_command != scip::Command::me && o.scan_command != scip::Command::md)
        return fail("scan command must be ME or MD");
    if (o.cluster > 99) return fail("cluster must be 0..99");
    if (o.interval > 9) return fail("interval must be 0..9");
    if (o.start_step && o.end_step && *o.end_step < *o.start_step) return fail("end step is below start step");
    if (o.tm_round_trips < 1 || o.tm_round_trips > 100) return fail("TM round trips must be 1..100");
    if (static_cast<std::size_t>(o.tm_round_trips) < o.clock.min_samples)
        return fail("TM round trips must be at least the clock model's min_samples");
    if (o.request_timeout.count() <= 0 || o.stream_timeout.count() <= 0) return fail("timeouts must be positive");
    if (o.backoff_initial.count() <= 0 || o.backoff_max < o.backoff_initial)
        return fail("backoff must be positive with max >= initial");
    if (o.tm_round_trips_grid < 1 || o.tm_round_trips_grid > 100) return fail("TM round trips on the scan grid must be 1..100");
    if (static_cast<std::size_t>(o.tm_round_trips_grid) < o.clock.min_samples)
        return fail("TM round trips on the scan grid must be at least the clock model's min_samples");
    if (o.clock_period.count() < 0) return fail("clock period must be >= 0");
    if (o.clock_period_first.count() < 0) return fail("first clock period must be >= 0");
    if (!(o.settled_drift_sigma_ppm > 0.0)) return fail("settled drift sigma must be positive");
    return {};
}

namespace {
/// How often the watchdog checks the deadline: fine enough for 100+ ms timeouts, cheap.
constexpr auto kWatchdogTick = std::chrono::milliseconds(20);
/// TM1 pacing for a unit that answers on its scan grid (sim/README.md, reply latency): how
/// early before the next boundary a TM1 is aimed at first, and at the least.
constexpr double kTm1FirstLeadPeriods = 0.25;
constexpr std::int64_t kTm1MinLeadNs = 1'000'000;
/// Between the TM1s of a unit that answers at once: the round trips then sample the timer's
/// millisecond at spread phases (0.37 ms shares no small multiple with 1 ms), which pins the
/// offset below the truncation (ClockModel).
constexpr std::int64_t kTm1SpreadNs = 370'000;
const std::string kSensorWorksWell = "Sensor works well.";
}  // namespace

struct Utm30lxDriver::Impl : transport::Connection<Utm30lxDriver::Impl, Status> {
    enum class Phase : std::uint8_t {
        idle, opening, drain, drain_tm2, vv, pp, ii, tm0, tm1, tm2, start_stream, streaming,
        pause_qt, backoff, stopped,
    };

    Impl(asio::io_context& io_, std::unique_ptr<transport::Transport> t, DriverOptions o, ScanSink s,
         StateSink ss)
        : Connection(io_, std::move(t), "utm30lx", {o.backoff_initial, o.backoff_max, o.reconnect}), io(io_),
          opt(std::move(o)), on_scan(std::move(s)), on_state(std::move(ss)), clock(opt.clock), watchdog(io_),
          tm1_timer(io_) {
        rx.resize(64 * 1024);
    }

    asio::io_context& io;
    DriverOptions opt;
    ScanSink on_scan;
    StateSink on_state;
    scip::Decoder decoder;
    std::vector<char> rx;
    ClockModel clock;
    /// The scans' untruncated stamps (clock_model.hpp), the scans counted by their stamps; the
    /// count goes on across the stream's clock pauses.
    ScanTimeline timeline;
    std::optional<std::uint64_t> timeline_stamp;
    std::int64_t timeline_scan = 0;
    scip::TimestampExtender extender;
    asio::steady_timer watchdog;
    std::uint64_t watchdog_gen = 0;
    bool deadline_armed = false;
    Clock::time_point deadline;
    Clock::time_point last_tick;  // when on_tick last ran
    Phase phase = Phase::idle;
    int qt_attempts = 0;
    bool tm2_tried = false;
    std::vector<ClockSample> samples;
    std::int64_t tm1_send_ns = 0;
    std::uint64_t tm1_seq = 0;  ///< matches a TM1 write completion to the request it belongs to
    bool tm1_written = false;   ///< the current TM1's write completion has run
    /// A TM1 reply that arrived before its write completion ran: (receive time, sensor value).
    std::optional<std::pair<std::int64_t, std::uint32_t>> tm1_early_reply;
    /// A unit that answers on its scan grid gives ~one-period round trips whose midpoint is up
    /// to half a period from the instant it read its timer. Its TM1s are then sent to arrive
    /// shortly before a boundary (`tm1_lead_ns` before it, adapted), so that some round trips
    /// are short and the RTT filter keeps those.
    bool tm1_paced = false;
    std::int64_t tm1_lead_ns = 0;
    asio::steady_timer tm1_timer;
    std::int64_t last_clock_host_ns = 0;
    std::size_t clock_bursts = 0;  ///< on this connection
    std::int64_t first_clock_host_ns = 0;  ///< when this connection's first burst ended
    std::int64_t stream_start_host_ns = 0;
    std::shared_ptr<const scan::ScanGeometry> geometry;
    scip::ScanRequest request;
    std::string request_bytes;
    double scan_period_ms = 25.0;
    bool have_prev_stamp = false;
    std::uint64_t prev_stamp = 0;
    Scan scan;

    // ---- lifecycle hooks (transport::Connection) -----------------------------------------------

    Result<> validate_options() const { return validate(opt); }
    void on_starting() { start_watchdog(); }
    bool connected() const { return phase >= Phase::drain && phase <= Phase::pause_qt; }
    void on_connection_ending() {
        deadline_armed = false;
        tm1_timer.cancel();
    }
    void on_connection_lost(const std::string&) { decoder.reset(); }
    void on_given_up(const std::string&) { watchdog.cancel(); }

    void notify_state(State s, const std::string& reason) {
        if (on_state) {
            try {
                on_state(s, reason);
            } catch (...) {
                log.error("state callback threw; ignored");
            }
        }
    }

    void stop(bool send_qt) {
        if (!begin_stop()) return;
        deadline_armed = false;
        watchdog.cancel();
        tm1_timer.cancel();
        const bool was_connected = tr->is_open() && connected();
        phase = Phase::idle;
        if (was_connected && send_qt) {
            // Leave the sensor idle for the next client; close once the QT is out (or failed).
            tr->async_write("QT\n", [self = shared_from_this()](const Error&, std::size_t, std::int64_t) {
                if (!self->running) self->tr->close();
            });
        } else {
            tr->close();
        }
        set_state(State::absent, "stopped by host");
    }

    /// Opened: reset the per-connection state and begin the handshake.
    void on_opened(std::uint64_t g) {
        decoder.reset();
        extender.reset();
        clock.reset();
        timeline.reset();
        timeline_stamp.reset();
        timeline_scan = 0;
        clock_bursts = 0;
        geometry.reset();
        qt_attempts = 0;
        tm2_tried = false;
        update([](Status& x) {
            ++x.connection;
            x.clock_valid = false;
            x.drift_ppm.reset();
            x.drift_sigma_ppm.reset();
            x.stamp_width_ms = 1.0;
            x.timing_settled = false;
        });
        set_state(State::identifying, {});
        start_read(g);
        // A bare LF first ends any half-written command a previous client left in the sensor.
        send("\nQT\n", Phase::drain);
    }

    // ---- timers -----------------------------------------------------------------------------

    void start_watchdog() {
        last_tick = Clock::now();
        arm_watchdog(++watchdog_gen);
    }

    void arm_watchdog(std::uint64_t g) {
        watchdog.expires_after(kWatchdogTick);
        watchdog.async_wait([self = shared_from_this(), g](const boost::system::error_code& ec) {
            // A stale generation belongs to a watchdog replaced by stop() + start().
            if (ec || g != self->watchdog_gen || !self->running) return;
            self->guarded("watchdog", [&] { self->on_tick(); });
            if (self->running && g == self->watchdog_gen) self->arm_watchdog(g);
        });
    }

    void arm_deadline(std::chrono::milliseconds d) {
        deadline = Clock::now() + d;
        deadline_armed = true;
    }

    void on_tick() {
        // A tick much later than its period means this process did not run (stopped, starved
        // of CPU): the device's bytes may be waiting unread, and this tick may run before the
        // read that would take them. The time not run is not the device's silence.
        const Clock::time_point now = Clock::now();
        const auto not_run = now - last_tick - kWatchdogTick;
        last_tick = now;
        if (deadline_armed && not_run > kWatchdogTick) deadline += not_run;
        if (!deadline_armed || now < deadline) return;
        deadline_armed = false;
        update([](Status& x) { ++x.counters.timeouts; });
        switch (phase) {
            case Phase::drain:
                if (++qt_attempts < 3) {
                    log.debug("no QT reply yet, sending QT again");
                    send("QT\n", Phase::drain);
                    return;
                }
                lose("no reply to QT (" + std::to_string(qt_attempts) + " attempts)");
                return;
            case Phase::streaming:
                lose("no data for " + std::to_string(opt.stream_timeout.count()) + " ms");
                return;
            default:
                lose("timeout waiting for the " + phase_reply_name() + " reply");
                return;
        }
    }

    std::string phase_reply_name() const {
        switch (phase) {
            case Phase::drain: return "QT";
            case Phase::drain_tm2: return "TM2";
            case Phase::vv: return "VV";
            case Phase::pp: return "PP";
            case Phase::ii: return "II";
            case Phase::tm0: return "TM0";
            case Phase::tm1: return "TM1";
            case Phase::tm2: return "TM2";
            case Phase::start_stream: return std::string(scip::symbol(opt.scan_command));
            case Phase::pause_qt: return "QT (clock pause)";
            default: return "?";
        }
    }

    // ---- I/O --------------------------------------------------------------------------------

    void send(std::string bytes, Phase next) {
        phase = next;
        arm_deadline(opt.request_timeout);
        if (next == Phase::tm1) {
            ++tm1_seq;
            tm1_written = false;
            tm1_early_reply.reset();
        }
        tr->async_write(std::move(bytes), [self = shared_from_this(), g = gen, next, seq = tm1_seq](
                                              const Error& e, std::size_t, std::int64_t host_ns) {
            if (g != self->gen) return;
            self->guarded("write", [&] {
                if (e) {
                    if (!transport::is_aborted(e.code)) self->lose(e.message);
                    return;
                }
                // The write completion is the moment the request left: the TM1 send time.
                // Only this time enters the clock model, so that a replay (which hands back the
                // recorded completion time) reproduces the estimate exactly.
                if (next == Phase::tm1 && self->phase == Phase::tm1 && seq == self->tm1_seq) {
                    self->tm1_send_ns = host_ns;
                    self->tm1_written = true;
                    if (self->tm1_early_reply) {
                        const auto [recv_ns, value] = *self->tm1_early_reply;
                        self->tm1_early_reply.reset();
                        self->on_tm1_sample(recv_ns, value);
                    }
                }
            });
        });
    }

    void on_bytes_arrived(std::int64_t /*host_ns*/) {
        if (phase == Phase::streaming) arm_deadline(opt.stream_timeout);
    }

    void on_decoded(scip::Decoder::Outcome outcome, std::int64_t host_ns) {
        if (outcome == scip::Decoder::Outcome::reply) on_reply(decoder.reply(), host_ns);
        else if (outcome == scip::Decoder::Outcome::error) on_decode_error(decoder.error());
    }

    // ---- protocol ---------------------------------------------------------------------------

    void fail(const std::string& reason) { lose(reason); }

    void count_variants(const scip::Reply& r) {
        std::size_t variants = 0;
        for (const auto& line : r.info) {
            if (line.checksum_variant) {
                ++variants;
                log.debug(std::string(scip::symbol(r.command)) + " line " + line.key +
                          ": checksum matches a tolerated variant, not the spec rule");
            }
        }
        if (variants > 0) update([variants](Status& x) { x.counters.info_checksum_variants += variants; });
    }

    std::string refused(const scip::Reply& r) const {
        return std::string(scip::symbol(r.command)) + " refused with status " + std::string(r.status.text()) +
               " (" + std::string(scip::status_meaning(r.command, r.status)) + ")";
    }

    void on_reply(const scip::Reply& r, std::int64_t host_ns) {
        switch (phase) {
            case Phase::drain:
            case Phase::drain_tm2: return on_drain_reply(r);
            case Phase::vv:
            case Phase::pp:
            case Phase::ii: return on_identity_reply(r);
            case Phase::tm0:
            case Phase::tm1:
            case Phase::tm2: return on_clock_reply(r, host_ns);
            case Phase::start_stream:
                if (r.command != opt.scan_command) return;
                if (r.kind == scip::ReplyKind::status && r.status.accepted()) {
                    begin_streaming(host_ns);
                    return;
                }
                if (r.kind == scip::ReplyKind::scan) {  // acknowledgement lost; the stream runs
                    begin_streaming(host_ns);
                    on_stream_reply(r, host_ns);
                    return;
                }
                return fail(refused(r));
            case Phase::streaming:
            case Phase::pause_qt:
                if (phase == Phase::pause_qt && r.command == scip::Command::qt) {
                    begin_clock_burst();
                    return;
                }
                on_stream_reply(r, host_ns);
                return;
            default:
                return;
        }
    }

    /// QT (and TM2 before it when QT is refused) until the sensor is quiet.
    void on_drain_reply(const scip::Reply& r) {
        if (phase == Phase::drain_tm2) {
            if (r.command == scip::Command::tm2) send("QT\n", Phase::drain);
            return;
        }
        if (r.command != scip::Command::qt) return;  // stream leftovers: drained
        if (r.status.accepted()) {
            send("VV\n", Phase::vv);
        } else if (!tm2_tried) {
            // A previous client may have left the sensor in time-adjust mode, where QT is
            // refused (0E or 10): leave it and try again.
            tm2_tried = true;
            log.info("QT refused (" + std::string(r.status.text()) + "), sending TM2 first");
            send("TM2\n", Phase::drain_tm2);
        } else {
            fail(refused(r));
        }
    }

    /// VV, PP, II: the sensor's identity, its scan geometry and its state.
    void on_identity_reply(const scip::Reply& r) {
        const scip::Command expected = phase == Phase::vv ? scip::Command::vv
                                       : phase == Phase::pp ? scip::Command::pp
                                                            : scip::Command::ii;
        if (r.command != expected) return;
        if (!r.status.accepted()) return fail(refused(r));
        count_variants(r);
        if (phase == Phase::vv) {
            update([&](Status& x) {
                x.identity.vendor = r.info_value("VEND");
                x.identity.product = r.info_value("PROD");
                x.identity.firmware = r.info_value("FIRM");
                x.identity.protocol = r.info_value("PROT");
                x.identity.serial = r.info_value("SERI");
            });
            send("PP\n", Phase::pp);
        } else if (phase == Phase::pp) {
            if (!configure_from_pp(r)) return;
            send("II\n", Phase::ii);
        } else {
            const std::string stat(r.info_value("STAT"));
            if (stat != kSensorWorksWell) log.warn("II STAT is \"" + stat + "\", not \"" + kSensorWorksWell + "\"");
            update([&](Status& x) { x.identity.sensor_status = stat; });
            begin_clock_burst();
        }
    }

    /// TM0, TM1 round trips, TM2: a clock burst.
    void on_clock_reply(const scip::Reply& r, std::int64_t host_ns) {
        if (phase == Phase::tm0) {
            if (r.command != scip::Command::tm0) return;
            // 02: already in adjust mode, which is where we want to be.
            if (!r.status.accepted() && r.status != scip::Status::of('0', '2')) return fail(refused(r));
            send("TM1\n", Phase::tm1);
        } else if (phase == Phase::tm1) {
            if (r.command != scip::Command::tm1) return;
            if (r.kind != scip::ReplyKind::time) return fail(refused(r));
            if (!tm1_written) {
                tm1_early_reply.emplace(host_ns, r.timestamp_ms);  // completes in the write handler
                return;
            }
            on_tm1_sample(host_ns, r.timestamp_ms);
        } else {
            if (r.command != scip::Command::tm2) return;
            // 03: not in adjust mode; harmless here.
            if (!r.status.accepted() && r.status != scip::Status::of('0', '3')) return fail(refused(r));
            if (!finish_clock_burst(host_ns)) return;
            send(request_bytes, Phase::start_stream);
        }
    }

    void on_tm1_sample(std::int64_t receive_ns, std::uint32_t value) {
        samples.push_back({tm1_send_ns, receive_ns, extender.extend(value)});
        const std::int64_t wait_ns = tm1_pause_ns(receive_ns - tm1_send_ns);
        if (static_cast<int>(samples.size()) >= (tm1_paced ? opt.tm_round_trips_grid : opt.tm_round_trips)) {
            send("TM2\n", Phase::tm2);
            return;
        }
        if (wait_ns <= 0) {
            send("TM1\n", Phase::tm1);
            return;
        }
        // Decided from transport times only, so a replay waits the same and asks the same.
        tm1_timer.expires_after(std::chrono::nanoseconds(wait_ns));
        tm1_timer.async_wait([self = shared_from_this(), g = gen](const boost::system::error_code& ec) {
            if (ec || g != self->gen || !self->running || self->phase != Phase::tm1) return;
            self->guarded("tm1 pacing", [&] { self->send("TM1\n", Phase::tm1); });
        });
    }

    /// How long to wait after a TM1 reply before the next TM1: for a unit that answers at once,
    /// what is left of kTm1SpreadNs; for one that answers on its scan grid, the reply marks a
    /// boundary, and the next
    /// TM1 is aimed `tm1_lead_ns` before the following one: halved after a round trip that made
    /// it, doubled after one that missed it.
    std::int64_t tm1_pause_ns(std::int64_t rtt_ns) {
        const auto period_ns = static_cast<std::int64_t>(scan_period_ms * 1e6);
        if (!tm1_paced) {
            if (rtt_ns <= period_ns / 4) return std::max<std::int64_t>(0, kTm1SpreadNs - rtt_ns);
            tm1_paced = true;
            tm1_lead_ns = static_cast<std::int64_t>(static_cast<double>(period_ns) * kTm1FirstLeadPeriods);
            log.debug("TM1 round trip of " + std::to_string(rtt_ns / 1000) + " us: pacing TM1 to the scan grid");
        } else if (rtt_ns < period_ns / 2) {
            tm1_lead_ns = std::max(kTm1MinLeadNs, tm1_lead_ns / 2);
        } else {
            tm1_lead_ns = std::min(period_ns / 2, tm1_lead_ns * 2);
        }
        return period_ns - tm1_lead_ns;
    }

    bool configure_from_pp(const scip::Reply& r) {
        auto g = scan::ScanGeometry::from_pp([&r](std::string_view key) { return r.info_value(key); });
        if (!g) {
            fail("PP reply unusable: " + g.error().message);
            return false;
        }
        auto geo = std::make_shared<const scan::ScanGeometry>(std::move(*g));
        const auto& pp = geo->pp();
        scip::ScanRequest req;
        req.command = opt.scan_command;
        req.start_step = opt.start_step.value_or(static_cast<std::uint16_t>(pp.amin));
        req.end_step = opt.end_step.value_or(static_cast<std::uint16_t>(pp.amax));
        req.cluster = opt.cluster;
        req.interval = opt.interval;
        req.count = 0;
        if (req.start_step < pp.amin || req.end_step > pp.amax || req.end_step < req.start_step) {
            fail("requested steps " + std::to_string(req.start_step) + ".." + std::to_string(req.end_step) +
                 " are outside the sensor's " + std::to_string(pp.amin) + ".." + std::to_string(pp.amax));
            return false;
        }
        auto enc = scip::encode_scan(req);
        if (auto* ee = std::get_if<scip::EncodeError>(&enc)) {
            fail("cannot encode the scan request: " + std::string(scip::to_string(*ee)));
            return false;
        }
        request = req;
        request_bytes = std::get<std::string>(std::move(enc));
        geometry = std::move(geo);
        scan_period_ms = geometry->scan_period_s() * 1000.0;
        update([&](Status& x) {
            x.pp = pp;
            x.identity.model = r.info_value("MODL");
        });
        return true;
    }

    void begin_clock_burst() {
        samples.clear();
        tm1_paced = false;
        send("TM0\n", Phase::tm0);
    }

    bool finish_clock_burst(std::int64_t host_ns) {
        const auto est = clock.add_burst(samples);
        if (!est) {
            if (!clock.valid()) {
                fail("clock burst: fewer than " + std::to_string(opt.clock.min_samples) +
                     " TM1 round trips passed the RTT filter");
                return false;
            }
            log.warn("clock burst rejected (round trips too slow); keeping the previous estimate");
            update([](Status& x) { ++x.counters.clock_bursts_rejected; });
        } else {
            log.debug("clock offset " + std::to_string(est->offset_ns) + " ns, spread " +
                      std::to_string(est->spread_ns) + " ns, min RTT " + std::to_string(est->min_rtt_ns) +
                      " ns, " + std::to_string(est->samples_used) + " round trips");
            update([&](Status& x) {
                ++x.counters.clock_bursts;
                x.clock_valid = true;
                x.clock_offset_ns = est->offset_ns;
                x.clock_spread_ns = est->spread_ns;
                x.clock_min_rtt_ns = est->min_rtt_ns;
                x.drift_ppm = clock.drift_ppm();
                x.drift_sigma_ppm = clock.drift_sigma_ppm();
            });
        }
        if (clock_bursts++ == 0) first_clock_host_ns = host_ns;
        last_clock_host_ns = host_ns;
        return true;
    }

    /// The host time from one clock burst to the next (DriverOptions::clock_period_first).
    std::int64_t next_clock_burst_ns() const {
        const auto ns = [](std::chrono::milliseconds d) { return std::chrono::duration_cast<std::chrono::nanoseconds>(d).count(); };
        const std::int64_t since_first_ns = last_clock_host_ns - first_clock_host_ns;
        return std::min(ns(opt.clock_period), std::max(ns(opt.clock_period_first), since_first_ns / 10));
    }

    void begin_streaming(std::int64_t host_ns) {
        phase = Phase::streaming;
        arm_deadline(opt.stream_timeout);
        have_prev_stamp = false;  // the pause is no gap
        if (!established) {
            note_established();
            stream_start_host_ns = host_ns;
            log.info("streaming " + std::string(scip::symbol(opt.scan_command)) + " from " + tr->name());
            set_state(State::streaming, {});
        }
    }

    void on_stream_reply(const scip::Reply& r, std::int64_t host_ns) {
        if (r.command != opt.scan_command) {
            log.debug("ignoring a " + std::string(scip::symbol(r.command)) + " reply while streaming");
            return;
        }
        if (r.kind == scip::ReplyKind::scan) {
            on_scan_block(r, host_ns);
        } else if (!r.status.accepted()) {
            const auto num = r.status.number();
            const std::string text = "stream block with status " + std::string(r.status.text()) + " (" +
                                     std::string(scip::status_meaning(r.command, r.status)) + ")";
            if (num && *num >= 50 && *num <= 97) {
                update([](Status& x) { ++x.counters.hw_fault_blocks; });
                throttle.log(log, r2d::log::Level::warn, "hwfault", text);
            } else if (num && *num == 98) {
                update([](Status& x) { ++x.counters.recovery_blocks; });
                throttle.log(log, r2d::log::Level::info, "recovery", text);
            } else {
                update([](Status& x) { ++x.counters.other_status_blocks; });
                throttle.log(log, r2d::log::Level::warn, "status", text);
            }
        }
        if (phase == Phase::streaming) {
            if (host_ns - stream_start_host_ns >=
                std::chrono::duration_cast<std::chrono::nanoseconds>(opt.good_stream).count())
                backoff.reset();
            if (opt.clock_period.count() > 0 && host_ns - last_clock_host_ns >= next_clock_burst_ns()) {
                log.debug("pausing the stream to re-estimate the clock");
                send("QT\n", Phase::pause_qt);
            }
        }
    }

    /// Step 0 of the scan stamped `stamp` on the host clock, through the stamps' line.
    std::int64_t place_step0(std::uint64_t stamp) {
        const double period_ms = scan_period_ms * (1 + request.interval);
        if (timeline_stamp && stamp > *timeline_stamp && period_ms > 0.0) {
            timeline_scan += std::max<std::int64_t>(1, std::llround(static_cast<double>(stamp - *timeline_stamp) / period_ms));
        } else if (timeline_stamp) {
            timeline.reset();
            timeline_scan = 0;
        }
        timeline_stamp = stamp;
        return clock.sensor_ns_to_host_ns(timeline.place_ns(timeline_scan, stamp));
    }

    void on_scan_block(const scip::Reply& r, std::int64_t host_ns) {
        const std::uint64_t stamp = extender.extend(r.timestamp_ms);
        if (have_prev_stamp && stamp == prev_stamp) {
            update([](Status& x) { ++x.counters.stuck_stamps; });
            throttle.log(log, r2d::log::Level::warn, "stuck",
                         "scan stamp " + std::to_string(r.timestamp_ms) + " repeated: scan dropped");
            return;
        }
        const std::uint8_t cluster = r.scan.cluster == 0 ? 1 : r.scan.cluster;
        // ceil(steps / cluster) values, or floor from a unit that drops a partial last cluster.
        const std::size_t steps =
            r.scan.end_step >= r.scan.start_step ? static_cast<std::size_t>(r.scan.end_step - r.scan.start_step) + 1 : 0;
        const std::size_t n = r.ranges_mm.size();
        if ((n != (steps + cluster - 1) / cluster && n != steps / cluster) ||
            (scip::has_intensity(r.command) && r.intensities.size() != n)) {
            update([](Status& x) { ++x.counters.dropped_malformed; });
            throttle.log(log, r2d::log::Level::warn, "count",
                         "scan with " + std::to_string(n) + " values for " + std::to_string(steps) + " steps by " +
                             std::to_string(cluster) + ": dropped");
            return;
        }
        if (have_prev_stamp && stamp > prev_stamp) {
            const double expected_ms = scan_period_ms * (1 + request.interval);
            const auto periods = std::llround(static_cast<double>(stamp - prev_stamp) / expected_ms);
            if (periods > 1) update([periods](Status& x) { x.counters.missed_scans += static_cast<std::uint64_t>(periods - 1); });
        }
        have_prev_stamp = true;
        prev_stamp = stamp;

        std::int64_t step0 = place_step0(stamp);
        if (opt.stamp_at_rear) step0 -= geometry->step_time_offset_ns(geometry->pp().afrt - geometry->pp().ares / 2.0);
        const auto drift_sigma = clock.drift_sigma_ppm();
        const bool settled = timeline.pinned() && drift_sigma && *drift_sigma <= opt.settled_drift_sigma_ppm;
        std::uint64_t seq = 0;
        std::uint64_t connection = 0;
        update([&](Status& x) {
            seq = x.counters.scans_ok++;
            connection = x.connection;
            x.timing_settled = settled;
            x.stamp_width_ms = timeline.width_ms();
        });
        scan.timing_settled = settled;
        scan.seq = seq;
        scan.connection = connection;
        scan.command = r.command;
        scan.sensor_stamp_raw_ms = r.timestamp_ms;
        scan.sensor_stamp_ms = stamp;
        scan.host_receive_ns = host_ns;
        scan.host_step0_ns = step0;
        scan.step_period_ns = geometry->step_period_s() * 1e9;
        scan.start_step = r.scan.start_step;
        scan.end_step = r.scan.end_step;
        scan.cluster = cluster;
        scan.ranges_mm.assign(r.ranges_mm.begin(), r.ranges_mm.end());
        scan.intensities.assign(r.intensities.begin(), r.intensities.end());
        scan.geometry = geometry;
        if (on_scan) {
            try {
                on_scan(scan);
            } catch (const std::exception& e) {
                throttle.log(log, r2d::log::Level::error, "sink", std::string("scan sink threw: ") + e.what());
            } catch (...) {
                throttle.log(log, r2d::log::Level::error, "sink", "scan sink threw");
            }
        }
    }

    void on_decode_error(const scip::DecodeError& e) {
        if (phase == Phase::drain || phase == Phase::drain_tm2) {
            log.debug("drained: " + std::string(scip::to_string(e.kind)) + ": " + e.detail);
            return;
        }
        const char* key = "decode";
        update([&](Status& x) {
            switch (e.kind) {
                case scip::DecodeErrorKind::bad_checksum: ++x.counters.dropped_checksum; key = "checksum"; break;
                case scip::DecodeErrorKind::malformed_line: ++x.counters.dropped_malformed; key = "malformed"; break;
                case scip::DecodeErrorKind::truncated_block: ++x.counters.dropped_truncated; key = "truncated"; break;
                case scip::DecodeErrorKind::unexpected_echo:
                case scip::DecodeErrorKind::oversize_line:
                case scip::DecodeErrorKind::oversize_block: ++x.counters.garbage_errors; key = "garbage"; break;
            }
        });
        throttle.log(log, r2d::log::Level::warn, key,
                     std::string(scip::to_string(e.kind)) + (e.echo.empty() ? "" : " in " + e.echo) + ": " +
                         e.detail + " (dropped)");
    }
};

Utm30lxDriver::Utm30lxDriver(asio::io_context& io, std::unique_ptr<transport::Transport> transport,
                             DriverOptions options, ScanSink on_scan, StateSink on_state)
    : impl_(std::make_shared<Impl>(io, std::move(transport), std::move(options), std::move(on_scan),
                                   std::move(on_state))) {}

Utm30lxDriver::~Utm30lxDriver() {
    // Pending handlers hold the Impl; they see running == false and do nothing.
    impl_->guarded("destructor", [&] { impl_->stop(false); });
    impl_->on_scan = nullptr;
    impl_->on_state = nullptr;
}

void Utm30lxDriver::start() {
    impl_->guarded("start", [&] { impl_->start(); });
}

void Utm30lxDriver::stop() {
    impl_->guarded("stop", [&] { impl_->stop(true); });
}

bool Utm30lxDriver::retry_now() {
    bool opened = false;
    impl_->guarded("retry_now", [&] { opened = impl_->retry_now(); });
    return opened;
}

Status Utm30lxDriver::status() const { return impl_->snapshot(); }

transport::Transport& Utm30lxDriver::transport() noexcept { return *impl_->tr; }

}  // namespace r2d::utm30lx
