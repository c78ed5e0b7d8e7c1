#include "r2d/sim/server.hpp"

#include "r2d/common/log.hpp"

#include <nlohmann/json.hpp>

#include <array>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <fcntl.h>
#include <fstream>
#include <set>
#include <stdexcept>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

namespace r2d::sim {

namespace asio = boost::asio;
using asio::ip::tcp;
using local_stream = asio::local::stream_protocol;

std::string truth_json_line(const ScanRecord& s, std::int64_t emit_ns) {
    nlohmann::ordered_json j;
    j["seq"] = s.seq;
    j["timestamp_ms"] = s.timestamp_ms;
    j["command"] = command_name(s.command);
    j["start"] = s.start_step;
    j["end"] = s.end_step;
    j["cluster"] = s.cluster;
    j["ranges_mm"] = s.ranges_mm;
    if (scip::has_intensity(s.command)) j["intensities"] = s.intensities;
    nlohmann::json truth = nlohmann::json::array();
    for (const auto& t : s.truth_range_m) {
        if (t) truth.push_back(*t);
        else truth.push_back(nullptr);
    }
    j["truth_range_m"] = std::move(truth);
    j["corrupted"] = s.corrupted;
    j["damaged_by_drop"] = s.damaged_by_drop;
    j["step0_ns"] = s.step0_ns;
    j["emit_ns"] = emit_ns;
    j["status_corrupted"] = s.status_corrupted;
    j["timestamp_corrupted"] = s.timestamp_corrupted;
    j["truncated"] = s.truncated;
    j["missing_empty_line"] = s.missing_empty_line;
    return j.dump();
}

namespace {

/// Output not yet taken by a slow reader is bounded; beyond this whole chunks are discarded
/// (never part of one), like a sensor whose host does not read.
constexpr std::size_t kMaxQueuedBytes = 1u << 20;

std::string errno_text(int e) { return std::strerror(e); }

}  // namespace

struct SimServer::Impl {
    struct TcpConn {
        explicit TcpConn(asio::io_context& io) : socket(io) {}
        tcp::socket socket;
        std::array<char, 4096> buf{};
        std::deque<std::string> queue;
        std::size_t queued_bytes = 0;
    };
    struct ControlConn {
        explicit ControlConn(asio::io_context& io) : socket(io) {}
        local_stream::socket socket;
        std::array<char, 1024> buf{};
        std::string line;
        bool discarding = false;
        std::deque<std::string> queue;
    };

    Impl(asio::io_context& io_, Utm30lxDevice& dev, const ServerOptions& opt)
        : io(io_), device(dev), options(opt), epoch(std::chrono::steady_clock::now()), timer(io_),
          pty_sd(io_), pty_retry(io_), acceptor(io_), control_acceptor(io_) {}

    asio::io_context& io;
    Utm30lxDevice& device;
    ServerOptions options;
    std::chrono::steady_clock::time_point epoch;
    asio::steady_timer timer;
    log::Logger logger{"sim"};
    bool stopped = false;

    // pty
    asio::posix::stream_descriptor pty_sd;
    asio::steady_timer pty_retry;
    int pty_slave_fd = -1;
    std::string pty_slave;
    std::array<char, 4096> pty_buf{};
    std::string pty_pending;  ///< rest of a chunk the pty did not take at once
    bool pty_waiting = false;

    // TCP
    tcp::acceptor acceptor;
    std::shared_ptr<TcpConn> tcp_conn;
    std::uint64_t clients_total = 0;
    std::uint64_t clients_refused = 0;

    // control
    local_stream::acceptor control_acceptor;
    std::set<std::shared_ptr<ControlConn>> control_conns;

    std::ofstream truth;

    std::int64_t now_ns() const {
        return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - epoch)
            .count();
    }

    // ---- the device clock -----------------------------------------------------------------
    void pump() {
        if (stopped) return;
        for (OutputChunk& chunk : device.poll(now_ns())) dispatch(chunk);
        arm();
    }
    void arm() {
        const auto next = device.next_event_ns();
        if (!next) {
            timer.cancel();
            return;
        }
        timer.expires_at(epoch + std::chrono::nanoseconds(*next));
        timer.async_wait([this](const boost::system::error_code& ec) {
            if (!ec) pump();
        });
    }
    void feed(std::string_view bytes) {
        device.receive(bytes, now_ns());
        pump();
    }
    void dispatch(OutputChunk& chunk) {
        switch (chunk.kind) {
            case ChunkKind::unplug:
                logger.info("unplugged: closing the pty and dropping the TCP client");
                pty_close();
                tcp_drop(false);
                return;
            case ChunkKind::replug:
                logger.info("re-plugged");
                if (options.pty_link) {
                    try {
                        pty_open();
                    } catch (const std::exception& e) {
                        logger.error(std::string("cannot re-create the pty: ") + e.what());
                    }
                }
                return;
            default:
                break;
        }
        bool written = false;
        if (pty_sd.is_open()) written = pty_write(chunk.bytes) || written;
        if (tcp_conn) written = tcp_write(chunk.bytes) || written;
        if (written && chunk.scan && truth.is_open()) {
            truth << truth_json_line(*chunk.scan, chunk.emit_ns) << '\n';
            truth.flush();
        }
    }

