#include "support/sim_process.hpp"

#include "support/control.hpp"

#include "r2d/common/text.hpp"

#include <poll.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <sstream>
#include <stdexcept>

namespace r2d::test_support {

std::string ReadyLine::field(const std::string& key) const {
    const auto it = fields.find(key);
    return it == fields.end() ? std::string() : it->second;
}

std::uint16_t ReadyLine::port(const std::string& key) const {
    const std::string value = field(key);
    const auto colon = value.rfind(':');
    if (colon == std::string::npos || colon + 1 >= value.size()) return 0;
    return static_cast<std::uint16_t>(std::stoi(value.substr(colon + 1)));
}

ReadyLine parse_ready_line(const std::string& line) {
    std::istringstream words(line);
    std::string word;
    if (!(words >> word) || word != "ready") {
        throw std::runtime_error("r2dsim ready line does not start with 'ready': '" + line + "'");
    }
    ReadyLine ready;
    ready.text = line;
    while (words >> word) {
        const auto eq = word.find('=');
        if (eq == std::string::npos || eq == 0) {
            throw std::runtime_error("r2dsim ready line has a field that is not KEY=VALUE: '" + line + "'");
        }
        const std::string key = word.substr(0, eq);
        const std::string value = word.substr(eq + 1);
        ready.fields[key] = value;
        if (key == "tcp") {
            const auto endpoint = text::parse_host_port(value);
            if (!endpoint) {
                throw std::runtime_error("r2dsim ready line: tcp field is not HOST:PORT (port 1..65535): '" + line +
                                         "': " + endpoint.error().message);
            }
            ready.tcp_host = endpoint->host;
            ready.tcp_port = endpoint->port;
        } else if (key == "pty") {
            ready.pty_path = value;
        } else if (key == "control") {
            ready.control_path = value;
        }
    }
    return ready;
}

namespace {

/// For r2dsim, `args` with `--realtime 10` in front unless they set it (in front, because a
/// subcommand's words come last). Other programs (the tests of SimProcess itself) get theirs as given.
std::vector<std::string> with_realtime_priority(const std::string& exe_path, const std::vector<std::string>& args) {
    if (std::filesystem::path(exe_path).filename() != "r2dsim") return args;
    for (const std::string& a : args)
        if (a == "--realtime" || a.rfind("--realtime=", 0) == 0) return args;
    std::vector<std::string> out{"--realtime", "10"};
    out.insert(out.end(), args.begin(), args.end());
    return out;
}

}  // namespace

SimProcess::SimProcess(const std::string& exe_path, const std::vector<std::string>& args,
                       std::chrono::milliseconds ready_timeout)
    : child_(exe_path, with_realtime_priority(exe_path, args), Capture::stdout_only) {
    std::cerr << "[sim_process] started pid " << child_.pid() << ": " << child_.command_line() << '\n';
    try {
        wait_for_ready_line(ready_timeout);
    } catch (...) {
        stop(std::chrono::milliseconds(2000));
        throw;
    }
    std::cerr << "[sim_process] " << ready_.text << '\n';
    // Keep draining stdout so that the child can never block on a full pipe.
    stdout_forwarder_ = std::thread([this] { forward_stdout(); });
}

SimProcess::~SimProcess() {
    stop(std::chrono::milliseconds(5000));
    // The child has ended, so its end of the pipe is closed and the forwarder sees EOF.
    if (stdout_forwarder_.joinable()) stdout_forwarder_.join();
}

void SimProcess::wait_for_ready_line(std::chrono::milliseconds ready_timeout) {
    const auto deadline = std::chrono::steady_clock::now() + ready_timeout;
    for (;;) {
        const auto newline = pending_stdout_.find('\n');
        if (newline != std::string::npos) {
            std::string line = pending_stdout_.substr(0, newline);
            pending_stdout_.erase(0, newline + 1);
            if (line.rfind("ready", 0) == 0) {
                ready_ = parse_ready_line(line);
                return;
            }
            stdout_before_ready_ += line + '\n';
            continue;
        }
        const auto remaining =
            std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
        if (remaining.count() <= 0) {
            const std::string how = stop(std::chrono::milliseconds(2000)).description;
            throw std::runtime_error("r2dsim printed no ready line within " + std::to_string(ready_timeout.count()) +
                                     " ms (then: " + how + "); stdout so far: '" + stdout_before_ready_ +
                                     pending_stdout_ + "'");
        }
        pollfd pfd{child_.stdout_fd(), POLLIN, 0};
        const int polled = ::poll(&pfd, 1, static_cast<int>(remaining.count()));
        if (polled < 0 && errno != EINTR)
            throw std::runtime_error(std::string("poll on r2dsim stdout: ") + std::strerror(errno));
        if (polled <= 0) continue;
        char chunk[4096];
        const ssize_t got = ::read(child_.stdout_fd(), chunk, sizeof chunk);
        if (got < 0 && errno == EINTR) continue;
        if (got <= 0) {
            const std::string how = stop(std::chrono::milliseconds(2000)).description;
            throw std::runtime_error("r2dsim closed its stdout before printing a ready line (" + how +
                                     "); stdout: '" + stdout_before_ready_ + pending_stdout_ + "'");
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
        const ssize_t got = ::read(child_.stdout_fd(), chunk, sizeof chunk);
        if (got < 0 && errno == EINTR) continue;
        if (got <= 0) break;
        text.append(chunk, static_cast<std::size_t>(got));
    }
    if (!text.empty()) std::cerr << "[r2dsim stdout] " << text << '\n';
}

StopResult SimProcess::stop(std::chrono::milliseconds grace) {
    const bool first = !stopped_;
    stopped_ = true;
    const StopResult result = child_.stop(grace);
    if (first) std::cerr << "[sim_process] pid " << child_.pid() << " stopped: " << result.description << '\n';
    return result;
}

std::string SimProcess::control(std::string_view request) const {
    if (ready_.control_path.empty()) throw std::runtime_error("r2dsim was started without --control");
    return control_request(ready_.control_path, request);
}

nlohmann::json SimProcess::stats() const {
    if (ready_.control_path.empty()) throw std::runtime_error("r2dsim was started without --control");
    return control_stats(ready_.control_path);
}

}  // namespace r2d::test_support
