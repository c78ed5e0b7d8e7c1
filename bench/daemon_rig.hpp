// Pieces shared by the benches that run the real r2dsim and r2dlidard as child processes
// (daemon_bench, soak): the clock, /proc readings (CPU, RSS, open fds), a child process with its
// output in a log file, r2dsim's ready line, percentiles. Header-only: each bench is one program.
#pragma once

#include "r2d/client/connection.hpp"

#include <dirent.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace r2d::bench {

/// CLOCK_MONOTONIC, ns: the clock of the daemon's `received_ns` and `stamp_ns`.
inline std::int64_t monotonic_ns() {
    timespec ts{};
    ::clock_gettime(CLOCK_MONOTONIC, &ts);
    return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

inline std::string read_text(const std::string& path) {
    std::ifstream in(path);
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
}

/// The three load averages of /proc/loadavg ("0.52 0.58 0.59"): the machine may be shared.
inline std::string load_average() {
    std::istringstream in(read_text("/proc/loadavg"));
    std::string a, b, c;
    in >> a >> b >> c;
    return a + " " + b + " " + c;
}

/// utime + stime of a process, seconds (fields 14 and 15 of /proc/<pid>/stat, after the
/// parenthesised command name, which may contain spaces).
inline double cpu_seconds(pid_t pid) {
    const std::string s = read_text("/proc/" + std::to_string(pid) + "/stat");
    const auto close = s.rfind(')');
    if (close == std::string::npos) throw std::runtime_error("cannot read /proc/" + std::to_string(pid) + "/stat");
    std::istringstream in(s.substr(close + 2));
    std::string field;
    unsigned long long utime = 0, stime = 0;
    // After ")": state(3) ppid(4) ... utime(14) stime(15): skip 11 fields.
    for (int i = 3; i <= 13; ++i) in >> field;
    in >> utime >> stime;
    return static_cast<double>(utime + stime) / static_cast<double>(::sysconf(_SC_CLK_TCK));
}

/// A "VmRSS:"-style line of /proc/<pid>/status, in MiB (-1 when absent).
inline double status_mib(pid_t pid, const std::string& key) {
    std::istringstream in(read_text("/proc/" + std::to_string(pid) + "/status"));
    std::string line;
    while (std::getline(in, line)) {
        if (line.rfind(key + ":", 0) == 0) return std::strtod(line.c_str() + key.size() + 1, nullptr) / 1024.0;  // kB
    }
    return -1.0;
}

/// The process's peak RSS (VmHWM) since the previous call, in MiB: reads it, then resets it
/// through /proc/<pid>/clear_refs ("5", Linux 4.0+). The instantaneous RSS of a daemon that
/// fills and frees a sweep's buffers follows the sweep cycle; the peak per interval does not.
/// -1 when the peak cannot be reset (then it would be the peak since the start).
inline double peak_rss_mib_since_last(pid_t pid) {
    const double peak = status_mib(pid, "VmHWM");
    std::ofstream reset("/proc/" + std::to_string(pid) + "/clear_refs");
    reset << "5" << std::flush;
    return reset ? peak : -1.0;
}

/// Open file descriptors of a process (entries of /proc/<pid>/fd; -1 when unreadable).
inline int fd_count(pid_t pid) {
    DIR* d = ::opendir(("/proc/" + std::to_string(pid) + "/fd").c_str());
    if (!d) return -1;
    int n = 0;
    while (const dirent* e = ::readdir(d))
        if (e->d_name[0] != '.') ++n;
    ::closedir(d);
    return n;
}

/// A child process: stdout on a pipe (r2dsim's ready line) or to the log file, stderr to the
/// log file. The destructor stops it.
struct Child {
    pid_t pid = -1;
    int stdout_fd = -1;

    Child(const std::vector<std::string>& argv, bool pipe_stdout, const std::string& log_path) {
        int fds[2] = {-1, -1};
        if (pipe_stdout && ::pipe2(fds, O_CLOEXEC) != 0) throw std::runtime_error("pipe failed");
        pid = ::fork();
        if (pid < 0) throw std::runtime_error("fork failed");
        if (pid == 0) {
            const int log = ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
            if (log >= 0) ::dup2(log, 2);
            ::dup2(pipe_stdout ? fds[1] : log, 1);
            std::vector<char*> args;
            for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
            args.push_back(nullptr);
            ::execv(args[0], args.data());
            std::perror("exec");
            ::_exit(127);
        }
        if (pipe_stdout) {
            ::close(fds[1]);
            stdout_fd = fds[0];
        }
    }
    ~Child() { stop(); }
    Child(const Child&) = delete;
    Child& operator=(const Child&) = delete;

    /// SIGTERM, then SIGKILL after 5 s. Returns the wait status.
    int stop() {
        if (pid <= 0) return 0;
        ::kill(pid, SIGTERM);
        int status = 0;
        for (int i = 0; i < 500; ++i) {
            if (::waitpid(pid, &status, WNOHANG) == pid) {
                pid = -1;
                return status;
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
        }
        ::kill(pid, SIGKILL);
        ::waitpid(pid, &status, 0);
        pid = -1;
        return status;
    }

    /// True while the process runs (reaps it, and forgets its pid, once it has ended).
    bool running() {
        if (pid <= 0) return false;
        int status = 0;
        if (::waitpid(pid, &status, WNOHANG) == pid) {
            pid = -1;
            ended_status = status;
            return false;
        }
        return true;
    }
    int ended_status = 0;  ///< the wait status, once running() found it ended

    /// One line from the stdout pipe (blocking), without its LF; "" at end of file.
    [[nodiscard]] std::string read_line() const {
        std::string line;
        char c = 0;
        while (::read(stdout_fd, &c, 1) == 1 && c != '\n') line.push_back(c);
        return line;
    }

    /// Reads and discards stdout on a detached thread, so that later output never fills the
    /// pipe and blocks the child.
    void drain_stdout() const {
        std::thread([fd = stdout_fd] {
            char buf[4096];
            while (::read(fd, buf, sizeof buf) > 0) {
            }
        }).detach();
    }
};

/// The value of KEY=VALUE in r2dsim's `ready ...` line ("" when absent).
inline std::string field_of(const std::string& line, const std::string& key) {
    const auto at = line.find(key + "=");
    if (at == std::string::npos) return {};
    const auto end = line.find(' ', at);
    return line.substr(at + key.size() + 1, end == std::string::npos ? std::string::npos : end - at - key.size() - 1);
}

inline std::string port_of(const std::string& host_port) { return host_port.substr(host_port.rfind(':') + 1); }

/// The q-quantile (nearest rank) of ns values, in ms; NaN for none.
inline double percentile_ms(std::vector<std::int64_t> v, double q) {
    if (v.empty()) return std::nan("");
    std::sort(v.begin(), v.end());
    const auto k = static_cast<std::size_t>(std::ceil(q * static_cast<double>(v.size()))) - 1;
    return static_cast<double>(v[std::min(k, v.size() - 1)]) * 1e-6;
}

/// What the benches vary in r2dlidard's configuration; the rest are the defaults.
struct DaemonSettings {
    std::string sim_ready_line;   ///< r2dsim's `ready ...` line: the LIDAR's and the PTU's TCP ports
    std::string socket;           ///< the control socket
    std::string state_directory;
    double speed_deg_s = 20.0;    ///< continuous pan in capture mode
    bool online_bias = true;
};

/// r2dlidard's configuration on r2dsim's rig: capture at start (ME scans, continuous pan), no
/// calibration at start.
inline std::string daemon_config_text(const DaemonSettings& s) {
    std::ostringstream cfg;
    cfg << "[lidar]\ndevice = \"tcp://127.0.0.1:" << port_of(field_of(s.sim_ready_line, "tcp")) << "\"\nscan_command = \"me\"\n"
        << "[ptu]\ndevice = \"tcp://127.0.0.1:" << port_of(field_of(s.sim_ready_line, "ptu_tcp")) << "\"\n"
        << "[scan]\npattern = \"continuous\"\nspeed_deg_s = " << std::to_string(s.speed_deg_s) << "\nstart_mode = \"capture\"\n"
        << "[online_bias]\nenabled = " << (s.online_bias ? "true" : "false") << "\n"
        << "[calibration]\nrun_at_start = \"never\"\n"
        << "[control]\nsocket = \"" << s.socket << "\"\n"
        << "[state]\ndirectory = \"" << s.state_directory << "\"\n";
    return cfg.str();
}

/// Connects to the daemon's control socket once it listens (retrying for up to `wait`);
/// std::nullopt when it never does.
inline std::optional<r2d::client::Connection> connect_when_listening(const std::string& socket,
                                                                      std::chrono::milliseconds wait = std::chrono::seconds(10)) {
    const auto end = std::chrono::steady_clock::now() + wait;
    for (;;) {
        try {
            return r2d::client::Connection::connect_unix(socket, std::chrono::seconds(2));
        } catch (const r2d::client::ClientError&) {
            if (std::chrono::steady_clock::now() > end) return std::nullopt;
            std::this_thread::sleep_for(std::chrono::milliseconds(50));
        }
    }
}

}  // namespace r2d::bench