    // ---- pty ------------------------------------------------------------------------------
    void pty_open() {
        const int master = ::posix_openpt(O_RDWR | O_NOCTTY);
        if (master < 0) throw std::runtime_error("posix_openpt: " + errno_text(errno));
        char name[128];
        if (::grantpt(master) != 0 || ::unlockpt(master) != 0 || ::ptsname_r(master, name, sizeof name) != 0) {
            const int e = errno;
            ::close(master);
            throw std::runtime_error("cannot set up the pty: " + errno_text(e));
        }
        // Holding the slave open keeps the master readable when no client has it open, and
        // keeps the raw settings; data then waits in the pty as in a real device's buffer.
        const int slave = ::open(name, O_RDWR | O_NOCTTY | O_CLOEXEC);
        if (slave < 0) {
            const int e = errno;
            ::close(master);
            throw std::runtime_error(std::string("cannot open ") + name + ": " + errno_text(e));
        }
        termios tio{};
        if (::tcgetattr(slave, &tio) == 0) {
            ::cfmakeraw(&tio);
            ::cfsetispeed(&tio, B115200);
            ::cfsetospeed(&tio, B115200);
            ::tcsetattr(slave, TCSANOW, &tio);
        }
        ::fcntl(master, F_SETFL, ::fcntl(master, F_GETFL) | O_NONBLOCK);
        ::fcntl(master, F_SETFD, FD_CLOEXEC);
        try {
            publish_link(*options.pty_link, name);
        } catch (...) {
            ::close(slave);
            ::close(master);
            throw;
        }
        pty_slave_fd = slave;
        pty_slave = name;
        pty_pending.clear();
        pty_waiting = false;
        pty_sd.assign(master);
        pty_read();
    }
    static void publish_link(const std::string& link, const std::string& target) {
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
    void pty_close() {
        if (!pty_sd.is_open()) return;
        boost::system::error_code ec;
        pty_sd.close(ec);  // the client now sees POLLHUP, read() 0 and write() EIO
        if (pty_slave_fd >= 0) ::close(pty_slave_fd);
        pty_slave_fd = -1;
        pty_slave.clear();
        pty_pending.clear();
        pty_waiting = false;
        pty_retry.cancel();
        if (options.pty_link) ::unlink(options.pty_link->c_str());
    }
    void pty_read() {
        pty_sd.async_read_some(asio::buffer(pty_buf), [this](const boost::system::error_code& ec, std::size_t n) {
            if (ec == asio::error::operation_aborted || !pty_sd.is_open()) return;
            if (ec) {
                logger.warn("pty read: " + ec.message());
                pty_retry.expires_after(std::chrono::milliseconds(50));
                pty_retry.async_wait([this](const boost::system::error_code& e) {
                    if (!e && pty_sd.is_open()) pty_read();
                });
                return;
            }
            feed(std::string_view(pty_buf.data(), n));
            if (pty_sd.is_open()) pty_read();
        });
    }
    bool pty_write(const std::string& bytes) {
        if (!pty_pending.empty()) {
            if (pty_pending.size() + bytes.size() > kMaxQueuedBytes) return false;
            pty_pending += bytes;
            return true;
        }
        const ssize_t n = ::write(pty_sd.native_handle(), bytes.data(), bytes.size());
        std::size_t done = 0;
        if (n < 0) {
            if (errno != EAGAIN && errno != EWOULDBLOCK) {
                logger.warn("pty write: " + errno_text(errno));
                return false;
            }
        } else {
            done = static_cast<std::size_t>(n);
        }
        if (done < bytes.size()) {
            pty_pending.assign(bytes, done, std::string::npos);
            pty_wait_writable();
        }
        return true;
    }
    void pty_wait_writable() {
        if (pty_waiting) return;
        pty_waiting = true;
        pty_sd.async_wait(asio::posix::descriptor::wait_write, [this](const boost::system::error_code& ec) {
            pty_waiting = false;
            if (ec || !pty_sd.is_open()) return;
            const ssize_t n = ::write(pty_sd.native_handle(), pty_pending.data(), pty_pending.size());
            if (n > 0) pty_pending.erase(0, static_cast<std::size_t>(n));
            if (!pty_pending.empty()) pty_wait_writable();
        });
    }

    // ---- TCP ------------------------------------------------------------------------------
    void tcp_listen() {
        boost::system::error_code ec;
        const auto address = asio::ip::make_address(*options.tcp_host, ec);
        if (ec) throw std::runtime_error("bad TCP host '" + *options.tcp_host + "': " + ec.message());
        const tcp::endpoint ep(address, options.tcp_port);
        acceptor.open(ep.protocol());
        acceptor.set_option(tcp::acceptor::reuse_address(true));
        acceptor.bind(ep, ec);
        if (ec)
            throw std::runtime_error("cannot listen on " + *options.tcp_host + ":" +
                                     std::to_string(options.tcp_port) + ": " + ec.message());
        acceptor.listen();
        tcp_accept();
    }
    void tcp_accept() {
        acceptor.async_accept([this](const boost::system::error_code& ec, tcp::socket socket) {
            if (ec == asio::error::operation_aborted || !acceptor.is_open()) return;
            if (!ec) {
                if (tcp_conn || !device.plugged()) {
                    // One client at a time; an unplugged sensor has no listener either.
                    ++clients_refused;
                    boost::system::error_code ignored;
                    socket.shutdown(tcp::socket::shutdown_both, ignored);
                    socket.close(ignored);
                } else {
                    ++clients_total;
                    tcp_conn = std::make_shared<TcpConn>(io);
                    tcp_conn->socket = std::move(socket);
                    boost::system::error_code ignored;
                    tcp_conn->socket.set_option(tcp::no_delay(true), ignored);
                    tcp_read(tcp_conn);
                }
            }
            tcp_accept();
        });
    }
    void tcp_read(const std::shared_ptr<TcpConn>& conn) {
        conn->socket.async_read_some(asio::buffer(conn->buf),
                                     [this, conn](const boost::system::error_code& ec, std::size_t n) {
                                         if (conn != tcp_conn) return;
                                         if (ec) {
                                             tcp_drop(true);
                                             return;
                                         }
                                         feed(std::string_view(conn->buf.data(), n));
                                         if (conn == tcp_conn) tcp_read(conn);
                                     });
    }
    bool tcp_write(const std::string& bytes) {
        const auto conn = tcp_conn;
        if (conn->queued_bytes + bytes.size() > kMaxQueuedBytes) return false;
        conn->queue.push_back(bytes);
        conn->queued_bytes += bytes.size();
        if (conn->queue.size() == 1) tcp_write_front(conn);
        return true;
    }
    void tcp_write_front(const std::shared_ptr<TcpConn>& conn) {
        asio::async_write(conn->socket, asio::buffer(conn->queue.front()),
                          [this, conn](const boost::system::error_code& ec, std::size_t) {
                              if (conn != tcp_conn) return;
                              if (ec) {
                                  tcp_drop(true);
                                  return;
                              }
                              conn->queued_bytes -= conn->queue.front().size();
                              conn->queue.pop_front();
                              if (!conn->queue.empty()) tcp_write_front(conn);
                          });
    }
    /// `back_to_idle`: the host went away, so the sensor returns to idle (urg_sim's behaviour).
    void tcp_drop(bool back_to_idle) {
        if (!tcp_conn) return;
        boost::system::error_code ignored;
        tcp_conn->socket.shutdown(tcp::socket::shutdown_both, ignored);
        tcp_conn->socket.close(ignored);
        tcp_conn.reset();
        if (back_to_idle) {
            device.disconnect(now_ns());
            pump();
        }
    }

    // ---- control --------------------------------------------------------------------------
    void control_listen() {
        const std::string& path = *options.control_path;
        struct stat st{};
        if (::lstat(path.c_str(), &st) == 0) {
            if (!S_ISSOCK(st.st_mode))
                throw std::runtime_error(path + " exists and is not a socket; refusing to replace it");
            ::unlink(path.c_str());
        }
        boost::system::error_code ec;
        control_acceptor.open(local_stream(), ec);
        if (!ec) control_acceptor.bind(local_stream::endpoint(path), ec);
        if (!ec) control_acceptor.listen(asio::socket_base::max_listen_connections, ec);
        if (ec) throw std::runtime_error("cannot listen on control socket " + path + ": " + ec.message());
        control_accept();
    }
    void control_accept() {
        control_acceptor.async_accept([this](const boost::system::error_code& ec, local_stream::socket socket) {
            if (ec == asio::error::operation_aborted || !control_acceptor.is_open()) return;
            if (!ec) {
                auto conn = std::make_shared<ControlConn>(io);
                conn->socket = std::move(socket);
                control_conns.insert(conn);
                control_read(conn);
            }
            control_accept();
        });
    }
    void control_read(const std::shared_ptr<ControlConn>& conn) {
        conn->socket.async_read_some(
            asio::buffer(conn->buf), [this, conn](const boost::system::error_code& ec, std::size_t n) {
                if (ec) {
                    control_close(conn);
                    return;
                }
                for (std::size_t i = 0; i < n; ++i) {
                    const char ch = conn->buf[i];
                    if (ch == '\n') {
                        if (!conn->discarding) {
                            std::optional<std::string> hooked;
                            if (options.control_hook) hooked = options.control_hook(conn->line, now_ns());
                            const std::string reply =
                                hooked ? *hooked : handle_control_request(conn->line, device, now_ns(), context());
                            control_send(conn, reply + "\n");
                            pump();
                        }
                        conn->discarding = false;
                        conn->line.clear();
                    } else if (!conn->discarding) {
                        if (conn->line.size() >= kMaxControlLineBytes) {
                            conn->line.clear();
                            conn->discarding = true;
                            control_send(conn, "error: request too long\n");
                        } else {
                            conn->line += ch;
                        }
                    }
                }
                if (control_conns.count(conn)) control_read(conn);
            });
    }
    void control_send(const std::shared_ptr<ControlConn>& conn, std::string text) {
        if (conn->queue.size() > 64) return;  // a client that never reads gets no more replies
        conn->queue.push_back(std::move(text));
        if (conn->queue.size() == 1) control_write_front(conn);
    }
    void control_write_front(const std::shared_ptr<ControlConn>& conn) {
        asio::async_write(conn->socket, asio::buffer(conn->queue.front()),
                          [this, conn](const boost::system::error_code& ec, std::size_t) {
                              if (ec) {
                                  control_close(conn);
                                  return;
                              }
                              conn->queue.pop_front();
                              if (!conn->queue.empty()) control_write_front(conn);
                          });
    }
    void control_close(const std::shared_ptr<ControlConn>& conn) {
        boost::system::error_code ignored;
        conn->socket.close(ignored);
        control_conns.erase(conn);
    }

    ControlContext context() const {
        ControlContext c;
        c.clients = (tcp_conn ? 1 : 0) + (pty_sd.is_open() ? 1 : 0);
        c.clients_total = clients_total;
        c.clients_refused = clients_refused;
        return c;
    }

    void stop() {
        if (stopped) return;
        stopped = true;
        boost::system::error_code ignored;
        timer.cancel();
        pty_close();
        if (options.pty_link) ::unlink(options.pty_link->c_str());
        tcp_drop(false);
        acceptor.close(ignored);
        for (const auto& c : control_conns) c->socket.close(ignored);
        control_conns.clear();
        if (control_acceptor.is_open()) {
            control_acceptor.close(ignored);
            ::unlink(options.control_path->c_str());
        }
        if (truth.is_open()) truth.close();
    }
};

SimServer::SimServer(asio::io_context& io, Utm30lxDevice& device, const ServerOptions& options)
    : impl_(std::make_unique<Impl>(io, device, options)) {
    try {
        if (options.truth_path) {
            impl_->truth.open(*options.truth_path, std::ios::out | std::ios::trunc);
            if (!impl_->truth) throw std::runtime_error("cannot write the truth file " + *options.truth_path);
        }
        if (options.control_path) impl_->control_listen();
        if (options.tcp_host) impl_->tcp_listen();
        if (options.pty_link) impl_->pty_open();
    } catch (...) {
        impl_->stop();
        throw;
    }
    impl_->pump();
}

SimServer::~SimServer() { impl_->stop(); }

void SimServer::stop() { impl_->stop(); }

std::uint16_t SimServer::tcp_port() const {
    boost::system::error_code ec;
    if (!impl_->acceptor.is_open()) return 0;
    const auto ep = impl_->acceptor.local_endpoint(ec);
    return ec ? 0 : ep.port();
}

std::string SimServer::pty_slave_path() const { return impl_->pty_slave; }
ControlContext SimServer::control_context() const { return impl_->context(); }
std::int64_t SimServer::now_ns() const { return impl_->now_ns(); }
std::chrono::steady_clock::time_point SimServer::epoch() const { return impl_->epoch; }

std::string SimServer::ready_line() const {
    std::string line = "ready";
    if (impl_->options.tcp_host) line += " tcp=" + *impl_->options.tcp_host + ":" + std::to_string(tcp_port());
    if (impl_->options.pty_link) line += " pty=" + *impl_->options.pty_link;
    if (impl_->options.control_path) line += " control=" + *impl_->options.control_path;
    return line;
}

}  // namespace r2d::sim
