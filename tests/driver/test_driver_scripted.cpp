// The real driver over the real ReplayTransport, replaying scripted sensor conversations:
// handshake, streaming, every drop path, timeouts, EOF and reconnect, clock mapping and the
// 24-bit wrap.
#include "driver_harness.hpp"
#include "scripted_sensor.hpp"

#include "r2d/common/log.hpp"
#include "r2d/transport/recorder.hpp"
#include "r2d/transport/replay.hpp"

#include <catch2/catch.hpp>

#include <algorithm>

using namespace r2d;
using r2d::test::DriverHarness;
using r2d::test::Script;
using r2d::test::TempPath;
using transport::ReplayPacing;
using transport::ReplayTransport;
using utm30lx::DriverOptions;
using utm30lx::State;

namespace {

constexpr std::int64_t kOffsetNs = 3'600'123'456'789;  // sensor ahead of host by ~1 h
constexpr std::int64_t kScanNs = 25'000'000;
constexpr std::size_t kSteps = 1081;

DriverOptions quick_options() {
    DriverOptions o;
    o.tm_round_trips = 5;
    o.tm_round_trips_grid = 5;
    o.clock_period = std::chrono::milliseconds(0);
    o.backoff_initial = std::chrono::milliseconds(10);
    o.backoff_max = std::chrono::milliseconds(40);
    return o;
}

/// Appends `n` scans 25 ms apart; each block arrives 20 ms after its step 0. Returns the stamps.
std::vector<std::uint32_t> stream(Script& s, const std::string& req, int n, std::uint32_t first_index = 0,
                                  std::int64_t offset_ns = kOffsetNs, const std::vector<int>& corrupt = {}) {
    std::vector<std::uint32_t> stamps;
    for (int k = 0; k < n; ++k) {
        const auto idx = first_index + static_cast<std::uint32_t>(k);
        s.t_ns += kScanNs;
        const std::uint32_t stamp = Script::sensor_ms_at(s.t_ns - 20'000'000, offset_ns);
        const bool bad = std::find(corrupt.begin(), corrupt.end(), k) != corrupt.end();
        s.rx(r2d::test::me_block(req, stamp, r2d::test::scripted_ranges(idx, kSteps),
                                 r2d::test::scripted_intensities(idx, kSteps), bad),
             0);
        if (!bad) stamps.push_back(stamp);
    }
    return stamps;
}

DriverHarness::TransportFactory replay_of(const TempPath& p, ReplayPacing pacing = ReplayPacing::fast) {
    return [&p, pacing](boost::asio::io_context& io) {
        return std::make_unique<ReplayTransport>(io, p.str(), pacing);
    };
}

}  // namespace

