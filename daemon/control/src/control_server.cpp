#include "r2d/daemon/control_server.hpp"

#include "r2d/common/log.hpp"
#include "r2d/common/units.hpp"

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/local/stream_protocol.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/write.hpp>

#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <deque>
#include <map>
#include <span>
#include <utility>
#include <vector>

namespace r2d::daemon {

namespace asio = boost::asio;
using boost::system::error_code;

client::CloudHeader cloud_header(const CloudFrame& frame, const client::PointLayout& layout) {
    client::CloudHeader h;
    h.kind = frame.kind == CloudKind::scan ? client::CloudKind::scan : client::CloudKind::sweep;
    h.sweep_id = frame.sweep_id;
    h.half = frame.half == SweepHalf::front ? client::SweepHalf::front : client::SweepHalf::followed;
    h.complete = frame.complete;
    h.incomplete_reason = frame.complete ? std::string() : frame.incomplete_reason;
    h.stamp_ns = frame.stamp_ns;
    h.stamp_unix_ns = frame.stamp_unix_ns;
    if (frame.kind == CloudKind::scan) h.received_ns = frame.received_ns;
    h.first_scan = frame.first_scan;
    h.last_scan = frame.last_scan;
    h.calibration_version = frame.calibration_version;
    h.tilt_deg = units::rad_to_deg(frame.tilt_rad);
    h.tilt_source = frame.tilt_source == TiltSource::commanded ? client::TiltSource::commanded : client::TiltSource::measured;
    h.layout = layout;
    h.count = frame.points.size();
    h.bytes = h.count * layout.point_step;
    return h;
}

namespace {

const log::Logger& logger() {
    static const log::Logger l("control");
    return l;
}

/// A cloud for one field selection, shared by every queue that carries it. A small one (a scan)
/// is encoded here once. A large one (a half sweep) keeps the frame instead, and each session
/// encodes it chunk by chunk as it writes (ControlServerOptions::cloud_chunk_bytes): no
/// payload-sized copy exists, and no handler runs for the whole frame's encoding.
struct EncodedCloud {
    std::string header_prefix;  ///< the header line without its closing brace and newline
    bool sweep = false;         ///< a half-sweep frame: scan frames may pass it while it waits
    std::size_t payload_bytes = 0;   ///< count * point_step, what the client receives
    std::vector<std::byte> payload;  ///< encoded now (not lazy)
    CloudFramePtr frame;             ///< lazy: the points, encoded while writing
    client::PointLayout layout;      ///< lazy: their layout

    [[nodiscard]] bool lazy() const noexcept { return frame != nullptr; }
    /// What the frame keeps in memory while it waits, the queue's byte bound: the encoded copy,
    /// or the daemon's own points (sizeof(CloudPoint) each, whatever the fields) when lazy.
    [[nodiscard]] std::size_t held_bytes() const noexcept {
        return header_prefix.size() + (lazy() ? frame->points.size() * sizeof(CloudPoint) : payload.size());
    }
    /// What the client would have read (DROPPED's "bytes"): header and payload.
    [[nodiscard]] std::size_t wire_bytes() const noexcept { return header_prefix.size() + payload_bytes; }
};
using EncodedCloudPtr = std::shared_ptr<const EncodedCloud>;

/// `j` without the object members that are null or a non-finite number (which would be dumped as
/// null): the protocol has no nulls, an undefined value is left out (docs/protocol.md). Done here,
/// where every JSON line the server sends is made, so no backend has to remember it.
nlohmann::json without_nulls(nlohmann::json j) {
    if (j.is_object()) {
        for (auto it = j.begin(); it != j.end();) {
            if (it->is_null() || (it->is_number_float() && !std::isfinite(it->get<double>()))) {
                it = j.erase(it);
            } else {
                *it = without_nulls(std::move(*it));
                ++it;
            }
        }
    } else if (j.is_array()) {
        for (nlohmann::json& element : j) element = without_nulls(std::move(element));
    }
    return j;
}

/// Line for a JSON object, newline included.
std::shared_ptr<const std::string> make_line(const nlohmann::json& j) {
    return std::make_shared<const std::string>(client::dump_line(without_nulls(j)) + "\n");
}

struct OutItem {
    enum class Kind : std::uint8_t {
        reply,    ///< an answer to this client's request: never dropped
        push,     ///< a pushed STATUS or event: dropped oldest first beyond max_queued_messages
        cloud,    ///< a CLOUD frame: dropped whole, oldest first
        control,  ///< the DROPPED report the server writes itself: never counted nor dropped
    };
    Kind kind = Kind::reply;
    std::shared_ptr<const std::string> line;  ///< reply, push, control
    EncodedCloudPtr cloud;                    ///< cloud
    std::string suffix;                       ///< cloud: ,"dropped":N}\n, made when writing starts
    std::size_t next_point = 0;               ///< lazy cloud in flight: the first point not yet encoded

