// Transports of the simulated UTM-30LX on one Asio io_context: a pseudo-terminal published at
// a stable symlink, a TCP listener (one client at a time), the control socket and the
// ground-truth file. Real time drives the device core through steady_clock -> simulated ns
// (nanoseconds since the server was constructed).
#pragma once

#include "r2d/sim/control.hpp"
#include "r2d/sim/device.hpp"

#include <boost/asio/io_context.hpp>

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

namespace r2d::sim {

struct ServerOptions {
    std::optional<std::string> pty_link;      ///< symlink path to publish the pty slave at
    std::optional<std::string> tcp_host;      ///< e.g. "127.0.0.1"; nullopt: no TCP
    std::uint16_t tcp_port = 10940;           ///< 0 picks a free port
    std::optional<std::string> control_path;  ///< unix stream socket
    std::optional<std::string> truth_path;    ///< ground truth, one JSON line per scan block
    /// Consulted first for every control request: a value is the reply, nullopt passes the
    /// request on to handle_control_request (r2dsim routes `ptu ...` requests to the PTU here).
    std::function<std::optional<std::string>(std::string_view line, std::int64_t now_ns)> control_hook;
};

/// Runs the device on real time and connects it to its transports. Construction opens every
/// listener and throws std::runtime_error naming the path/endpoint on failure.
class SimServer {
public:
    SimServer(boost::asio::io_context& io, Utm30lxDevice& device, const ServerOptions& options);
    ~SimServer();
    SimServer(const SimServer&) = delete;
    SimServer& operator=(const SimServer&) = delete;

    /// "ready tcp=HOST:PORT pty=LINK control=SOCKET" with the enabled transports only.
    [[nodiscard]] std::string ready_line() const;
    /// Closes everything, removes the symlink and the control socket. Idempotent.
    void stop();

    [[nodiscard]] std::uint16_t tcp_port() const;
    /// The current pty slave (e.g. /dev/pts/7); empty when unplugged or disabled.
    [[nodiscard]] std::string pty_slave_path() const;
    [[nodiscard]] ControlContext control_context() const;
    /// Simulated time now.
    [[nodiscard]] std::int64_t now_ns() const;
    /// The steady_clock (CLOCK_MONOTONIC) instant of simulated time 0.
    [[nodiscard]] std::chrono::steady_clock::time_point epoch() const;

    struct Impl;

private:
    std::unique_ptr<Impl> impl_;
};

/// One ground-truth line (no LF) for a scan block as written to a client at `emit_ns`.
[[nodiscard]] std::string truth_json_line(const ScanRecord& scan, std::int64_t emit_ns);

}  // namespace r2d::sim
