#include "device_link.hpp"

#include <cerrno>
#include <cstring>
#include <fcntl.h>
#include <poll.h>
#include <stdexcept>
#include <sys/stat.h>
#include <unistd.h>

namespace r2d::sim::detail {

namespace asio = boost::asio;
using asio::ip::tcp;

namespace {

/// Output not yet taken by a slow reader is bounded; beyond this whole chunks are discarded
/// (never part of one), like a device whose host does not read.
constexpr std::size_t kMaxQueuedBytes = 1u << 20;

std::string errno_text(int e) { return std::strerror(e); }

void publish_link(const std::string& link, const std::string& target) {
    struct stat st{};
    if (::lstat(link.c_str(), &st) == 0 && !S_ISLNK(st.st_mode))
        throw std::runtime_error(link + " exists and is not a symlink; refusing to replace it");
    // Atomic replace: a client never sees the link missing or half-made while plugged.
    const std::string tmp = link + ".tmp" + std::to_string(::getpid());
    ::unlink(tmp.c_str());
    if (::symlink(target.c_str(), tmp.c_str()) != 0 || ::rename(tmp.c_str(), link.c_str()) != 0) {
        const int e = errno;
        ::unlink(tmp.c_str());
        throw std::runtime_error("cannot create the symlink " + link + ": " + errno_text(e));
    }
}

}  // namespace

DeviceLink::DeviceLink(asio::io_context& io, DeviceLinkOptions options, DeviceLinkHooks hooks,
                       std::string logger_component)
    : io_(io), options_(std::move(options)), hooks_(std::move(hooks)), logger_(std::move(logger_component)),
      pty_sd_(io), pty_retry_(io), pty_buf_(options_.read_buffer_bytes), acceptor_(io) {}

std::string DeviceLink::labelled(const std::string& what) const {
    return options_.device_name.empty() ? what : options_.device_name + " " + what;
}

// ---- pty ----------------------------------------------------------------------------------
void DeviceLink::pty_open() {
    const int master = ::posix_openpt(O_RDWR | O_NOCTTY);
    if (master < 0) throw std::runtime_error("posix_openpt: " + errno_text(errno));
    char name[128];
    if (::grantpt(master) != 0 || ::unlockpt(master) != 0 || ::ptsname_r(master, name, sizeof name) != 0) {
        const int e = errno;
        ::close(master);
        throw std::runtime_error("cannot set up the " + labelled("pty") + ": " + errno_text(e));
    }
    // Holding the slave open keeps the master readable when no client has it open; data then
    // waits in the pty as in a real device's buffer. Without it the slave is opened once for
    // the raw settings (the pty keeps them), and the master reports POLLHUP while nobody has it.
    const int slave = ::open(name, O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (slave < 0) {
        const int e = errno;
        ::close(master);
        throw std::runtime_error(std::string("cannot open ") + name + ": " + errno_text(e));
    }
    termios tio{};
    if (::tcgetattr(slave, &tio) == 0) {
        ::cfmakeraw(&tio);
        ::cfsetispeed(&tio, options_.pty_baud);
        ::cfsetospeed(&tio, options_.pty_baud);
        ::tcsetattr(slave, TCSANOW, &tio);
    }
    ::fcntl(master, F_SETFL, ::fcntl(master, F_GETFL) | O_NONBLOCK);
    ::fcntl(master, F_SETFD, FD_CLOEXEC);
    try {
        publish_link(*options_.pty_link, name);
    } catch (...) {
        ::close(slave);
        ::close(master);
        throw;
    }
    if (options_.hold_pty_slave) {
        pty_slave_fd_ = slave;
    } else {
        ::close(slave);
        pty_slave_fd_ = -1;
    }
    pty_slave_ = name;
    pty_pending_.clear();
    pty_waiting_ = false;
    pty_sd_.assign(master);
    pty_read();
    if (hooks_.pty_opened) hooks_.pty_opened();
}

void DeviceLink::pty_close() {
    if (!pty_sd_.is_open()) return;
    boost::system::error_code ec;
    pty_sd_.close(ec);  // the client now sees POLLHUP, read() 0 and write() EIO
    if (pty_slave_fd_ >= 0) ::close(pty_slave_fd_);
    pty_slave_fd_ = -1;
    pty_slave_.clear();
    pty_pending_.clear();
    pty_waiting_ = false;
    pty_retry_.cancel();
    if (options_.pty_link) ::unlink(options_.pty_link->c_str());
}

void DeviceLink::pty_read() {
    pty_sd_.async_read_some(asio::buffer(pty_buf_), [this](const boost::system::error_code& ec, std::size_t n) {
        if (ec == asio::error::operation_aborted || !pty_sd_.is_open()) return;
        if (ec && !options_.hold_pty_slave) {
            // EIO while nobody has the port open; the read may have failed just before a
            // program opened it, so a read error is never final here.
            pty_unattended_read_retry();
            return;
        }
        if (ec) {
            logger_.warn(labelled("pty read: ") + ec.message());
            pty_retry_.expires_after(std::chrono::milliseconds(50));
            pty_retry_.async_wait([this](const boost::system::error_code& e) {
                if (!e && pty_sd_.is_open()) pty_read();
            });
            return;
        }
        hooks_.received(std::string_view(pty_buf_.data(), n), LinkSource::pty);
        if (pty_sd_.is_open()) pty_read();
    });
}

bool DeviceLink::pty_unattended() const {
    if (options_.hold_pty_slave || !pty_sd_.is_open()) return false;
    pollfd p{const_cast<asio::posix::stream_descriptor&>(pty_sd_).native_handle(), POLLOUT, 0};
    return ::poll(&p, 1, 0) == 1 && (p.revents & POLLHUP) != 0;
}

void DeviceLink::pty_unattended_read_retry() {
    if (pty_unattended()) {
        ::tcflush(pty_sd_.native_handle(), TCIOFLUSH);
        pty_pending_.clear();
    }
    pty_retry_.expires_after(std::chrono::milliseconds(20));
    pty_retry_.async_wait([this](const boost::system::error_code& e) {
        if (e || !pty_sd_.is_open()) return;
        if (pty_unattended()) {
            pty_unattended_read_retry();
        } else {
            pty_read();
        }
    });
}

bool DeviceLink::write_pty(const std::string& bytes) {
    if (!pty_sd_.is_open()) return false;
    if (pty_unattended()) {
        pty_pending_.clear();
        return false;
    }
    if (!pty_pending_.empty()) {
        if (pty_pending_.size() + bytes.size() > kMaxQueuedBytes) return false;
        pty_pending_ += bytes;
        return true;
    }
    const ssize_t n = ::write(pty_sd_.native_handle(), bytes.data(), bytes.size());
    std::size_t done = 0;
    if (n < 0) {
        if (errno != EAGAIN && errno != EWOULDBLOCK) {
            logger_.warn(labelled("pty write: ") + errno_text(errno));
            return false;
        }
    } else {
        done = static_cast<std::size_t>(n);
    }
    if (done < bytes.size()) {
        pty_pending_.assign(bytes, done, std::string::npos);
        pty_wait_writable();
    }
    return true;
}

void DeviceLink::pty_wait_writable() {
    if (pty_waiting_) return;
    pty_waiting_ = true;
    pty_sd_.async_wait(asio::posix::descriptor::wait_write, [this](const boost::system::error_code& ec) {
        pty_waiting_ = false;
        if (ec || !pty_sd_.is_open()) return;
        if (pty_unattended()) {
            pty_pending_.clear();
            return;
        }
        const ssize_t n = ::write(pty_sd_.native_handle(), pty_pending_.data(), pty_pending_.size());
        if (n > 0) pty_pending_.erase(0, static_cast<std::size_t>(n));
        if (!pty_pending_.empty()) pty_wait_writable();
    });
}

// ---- TCP ----------------------------------------------------------------------------------
void DeviceLink::tcp_listen() {
    boost::system::error_code ec;
    const auto address = asio::ip::make_address(*options_.tcp_host, ec);
    if (ec) throw std::runtime_error("bad " + labelled("TCP host '") + *options_.tcp_host + "': " + ec.message());
    const tcp::endpoint ep(address, options_.tcp_port);
    acceptor_.open(ep.protocol());
    acceptor_.set_option(tcp::acceptor::reuse_address(true));
    acceptor_.bind(ep, ec);
    if (ec) {
        const std::string whose = options_.device_name.empty() ? "" : " (" + options_.device_name + ")";
        throw std::runtime_error("cannot listen on " + *options_.tcp_host + ":" + std::to_string(options_.tcp_port) +
                                 whose + ": " + ec.message());
    }
    acceptor_.listen();
    tcp_accept();
}

void DeviceLink::tcp_accept() {
    acceptor_.async_accept([this](const boost::system::error_code& ec, tcp::socket socket) {
        if (ec == asio::error::operation_aborted || !acceptor_.is_open()) return;
        if (!ec) {
            boost::system::error_code ignored;
            if (tcp_conn_ || !hooks_.accepting()) {
                // One client at a time; an unplugged device has no listener either.
                socket.shutdown(tcp::socket::shutdown_both, ignored);
                socket.close(ignored);
                if (hooks_.tcp_refused) hooks_.tcp_refused();
            } else {
                tcp_conn_ = std::make_shared<TcpConn>(io_, options_.read_buffer_bytes);
                tcp_conn_->socket = std::move(socket);
                tcp_conn_->socket.set_option(tcp::no_delay(true), ignored);
                tcp_read(tcp_conn_);
                if (hooks_.tcp_accepted) hooks_.tcp_accepted();
            }
        }
        tcp_accept();
    });
}

void DeviceLink::tcp_read(const std::shared_ptr<TcpConn>& conn) {
    conn->socket.async_read_some(asio::buffer(conn->buf),
                                 [this, conn](const boost::system::error_code& ec, std::size_t n) {
                                     if (conn != tcp_conn_) return;
                                     if (ec) {
                                         tcp_drop(true);
                                         return;
                                     }
                                     hooks_.received(std::string_view(conn->buf.data(), n), LinkSource::tcp);
                                     if (conn == tcp_conn_) tcp_read(conn);
                                 });
}

bool DeviceLink::write_tcp(const std::string& bytes) {
    const auto conn = tcp_conn_;
    if (!conn) return false;
    if (conn->queued_bytes + bytes.size() > kMaxQueuedBytes) return false;
    conn->queue.push_back(bytes);
    conn->queued_bytes += bytes.size();
    if (conn->queue.size() == 1) tcp_write_front(conn);
    return true;
}

void DeviceLink::tcp_write_front(const std::shared_ptr<TcpConn>& conn) {
    asio::async_write(conn->socket, asio::buffer(conn->queue.front()),
                      [this, conn](const boost::system::error_code& ec, std::size_t) {
                          if (conn != tcp_conn_) return;
                          if (ec) {
                              tcp_drop(true);
                              return;
                          }
                          conn->queued_bytes -= conn->queue.front().size();
                          conn->queue.pop_front();
                          if (!conn->queue.empty()) tcp_write_front(conn);
                      });
}

void DeviceLink::tcp_drop(bool host_went_away) {
    if (!tcp_conn_) return;
    boost::system::error_code ignored;
    tcp_conn_->socket.shutdown(tcp::socket::shutdown_both, ignored);
    tcp_conn_->socket.close(ignored);
    tcp_conn_.reset();
    if (host_went_away && hooks_.host_went_away) hooks_.host_went_away();
}

std::uint16_t DeviceLink::tcp_port() const {
    boost::system::error_code ec;
    if (!acceptor_.is_open()) return 0;
    const auto ep = acceptor_.local_endpoint(ec);
    return ec ? 0 : ep.port();
}

// ---- plug state ---------------------------------------------------------------------------
void DeviceLink::unplug() {
    logger_.info(labelled("unplugged: closing the pty and dropping the TCP client"));
    pty_close();
    tcp_drop(false);
}

void DeviceLink::replug() {
    logger_.info(labelled("re-plugged"));
    if (!options_.pty_link) return;
    try {
        pty_open();
    } catch (const std::exception& e) {
        logger_.error("cannot re-create the " + labelled("pty: ") + e.what());
    }
}

void DeviceLink::open_all() {
    if (options_.tcp_host) tcp_listen();
    if (options_.pty_link) pty_open();
}

void DeviceLink::close_all() {
    boost::system::error_code ignored;
    pty_close();
    if (options_.pty_link) ::unlink(options_.pty_link->c_str());
    tcp_drop(false);
    acceptor_.close(ignored);
}

}  // namespace r2d::sim::detail
