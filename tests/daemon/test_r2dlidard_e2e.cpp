// r2dlidard end to end: the real r2dsim (the UTM-30LX mounted on the PTU-D48E through
// config/sim/rig.toml's installation: α 3.75°, a few millimetres of mount offset, δρ 8 mm), the
// real r2dlidard on it, and a client on its control socket, with a NOTIFY_SOCKET the test owns.
//   1. READY=1 once the socket is up, STATUS= lines, WATCHDOG=1 from the event loop.
//   2. CALIBRATE: one 360° sweep, the joint pipeline; α within 0.01° of the truth.
//   3. capture: the online bias holds still under noise alone (no change on the first sweeps).
//   4. +1° on the simulated mount (r2dsim's control socket): the online α follows within two
//      sweeps, to within 0.01° of the new truth.
//   5. SIGTERM: STOPPING=1 and exit 0.
#include "r2dlidard_harness.hpp"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <vector>

using namespace std::chrono_literals;
using nlohmann::json;
using r2d::test::NotifyCollector;
using r2d::test::NotifySocket;
using r2d::test::TempDir;
using r2d::test::wait_for;

namespace {

/// Every BIAS event seen goes to `bias`.
std::function<void(const r2d::client::Message&)> keep_bias(std::vector<json>& bias) {
    return [&bias](const r2d::client::Message& m) {
        if (m.cls == "BIAS") bias.push_back(m.json);
    };
}

}  // namespace

TEST_CASE("r2dlidard on the simulated rig: calibrate, capture, follow a knocked mount", "[daemon][e2e]") {
    TempDir dir;
    const std::string truth_path = (dir / "rig-truth.json").string();
    auto sim_process = r2d::test::start_rig_sim(R2DSIM_PATH, R2D_SOURCE_DIR, dir);
    auto& sim = *sim_process;
    const json truth = json::parse(r2d::test::read_file(truth_path));
    const double alpha_truth_deg = truth.at("installation").at("alpha_deg").get<double>();
    REQUIRE(alpha_truth_deg == Approx(3.75));

    const r2d::test::DaemonSettings settings = r2d::test::settings_for(sim, dir);
    const std::string& socket = settings.socket;
    const std::string config_path = (dir / "r2dlidard.toml").string();
    r2d::test::write_plain_file(config_path, r2d::test::daemon_config_text(settings));

    NotifySocket manager(dir / "notify.sock");
    REQUIRE(manager.ok());
    auto daemon = r2d::test::start_daemon(R2DLIDARD_PATH, config_path, manager);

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
    constexpr std::size_t kSweepsBeforeKnock = 2;
    for (std::size_t sweeps = 0; sweeps < kSweepsBeforeKnock; ++sweeps)
        (void)wait_for(client, 120s, [](const r2d::client::Message& m) { return m.cls == "BIAS"; }, keep_bias(bias));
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
        const auto b = wait_for(client, 120s, [](const r2d::client::Message& m) { return m.cls == "BIAS"; }, keep_bias(bias));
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
    CHECK_FALSE(std::filesystem::exists(socket));  // the node the daemon bound is removed at exit

    // 6. The state file: the calibration (pipeline, parameters, covariance, quality) and the
    //    bounded α history, with the online α it ended with.
    const json state = json::parse(r2d::test::read_file(settings.state_directory + "/state.json"));
    CHECK(state.at("format") == "r2dlidard-state");
    const json& calibration = state.at("calibration");
    CHECK(calibration.at("pipeline") == "joint");
    CHECK(std::abs(calibration.at("installation").at("alpha_rad").get<double>() * 180.0 / std::numbers::pi - online_deg) < 1e-9);
    CHECK(calibration.at("covariance").at("params").size() >= 5);
    CHECK(calibration.at("quality").contains("ceiling"));
    const json& history = state.at("alpha_history");
    // One entry per BIAS decision: the ones before the knock and the ones after it (one when
    // the knock fell between two sweeps, two when the sweep in progress was mixed).
    CHECK(history.size() >= kSweepsBeforeKnock + bias.size());
    CHECK(history.back().at("accepted") == true);
    // Its entries name their sweeps by the ids the BIAS events carried.
    REQUIRE_FALSE(bias.empty());
    CHECK(std::any_of(history.begin(), history.end(),
                      [&](const json& h) { return h.value("sweep", 0) == bias.back().at("sweep"); }));
}