TEST_CASE("driver handshake and streaming over a scripted replay", "[driver][replay]") {
    TempPath log("r2d-drv-hs");
    std::vector<std::uint32_t> stamps;
    {
        Script s(log.str());
        s.open();
        const auto req = s.handshake(5, kOffsetNs);
        stamps = stream(s, req, 40);
        s.finish();
    }
    DriverHarness h(replay_of(log), quick_options());
    REQUIRE(h.run(std::chrono::seconds(20)));
    const auto st = h.status();
    // The log ends: a finished replay cannot reopen, so the driver stops rather than retrying.
    CHECK(st.state == State::stopped);
    CHECK(st.identity.vendor == "Hokuyo Automatic Co.,Ltd.");
    CHECK(st.identity.product == "SOKUIKI Sensor TOP-URG UTM-30LX");
    CHECK(st.identity.firmware == "P.1.05(17/Apr./2009)");
    CHECK(st.identity.serial == "00903971");
    CHECK(st.identity.model == "UTM-30LX(Hokuyo Automatic Co.,Ltd.)");
    CHECK(st.identity.sensor_status == "Sensor works well.");
    REQUIRE(st.pp);
    CHECK(st.pp->amax == 1080);
    CHECK(st.pp->ares == 1440);
    CHECK(st.counters.scans_ok == 40);
    CHECK(st.counters.dropped_checksum == 0);
    CHECK(st.counters.garbage_errors == 0);
    CHECK(st.counters.missed_scans == 0);
    CHECK(st.counters.clock_bursts == 1);
    CHECK(st.counters.reconnects == 0);
    CHECK(st.connection == 1);
    REQUIRE(st.clock_valid);
    // The script's round trips are symmetric, so only the millisecond truncation remains.
    CHECK(st.clock_offset_ns <= kOffsetNs + 1);
    CHECK(st.clock_offset_ns >= kOffsetNs - 1'000'000);
    // The driver wrote exactly the recorded conversation.
    auto& rp = h.transport<ReplayTransport>();
    CHECK(rp.stats().write_mismatches == 0);
    CHECK(rp.stats().unexpected_writes == 0);

    REQUIRE(h.scans.size() == 40);
    for (std::size_t k = 0; k < h.scans.size(); ++k) {
        const auto& sc = h.scans[k];
        CHECK(sc.raw_stamp_ms == stamps[k]);
        CHECK(sc.ranges_mm == r2d::test::scripted_ranges(static_cast<std::uint32_t>(k), kSteps));
        CHECK(sc.intensities == r2d::test::scripted_intensities(static_cast<std::uint32_t>(k), kSteps));
        // Step 0 was 20 ms before the block arrived (replay gives the recorded receive time).
        const std::int64_t true_step0 = sc.host_receive_ns - 20'000'000;
        CHECK(std::llabs(sc.host_step0_ns - true_step0) <= 2'000'000);
        if (k > 0) CHECK(sc.host_step0_ns - h.scans[k - 1].host_step0_ns == Approx(kScanNs).margin(1'000'001));
    }
}

TEST_CASE("driver scan carries what is needed to time every ray", "[driver][replay]") {
    TempPath log("r2d-drv-ray");
    {
        Script s(log.str());
        s.open();
        const auto req = s.handshake(5, kOffsetNs);
        stream(s, req, 2);
        s.finish();
    }
    std::vector<utm30lx::Scan> seen;
    DriverHarness h(replay_of(log), quick_options());
    h.on_scan = [&](const utm30lx::Scan& s) { seen.push_back(s); };
    REQUIRE(h.run(std::chrono::seconds(20)));
    REQUIRE(seen.size() == 2);
    const auto& s = seen[0];
    REQUIRE(s.geometry);
    CHECK(s.step_period_ns == Approx(60e9 / (2400.0 * 1440.0)));
    CHECK(s.start_step == 0);
    CHECK(s.end_step == 1080);
    CHECK(s.ray_host_ns(0) == s.host_step0_ns);
    CHECK(s.ray_host_ns(1080) - s.host_step0_ns == Approx(18'750'000).margin(2));
    CHECK(s.ray_angle_rad(540) == Approx(0.0).margin(1e-12));
    CHECK(s.ray_angle_rad(0) == Approx(-135.0 * M_PI / 180.0));
    CHECK(s.ranges_mm.size() == kSteps);
    CHECK(s.intensities.size() == kSteps);
}

TEST_CASE("driver drops and counts a scan with a bad checksum and keeps streaming", "[driver][replay]") {
    TempPath log("r2d-drv-cks");
    {
        Script s(log.str());
        s.open();
        const auto req = s.handshake(5, kOffsetNs);
        stream(s, req, 20, 0, kOffsetNs, {3, 11});
        s.finish();
    }
    DriverHarness h(replay_of(log), quick_options());
    REQUIRE(h.run(std::chrono::seconds(20)));
    const auto st = h.status();
    CHECK(st.counters.dropped_checksum == 2);
    CHECK(st.counters.scans_ok == 18);
    // Each dropped scan leaves a one-period gap in the delivered stamps.
    CHECK(st.counters.missed_scans == 2);
    // The only loss is the end of the log itself, seen as end of stream.
    CHECK(st.counters.connection_losses == 1);
    CHECK(st.counters.reconnects == 0);
}

