// The real r2dsim program as a child process: spawned, waited for until it prints its
// `ready ...` line, its stdout drained for as long as it runs, stopped (SIGTERM, then SIGKILL)
// when the object goes out of scope.
#pragma once

#include "support/child_process.hpp"

#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

namespace r2d::test_support {

/// What r2dsim announced on its `ready tcp=HOST:PORT pty=PATH control=PATH` line. An endpoint
/// that was not enabled is empty (port 0).
struct ReadyLine {
    std::string text;                            ///< the line as printed, without its LF
    std::map<std::string, std::string> fields;   ///< every KEY=VALUE, known or not
    std::string tcp_host;
    std::uint16_t tcp_port = 0;
    std::string pty_path;
    std::string control_path;

    /// The value of KEY=VALUE, or "" when the line has no such field.
    [[nodiscard]] std::string field(const std::string& key) const;
    /// The port of a HOST:PORT field (e.g. "ptu_tcp"), 0 when the field is missing or has none.
    [[nodiscard]] std::uint16_t port(const std::string& key) const;
};

/// Parses a ready line (fields optional, in any order; unknown fields are kept so that the
/// contract can grow). Throws std::runtime_error naming the line when it is malformed.
ReadyLine parse_ready_line(const std::string& line);

/// A running r2dsim, at `--realtime 10` unless `args` name a priority themselves (a program not
/// named r2dsim gets its arguments as given): it stands in
/// for devices with processors of their own, which a test machine loaded by the tests running
/// beside it must not starve (SCHED_FIFO as root, nice -10 or normal priority otherwise; the
/// ready line's `priority` says which). Its stderr is the test's own, so its log shows in the test output; its
/// stdout after the ready line is copied to the test's stderr prefixed "[r2dsim stdout] ".
class SimProcess {
public:
    /// Starts `exe_path args...` and waits for the ready line. Throws std::runtime_error (with
    /// what the program printed and how it ended) if it cannot be started, ends, or prints no
    /// ready line within `ready_timeout`.
    SimProcess(const std::string& exe_path, const std::vector<std::string>& args,
               std::chrono::milliseconds ready_timeout = std::chrono::seconds(15));
    ~SimProcess();
    SimProcess(const SimProcess&) = delete;
    SimProcess& operator=(const SimProcess&) = delete;

    [[nodiscard]] const ReadyLine& ready() const { return ready_; }
    /// Whatever stdout lines came before the ready line (normally none), each with its LF.
    [[nodiscard]] const std::string& stdout_before_ready() const { return stdout_before_ready_; }
    /// Only meaningful until stop().
    [[nodiscard]] pid_t pid() const { return child_.pid(); }
    /// True while the process has not ended.
    [[nodiscard]] bool running() { return !child_.ended(); }

    /// Stops the process (SIGTERM, then SIGKILL after `grace`) and says how it ended.
    /// Idempotent: later calls return the first result.
    StopResult stop(std::chrono::milliseconds grace = std::chrono::seconds(5));

    /// One control request; returns the reply line ("ok ..." or "error: ..."). Throws
    /// std::runtime_error when the simulator has no control socket or gives no reply.
    [[nodiscard]] std::string control(std::string_view request) const;
    /// The `stats` reply as JSON. Throws unless the reply is "ok {...}".
    [[nodiscard]] nlohmann::json stats() const;

private:
    void wait_for_ready_line(std::chrono::milliseconds ready_timeout);
    void forward_stdout();

    ChildProcess child_;
    ReadyLine ready_;
    std::string stdout_before_ready_;
    std::string pending_stdout_;  // read after the ready line, before the forwarder started
    std::thread stdout_forwarder_;
    bool stopped_ = false;
};

}  // namespace r2d::test_support
