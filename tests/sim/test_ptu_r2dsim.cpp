// The PTU inside r2dsim, end to end with plain POSIX clients: banner, pty and TCP, the ready
// line's ptu fields, `ptu ...` control requests and the truth file.
#include "posix_client.hpp"

#include "support/sim_process.hpp"

#include "r2d/sim/config.hpp"

#include <nlohmann/json.hpp>

#include <ctime>
#include <fstream>

using namespace r2d::sim::test;
using r2d::test_support::SimProcess;

namespace {

std::int64_t monotonic_ns() {
    timespec ts{};
    ::clock_gettime(CLOCK_MONOTONIC, &ts);
    return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

}  // namespace

TEST_CASE("r2dsim ptu: TCP banner, commands, pty, control requests, truth file", "[sim][ptu][r2dsim]") {
    TempDir dir;
    const std::string ctl = dir.file("ctl"), link = dir.file("ptu"), truth = dir.file("ptu.jsonl");
    SimProcess sim(R2DSIM_PATH, {"--tcp", "127.0.0.1:0", "--control", ctl, "--ptu-tcp", "127.0.0.1:0", "--ptu-pty",
                                 link, "--ptu-truth", truth, "--log-level", "warn"});
    const auto& ready = sim.ready();
    REQUIRE_FALSE(ready.field("ptu_tcp").empty());
    CHECK(ready.field("ptu_pty") == link);
    CHECK(ready.text.find(" ptu_tcp=") > ready.text.find(" control="));  // after the existing fields

    // TCP: the banner arrives within 0.6 s; a line with PAN-TILT, the last with Initializing...
    Fd tcp(tcp_connect(ready.port("ptu_tcp")));
    REQUIRE(tcp.fd >= 0);
    const auto t0 = std::chrono::steady_clock::now();
    const std::string banner = read_until(tcp.fd, "Initializing...\r\n", 5000);
    const auto banner_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    CHECK(banner.find("PAN-TILT") != std::string::npos);
    CHECK(banner.find('*') != std::string::npos);
    REQUIRE(banner.size() >= 17);
    CHECK(banner.substr(banner.size() - 17) == "Initializing...\r\n");
    WARN("banner took " << banner_s << " s");  // < 0.6 s at 9600 baud; not asserted (loaded hosts)
    // The network interface starts with echo off, and a reply comes whole, in one segment.
    write_all(tcp.fd, "PP\r");
    const ReadResult whole = read_once(tcp.fd, 3000);
    CHECK(whole.bytes == "\n* Current Pan position is 0\r\n");
    write_all(tcp.fd, "ED ");
    CHECK(read_until(tcp.fd, "\r\n") == "*\r\n");
    write_all(tcp.fd, "FT PR\r");
    CHECK(read_until(tcp.fd, "23.142857\r\n") == "*\r\n\n* 23.142857\r\n");
    // One client at a time: a second connection is closed at once.
    Fd second(tcp_connect(ready.port("ptu_tcp")));
    if (second.fd >= 0) CHECK(read_once(second.fd, 3000).eof);

    // The pty: the power-up text went out before anybody had the port open, and the unit's own
    // messages while it was closed are gone too: a program that opens it now reads nothing old.
    // (A program that opens the port while the unit is still sending receives the rest: wait for
    // the 46 bytes of power-up text and the 4 of the limit event to cross the 9600-baud line.)
    REQUIRE(eventually([&] { return exists(link); }));
    CHECK(control(ctl, "ptu limit_event T") == "ok");
    CHECK(read_until(tcp.fd, "!T\r\n") == "!T\r\n");
    std::this_thread::sleep_for(std::chrono::milliseconds(150));
    Fd pty(open_tty(link));
    REQUIRE(pty.fd >= 0);
    CHECK(read_once(pty.fd, 300).timed_out);
    // Its own modes: echo still on, terse from the TCP client's FT not applied here.
    write_all(pty.fd, "PS2000 PP200 ");
    CHECK(read_until(pty.fd, "PP200 *\r\n") == "PS2000 *\r\nPP200 *\r\n");
    write_all(pty.fd, "ED FT ");
    CHECK(read_until(pty.fd, "*\r\n*\r\n") == "ED *\r\n*\r\n");
    // A reply the program never read is not kept for the next one to open the port.
    write_all(pty.fd, "PR ");
    pty.reset();
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    pty.reset(open_tty(link));
    REQUIRE(pty.fd >= 0);
    CHECK(read_once(pty.fd, 300).timed_out);

    // Control requests.
    CHECK(control(ctl, "ptu garbage 10") == "ok");
    CHECK(read_until(pty.fd, "\r\n").size() == 12);
    CHECK(control(ctl, "ptu limit_event P") == "ok");
    CHECK(read_until(pty.fd, "!P\r\n") == "!P\r\n");
    CHECK(control(ctl, "ptu lost_reply 1") == "ok");
    write_all(pty.fd, "PP ");
    CHECK(read_once(pty.fd, 300).timed_out);
    CHECK(control(ctl, "ptu clear") == "ok");
    CHECK(control(ctl, "ptu stall 200") == "ok");
    CHECK(control(ctl, "ptu lost_reply 2").rfind("error: ", 0) == 0);
    CHECK(control(ctl, "ptu late_reply 0 100").rfind("error: ptu late_reply: expected a reply count", 0) == 0);
    CHECK(control(ctl, "ptu late_reply 2 0").rfind("error: ptu late_reply: expected milliseconds", 0) == 0);
    CHECK(control(ctl, "ptu late_reply 2").rfind("error: ", 0) == 0);
    CHECK(control(ctl, "ptu limit_event X").rfind("error: ", 0) == 0);
    CHECK(control(ctl, "ptu bogus").rfind("error: ", 0) == 0);
    const std::string stats = control(ctl, "ptu stats");
    REQUIRE(stats.rfind("ok ", 0) == 0);
    const auto j = nlohmann::json::parse(stats.substr(3));
    CHECK(j["commands"] == 10);
    CHECK(j["replies_lost"] == 1);
    CHECK(j["garbage_bytes"] == 12);
    CHECK(j["stalls"] == 1);
    CHECK(j["unplugs"] == 0);
    CHECK(j["limit_events"] == 2);
    CHECK(j["clients"] == 2);
    // The UTM's own requests still work beside them.
    CHECK(control(ctl, "stats").rfind("ok {\"scans_sent\"", 0) == 0);

    // Unplug: both links go, then come back (the pty at the same link, TCP with a new banner).
    CHECK(control(ctl, "ptu unplug 300") == "ok");
    CHECK(eventually([&] { return read_once(tcp.fd, 100).eof; }, 5000));  // after the bytes it had not read
    REQUIRE(eventually([&] { return exists(link); }, 5000));
    Fd again(tcp_connect(ready.port("ptu_tcp")));
    REQUIRE(again.fd >= 0);
    CHECK(read_until(again.fd, "Initializing...\r\n", 5000).find("PAN-TILT") != std::string::npos);
    CHECK(nlohmann::json::parse(control(ctl, "ptu stats").substr(3))["unplugs"] == 1);

    // The truth file: one line per 5 ms of simulated time, host_ns on CLOCK_MONOTONIC.
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    const std::int64_t host_now = monotonic_ns();
    sim.stop();
    std::ifstream in(truth);
    std::string line, last;
    std::size_t lines = 0;
    std::int64_t prev_host = 0;
    bool steps_ok = true;
    while (std::getline(in, line)) {
        const auto t = nlohmann::json::parse(line);
        const std::int64_t h = t["host_ns"];
        if (lines > 0 && h - prev_host != 5'000'000) steps_ok = false;
        prev_host = h;
        last = line;
        ++lines;
    }
    CHECK(steps_ok);
    CHECK(lines > 50);
    const auto t = nlohmann::json::parse(last);
    for (const char* k : {"host_ns", "pan_counts", "tilt_counts", "pan_rad", "tilt_rad", "pan_vel_pos_per_s",
                          "tilt_vel_pos_per_s"})
        CHECK(t.contains(k));
    CHECK(std::abs(static_cast<double>(t["host_ns"].get<std::int64_t>() - host_now)) < 5e9);
    CHECK(t["pan_counts"].get<double>() == Approx(200.0));  // the move ended long ago
    CHECK(t["pan_rad"].get<double>() == Approx(200 * 23.142857 / 3600 * M_PI / 180));
}

TEST_CASE("r2dsim ptu: off by default, ptu requests then get an error", "[sim][ptu][r2dsim]") {
    TempDir dir;
    const std::string ctl = dir.file("ctl");
    SimProcess sim(R2DSIM_PATH, {"--tcp", "127.0.0.1:0", "--control", ctl, "--log-level", "warn"});
    CHECK(sim.ready().field("ptu_tcp").empty());
    CHECK(sim.ready().field("ptu_pty").empty());
    CHECK(control(ctl, "ptu stats").rfind("error: the PTU is not running", 0) == 0);
}

TEST_CASE("ptu config: the [ptu] section, documented in config/sim/rig.toml", "[sim][ptu][config]") {
    auto loaded = r2d::sim::load_config(std::string(R2D_SOURCE_DIR) + "/config/sim/rig.toml");
    if (!loaded) FAIL(loaded.error().message);
    const auto& cfg = *loaded;
    CHECK(cfg.ptu.enabled);
    CHECK(cfg.ptu.tcp == "127.0.0.1:4000");
    CHECK(cfg.ptu.device.baud == 9600.0);
    CHECK(cfg.ptu.device.banner.find("PAN-TILT") != std::string::npos);

    auto bad = r2d::sim::parse_config("[ptu]\nwrap = \"sideways\"\n", "x.toml");
    REQUIRE_FALSE(bad);
    CHECK(bad.error().message.find("x.toml:2:8: key 'ptu.wrap'") == 0);
    auto unknown = r2d::sim::parse_config("[ptu]\npan_sped = 3\n", "x.toml");
    REQUIRE_FALSE(unknown);
    CHECK(unknown.error().message.find("unknown key") != std::string::npos);
    auto ok = r2d::sim::parse_config("seed = 7\n[ptu]\npan_step_mode = \"half\"\nbanner = [\"A PAN-TILT\", \"Initializing...\"]\n", "x.toml");
    REQUIRE(ok);
    const auto& c = *ok;
    CHECK(c.ptu.device.pan.step_mode == r2d::ptu::StepMode::half);
    CHECK(c.ptu.device.banner == "A PAN-TILT\r\nInitializing...\r\n");
    CHECK_FALSE(c.ptu.seed_given);
}