TEST_CASE("driver counts garbage, status blocks and stuck stamps without losing the stream", "[driver][replay]") {
    TempPath log("r2d-drv-faults");
    {
        Script s(log.str());
        s.open();
        const auto req = s.handshake(5, kOffsetNs);
        stream(s, req, 3, 0);
        s.rx("#garbage!\n", 1'000'000);                      // a line that is no echo
        stream(s, req, 3, 3);
        const std::string echo = scip::data_block_echo(req, 0);
        s.rx(r2d::test::status_block(echo, '5', '0'), 1'000'000);  // hardware trouble
        s.rx(r2d::test::status_block(echo, '5', '3'), 1'000'000);
        s.rx(r2d::test::status_block(echo, '9', '8'), 1'000'000);  // recovered
        s.rx(r2d::test::status_block(echo, '2', '1'), 1'000'000);  // stopped to verify an error
        // A frozen timer: the same stamp twice.
        s.t_ns += kScanNs;
        const std::uint32_t stuck = Script::sensor_ms_at(s.t_ns, kOffsetNs);
        for (int i = 0; i < 2; ++i)
            s.rx(r2d::test::me_block(req, stuck, r2d::test::scripted_ranges(9, kSteps),
                                     r2d::test::scripted_intensities(9, kSteps)), 1'000'000);
        s.finish();
    }
    r2d::log::Capture capture;
    DriverHarness h(replay_of(log), quick_options());
    REQUIRE(h.run(std::chrono::seconds(20)));
    const auto st = h.status();
    CHECK(st.counters.garbage_errors == 1);
    CHECK(st.counters.hw_fault_blocks == 2);
    CHECK(st.counters.recovery_blocks == 1);
    CHECK(st.counters.other_status_blocks == 1);
    CHECK(st.counters.stuck_stamps == 1);
    CHECK(st.counters.scans_ok == 7);
    CHECK(st.counters.connection_losses == 1);  // the end of the log
    CHECK(st.counters.reconnects == 0);
    // Logged, and the repeated hardware status throttled to one line.
    CHECK(capture.count("status 50", r2d::log::Level::warn) == 1);
    CHECK(capture.count("status 53", r2d::log::Level::warn) == 0);
    CHECK(capture.count("repeated", r2d::log::Level::warn) == 1);
}

TEST_CASE("driver drains a stream left running by a previous client", "[driver][replay]") {
    TempPath log("r2d-drv-drain");
    {
        Script s(log.str());
        s.open();
        // Half a block, then two whole blocks, then the QT reply.
        const std::string old_req = "MD0000108001000";
        std::string prefix = r2d::test::me_block("ME0000108001000", 1234,
                                                 r2d::test::scripted_ranges(1, kSteps),
                                                 r2d::test::scripted_intensities(1, kSteps));
        prefix = prefix.substr(prefix.size() / 2);
        prefix += r2d::test::me_block("ME0000108001000", 1259, r2d::test::scripted_ranges(2, kSteps),
                                      r2d::test::scripted_intensities(2, kSteps));
        const auto req = s.handshake(5, kOffsetNs, prefix);
        stream(s, req, 5);
        s.finish();
    }
    DriverHarness h(replay_of(log), quick_options());
    REQUIRE(h.run(std::chrono::seconds(20)));
    const auto st = h.status();
    CHECK(st.counters.scans_ok == 5);  // the drained blocks are not delivered
    CHECK(st.counters.garbage_errors == 0);
    CHECK(st.counters.dropped_malformed == 0);
    CHECK(st.counters.handshake_failures == 0);
}

TEST_CASE("driver accepts the II checksum variant and reports a STAT that is not well", "[driver][replay]") {
    TempPath log("r2d-drv-ii");
    {
        Script s(log.str());
        s.open();
        const auto req = s.handshake(5, kOffsetNs, {}, r2d::test::ii_reply("Trouble!! Error No. =[00->33]", true));
        stream(s, req, 3);
        s.finish();
    }
    r2d::log::Capture capture;
    r2d::log::set_level(r2d::log::Level::debug);
    DriverHarness h(replay_of(log), quick_options());
    REQUIRE(h.run(std::chrono::seconds(20)));
    r2d::log::set_level(r2d::log::Level::info);
    const auto st = h.status();
    CHECK(st.counters.info_checksum_variants == 1);
    CHECK(st.identity.sensor_status == "Trouble!! Error No. =[00->33]");
    CHECK(capture.count("Trouble!!", r2d::log::Level::warn) == 1);
    CHECK(capture.count("SCSP", r2d::log::Level::debug) == 1);
    CHECK(st.counters.scans_ok == 3);
}

