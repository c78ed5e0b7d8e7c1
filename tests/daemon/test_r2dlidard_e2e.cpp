// r2dlidard end to end: the real r2dsim (the UTM-30LX mounted on the PTU-D48E through
// config/sim/rig.toml's installation: α 3.75°, a few millimetres of mount offset, δρ 8 mm), the
// real r2dlidard on it, and a client on its control socket, with a NOTIFY_SOCKET the test owns.
//   1. READY=1 once the socket is up, STATUS= lines, WATCHDOG=1 from the event loop.
//   2. CALIBRATE: one 360° sweep, the joint pipeline; α within 0.01° of the truth.
//   3. capture: the online bias holds still under noise alone (no change on the first sweeps).
//   4. +1° on the simulated mount (r2dsim's control socket): the online α follows within two
//      sweeps, to within 0.01° of the new truth.
//   5. SIGTERM: STOPPING=1 and exit 0.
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
#include <mutex>
#include <cmath>
#include <fstream>
#include <sstream>
#include <thread>

using namespace std::chrono_literals;
using nlohmann::json;
using r2d::test::NotifySocket;
using r2d::test::ScopedEnv;
using r2d::test::TempDir;
using r2d::test_support::ChildProcess;
using r2d::test_support::SimProcess;

namespace {

std::uint16_t port_of(const std::string& host_port) {
    return static_cast<std::uint16_t>(std::stoi(host_port.substr(host_port.rfind(':') + 1)));
}

/// Reads messages until one satisfies `pred`; fails the test after `timeout`. Every BIAS event
/// seen on the way goes to `bias` (when given).
r2d::client::Message wait_for(r2d::client::Connection& c, std::chrono::seconds timeout,
                              const std::function<bool(const r2d::client::Message&)>& pred,
                              std::vector<json>* bias = nullptr) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    for (;;) {
        const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now());
        if (left <= 0ms) FAIL("no matching message within " << timeout.count() << " s");
        r2d::client::Message m = c.read(left);
        if (bias && m.cls == "BIAS") bias->push_back(m.json);
        if (pred(m)) return m;
    }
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

private:
    std::atomic<bool> stop_{false};
    std::mutex mutex_;
    std::vector<std::string> messages_;
    std::thread thread_;
};

}  // namespace

