#include "r2d/client/connection.hpp"

#include "r2d/common/json_text.hpp"

#include <netdb.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <utility>

namespace r2d::client {

namespace {
/// The protocol's deepest object is a few levels; anything far deeper is not the daemon's.
constexpr std::size_t kMaxLineDepth = 64;
}  // namespace

MessageDecoder::MessageDecoder(std::size_t max_line_bytes, std::size_t max_payload_bytes)
    : max_line_bytes_(max_line_bytes), max_payload_bytes_(max_payload_bytes) {}

void MessageDecoder::feed(std::span<const std::byte> data) {
    // Compact before growing, so a long stream does not keep consumed bytes around.
    if (start_ > 0 && start_ >= buffer_.size() / 2) {
        buffer_.erase(buffer_.begin(), buffer_.begin() + static_cast<std::ptrdiff_t>(start_));
        start_ = 0;
    }
    buffer_.insert(buffer_.end(), data.begin(), data.end());
}

std::optional<Message> MessageDecoder::next() {
    if (pending_cloud_) {
        Cloud& cloud = *pending_cloud_->cloud;
        const std::size_t want = cloud.header.bytes - cloud.payload.size();
        const std::size_t have = std::min(want, buffer_.size() - start_);
        cloud.payload.insert(cloud.payload.end(), buffer_.begin() + static_cast<std::ptrdiff_t>(start_),
                             buffer_.begin() + static_cast<std::ptrdiff_t>(start_ + have));
        start_ += have;
        if (cloud.payload.size() < cloud.header.bytes) return std::nullopt;
        std::optional<Message> done = std::move(pending_cloud_);
        pending_cloud_.reset();
        return done;
    }
    const auto begin = buffer_.begin() + static_cast<std::ptrdiff_t>(start_);
    const auto nl = std::find(begin, buffer_.end(), std::byte{'\n'});
    if (nl == buffer_.end()) {
        if (buffer_.size() - start_ > max_line_bytes_)
            throw ClientError(ClientError::Kind::protocol, "a line from the daemon is longer than " + std::to_string(max_line_bytes_) + " bytes");
        return std::nullopt;
    }
    const std::string_view line(reinterpret_cast<const char*>(&*begin), static_cast<std::size_t>(nl - begin));
    // The same bound whether the line arrived whole or in pieces.
    if (line.size() > max_line_bytes_)
        throw ClientError(ClientError::Kind::protocol, "a line from the daemon is longer than " + std::to_string(max_line_bytes_) + " bytes");
    start_ += line.size() + 1;
    auto parsed = text::parse_json_bounded(line, kMaxLineDepth);
    if (!parsed)
        throw ClientError(ClientError::Kind::protocol, "the daemon sent a line that is not JSON we accept: " + parsed.error().message);
    Message msg;
    msg.json = std::move(*parsed);
    if (!msg.json.is_object() || !msg.json.contains("class") || !msg.json["class"].is_string())
        throw ClientError(ClientError::Kind::protocol, "the daemon sent an object without a \"class\"");
    msg.cls = msg.json["class"].get<std::string>();
    if (msg.cls != "CLOUD") return msg;
    auto header = CloudHeader::from_json(msg.json);
    if (!header) throw ClientError(ClientError::Kind::protocol, "bad CLOUD header: " + header.error().message);
    Cloud cloud{std::move(*header), {}};
    if (cloud.header.bytes > max_payload_bytes_)
        throw ClientError(ClientError::Kind::protocol, "CLOUD payload of " + std::to_string(cloud.header.bytes) + " bytes exceeds the limit of " +
                                                           std::to_string(max_payload_bytes_));
    // No reserve(header.bytes): memory follows the bytes that really arrive, not what a header
    // declares (a lying or cut-off stream would otherwise hold up to max_payload_bytes at once).
    msg.cloud = std::move(cloud);
    pending_cloud_ = std::move(msg);
    return next();
}

namespace {

std::string errno_text() { return std::strerror(errno); }

int wait_ms(const Connection::Timeout& t, std::chrono::steady_clock::time_point deadline) {
    if (!t) return -1;
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now()).count();
    return left < 0 ? 0 : static_cast<int>(left);
}

}  // namespace

Connection::Connection(int fd) : fd_(fd) {}

Connection::Connection(Connection&& other) noexcept
    : fd_(std::exchange(other.fd_, -1)),
      decoder_(std::move(other.decoder_)),
      backlog_(std::move(other.backlog_)),
      version_(std::move(other.version_)),
      next_id_(other.next_id_) {}

Connection& Connection::operator=(Connection&& other) noexcept {
    if (this != &other) {
        if (fd_ >= 0) ::close(fd_);
        fd_ = std::exchange(other.fd_, -1);
        decoder_ = std::move(other.decoder_);
        backlog_ = std::move(other.backlog_);
        version_ = std::move(other.version_);
        next_id_ = other.next_id_;
    }
    return *this;
}

Connection::~Connection() {
    if (fd_ >= 0) ::close(fd_);
}

namespace {

/// Reads the VERSION greeting, or turns the daemon's refusal (an ERROR, e.g. too many clients) into an error.
void expect_version(Connection& c, nlohmann::json& version, const std::string& where, Connection::Timeout timeout) {
    Message first = c.read(timeout);
    if (first.cls == "ERROR") {
        const auto reason = first.json.find("reason");
        const bool readable = reason != first.json.end() && reason->is_string();
        throw ClientError(ClientError::Kind::connect,
                          where + " refused the connection: " + (readable ? reason->get<std::string>() : std::string("?")));
    }
    if (first.cls != "VERSION") throw ClientError(ClientError::Kind::protocol, where + " did not start with VERSION but " + first.cls);
    version = std::move(first.json);
}

}  // namespace

