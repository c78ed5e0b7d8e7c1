// Plain POSIX clients for the end-to-end tests (deliberately not the project's driver).
#pragma once

#include "support/control.hpp"

#include <catch2/catch.hpp>

#include <arpa/inet.h>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <string>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <termios.h>
#include <thread>
#include <unistd.h>

namespace r2d::sim::test {

/// A fresh directory under /tmp, removed (with its files) at scope exit.
struct TempDir {
    TempDir() {
        char tmpl[] = "/tmp/r2dsim-test-XXXXXX";
        const char* p = ::mkdtemp(tmpl);
        REQUIRE(p != nullptr);
        path = p;
    }
    ~TempDir() {
        const std::string cmd = "rm -rf '" + path + "'";
        [[maybe_unused]] const int rc = std::system(cmd.c_str());
    }
    std::string file(const std::string& name) const { return path + "/" + name; }
    std::string path;
};

struct Fd {
    explicit Fd(int f = -1) : fd(f) {}
    ~Fd() { reset(); }
    Fd(const Fd&) = delete;
    Fd& operator=(const Fd&) = delete;
    void reset(int f = -1) {
        if (fd >= 0) ::close(fd);
        fd = f;
    }
    int fd;
};

inline int tcp_connect(std::uint16_t port) {
    const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(port);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
        ::close(fd);
        return -1;
    }
    return fd;
}

inline int unix_connect(const std::string& path) {
    const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    path.copy(a.sun_path, sizeof a.sun_path - 1);
    if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
        ::close(fd);
        return -1;
    }
    return fd;
}

inline int open_tty(const std::string& path) {
    const int fd = ::open(path.c_str(), O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (fd < 0) return -1;
    termios t{};
    ::tcgetattr(fd, &t);
    ::cfmakeraw(&t);
    ::tcsetattr(fd, TCSANOW, &t);
    return fd;
}

inline void write_all(int fd, std::string_view s) {
    while (!s.empty()) {
        const ssize_t n = ::write(fd, s.data(), s.size());
        REQUIRE(n > 0);
        s.remove_prefix(static_cast<std::size_t>(n));
    }
}

/// Result of one read() after waiting up to `timeout_ms` for input: the bytes, "" on EOF/EIO
/// (eof = true), or nullopt-like timeout (timed_out = true).
struct ReadResult {
    std::string bytes;
    bool eof = false;
    bool timed_out = false;
};
inline ReadResult read_once(int fd, int timeout_ms, std::size_t max = 65536) {
    pollfd p{fd, POLLIN, 0};
    ReadResult r;
    if (::poll(&p, 1, timeout_ms) <= 0) {
        r.timed_out = true;
        return r;
    }
    std::string buf(max, '\0');
    const ssize_t n = ::read(fd, buf.data(), buf.size());
    if (n <= 0) {
        r.eof = true;
        return r;
    }
    buf.resize(static_cast<std::size_t>(n));
    r.bytes = std::move(buf);
    return r;
}

/// Reads until `needle` has arrived (returns everything read), EOF, or the timeout.
inline std::string read_until(int fd, std::string_view needle, int timeout_ms = 5000) {
    std::string all;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    while (all.find(needle) == std::string::npos) {
        const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now()).count();
        if (left <= 0) break;
        const ReadResult r = read_once(fd, static_cast<int>(left));
        if (r.eof || r.timed_out) break;
        all += r.bytes;
    }
    return all;
}

/// Sends one control request through the simulator's own client and returns its reply line
/// (without LF); throws when there is no reply.
inline std::string control(const std::string& socket_path, const std::string& line) {
    return r2d::test_support::control_request(socket_path, line);
}

inline bool exists(const std::string& path) {
    struct stat st{};
    return ::lstat(path.c_str(), &st) == 0;
}

/// Polls `cond` every 10 ms for up to `timeout_ms`.
template <class F>
bool eventually(F cond, int timeout_ms = 5000) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    while (std::chrono::steady_clock::now() < deadline) {
        if (cond()) return true;
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return cond();
}

}  // namespace r2d::sim::test
