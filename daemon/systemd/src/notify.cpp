#include "r2d/daemon/notify.hpp"

#include <systemd/sd-daemon.h>

#include <fcntl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstddef>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <utility>

namespace r2d::daemon {

// ---- Notifier ------------------------------------------------------------------------------

bool Notifier::enabled() const {
    const char* s = std::getenv("NOTIFY_SOCKET");
    return s != nullptr && *s != '\0';
}

int Notifier::send(std::string_view assignments) const {
    // sd_notify needs a NUL-terminated string; unset_environment = 0 so every later call (and
    // every thread) still finds NOTIFY_SOCKET.
    const std::string s(assignments);
    return sd_notify(0, s.c_str());
}

bool Notifier::ready() const { return send("READY=1") > 0; }

bool Notifier::reloading() const {
    timespec ts{};
    ::clock_gettime(CLOCK_MONOTONIC, &ts);
    const long long usec = static_cast<long long>(ts.tv_sec) * 1000000LL + ts.tv_nsec / 1000;
    return send("RELOADING=1\nMONOTONIC_USEC=" + std::to_string(usec)) > 0;
}

bool Notifier::stopping() const { return send("STOPPING=1") > 0; }

bool Notifier::status(std::string_view line) const {
    // A newline would end the STATUS= assignment and start a bogus one.
    std::string s = "STATUS=";
    s.reserve(s.size() + line.size());
    for (char c : line) s.push_back(c == '\n' || c == '\r' ? ' ' : c);
    return send(s) > 0;
}

bool Notifier::watchdog() const { return send("WATCHDOG=1") > 0; }

std::optional<std::chrono::microseconds> Notifier::watchdog_timeout() const {
    uint64_t usec = 0;
    // > 0: enabled for this process; 0: off or for another PID; < 0: malformed variables.
    if (sd_watchdog_enabled(0, &usec) <= 0 || usec == 0) return std::nullopt;
    return std::chrono::microseconds(static_cast<std::chrono::microseconds::rep>(usec));
}

std::optional<std::chrono::microseconds> Notifier::watchdog_ping_interval() const {
    auto t = watchdog_timeout();
    if (!t) return std::nullopt;
    return *t / 2;
}

std::filesystem::path service_directory(const char* variable, const std::filesystem::path& fallback) {
    const char* value = std::getenv(variable);
    if (value == nullptr || *value == '\0') return fallback;
    const std::string_view v(value);
    const std::string_view first = v.substr(0, v.find(':'));
    return first.empty() ? fallback : std::filesystem::path(first);
}

// ---- socket activation ---------------------------------------------------------------------

Result<std::vector<ListenFd>> take_listen_fds() {
    char** names = nullptr;
    // unset_environment = 1: the variables describe this process only.
    const int n = sd_listen_fds_with_names(1, &names);
    if (n < 0) return r2d::fail(std::string("socket activation: LISTEN_FDS/LISTEN_PID/LISTEN_FDNAMES are malformed: ") + std::strerror(-n));
    std::vector<ListenFd> fds;
    fds.reserve(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i) {
        ListenFd f;
        f.fd = SD_LISTEN_FDS_START + i;
        f.name = (names && names[i]) ? names[i] : "unknown";
        fds.push_back(std::move(f));
    }
    if (names) {
        for (int i = 0; i < n; ++i) std::free(names[i]);
        std::free(static_cast<void*>(names));
    }
    return fds;
}

UnixListener::UnixListener(UnixListener&& o) noexcept
    : fd_(std::exchange(o.fd_, -1)),
      inherited_(o.inherited_),
      path_(std::move(o.path_)),
      device_(o.device_),
      inode_(o.inode_) {
    o.path_.clear();
}

UnixListener& UnixListener::operator=(UnixListener&& o) noexcept {
    if (this != &o) {
        reset();
        fd_ = std::exchange(o.fd_, -1);
        inherited_ = o.inherited_;
        path_ = std::move(o.path_);
        o.path_.clear();
        device_ = o.device_;
        inode_ = o.inode_;
    }
    return *this;
}

UnixListener::~UnixListener() { reset(); }

int UnixListener::release() noexcept {
    // With fd_ at -1 the destructor neither closes nor unlinks: the new owner decides both.
    return std::exchange(fd_, -1);
}

void UnixListener::reset() noexcept {
    if (fd_ < 0) return;
    if (!inherited_ && !path_.empty()) {
        // Only our own node: a second instance may have replaced it meanwhile.
        struct stat st {};
        if (::stat(path_.c_str(), &st) == 0 && st.st_dev == device_ && st.st_ino == inode_) ::unlink(path_.c_str());
    }
    ::close(fd_);
    fd_ = -1;
}

namespace {

std::string errno_text(int err) { return std::strerror(err); }

/// The address an inherited socket is bound to ("" when abstract or unnamed).
std::string bound_path(int fd) {
    sockaddr_un addr{};
    socklen_t len = sizeof(addr);
    if (::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0 || addr.sun_family != AF_UNIX) return {};
    if (len <= offsetof(sockaddr_un, sun_path) || addr.sun_path[0] == '\0') return {};
    return std::string(addr.sun_path, ::strnlen(addr.sun_path, len - offsetof(sockaddr_un, sun_path)));
}

}  // namespace

Result<UnixListener> open_unix_listener(std::vector<ListenFd>& activated, std::string_view name,
                                        const std::filesystem::path& fallback_path, mode_t mode) {
    for (auto it = activated.begin(); it != activated.end(); ++it) {
        if (it->name != name) continue;
        const int fd = it->fd;
        activated.erase(it);
        UnixListener l;
        l.fd_ = fd;
        l.inherited_ = true;
        if (sd_is_socket_unix(fd, SOCK_STREAM, 1, nullptr, 0) <= 0) {
            // l closes it: an fd we cannot use should not linger.
            return r2d::fail("socket activation: the fd named \"" + std::string(name) + "\" (fd " + std::to_string(fd) +
                   ") is not a listening unix stream socket (check ListenStream= in the .socket unit)");
        }
        l.path_ = bound_path(fd);
        return l;
    }

    const std::string path = fallback_path.string();
    const std::string where = "control socket " + path + ": ";
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    if (path.empty()) return r2d::fail("control socket: no path to bind");
    if (path.size() >= sizeof(addr.sun_path))
        return r2d::fail(where + "path too long for a unix socket (at most " + std::to_string(sizeof(addr.sun_path) - 1) + " bytes)");
    std::memcpy(addr.sun_path, path.data(), path.size());
    const auto* sa = reinterpret_cast<const sockaddr*>(&addr);
    const socklen_t sa_len = static_cast<socklen_t>(offsetof(sockaddr_un, sun_path) + path.size() + 1);

    struct stat st {};
    if (::lstat(path.c_str(), &st) == 0) {
        if (!S_ISSOCK(st.st_mode)) return r2d::fail(where + "exists and is not a socket; not removing it");
        // A node left by a process that died refuses connections; a live listener accepts (or
        // has a full backlog: EAGAIN on a non-blocking connect, which must not block us).
        const int probe = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
        if (probe < 0) return r2d::fail(where + "socket: " + errno_text(errno));
        const int r = ::connect(probe, sa, sa_len);
        const int err = errno;
        ::close(probe);
        if (r == 0 || err == EAGAIN || err == EINPROGRESS)
            return r2d::fail(where + "another process is listening on it (is r2dlidard already running?)");
        if (err != ECONNREFUSED) return r2d::fail(where + "exists and cannot be probed: " + errno_text(err));
        if (::unlink(path.c_str()) != 0 && errno != ENOENT) return r2d::fail(where + "cannot remove the stale socket: " + errno_text(errno));
    } else if (errno != ENOENT) {
        return r2d::fail(where + "stat: " + errno_text(errno));
    }

    UnixListener l;
    l.fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (l.fd_ < 0) return r2d::fail(where + "socket: " + errno_text(errno));
    // bind() creates the node as 0777 & ~umask: with this umask it never exists with wider
    // permissions than `mode`, not even for an instant.
    const mode_t old_umask = ::umask(static_cast<mode_t>(~mode & 0777));
    const int b = ::bind(l.fd_, sa, sa_len);
    const int bind_errno = errno;
    ::umask(old_umask);
    if (b != 0) return r2d::fail(where + "bind: " + errno_text(bind_errno));
    l.path_ = path;
    if (::stat(path.c_str(), &st) != 0) return r2d::fail(where + "stat after bind: " + errno_text(errno));
    l.device_ = st.st_dev;
    l.inode_ = st.st_ino;
    if (::chmod(path.c_str(), mode) != 0) return r2d::fail(where + "chmod: " + errno_text(errno));
    if (::listen(l.fd_, 16) != 0) return r2d::fail(where + "listen: " + errno_text(errno));
    return l;
}

}  // namespace r2d::daemon