TEST_CASE("r2dlidard on the simulated rig: calibrate, capture, follow a knocked mount", "[daemon][e2e]") {
    TempDir dir;
    const std::string truth_path = (dir / "rig-truth.json").string();
    SimProcess sim(R2DSIM_PATH, {"--config", R2D_SOURCE_DIR "/config/sim/rig.toml", "--tcp", "127.0.0.1:0",
                                 "--ptu-tcp", "127.0.0.1:0", "--control", (dir / "sim.ctl").string(), "--rig-truth",
                                 truth_path, "--log-level", "warn"});
    const json truth = json::parse(r2d::test::read_file(truth_path));
    const double alpha_truth_deg = truth.at("installation").at("alpha_deg").get<double>();
    REQUIRE(alpha_truth_deg == Approx(3.75));

    const std::string socket = (dir / "r2dlidard.sock").string();
    std::ostringstream cfg;
    cfg << "[lidar]\ndevice = \"tcp://127.0.0.1:" << sim.ready().tcp_port << "\"\n"
        << "[ptu]\ndevice = \"tcp://127.0.0.1:" << port_of(sim.ready().field("ptu_tcp")) << "\"\n"
        << "[scan]\nspeed_deg_s = 40.0\nstart_mode = \"idle\"\n"
        << "[calibration]\npipeline = \"joint\"\nsweeps = 1\nrun_at_start = \"never\"\n"
        << "[control]\nsocket = \"" << socket << "\"\n"
        << "[state]\ndirectory = \"" << (dir / "state").string() << "\"\n";
    const std::string config_path = (dir / "r2dlidard.toml").string();
    r2d::test::write_plain_file(config_path, cfg.str());

    NotifySocket manager(dir / "notify.sock");
    REQUIRE(manager.ok());
    std::unique_ptr<ChildProcess> daemon;
    {
        ScopedEnv notify("NOTIFY_SOCKET", manager.path());
        ScopedEnv watchdog("WATCHDOG_USEC", "1000000");
        ScopedEnv no_pid("WATCHDOG_PID", std::nullopt);
        daemon = std::make_unique<ChildProcess>(R2DLIDARD_PATH, std::vector<std::string>{"--config", config_path},
                                                r2d::test_support::Capture::stdout_only);
    }

    NotifyCollector notifications(manager);
    // READY=1 comes once the configuration and the socket are up, before any device matters.
    REQUIRE(notifications.wait_for("READY=1", 1, 20s));
    auto client = r2d::client::Connection::connect_unix(socket);
    CHECK(client.version().at("class") == "VERSION");
    // The watchdog pings at half of WATCHDOG_USEC from the event loop, and STATUS= lines name
    // the devices.
    CHECK(notifications.wait_for("WATCHDOG=1", 3, 20s));
    CHECK(notifications.wait_for("STATUS=", 1, 5s));
    CHECK(notifications.count("lidar") >= 1);

    r2d::client::WatchRequest watch;
    watch.events = true;
    REQUIRE(client.request(watch).cls == "WATCH");

    // 2. The full calibration.
    r2d::client::CalibrateRequest calibrate;
    calibrate.action = r2d::client::CalibrateAction::start;
    calibrate.sweeps = 1;
    const auto started = client.request(calibrate);
    REQUIRE(started.cls == "CALIBRATE");
    const auto done = wait_for(client, 240s, [](const r2d::client::Message& m) {
        return m.cls == "CALIBRATE" && (m.json.value("state", "") == "result" || m.json.value("state", "") == "failed");
    });
    INFO(done.json.dump());
    REQUIRE(done.json.at("state") == "result");
    CHECK(done.json.at("accepted") == true);
    const json& params = done.json.at("parameters");
    const double alpha_deg = params.at("alpha").at("value").get<double>();
    const double alpha_sigma_deg = params.at("alpha").at("sigma").get<double>();
    CHECK(std::abs(alpha_deg - alpha_truth_deg) < 0.01);
    CHECK(alpha_sigma_deg < 0.005);

    // 3. Capture: the online bias must hold still under noise alone.
    r2d::client::ModeRequest capture;
    capture.mode = r2d::client::Mode::capture;
    REQUIRE(client.request(capture).cls == "MODE");
    std::vector<json> bias;
    for (int sweeps = 0; sweeps < 2; ++sweeps)
        (void)wait_for(client, 120s, [](const r2d::client::Message& m) { return m.cls == "BIAS"; }, &bias);
    for (const json& b : bias) {
        INFO(b.dump());
        CHECK(b.at("verdict") != "applied");
        CHECK(b.at("verdict") != "rate_limited");
        CHECK(std::abs(b.at("alpha_deg").get<double>() - alpha_deg) < 1e-9);
    }

    // 4. The mount is knocked by +1°: within two sweeps the online α follows.
    const double knocked_deg = alpha_truth_deg + 1.0;
    REQUIRE(sim.control("rig set alpha_deg " + std::to_string(knocked_deg)).rfind("ok", 0) == 0);
    bias.clear();
    double online_deg = alpha_deg;
    for (int sweeps = 0; sweeps < 3 && std::abs(online_deg - knocked_deg) > 0.01; ++sweeps) {
        const auto b = wait_for(client, 120s, [](const r2d::client::Message& m) { return m.cls == "BIAS"; }, &bias);
        online_deg = b.json.at("alpha_deg").get<double>();
    }
    INFO("BIAS after the knock: " << json(bias).dump());
    // The sweep in which the knock happened may be mixed (rejected by the validation); the next
    // whole sweep must bring α there: at most two BIAS decisions after the sweep in progress.
    CHECK(std::abs(online_deg - knocked_deg) < 0.01);
    CHECK(bias.size() <= 3);

    // 5. A clean stop.
    const auto stopped = daemon->stop(10s);
    CHECK(stopped.status == r2d::test_support::ExitStatus::exited(0));
    CHECK(notifications.wait_for("STOPPING=1", 1, 5s));
}
