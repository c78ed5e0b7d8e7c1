#include "r2d/transport/transport.hpp"

#include <boost/asio/error.hpp>

#include <cerrno>
#include <ctime>

namespace r2d::transport {

std::int64_t monotonic_now_ns() noexcept {
    timespec ts{};
    ::clock_gettime(CLOCK_MONOTONIC, &ts);
    return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

Error make_error(std::string_view device, std::string_view operation, std::error_code code) {
    Error e;
    e.code = code;
    e.message.reserve(device.size() + operation.size() + 48);
    e.message.append(device).append(": ").append(operation).append(": ").append(code.message());
    return e;
}

std::error_code eof_error() noexcept {
    return boost::system::error_code(boost::asio::error::eof);
}

bool is_aborted(const std::error_code& code) noexcept {
    return code == std::error_code(boost::system::error_code(boost::asio::error::operation_aborted)) ||
           code == std::errc::operation_canceled;
}

bool is_device_loss(const std::error_code& code) noexcept {
    if (!code) return false;
    if (code == eof_error()) return true;
    if (code.category() == std::generic_category() || code.category() == std::system_category()) {
        switch (code.value()) {
            case EIO: case ECONNRESET: case EPIPE: case ENODEV: case ENXIO: case EBADF:
            case ENOTCONN: case ECONNABORTED: case ESHUTDOWN: case EHOSTUNREACH: case ENETDOWN:
            case ENETUNREACH: case ETIMEDOUT:
                return true;
            default:
                return false;
        }
    }
    return false;
}

}  // namespace r2d::transport
