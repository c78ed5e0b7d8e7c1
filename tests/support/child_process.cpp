#include "support/child_process.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <thread>

extern char** environ;

namespace r2d::test_support {

ExitStatus ExitStatus::from_wait_status(int wait_status) {
    if (WIFSIGNALED(wait_status)) return signalled(WTERMSIG(wait_status));
    return exited(WEXITSTATUS(wait_status));
}

std::string ExitStatus::describe() const {
    return (kind == Kind::exited ? "exit " : "signal ") + std::to_string(value);
}

std::ostream& operator<<(std::ostream& out, const ExitStatus& status) { return out << status.describe(); }

namespace {

void close_fd(int& fd) {
    if (fd >= 0) ::close(fd);
    fd = -1;
}

}  // namespace

ChildProcess::ChildProcess(const std::string& exe_path, const std::vector<std::string>& args, Capture capture) {
    std::vector<std::string> argv_storage{exe_path};
    argv_storage.insert(argv_storage.end(), args.begin(), args.end());
    for (const auto& arg : argv_storage) command_line_ += (command_line_.empty() ? "" : " ") + arg;
    std::vector<char*> argv;
    for (auto& arg : argv_storage) argv.push_back(arg.data());
    argv.push_back(nullptr);

    // O_CLOEXEC: a child spawned concurrently by another test thread must not hold our pipes open.
    int out_pipe[2] = {-1, -1};
    int err_pipe[2] = {-1, -1};
    if (::pipe2(out_pipe, O_CLOEXEC) != 0)
        throw std::runtime_error(std::string("pipe2: ") + std::strerror(errno));
    if (capture == Capture::stdout_and_stderr && ::pipe2(err_pipe, O_CLOEXEC) != 0) {
        const int error = errno;
        ::close(out_pipe[0]);
        ::close(out_pipe[1]);
        throw std::runtime_error(std::string("pipe2: ") + std::strerror(error));
    }

    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, out_pipe[1], STDOUT_FILENO);
    if (err_pipe[1] >= 0) posix_spawn_file_actions_adddup2(&actions, err_pipe[1], STDERR_FILENO);
    const int spawn_result = ::posix_spawn(&pid_, exe_path.c_str(), &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    close_fd(out_pipe[1]);
    close_fd(err_pipe[1]);
    stdout_fd_ = out_pipe[0];
    stderr_fd_ = err_pipe[0];
    if (spawn_result != 0) {
        close_fd(stdout_fd_);
        close_fd(stderr_fd_);
        pid_ = -1;
        throw std::runtime_error("cannot spawn " + exe_path + ": " + std::strerror(spawn_result));
    }
}

ChildProcess::~ChildProcess() {
    stop(std::chrono::milliseconds(5000));
    close_fd(stdout_fd_);
    close_fd(stderr_fd_);
}

std::optional<ExitStatus> ChildProcess::ended() {
    if (exit_status_ || pid_ <= 0) return exit_status_;
    int status = 0;
    pid_t reaped;
    do {
        reaped = ::waitpid(pid_, &status, WNOHANG);
    } while (reaped < 0 && errno == EINTR);
    if (reaped == pid_) exit_status_ = ExitStatus::from_wait_status(status);
    return exit_status_;
}

std::optional<ExitStatus> ChildProcess::wait_for_exit(std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (!ended() && std::chrono::steady_clock::now() < deadline)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    return ended();
}

StopResult ChildProcess::stop(std::chrono::milliseconds grace) {
    if (stop_result_) return *stop_result_;
    StopResult result;
    if (pid_ <= 0) {
        result.description = "never started";
    } else if (const auto before = ended()) {
        result.how = StopResult::How::ended_before_stop;
        result.status = *before;
        result.description = "had already ended: " + before->describe();
    } else {
        ::kill(pid_, SIGTERM);
        if (const auto on_term = wait_for_exit(grace)) {
            result.how = StopResult::How::ended_on_sigterm;
            result.status = *on_term;
            result.description = on_term->describe();
        } else {
            ::kill(pid_, SIGKILL);
            int status = 0;
            pid_t reaped;
            do {
                reaped = ::waitpid(pid_, &status, 0);
            } while (reaped < 0 && errno == EINTR);
            if (reaped == pid_) {
                exit_status_ = ExitStatus::from_wait_status(status);
                result.how = StopResult::How::killed_after_grace;
                result.status = *exit_status_;
                result.description = "did not stop on SIGTERM within " + std::to_string(grace.count()) +
                                     " ms, killed: " + exit_status_->describe();
            } else {
                result.description = std::string("waitpid failed: ") + std::strerror(errno);
            }
        }
    }
    stop_result_ = result;
    return result;
}

ProgramResult run_program(const std::string& exe_path, const std::vector<std::string>& args,
                          std::chrono::milliseconds timeout) {
    ChildProcess child(exe_path, args, Capture::stdout_and_stderr);
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    ProgramResult result;
    // Read both pipes together until both are closed: a child blocked on a full stderr pipe
    // would otherwise never close its stdout.
    struct Stream {
        int fd;
        std::string* text;
        bool open = true;
    } streams[2] = {{child.stdout_fd(), &result.stdout_text}, {child.stderr_fd(), &result.stderr_text}};
    while (streams[0].open || streams[1].open) {
        const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
        if (left.count() <= 0) break;
        pollfd fds[2];
        for (int i = 0; i < 2; ++i) fds[i] = {streams[i].open ? streams[i].fd : -1, POLLIN, 0};
        const int polled = ::poll(fds, 2, static_cast<int>(left.count()));
        if (polled < 0 && errno == EINTR) continue;
        if (polled < 0) throw std::runtime_error(std::string("poll: ") + std::strerror(errno));
        for (int i = 0; i < 2; ++i) {
            if (!streams[i].open || fds[i].revents == 0) continue;
            char chunk[4096];
            const ssize_t got = ::read(streams[i].fd, chunk, sizeof chunk);
            if (got < 0 && errno == EINTR) continue;
            if (got <= 0) {
                streams[i].open = false;
            } else {
                streams[i].text->append(chunk, static_cast<std::size_t>(got));
            }
        }
    }
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
    if (const auto status = child.wait_for_exit(std::max(left, std::chrono::milliseconds(0)))) {
        result.status = *status;
    } else {
        result.timed_out = true;
        result.status = child.stop(std::chrono::milliseconds(1000)).status;
    }
    return result;
}

}  // namespace r2d::test_support
