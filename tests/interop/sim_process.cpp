#include "sim_process.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <iostream>
#include <sstream>
#include <stdexcept>

extern char** environ;

namespace r2d::interop {
namespace {

std::string describe_wait_status(int status) {
    if (WIFEXITED(status)) return "exit " + std::to_string(WEXITSTATUS(status));
    if (WIFSIGNALED(status)) return "signal " + std::to_string(WTERMSIG(status));
    return "status " + std::to_string(status);
}

std::runtime_error sys_error(const std::string& what) {
    return std::runtime_error(what + ": " + std::strerror(errno));
}

}  // namespace

SimEndpoints parse_ready_line(const std::string& line) {
    std::istringstream words(line);
    std::string word;
    if (!(words >> word) || word != "ready") {
        throw std::runtime_error("r2dsim ready line does not start with 'ready': '" + line + "'");
    }
    SimEndpoints endpoints;
    while (words >> word) {
        const auto eq = word.find('=');
        if (eq == std::string::npos) {
            throw std::runtime_error("r2dsim ready line has a field without '=': '" + line + "'");
        }
        const std::string key = word.substr(0, eq);
        const std::string value = word.substr(eq + 1);
        if (key == "tcp") {
            const auto colon = value.rfind(':');
            if (colon == std::string::npos) {
                throw std::runtime_error("r2dsim ready line: tcp field is not HOST:PORT: '" + line +
                                         "'");
            }
            endpoints.tcp_host = value.substr(0, colon);
            const int port = std::stoi(value.substr(colon + 1));
            if (port <= 0 || port > 65535) {
                throw std::runtime_error("r2dsim ready line: bad TCP port: '" + line + "'");
            }
            endpoints.tcp_port = static_cast<std::uint16_t>(port);
        } else if (key == "pty") {
            endpoints.pty_path = value;
        } else if (key == "control") {
            endpoints.control_path = value;
        }
        // Unknown fields are tolerated so that the contract can grow.
    }
    return endpoints;
}

SimProcess::SimProcess(const std::string& exe_path, const std::vector<std::string>& args,
                       std::chrono::milliseconds ready_timeout) {
    int pipe_fds[2];
    if (pipe2(pipe_fds, O_CLOEXEC) != 0) throw sys_error("pipe2");

    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, pipe_fds[1], STDOUT_FILENO);

