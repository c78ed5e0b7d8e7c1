// Shared by the r2dlidard end-to-end tests: r2dsim's rig and r2dlidard on it as child
// processes, the daemon's configuration file, a NOTIFY_SOCKET reader, waiting for messages.
#pragma once
#include "daemon_test_util.hpp"
#include "r2d/client/connection.hpp"
#include "r2d/client/requests.hpp"
#include "support/child_process.hpp"
#include "support/sim_process.hpp"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <functional>
#include <memory>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace r2d::test {

using namespace std::chrono_literals;

inline std::uint16_t port_of(const std::string& host_port) {
    return static_cast<std::uint16_t>(std::stoi(host_port.substr(host_port.rfind(':') + 1)));
}

/// Reads messages until one satisfies `pred`; fails the test after `timeout`. Every message
/// read on the way is shown to `seen` first (when given).
inline r2d::client::Message wait_for(r2d::client::Connection& c, std::chrono::milliseconds timeout,
                                     const std::function<bool(const r2d::client::Message&)>& pred,
                                     const std::function<void(const r2d::client::Message&)>& seen = {}) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    for (;;) {
        const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now());
        if (left <= 0ms) FAIL("no matching message within " << timeout.count() << " ms");
        r2d::client::Message m = c.read(left);
        if (seen) seen(m);
        if (pred(m)) return m;
    }
}

/// The entry of STATUS's "devices" whose "device" is `name` ("lidar", "ptu"); fails the test
/// when there is none.
inline const nlohmann::json& device_status(const nlohmann::json& status, const std::string& name) {
    for (const nlohmann::json& d : status.at("devices"))
        if (d.at("device") == name) return d;
    FAIL("no device " << name << " in " << status.dump());
    throw std::logic_error("unreachable");
}

/// Reads the notify socket all the time, as systemd does: unix datagram queues are short
/// (net.unix.max_dgram_qlen, often 10), and a sender blocks when the reader falls behind.
class NotifyCollector {
public:
    explicit NotifyCollector(const NotifySocket& socket)
        : thread_([this, &socket] {
              while (!stop_) {
                  std::string m = socket.receive(100);
                  if (m == "<none>") continue;
                  std::lock_guard lock(mutex_);
                  messages_.push_back(std::move(m));
              }
          }) {}
    ~NotifyCollector() {
        stop_ = true;
        thread_.join();
    }
    NotifyCollector(const NotifyCollector&) = delete;
    NotifyCollector& operator=(const NotifyCollector&) = delete;
    /// Waits until `count` messages containing `needle` have arrived (in all), up to `timeout`.
    bool wait_for(const std::string& needle, std::size_t count, std::chrono::milliseconds timeout) {
        const auto end = std::chrono::steady_clock::now() + timeout;
        for (;;) {
            if (this->count(needle) >= count) return true;
            if (std::chrono::steady_clock::now() > end) return false;
            std::this_thread::sleep_for(20ms);
        }
    }
    std::size_t count(const std::string& needle) {
        std::lock_guard lock(mutex_);
        return static_cast<std::size_t>(std::count_if(messages_.begin(), messages_.end(), [&](const std::string& m) {
            return m.find(needle) != std::string::npos;
        }));
    }
    /// Every message so far, in arrival order.
    std::vector<std::string> messages() {
        std::lock_guard lock(mutex_);
        return messages_;
    }

private:
    std::atomic<bool> stop_{false};
    std::mutex mutex_;
    std::vector<std::string> messages_;
    std::thread thread_;
};

/// The settings the tests vary in r2dlidard's configuration file; the rest are the defaults.
struct DaemonSettings {
    std::uint16_t lidar_port = 0;
    std::uint16_t ptu_port = 0;
    std::string ptu_device;  ///< "" : tcp://127.0.0.1:ptu_port
    unsigned ptu_baud = 0;   ///< 0: the default
    std::string socket;
    std::string state_directory;
    double speed_deg_s = 40.0;
    std::string start_mode = "idle";
    std::string pipeline = "joint";
    int calibration_sweeps = 1;
    /// calibration.pan_speeds_deg_s as TOML: "[]" keeps every sweep at speed_deg_s.
    std::string calibration_pan_speeds = "[]";
    std::string run_at_start = "never";
    std::string tilt_mode;  ///< "" : the default
};

