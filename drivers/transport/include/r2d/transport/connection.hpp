// The device-independent connection life cycle of a driver: open -> handshake -> established
// -> loss -> backoff -> reopen (or stop), with a generation counter that turns the handlers of an
// ended connection into no-ops. The device (handshake, reading, what counts as a good
// connection) stays in the driver, which derives from Connection (CRTP) and supplies hooks.
#pragma once

#include "r2d/common/log.hpp"
#include "r2d/common/result.hpp"
#include "r2d/transport/transport.hpp"

#include <boost/asio/io_context.hpp>
#include <boost/asio/steady_timer.hpp>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <exception>
#include <memory>
#include <mutex>
#include <span>
#include <string>
#include <string_view>
#include <utility>

namespace r2d::transport {

/// Reconnect delay: the first delay, doubled after each failure up to the maximum, back to the
/// first after a good connection.
class Backoff {
public:
    Backoff(std::chrono::milliseconds initial, std::chrono::milliseconds max) noexcept
        : initial_(initial), max_(max), delay_(initial) {}
    /// Back to the first delay (on start, or after a good connection).
    void reset() noexcept { delay_ = initial_; }
    /// The delay to wait now; the one after it is doubled.
    [[nodiscard]] std::chrono::milliseconds next() noexcept {
        const auto d = delay_;
        delay_ = std::min(delay_ * 2, max_);
        return d;
    }

private:
    std::chrono::milliseconds initial_, max_, delay_;
};

/// What the life cycle needs to know of the driver's options.
struct ConnectionPolicy {
    std::chrono::milliseconds backoff_initial{100};
    std::chrono::milliseconds backoff_max{5000};
    /// Reconnect after a loss; when false (or the transport cannot reopen) the driver stops.
    bool reconnect = true;
};

/// Base of a driver's shared state (CRTP). `StatusT` has `state`, `last_error`, `device`,
/// `connection` and `counters.{open_failures, connection_losses, handshake_failures,
/// reconnects}`; `decltype(StatusT::state)` has `opening`, `backoff`, `stopped`.
/// `Derived` has a `phase` whose enum `Derived::Phase` has `opening`, `backoff`, `stopped`, and:
///   Result<> validate_options() const;               // the options are usable
///   void on_starting();                              // start(), just before the first open
///   bool connected() const;                          // the phase is past a successful open
///   void on_opened(std::uint64_t generation);        // begin the device handshake
///   void on_connection_ending();                     // lose(): stop the connection's timers
///   void on_connection_lost(const std::string& why); // lose(): after the transport closed
///   void on_given_up(const std::string& why);        // no reconnect: end what still waits
///   void notify_state(State, const std::string& why);// call the host's state callback
///   void on_bytes_arrived(std::int64_t host_ns);     // a read returned bytes (deadlines)
///   void on_decoded(Outcome, std::int64_t host_ns);  // one decoder outcome but need_more
/// and the members `rx` (the read buffer, sized) and `decoder` (feed(in) -> {consumed, outcome}).
/// All of it runs on the io thread, except snapshot().
template <class Derived, class StatusT>
class Connection : public std::enable_shared_from_this<Derived> {
public:
    using State = decltype(StatusT::state);

    Connection(boost::asio::io_context& io, std::unique_ptr<Transport> transport, std::string log_name,
               const ConnectionPolicy& policy)
        : tr(std::move(transport)), log(std::move(log_name)), retry_timer(io),
          backoff(policy.backoff_initial, policy.backoff_max), reconnect_(policy.reconnect) {
        st.device = tr->name();
    }

    std::unique_ptr<Transport> tr;
    r2d::log::Logger log;
    r2d::log::Throttle throttle{std::chrono::seconds(5)};
    boost::asio::steady_timer retry_timer;
    std::uint64_t gen = 0;     ///< connection attempt; stale handlers compare it
    bool running = false;
    bool established = false;  ///< this connection got good (streaming, ready)
    bool had_loss = false;     ///< a loss or failure happened since the last good connection
    Backoff backoff;

    mutable std::mutex mutex;  ///< guards st (and whatever else the driver says)
    StatusT st;

    /// Changes the status under the mutex.
    template <class F>
    void update(F&& f) {
        std::lock_guard lock(mutex);
        f(st);
    }

    [[nodiscard]] StatusT snapshot() const {
        std::lock_guard lock(mutex);
        return st;
    }

    /// Runs a handler body; nothing escapes. An unexpected exception ends the connection.
    template <class F>
    void guarded(const char* where, F&& f) noexcept {
        try {
            f();
        } catch (const std::exception& e) {
            log.error(std::string("internal error in ") + where + ": " + e.what());
            try { lose(std::string("internal error: ") + e.what()); } catch (...) {}
        } catch (...) {
            log.error(std::string("internal error in ") + where);
            try { lose("internal error"); } catch (...) {}
        }
    }

    void set_state(State s, const std::string& reason) {
        update([&](StatusT& x) {
            x.state = s;
            if (!reason.empty()) x.last_error = reason;
        });
        derived().notify_state(s, reason);
    }

