// r2dlidard end to end on r2dsim's rig with the PTU-D48E in the most different of the plausible
// units the driver's matrix (tests/ptu_driver/test_ptu_matrix.cpp) covers, each with the daemon's
// own configuration for that link:
//   - TCP, echo on at connect, replies paced byte by byte, the banner on every connect;
//   - the pty at 2400 baud, echo on and verbose, the power-up text arriving while the daemon
//     connects (500 ms after the port appears: in its drain or handshake, as its start falls);
//   - TCP, echo off and terse at connect, whole replies, no banner, a few ms of jittered latency.
// Each must reach capture and deliver scans and a complete half sweep, with the PTU ready and no
// timeout, device error or lost connection on the way.
#include "r2dlidard_harness.hpp"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <string>
#include <utility>
#include <vector>

using namespace std::chrono_literals;
using nlohmann::json;
using r2d::client::Message;
using r2d::test::NotifyCollector;
using r2d::test::NotifySocket;
using r2d::test::TempDir;

namespace {

constexpr double kSpeedDegS = 60.0;  // a half sweep in 3 s

struct DaemonVariant {
    const char* name;
    std::vector<std::pair<std::string, std::string>> ptu_keys;  ///< rig.toml's [ptu] keys replaced
    bool pty = false;
    unsigned baud = 9600;
};

}  // namespace

TEST_CASE("r2dlidard captures with the PTU in its most different plausible variants", "[daemon][e2e][matrix]") {
    const DaemonVariant v = GENERATE(values<DaemonVariant>({
        {"tcp: echo on, paced replies, banner on every connect",
         {{"tcp_echo", "true"}, {"tcp_replies", "\"paced\""}, {"banner_on", "\"every_connect\""}}},
        {"pty 2400: echo on, verbose, power-up text while the daemon connects",
         {{"baud", "2400"}, {"echo", "true"}, {"feedback", "\"verbose\""}, {"power_up_text_delay_ms", "500.0"}},
         true, 2400},
        {"tcp: echo off, terse, whole replies, no banner, latency 4 +- 3 ms",
         {{"tcp_echo", "false"}, {"tcp_feedback", "\"terse\""}, {"tcp_replies", "\"whole\""}, {"banner_on", "\"never\""},
          {"latency_ms", "4.0"}, {"latency_jitter_ms", "3.0"}}},
    }));
    INFO(v.name);
    TempDir dir;
    const std::string sim_config = (dir / "rig.toml").string();
    r2d::test::write_plain_file(sim_config, r2d::test::rig_config_with_ptu(R2D_SOURCE_DIR, v.ptu_keys));
    const std::string pty = (dir / "ptu").string();
    auto sim = r2d::test::start_rig_sim(R2DSIM_PATH, R2D_SOURCE_DIR, dir, sim_config,
                                        v.pty ? std::vector<std::string>{"--ptu-pty", pty} : std::vector<std::string>{});

    r2d::test::DaemonSettings settings = r2d::test::settings_for(*sim, dir);
    settings.speed_deg_s = kSpeedDegS;
    settings.start_mode = "capture";
    if (v.pty) {
        settings.ptu_device = pty;
        settings.ptu_baud = v.baud;
    }
    const std::string config_path = (dir / "r2dlidard.toml").string();
    r2d::test::write_plain_file(config_path, r2d::test::daemon_config_text(settings));
    NotifySocket manager(dir / "notify.sock");
    REQUIRE(manager.ok());
    auto daemon = r2d::test::start_daemon(R2DLIDARD_PATH, config_path, manager);
    NotifyCollector notifications(manager);
    REQUIRE(notifications.wait_for("READY=1", 1, 20s));
    auto client = r2d::client::Connection::connect_unix(settings.socket);
    r2d::client::WatchRequest watch;
    watch.events = true;
    watch.scans = true;
    watch.sweeps = true;
    REQUIRE(client.request(watch).cls == "WATCH");

    // Scans with points, then a whole half sweep.
    std::size_t scans = 0, points = 0;
    std::vector<json> ptu_events;
    const auto seen = [&](const Message& m) {
        if (m.cls == "CLOUD" && m.cloud && m.cloud->header.kind == r2d::client::CloudKind::scan) {
            ++scans;
            points += m.cloud->header.count;
        }
        if (m.cls == "DEVICE" && m.json.value("device", "") == "ptu") ptu_events.push_back(m.json);
    };
    const Message half = r2d::test::wait_for(client, 30s, [](const Message& m) {
        return m.cls == "CLOUD" && m.cloud && m.cloud->header.kind == r2d::client::CloudKind::sweep && m.cloud->header.complete;
    }, seen);
    INFO("PTU events: " << json(ptu_events).dump());
    CHECK(half.cloud->header.count > 1000);
    CHECK(scans > 40);
    CHECK(points > 40 * 500);

    const Message status = client.request(r2d::client::StatusRequest{}, 10s);
    REQUIRE(status.cls == "STATUS");
    INFO(status.json.dump());
    CHECK(status.json.at("mode") == "capture");
    const json& ptu = r2d::test::device_status(status.json, "ptu");
    CHECK(ptu.at("state") == "ready");
    CHECK(ptu.at("unit").at("pan_resolution_arcsec").get<double>() == Approx(23.142857));
    CHECK(ptu.at("pan").at("rate_deg_s").get<double>() == Approx(kSpeedDegS).epsilon(0.05));
    const json& c = ptu.at("counters");
    CHECK(c.at("timeouts") == 0);
    CHECK(c.at("device_errors") == 0);
    CHECK(c.at("connection_losses") == 0);
    CHECK(c.at("decode_errors") == 0);
    CHECK(status.json.at("capture").at("sweeps_incomplete") == 0);
    CHECK(c.at("reconnects") == 0);

    const auto stopped = daemon->stop(10s);
    CHECK(stopped.status == r2d::test_support::ExitStatus::exited(0));
}