    [[nodiscard]] std::size_t queued_bytes() const { return kind == Kind::cloud ? cloud->held_bytes() : line->size(); }
    /// Half-sweep frames that have not started are passed by scan frames and pushed objects.
    [[nodiscard]] bool passable() const { return kind == Kind::cloud && cloud->sweep; }
};

/// Alive-session count, shared by the sessions so that it outlives the server when handlers
/// still hold sessions after it is gone.
struct LiveCount {
    std::size_t sessions = 0;
};

}  // namespace

class SessionBase;

struct ControlServer::Impl : std::enable_shared_from_this<ControlServer::Impl> {
    Impl(asio::io_context& io_, ControlBackend& backend_, ControlServerOptions options_)
        : io(io_), backend(backend_), options(options_), live(std::make_shared<LiveCount>()) {}

    asio::io_context& io;
    ControlBackend& backend;
    ControlServerOptions options;
    std::shared_ptr<LiveCount> live;
    std::optional<asio::local::stream_protocol::acceptor> unix_acceptor;
    std::optional<asio::ip::tcp::acceptor> tcp_acceptor;
    std::map<std::uint64_t, std::shared_ptr<SessionBase>> sessions;
    std::uint64_t next_session_id = 1;
    ControlServerStats stats;
    bool stopped = false;

    template <class Protocol>
    void accept(asio::basic_socket_acceptor<Protocol>& acceptor);
    template <class Socket>
    void admit(Socket socket);
    void remove(std::uint64_t id) { sessions.erase(id); }
    nlohmann::json version_json();
    nlohmann::json server_json() const;
};

namespace {

nlohmann::json watch_json(const client::WatchRequest& w) {
    return {{"enable", w.enable}, {"scans", w.scans}, {"sweeps", w.sweeps}, {"status", w.status}, {"events", w.events},
            {"fields", w.fields.names()}};
}

/// Object members of `extra` copied into `into` (a non-object is kept under "value").
void merge_object(nlohmann::json& into, const nlohmann::json& extra) {
    if (extra.is_object()) {
        for (const auto& [key, value] : extra.items())
            if (key != "class" && key != "id") into[key] = value;
    } else if (!extra.is_null()) {
        into["value"] = extra;
    }
}

}  // namespace

/// One client connection: the request reader, the bounded write queue, its subscriptions.
/// The socket-specific reads and writes are in Session<Socket>.
class SessionBase : public std::enable_shared_from_this<SessionBase> {
    friend struct ControlServer::Impl;

public:
    SessionBase(std::uint64_t id, const std::shared_ptr<ControlServer::Impl>& server)
        : id_(id), server_(server), options_(server->options), live_(server->live), framer_(options_.max_request_bytes) {
        ++live_->sessions;
    }
    virtual ~SessionBase() { --live_->sessions; }
    SessionBase(const SessionBase&) = delete;
    SessionBase& operator=(const SessionBase&) = delete;

    virtual void start() = 0;
    /// Closes the socket and leaves the server; pending handlers then finish with errors.
    void close() {
        if (closed_) return;
        closed_ = true;
        close_socket();
        queue_.clear();  // (an item in flight stays until its handler has run)
        if (auto server = server_.lock()) server->remove(id_);
    }

    [[nodiscard]] const client::WatchRequest& watch() const noexcept { return watch_; }
    [[nodiscard]] bool accepting_pushes() const noexcept { return !closed_ && !read_eof_; }

