#include "r2d/transport/serial.hpp"

#include "write_queue.hpp"

#include <boost/asio/post.hpp>

#include <cerrno>
#include <fcntl.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

namespace r2d::transport {
namespace asio = boost::asio;

namespace {

speed_t to_speed(unsigned baud) {
    switch (baud) {
        // The slow rates a PTU-D48E's host port can be set to (its manual lists them).
        case 600: return B600;
        case 1200: return B1200;
        case 2400: return B2400;
        case 4800: return B4800;
        case 9600: return B9600;
        case 19200: return B19200;
        case 38400: return B38400;
        case 57600: return B57600;
        case 115200: return B115200;
        case 230400: return B230400;
        case 460800: return B460800;
        case 500000: return B500000;
        case 921600: return B921600;
        default: return B0;
    }
}

std::error_code errno_code() { return {errno, std::system_category()}; }

}  // namespace

SerialTransport::SerialTransport(asio::io_context& io, std::string path, SerialOptions options)
    : io_(io),
      path_(std::move(path)),
      name_("serial " + path_),
      options_(options),
      stream_(io),
      writes_(std::make_unique<detail::WriteQueue<asio::posix::stream_descriptor>>()) {}

SerialTransport::~SerialTransport() { close(); }

void SerialTransport::async_open(OpenHandler handler) {
    // open(2) on a tty with O_NONBLOCK returns at once, so doing it here does not block the
    // io_context; the handler is still posted, as the contract requires.
    auto finish = [this, &handler](Error e) {
        asio::post(io_, [handler = std::move(handler), e = std::move(e)]() { handler(e); });
    };
    if (stream_.is_open()) {
        finish(make_error(name_, "open", std::make_error_code(std::errc::device_or_resource_busy)));
        return;
    }
    const speed_t speed = to_speed(options_.baud);
    if (speed == B0) {
        finish(make_error(name_, "open (unsupported baud rate " + std::to_string(options_.baud) + ")",
                          std::make_error_code(std::errc::invalid_argument)));
        return;
    }
    // O_NOCTTY: a tty must never become our controlling terminal (a hangup would signal us).
    const int fd = ::open(path_.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
        finish(make_error(name_, "open", errno_code()));
        return;
    }
    auto fail = [&](const char* what) {
        Error e = make_error(name_, what, errno_code());
        ::close(fd);
        finish(std::move(e));
    };
    if (options_.exclusive && ::ioctl(fd, TIOCEXCL) != 0) return fail("ioctl TIOCEXCL");
    termios tio{};
    if (::tcgetattr(fd, &tio) != 0) return fail("tcgetattr (not a tty?)");
    ::cfmakeraw(&tio);
    tio.c_cflag |= CLOCAL | CREAD;
    tio.c_cflag &= ~static_cast<tcflag_t>(CSTOPB | CRTSCTS);
    tio.c_cc[VMIN] = 1;
    tio.c_cc[VTIME] = 0;
    if (::cfsetispeed(&tio, speed) != 0 || ::cfsetospeed(&tio, speed) != 0) return fail("cfsetspeed");
    if (::tcsetattr(fd, TCSANOW, &tio) != 0) return fail("tcsetattr");
    // Bytes queued before we opened belong to nobody; the driver drains the rest itself.
    ::tcflush(fd, TCIOFLUSH);
    boost::system::error_code ec;
    stream_.assign(fd, ec);
    if (ec) {
        ::close(fd);
        finish(make_error(name_, "assign", ec));
        return;
    }
    finish(Error{});
}

void SerialTransport::async_read_some(std::span<char> buffer, IoHandler handler) {
    if (!stream_.is_open()) return detail::fail_later(io_.get_executor(), name_, "read", std::errc::bad_file_descriptor, std::move(handler));
    detail::read_some(stream_, name_, buffer, std::move(handler));
}

void SerialTransport::async_write(std::string bytes, IoHandler handler) {
    if (!stream_.is_open()) return detail::fail_later(io_.get_executor(), name_, "write", std::errc::bad_file_descriptor, std::move(handler));
    writes_->push(stream_, name_, std::move(bytes), std::move(handler));
}

void SerialTransport::close() noexcept {
    boost::system::error_code ignored;
    if (stream_.is_open()) stream_.close(ignored);
    writes_->abort_all(io_.get_executor(), name_);
}

}  // namespace r2d::transport