    std::vector<std::string> argv_storage;
    argv_storage.push_back(exe_path);
    argv_storage.insert(argv_storage.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (auto& arg : argv_storage) argv.push_back(arg.data());
    argv.push_back(nullptr);

    const int spawn_result =
        posix_spawn(&pid_, exe_path.c_str(), &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    close(pipe_fds[1]);
    if (spawn_result != 0) {
        close(pipe_fds[0]);
        pid_ = -1;
        throw std::runtime_error("cannot spawn " + exe_path + ": " + std::strerror(spawn_result));
    }
    stdout_fd_ = pipe_fds[0];

    std::string command_line;
    for (const auto& arg : argv_storage) command_line += arg + ' ';
    std::cerr << "[interop] started r2dsim pid " << pid_ << ": " << command_line << '\n';

    try {
        wait_for_ready_line(ready_timeout);
    } catch (...) {
        stop(std::chrono::milliseconds(2000));
        close(stdout_fd_);
        stdout_fd_ = -1;
        throw;
    }
    std::cerr << "[interop] r2dsim ready: tcp=" << endpoints_.tcp_host << ':' << endpoints_.tcp_port
              << " pty=" << endpoints_.pty_path << " control=" << endpoints_.control_path << '\n';
    // Keep draining stdout so that the child can never block on a full pipe.
    stdout_forwarder_ = std::thread([this] { forward_stdout(); });
}

void SimProcess::wait_for_ready_line(std::chrono::milliseconds ready_timeout) {
    const auto deadline = std::chrono::steady_clock::now() + ready_timeout;
    std::string early_output;
    for (;;) {
        const auto newline = pending_stdout_.find('\n');
        if (newline != std::string::npos) {
            std::string line = pending_stdout_.substr(0, newline);
            pending_stdout_.erase(0, newline + 1);
            if (line.rfind("ready", 0) == 0) {
                endpoints_ = parse_ready_line(line);
                return;
            }
            early_output += line + '\n';
            continue;
        }
        const auto remaining = std::chrono::duration_cast<std::chrono::milliseconds>(
            deadline - std::chrono::steady_clock::now());
        if (remaining.count() <= 0) {
            const std::string how = stop(std::chrono::milliseconds(2000));
            throw std::runtime_error("r2dsim printed no ready line within " +
                                     std::to_string(ready_timeout.count()) + " ms (then: " + how +
                                     "); stdout so far: '" + early_output + pending_stdout_ + "'");
        }
        pollfd pfd{stdout_fd_, POLLIN, 0};
        const int polled = poll(&pfd, 1, static_cast<int>(remaining.count()));
        if (polled < 0 && errno != EINTR) throw sys_error("poll on r2dsim stdout");
        if (polled <= 0) continue;
        char chunk[4096];
        const ssize_t got = read(stdout_fd_, chunk, sizeof chunk);
        if (got < 0 && errno == EINTR) continue;
        if (got <= 0) {
            const std::string how = stop(std::chrono::milliseconds(2000));
            throw std::runtime_error("r2dsim closed its stdout before printing a ready line (" +
                                     how + "); stdout: '" + early_output + pending_stdout_ + "'");
        }
        pending_stdout_.append(chunk, static_cast<std::size_t>(got));
    }
}

void SimProcess::forward_stdout() {
    std::string text = std::move(pending_stdout_);
    char chunk[4096];
    for (;;) {
        std::size_t newline;
        while ((newline = text.find('\n')) != std::string::npos) {
            std::cerr << "[r2dsim stdout] " << text.substr(0, newline) << '\n';
            text.erase(0, newline + 1);
        }
        const ssize_t got = read(stdout_fd_, chunk, sizeof chunk);
        if (got < 0 && errno == EINTR) continue;
        if (got <= 0) break;
        text.append(chunk, static_cast<std::size_t>(got));
    }
    if (!text.empty()) std::cerr << "[r2dsim stdout] " << text << '\n';
}

std::string SimProcess::stop(std::chrono::milliseconds grace) {
    if (pid_ <= 0) return exit_description_;
    int status = 0;
    pid_t reaped = waitpid(pid_, &status, WNOHANG);
    if (reaped == 0) {
        kill(pid_, SIGTERM);
        const auto deadline = std::chrono::steady_clock::now() + grace;
        while ((reaped = waitpid(pid_, &status, WNOHANG)) == 0 &&
               std::chrono::steady_clock::now() < deadline) {
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        if (reaped == 0) {
            kill(pid_, SIGKILL);
            reaped = waitpid(pid_, &status, 0);
            exit_description_ = "did not stop on SIGTERM within " + std::to_string(grace.count()) +
                                " ms, killed: " + describe_wait_status(status);
        } else {
            exit_description_ = describe_wait_status(status);
        }
    } else if (reaped == pid_) {
        exit_description_ = "had already ended: " + describe_wait_status(status);
    } else {
        exit_description_ = std::string("waitpid failed: ") + std::strerror(errno);
    }
    std::cerr << "[interop] r2dsim pid " << pid_ << " stopped: " << exit_description_ << '\n';
    pid_ = -1;
    return exit_description_;
}

SimProcess::~SimProcess() {
    stop(std::chrono::milliseconds(5000));
    if (stdout_forwarder_.joinable()) stdout_forwarder_.join();
    if (stdout_fd_ >= 0) close(stdout_fd_);
}

}  // namespace r2d::interop