    /// Validates the options and opens the transport (asynchronously).
    void start() {
        if (running) return;
        if (const Result<> valid = derived().validate_options(); !valid) {
            derived().phase = Derived::Phase::stopped;
            set_state(State::stopped, "invalid options: " + valid.error().message);
            return;
        }
        running = true;
        backoff.reset();
        // A stop() whose last write is still on its way left the transport open: start afresh.
        if (tr->is_open()) tr->close();
        derived().on_starting();
        open_transport();
    }

    /// The shared part of stop(): false when not running. The driver closes the transport.
    bool begin_stop() {
        if (!running) return false;
        running = false;
        ++gen;
        retry_timer.cancel();
        return true;
    }

    /// In backoff: ends the wait and opens at once, with the backoff back at its first delay
    /// (a device that just appeared may need a moment before its node opens; the next failure
    /// then waits the short first delay, not the grown one). In every other state it does
    /// nothing, so it never starts a second open beside one in progress. True when it opened.
    bool retry_now() {
        if (!running || derived().phase != Derived::Phase::backoff) return false;
        // A wait that already expired and is queued sees the new generation and does nothing.
        retry_timer.cancel();
        backoff.reset();
        open_transport();
        return true;
    }

    void open_transport() {
        ++gen;
        derived().phase = Derived::Phase::opening;
        set_state(State::opening, {});
        tr->async_open([self = this->shared_from_this(), g = gen](const Error& e) {
            self->guarded("open", [&] { self->on_open(g, e); });
        });
    }

    void on_open(std::uint64_t g, const Error& e) {
        if (g != gen || !running) return;
        if (e) {
            update([](StatusT& x) { ++x.counters.open_failures; });
            had_loss = true;
            throttle.log(log, r2d::log::Level::warn, "open", e.message);
            after_failure(e.message);
            return;
        }
        log.info("opened " + tr->name());
        established = false;
        derived().on_opened(g);
    }

    /// The connection got good: counts a reconnect when it follows a loss or failure.
    void note_established() {
        established = true;
        if (had_loss) {
            had_loss = false;
            update([](StatusT& x) { ++x.counters.reconnects; });
        }
    }

    /// Ends the connection (or attempt) and schedules the next one.
    void lose(const std::string& reason) {
        if (!running) return;
        if (derived().connected()) {
            update([&](StatusT& x) {
                if (established) ++x.counters.connection_losses;
                else ++x.counters.handshake_failures;
            });
        }
        const std::string text = reason.rfind(tr->name(), 0) == 0 ? reason : tr->name() + ": " + reason;
        throttle.log(log, r2d::log::Level::warn, "loss", text);
        ++gen;
        derived().on_connection_ending();
        tr->close();
        had_loss = true;
        derived().on_connection_lost(reason);
        after_failure(reason);
    }

    /// Reads into the driver's buffer until the connection of generation `g` ends.
    void start_read(std::uint64_t g) {
        auto& rx = derived().rx;
        tr->async_read_some(std::span<char>(rx.data(), rx.size()),
                            [self = this->shared_from_this(), g](const Error& e, std::size_t n, std::int64_t t) {
                                self->guarded("read", [&] { self->on_read(g, e, n, t); });
                            });
    }

    void on_read(std::uint64_t g, const Error& e, std::size_t n, std::int64_t host_ns) {
        if (g != gen || !running) return;
        if (n > 0) {
            update([n](StatusT& x) { x.counters.bytes_received += n; });
            derived().on_bytes_arrived(host_ns);
            std::string_view in(derived().rx.data(), n);
            while (!in.empty()) {
                const auto r = derived().decoder.feed(in);
                in.remove_prefix(r.consumed);
                using Outcome = decltype(r.outcome);
                if (r.outcome != Outcome::need_more) derived().on_decoded(r.outcome, host_ns);
                if (g != gen || !running) return;  // what was decoded ended this connection
                if (r.consumed == 0 && r.outcome == Outcome::need_more) break;
            }
        }
        if (e) {
            if (is_aborted(e.code)) return;
            lose(e.code == eof_error() ? "end of stream (device gone)" : e.message);
            return;
        }
        start_read(g);
    }

    /// Waits the backoff and opens again, or stops when reconnecting is off or impossible.
    void after_failure(const std::string& reason) {
        if (!reconnect_ || !tr->reopenable()) {
            derived().phase = Derived::Phase::stopped;
            running = false;
            derived().on_given_up(reason);
            set_state(State::stopped, reason);
            return;
        }
        derived().phase = Derived::Phase::backoff;
        set_state(State::backoff, reason);
        retry_timer.expires_after(backoff.next());
        retry_timer.async_wait([self = this->shared_from_this(), g = gen](const boost::system::error_code& ec) {
            if (ec || g != self->gen || !self->running) return;
            self->guarded("retry", [&] { self->open_transport(); });
        });
    }

private:
    Derived& derived() noexcept { return static_cast<Derived&>(*this); }
    bool reconnect_;
};

}  // namespace r2d::transport