    void push_cloud(const EncodedCloudPtr& cloud) {
        OutItem item{OutItem::Kind::cloud, nullptr, cloud, {}};
        const std::size_t size = item.queued_bytes();
        // Only frames waiting count (the one being written always completes), and a frame is
        // accepted into an otherwise empty queue whatever its size.
        while (queued_frames_ > 0 &&
               (queued_frames_ + 1 > options_.max_queued_frames || queued_bytes_ + size > options_.max_queued_bytes))
            if (!drop_oldest(OutItem::Kind::cloud)) break;
        queued_frames_ += 1;
        queued_bytes_ += size;
        if (auto server = server_.lock()) ++server->stats.frames_queued;
        enqueue(std::move(item));
    }

    void push_message(const std::shared_ptr<const std::string>& line) {
        while (queued_messages_ > 0 && queued_messages_ + 1 > options_.max_queued_messages)
            if (!drop_oldest(OutItem::Kind::push)) break;
        ++queued_messages_;
        enqueue(OutItem{OutItem::Kind::push, line, nullptr, {}});
    }

    [[nodiscard]] nlohmann::json client_json() const {
        return {{"dropped_frames", dropped_frames_}, {"dropped_bytes", dropped_bytes_}, {"dropped_messages", dropped_messages_},
                {"queued_frames", queued_frames_},   {"queued_bytes", queued_bytes_},   {"queued_messages", queued_messages_},
                {"bytes_sent", bytes_sent_},         {"watch", watch_json(watch_)}};
    }

protected:
    using Buffers = std::array<asio::const_buffer, 3>;
    virtual void close_socket() = 0;
    virtual void start_read() = 0;
    virtual void start_write(const Buffers& buffers) = 0;

    /// Bytes arrived from the client.
    void on_read(std::span<const char> data) {
        while (!data.empty() && !closed_) {
            std::size_t consumed = 0;
            auto line = framer_.feed(data, consumed);
            data = data.subspan(consumed);
            if (line) handle_line(*line);
        }
        if (closed_) return;
        if (pending_replies_ > options_.max_pending_replies) reading_paused_ = true;
        else start_read();
    }

    /// The client closed its sending side: answer what is queued, then close.
    void on_read_eof() {
        read_eof_ = true;
        watch_ = client::WatchRequest{false, false, false, false, false, client::FieldSet::all()};
        if (!writing_) close();
    }

    void on_write_done(const error_code& ec, std::size_t bytes) {
        if (closed_ || ec) {
            writing_ = false;
            in_flight_.reset();
            if (closed_) return;
            if (ec != asio::error::operation_aborted)
                logger().debug("client " + std::to_string(id_) + ": write failed (" + ec.message() + "), closing");
            close();
            return;
        }
        bytes_sent_ += bytes;
        if (auto server = server_.lock()) server->stats.bytes_sent += bytes;
        if (in_flight_->kind == OutItem::Kind::cloud && in_flight_->cloud->lazy() &&
            in_flight_->next_point < in_flight_->cloud->frame->points.size()) {
            start_write({next_chunk(*in_flight_), asio::const_buffer(), asio::const_buffer()});
            return;
        }
        writing_ = false;
        in_flight_.reset();
        write_next();
    }

    /// Queues the VERSION greeting, which like the DROPPED reports is never dropped.
    void push_greeting(const nlohmann::json& version) { enqueue(OutItem{OutItem::Kind::control, make_line(version), nullptr, {}}); }

private:
    void enqueue(OutItem item) {
        if (closed_) return;
        queue_.push_back(std::move(item));
        if (!writing_) write_next();
    }

    void account_removed(const OutItem& item) {
        switch (item.kind) {
        case OutItem::Kind::cloud:
            --queued_frames_;
            queued_bytes_ -= item.queued_bytes();
            break;
        case OutItem::Kind::push: --queued_messages_; break;
        case OutItem::Kind::reply: --pending_replies_; break;
        case OutItem::Kind::control: break;
        }
    }

    /// Drops the oldest queued item of `kind` that is not being written; false when there is none.
    bool drop_oldest(OutItem::Kind kind) {
        for (auto it = queue_.begin(); it != queue_.end(); ++it) {
            if (it->kind != kind) continue;
            const std::size_t size = it->kind == OutItem::Kind::cloud ? it->cloud->wire_bytes() : it->line->size();
            account_removed(*it);
            queue_.erase(it);
            auto server = server_.lock();
            if (kind == OutItem::Kind::cloud) {
                ++dropped_frames_;
                dropped_bytes_ += size;
                if (server) {
                    ++server->stats.frames_dropped;
                    server->stats.bytes_dropped += size;
                }
            } else {
                ++dropped_messages_;
                if (server) ++server->stats.messages_dropped;
            }
            return true;
        }
        return false;
    }

