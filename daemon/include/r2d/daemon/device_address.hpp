// Where a device is: a serial port (a path such as /dev/r2dlidard/lidar, the udev symlink) or a
// TCP endpoint ("tcp://HOST:PORT": an Ethernet unit, a serial server, or r2dsim). One parser for
// the configuration and one factory for the drivers' byte transports.
#pragma once

#include "r2d/transport/transport.hpp"

#include <boost/asio/io_context.hpp>

#include <memory>
#include <string>
#include <string_view>
#include <variant>

namespace r2d::daemon {

struct DeviceAddress {
    enum class Kind : std::uint8_t { serial, tcp };
    Kind kind = Kind::serial;
    std::string path;  ///< serial: the device node
    std::string host;  ///< tcp
    std::string port;  ///< tcp: 1..65535, digits
    /// Back to the configuration's spelling.
    [[nodiscard]] std::string text() const;
};

/// Parses "tcp://HOST:PORT" (IPv6 as "tcp://[::1]:4000") or an absolute path; the error says
/// what is wrong ("expected tcp://HOST:PORT or an absolute device path", "port 70000 out of
/// range 1..65535", ...).
[[nodiscard]] std::variant<DeviceAddress, std::string> parse_device_address(std::string_view text);

/// The transport for `address`: a SerialTransport at `serial_baud` (USB CDC-ACM ignores the rate)
/// or a TcpTransport.
[[nodiscard]] std::unique_ptr<transport::Transport> make_transport(boost::asio::io_context& io,
                                                                   const DeviceAddress& address,
                                                                   unsigned serial_baud);

}  // namespace r2d::daemon
