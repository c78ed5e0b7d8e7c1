// The control protocol, without sockets.
#include "sim_test_util.hpp"

#include "r2d/sim/control.hpp"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

using namespace r2d::sim;
using namespace r2d::sim::test;

TEST_CASE("control requests switch faults and report counters", "[sim][control]") {
    Harness h;
    ControlContext ctx;
    ctx.clients = 1;
    ctx.clients_total = 3;
    ctx.clients_refused = 2;
    ctx.late_wakeups = 2;
    ctx.late_max_ns = 310'000'000;
    ctx.late_recent = {{1'000'000'000, 60'000'000}, {2'000'000'000, 310'000'000}};
    const auto req = [&](std::string_view line) { return handle_control_request(line, h.device, h.now, ctx); };
    CHECK(req("corrupt 0.25") == "ok");
    CHECK(h.device.corrupt_rate() == 0.25);
    CHECK(req("drop 0.001\r") == "ok");
    CHECK(h.device.drop_rate() == 0.001);
    CHECK(req("garbage 10") == "ok");
    CHECK(req("stall 5") == "ok");
    CHECK(req("freeze 5") == "ok");
    CHECK(req("hwfault 55 10") == "ok");
    CHECK(req("trouble on") == "ok");
    CHECK(req("trouble off") == "ok");
    CHECK(req("clear") == "ok");
    CHECK(h.device.corrupt_rate() == 0);
    CHECK(req("unplug 100") == "ok");
    CHECK(req("unplug 100") == "error: already unplugged");
    const std::string stats = req("stats");
    REQUIRE(stats.rfind("ok {", 0) == 0);
    const auto j = nlohmann::json::parse(stats.substr(3));
    for (const char* key : {"scans_sent", "scans_corrupted", "scans_damaged_by_drop", "bytes_dropped", "garbage_bytes",
                            "garbage_bursts", "scans_stalled", "unplugs", "hw_fault_blocks", "clients"})
        CHECK(j.contains(key));
    CHECK(j["garbage_bytes"] == 11);
    CHECK(j["garbage_bursts"] == 1);
    CHECK(j["unplugs"] == 1);
    CHECK(j["clients"] == 1);
    CHECK(j["clients_total"] == 3);
    CHECK(j["late_wakeups"] == 2);
    CHECK(j["late_max_ms"] == 310.0);
    CHECK(j["late_recent"] == nlohmann::json::parse("[[1000000000, 60.0], [2000000000, 310.0]]"));
}

TEST_CASE("bad control requests get an error, never a crash", "[sim][control]") {
    Harness h;
    const ControlContext ctx;
    const char* bad[] = {"", "   ", "nonsense", "corrupt", "corrupt x", "corrupt 1.5", "corrupt -0.1",
                         "corrupt nan", "drop 2", "garbage 0", "garbage 70000", "garbage -1", "stall",
                         "stall 1e3", "stall 99999999999", "unplug -5", "hwfault 10 100", "hwfault 55",
                         "hwfault 98 10", "freeze x", "trouble maybe", "stats now", "clear all",
                         "corrupt 0.1 0.2", "\x01\x02\xff"};
    for (const char* line : bad) {
        INFO(line);
        const std::string reply = handle_control_request(line, h.device, 0, ctx);
        CHECK(reply.rfind("error: ", 0) == 0);
        CHECK(reply.find('\n') == std::string::npos);
    }
    CHECK(handle_control_request(std::string(5000, 'a'), h.device, 0, ctx) == "error: request too long");
    CHECK(h.device.counters().garbage_bursts == 0);
    CHECK(h.device.plugged());
}

TEST_CASE("control: line faults, truncation, missing empty line and the intensity quirk", "[sim][control]") {
    Harness h;
    const ControlContext ctx;
    const auto req = [&](std::string_view line) { return handle_control_request(line, h.device, h.now, ctx); };
    CHECK(req("corrupt_line status 0.5") == "ok");
    CHECK(req("corrupt_line timestamp 0.25") == "ok");
    CHECK(req("corrupt_line info 1") == "ok");
    CHECK(req("corrupt_line data 0.125") == "ok");
    CHECK(h.device.line_corrupt_rate(LineKind::status) == 0.5);
    CHECK(h.device.line_corrupt_rate(LineKind::timestamp) == 0.25);
    CHECK(h.device.line_corrupt_rate(LineKind::info) == 1.0);
    CHECK(h.device.corrupt_rate() == 0.125);  // data is the `corrupt` rate
    CHECK(req("corrupt 0.375") == "ok");
    CHECK(h.device.line_corrupt_rate(LineKind::data) == 0.375);
    CHECK(req("truncate 0.01") == "ok");
    CHECK(h.device.truncate_rate() == 0.01);
    CHECK(req("missing_empty_line 0.02") == "ok");
    CHECK(h.device.missing_empty_line_rate() == 0.02);
    CHECK(req("intensity_quirk on") == "ok");
    CHECK(h.device.intensity_quirk());
    CHECK(req("intensity_quirk off") == "ok");
    CHECK_FALSE(h.device.intensity_quirk());
    CHECK(req("intensity_quirk on") == "ok");
    CHECK(req("clear") == "ok");
    CHECK(h.device.line_corrupt_rate(LineKind::status) == 0.0);
    CHECK(h.device.truncate_rate() == 0.0);
    CHECK_FALSE(h.device.intensity_quirk());

    const char* bad[] = {"corrupt_line", "corrupt_line status", "corrupt_line echo 0.1", "corrupt_line status 2",
                         "corrupt_line 0.1 status", "corrupt_line status 0.1 x", "truncate", "truncate -1",
                         "truncate 0.1 0.2", "missing_empty_line yes", "intensity_quirk", "intensity_quirk 1"};
    for (const char* line : bad) {
        INFO(line);
        CHECK(req(line).rfind("error: usage: ", 0) == 0);
    }
    CHECK(req("corrupt_line echo 0.1") == "error: usage: corrupt_line data|status|timestamp|info RATE (a number from 0 to 1)");

    const auto j = nlohmann::json::parse(req("stats").substr(3));
    for (const char* key : {"status_lines_corrupted", "timestamp_lines_corrupted", "info_lines_corrupted",
                            "scans_truncated", "bytes_truncated", "scans_missing_empty_line",
                            "intensity_requests_refused", "scheduled_faults_applied"}) {
        INFO(key);
        CHECK(j.contains(key));
        CHECK(j[key] == 0);
    }
}

TEST_CASE("control: stats counts the new faults exactly", "[sim][control]") {
    Harness h;
    const ControlContext ctx;
    CHECK(handle_control_request("corrupt_line info 1", h.device, h.now, ctx) == "ok");
    CHECK(handle_control_request("intensity_quirk on", h.device, h.now, ctx) == "ok");
    h.send("VV\n");
    h.send("PP\n");
    h.send("ME0000108001000\n");
    const auto j = nlohmann::json::parse(handle_control_request("stats", h.device, h.now, ctx).substr(3));
    CHECK(j["info_lines_corrupted"] == 2);
    CHECK(j["intensity_requests_refused"] == 1);
    CHECK(j["requests"] == 3);
}