    void write_next() {
        if (closed_ || writing_) return;
        if (reading_paused_ && pending_replies_ <= options_.max_pending_replies / 2) {
            reading_paused_ = false;
            start_read();
        }
        if (queue_.empty()) {
            if (read_eof_) close();
            return;
        }
        if (dropped_frames_ != reported_frames_ || dropped_messages_ != reported_messages_) {
            // The drops are reported before the next thing this client reads, in order.
            nlohmann::json report = {{"class", "DROPPED"},
                                     {"frames", dropped_frames_ - reported_frames_},
                                     {"bytes", dropped_bytes_ - reported_bytes_},
                                     {"messages", dropped_messages_ - reported_messages_},
                                     {"total_frames", dropped_frames_},
                                     {"total_bytes", dropped_bytes_},
                                     {"total_messages", dropped_messages_}};
            reported_frames_ = dropped_frames_;
            reported_bytes_ = dropped_bytes_;
            reported_messages_ = dropped_messages_;
            queue_.push_front(OutItem{OutItem::Kind::control, make_line(report), nullptr, {}});
        }
        // Scan frames and pushed objects pass the half-sweep frames waiting ahead of them (a
        // half sweep takes ~10 ms to write: a scan behind it would wait that long); answers keep
        // their place, and so does everything behind an answer (docs/protocol.md, "Order").
        auto next = queue_.begin();
        for (auto it = queue_.begin(); it != queue_.end(); ++it) {
            if (it->passable()) continue;
            if (it->kind != OutItem::Kind::reply) next = it;
            break;
        }
        // The item in flight leaves the queue: the write refers to its buffers, which must not
        // move when the queue drops something (erasing inside a deque moves its elements).
        in_flight_ = std::move(*next);
        queue_.erase(next);
        OutItem& item = *in_flight_;
        account_removed(item);  // no longer waiting, no longer droppable
        Buffers buffers;
        if (item.kind == OutItem::Kind::cloud) {
            item.suffix = ",\"dropped\":" + std::to_string(dropped_frames_) + "}\n";
            const asio::const_buffer payload = item.cloud->lazy() ? next_chunk(item) : asio::buffer(item.cloud->payload);
            buffers = {asio::buffer(item.cloud->header_prefix), asio::buffer(item.suffix), payload};
        } else {
            buffers = {asio::buffer(*item.line), asio::const_buffer(), asio::const_buffer()};
        }
        writing_ = true;
        start_write(buffers);
    }

    /// Encodes the next chunk of a lazy cloud's points into this session's buffer (reused from
    /// frame to frame, so its pages are touched once) and advances the item past them.
    asio::const_buffer next_chunk(OutItem& item) {
        const EncodedCloud& cloud = *item.cloud;
        const std::size_t step = cloud.layout.point_step;
        const std::size_t per_chunk = std::max<std::size_t>(1, options_.cloud_chunk_bytes / step);
        const std::size_t n = std::min(per_chunk, cloud.frame->points.size() - item.next_point);
        if (chunk_.size() < n * step) chunk_.resize(n * step);
        client::encode_points(cloud.layout, std::span<const CloudPoint>(cloud.frame->points).subspan(item.next_point, n), chunk_.data());
        item.next_point += n;
        return asio::buffer(chunk_.data(), n * step);
    }

    void reply(const nlohmann::json& j) {
        if (closed_) return;
        if (auto server = server_.lock(); server && j.value("class", std::string()) == "ERROR") ++server->stats.errors;
        ++pending_replies_;
        enqueue(OutItem{OutItem::Kind::reply, make_line(j), nullptr, {}});
    }

