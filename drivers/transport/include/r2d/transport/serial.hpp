// Serial port (USB CDC-ACM /dev/ttyACM*, or a pty slave) in raw mode.
#pragma once

#include "r2d/transport/transport.hpp"

#include <boost/asio/io_context.hpp>
#include <boost/asio/posix/stream_descriptor.hpp>

#include <memory>

namespace r2d::transport {
namespace detail {
template <class Stream>
class WriteQueue;
}  // namespace detail

/// Options of a serial port.
struct SerialOptions {
    /// Line rate set with cfsetspeed. USB CDC-ACM and ptys ignore it; real RS-232 adapters do not.
    unsigned baud = 115200;
    /// Take the port exclusively (TIOCEXCL), so that a second process cannot open it and steal
    /// bytes. A pty slave accepts it too.
    bool exclusive = true;
};

/// A tty opened with open(2) O_RDWR|O_NOCTTY|O_NONBLOCK, set to raw 8N1 with cfmakeraw, and
/// driven through an asio posix::stream_descriptor. Every error names the path.
class SerialTransport final : public Transport {
public:
    SerialTransport(boost::asio::io_context& io, std::string path, SerialOptions options = {});
    ~SerialTransport() override;

    [[nodiscard]] const std::string& name() const noexcept override { return name_; }
    void async_open(OpenHandler handler) override;
    void async_read_some(std::span<char> buffer, IoHandler handler) override;
    void async_write(std::string bytes, IoHandler handler) override;
    void close() noexcept override;
    [[nodiscard]] bool is_open() const noexcept override { return stream_.is_open(); }

    [[nodiscard]] const std::string& path() const noexcept { return path_; }

private:
    boost::asio::io_context& io_;
    std::string path_;
    std::string name_;
    SerialOptions options_;
    boost::asio::posix::stream_descriptor stream_;
    std::unique_ptr<detail::WriteQueue<boost::asio::posix::stream_descriptor>> writes_;
};

}  // namespace r2d::transport
