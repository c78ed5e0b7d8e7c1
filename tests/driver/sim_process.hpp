// Runs the real simulator program (r2dsim) for end-to-end tests: spawn, wait for its ready line,
// talk to its control socket, stop it at the end (RAII).
#pragma once

#include <nlohmann/json.hpp>

#include <chrono>
#include <cerrno>
#include <csignal>
#include <cstring>
#include <fcntl.h>
#include <map>
#include <poll.h>
#include <spawn.h>
#include <stdexcept>
#include <string>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <thread>
#include <unistd.h>
#include <vector>

extern char** environ;

namespace r2d::test {

/// A running r2dsim. The constructor throws with the simulator's own words when it fails to
/// start; the destructor sends SIGTERM, then SIGKILL after 5 s.
class SimProcess {
public:
    explicit SimProcess(const std::vector<std::string>& args, std::chrono::seconds ready_timeout = std::chrono::seconds(15)) {
        int out[2];
        if (::pipe2(out, O_CLOEXEC) != 0) throw std::runtime_error("pipe2 failed");
        posix_spawn_file_actions_t fa;
        posix_spawn_file_actions_init(&fa);
        posix_spawn_file_actions_adddup2(&fa, out[1], STDOUT_FILENO);
        std::vector<std::string> full{R2DSIM_PATH};
        full.insert(full.end(), args.begin(), args.end());
        std::vector<char*> argv;
        for (auto& a : full) argv.push_back(a.data());
        argv.push_back(nullptr);
        const int rc = ::posix_spawn(&pid_, R2DSIM_PATH, &fa, nullptr, argv.data(), environ);
        posix_spawn_file_actions_destroy(&fa);
        ::close(out[1]);
        if (rc != 0) {
            ::close(out[0]);
            throw std::runtime_error(std::string("cannot spawn " R2DSIM_PATH ": ") + std::strerror(rc));
        }
        out_fd_ = out[0];
        // Wait for "ready ...\n" on stdout.
        const auto end = std::chrono::steady_clock::now() + ready_timeout;
        std::string buf;
        while (buf.find('\n') == std::string::npos) {
            const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now());
            if (left.count() <= 0) break;
            pollfd p{out_fd_, POLLIN, 0};
            if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) break;
            char c[256];
            const ssize_t n = ::read(out_fd_, c, sizeof c);
            if (n <= 0) break;
            buf.append(c, static_cast<std::size_t>(n));
        }
        const auto nl = buf.find('\n');
        if (nl == std::string::npos || buf.rfind("ready ", 0) != 0) {
            stop();
            throw std::runtime_error("r2dsim did not print its ready line (got \"" + buf + "\")");
        }
        ready_line_ = buf.substr(0, nl);
        // "ready tcp=127.0.0.1:PORT pty=/path control=/path"
        std::size_t pos = 6;
        while (pos < ready_line_.size()) {
            auto sp = ready_line_.find(' ', pos);
            if (sp == std::string::npos) sp = ready_line_.size();
            const std::string field = ready_line_.substr(pos, sp - pos);
            const auto eq = field.find('=');
            if (eq != std::string::npos) fields_[field.substr(0, eq)] = field.substr(eq + 1);
            pos = sp + 1;
        }
    }
    ~SimProcess() { stop(); }
    SimProcess(const SimProcess&) = delete;
    SimProcess& operator=(const SimProcess&) = delete;

    [[nodiscard]] const std::string& ready_line() const { return ready_line_; }
    [[nodiscard]] std::string field(const std::string& k) const {
        const auto it = fields_.find(k);
        return it == fields_.end() ? std::string() : it->second;
    }
    [[nodiscard]] std::string tcp_port() const {
        const std::string t = field("tcp");
        return t.substr(t.rfind(':') + 1);
    }
    [[nodiscard]] bool running() const {
        if (pid_ <= 0) return false;
        int st = 0;
        return ::waitpid(pid_, &st, WNOHANG) == 0;
    }

    /// One control request; returns the reply line (without LF). Throws on socket failure.
    std::string control(const std::string& request) const {
        const std::string path = field("control");
        const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
        if (fd < 0) throw std::runtime_error("socket failed");
        sockaddr_un addr{};
        addr.sun_family = AF_UNIX;
        std::strncpy(addr.sun_path, path.c_str(), sizeof addr.sun_path - 1);
        timeval tv{5, 0};
        ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
        if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
            ::close(fd);
            throw std::runtime_error("cannot connect to the control socket " + path);
        }
        const std::string line = request + "\n";
        if (::write(fd, line.data(), line.size()) != static_cast<ssize_t>(line.size())) {
            ::close(fd);
            throw std::runtime_error("control write failed");
        }
        std::string reply;
        char c;
        while (::read(fd, &c, 1) == 1 && c != '\n') reply.push_back(c);
        ::close(fd);
        return reply;
    }
    /// `stats` as JSON.
    nlohmann::json stats() const {
        const std::string r = control("stats");
        if (r.rfind("ok ", 0) != 0) throw std::runtime_error("stats failed: " + r);
        return nlohmann::json::parse(r.substr(3));
    }

    void stop() {
        if (out_fd_ >= 0) ::close(out_fd_);
        out_fd_ = -1;
        if (pid_ <= 0) return;
        ::kill(pid_, SIGTERM);
        int st = 0;
        for (int i = 0; i < 500; ++i) {
            if (::waitpid(pid_, &st, WNOHANG) == pid_) {
                pid_ = -1;
                return;
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
        }
        ::kill(pid_, SIGKILL);
        ::waitpid(pid_, &st, 0);
        pid_ = -1;
    }

private:
    pid_t pid_ = -1;
    int out_fd_ = -1;
    std::string ready_line_;
    std::map<std::string, std::string> fields_;
};

}  // namespace r2d::test
