// Byte transports for sensor drivers: one interface, several sources (serial/pty, TCP, replay of
// a recorded byte log) and a recording decorator. The driver above sees only bytes and errors.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <span>
#include <string>
#include <string_view>
#include <system_error>

namespace r2d::transport {

/// Host clock of every timestamp in this layer and in the drivers above it: CLOCK_MONOTONIC in
/// nanoseconds (std::chrono::steady_clock is CLOCK_MONOTONIC with libstdc++ on Linux). It does not
/// jump with NTP steps, so intervals and the sensor clock model stay meaningful.
[[nodiscard]] std::int64_t monotonic_now_ns() noexcept;

/// An I/O failure: the code to branch on and a message that names the device and the operation,
/// e.g. "serial /dev/ttyACM0: open: No such file or directory".
struct Error {
    std::error_code code;
    std::string message;
    [[nodiscard]] explicit operator bool() const noexcept { return static_cast<bool>(code); }
};

/// Builds "<device>: <operation>: <code.message()>".
[[nodiscard]] Error make_error(std::string_view device, std::string_view operation,
                               std::error_code code);

/// End of stream, EIO, ECONNRESET, EPIPE, ENODEV, ENXIO, EBADF...: the device went away.
[[nodiscard]] bool is_device_loss(const std::error_code& code) noexcept;
/// The operation was cancelled by close().
[[nodiscard]] bool is_aborted(const std::error_code& code) noexcept;
/// The error code used for end of stream (boost::asio::error::eof as a std::error_code).
[[nodiscard]] std::error_code eof_error() noexcept;

/// An asynchronous byte stream bound to an io_context. Contract:
/// - Every handler is invoked through the io_context (never inline from the initiating call).
/// - At most one read is outstanding; writes may be queued and complete in order.
/// - close() cancels pending operations: their handlers receive an aborted error. After close()
///   the transport may be opened again (unless reopenable() is false and the source is spent).
/// - Handlers must not throw. The transport must outlive its pending operations, or be kept alive
///   by what their handlers capture.
class Transport {
public:
    using OpenHandler = std::function<void(const Error&)>;
    /// `host_ns`, in monotonic_now_ns() units (a replay passes the recorded time, a recorder logs
    /// exactly this value): for a read, when it completed; for a write, when the transport handed
    /// the bytes to the system, before they could be on the wire. A write's completion can run
    /// long after the bytes left (a starved process), and every user of a write's time bounds a
    /// round trip from below with it: a late stamp would make the round trip look short and its
    /// midpoint late.
    using IoHandler = std::function<void(const Error&, std::size_t bytes, std::int64_t host_ns)>;

    virtual ~Transport() = default;
    Transport() = default;
    Transport(const Transport&) = delete;
    Transport& operator=(const Transport&) = delete;

    /// Human-readable device name used in every error: "serial /dev/ttyACM0", "tcp host:port"...
    [[nodiscard]] virtual const std::string& name() const noexcept = 0;
    /// Opens (or connects). The handler gets an empty Error on success.
    virtual void async_open(OpenHandler handler) = 0;
    /// Reads at least one byte into `buffer` (which must stay valid until the handler runs).
    /// End of stream is reported as an error with eof_error().
    virtual void async_read_some(std::span<char> buffer, IoHandler handler) = 0;
    /// Writes all of `bytes`; the transport owns the copy until the handler runs.
    virtual void async_write(std::string bytes, IoHandler handler) = 0;
    /// Closes the device and cancels pending operations. Idempotent, never throws.
    virtual void close() noexcept = 0;
    [[nodiscard]] virtual bool is_open() const noexcept = 0;
    /// The host time, in monotonic_now_ns() units, at which the transport's latest event happened
    /// as far as the caller should know. Live transports return the current time; a replay
    /// returns the recorded time of the last chunk it delivered, so that a replayed session
    /// reproduces the recorded host timestamps.
    [[nodiscard]] virtual std::int64_t now_ns() const noexcept { return monotonic_now_ns(); }
    /// False for sources that cannot come back once they ended (a replay past its last segment).
    [[nodiscard]] virtual bool reopenable() const noexcept { return true; }
};

}  // namespace r2d::transport
