// TCP client transport (Ethernet Hokuyo units, the simulator's TCP port).
#pragma once

#include "r2d/transport/transport.hpp"

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/steady_timer.hpp>

#include <chrono>
#include <memory>

namespace r2d::transport {
namespace detail {
template <class Stream>
class WriteQueue;
}  // namespace detail

/// Options of a TCP connection.
struct TcpOptions {
    /// Resolve + connect must finish within this time, or the open fails with timed_out.
    std::chrono::milliseconds connect_timeout{2000};
};

/// A TCP client with a connect timeout and TCP_NODELAY (commands are a few bytes each).
class TcpTransport final : public Transport {
public:
    TcpTransport(boost::asio::io_context& io, std::string host, std::string port,
                 TcpOptions options = {});
    ~TcpTransport() override;

    [[nodiscard]] const std::string& name() const noexcept override { return name_; }
    void async_open(OpenHandler handler) override;
    void async_read_some(std::span<char> buffer, IoHandler handler) override;
    void async_write(std::string bytes, IoHandler handler) override;
    void close() noexcept override;
    [[nodiscard]] bool is_open() const noexcept override { return socket_.is_open() && connected_; }

private:
    boost::asio::io_context& io_;
    std::string host_;
    std::string port_;
    std::string name_;
    TcpOptions options_;
    boost::asio::ip::tcp::resolver resolver_;
    boost::asio::ip::tcp::socket socket_;
    boost::asio::steady_timer connect_timer_;
    bool connected_ = false;
    std::uint64_t open_generation_ = 0;
    std::unique_ptr<detail::WriteQueue<boost::asio::ip::tcp::socket>> writes_;
};

}  // namespace r2d::transport
