// The systemd side of the daemon against sockets the test owns: sd_notify messages on a
// NOTIFY_SOCKET datagram socket, the watchdog interval from WATCHDOG_USEC/WATCHDOG_PID, socket
// activation through LISTEN_FDS/LISTEN_PID/LISTEN_FDNAMES with real fds at 3 and 4, and the
// fallback that binds the socket itself (mode, stale node, live node, non-socket node).
#include "daemon_test_util.hpp"
#include "r2d/daemon/notify.hpp"

#include <catch2/catch.hpp>

#include <poll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>

#include <cstring>

using namespace std::chrono_literals;
using r2d::daemon::ListenFd;
using r2d::daemon::Notifier;
using r2d::daemon::open_unix_listener;
using r2d::daemon::take_listen_fds;
using r2d::daemon::UnixListener;
using r2d::test::ScopedEnv;
using r2d::test::TempDir;
using r2d::test::bound_socket;
using r2d::test::NotifySocket;
using r2d::test::unix_address;

namespace {

bool can_connect(const std::string& path) {
    const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    const sockaddr_un a = unix_address(path);
    const bool ok = ::connect(fd, reinterpret_cast<const sockaddr*>(&a), sizeof a) == 0;
    ::close(fd);
    return ok;
}

/// Puts `fd` at `target` for the scope, saving and restoring whatever the process had there.
class FdSlot {
public:
    FdSlot(int target, int fd) : target_(target) {
        if (fd == target) {  // the socket already got that number (it was free)
            saved_ = -1;
            return;
        }
        saved_ = ::fcntl(target, F_DUPFD_CLOEXEC, 100);  // -1 when nothing was open there
        ::dup2(fd, target);
        ::close(fd);
    }
    ~FdSlot() {
        if (saved_ >= 0) {
            ::dup2(saved_, target_);
            ::close(saved_);
        } else {
            ::close(target_);  // harmless when the code under test already closed it
        }
    }
    FdSlot(const FdSlot&) = delete;
    FdSlot& operator=(const FdSlot&) = delete;

private:
    int target_;
    int saved_;
};

bool fd_is_open(int fd) { return ::fcntl(fd, F_GETFD) != -1; }

}  // namespace

TEST_CASE("Notifier without NOTIFY_SOCKET: every call is a no-op returning false", "[notify]") {
    ScopedEnv no_socket("NOTIFY_SOCKET", std::nullopt);
    ScopedEnv no_watchdog("WATCHDOG_USEC", std::nullopt);
    const Notifier n;
    CHECK_FALSE(n.enabled());
    CHECK_FALSE(n.ready());
    CHECK_FALSE(n.reloading());
    CHECK_FALSE(n.stopping());
    CHECK_FALSE(n.status("lidar: absent"));
    CHECK_FALSE(n.watchdog());
    CHECK(n.send("READY=1") == 0);
    CHECK_FALSE(n.watchdog_timeout());
    CHECK_FALSE(n.watchdog_ping_interval());
}

TEST_CASE("Notifier sends READY, STATUS, WATCHDOG, RELOADING and STOPPING to the test's NOTIFY_SOCKET", "[notify]") {
    TempDir dir;
    NotifySocket manager(dir / "notify.sock");
    REQUIRE(manager.ok());
    ScopedEnv socket("NOTIFY_SOCKET", manager.path());
    const Notifier n;
    REQUIRE(n.enabled());

    CHECK(n.ready());
    CHECK(manager.receive() == "READY=1");
    CHECK(n.status("lidar: streaming 40 Hz; ptu: absent"));
    CHECK(manager.receive() == "STATUS=lidar: streaming 40 Hz; ptu: absent");
    // A newline would smuggle in another assignment ("READY=1" here): it becomes a space.
    CHECK(n.status("two\nlines\rREADY=1"));
    CHECK(manager.receive() == "STATUS=two lines READY=1");
    CHECK(n.watchdog());
    CHECK(manager.receive() == "WATCHDOG=1");
    CHECK(n.reloading());
    const std::string reload = manager.receive();
    CHECK(reload.rfind("RELOADING=1\nMONOTONIC_USEC=", 0) == 0);
    CHECK(reload.size() > std::strlen("RELOADING=1\nMONOTONIC_USEC="));
    CHECK(n.ready());
    CHECK(manager.receive() == "READY=1");
    CHECK(n.stopping());
    CHECK(manager.receive() == "STOPPING=1");
    CHECK(manager.empty());
    // The environment stays, so later calls (and other threads) still reach the manager.
    CHECK(n.enabled());
}

