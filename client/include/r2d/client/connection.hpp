// A small blocking client for r2dlidard (plain POSIX sockets, no Asio): connect, send requests,
// read messages, with CLOUD payloads decoded. For r2dctl, the tests and mapping clients.
#pragma once

#include "r2d/client/protocol.hpp"
#include "r2d/client/requests.hpp"

#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdint>
#include <deque>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

namespace r2d::client {

/// A failure to connect, send or receive, a timeout, or a reply the client cannot parse.
class ClientError : public std::runtime_error {
public:
    enum class Kind : std::uint8_t { connect, io, closed, timeout, protocol };
    ClientError(Kind kind, const std::string& what) : std::runtime_error(what), kind_(kind) {}
    [[nodiscard]] Kind kind() const noexcept { return kind_; }

private:
    Kind kind_;
};

/// A CLOUD frame: its header and its payload.
struct Cloud {
    CloudHeader header;
    std::vector<std::byte> payload;  ///< header.bytes little-endian bytes
    [[nodiscard]] std::vector<Point> points() const { return decode_points(header, payload); }
};

/// One message from the daemon.
struct Message {
    nlohmann::json json;         ///< the object as received (for CLOUD: the header)
    std::string cls;             ///< its "class"
    std::optional<Cloud> cloud;  ///< set for CLOUD
};

/// Incremental decoder of the daemon's byte stream into messages (pure, no I/O): for clients
/// with their own event loop.
class MessageDecoder {
public:
    /// `max_line_bytes` bounds a JSON line, `max_payload_bytes` a CLOUD payload.
    explicit MessageDecoder(std::size_t max_line_bytes = std::size_t{1} << 20,
                            std::size_t max_payload_bytes = std::size_t{1} << 30);
    void feed(std::span<const std::byte> data);
    /// The next complete message, or std::nullopt when more bytes are needed. Throws
    /// ClientError(protocol) on a line that is not a JSON object with a "class", or a CLOUD
    /// header that does not parse.
    std::optional<Message> next();

private:
    std::size_t max_line_bytes_;
    std::size_t max_payload_bytes_;
    std::vector<std::byte> buffer_;
    std::size_t start_ = 0;
    std::optional<Message> pending_cloud_;  ///< header read, payload not yet complete
};

class Connection {
public:
    using Timeout = std::optional<std::chrono::milliseconds>;  ///< std::nullopt: wait forever

    /// Connects to the daemon's unix socket and reads its VERSION (available as version()).
    /// Throws ClientError (connect; protocol when the first message is not a VERSION).
    static Connection connect_unix(const std::string& path, Timeout timeout = std::chrono::seconds(5));
    /// The same over TCP (when the daemon's TCP listener is on).
    static Connection connect_tcp(const std::string& host, std::uint16_t port, Timeout timeout = std::chrono::seconds(5));

    Connection(Connection&& other) noexcept;
    Connection& operator=(Connection&& other) noexcept;
    Connection(const Connection&) = delete;
    Connection& operator=(const Connection&) = delete;
    ~Connection();

    /// The VERSION the daemon sent on connect.
    [[nodiscard]] const nlohmann::json& version() const noexcept { return version_; }

    /// Sends one request object as a line (no validation: tests send bad ones on purpose).
    void send(const nlohmann::json& request);
    /// Sends raw bytes as they are (tests: garbage, truncated lines).
    void send_raw(std::string_view bytes);
    /// The next message (messages set aside by request() first). Throws ClientError(timeout)
    /// when none completes in time, ClientError(closed) at end of stream.
    Message read(Timeout timeout = std::nullopt);
    /// Like read(), but returns std::nullopt instead of throwing when no message completes in
    /// time, or as soon as `wake_fd` (when >= 0) is readable: a self-pipe or signalfd, which the
    /// caller drains. For loops that must also react to signals or other events.
    std::optional<Message> read_for(Timeout timeout, int wake_fd = -1);
    /// Sends `r` with a fresh "id" and returns the answer with that id (an object of the
    /// request's class, or an ERROR: check msg.cls); the messages that arrive meanwhile (clouds,
    /// pushed STATUS) are kept for read().
    Message request(const Request& r, Timeout timeout = std::chrono::seconds(5));
    /// Half-closes the sending side (the daemon answers what it has, then closes).
    void shutdown_send();
    [[nodiscard]] int fd() const noexcept { return fd_; }

private:
    explicit Connection(int fd);
    std::optional<Message> read_one(Timeout timeout, int wake_fd = -1);
    int fd_ = -1;
    MessageDecoder decoder_;
    std::deque<Message> backlog_;
    nlohmann::json version_;
    std::int64_t next_id_ = 1;
};

}  // namespace r2d::client
