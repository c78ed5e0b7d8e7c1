// Internal to r2d_sim: what SimServer (UTM-30LX) and PtuServer (PTU-D48E) share. A device core
// with the receive/poll/next_event_ns shape runs on real time through DeviceClock; DeviceLink
// carries its bytes over a pseudo-terminal published at a stable symlink and a TCP listener
// taking one client at a time. What differs per device (baud, buffer sizes, message labels,
// what happens on connect) is spelled out in DeviceLinkOptions and DeviceLinkHooks.
#pragma once

#include <utility>  // before Asio: Boost 1.74 headers use std::exchange

#include "r2d/common/log.hpp"

#include <boost/asio.hpp>

#include <termios.h>

#include <algorithm>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::sim::detail {

/// Wake-ups of a device's timer that came late: the host did not run the simulator (a loaded
/// or paused test machine). A real device has its own processor; its simulator's lateness is the
/// host's fault, and a test that checks every loss needs to know when it happened.
struct LateWakeups {
    static constexpr std::int64_t kThresholdNs = 50'000'000;  ///< two LIDAR scan periods
    static constexpr std::size_t kRecent = 64;
    std::uint64_t count = 0;  ///< wake-ups later than the threshold
    std::int64_t max_ns = 0;  ///< the latest of all of them
    /// The most recent ones: (CLOCK_MONOTONIC ns of the wake-up, how late in ns), oldest first.
    std::deque<std::pair<std::int64_t, std::int64_t>> recent;
    void note(std::int64_t monotonic_ns, std::int64_t late_ns) {
        if (late_ns < kThresholdNs) return;
        ++count;
        max_ns = std::max(max_ns, late_ns);
        recent.emplace_back(monotonic_ns, late_ns);
        if (recent.size() > kRecent) recent.pop_front();
    }
};

/// Drives a device core on steady_clock: simulated ns = now - epoch. `Chunk` is what poll()
/// returns; every chunk goes to `dispatch`.
template <class Device, class Chunk>
class DeviceClock {
public:
    DeviceClock(boost::asio::io_context& io, Device& device, std::chrono::steady_clock::time_point epoch,
                std::function<void(Chunk&)> dispatch)
        : device_(device), epoch_(epoch), timer_(io), dispatch_(std::move(dispatch)) {}

    [[nodiscard]] std::int64_t now_ns() const {
        return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - epoch_)
            .count();
    }
    [[nodiscard]] std::chrono::steady_clock::time_point epoch() const { return epoch_; }
    [[nodiscard]] bool stopped() const { return stopped_; }

    /// Hands out everything due now, then waits for the device's next event.
    void pump() {
        if (stopped_) return;
        for (Chunk& chunk : device_.poll(now_ns())) dispatch_(chunk);
        arm();
    }
    void arm() {
        const auto next = device_.next_event_ns();
        if (!next) {
            timer_.cancel();
            return;
        }
        const auto due = epoch_ + std::chrono::nanoseconds(*next);
        timer_.expires_at(due);
        timer_.async_wait([this, due](const boost::system::error_code& ec) {
            if (ec) return;
            const auto now = std::chrono::steady_clock::now();
            late_.note(std::chrono::duration_cast<std::chrono::nanoseconds>(now.time_since_epoch()).count(),
                       std::chrono::duration_cast<std::chrono::nanoseconds>(now - due).count());
            pump();
        });
    }
    [[nodiscard]] const LateWakeups& late_wakeups() const { return late_; }
    /// Bytes from the host, received now; `extra` goes to the device's receive() after the
    /// time (the PTU takes the link the bytes came from, so it answers on that link).
    template <class... Extra>
    void feed(std::string_view bytes, Extra... extra) {
        device_.receive(bytes, now_ns(), extra...);
        pump();
    }
    void stop() {
        stopped_ = true;
        timer_.cancel();
    }

private:
    Device& device_;
    std::chrono::steady_clock::time_point epoch_;
    boost::asio::steady_timer timer_;
    std::function<void(Chunk&)> dispatch_;
    bool stopped_ = false;
    LateWakeups late_;
};

struct DeviceLinkOptions {
    std::optional<std::string> pty_link;  ///< symlink path for the pty slave; nullopt: no pty
    std::optional<std::string> tcp_host;  ///< nullopt: no TCP
    std::uint16_t tcp_port = 0;
    speed_t pty_baud = B115200;            ///< what the pty slave reports to a client
    std::size_t read_buffer_bytes = 4096;  ///< largest piece handed to the device per read
    /// "" or e.g. "PTU": named in log lines and error messages ("PTU pty read: ...").
    std::string device_name;
    /// true: the server holds the pty slave open, so what the device sends while no program has
    /// the port open waits in the pty for the next one (a device with its own buffer). false: a
    /// port nobody has open delivers nothing, as a serial line does: such output is discarded,
    /// and what a program left unread when it closed the port is flushed.
    bool hold_pty_slave = true;
};

/// Which of a device's two links bytes arrived on.
enum class LinkSource : std::uint8_t { pty, tcp };