TEST_CASE("Notifier: an abstract NOTIFY_SOCKET (@name) works too", "[notify]") {
    const std::string name = "r2d-notify-test-" + std::to_string(::getpid());
    const int fd = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    REQUIRE(fd >= 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::memcpy(a.sun_path + 1, name.data(), name.size());  // sun_path[0] == '\0': abstract
    REQUIRE(::bind(fd, reinterpret_cast<const sockaddr*>(&a),
                   static_cast<socklen_t>(offsetof(sockaddr_un, sun_path) + 1 + name.size())) == 0);
    ScopedEnv socket("NOTIFY_SOCKET", "@" + name);
    CHECK(Notifier{}.watchdog());
    char buf[64];
    const ssize_t n = ::recv(fd, buf, sizeof buf, MSG_DONTWAIT);
    ::close(fd);
    REQUIRE(n > 0);
    CHECK(std::string(buf, static_cast<std::size_t>(n)) == "WATCHDOG=1");
}

TEST_CASE("Notifier: a NOTIFY_SOCKET nobody listens on is a failure, not a crash", "[notify]") {
    TempDir dir;
    ScopedEnv socket("NOTIFY_SOCKET", (dir / "nobody-here.sock").string());
    const Notifier n;
    CHECK(n.enabled());
    CHECK_FALSE(n.ready());
    CHECK(n.send("READY=1") < 0);
}

TEST_CASE("Notifier: the watchdog interval comes from WATCHDOG_USEC for this PID, pinged at half", "[notify]") {
    const Notifier n;
    SECTION("for this process") {
        ScopedEnv usec("WATCHDOG_USEC", "10000000");
        ScopedEnv pid("WATCHDOG_PID", std::to_string(::getpid()));
        REQUIRE(n.watchdog_timeout());
        CHECK(*n.watchdog_timeout() == 10s);
        CHECK(*n.watchdog_ping_interval() == 5s);
    }
    SECTION("without WATCHDOG_PID it is meant for us") {
        ScopedEnv usec("WATCHDOG_USEC", "3000000");
        ScopedEnv pid("WATCHDOG_PID", std::nullopt);
        REQUIRE(n.watchdog_ping_interval());
        CHECK(*n.watchdog_ping_interval() == 1500ms);
    }
    SECTION("for another process") {
        ScopedEnv usec("WATCHDOG_USEC", "10000000");
        ScopedEnv pid("WATCHDOG_PID", std::to_string(::getpid() + 1));
        CHECK_FALSE(n.watchdog_timeout());
        CHECK_FALSE(n.watchdog_ping_interval());
    }
    SECTION("malformed or off") {
        ScopedEnv pid("WATCHDOG_PID", std::nullopt);
        for (const char* v : {"ten", "", "0", "-5"}) {
            ScopedEnv usec("WATCHDOG_USEC", std::string(v));
            INFO("WATCHDOG_USEC=" << v);
            CHECK_FALSE(n.watchdog_timeout());
        }
    }
}

TEST_CASE("socket activation: the fds at 3 and 4 are found by name and adopted", "[notify][activation]") {
    TempDir dir;
    const std::string control_path = (dir / "control.sock").string();
    const std::string stream_path = (dir / "stream.sock").string();
    const int control = bound_socket(control_path, SOCK_STREAM);
    const int stream = bound_socket(stream_path, SOCK_STREAM);
    REQUIRE(control >= 0);
    REQUIRE(stream >= 0);
    FdSlot slot3(3, control);
    FdSlot slot4(4, stream);
    ScopedEnv fds("LISTEN_FDS", "2");
    ScopedEnv pid("LISTEN_PID", std::to_string(::getpid()));
    ScopedEnv names("LISTEN_FDNAMES", "control:stream");

    auto taken = take_listen_fds();
    REQUIRE(taken);
    auto& activated = (*taken);
    REQUIRE(activated.size() == 2);
    CHECK(activated[0].fd == 3);
    CHECK(activated[0].name == "control");
    CHECK(activated[1].fd == 4);
    CHECK(activated[1].name == "stream");
    // Consumed: a child process must not think it was activated, and the fds do not leak into it.
    CHECK(std::getenv("LISTEN_FDS") == nullptr);
    CHECK(std::getenv("LISTEN_PID") == nullptr);
    CHECK(std::getenv("LISTEN_FDNAMES") == nullptr);
    CHECK((::fcntl(3, F_GETFD) & FD_CLOEXEC) != 0);

    {
        auto opened = open_unix_listener(activated, "control", dir / "fallback.sock");
        REQUIRE(opened);
        const UnixListener& l = (*opened);
        CHECK(l.inherited());
        CHECK(l.fd() == 3);
        CHECK(l.path() == control_path);
        CHECK(activated.size() == 1);  // taken out
        CHECK_FALSE(std::filesystem::exists(dir / "fallback.sock"));
        CHECK(can_connect(control_path));
    }
    // An inherited socket's node belongs to the socket unit: never unlinked by the daemon.
    CHECK(std::filesystem::exists(control_path));
    CHECK_FALSE(fd_is_open(3));
}

TEST_CASE("socket activation: LISTEN_PID of another process means not activated, and the fallback binds", "[notify][activation]") {
    TempDir dir;
    ScopedEnv fds("LISTEN_FDS", "1");
    ScopedEnv pid("LISTEN_PID", std::to_string(::getpid() + 1));
    ScopedEnv names("LISTEN_FDNAMES", "control");
    auto taken = take_listen_fds();
    REQUIRE(taken);
    auto& activated = (*taken);
    CHECK(activated.empty());

    auto opened = open_unix_listener(activated, "control", dir / "r2dlidard.sock");
    REQUIRE(opened);
    CHECK_FALSE((*opened).inherited());
}

TEST_CASE("socket activation: malformed LISTEN_FDS is an error message", "[notify][activation]") {
    ScopedEnv fds("LISTEN_FDS", "many");
    ScopedEnv pid("LISTEN_PID", std::to_string(::getpid()));
    auto taken = take_listen_fds();
    REQUIRE_FALSE(taken);
    CHECK_THAT(taken.error().message, Catch::Contains("LISTEN_FDS"));
}

TEST_CASE("socket activation: a passed fd of the wrong kind is refused", "[notify][activation]") {
    TempDir dir;
    const int dgram = bound_socket((dir / "dgram.sock").string(), SOCK_DGRAM);
    REQUIRE(dgram >= 0);
    FdSlot slot3(3, dgram);
    ScopedEnv fds("LISTEN_FDS", "1");
    ScopedEnv pid("LISTEN_PID", std::to_string(::getpid()));
    ScopedEnv names("LISTEN_FDNAMES", "control");
    auto taken = take_listen_fds();
    REQUIRE(taken);
    auto opened = open_unix_listener((*taken), "control", dir / "fallback.sock");
    REQUIRE_FALSE(opened);
    CHECK_THAT(opened.error().message, Catch::Contains("not a listening unix stream socket"));
    CHECK_FALSE(fd_is_open(3));  // closed, not leaked
}

TEST_CASE("the bind fallback: mode, accepting, and unlinking its own node on destruction", "[notify][bind]") {
    TempDir dir;
    const auto path = dir / "r2dlidard.sock";
    std::vector<ListenFd> none;
    {
        auto opened = open_unix_listener(none, "control", path, 0660);
        REQUIRE(opened);
        const UnixListener& l = (*opened);
        CHECK_FALSE(l.inherited());
        CHECK(l.path() == path.string());
        struct stat st {};
        REQUIRE(::stat(path.c_str(), &st) == 0);
        CHECK(S_ISSOCK(st.st_mode));
        CHECK((st.st_mode & 0777) == 0660);
        CHECK((::fcntl(l.fd(), F_GETFD) & FD_CLOEXEC) != 0);
        CHECK(can_connect(path.string()));
    }
    CHECK_FALSE(std::filesystem::exists(path));

    SECTION("a stricter mode") {
        auto opened = open_unix_listener(none, "control", path, 0600);
        REQUIRE(opened);
        struct stat st {};
        REQUIRE(::stat(path.c_str(), &st) == 0);
        CHECK((st.st_mode & 0777) == 0600);
    }
    SECTION("release() hands the fd over and leaves the node") {
        int fd = -1;
        {
            auto opened = open_unix_listener(none, "control", path);
            REQUIRE(opened);
            fd = (*opened).release();
        }
        CHECK(fd_is_open(fd));
        CHECK(std::filesystem::exists(path));
        ::close(fd);
    }
}

TEST_CASE("the bind fallback: a stale node is replaced, a live one is an error, a file is never removed", "[notify][bind]") {
    TempDir dir;
    const auto path = dir / "r2dlidard.sock";
    std::vector<ListenFd> none;

    SECTION("stale: left by a process that died") {
        const int old = bound_socket(path.string(), SOCK_STREAM);
        REQUIRE(old >= 0);
        ::close(old);  // the node stays, nobody accepts
        REQUIRE(std::filesystem::exists(path));
        auto opened = open_unix_listener(none, "control", path);
        REQUIRE(opened);
        CHECK(can_connect(path.string()));
    }
    SECTION("live: another instance listens") {
        const int live = bound_socket(path.string(), SOCK_STREAM);
        REQUIRE(live >= 0);
        auto opened = open_unix_listener(none, "control", path);
        REQUIRE_FALSE(opened);
        CHECK_THAT(opened.error().message, Catch::Contains("another process is listening"));
        CHECK_THAT(opened.error().message, Catch::Contains(path.string()));
        CHECK(can_connect(path.string()));  // untouched
        ::close(live);
    }
    SECTION("a regular file") {
        r2d::test::write_plain_file(path, "not a socket");
        auto opened = open_unix_listener(none, "control", path);
        REQUIRE_FALSE(opened);
        CHECK_THAT(opened.error().message, Catch::Contains("is not a socket; not removing it"));
        CHECK(r2d::test::read_file(path) == "not a socket");
    }
    SECTION("a path too long for sun_path") {
        const auto long_path = dir / std::string(120, 'x');
        auto opened = open_unix_listener(none, "control", long_path);
        REQUIRE_FALSE(opened);
        CHECK_THAT(opened.error().message, Catch::Contains("path too long"));
    }
    SECTION("a directory that does not exist") {
        auto opened = open_unix_listener(none, "control", dir / "missing" / "r2dlidard.sock");
        REQUIRE_FALSE(opened);
        CHECK_THAT(opened.error().message, Catch::Contains("bind: No such file or directory"));
    }
}

TEST_CASE("the bind fallback does not unlink a node that replaced its own", "[notify][bind]") {
    TempDir dir;
    const auto path = dir / "r2dlidard.sock";
    std::vector<ListenFd> none;
    auto opened = open_unix_listener(none, "control", path);
    REQUIRE(opened);
    // Someone removed ours and bound a new socket at the same path.
    std::filesystem::remove(path);
    const int other = bound_socket(path.string(), SOCK_STREAM);
    REQUIRE(other >= 0);
    opened = r2d::fail("destroyed");
    CHECK(std::filesystem::exists(path));
    CHECK(can_connect(path.string()));
    ::close(other);
}

TEST_CASE("service_directory: systemd's directory variables, or the fallback", "[notify]") {
    using r2d::daemon::service_directory;
    {
        ScopedEnv unset("STATE_DIRECTORY", std::nullopt);
        CHECK(service_directory("STATE_DIRECTORY", "/tmp/state") == "/tmp/state");
    }
    {
        ScopedEnv empty("STATE_DIRECTORY", "");
        CHECK(service_directory("STATE_DIRECTORY", "/tmp/state") == "/tmp/state");
    }
    {
        ScopedEnv one("STATE_DIRECTORY", "/var/lib/r2dlidard");
        CHECK(service_directory("STATE_DIRECTORY", "/tmp/state") == "/var/lib/r2dlidard");
    }
    {
        ScopedEnv several("RUNTIME_DIRECTORY", "/run/r2dlidard:/run/other");
        CHECK(service_directory("RUNTIME_DIRECTORY", "/tmp/run") == "/run/r2dlidard");
    }
}
