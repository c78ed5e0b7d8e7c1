#include "r2d/sim/control_client.hpp"

#include "r2d/sim/control.hpp"

#include <cerrno>
#include <chrono>
#include <cstring>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

namespace r2d::sim {

namespace {

struct SocketFd {
    int fd = -1;
    ~SocketFd() {
        if (fd >= 0) ::close(fd);
    }
};

/// A reply longer than this is not a control reply (stats is a few hundred bytes).
constexpr std::size_t kMaxReplyBytes = 1 << 20;

}  // namespace

ControlExit send_control_request(const std::string& socket_path, std::string_view request, std::ostream& out,
                                 std::ostream& err, int timeout_ms) {
    try {
        const auto fail = [&](const std::string& what, ControlExit code = ControlExit::failed) {
            err << "r2dsim ctl: " << what << '\n';
            return code;
        };
        if (request.find_first_of("\r\n") != std::string_view::npos)
            return fail("the request must be one line (no CR or LF inside)", ControlExit::usage);
        if (request.find_first_not_of(" \t") == std::string_view::npos)
            return fail("empty request (try 'stats')", ControlExit::usage);
        if (request.size() > kMaxControlLineBytes)
            return fail("request longer than " + std::to_string(kMaxControlLineBytes) + " bytes", ControlExit::usage);

        sockaddr_un addr{};
        addr.sun_family = AF_UNIX;
        if (socket_path.empty() || socket_path.size() >= sizeof addr.sun_path)
            return fail("control socket path '" + socket_path + "' is empty or too long", ControlExit::usage);
        socket_path.copy(addr.sun_path, sizeof addr.sun_path - 1);

        SocketFd s;
        s.fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
        if (s.fd < 0) return fail(std::string("socket: ") + std::strerror(errno));
        if (::connect(s.fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) != 0)
            return fail("cannot connect to " + socket_path + ": " + std::strerror(errno) + " (is r2dsim running with --control?)");

        std::string line(request);
        line += '\n';
        for (std::size_t sent = 0; sent < line.size();) {
            const ssize_t n = ::send(s.fd, line.data() + sent, line.size() - sent, MSG_NOSIGNAL);
            if (n < 0 && errno == EINTR) continue;
            if (n <= 0) return fail("cannot send to " + socket_path + ": " + std::strerror(errno));
            sent += static_cast<std::size_t>(n);
        }

        const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
        std::string reply;
        char buf[4096];
        for (;;) {
            const std::size_t lf = reply.find('\n');
            if (lf != std::string::npos) {
                reply.resize(lf);
                break;
            }
            if (reply.size() > kMaxReplyBytes) return fail("reply longer than 1 MB without an end of line");
            const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
            if (left.count() <= 0) return fail("no reply from " + socket_path + " within " + std::to_string(timeout_ms) + " ms");
            pollfd p{s.fd, POLLIN, 0};
            const int r = ::poll(&p, 1, static_cast<int>(left.count()));
            if (r < 0 && errno == EINTR) continue;
            if (r < 0) return fail(std::string("poll: ") + std::strerror(errno));
            if (r == 0) continue;
            const ssize_t n = ::read(s.fd, buf, sizeof buf);
            if (n < 0 && errno == EINTR) continue;
            if (n < 0) return fail("cannot read from " + socket_path + ": " + std::strerror(errno));
            if (n == 0) return fail("connection to " + socket_path + " closed before a reply");
            reply.append(buf, static_cast<std::size_t>(n));
        }
        if (!reply.empty() && reply.back() == '\r') reply.pop_back();
        out << reply << '\n';
        out.flush();
        if (reply == "ok" || reply.rfind("ok ", 0) == 0) return ControlExit::ok;
        if (reply.rfind("error:", 0) != 0) err << "r2dsim ctl: unexpected reply (neither ok nor error:)\n";
        return ControlExit::failed;
    } catch (const std::exception& e) {
        err << "r2dsim ctl: " << e.what() << '\n';
        return ControlExit::failed;
    }
}

}  // namespace r2d::sim