struct DeviceLinkHooks {
    std::function<void(std::string_view bytes, LinkSource from)> received;  ///< bytes from the pty or the TCP client
    std::function<bool()> accepting;                       ///< false: every TCP connection is refused
    std::function<void()> tcp_accepted;                    ///< after a client was taken
    std::function<void()> tcp_refused;                     ///< after a client was turned away
    std::function<void()> host_went_away;                  ///< the TCP client closed or failed
    std::function<void()> pty_opened;                      ///< after the pty is (re)published
};

/// The pty and the TCP listener of one simulated device, on one io_context.
class DeviceLink {
public:
    DeviceLink(boost::asio::io_context& io, DeviceLinkOptions options, DeviceLinkHooks hooks,
               std::string logger_component);
    DeviceLink(const DeviceLink&) = delete;
    DeviceLink& operator=(const DeviceLink&) = delete;

    /// The TCP listener, then the pty, as configured. These throw std::runtime_error naming
    /// the path/endpoint on failure.
    void open_all();
    /// The device was unplugged: pty closed, TCP client dropped (the listener stays).
    void unplug();
    /// The device is back: the pty is re-published (a failure is logged).
    void replug();
    /// Closes the pty, removes the symlink, drops the client, closes the listener.
    void close_all();

    /// Sends `bytes` as one chunk; false when that link is closed, failed, has more than 1 MiB
    /// waiting, or (without a held slave) no program has the pty open: the chunk is then
    /// dropped whole, never part of it.
    bool write_pty(const std::string& bytes);
    bool write_tcp(const std::string& bytes);

    /// Host links open now (TCP client, pty).
    [[nodiscard]] std::uint64_t clients() const { return (tcp_conn_ ? 1u : 0u) + (pty_sd_.is_open() ? 1u : 0u); }
    [[nodiscard]] std::uint16_t tcp_port() const;
    /// The current pty slave (e.g. /dev/pts/7); empty when closed.
    [[nodiscard]] const std::string& pty_slave() const { return pty_slave_; }

private:
    struct TcpConn {
        TcpConn(boost::asio::io_context& io, std::size_t buffer_bytes) : socket(io), buf(buffer_bytes) {}
        boost::asio::ip::tcp::socket socket;
        std::vector<char> buf;
        std::deque<std::string> queue;
        std::size_t queued_bytes = 0;
    };

    std::string labelled(const std::string& what) const;
    void pty_open();
    void pty_close();
    void tcp_listen();
    /// `host_went_away`: tells the device through the hook (a close on our side does not).
    void tcp_drop(bool host_went_away);
    void pty_read();
    /// Without a held slave: true while no program has the port open.
    [[nodiscard]] bool pty_unattended() const;
    /// After a read error without a held slave: while nobody has the port open, drops what
    /// waits for a reader; reads again once somebody has it.
    void pty_unattended_read_retry();
    void pty_wait_writable();
    void tcp_accept();
    void tcp_read(const std::shared_ptr<TcpConn>& conn);
    void tcp_write_front(const std::shared_ptr<TcpConn>& conn);

    boost::asio::io_context& io_;
    DeviceLinkOptions options_;
    DeviceLinkHooks hooks_;
    log::Logger logger_;

    boost::asio::posix::stream_descriptor pty_sd_;
    boost::asio::steady_timer pty_retry_;
    int pty_slave_fd_ = -1;
    std::string pty_slave_;
    std::vector<char> pty_buf_;
    std::string pty_pending_;  ///< rest of a chunk the pty did not take at once
    bool pty_waiting_ = false;

    boost::asio::ip::tcp::acceptor acceptor_;
    std::shared_ptr<TcpConn> tcp_conn_;
};

/// Acts on a chunk that unplugs or re-plugs the device and returns true; false for any other
/// chunk (its bytes are for the host).
template <class ChunkKindT>
bool apply_plug_change(DeviceLink& link, ChunkKindT kind) {
    if (kind == ChunkKindT::unplug) {
        link.unplug();
        return true;
    }
    if (kind == ChunkKindT::replug) {
        link.replug();
        return true;
    }
    return false;
}

/// The endpoints of a server's options (pty_link, tcp_host, tcp_port); the rest stays default.
template <class ServerOptionsT>
DeviceLinkOptions link_endpoints(const ServerOptionsT& server_options) {
    DeviceLinkOptions o;
    o.pty_link = server_options.pty_link;
    o.tcp_host = server_options.tcp_host;
    o.tcp_port = server_options.tcp_port;
    return o;
}

/// The hooks any device core gives its link: host bytes reach the device at once, a TCP
/// client is taken only while the device is plugged, and a host that goes away returns the
/// device to idle (urg_sim's behaviour). `device` and `clock` must outlive the link.
template <class Device, class Chunk>
DeviceLinkHooks device_hooks(Device& device, DeviceClock<Device, Chunk>& clock) {
    DeviceLinkHooks h;
    h.received = [&clock](std::string_view bytes, LinkSource) { clock.feed(bytes); };
    h.accepting = [&device] { return device.plugged(); };
    h.host_went_away = [&device, &clock] {
        device.disconnect(clock.now_ns());
        clock.pump();
    };
    return h;
}

}  // namespace r2d::sim::detail
