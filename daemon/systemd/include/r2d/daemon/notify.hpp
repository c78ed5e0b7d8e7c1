// The daemon's side of systemd: sd_notify(3) readiness, status and watchdog messages, and socket
// activation (sd_listen_fds(3)) with a fallback to binding the socket ourselves, so that the same
// binary behaves the same in the foreground, in tests and under systemd (ecosystem.md §1.1, §1.2).
#pragma once

#include "r2d/common/result.hpp"

#include <sys/types.h>

#include <chrono>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::daemon {

/// Messages to the service manager over $NOTIFY_SOCKET (libsystemd's sd_notify). Without
/// NOTIFY_SOCKET (a foreground run, a test) every call is a no-op that returns false, so callers
/// never branch on whether systemd is there. Safe to call from any thread.
class Notifier {
public:
    /// True when $NOTIFY_SOCKET is set (whether or not anything listens on it).
    [[nodiscard]] bool enabled() const;

    /// READY=1: send once the configuration is loaded and the sockets are up, not when the
    /// devices appear (they come and go by hotplug). Also ends a reload.
    bool ready() const;
    /// RELOADING=1 (with MONOTONIC_USEC=, which systemd ≥ 253 wants): a SIGHUP reload started;
    /// follow it with ready().
    bool reloading() const;
    /// STOPPING=1: a clean stop started.
    bool stopping() const;
    /// STATUS=<line>, shown by `systemctl status`. Newlines become spaces (one line only).
    bool status(std::string_view line) const;
    /// WATCHDOG=1: the event loop is alive. Call every watchdog_ping_interval().
    bool watchdog() const;
    /// Sends raw assignments ("A=1\nB=2"). Returns libsystemd's result: > 0 sent, 0 no
    /// NOTIFY_SOCKET, < 0 a negative errno (e.g. nothing listens on the socket).
    int send(std::string_view assignments) const;

    /// WatchdogSec= as systemd passed it in $WATCHDOG_USEC (sd_watchdog_enabled); std::nullopt
    /// when the watchdog is off, malformed, or meant for another process ($WATCHDOG_PID).
    [[nodiscard]] std::optional<std::chrono::microseconds> watchdog_timeout() const;
    /// Half the watchdog timeout: how often watchdog() should be called.
    [[nodiscard]] std::optional<std::chrono::microseconds> watchdog_ping_interval() const;
};

/// The directory systemd created for the service from `variable` ("STATE_DIRECTORY",
/// "RUNTIME_DIRECTORY", "CONFIGURATION_DIRECTORY", "LOGS_DIRECTORY"; systemd.exec(5)): its first
/// entry when it lists several (colon-separated), or `fallback` when it is unset or empty (a run
/// by hand, a test).
[[nodiscard]] std::filesystem::path service_directory(const char* variable, const std::filesystem::path& fallback);

/// A listening socket that systemd passed, with its FileDescriptorName=.
struct ListenFd {
    int fd = -1;
    std::string name;
};

/// Takes the sockets systemd passed to this process (sd_listen_fds_with_names): fds from 3 on,
/// marked close-on-exec, with $LISTEN_FDS, $LISTEN_PID and $LISTEN_FDNAMES removed from the
/// environment so that child processes do not believe they were activated. Empty when the
/// process was not socket-activated ($LISTEN_PID names another process, or nothing is set); an
/// error message when the variables are malformed. Call once, early, before other fds are opened.
[[nodiscard]] Result<std::vector<ListenFd>> take_listen_fds();

/// A listening unix stream socket, either inherited from systemd or bound here. Owns the fd.
/// A socket it bound itself is unlinked on destruction (if the path still names it); an
/// inherited one never is (systemd.socket(5): the socket unit owns the node).
class UnixListener {
public:
    UnixListener() = default;
    UnixListener(UnixListener&& other) noexcept;
    UnixListener& operator=(UnixListener&& other) noexcept;
    UnixListener(const UnixListener&) = delete;
    UnixListener& operator=(const UnixListener&) = delete;
    ~UnixListener();

    [[nodiscard]] int fd() const noexcept { return fd_; }
    /// True when systemd passed it; false when bound here.
    [[nodiscard]] bool inherited() const noexcept { return inherited_; }
    /// The socket's path (for an inherited one: its bound address, when it has one).
    [[nodiscard]] const std::string& path() const noexcept { return path_; }
    /// Gives the fd away (e.g. to an Asio acceptor's assign()); the node is then no longer
    /// unlinked by this object.
    int release() noexcept;

private:
    friend Result<UnixListener> open_unix_listener(std::vector<ListenFd>&, std::string_view,
                                                   const std::filesystem::path&, mode_t);
    int fd_ = -1;
    bool inherited_ = false;
    std::string path_;
    dev_t device_ = 0;  ///< the node we bound, so the destructor never unlinks somebody else's
    ino_t inode_ = 0;
    void reset() noexcept;
};

/// The listening socket named `name`: taken out of `activated` when systemd passed it (it must
/// be a listening unix stream socket), else bound at `fallback_path` with permissions `mode`.
/// When binding: a socket node left behind by a dead process is removed, one that a live
/// process still accepts on is an error ("in use"), and anything that is not a socket is never
/// removed. Sets the umask briefly while binding, so call it before starting threads that create
/// files. Returns the listener or an error naming the path.
[[nodiscard]] Result<UnixListener> open_unix_listener(std::vector<ListenFd>& activated, std::string_view name,
                                                      const std::filesystem::path& fallback_path, mode_t mode = 0660);

}  // namespace r2d::daemon