    void handle_line(const client::LineFramer::Line& line) {
        auto server = server_.lock();
        if (!server) return;
        if (line.too_long) {
            ++server->stats.requests;
            reply(client::error_json({"", "", "request longer than " + std::to_string(options_.max_request_bytes) +
                                                  " bytes; the rest of the line was discarded", std::nullopt}));
            return;
        }
        if (line.text.find_first_not_of(" \t\r") == std::string::npos) return;  // blank lines are ignored
        ++server->stats.requests;
        auto parsed = client::parse_request(line.text);
        if (!parsed) {
            reply(client::error_json(parsed.error()));
            return;
        }
        auto& request = *parsed;
        const std::string cls(client::request_class(request.request));
        nlohmann::json answer;
        try {
            answer = dispatch(*server, request.request, cls);
        } catch (const std::exception& e) {
            logger().error(cls + " request failed in the daemon: " + e.what());
            answer = client::error_json({cls, "", std::string("internal error: ") + e.what(), std::nullopt});
        }
        if (request.id) answer["id"] = *request.id;
        reply(answer);
    }

    nlohmann::json answer_of(const Reply& r, const std::string& cls) {
        if (!r) return client::error_json({cls, r.error().field, r.error().reason, std::nullopt});
        nlohmann::json j = {{"class", cls}};
        merge_object(j, *r);
        return j;
    }

    nlohmann::json dispatch(ControlServer::Impl& server, const client::Request& request, const std::string& cls) {
        if (std::holds_alternative<client::VersionRequest>(request)) return server.version_json();
        if (std::holds_alternative<client::DevicesRequest>(request)) {
            nlohmann::json devices = server.backend.devices();
            if (!devices.is_array()) devices = nlohmann::json::array({devices});
            return {{"class", "DEVICES"}, {"devices", std::move(devices)}};
        }
        if (std::holds_alternative<client::StatusRequest>(request)) {
            nlohmann::json j = {{"class", "STATUS"}};
            merge_object(j, server.backend.status());
            j["client"] = client_json();
            j["server"] = server.server_json();
            return j;
        }
        if (std::holds_alternative<client::ConfigRequest>(request)) return {{"class", "CONFIG"}, {"config", server.backend.config()}};
        if (const auto* w = std::get_if<client::WatchRequest>(&request)) {
            watch_ = *w;
            nlohmann::json j = watch_json(watch_);
            j["class"] = "WATCH";
            return j;
        }
        if (const auto* m = std::get_if<client::ModeRequest>(&request)) return answer_of(server.backend.mode(*m), cls);
        if (const auto* c = std::get_if<client::CalibrateRequest>(&request)) return answer_of(server.backend.calibrate(*c), cls);
        return answer_of(server.backend.ptu(std::get<client::PtuRequest>(request)), cls);
    }

    std::uint64_t id_;
    std::weak_ptr<ControlServer::Impl> server_;
    ControlServerOptions options_;
    std::shared_ptr<LiveCount> live_;
    client::LineFramer framer_;
    client::WatchRequest watch_{false, false, false, false, false, client::FieldSet::all()};
    std::deque<OutItem> queue_;           ///< waiting to be written
    std::optional<OutItem> in_flight_;    ///< being written (while writing_)
    std::vector<std::byte> chunk_;        ///< a lazy cloud's chunk being written
    bool writing_ = false;
    bool closed_ = false;
    bool read_eof_ = false;
    bool reading_paused_ = false;
    std::size_t queued_frames_ = 0;
    std::size_t queued_bytes_ = 0;
    std::size_t queued_messages_ = 0;
    std::size_t pending_replies_ = 0;
    std::uint64_t dropped_frames_ = 0;
    std::uint64_t dropped_bytes_ = 0;
    std::uint64_t dropped_messages_ = 0;
    std::uint64_t reported_frames_ = 0;
    std::uint64_t reported_bytes_ = 0;
    std::uint64_t reported_messages_ = 0;
    std::uint64_t bytes_sent_ = 0;
};

namespace {

template <class Socket>
class Session final : public SessionBase {
public:
    Session(std::uint64_t id, const std::shared_ptr<ControlServer::Impl>& server, Socket socket)
        : SessionBase(id, server), socket_(std::move(socket)) {}

    void start() override { start_read(); }

private:
    void close_socket() override {
        error_code ec;
        socket_.close(ec);
    }

    void start_read() override {
        socket_.async_read_some(asio::buffer(read_buffer_), [self = shared_from_this(), this](const error_code& ec, std::size_t n) {
            if (ec) {
                if (ec == asio::error::eof) on_read_eof();
                else close();
                return;
            }
            on_read(std::span<const char>(read_buffer_.data(), n));
        });
    }

