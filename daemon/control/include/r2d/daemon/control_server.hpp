// r2dlidard's control and stream server (docs/protocol.md): newline-delimited JSON requests and
// replies, and CLOUD frames, on the daemon's unix socket (and optionally TCP), all on the
// daemon's single io_context. Requests are parsed and validated here (r2d/client/requests.hpp)
// before the daemon sees them through ControlBackend; the daemon pushes clouds, status and
// events through publish_*(). Each client has a bounded queue that drops whole oldest frames,
// so a slow or stalled client never delays capture or the other clients.
#pragma once

#include "r2d/client/protocol.hpp"
#include "r2d/client/requests.hpp"
#include "r2d/common/result.hpp"
#include "r2d/daemon/cloud.hpp"

#include <nlohmann/json.hpp>

#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <variant>

namespace boost::asio {
class io_context;
}

namespace r2d::daemon {

using client::CalibrateRequest;
using client::ModeRequest;
using client::PtuRequest;

/// A refusal by the daemon: the ERROR names `field` (may be "") and gives `reason`.
struct BackendError {
    std::string field;
    std::string reason;
};

/// The daemon's answer to a command: the reply's members (the server adds "class" and "id"),
/// or a refusal.
using Reply = Expected<nlohmann::json, BackendError>;

/// `return refuse("speed_deg_s", "above …");` in a function returning Reply.
[[nodiscard]] inline tl::unexpected<BackendError> refuse(std::string field, std::string reason) {
    return tl::unexpected(BackendError{std::move(field), std::move(reason)});
}

/// What the server asks of the daemon. Called on the io_context's thread, one call at a time;
/// calls must not block (start long work, answer at once, report progress with
/// ControlServer::publish_event). An exception is answered with an ERROR and logged.
class ControlBackend {
public:
    virtual ~ControlBackend() = default;
    /// Members added to VERSION, e.g. {"release": "0.1.0"}.
    virtual nlohmann::json version() = 0;
    /// The daemon's status object: mode, devices' states and rates, calibration, ... .
    virtual nlohmann::json status() = 0;
    /// A JSON array of device objects (model, firmware, serial, path, state, rates, error counters).
    virtual nlohmann::json devices() = 0;
    /// The effective configuration as an object.
    virtual nlohmann::json config() = 0;
    virtual Reply mode(const ModeRequest& request) = 0;
    virtual Reply calibrate(const CalibrateRequest& request) = 0;
    virtual Reply ptu(const PtuRequest& request) = 0;
};

struct ControlServerOptions {
    /// Requests longer than this (newline excluded) get an ERROR; the rest of the line is discarded.
    std::size_t max_request_bytes = client::default_max_request_bytes;
    /// Connections beyond this get an ERROR line and are closed.
    std::size_t max_clients = 64;
    /// Per-client queue bounds for CLOUD frames: when a new frame would exceed either, whole
    /// oldest frames are dropped (never the one being written). One frame is always accepted, so
    /// a frame larger than max_queued_bytes still goes out when the queue is otherwise empty.
    /// The bytes are what the waiting frames hold in memory: header and encoded payload for a
    /// frame encoded at once, header and sizeof(CloudPoint) per point for one encoded while
    /// written (see cloud_chunk_bytes). A frame shared by several queues counts in each.
    std::size_t max_queued_frames = 8;
    std::size_t max_queued_bytes = std::size_t{64} << 20;
    /// A frame whose payload is larger than this (a half sweep, not a scan) is not encoded at
    /// publication: each client's session encodes it this many bytes at a time into a buffer
    /// of its own, one write per chunk, so no payload-sized copy exists and the event loop is
    /// never held for a whole frame. Smaller frames are encoded once and shared.
    std::size_t cloud_chunk_bytes = std::size_t{256} << 10;
    /// Per-client bound for pushed STATUS and event objects (oldest dropped first).
    std::size_t max_queued_messages = 256;
    /// A client whose replies back up beyond this many is not read from until they drain (its
    /// own backpressure; other clients are unaffected).
    std::size_t max_pending_replies = 64;
};

/// Server-wide counters.
struct ControlServerStats {
    std::size_t clients = 0;            ///< connected now
    std::size_t sessions_alive = 0;     ///< session objects alive (equals clients once closes settle; a leak check)
    std::uint64_t clients_accepted = 0;
    std::uint64_t clients_refused = 0;  ///< over max_clients
    std::uint64_t requests = 0;
    std::uint64_t errors = 0;           ///< ERROR objects sent
    std::uint64_t frames_published = 0;
    std::uint64_t frames_queued = 0;    ///< frame deliveries queued, summed over clients
    std::uint64_t frames_dropped = 0;   ///< summed over clients
    std::uint64_t bytes_dropped = 0;
    std::uint64_t messages_dropped = 0;
    std::uint64_t bytes_sent = 0;
};

/// What the daemon pushes to its clients: the control server in r2dlidard, a recorder in the
/// in-process tests.
class Publisher {
public:
    virtual ~Publisher() = default;
    virtual void publish_cloud(const CloudFramePtr& frame) = 0;
    virtual void publish_status(const nlohmann::json& status) = 0;
    virtual void publish_event(const nlohmann::json& event) = 0;
    [[nodiscard]] virtual ControlServerStats stats() const = 0;
};

class ControlServer final : public Publisher {
public:
    /// `backend` must outlive the server. Nothing is accepted until listen_*().
    ControlServer(boost::asio::io_context& io, ControlBackend& backend, ControlServerOptions options = {});
    ~ControlServer() override;
    ControlServer(const ControlServer&) = delete;
    ControlServer& operator=(const ControlServer&) = delete;

    /// Accepts on an already-listening unix stream socket (from notify.hpp's open_unix_listener,
    /// possibly systemd's). Takes ownership of the fd. Pass fcntl(listener.fd(), F_DUPFD_CLOEXEC, 3)
    /// and keep the UnixListener, so that a node bound by the daemon is still unlinked at exit
    /// (release() would give that up). Fails when the fd cannot be adopted (the fd is then
    /// closed).
    Result<> listen_unix_fd(int fd);
    /// Binds and listens on TCP (off by default in the daemon; 127.0.0.1 when on). `address` is
    /// an IP address or "localhost" (127.0.0.1). Port 0 picks one: the bound port is returned.
    Result<std::uint16_t> listen_tcp(const std::string& address, std::uint16_t port);

    /// Pushes a frame to every client whose WATCH wants its kind (scans or sweeps). A small
    /// payload is encoded once per distinct field selection and shared between the queues; a
    /// large one (over cloud_chunk_bytes) is encoded by each session as it writes it, from the
    /// frame the queues share. Call on the io_context's thread.
    void publish_cloud(const CloudFramePtr& frame) override;
    /// Pushes a STATUS object (its "class" is set to STATUS) to clients watching status.
    void publish_status(const nlohmann::json& status) override;
    /// Pushes an event (an object with a string "class": CALIBRATE, BIAS, DEVICE, ...) to clients
    /// watching events. One without a class is logged and not sent.
    void publish_event(const nlohmann::json& event) override;

    /// Closes the listeners and every connection (pending writes are abandoned).
    void stop();

    [[nodiscard]] ControlServerStats stats() const override;
    [[nodiscard]] std::size_t client_count() const;
    [[nodiscard]] const ControlServerOptions& options() const noexcept;

    struct Impl;

private:
    std::shared_ptr<Impl> impl_;
};

/// The CLOUD header for a frame with `layout` (the payload not included; "dropped" left out).
[[nodiscard]] client::CloudHeader cloud_header(const CloudFrame& frame, const client::PointLayout& layout);

}  // namespace r2d::daemon
