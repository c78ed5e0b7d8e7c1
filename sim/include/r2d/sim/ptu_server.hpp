// Transports of the simulated PTU-D48E, on the same io_context and the same simulated clock as
// the UTM-30LX's SimServer: a pty at a stable symlink, a TCP listener (one client at a time, the
// banner on every connect) and the ground-truth trajectory file. Simulated ns = steady_clock
// (CLOCK_MONOTONIC) - epoch, with the epoch shared with SimServer::epoch().
#pragma once

#include "r2d/sim/ptu_device.hpp"

#include <utility>  // before Asio: Boost 1.74 headers use std::exchange

#include <boost/asio/io_context.hpp>

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

namespace r2d::sim {

struct PtuServerOptions {
    std::optional<std::string> pty_link;   ///< symlink path for the pty slave
    std::optional<std::string> tcp_host;   ///< nullopt: no TCP
    std::uint16_t tcp_port = 4000;         ///< 0 picks a free port
    std::optional<std::string> truth_path; ///< JSON lines of the exact trajectory
    double truth_period_ms = 5.0;          ///< simulated time between truth lines
};

class PtuServer {
public:
    /// Opens every listener; throws std::runtime_error naming the path/endpoint on failure.
    PtuServer(boost::asio::io_context& io, PtuDevice& device, const PtuServerOptions& options,
              std::chrono::steady_clock::time_point epoch);
    ~PtuServer();
    PtuServer(const PtuServer&) = delete;
    PtuServer& operator=(const PtuServer&) = delete;

    /// " ptu_tcp=HOST:PORT ptu_pty=LINK" (enabled ones only, leading space).
    [[nodiscard]] std::string ready_fields() const;
    /// A `ptu ...` control request, executed now.
    [[nodiscard]] std::string handle_control(std::string_view line);
    void stop();
    [[nodiscard]] std::uint16_t tcp_port() const;
    [[nodiscard]] std::int64_t now_ns() const;
    /// Host links open now (TCP client, pty).
    [[nodiscard]] std::uint64_t clients() const;

    struct Impl;

private:
    std::unique_ptr<Impl> impl_;
};

/// One truth line (no LF): host_ns, pan_counts, tilt_counts, pan_rad, tilt_rad,
/// pan_vel_pos_per_s, tilt_vel_pos_per_s, sim_ns.
[[nodiscard]] std::string ptu_truth_json_line(const PtuDevice& device, std::int64_t sim_ns, std::int64_t host_ns);

}  // namespace r2d::sim
