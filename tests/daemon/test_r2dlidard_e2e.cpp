// r2dlidard end to end: the real r2dsim (the UTM-30LX mounted on the PTU-D48E through
// config/sim/rig.toml's installation: α 3.75°, a few millimetres of mount offset, δρ 8 mm), the
// real r2dlidard on it, and a client on its control socket, with a NOTIFY_SOCKET the test owns.
//   1. READY=1 once the socket is up, STATUS= lines, WATCHDOG=1 from the event loop.
//   2. CALIBRATE: one 360° sweep, the joint pipeline; α within 0.01° of the truth.
//   3. capture while the simulated mount drifts (0.2°/h, r2dsim's control socket): the online α
//      follows the truth within 0.01°, and no change is detected.
//   4. +1° on the mount in the middle of a sweep: that sweep is rejected as mixed, the change is
//      applied within two whole sweeps, and the online α stays within 0.01° of the truth.
//   5. SIGTERM: STOPPING=1 and exit 0.
#include "r2dlidard_harness.hpp"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <thread>
#include <vector>

using namespace std::chrono_literals;
using nlohmann::json;
using r2d::test::NotifyCollector;
using r2d::test::NotifySocket;
using r2d::test::TempDir;
using r2d::test::wait_for;

namespace {

/// The simulated mount's α drifting at kRateDegPerHour from its start (r2dsim's control socket,
/// every 250 ms: steps of 0.00001°, far below the noise), plus the knocks given.
class MountDrift {
public:
    static constexpr double kRateDegPerHour = 0.2;

    MountDrift(const r2d::test_support::SimProcess& sim, double alpha_deg)
        : sim_(sim), base_deg_(alpha_deg), start_(std::chrono::steady_clock::now()) {}

    [[nodiscard]] double truth_deg() const {
        const double hours = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count() / 3600.0;
        return base_deg_ + kRateDegPerHour * hours;
    }
    void knock(double deg) {
        base_deg_ += deg;
        step();
    }
    /// Drifts until the next BIAS event, which goes to `bias` and is returned.
    json drift_until_bias(r2d::client::Connection& client, std::vector<json>& bias, std::chrono::milliseconds timeout) {
        const auto end = std::chrono::steady_clock::now() + timeout;
        while (std::chrono::steady_clock::now() < end) {
            step();
            if (const auto m = client.read_for(250ms); m && m->cls == "BIAS") {
                bias.push_back(m->json);
                return m->json;
            }
        }
        FAIL("no BIAS within " << timeout.count() << " ms");
        return {};
    }
    /// Drifts until the sweep in progress has panned between 120° and 240°.
    void drift_until_mid_sweep(r2d::client::Connection& client, std::chrono::milliseconds timeout) {
        const auto end = std::chrono::steady_clock::now() + timeout;
        while (std::chrono::steady_clock::now() < end) {
            step();
            const r2d::client::Message status = client.request(r2d::client::StatusRequest{}, 10s);
            const double travel = status.json.contains("sweep") ? status.json["sweep"].value("travel_deg", 0.0) : 0.0;
            if (travel >= 120.0 && travel <= 240.0) return;
            std::this_thread::sleep_for(100ms);
        }
        FAIL("no sweep reached mid-way within " << timeout.count() << " ms");
    }

private:
    void step() {
        REQUIRE(sim_.control("rig set alpha_deg " + std::to_string(truth_deg())).rfind("ok", 0) == 0);
    }

    const r2d::test_support::SimProcess& sim_;
    double base_deg_;
    std::chrono::steady_clock::time_point start_;
};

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

    // 3. Capture while the simulated mount drifts slowly: the online α follows the truth, and
    //    noise and drift alone detect no change.
    r2d::client::ModeRequest capture;
    capture.mode = r2d::client::Mode::capture;
    REQUIRE(client.request(capture).cls == "MODE");
    MountDrift mount(sim, alpha_truth_deg);
    std::vector<json> bias;
    constexpr std::size_t kSweepsBeforeKnock = 1;
    while (bias.size() < kSweepsBeforeKnock) (void)mount.drift_until_bias(client, bias, 120s);
    for (const json& b : bias) {
        INFO(b.dump());
        CHECK(b.at("filter").at("last_change").at("kind") == "calibration");
        CHECK(std::abs(b.at("alpha_deg").get<double>() - mount.truth_deg()) < 0.01);
    }

    // 4. The mount is knocked by +1° in the middle of a sweep: that sweep is rejected as mixed
    //    (never applied part-way), the next one is held, the one after applies the change; then
    //    the online α stays within 0.01° of the drifting truth.
    mount.drift_until_mid_sweep(client, 60s);
    mount.knock(1.0);
    const std::size_t before_knock = bias.size();
    while (bias.size() < before_knock + 3 && std::abs(bias.back().at("alpha_deg").get<double>() - mount.truth_deg()) > 0.01)
        (void)mount.drift_until_bias(client, bias, 120s);
    const std::vector<json> after(bias.begin() + static_cast<std::ptrdiff_t>(before_knock), bias.end());
    INFO("BIAS after the knock: " << json(after).dump());
    REQUIRE_FALSE(after.empty());
    CHECK(after.front().at("verdict") == "rejected");
    CHECK(after.front().at("reason").get<std::string>().rfind("mixed sweep: ", 0) == 0);
    for (const json& b : after)
        if (b.at("changed") == true) CHECK(std::abs(b.at("alpha_deg").get<double>() - mount.truth_deg()) < 0.01);
    CHECK(after.size() <= 3);
    (void)mount.drift_until_bias(client, bias, 120s);
    CHECK(bias.back().at("filter").at("last_change").at("kind") == "confirmed");
    const double online_deg = bias.back().at("alpha_deg").get<double>();
    CHECK(std::abs(online_deg - mount.truth_deg()) < 0.01);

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
    // One entry per BIAS decision, the mixed sweep's and the held one's included.
    CHECK(history.size() >= bias.size());
    CHECK(history.back().at("accepted") == true);
    // Its entries name their sweeps by the ids the BIAS events carried.
    REQUIRE_FALSE(bias.empty());
    CHECK(std::any_of(history.begin(), history.end(),
                      [&](const json& h) { return h.value("sweep", 0) == bias.back().at("sweep"); }));
}
