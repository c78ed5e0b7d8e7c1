#include "r2d/sim/server.hpp"

#include "device_link.hpp"

#include <nlohmann/json.hpp>

#include <array>
#include <cstdlib>
#include <deque>
#include <fstream>
#include <set>
#include <stdexcept>
#include <sys/stat.h>
#include <termios.h>
#include <unistd.h>

namespace r2d::sim {

namespace asio = boost::asio;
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

struct SimServer::Impl {
    struct ControlConn {
        explicit ControlConn(asio::io_context& io) : socket(io) {}
        local_stream::socket socket;
        std::array<char, 1024> buf{};
        std::string line;
        bool discarding = false;
        std::deque<std::string> queue;
    };

    Impl(asio::io_context& io_, Utm30lxDevice& dev, const ServerOptions& opt)
        : io(io_), device(dev), options(opt),
          clock(io_, dev, std::chrono::steady_clock::now(), [this](OutputChunk& c) { dispatch(c); }),
          link(io_, link_options(opt), link_hooks(), "sim"), control_acceptor(io_) {}

    static detail::DeviceLinkOptions link_options(const ServerOptions& opt) {
        detail::DeviceLinkOptions o = detail::link_endpoints(opt);
        o.pty_baud = B115200;
        o.read_buffer_bytes = 4096;
        return o;
    }
    detail::DeviceLinkHooks link_hooks() {
        detail::DeviceLinkHooks h = detail::device_hooks(device, clock);
        h.tcp_accepted = [this] { ++clients_total; };
        h.tcp_refused = [this] { ++clients_refused; };
        return h;
    }

    asio::io_context& io;
    Utm30lxDevice& device;
    ServerOptions options;
    detail::DeviceClock<Utm30lxDevice, OutputChunk> clock;
    detail::DeviceLink link;
    std::uint64_t clients_total = 0;
    std::uint64_t clients_refused = 0;

    // control
    local_stream::acceptor control_acceptor;
    std::set<std::shared_ptr<ControlConn>> control_conns;

    std::ofstream truth;

    std::int64_t now_ns() const { return clock.now_ns(); }
    void pump() { clock.pump(); }

    void dispatch(OutputChunk& chunk) {
        if (detail::apply_plug_change(link, chunk.kind)) return;
        bool written = false;
        written = link.write_pty(chunk.bytes) || written;
        written = link.write_tcp(chunk.bytes) || written;
        if (written && chunk.scan && truth.is_open()) {
            truth << truth_json_line(*chunk.scan, chunk.emit_ns) << '\n';
            truth.flush();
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
        c.clients = link.clients();
        c.clients_total = clients_total;
        c.clients_refused = clients_refused;
        const detail::LateWakeups& late = clock.late_wakeups();
        c.late_wakeups = late.count;
        c.late_max_ns = late.max_ns;
        c.late_recent.assign(late.recent.begin(), late.recent.end());
        return c;
    }

    void stop() {
        if (clock.stopped()) return;
        clock.stop();
        boost::system::error_code ignored;
        link.close_all();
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
        impl_->link.open_all();
    } catch (...) {
        impl_->stop();
        throw;
    }
    impl_->pump();
}

SimServer::~SimServer() { impl_->stop(); }

void SimServer::stop() { impl_->stop(); }

std::uint16_t SimServer::tcp_port() const { return impl_->link.tcp_port(); }

std::string SimServer::pty_slave_path() const { return impl_->link.pty_slave(); }
ControlContext SimServer::control_context() const { return impl_->context(); }
std::int64_t SimServer::now_ns() const { return impl_->now_ns(); }
std::chrono::steady_clock::time_point SimServer::epoch() const { return impl_->clock.epoch(); }

std::string SimServer::ready_line() const {
    std::string line = "ready";
    if (impl_->options.tcp_host) line += " tcp=" + *impl_->options.tcp_host + ":" + std::to_string(tcp_port());
    if (impl_->options.pty_link) line += " pty=" + *impl_->options.pty_link;
    if (impl_->options.control_path) line += " control=" + *impl_->options.control_path;
    return line;
}

}  // namespace r2d::sim