    void start_write(const Buffers& buffers) override {
        asio::async_write(socket_, buffers,
                          [self = shared_from_this(), this](const error_code& ec, std::size_t n) { on_write_done(ec, n); });
    }

    Socket socket_;
    std::array<char, 4096> read_buffer_{};
};

}  // namespace

nlohmann::json ControlServer::Impl::version_json() {
    nlohmann::json j = {{"class", "VERSION"}};
    try {
        merge_object(j, backend.version());
    } catch (const std::exception& e) {
        logger().error(std::string("the daemon's version() failed: ") + e.what());
    }
    j["proto_major"] = client::proto_major;
    j["proto_minor"] = client::proto_minor;
    return j;
}

nlohmann::json ControlServer::Impl::server_json() const {
    return {{"clients", sessions.size()},          {"clients_accepted", stats.clients_accepted},
            {"clients_refused", stats.clients_refused}, {"frames_published", stats.frames_published},
            {"frames_dropped", stats.frames_dropped},   {"messages_dropped", stats.messages_dropped},
            {"bytes_sent", stats.bytes_sent}};
}

template <class Socket>
void ControlServer::Impl::admit(Socket socket) {
    if (sessions.size() >= options.max_clients) {
        ++stats.clients_refused;
        logger().warn("refusing a client: " + std::to_string(sessions.size()) + " connected (max_clients)");
        auto refused = std::make_shared<Socket>(std::move(socket));
        auto line = make_line(client::error_json(
            {"", "", "too many clients (" + std::to_string(options.max_clients) + " connected); try again later", std::nullopt}));
        asio::async_write(*refused, asio::buffer(*line), [refused, line](const error_code&, std::size_t) {
            error_code ignored;
            refused->close(ignored);
        });
        return;
    }
    ++stats.clients_accepted;
    const std::uint64_t id = next_session_id++;
    auto session = std::make_shared<Session<Socket>>(id, shared_from_this(), std::move(socket));
    sessions.emplace(id, session);
    session->push_greeting(version_json());
    session->start();
}

template <class Protocol>
void ControlServer::Impl::accept(asio::basic_socket_acceptor<Protocol>& acceptor) {
    acceptor.async_accept([weak = weak_from_this(), &acceptor](const error_code& ec, typename Protocol::socket socket) {
        auto self = weak.lock();
        if (!self || self->stopped || ec == asio::error::operation_aborted) return;
        if (ec) {
            // EMFILE and the like: wait a little rather than spin on the failing accept.
            logger().warn("accept failed: " + ec.message());
            auto timer = std::make_shared<asio::steady_timer>(self->io, std::chrono::milliseconds(100));
            timer->async_wait([weak, &acceptor, timer](const error_code& wait_ec) {
                auto again = weak.lock();
                if (again && !again->stopped && !wait_ec) again->accept(acceptor);
            });
            return;
        }
        self->admit(std::move(socket));
        self->accept(acceptor);
    });
}

ControlServer::ControlServer(asio::io_context& io, ControlBackend& backend, ControlServerOptions options)
    : impl_(std::make_shared<Impl>(io, backend, options)) {}

ControlServer::~ControlServer() { stop(); }

Result<> ControlServer::listen_unix_fd(int fd) {
    error_code ec;
    impl_->unix_acceptor.emplace(impl_->io);
    impl_->unix_acceptor->assign(asio::local::stream_protocol(), fd, ec);
    if (ec) {
        impl_->unix_acceptor.reset();
        ::close(fd);
        return r2d::fail("cannot adopt the control socket (fd " + std::to_string(fd) + "): " + ec.message());
    }
    impl_->accept(*impl_->unix_acceptor);
    return {};
}

Result<std::uint16_t> ControlServer::listen_tcp(const std::string& address, std::uint16_t port) {
    error_code ec;
    // The configuration permits "localhost" (control.tcp): IPv4's loopback, which every client
    // resolving the name tries, without a resolver call.
    const auto ip = asio::ip::make_address(address == "localhost" ? "127.0.0.1" : address, ec);
    if (ec) return r2d::fail("TCP listener: '" + address + "' is not an IP address");
    const asio::ip::tcp::endpoint endpoint(ip, port);
    asio::ip::tcp::acceptor acceptor(impl_->io);
    const std::string where = address + ":" + std::to_string(port);
    if (acceptor.open(endpoint.protocol(), ec); ec) return r2d::fail("TCP listener " + where + ": open: " + ec.message());
    if (acceptor.set_option(asio::socket_base::reuse_address(true), ec); ec) return r2d::fail("TCP listener " + where + ": " + ec.message());
    if (acceptor.bind(endpoint, ec); ec) return r2d::fail("TCP listener " + where + ": bind: " + ec.message());
    if (acceptor.listen(asio::socket_base::max_listen_connections, ec); ec) return r2d::fail("TCP listener " + where + ": listen: " + ec.message());
    const std::uint16_t bound = acceptor.local_endpoint(ec).port();
    impl_->tcp_acceptor.emplace(std::move(acceptor));
    impl_->accept(*impl_->tcp_acceptor);
    return bound;
}

void ControlServer::publish_cloud(const CloudFramePtr& frame) {
    if (!frame || impl_->stopped) return;
    ++impl_->stats.frames_published;
    const bool is_scan = frame->kind == CloudKind::scan;
    std::vector<std::pair<std::uint32_t, EncodedCloudPtr>> encoded;  // one per field selection
    for (auto& [id, session] : impl_->sessions) {
        if (!session->accepting_pushes()) continue;
        const client::WatchRequest& w = session->watch();
        if (!(is_scan ? w.scans : w.sweeps)) continue;
        const std::uint32_t bits = w.fields.bits();
        EncodedCloudPtr cloud;
        for (const auto& [b, c] : encoded)
            if (b == bits) cloud = c;
        if (!cloud) {
            auto made = std::make_shared<EncodedCloud>();
            auto layout = client::PointLayout::for_fields(w.fields);
            made->header_prefix = client::dump_line(cloud_header(*frame, layout).to_json_without_dropped());
            made->header_prefix.pop_back();  // the closing brace: each client appends its "dropped"
            made->sweep = !is_scan;
            made->payload_bytes = frame->points.size() * layout.point_step;
            if (made->payload_bytes > impl_->options.cloud_chunk_bytes) {
                made->frame = frame;
                made->layout = std::move(layout);
            } else {
                made->payload.resize(made->payload_bytes);
                client::encode_points(layout, std::span<const CloudPoint>(frame->points), made->payload.data());
            }
            cloud = made;
            encoded.emplace_back(bits, cloud);
        }
        session->push_cloud(cloud);
    }
}

void ControlServer::publish_status(const nlohmann::json& status) {
    if (impl_->stopped) return;
    std::shared_ptr<const std::string> line;
    for (auto& [id, session] : impl_->sessions) {
        if (!session->accepting_pushes() || !session->watch().status) continue;
        if (!line) {
            nlohmann::json j = {{"class", "STATUS"}};
            merge_object(j, status);
            line = make_line(j);
        }
        session->push_message(line);
    }
}

void ControlServer::publish_event(const nlohmann::json& event) {
    if (impl_->stopped) return;
    if (!event.is_object() || !event.contains("class") || !event["class"].is_string() || event["class"].get_ref<const std::string&>().empty()) {
        logger().warn("an event without a \"class\" was not published: " + client::dump_line(event).substr(0, 200));
        return;
    }
    std::shared_ptr<const std::string> line;
    for (auto& [id, session] : impl_->sessions) {
        if (!session->accepting_pushes() || !session->watch().events) continue;
        if (!line) line = make_line(event);
        session->push_message(line);
    }
}

void ControlServer::stop() {
    if (impl_->stopped) return;
    impl_->stopped = true;
    error_code ec;
    // Closing an inherited socket's fd leaves the node alone: systemd owns it (systemd.socket(5)).
    if (impl_->unix_acceptor) impl_->unix_acceptor->close(ec);
    if (impl_->tcp_acceptor) impl_->tcp_acceptor->close(ec);
    auto sessions = std::move(impl_->sessions);
    impl_->sessions.clear();
    for (auto& [id, session] : sessions) session->close();
}

ControlServerStats ControlServer::stats() const {
    ControlServerStats s = impl_->stats;
    s.clients = impl_->sessions.size();
    s.sessions_alive = impl_->live->sessions;
    return s;
}

std::size_t ControlServer::client_count() const { return impl_->sessions.size(); }

const ControlServerOptions& ControlServer::options() const noexcept { return impl_->options; }

}  // namespace r2d::daemon
