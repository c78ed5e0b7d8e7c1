#pragma once
// A transparent TCP relay that records every byte exchanged between a client (MRPT) and the
// simulator. MRPT does not verify SCIP checksums, so the tests check the wire bytes themselves.

#include <cstdint>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace r2d::interop {

/// Bytes recorded for one client connection, in each direction.
struct TappedConnection {
    std::string to_sim;     ///< what the client sent
    std::string to_client;  ///< what the simulator answered
};

/// Listens on 127.0.0.1 at an ephemeral port and relays each accepted connection to the
/// upstream address, one connection at a time, recording both directions.
class TcpTap {
public:
    /// Throws std::runtime_error if the listening socket cannot be created.
    TcpTap(std::string upstream_host, std::uint16_t upstream_port);
    ~TcpTap();
    TcpTap(const TcpTap&) = delete;
    TcpTap& operator=(const TcpTap&) = delete;

    std::uint16_t port() const { return listen_port_; }

    /// A copy of what was recorded so far, one entry per accepted connection.
    std::vector<TappedConnection> connections() const;

    /// Problems met while relaying (failed upstream connect, I/O errors), for the test log.
    std::vector<std::string> errors() const;

private:
    void run();
    void relay(int client_fd);
    void note_error(const std::string& what);

    std::string upstream_host_;
    std::uint16_t upstream_port_;
    int listen_fd_ = -1;
    int stop_pipe_[2] = {-1, -1};
    std::uint16_t listen_port_ = 0;
    mutable std::mutex mutex_;
    std::vector<TappedConnection> connections_;
    std::vector<std::string> errors_;
    std::thread thread_;
};

}  // namespace r2d::interop