inline std::string daemon_config_text(const DaemonSettings& s) {
    std::ostringstream cfg;
    cfg << "[lidar]\ndevice = \"tcp://127.0.0.1:" << s.lidar_port << "\"\n"
        << "[ptu]\ndevice = \""
        << (s.ptu_device.empty() ? "tcp://127.0.0.1:" + std::to_string(s.ptu_port) : s.ptu_device) << "\"\n";
    if (s.ptu_baud != 0) cfg << "baud = " << s.ptu_baud << "\n";
    cfg << "[scan]\nspeed_deg_s = " << std::to_string(s.speed_deg_s) << "\nstart_mode = \"" << s.start_mode << "\"\n"
        << "[calibration]\npipeline = \"" << s.pipeline << "\"\nsweeps = " << s.calibration_sweeps
        << "\npan_speeds_deg_s = " << s.calibration_pan_speeds << "\nrun_at_start = \"" << s.run_at_start << "\"\n";
    if (!s.tilt_mode.empty()) cfg << "[correction]\ntilt_mode = \"" << s.tilt_mode << "\"\n";
    cfg << "[control]\nsocket = \"" << s.socket << "\"\n"
        << "[state]\ndirectory = \"" << s.state_directory << "\"\n";
    return cfg.str();
}

/// config/sim/rig.toml's text with keys of its [ptu] table set to other values: each `key`
/// line is replaced by `key = value` (values as TOML text, on one line), or the line added to
/// the table when the file has no such key.
inline std::string rig_config_with_ptu(const std::string& source_dir,
                                       const std::vector<std::pair<std::string, std::string>>& ptu_keys) {
    std::istringstream in(read_file(source_dir + "/config/sim/rig.toml"));
    std::vector<std::string> lines;
    for (std::string l; std::getline(in, l);) lines.push_back(l);
    const auto ptu = std::find(lines.begin(), lines.end(), "[ptu]");
    if (ptu == lines.end()) throw std::runtime_error("config/sim/rig.toml has no [ptu] table");
    const auto table_end = std::find_if(ptu + 1, lines.end(), [](const std::string& l) { return !l.empty() && l[0] == '['; });
    std::vector<std::string> added;
    for (const auto& [key, value] : ptu_keys) {
        const auto it = std::find_if(ptu + 1, table_end, [&](const std::string& l) {
            return l.rfind(key, 0) == 0 && l.find_first_not_of(' ', key.size()) != std::string::npos &&
                   l[l.find_first_not_of(' ', key.size())] == '=';
        });
        if (it == table_end) added.push_back(key + " = " + value);
        else *it = key + " = " + value;
    }
    lines.insert(ptu + 1, added.begin(), added.end());
    std::string text;
    for (const std::string& l : lines) text += l + "\n";
    return text;
}

/// r2dsim with config/sim/rig.toml (or `config_path`) on TCP (LIDAR, PTU) and a control socket,
/// in `dir`; `extra` arguments after those (e.g. --ptu-pty PATH).
inline std::unique_ptr<r2d::test_support::SimProcess> start_rig_sim(const std::string& r2dsim_path,
                                                                    const std::string& source_dir,
                                                                    const TempDir& dir,
                                                                    const std::string& config_path = {},
                                                                    const std::vector<std::string>& extra = {}) {
    std::vector<std::string> args{"--config", config_path.empty() ? source_dir + "/config/sim/rig.toml" : config_path,
                                  "--tcp", "127.0.0.1:0", "--ptu-tcp", "127.0.0.1:0", "--control",
                                  (dir / "sim.ctl").string(), "--rig-truth", (dir / "rig-truth.json").string(),
                                  "--log-level", "warn"};
    args.insert(args.end(), extra.begin(), extra.end());
    return std::make_unique<r2d::test_support::SimProcess>(r2dsim_path, args);
}

/// Settings pointing at `sim`'s devices, the socket and state directory in `dir`.
inline DaemonSettings settings_for(const r2d::test_support::SimProcess& sim, const TempDir& dir) {
    DaemonSettings s;
    s.lidar_port = sim.ready().tcp_port;
    s.ptu_port = port_of(sim.ready().field("ptu_tcp"));
    s.socket = (dir / "r2dlidard.sock").string();
    s.state_directory = (dir / "state").string();
    return s;
}

/// r2dlidard on `config_path` with NOTIFY_SOCKET = `manager` and a 1 s watchdog; stdout captured
/// (its log goes to stderr, which the test shows).
inline std::unique_ptr<r2d::test_support::ChildProcess> start_daemon(const std::string& r2dlidard_path,
                                                                     const std::string& config_path,
                                                                     const NotifySocket& manager) {
    ScopedEnv notify("NOTIFY_SOCKET", manager.path());
    ScopedEnv watchdog("WATCHDOG_USEC", "1000000");
    ScopedEnv no_pid("WATCHDOG_PID", std::nullopt);
    return std::make_unique<r2d::test_support::ChildProcess>(
        r2dlidard_path, std::vector<std::string>{"--config", config_path}, r2d::test_support::Capture::stdout_only);
}

}  // namespace r2d::test