TEST_CASE("driver leaves time-adjust mode when QT is refused", "[driver][replay]") {
    TempPath log("r2d-drv-tm");
    {
        Script s(log.str());
        s.open();
        s.tx("\nQT\n");
        s.rx(r2d::test::status_block("QT", '0', 'E'));
        s.tx("TM2\n");
        s.rx("TM2\n00P\n\n");
        s.tx("QT\n");
        // From here on the usual handshake, minus its first QT.
        s.rx("QT\n00P\n\n");
        s.tx("VV\n");
        s.rx(r2d::test::vv_reply());
        s.tx("PP\n");
        s.rx(r2d::test::pp_reply());
        s.tx("II\n");
        s.rx(r2d::test::ii_reply());
        s.tx("TM0\n");
        s.rx("TM0\n00P\n\n");
        for (int i = 0; i < 5; ++i) {
            s.tx("TM1\n");
            s.rx(r2d::test::tm1_reply(Script::sensor_ms_at(s.t_ns + 500'000, kOffsetNs)), 1'000'000);
        }
        s.tx("TM2\n");
        s.rx("TM2\n00P\n\n");
        s.tx("ME0000108001000\n");
        s.rx("ME0000108001000\n00P\n\n");
        stream(s, "ME0000108001000", 4);
        s.finish();
    }
    DriverHarness h(replay_of(log), quick_options());
    REQUIRE(h.run(std::chrono::seconds(20)));
    CHECK(h.status().counters.scans_ok == 4);
    CHECK(h.transport<ReplayTransport>().stats().write_mismatches == 0);
}

TEST_CASE("driver reconnects after end of stream and resumes streaming", "[driver][replay]") {
    TempPath log("r2d-drv-eof");
    {
        Script s(log.str());
        s.open();
        auto req = s.handshake(5, kOffsetNs);
        stream(s, req, 5);
        s.close("Input/output error");  // the pty master went away
        s.t_ns += 300'000'000;
        s.open();
        req = s.handshake(5, kOffsetNs + 7'000'000'000);  // a re-plugged unit: another timer
        stream(s, req, 6, 5, kOffsetNs + 7'000'000'000);
        s.finish();
    }
    DriverHarness h(replay_of(log), quick_options());
    REQUIRE(h.run(std::chrono::seconds(20)));
    const auto st = h.status();
    CHECK(st.counters.scans_ok == 11);
    CHECK(st.counters.connection_losses == 2);  // the recorded EIO, then the end of the log
    CHECK(st.counters.reconnects == 1);
    CHECK(st.counters.missed_scans == 0);
    CHECK(st.connection == 2);
    CHECK(st.clock_offset_ns >= kOffsetNs + 7'000'000'000 - 1'000'000);
    CHECK(std::count(h.states.begin(), h.states.end(), State::backoff) >= 1);
    REQUIRE(h.scans.size() == 11);
    CHECK(h.scans[4].connection == 1);
    CHECK(h.scans[5].connection == 2);
    // The clock model was rebuilt for the new unit: host times continue, sensor stamps jumped.
    CHECK(h.scans[5].host_step0_ns > h.scans[4].host_step0_ns);
    CHECK(h.scans[5].host_step0_ns - h.scans[4].host_step0_ns < 2'000'000'000);
}

TEST_CASE("driver times out a silent stream and reconnects", "[driver][replay][timeout]") {
    TempPath log("r2d-drv-timeout");
    {
        Script s(log.str());
        s.open();
        auto req = s.handshake(5, kOffsetNs);
        stream(s, req, 4);
        s.t_ns += 1'500'000'000;  // the sensor stalls for 1.5 s
        stream(s, req, 4, 4);    // (never delivered: the driver gave up on this connection)
        s.close("closed by host");
        s.open();
        req = s.handshake(5, kOffsetNs);
        stream(s, req, 4, 8);
        s.finish();
    }
    auto opts = quick_options();
    opts.stream_timeout = std::chrono::milliseconds(300);
    // Paced replay: the stall really lasts 1.5 s, so the driver's watchdog sees it.
    DriverHarness h(replay_of(log, ReplayPacing::recorded), opts);
    REQUIRE(h.run(std::chrono::seconds(30)));
    const auto st = h.status();
    CHECK(st.counters.timeouts == 1);
    CHECK(st.counters.connection_losses == 2);  // the timeout, then the end of the log
    CHECK(st.counters.reconnects == 1);
    CHECK(st.counters.scans_ok == 8);
    REQUIRE(h.scans.size() == 8);
    CHECK(h.scans[3].ranges_mm == r2d::test::scripted_ranges(3, kSteps));
    CHECK(h.scans[4].ranges_mm == r2d::test::scripted_ranges(8, kSteps));
}

TEST_CASE("driver gives up a handshake whose reply never comes", "[driver][replay][timeout]") {
    TempPath log("r2d-drv-nohs");
    {
        Script s(log.str());
        s.open();
        s.tx("\nQT\n");
        s.rx("QT\n00P\n\n");
        s.tx("VV\n");  // no reply
        s.rx("", 2'000'000'000);
        s.finish();
    }
    auto opts = quick_options();
    opts.request_timeout = std::chrono::milliseconds(200);
    r2d::log::Capture capture;
    DriverHarness h(replay_of(log, ReplayPacing::recorded), opts);
    REQUIRE(h.run(std::chrono::seconds(20)));
    const auto st = h.status();
    CHECK(st.counters.timeouts == 1);
    CHECK(st.counters.handshake_failures == 1);
    CHECK(st.counters.connection_losses == 0);
    CHECK(capture.count("timeout waiting for the VV reply", r2d::log::Level::warn) == 1);
    // Then the replay has no connection left: the driver stops, saying so.
    CHECK(st.state == State::stopped);
    CHECK(st.last_error.find("end of replay") != std::string::npos);
}

TEST_CASE("driver extends stamps across the 24-bit wrap", "[driver][replay][clock]") {
    TempPath log("r2d-drv-wrap");
    // Place the sensor timer 300 ms before its wrap at the end of the handshake.
    const std::int64_t t_hs_end = 1'000'000'000'000 + 30'000'000;  // the script's start + ~handshake
    const std::int64_t wrap_ns = static_cast<std::int64_t>(scip::kTimestampModulus) * 1'000'000;
    const std::int64_t offset = wrap_ns - t_hs_end - 300'000'000 + 7 * wrap_ns;
    {
        Script s(log.str());
        s.open();
        const auto req = s.handshake(5, offset);
        stream(s, req, 30, 0, offset);
        s.finish();
    }
    DriverHarness h(replay_of(log), quick_options());
    REQUIRE(h.run(std::chrono::seconds(20)));
    const auto st = h.status();
    CHECK(st.counters.scans_ok == 30);
    CHECK(st.counters.missed_scans == 0);
    REQUIRE(h.scans.size() == 30);
    bool wrapped = false;
    for (std::size_t k = 1; k < h.scans.size(); ++k) {
        if (h.scans[k].raw_stamp_ms < h.scans[k - 1].raw_stamp_ms) wrapped = true;
        CHECK(h.scans[k].stamp_ms > h.scans[k - 1].stamp_ms);
        CHECK(h.scans[k].host_step0_ns - h.scans[k - 1].host_step0_ns == Approx(kScanNs).margin(1'000'001));
        CHECK(std::llabs(h.scans[k].host_step0_ns - (h.scans[k].host_receive_ns - 20'000'000)) <= 2'000'000);
    }
    CHECK(wrapped);
}

TEST_CASE("driver re-estimates the clock periodically, pausing the stream", "[driver][replay][clock]") {
    // Each TM1 reply of the re-estimation arrives this long after its request: quickly, or
    // beyond the clock model's max_rtt_ns (100 ms), when the burst is rejected and the first
    // estimate kept.
    const auto [tm1_reply_after_ns, accepted] =
        GENERATE(table<std::int64_t, bool>({{1'000'000, true}, {150'000'000, false}}));
    TempPath log("r2d-drv-reest");
    std::int64_t offset2 = kOffsetNs + 2'000'000;  // the sensor clock moved 2 ms ahead meanwhile
    {
        Script s(log.str());
        s.open();
        const auto req = s.handshake(5, kOffsetNs);
        // The burst ended at the TM2 reply; the ME ack follows 0.6 ms later and scan k at
        // +25 k ms, so scan 40 is the first at least 1 s after the burst: it triggers the pause.
        stream(s, req, 40);
        // The driver pauses: QT (one more block in flight), TM burst, restart.
        s.tx("QT\n");
        s.t_ns += kScanNs;
        s.rx(r2d::test::me_block(req, Script::sensor_ms_at(s.t_ns - 20'000'000, kOffsetNs),
                                 r2d::test::scripted_ranges(40, kSteps), r2d::test::scripted_intensities(40, kSteps)),
             0);
        s.rx("QT\n00P\n\n");
        s.tx("TM0\n");
        s.rx("TM0\n00P\n\n");
        for (int i = 0; i < 5; ++i) {
            s.tx("TM1\n", 200'000);
            s.rx(r2d::test::tm1_reply(Script::sensor_ms_at(s.t_ns + tm1_reply_after_ns / 2, offset2)), tm1_reply_after_ns);
        }
        s.tx("TM2\n");
        s.rx("TM2\n00P\n\n");
        s.tx(req + "\n");
        s.rx(req + "\n00P\n\n");
        stream(s, req, 5, 41, offset2);
        s.finish();
    }
    auto opts = quick_options();
    opts.clock_period = std::chrono::milliseconds(1000);
    DriverHarness h(replay_of(log), opts);
    REQUIRE(h.run(std::chrono::seconds(20)));
    const auto st = h.status();
    CHECK(h.transport<ReplayTransport>().stats().write_mismatches == 0);
    CHECK(h.transport<ReplayTransport>().stats().unexpected_writes == 0);
    CHECK(st.counters.clock_bursts == (accepted ? 2u : 1u));
    CHECK(st.counters.clock_bursts_rejected == (accepted ? 0u : 1u));
    CHECK(st.counters.scans_ok == 46);  // 40, one in flight before the QT reply, 5 after the restart
    CHECK(st.counters.missed_scans == 0);  // the pause is not a gap
    const std::int64_t expected_offset_ns = accepted ? offset2 : kOffsetNs;
    CHECK(st.clock_offset_ns >= expected_offset_ns - 1'000'000);
    CHECK(st.clock_offset_ns <= expected_offset_ns);
}

TEST_CASE("recorder output replays to the same decoded scans", "[driver][replay][recorder]") {
    TempPath script_log("r2d-drv-rec-src");
    TempPath recorded("r2d-drv-rec-out");
    {
        Script s(script_log.str());
        s.open();
        auto req = s.handshake(5, kOffsetNs);
        stream(s, req, 10, 0, kOffsetNs, {4});
        s.close();
        s.open();
        req = s.handshake(5, kOffsetNs);
        stream(s, req, 5, 10);
        s.finish();
    }
    std::vector<r2d::test::ScanRecord> first;
    utm30lx::Counters first_counters;
    {
        DriverHarness h([&](boost::asio::io_context& io) {
            return std::make_unique<transport::Recorder>(std::make_unique<ReplayTransport>(io, script_log.str()),
                                                         recorded.str());
        }, quick_options());
        REQUIRE(h.run(std::chrono::seconds(20)));
        REQUIRE(h.transport<transport::Recorder>().log_ok());
        first = h.scans;
        first_counters = h.status().counters;
    }
    DriverHarness h(replay_of(recorded), quick_options());
    REQUIRE(h.run(std::chrono::seconds(20)));
    CHECK(first.size() == 14);
    CHECK(h.scans == first);  // stamps, host times, ranges, intensities, connection numbers
    CHECK(h.status().counters.dropped_checksum == first_counters.dropped_checksum);
    CHECK(h.status().counters.reconnects == first_counters.reconnects);
    CHECK(h.transport<ReplayTransport>().stats().write_mismatches == 0);
}

TEST_CASE("driver refuses invalid options and reports why", "[driver]") {
    TempPath log("r2d-drv-opts");
    { Script s(log.str()); s.finish(); }
    auto opts = quick_options();
    opts.scan_command = scip::Command::gd;
    DriverHarness h(replay_of(log), opts);
    REQUIRE(h.run(std::chrono::seconds(5)));
    CHECK(h.status().state == State::stopped);
    CHECK(h.status().last_error.find("ME or MD") != std::string::npos);
    opts = quick_options();
    opts.interval = 12;
    CHECK_FALSE(utm30lx::validate(opts).has_value());
    CHECK(utm30lx::validate(quick_options()).has_value());
}

TEST_CASE("driver reports an unreadable replay file as a stop with the path", "[driver][replay]") {
    DriverHarness h([](boost::asio::io_context& io) {
        return std::make_unique<ReplayTransport>(io, "/nonexistent/dir/x.r2dlog");
    }, quick_options());
    REQUIRE(h.run(std::chrono::seconds(5)));
    const auto st = h.status();
    CHECK(st.state == State::stopped);
    CHECK(st.counters.open_failures == 1);
    CHECK(st.last_error.find("/nonexistent/dir/x.r2dlog") != std::string::npos);
}

TEST_CASE("driver streams MD with clusters and can read the stamp as the sensor's rear", "[driver][replay]") {
    TempPath log("r2d-drv-md");
    const std::string req = "MD0000108003000";  // all steps, cluster 3, no intensity
    constexpr std::size_t values = (kSteps + 2) / 3;
    std::vector<std::uint32_t> stamps;
    {
        Script s(log.str());
        s.open();
        s.handshake(5, kOffsetNs, {}, r2d::test::ii_reply(), req);
        for (std::uint32_t k = 0; k < 3; ++k) {
            s.t_ns += kScanNs;
            stamps.push_back(Script::sensor_ms_at(s.t_ns - 20'000'000, kOffsetNs));
            s.rx(r2d::test::me_block(req, stamps.back(), r2d::test::scripted_ranges(k, values), {}), 0);
        }
        s.finish();
    }
    auto opts = quick_options();
    opts.scan_command = scip::Command::md;
    opts.cluster = 3;
    std::vector<utm30lx::Scan> seen;
    DriverHarness h(replay_of(log), opts);
    h.on_scan = [&](const utm30lx::Scan& s) { seen.push_back(s); };
    REQUIRE(h.run(std::chrono::seconds(20)));
    CHECK(h.transport<ReplayTransport>().stats().write_mismatches == 0);
    REQUIRE(seen.size() == 3);
    CHECK(seen[0].command == scip::Command::md);
    CHECK(seen[0].cluster == 3);
    CHECK(seen[0].ranges_mm == r2d::test::scripted_ranges(0, values));
    CHECK(seen[0].intensities.empty());
    // Value i covers steps 3i..3i+2: it is timed and aimed at the middle one.
    CHECK(seen[0].step_of(10) == Approx(31.0));
    CHECK(seen[0].ray_host_ns(10) - seen[0].host_step0_ns == Approx(31 * 60e9 / (2400.0 * 1440.0)).margin(1));

    // The same bytes with the stamp read as the rear (-180 deg): step 0 is 3.125 ms later.
    opts.stamp_at_rear = true;
    std::vector<utm30lx::Scan> rear;
    DriverHarness h2(replay_of(log), opts);
    h2.on_scan = [&](const utm30lx::Scan& s) { rear.push_back(s); };
    REQUIRE(h2.run(std::chrono::seconds(20)));
    REQUIRE(rear.size() == 3);
    CHECK(rear[0].host_step0_ns - seen[0].host_step0_ns == 3'125'000);
}

TEST_CASE("driver refuses a step range outside the sensor's and says so", "[driver][replay]") {
    TempPath log("r2d-drv-range");
    {
        Script s(log.str());
        s.open();
        s.tx("\nQT\n");
        s.rx("QT\n00P\n\n");
        s.tx("VV\n");
        s.rx(r2d::test::vv_reply());
        s.tx("PP\n");
        s.rx(r2d::test::pp_reply(1080));
        s.finish();
    }
    auto opts = quick_options();
    opts.end_step = 1100;  // a "Sample" unit's range on a unit with AMAX 1080
    DriverHarness h(replay_of(log), opts);
    r2d::log::Capture capture;
    REQUIRE(h.run(std::chrono::seconds(20)));
    CHECK(h.status().counters.handshake_failures == 1);
    CHECK(capture.count("outside the sensor's 0..1080", r2d::log::Level::warn) == 1);
}

TEST_CASE("driver stops on request with QT and can start again", "[driver][replay]") {
    TempPath log("r2d-drv-restart");
    {
        Script s(log.str());
        s.open();
        auto req = s.handshake(5, kOffsetNs);
        stream(s, req, 5);
        s.tx("QT\n");  // what stop() sends
        s.close("closed by host");
        s.open();
        req = s.handshake(5, kOffsetNs);
        stream(s, req, 5, 5);
        s.finish();
    }
    DriverHarness h(replay_of(log), quick_options());
    REQUIRE(h.run(std::chrono::seconds(20), [&] { return h.status().counters.scans_ok >= 5; }));
    h.driver().stop();
    CHECK(h.status().state == State::absent);
    REQUIRE(h.run_more(std::chrono::milliseconds(200)) == false);  // nothing happens while stopped
    CHECK(h.status().counters.scans_ok == 5);
    REQUIRE(h.run(std::chrono::seconds(20)));  // to the end of the log
    const auto st = h.status();
    CHECK(st.connection == 2);
    CHECK(st.counters.scans_ok == 10);
    CHECK(st.counters.connection_losses == 1);  // only the end of the log: stop() is no loss
    CHECK(st.counters.reconnects == 0);
    CHECK(h.transport<ReplayTransport>().stats().write_mismatches == 0);
    CHECK(h.transport<ReplayTransport>().stats().unexpected_writes == 0);
    CHECK(h.scans.back().ranges_mm == r2d::test::scripted_ranges(9, kSteps));
}

TEST_CASE("retry_now skips the backoff wait, and does nothing outside backoff", "[driver][replay][retry_now]") {
    TempPath log("r2d-drv-retry-now");
    {
        Script s(log.str());
        s.open();
        auto req = s.handshake(5, kOffsetNs);
        stream(s, req, 5);
        s.close("Input/output error");  // unplugged
        s.open();
        req = s.handshake(5, kOffsetNs);
        stream(s, req, 6, 5);
        s.finish();
    }
    DriverOptions o = quick_options();
    // A wait this long would outlast every run limit below: only retry_now() can end it.
    o.backoff_initial = std::chrono::seconds(120);
    o.backoff_max = std::chrono::seconds(120);
    DriverHarness h(replay_of(log), o);

    CHECK_FALSE(h.driver().retry_now());  // not started: stays absent
    CHECK(h.status().state == State::absent);

    bool retried_while_streaming = true;
    State state_at_retry = State::absent;
    h.on_scan = [&](const utm30lx::Scan& scan) {
        if (scan.seq == 2) {
            state_at_retry = h.status().state;
            retried_while_streaming = h.driver().retry_now();
        }
    };
    REQUIRE(h.run(std::chrono::seconds(20), [&] { return h.status().state == State::backoff; }));
    CHECK(state_at_retry == State::streaming);
    CHECK_FALSE(retried_while_streaming);
    CHECK(h.status().connection == 1);
    CHECK(h.status().counters.scans_ok == 5);

    // Still waiting after a while: the backoff is real.
    h.run_more(std::chrono::milliseconds(300));
    CHECK(h.status().state == State::backoff);
    CHECK(h.status().connection == 1);

    REQUIRE(h.driver().retry_now());
    CHECK(h.status().state == State::opening);
    CHECK_FALSE(h.driver().retry_now());  // an open is in progress: no second one
    REQUIRE(h.run_more(std::chrono::seconds(20), [&] { return h.status().counters.scans_ok == 11; }));
    const auto st = h.status();
    CHECK(st.connection == 2);
    CHECK(st.counters.reconnects == 1);
    CHECK(st.counters.open_failures == 0);
    CHECK(h.transport<ReplayTransport>().stats().write_mismatches == 0);
    CHECK(h.transport<ReplayTransport>().stats().unexpected_writes == 0);
}
