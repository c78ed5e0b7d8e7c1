// Runs the real driver over a transport on a private io_context and collects what it delivers.
#pragma once

#include "r2d/transport/replay.hpp"
#include "r2d/utm30lx/driver.hpp"

#include <boost/asio/io_context.hpp>
#include <boost/asio/steady_timer.hpp>

#include <chrono>
#include <functional>
#include <memory>
#include <vector>

namespace r2d::test {

/// What the tests compare of a decoded scan.
struct ScanRecord {
    std::uint64_t connection = 0;
    std::uint32_t raw_stamp_ms = 0;
    std::uint64_t stamp_ms = 0;
    std::int64_t host_step0_ns = 0;
    std::int64_t host_receive_ns = 0;
    std::vector<std::uint32_t> ranges_mm;
    std::vector<std::uint32_t> intensities;
    bool timing_settled = false;
    bool operator==(const ScanRecord&) const = default;
};

inline ScanRecord record_of(const utm30lx::Scan& s) {
    return {s.connection, s.sensor_stamp_raw_ms, s.sensor_stamp_ms, s.host_step0_ns, s.host_receive_ns,
            s.ranges_mm, s.intensities, s.timing_settled};
}

class DriverHarness {
public:
    using TransportFactory = std::function<std::unique_ptr<transport::Transport>(boost::asio::io_context&)>;

    DriverHarness(const TransportFactory& make_transport, utm30lx::DriverOptions options) {
        auto t = make_transport(io_);
        transport_ = t.get();
        driver_ = std::make_unique<utm30lx::Utm30lxDriver>(
            io_, std::move(t), options, [this](const utm30lx::Scan& s) {
                scans.push_back(record_of(s));
                if (on_scan) on_scan(s);
            },
            [this](utm30lx::State s, const std::string&) { states.push_back(s); });
    }

    ~DriverHarness() {
        // Destroy the driver, then let its cancelled handlers run so nothing outlives io_.
        driver_.reset();
        io_.restart();
        io_.poll();
    }
    DriverHarness(const DriverHarness&) = delete;
    DriverHarness& operator=(const DriverHarness&) = delete;

    /// Runs until `done()` holds (checked every 10 ms), the driver stops, or `limit` passes.
    /// Returns true when `done()` held.
    bool run(std::chrono::milliseconds limit, const std::function<bool()>& done = {}) {
        driver_->start();
        return run_more(limit, done);
    }
    bool run_more(std::chrono::milliseconds limit, const std::function<bool()>& done = {}) {
        const auto end = std::chrono::steady_clock::now() + limit;
        io_.restart();
        while (std::chrono::steady_clock::now() < end) {
            io_.run_for(std::chrono::milliseconds(10));
            if (done && done()) return true;
            const auto st = driver_->status().state;
            if (st == utm30lx::State::stopped) return done ? done() : true;
            if (io_.stopped()) io_.restart();
        }
        return done ? done() : false;
    }

    utm30lx::Utm30lxDriver& driver() { return *driver_; }
    [[nodiscard]] utm30lx::Status status() const { return driver_->status(); }
    /// The transport given to the driver (owned by it).
    template <class T>
    T& transport() { return dynamic_cast<T&>(*transport_); }
    boost::asio::io_context& io() { return io_; }
    std::vector<ScanRecord> scans;
    std::vector<utm30lx::State> states;
    std::function<void(const utm30lx::Scan&)> on_scan;

private:
    boost::asio::io_context io_;
    transport::Transport* transport_ = nullptr;
    std::unique_ptr<utm30lx::Utm30lxDriver> driver_;
};

}  // namespace r2d::test
