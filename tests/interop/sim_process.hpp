#pragma once
// Runs the real r2dsim program as a child process for the interoperability tests.

#include <sys/types.h>

#include <chrono>
#include <cstdint>
#include <string>
#include <thread>
#include <vector>

namespace r2d::interop {

/// What r2dsim announced on its `ready ...` line; a field is empty when it was not enabled.
struct SimEndpoints {
    std::string tcp_host;
    std::uint16_t tcp_port = 0;
    std::string pty_path;
    std::string control_path;
};

/// Parses `ready tcp=HOST:PORT pty=PATH control=PATH` (fields optional, any order).
/// Throws std::runtime_error on a malformed line.
SimEndpoints parse_ready_line(const std::string& line);

/// An r2dsim child process: spawned in the constructor, which waits for its ready line, and
/// terminated (SIGTERM, then SIGKILL) when the object goes out of scope.
class SimProcess {
public:
    /// Throws std::runtime_error if the program cannot be started, exits early, or does not print
    /// its ready line within `ready_timeout`.
    SimProcess(const std::string& exe_path, const std::vector<std::string>& args,
               std::chrono::milliseconds ready_timeout);
    ~SimProcess();
    SimProcess(const SimProcess&) = delete;
    SimProcess& operator=(const SimProcess&) = delete;

    const SimEndpoints& endpoints() const { return endpoints_; }
    pid_t pid() const { return pid_; }

    /// Stops the process (SIGTERM, then SIGKILL after `grace`) and returns a description of how it
    /// ended, e.g. "exit 0" or "signal 9". Idempotent.
    std::string stop(std::chrono::milliseconds grace);

private:
    void wait_for_ready_line(std::chrono::milliseconds ready_timeout);
    void forward_stdout();

    pid_t pid_ = -1;
    int stdout_fd_ = -1;
    std::string exit_description_;
    SimEndpoints endpoints_;
    std::string pending_stdout_;
    std::thread stdout_forwarder_;
};

}  // namespace r2d::interop
