#include "r2d/sim/ptu_server.hpp"

#include <utility>

#include "r2d/common/log.hpp"
#include "r2d/sim/ptu_control.hpp"

#include <nlohmann/json.hpp>

#include <array>
#include <utility>
#include <cerrno>
#include <cstring>
#include <deque>
#include <fcntl.h>
#include <fstream>
#include <stdexcept>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

namespace r2d::sim {

namespace asio = boost::asio;
using asio::ip::tcp;

std::string ptu_truth_json_line(const PtuDevice& device, std::int64_t sim_ns, std::int64_t host_ns) {
    const PtuAxisSample pan = device.sample(ptu::Axis::pan, sim_ns);
    const PtuAxisSample tilt = device.sample(ptu::Axis::tilt, sim_ns);
    nlohmann::ordered_json j;
    j["host_ns"] = host_ns;
    j["pan_counts"] = pan.counts;
    j["tilt_counts"] = tilt.counts;
    j["pan_rad"] = device.pan_rad_at(sim_ns);
    j["tilt_rad"] = device.tilt_rad_at(sim_ns);
    j["pan_vel_pos_per_s"] = pan.velocity_pos_per_s;
    j["tilt_vel_pos_per_s"] = tilt.velocity_pos_per_s;
    j["sim_ns"] = sim_ns;
    return j.dump();
}

namespace {

constexpr std::size_t kMaxQueuedBytes = 1u << 20;
std::string errno_text(int e) { return std::strerror(e); }

}  // namespace

struct PtuServer::Impl {
    struct TcpConn {
        explicit TcpConn(asio::io_context& io) : socket(io) {}
        tcp::socket socket;
        std::array<char, 1024> buf{};
        std::deque<std::string> queue;
        std::size_t queued_bytes = 0;
    };

    Impl(asio::io_context& io_, PtuDevice& dev, const PtuServerOptions& opt, std::chrono::steady_clock::time_point ep)
        : io(io_), device(dev), options(opt), epoch(ep), timer(io_), truth_timer(io_), pty_sd(io_), acceptor(io_) {}

    asio::io_context& io;
    PtuDevice& device;
    PtuServerOptions options;
    std::chrono::steady_clock::time_point epoch;
    asio::steady_timer timer;
    asio::steady_timer truth_timer;
    log::Logger logger{"sim.ptu"};
    bool stopped = false;

    asio::posix::stream_descriptor pty_sd;
    int pty_slave_fd = -1;
    std::array<char, 1024> pty_buf{};
    std::string pty_pending;
    bool pty_waiting = false;

    tcp::acceptor acceptor;
    std::shared_ptr<TcpConn> tcp_conn;

    std::ofstream truth;
    std::int64_t truth_next_ns = 0;
    std::int64_t truth_period_ns = 5'000'000;

    std::int64_t now_ns() const {
        return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - epoch).count();
    }
    std::int64_t epoch_host_ns() const {
        return std::chrono::duration_cast<std::chrono::nanoseconds>(epoch.time_since_epoch()).count();
    }

