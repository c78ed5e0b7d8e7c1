// A program run by a test as a child process: spawned with its stdout (and, if asked, its stderr)
// on pipes, waited for with a timeout, stopped with SIGTERM then SIGKILL, never left behind.
#pragma once

#include <sys/types.h>

#include <chrono>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

namespace r2d::test_support {

/// How a child process ended: its exit code, or the signal that ended it.
struct ExitStatus {
    enum class Kind { exited, signalled };
    Kind kind = Kind::exited;
    int value = 0;  ///< the exit code, or the signal number

    static ExitStatus exited(int code) { return {Kind::exited, code}; }
    static ExitStatus signalled(int signal_number) { return {Kind::signalled, signal_number}; }
    /// From a waitpid() status.
    static ExitStatus from_wait_status(int wait_status);

    /// "exit 0" or "signal 9".
    [[nodiscard]] std::string describe() const;
    bool operator==(const ExitStatus&) const = default;
};
std::ostream& operator<<(std::ostream& out, const ExitStatus& status);

/// What stop() found and did.
struct StopResult {
    enum class How {
        ended_before_stop,   ///< it had already ended (or been killed by someone else)
        ended_on_sigterm,    ///< it ended within the grace period after SIGTERM
        killed_after_grace,  ///< it ignored SIGTERM for the whole grace period and got SIGKILL
        wait_failed,         ///< waitpid() failed; `status` means nothing
    };
    How how = How::wait_failed;
    ExitStatus status;
    /// E.g. "exit 0", "had already ended: signal 9",
    /// "did not stop on SIGTERM within 5000 ms, killed: signal 9".
    std::string description;
};

/// Which output streams of the child the test reads; the others are the test's own.
enum class Capture { stdout_only, stdout_and_stderr };

/// A running child program. The destructor stops it (SIGTERM, then SIGKILL after 5 s) if it is
/// still running, and closes the pipes.
class ChildProcess {
public:
    /// Throws std::runtime_error if the program cannot be started.
    ChildProcess(const std::string& exe_path, const std::vector<std::string>& args, Capture capture);
    ~ChildProcess();
    ChildProcess(const ChildProcess&) = delete;
    ChildProcess& operator=(const ChildProcess&) = delete;

    /// The process id; only meaningful until the process has been reaped (see ended()).
    [[nodiscard]] pid_t pid() const { return pid_; }
    /// The program and its arguments, separated by spaces (for messages).
    [[nodiscard]] const std::string& command_line() const { return command_line_; }
    /// Read ends of the pipes; stderr_fd() is -1 unless stderr is captured.
    [[nodiscard]] int stdout_fd() const { return stdout_fd_; }
    [[nodiscard]] int stderr_fd() const { return stderr_fd_; }

    /// Reaps the process if it has ended, without blocking; its status once it has.
    std::optional<ExitStatus> ended();
    /// Waits up to `timeout` for the process to end on its own.
    std::optional<ExitStatus> wait_for_exit(std::chrono::milliseconds timeout);
    /// Sends SIGTERM, waits up to `grace`, then SIGKILL. Idempotent: later calls return the
    /// first result. Never throws.
    StopResult stop(std::chrono::milliseconds grace);

private:
    pid_t pid_ = -1;
    int stdout_fd_ = -1;
    int stderr_fd_ = -1;
    std::string command_line_;
    std::optional<ExitStatus> exit_status_;  // set once reaped
    std::optional<StopResult> stop_result_;
};

/// What a program run to its end printed, and how it ended.
struct ProgramResult {
    ExitStatus status;
    bool timed_out = false;  ///< it was still running after the timeout and was killed
    std::string stdout_text;
    std::string stderr_text;
};

/// Runs a program to its end, collecting its stdout and stderr. A program still running after
/// `timeout` is stopped (SIGTERM, then SIGKILL) and reported with timed_out set.
/// Throws std::runtime_error if it cannot be started.
ProgramResult run_program(const std::string& exe_path, const std::vector<std::string>& args,
                          std::chrono::milliseconds timeout = std::chrono::seconds(10));

}  // namespace r2d::test_support
