// The daemon's time: the host's CLOCK_MONOTONIC and timers on the io_context in r2dlidard; a
// manual clock in the in-process tests, which advance it step by step so that every timer fires
// at a known instant, with no sleeps. The parts that wait (the scheduler, the daemon's status,
// watchdog, schedule and stop timers) take a Clock rather than making Asio timers themselves.
#pragma once

#include <boost/asio/io_context.hpp>

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>

namespace r2d::daemon {

/// A one-shot timer. start() replaces a pending wait; cancel() and destruction drop it. The
/// function runs on the io thread, only for the last start() not cancelled.
class Timer {
public:
    virtual ~Timer() = default;
    virtual void start(std::chrono::nanoseconds after, std::function<void()> fire) = 0;
    virtual void cancel() = 0;
};

class Clock {
public:
    virtual ~Clock() = default;
    /// Host time, ns (CLOCK_MONOTONIC, the drivers' stamps' clock, in r2dlidard).
    [[nodiscard]] virtual std::int64_t now_ns() const = 0;
    [[nodiscard]] virtual std::unique_ptr<Timer> make_timer() = 0;
};

/// CLOCK_MONOTONIC (transport::monotonic_now_ns) and steady_timers on `io`.
class SteadyClock final : public Clock {
public:
    explicit SteadyClock(boost::asio::io_context& io) : io_(io) {}
    [[nodiscard]] std::int64_t now_ns() const override;
    [[nodiscard]] std::unique_ptr<Timer> make_timer() override;

private:
    boost::asio::io_context& io_;
};

}  // namespace r2d::daemon