Connection Connection::connect_unix(const std::string& path, Timeout timeout) {
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    if (path.empty() || path.size() >= sizeof addr.sun_path)
        throw ClientError(ClientError::Kind::connect, "socket path '" + path + "' is empty or too long");
    path.copy(addr.sun_path, sizeof addr.sun_path - 1);
    const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd < 0) throw ClientError(ClientError::Kind::connect, "socket: " + errno_text());
    Connection c(fd);
    if (::connect(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) != 0)
        throw ClientError(ClientError::Kind::connect, "cannot connect to " + path + ": " + errno_text());
    expect_version(c, c.version_, path, timeout);
    return c;
}

Connection Connection::connect_tcp(const std::string& host, std::uint16_t port, Timeout timeout) {
    addrinfo hints{};
    hints.ai_family = AF_UNSPEC;
    hints.ai_socktype = SOCK_STREAM;
    addrinfo* found = nullptr;
    const std::string where = host + ":" + std::to_string(port);
    if (const int rc = ::getaddrinfo(host.c_str(), std::to_string(port).c_str(), &hints, &found); rc != 0)
        throw ClientError(ClientError::Kind::connect, "cannot resolve " + where + ": " + ::gai_strerror(rc));
    std::string last_error = "no address";
    for (addrinfo* a = found; a; a = a->ai_next) {
        const int fd = ::socket(a->ai_family, a->ai_socktype | SOCK_CLOEXEC, a->ai_protocol);
        if (fd < 0) continue;
        if (::connect(fd, a->ai_addr, a->ai_addrlen) == 0) {
            ::freeaddrinfo(found);
            Connection c(fd);
            expect_version(c, c.version_, where, timeout);
            return c;
        }
        last_error = errno_text();
        ::close(fd);
    }
    ::freeaddrinfo(found);
    throw ClientError(ClientError::Kind::connect, "cannot connect to " + where + ": " + last_error);
}

void Connection::send(const nlohmann::json& request) { send_raw(dump_line(request) + "\n"); }

void Connection::send_raw(std::string_view bytes) {
    std::size_t sent = 0;
    while (sent < bytes.size()) {
        const ssize_t n = ::send(fd_, bytes.data() + sent, bytes.size() - sent, MSG_NOSIGNAL);
        if (n < 0 && errno == EINTR) continue;
        if (n < 0) throw ClientError(ClientError::Kind::io, "send: " + errno_text());
        sent += static_cast<std::size_t>(n);
    }
}

std::optional<Message> Connection::read_one(Timeout timeout, int wake_fd) {
    const auto deadline = std::chrono::steady_clock::now() + timeout.value_or(std::chrono::milliseconds(0));
    std::byte buf[65536];
    for (;;) {
        if (auto msg = decoder_.next()) return msg;
        pollfd p[2] = {{fd_, POLLIN, 0}, {wake_fd, POLLIN, 0}};
        const int r = ::poll(p, wake_fd >= 0 ? 2 : 1, wait_ms(timeout, deadline));
        if (r < 0 && errno == EINTR) continue;
        if (r < 0) throw ClientError(ClientError::Kind::io, "poll: " + errno_text());
        if (r == 0 || (wake_fd >= 0 && p[1].revents != 0)) return std::nullopt;
        const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
        if (n < 0 && (errno == EINTR || errno == EAGAIN)) continue;
        if (n < 0) throw ClientError(ClientError::Kind::io, "recv: " + errno_text());
        if (n == 0) throw ClientError(ClientError::Kind::closed, "the daemon closed the connection");
        decoder_.feed(std::span<const std::byte>(buf, static_cast<std::size_t>(n)));
    }
}

Message Connection::read(Timeout timeout) {
    if (!backlog_.empty()) {
        Message m = std::move(backlog_.front());
        backlog_.pop_front();
        return m;
    }
    if (auto m = read_one(timeout)) return std::move(*m);
    throw ClientError(ClientError::Kind::timeout, "no message from the daemon within " + std::to_string(timeout ? timeout->count() : 0) + " ms");
}

std::optional<Message> Connection::read_for(Timeout timeout, int wake_fd) {
    if (!backlog_.empty()) {
        Message m = std::move(backlog_.front());
        backlog_.pop_front();
        return m;
    }
    return read_one(timeout, wake_fd);
}

Message Connection::request(const Request& r, Timeout timeout) {
    const nlohmann::json id = next_id_++;
    send(to_json(r, id));
    const auto deadline = std::chrono::steady_clock::now() + timeout.value_or(std::chrono::milliseconds(0));
    for (;;) {
        Timeout left;
        if (timeout) left = std::max(std::chrono::milliseconds(0), std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now()));
        auto m = read_one(left);
        if (!m)
            throw ClientError(ClientError::Kind::timeout,
                              "no answer to " + std::string(request_class(r)) + " within " + std::to_string(timeout ? timeout->count() : 0) + " ms");
        const auto it = m->json.find("id");
        if (it != m->json.end() && *it == id) return std::move(*m);
        backlog_.push_back(std::move(*m));
    }
}

void Connection::shutdown_send() { ::shutdown(fd_, SHUT_WR); }

}  // namespace r2d::client
