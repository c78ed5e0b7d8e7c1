#include "r2d/daemon/device_address.hpp"

#include "r2d/transport/serial.hpp"
#include "r2d/transport/tcp.hpp"

#include <algorithm>

namespace r2d::daemon {

std::string DeviceAddress::text() const {
    if (kind == Kind::serial) return path;
    const bool v6 = host.find(':') != std::string::npos;
    return "tcp://" + (v6 ? "[" + host + "]" : host) + ":" + port;
}

std::variant<DeviceAddress, std::string> parse_device_address(std::string_view text) {
    constexpr std::string_view scheme = "tcp://";
    DeviceAddress a;
    if (text.substr(0, scheme.size()) == scheme) {
        a.kind = DeviceAddress::Kind::tcp;
        const std::string_view rest = text.substr(scheme.size());
        // split_host_port also checks the port: digits only, 1..65535.
        if (!transport::split_host_port(rest, a.host, a.port))
            return std::string("expected tcp://HOST:PORT (IPv6 as tcp://[ADDR]:PORT, port 1..65535), got '") +
                   std::string(text) + "'";
        return a;
    }
    if (text.empty() || text.front() != '/')
        return std::string("expected tcp://HOST:PORT or an absolute device path, got '") + std::string(text) + "'";
    if (std::any_of(text.begin(), text.end(), [](unsigned char c) { return c < 0x20 || c == 0x7f; }))
        return "the device path contains a control character";
    a.path = std::string(text);
    return a;
}

std::unique_ptr<transport::Transport> make_transport(boost::asio::io_context& io, const DeviceAddress& address,
                                                     unsigned serial_baud) {
    if (address.kind == DeviceAddress::Kind::tcp)
        return std::make_unique<transport::TcpTransport>(io, address.host, address.port);
    transport::SerialOptions o;
    o.baud = serial_baud;
    return std::make_unique<transport::SerialTransport>(io, address.path, o);
}

}  // namespace r2d::daemon