    void pump() {
        if (stopped) return;
        for (PtuChunk& c : device.poll(now_ns())) dispatch(c);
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
    void dispatch(PtuChunk& c) {
        switch (c.kind) {
            case PtuChunkKind::unplug:
                logger.info("PTU unplugged: closing the pty and dropping the TCP client");
                pty_close();
                tcp_drop(false);
                return;
            case PtuChunkKind::replug:
                logger.info("PTU re-plugged");
                if (options.pty_link) {
                    try {
                        pty_open();
                    } catch (const std::exception& e) {
                        logger.error(std::string("cannot re-create the PTU pty: ") + e.what());
                    }
                }
                return;
            case PtuChunkKind::data: break;
        }
        if (pty_sd.is_open() && c.link != PtuLink::tcp) pty_write(c.bytes);
        if (tcp_conn && c.link != PtuLink::serial) tcp_write(c.bytes);
    }

    // ---- truth ---------------------------------------------------------------------------
    void truth_arm() {
        if (stopped || !truth.is_open()) return;
        truth_timer.expires_at(epoch + std::chrono::nanoseconds(truth_next_ns));
        truth_timer.async_wait([this](const boost::system::error_code& ec) {
            if (ec || stopped) return;
            const std::int64_t now = now_ns();
            // Each line is the exact state at its own instant k * period, however late the timer.
            device.poll(now).swap(pending_chunks);
            for (PtuChunk& c : pending_chunks) dispatch(c);
            pending_chunks.clear();
            while (truth_next_ns <= now) {
                truth << ptu_truth_json_line(device, truth_next_ns, epoch_host_ns() + truth_next_ns) << '\n';
                truth_next_ns += truth_period_ns;
            }
            truth.flush();
            arm();
            truth_arm();
        });
    }
    std::vector<PtuChunk> pending_chunks;

    // ---- pty -----------------------------------------------------------------------------
    void pty_open() {
        const int master = ::posix_openpt(O_RDWR | O_NOCTTY);
        if (master < 0) throw std::runtime_error("posix_openpt: " + errno_text(errno));
        char name[128];
        if (::grantpt(master) != 0 || ::unlockpt(master) != 0 || ::ptsname_r(master, name, sizeof name) != 0) {
            const int e = errno;
            ::close(master);
            throw std::runtime_error("cannot set up the PTU pty: " + errno_text(e));
        }
        const int slave = ::open(name, O_RDWR | O_NOCTTY | O_CLOEXEC);
        if (slave < 0) {
            const int e = errno;
            ::close(master);
            throw std::runtime_error(std::string("cannot open ") + name + ": " + errno_text(e));
        }
        termios tio{};
        if (::tcgetattr(slave, &tio) == 0) {
            ::cfmakeraw(&tio);
            ::cfsetispeed(&tio, B9600);
            ::cfsetospeed(&tio, B9600);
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
        pty_pending.clear();
        pty_waiting = false;
        pty_sd.assign(master);
        pty_read();
        device.serial_attached(now_ns());
    }
    static void publish_link(const std::string& link, const std::string& target) {
        struct stat st{};
        if (::lstat(link.c_str(), &st) == 0 && !S_ISLNK(st.st_mode))
            throw std::runtime_error(link + " exists and is not a symlink; refusing to replace it");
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
        pty_sd.close(ec);
        if (pty_slave_fd >= 0) ::close(pty_slave_fd);
        pty_slave_fd = -1;
        pty_pending.clear();
        pty_waiting = false;
        if (options.pty_link) ::unlink(options.pty_link->c_str());
    }
    void pty_read() {
        pty_sd.async_read_some(asio::buffer(pty_buf), [this](const boost::system::error_code& ec, std::size_t n) {
            if (ec == asio::error::operation_aborted || !pty_sd.is_open()) return;
            if (ec) {
                logger.warn("PTU pty read: " + ec.message());
                return;
            }
            feed(std::string_view(pty_buf.data(), n));
            if (pty_sd.is_open()) pty_read();
        });
    }
    void pty_write(const std::string& bytes) {
        if (!pty_pending.empty()) {
            if (pty_pending.size() + bytes.size() <= kMaxQueuedBytes) pty_pending += bytes;
            return;
        }
        const ssize_t n = ::write(pty_sd.native_handle(), bytes.data(), bytes.size());
        std::size_t done = 0;
        if (n < 0) {
            if (errno != EAGAIN && errno != EWOULDBLOCK) {
                logger.warn("PTU pty write: " + errno_text(errno));
                return;
            }
        } else {
            done = static_cast<std::size_t>(n);
        }
        if (done < bytes.size()) {
            pty_pending.assign(bytes, done, std::string::npos);
            pty_wait_writable();
        }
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

    // ---- TCP -----------------------------------------------------------------------------
    void tcp_listen() {
        boost::system::error_code ec;
        const auto address = asio::ip::make_address(*options.tcp_host, ec);
        if (ec) throw std::runtime_error("bad PTU TCP host '" + *options.tcp_host + "': " + ec.message());
        const tcp::endpoint ep(address, options.tcp_port);
        acceptor.open(ep.protocol());
        acceptor.set_option(tcp::acceptor::reuse_address(true));
        acceptor.bind(ep, ec);
        if (ec)
            throw std::runtime_error("cannot listen on " + *options.tcp_host + ":" + std::to_string(options.tcp_port) +
                                     " (PTU): " + ec.message());
        acceptor.listen();
        tcp_accept();
    }
    void tcp_accept() {
        acceptor.async_accept([this](const boost::system::error_code& ec, tcp::socket socket) {
            if (ec == asio::error::operation_aborted || !acceptor.is_open()) return;
            if (!ec) {
                boost::system::error_code ignored;
                if (tcp_conn || !device.plugged()) {
                    socket.shutdown(tcp::socket::shutdown_both, ignored);
                    socket.close(ignored);
                } else {
                    tcp_conn = std::make_shared<TcpConn>(io);
                    tcp_conn->socket = std::move(socket);
                    tcp_conn->socket.set_option(tcp::no_delay(true), ignored);
                    device.connect(now_ns());
                    tcp_read(tcp_conn);
                    pump();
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
    void tcp_write(const std::string& bytes) {
        const auto conn = tcp_conn;
        if (conn->queued_bytes + bytes.size() > kMaxQueuedBytes) return;
        conn->queue.push_back(bytes);
        conn->queued_bytes += bytes.size();
        if (conn->queue.size() == 1) tcp_write_front(conn);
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
    void tcp_drop(bool host_went_away) {
        if (!tcp_conn) return;
        boost::system::error_code ignored;
        tcp_conn->socket.shutdown(tcp::socket::shutdown_both, ignored);
        tcp_conn->socket.close(ignored);
        tcp_conn.reset();
        if (host_went_away) {
            device.disconnect(now_ns());
            pump();
        }
    }

    std::uint64_t clients() const { return (tcp_conn ? 1u : 0u) + (pty_sd.is_open() ? 1u : 0u); }

    void stop() {
        if (stopped) return;
        stopped = true;
        boost::system::error_code ignored;
        timer.cancel();
        truth_timer.cancel();
        pty_close();
        if (options.pty_link) ::unlink(options.pty_link->c_str());
        tcp_drop(false);
        acceptor.close(ignored);
        if (truth.is_open()) truth.close();
    }
};

PtuServer::PtuServer(asio::io_context& io, PtuDevice& device, const PtuServerOptions& options,
                     std::chrono::steady_clock::time_point epoch)
    : impl_(std::make_unique<Impl>(io, device, options, epoch)) {
    try {
        if (options.truth_path) {
            impl_->truth.open(*options.truth_path, std::ios::out | std::ios::trunc);
            if (!impl_->truth) throw std::runtime_error("cannot write the PTU truth file " + *options.truth_path);
            impl_->truth_period_ns = std::max<std::int64_t>(
                1'000'000, static_cast<std::int64_t>(std::llround(options.truth_period_ms * 1e6)));
            impl_->truth_next_ns = std::max<std::int64_t>(0, impl_->now_ns());
        }
        if (options.tcp_host) impl_->tcp_listen();
        if (options.pty_link) impl_->pty_open();
    } catch (...) {
        impl_->stop();
        throw;
    }
    impl_->pump();
    impl_->truth_arm();
}

PtuServer::~PtuServer() { impl_->stop(); }
void PtuServer::stop() { impl_->stop(); }

std::uint16_t PtuServer::tcp_port() const {
    boost::system::error_code ec;
    if (!impl_->acceptor.is_open()) return 0;
    const auto ep = impl_->acceptor.local_endpoint(ec);
    return ec ? 0 : ep.port();
}

std::int64_t PtuServer::now_ns() const { return impl_->now_ns(); }
std::uint64_t PtuServer::clients() const { return impl_->clients(); }

std::string PtuServer::ready_fields() const {
    std::string s;
    if (impl_->options.tcp_host) s += " ptu_tcp=" + *impl_->options.tcp_host + ":" + std::to_string(tcp_port());
    if (impl_->options.pty_link) s += " ptu_pty=" + *impl_->options.pty_link;
    return s;
}

std::string PtuServer::handle_control(std::string_view line) {
    std::string reply = handle_ptu_control_request(line, impl_->device, impl_->now_ns(), impl_->clients());
    impl_->pump();
    return reply;
}

}  // namespace r2d::sim
