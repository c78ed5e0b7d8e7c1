// The simulated PTU-D48E core: exact reply bytes, modes, limits, the trapezoidal motion model,
// continuous pan and velocity mode, line pacing, faults. Reference: ptu-d48e.md §2, §4, §5, §9.
#include "ptu_test_util.hpp"

#include "r2d/ptu/decoder.hpp"

#include <catch2/catch.hpp>

#include <cmath>

using namespace r2d::sim;
using namespace r2d::sim::test;
using r2d::ptu::Axis;

namespace {

/// Echo off, then the requested feedback mode, with the set-up replies discarded.
PtuHarness quiet(bool terse, PtuConfig cfg = fast_ptu_config()) {
    PtuHarness h(std::move(cfg));
    h.send("ED ");
    h.send(terse ? "FT " : "FV ");
    return h;
}

}  // namespace

TEST_CASE("ptu sim: factory defaults are echo on and verbose, delimiters decide the leading LF", "[sim][ptu]") {
    PtuHarness h;
    CHECK(h.send("PP ") == "PP * Current Pan position is 0\r\n");
    CHECK(h.send("pp\r") == "pp\r\n* Current Pan position is 0\r\n");
    CHECK(h.send("Tp\n") == "Tp\n* Current Tilt position is 0\r\n");
    CHECK(h.send("E ") == "E * Echoing ON\r\n");
    CHECK(h.send("F ") == "F * ASCII verbose mode\r\n");
    CHECK(h.send("ED ") == "ED *\r\n");  // echoed: echo was on when it arrived
    CHECK(h.send("E ") == "* Echoing OFF\r\n");
    CHECK(h.send("PP\r") == "\n* Current Pan position is 0\r\n");
    CHECK(h.send("PP\n") == "* Current Pan position is 0\r\n");
    CHECK(h.send("FT ") == "*\r\n");
    CHECK(h.send("F ") == "* ASCII terse mode\r\n");
    CHECK(h.send("PP ") == "* 0\r\n");
    CHECK(h.send("EE ") == "*\r\n");
    CHECK(h.send("PR ") == "PR * 23.142857\r\n");
}

TEST_CASE("ptu sim: a command is answered on the link it came from", "[sim][ptu]") {
    PtuHarness h;
    auto link_bytes = [](const std::vector<PtuChunk>& chunks, PtuLink link) {
        std::string out;
        for (const auto& c : chunks)
            if (c.kind == PtuChunkKind::data && c.link == link) out += c.bytes;
        return out;
    };
    h.device.receive("PP ", h.now, PtuLink::tcp);
    auto chunks = h.chunks(5);
    CHECK(link_bytes(chunks, PtuLink::tcp) == "* Current Pan position is 0\r\n");  // TCP: echo off
    CHECK(link_bytes(chunks, PtuLink::serial).empty());
    CHECK(link_bytes(chunks, PtuLink::both).empty());
    h.device.receive("TP\r", h.now, PtuLink::serial);
    chunks = h.chunks(5);
    CHECK(link_bytes(chunks, PtuLink::serial) == "TP\r\n* Current Tilt position is 0\r\n");
    CHECK(link_bytes(chunks, PtuLink::tcp).empty());
    // Each link has its own modes: ED on the serial line leaves the network interface's alone.
    h.device.receive("EE ", h.now, PtuLink::tcp);
    h.chunks(5);
    h.device.receive("ED ", h.now, PtuLink::serial);
    h.chunks(5);
    h.device.receive("PP ", h.now, PtuLink::serial);
    CHECK(link_bytes(h.chunks(5), PtuLink::serial) == "* Current Pan position is 0\r\n");
    h.device.receive("PP ", h.now, PtuLink::tcp);
    CHECK(link_bytes(h.chunks(5), PtuLink::tcp) == "PP * Current Pan position is 0\r\n");
}

TEST_CASE("ptu sim: several commands in one write and tokens split across writes", "[sim][ptu]") {
    PtuHarness h = quiet(true);
    CHECK(h.send("PR TR  PN ") == "* 23.142857\r\n* 11.571429\r\n* -27067\r\n");
    CHECK(h.send("T") == "");
    CHECK(h.send("X") == "");
    CHECK(h.send(" ") == "* 9333\r\n");
}

TEST_CASE("ptu sim: exact texts of every query, verbose and terse", "[sim][ptu]") {
    struct Row {
        const char* request;
        const char* verbose;
        const char* terse;
    };
    const Row rows[] = {
        {"PP", "* Current Pan position is 0", "* 0"},
        {"TP", "* Current Tilt position is 0", "* 0"},
        {"PO", "* Target Pan position is 0", "* 0"},
        {"TO", "* Target Tilt position is 0", "* 0"},
        {"PR", "* 23.142857 seconds arc per position", "* 23.142857"},
        {"TR", "* 11.571429 seconds arc per position", "* 11.571429"},
        {"PS", "* Target Pan speed is 1000 positions/sec", "* 1000"},
        {"TS", "* Target Tilt speed is 1000 positions/sec", "* 1000"},
        {"PD", "* Current Pan speed is 0 positions/sec", "* 0"},
        {"PA", "* Pan acceleration is 2000 positions/sec/sec", "* 2000"},
        {"TA", "* Tilt acceleration is 2000 positions/sec/sec", "* 2000"},
        {"PB", "* Current Pan base speed is 0 positions/sec", "* 0"},
        {"PU", "* Maximum Pan speed is 12000 positions/sec", "* 12000"},
        {"TU", "* Maximum Tilt speed is 12000 positions/sec", "* 12000"},
        {"PL", "* Minimum Pan speed is 0 positions/sec", "* 0"},
        {"PN", "* Minimum Pan position is -27067", "* -27067"},
        {"PX", "* Maximum Pan position is 27067", "* 27067"},
        {"TN", "* Minimum Tilt position is -27999", "* -27999"},
        {"TX", "* Maximum Tilt position is 9333", "* 9333"},
        {"PNU", "* Minimum Pan position is -27067", "* -27067"},
        {"TXU", "* Maximum Tilt position is 9333", "* 9333"},
        {"L", "* Limit bounds are ENABLED (soft limits enabled)", "* Limit bounds are ENABLED (soft limits enabled)"},
        {"C", "* Independent speed control mode", "* Independent speed control mode"},
        {"PC", "* Continuous pan rotation is DISABLED", "* Continuous pan rotation is DISABLED"},
        {"WP", "* Pan in Eighth step mode", "* Pan in Eighth step mode"},
        {"O", "* 13.2,99,97,104", "* 13.2,99,97,104"},
        {"PH", "* Pan in REGULAR hold power mode", "* Pan in REGULAR hold power mode"},
        {"TM", "* Tilt in REGULAR move power mode", "* Tilt in REGULAR move power mode"},
        {"NI", "* IP: 127.0.0.1", "* IP: 127.0.0.1"},
        {"XYZ", "! Illegal Command Entered", "! Illegal Command Entered"},
    };
    for (const bool terse : {false, true}) {
        PtuHarness h = quiet(terse);
        for (const Row& r : rows) {
            INFO(r.request << (terse ? " terse" : " verbose"));
            CHECK(h.send(std::string(r.request) + " ") == std::string(terse ? r.terse : r.verbose) + "\r\n");
            CHECK(h.send(std::string(r.request) + "\r") == "\n" + std::string(terse ? r.terse : r.verbose) + "\r\n");
        }
    }
}

TEST_CASE("ptu sim: every set command and E-series extra answers *", "[sim][ptu]") {
    PtuHarness h = quiet(true);
    for (const char* cmd : {"PS2000", "TS2000", "PA3000", "TA3000", "PB100", "TB100", "PU4000", "TU4000", "PL0",
                            "PNU-20000", "PXU20000", "TNU-1000", "TXU1000", "LU", "LE", "LD", "CI", "CV", "CI",
                            "PCE", "PCD", "I", "S", "I", "HP", "HT", "H", "CEC", "PHL", "THR", "PML", "TMH",
                            "RPS4000", "RTS4000", "RD", "DS", "WPA", "WTA", "WPE", "WTE", "@(9600,0,F)", "FV", "FT"}) {
        INFO(cmd);
        CHECK(h.send(std::string(cmd) + " ") == "*\r\n");
    }
    CHECK(h.send("PA ") == "* 3000\r\n");
    CHECK(h.send("PNU ") == "* -20000\r\n");
    CHECK(h.send("PH ") == "* Pan in LOW hold power mode\r\n");
    CHECK(h.send("V ").rfind("* Pan-Tilt Controller v3.5.2", 0) == 0);
    CHECK(h.send("RPS ") == "* 4000\r\n");
}

TEST_CASE("ptu sim: limits refuse targets with the exact texts and nothing moves", "[sim][ptu][limits]") {
    PtuHarness h = quiet(false);
    CHECK(h.send("PP30000 ") == "! Maximum allowable Pan position is 27067\r\n");
    CHECK(h.send("PP-30000 ") == "! Minimum allowable Pan position is -27067\r\n");
    CHECK(h.send("TP9334 ") == "! Maximum allowable Tilt position is 9333\r\n");
    CHECK(h.send("TP-28000 ") == "! Minimum allowable Tilt position is -27999\r\n");
    CHECK(h.send("PO30000 ") == "! Maximum allowable Pan position is 27067\r\n");
    h.run(500);
    CHECK(h.device.pan_counts_at(h.now) == 0.0);
    CHECK(h.device.tilt_counts_at(h.now) == 0.0);
    CHECK(h.send("PS12001 ") == "! Pan speed cannot exceed 12000 positions/sec\r\n");
    CHECK(h.send("PS-1 ") == "! Motor speed cannot be less than 0 pos/sec\r\n");
    CHECK(h.send("PU12001 ") == "! Pan speed cannot exceed 12000 positions/sec\r\n");
    CHECK(h.send("PS ") == "* Target Pan speed is 1000 positions/sec\r\n");
    // User limits with LU, and nothing enforced after LD (L then says DISABLED).
    CHECK(h.send("PXU1000 LU ") == "*\r\n*\r\n");
    CHECK(h.send("PX ") == "* Maximum Pan position is 1000\r\n");
    CHECK(h.send("L ") == "* Limit bounds are USER DEFINED (user limits enabled)\r\n");
    CHECK(h.send("PP1001 ") == "! Maximum allowable Pan position is 1000\r\n");
    CHECK(h.send("LD ") == "*\r\n");
    CHECK(h.send("L ") == "* Limit bounds are DISABLED (hard limits only: use care)\r\n");
    CHECK(h.send("PP30000 ") == "*\r\n");
}

TEST_CASE("ptu sim: a trapezoidal move ends at the computed time, PP mid-move is intermediate", "[sim][ptu][motion]") {
    PtuHarness h = quiet(true);
    // 5000 counts at 1000 pos/s, 2000 pos/s^2: 0.5 s ramps, end at 5000/1000 + 1000/2000 = 5.5 s.
    const std::int64_t t0 = h.now;
    CHECK(h.send("PS1000 PA2000 PP5000 ", 0) == "");
    h.run(200);  // t0 + 0.2 s: in the ramp, 0.5 * 2000 * 0.2^2 = 40 counts
    CHECK(h.device.pan_counts_at(t0 + 200 * kPtuMs) == Approx(40.0).margin(1e-6));
    CHECK(h.send("PP ", 1) == "* 40\r\n");
    CHECK(h.send("PD ", 1) == "* 402\r\n");  // 2000 * 0.201 s
    CHECK(h.device.pan_counts_at(t0 + 3000 * kPtuMs) == Approx(250.0 + 2500.0).margin(1e-6));
    CHECK(h.device.sample(Axis::pan, t0 + 3000 * kPtuMs).velocity_pos_per_s == Approx(1000.0));
    CHECK(h.device.pan_counts_at(t0 + 5499 * kPtuMs) < 5000.0);
    CHECK(h.device.pan_counts_at(t0 + 5500 * kPtuMs) == Approx(5000.0).margin(1e-6));
    CHECK(h.device.sample(Axis::pan, t0 + 5600 * kPtuMs).velocity_pos_per_s == 0.0);
    CHECK(h.device.pan_rad_at(t0 + 6000 * kPtuMs) == Approx(5000 * 23.142857 / 3600 * M_PI / 180).epsilon(1e-12));
    // A triangle: 500 counts never reach 1000 pos/s (peak sqrt(2000 * 500) = 1000 exactly at the
    // limit; 400 counts peak at 894 pos/s and end at 2 * 0.447 s).
    const std::int64_t t1 = h.now + 6000 * kPtuMs;
    h.run(6000);
    CHECK(h.send("TP400 ", 0) == "");
    const double half_s = std::sqrt(400.0 / 2000.0);
    CHECK(h.device.sample(Axis::tilt, t1 + static_cast<std::int64_t>(half_s * 1e9)).velocity_pos_per_s ==
          Approx(2000 * half_s).epsilon(1e-6));
    CHECK(h.device.tilt_counts_at(t1 + static_cast<std::int64_t>(2 * half_s * 1e9) + 1000) == Approx(400.0).margin(1e-6));
}

TEST_CASE("ptu sim: A answers when motion ends and holds later commands", "[sim][ptu][motion]") {
    PtuHarness h = quiet(true);
    const std::int64_t t0 = h.now;
    CHECK(h.send("PP2000 TP-1000 A PP ", 10) == "*\r\n*\r\n");
    // pan: 2000 counts at 1000/2000 -> 2.5 s; tilt: 1000 counts -> 1.5 s.
    std::string out = h.run(2480);
    CHECK(out.empty());
    out = h.run(100);
    CHECK(out == "*\r\n* 2000\r\n");
    CHECK(h.now - t0 >= 2500 * kPtuMs);
    // PO offsets from the current position; in slaved mode targets wait for A.
    CHECK(h.send("PO500 A ", 1100) == "*\r\n*\r\n");
    CHECK(h.send("PP ") == "* 2500\r\n");
    CHECK(h.send("S PP0 PP ", 100) == "*\r\n*\r\n* 2500\r\n");
    CHECK(h.send("PO ") == "* 0\r\n");
    CHECK(h.send("A PP ", 3100) == "*\r\n* 0\r\n");
    CHECK(h.send("I ") == "*\r\n");
}

TEST_CASE("ptu sim: halt decelerates, reset homes and replies with the limit pieces", "[sim][ptu][motion]") {
    PtuHarness h = quiet(true);
    h.send("PP20000 ", 2000);  // cruising at 1000 pos/s
    const double before = h.device.pan_counts_at(h.now);
    CHECK(h.send("H ", 1000) == "*\r\n");
    // From 1000 pos/s at 2000 pos/s^2: 0.5 s and 250 counts.
    CHECK(h.device.pan_counts_at(h.now) == Approx(before + 250.0).margin(1.5));
    CHECK(h.device.sample(Axis::pan, h.now).velocity_pos_per_s == 0.0);
    CHECK(h.send("RS ", 3000) == "!T!T!P!P*\r\n");
    CHECK(h.device.pan_counts_at(h.now) == 0.0);
    CHECK(h.send("RT ", 10) == "!T!T*\r\n");
    CHECK(h.send("RP ", 10) == "!P!P*\r\n");
}

TEST_CASE("ptu sim: CV makes PS a signed velocity, without PCE the pan stops at its limit with !P",
          "[sim][ptu][velocity]") {
    PtuHarness h = quiet(true);
    CHECK(h.send("CV PS-2000 ", 1500) == "*\r\n*\r\n");
    CHECK(h.send("C ") == "* Pure velocity speed control mode\r\n");
    CHECK(h.send("PS ") == "* -2000\r\n");
    CHECK(h.send("PD ") == "* -2000\r\n");
    CHECK(h.device.sample(Axis::pan, h.now).velocity_pos_per_s == -2000.0);
    CHECK(h.send("PS12001 ") == "! Pan speed cannot exceed 12000 positions/sec\r\n");
    // From -1000 at 0.5 s, -27067 is reached at 0.5 + 26067 / 2000 = 13.53 s.
    const std::string out = h.run(13000);
    CHECK(out == "!P\r\n");
    CHECK(h.device.pan_counts_at(h.now) == -27067.0);
    CHECK(h.device.counters().limit_events == 1);
    CHECK(h.send("PP ") == "* -27067\r\n");
}

TEST_CASE("ptu sim: PCE pans without end and the count wraps as configured", "[sim][ptu][velocity]") {
    for (const PtuWrapMode mode : {PtuWrapMode::symmetric, PtuWrapMode::modulo, PtuWrapMode::unbounded,
                                   PtuWrapMode::int16}) {
        PtuConfig cfg = fast_ptu_config();
        cfg.wrap = mode;
        PtuHarness h = quiet(true, cfg);
        INFO(to_string(mode));
        CHECK(h.send("PCE CV PA12000 PS12000 ", 0) == "");
        h.run(6000);  // a 1 s ramp (6000 counts) then 12000 pos/s: 6000 + 5 * 12000 = 66000
        const double exact = h.device.pan_counts_at(h.now);
        CHECK(exact == Approx(66000.0).margin(1e-3));
        const std::string pp = h.send("PP ", 1);
        const double at = h.device.pan_counts_at(h.now - kPtuMs);  // PP sampled when it executed
        const auto reads = static_cast<long long>(std::llround(at));
        long long expected = reads;
        if (mode == PtuWrapMode::symmetric) expected = ((reads % 56000) + 56000) % 56000 - (((reads % 56000) + 56000) % 56000 >= 28000 ? 56000 : 0);
        if (mode == PtuWrapMode::modulo) expected = reads % 56000;
        if (mode == PtuWrapMode::int16) expected = static_cast<std::int16_t>(reads & 0xFFFF);
        CHECK(pp.find(std::to_string(expected)) != std::string::npos);
        CHECK(h.send("PC ") .find("ENABLED") != std::string::npos);
    }
}

TEST_CASE("ptu sim: PCE with CI targets go the short way when the count wraps", "[sim][ptu]") {
    PtuHarness h = quiet(true);
    CHECK(h.send("PCE PS12000 PA12000 PP27000 A ", 4000) == "*\r\n*\r\n*\r\n*\r\n*\r\n");
    CHECK(h.send("PP-27000 A PP ", 2000) == "*\r\n*\r\n* -27000\r\n");
    // 2000 counts forward across the wrap, not 54000 back.
    CHECK(h.device.pan_counts_at(h.now) == Approx(29000.0).margin(1e-6));
}

TEST_CASE("ptu sim: bytes are paced at the baud rate", "[sim][ptu][baud]") {
    PtuConfig cfg;  // 9600 baud
    PtuDevice dev(cfg, 0);
    dev.receive("PP ", 1000);
    const std::string reply = "PP * Current Pan position is 0\r\n";  // echo + reply
    const double byte_ns = 10e9 / 9600;
    const auto last_ns = 1000 + static_cast<std::int64_t>(std::llround(reply.size() * byte_ns));
    std::string got;
    for (auto& c : dev.poll(1000 + static_cast<std::int64_t>(byte_ns) - 1)) got += c.bytes;
    CHECK(got.empty());
    for (auto& c : dev.poll(1000 + static_cast<std::int64_t>(std::llround(byte_ns)))) got += c.bytes;
    CHECK(got == "P");
    std::vector<PtuChunk> rest = dev.poll(last_ns - 1);
    for (auto& c : rest) got += c.bytes;
    CHECK(got.size() == reply.size() - 1);
    rest = dev.poll(last_ns);
    REQUIRE(rest.size() == 1);
    CHECK(rest[0].emit_ns == last_ns);
    got += rest[0].bytes;
    CHECK(got == reply);
    // n bytes take n * 10 / 9600 s: 32 bytes, 33.333 ms.
    CHECK(static_cast<double>(last_ns - 1000) == Approx(32 * 10 / 9600.0 * 1e9).margin(1));
    CHECK(dev.next_event_ns() == std::nullopt);
}

TEST_CASE("ptu sim: latency and encoder quantisation", "[sim][ptu]") {
    PtuConfig cfg = fast_ptu_config();
    cfg.latency_ms = 20.0;
    cfg.encoder_quantum_counts = 8.0;
    PtuHarness h(cfg);
    CHECK(h.send("ED FT ", 50) == "ED *\r\n*\r\n");
    CHECK(h.send("PP ", 19) == "");
    CHECK(h.run(2) == "* 0\r\n");
    h.send("PP100 ", 3000);
    CHECK(h.send("PP ", 25) == "* 104\r\n");  // 100 / 8 = 12.5 -> 13 * 8
}

TEST_CASE("ptu sim: faults and their counters", "[sim][ptu][faults]") {
    PtuHarness h = quiet(true);
    const auto base = h.device.counters().commands;
    h.device.set_lost_reply_rate(1.0);
    CHECK(h.send("PP ") == "");
    CHECK(h.device.counters().replies_lost == 1);
    h.device.clear_faults(h.now);
    CHECK(h.send("PP ") == "* 0\r\n");
    CHECK(h.device.counters().commands == base + 2);

    // Late replies come in order: the second command's answer waits behind the first's.
    h.device.delay_replies(1, 500);
    CHECK(h.send("PP ", 100) == "");
    CHECK(h.send("TP ", 100) == "");
    CHECK(h.run(400) == "* 0\r\n* 0\r\n");
    CHECK(h.device.counters().replies_late == 1);
    CHECK(h.device.late_replies_pending() == 0);
    CHECK(h.send("PP ") == "* 0\r\n");
    h.device.delay_replies(3, 100);
    h.device.clear_faults(h.now);
    CHECK(h.send("PP ") == "* 0\r\n");

    h.device.inject_garbage(40, h.now);
    const std::string g = h.run(5);
    REQUIRE(g.size() == 42);
    CHECK(g.substr(40) == "\r\n");
    CHECK(g.substr(0, 40).find('\n') == std::string::npos);
    CHECK(h.device.counters().garbage_bytes == 42);

    h.device.stall(100, h.now);
    CHECK(h.send("PP ", 150) == "");
    CHECK(h.device.counters().stalls == 1);
    CHECK(h.device.counters().commands_ignored == 1);
    CHECK(h.send("PP ") == "* 0\r\n");

    h.device.limit_event(Axis::tilt, h.now);
    CHECK(h.run(1) == "!T\r\n");
    CHECK(h.device.counters().limit_events == 1);

    h.device.unplug(200, h.now);
    CHECK_FALSE(h.device.plugged());
    CHECK(h.send("PP ", 50) == "");
    auto chunks = h.chunks(0.1);
    const auto all = h.chunks(200);
    std::vector<PtuChunkKind> kinds;
    for (const auto& c : chunks) kinds.push_back(c.kind);
    for (const auto& c : all) kinds.push_back(c.kind);
    CHECK(h.device.plugged());
    CHECK(h.device.counters().unplugs == 1);
    CHECK(std::count(kinds.begin(), kinds.end(), PtuChunkKind::replug) == 1);
    CHECK(h.send("PP ") == "* 0\r\n");
}

TEST_CASE("ptu sim: the unplug marker comes before the re-plug", "[sim][ptu][faults]") {
    PtuHarness h = quiet(true);
    h.device.unplug(10, h.now);
    const auto c = h.chunks(20);
    REQUIRE(c.size() == 2);
    CHECK(c[0].kind == PtuChunkKind::unplug);
    CHECK(c[1].kind == PtuChunkKind::replug);
    CHECK(c[1].emit_ns - c[0].emit_ns == 10 * kPtuMs);
}

TEST_CASE("ptu sim: the codec's decoder reads every reply the simulator writes", "[sim][ptu][codec]") {
    PtuHarness h;  // factory modes: echo on, verbose
    r2d::ptu::Decoder dec;
    struct Sink {
        std::vector<r2d::ptu::Reply> replies;
        std::vector<r2d::ptu::Event> events;
        int errors = 0;
        void on_reply(const r2d::ptu::Reply& r) { replies.push_back(r); }
        void on_event(const r2d::ptu::Event& e) { events.push_back(e); }
        void on_error(const r2d::ptu::DecodeError&) { ++errors; }
    } sink;
    h.device.connect(h.now);
    std::string banner;
    for (const auto& c : h.chunks(5))
        if (c.link == PtuLink::tcp) banner += c.bytes;
    dec.feed_all(banner, sink);
    CHECK(sink.replies.empty());
    CHECK(sink.events.size() == 3);
    CHECK(sink.errors == 0);
    const std::string cmds = "PP\rPR\rL\rE\rF\rC\rPC\rWP\rO\rPA\rPD\rPU\rPX\rPP99999\rRT\r";
    dec.expect(cmds);
    dec.feed_all(h.send(cmds, 20), sink);
    CHECK(sink.errors == 0);
    REQUIRE(sink.replies.size() == 15);
    CHECK(sink.replies[0].position_counts == 0);
    CHECK(sink.replies[1].resolution_arcsec_per_position == Approx(23.142857));
    CHECK(sink.replies[2].limit_mode == r2d::ptu::LimitMode::factory);
    CHECK(sink.replies[3].echo_on == true);
    CHECK(sink.replies[4].feedback == r2d::ptu::Feedback::verbose);
    CHECK(sink.replies[5].control_mode == r2d::ptu::ControlMode::independent);
    CHECK(sink.replies[6].continuous_pan == false);
    CHECK(sink.replies[7].step_mode == r2d::ptu::StepMode::eighth);
    CHECK(sink.replies[8].unit_status.has_value());
    CHECK(sink.replies[9].acceleration_pos_per_s2 == 2000);
    CHECK(sink.replies[10].speed_pos_per_s == 0);
    CHECK(sink.replies[11].speed_pos_per_s == 12000);
    CHECK(sink.replies[12].position_counts == 27067);
    CHECK(sink.replies[13].error.error == r2d::ptu::DeviceError::max_position);
    CHECK(sink.replies[13].error.bound == 27067);
    CHECK(sink.replies[14].limit_hits.size() == 2);
    for (const auto& r : sink.replies) CHECK(r.echoed);
}

TEST_CASE("ptu sim: the TCP banner is at once and for TCP only, the power-up text for the line", "[sim][ptu][baud]") {
    PtuConfig cfg;
    cfg.power_up_text_delay_ms = 1.0;
    PtuDevice dev(cfg, 0);
    dev.connect(0);
    dev.serial_attached(0);
    std::string tcp, serial;
    std::int64_t banner_end_ns = 0;
    for (auto& c : dev.poll(2'000'000'000)) {
        if (c.link == PtuLink::tcp) {
            tcp += c.bytes;
            banner_end_ns = c.emit_ns;
        }
        if (c.link == PtuLink::serial) serial += c.bytes;
    }
    CHECK(tcp == PtuConfig{}.banner);
    CHECK(serial == PtuConfig{}.power_up_text);
    CHECK(banner_end_ns == 0);  // the network interface is no 9600-baud line
    CHECK(tcp.find("PAN-TILT") != std::string::npos);
    CHECK(tcp.rfind("Initializing...\r\n") == tcp.size() - 17);
}

namespace {

/// The data bytes of `chunks` for one link.
std::string bytes_for(const std::vector<PtuChunk>& chunks, PtuLink link) {
    std::string out;
    for (const auto& c : chunks)
        if (c.kind == PtuChunkKind::data && c.link == link) out += c.bytes;
    return out;
}

std::size_t chunk_count(const std::vector<PtuChunk>& chunks, PtuLink link) {
    std::size_t n = 0;
    for (const auto& c : chunks) n += c.kind == PtuChunkKind::data && c.link == link ? 1 : 0;
    return n;
}

}  // namespace

TEST_CASE("ptu sim: the network interface starts echo off and verbose, the serial line echo on", "[sim][ptu]") {
    PtuHarness h(PtuConfig{});
    h.device.receive("E ", h.now, PtuLink::tcp);
    auto chunks = h.chunks(50);
    CHECK(bytes_for(chunks, PtuLink::tcp) == "* Echoing OFF\r\n");
    h.device.receive("ED\r", h.now, PtuLink::tcp);
    CHECK(bytes_for(h.chunks(50), PtuLink::tcp) == "\n*\r\n");  // what PANTHYR accepts first
    h.device.receive("E ", h.now, PtuLink::serial);
    CHECK(bytes_for(h.chunks(50), PtuLink::serial) == "E * Echoing ON\r\n");
    h.device.receive("F ", h.now, PtuLink::tcp);
    CHECK(bytes_for(h.chunks(50), PtuLink::tcp) == "* ASCII verbose mode\r\n");
    CHECK_FALSE(h.device.echo_on(PtuLink::tcp));
    CHECK(h.device.echo_on(PtuLink::serial));

    PtuConfig cfg;
    cfg.tcp_echo = true;
    cfg.tcp_feedback = r2d::ptu::Feedback::terse;
    PtuHarness k(cfg);
    k.device.receive("PP\r", k.now, PtuLink::tcp);
    CHECK(bytes_for(k.chunks(50), PtuLink::tcp) == "PP\r\n* 0\r\n");
}

TEST_CASE("ptu sim: TCP replies go out whole when made, paced they trickle a byte at a time", "[sim][ptu][baud]") {
    const std::string reply = "* Current Pan position is 0\r\n";
    {
        PtuDevice dev(PtuConfig{}, 0);  // 9600 baud on the line
        dev.receive("PP ", 1000, PtuLink::tcp);
        const auto chunks = dev.poll(1000);
        REQUIRE(chunks.size() == 1);
        CHECK(chunks[0].link == PtuLink::tcp);
        CHECK(chunks[0].bytes == reply);
        CHECK(chunks[0].emit_ns == 1000);
        // The serial line is still paced.
        dev.receive("PP ", 2000, PtuLink::serial);
        CHECK(dev.poll(2000).empty());
    }
    {
        PtuConfig cfg;
        cfg.tcp_replies = PtuTcpReplies::paced;
        PtuDevice dev(cfg, 0);
        dev.receive("PP ", 0, PtuLink::tcp);
        std::vector<PtuChunk> all;
        for (std::int64_t t = 0; t <= 40 * kPtuMs; t += kPtuMs / 10)
            for (auto& c : dev.poll(t)) all.push_back(std::move(c));
        CHECK(bytes_for(all, PtuLink::tcp) == reply);
        CHECK(chunk_count(all, PtuLink::tcp) == reply.size());  // 1.04 ms a byte, polled every 0.1 ms
        CHECK(all.back().emit_ns == std::llround(reply.size() * 10e9 / 9600));
    }
}

TEST_CASE("ptu sim: the banner on every connect, the first only, or never", "[sim][ptu]") {
    const std::string banner = PtuConfig{}.banner;
    for (const PtuBannerOn mode : {PtuBannerOn::every_connect, PtuBannerOn::first_connect, PtuBannerOn::never}) {
        INFO(to_string(mode));
        PtuConfig cfg;
        cfg.banner_on = mode;
        PtuDevice dev(cfg, 0);
        dev.connect(0);
        const std::string first = bytes_for(dev.poll(0), PtuLink::tcp);
        dev.disconnect(kPtuMs);
        dev.connect(2 * kPtuMs);
        const std::string second = bytes_for(dev.poll(2 * kPtuMs), PtuLink::tcp);
        CHECK(first == (mode == PtuBannerOn::never ? "" : banner));
        CHECK(second == (mode == PtuBannerOn::every_connect ? banner : ""));
    }
}

TEST_CASE("ptu sim: a TCP disconnect drops the network's input and output, not the line's", "[sim][ptu]") {
    PtuConfig cfg;
    cfg.latency_ms = 5.0;
    PtuDevice dev(cfg, 0);
    dev.receive("PP ", 0, PtuLink::serial);
    dev.receive("TP ", 0, PtuLink::tcp);
    dev.receive("P", 0, PtuLink::tcp);   // half a token on the network
    dev.receive("T", 0, PtuLink::serial);
    dev.disconnect(kPtuMs);
    dev.receive("P ", 2 * kPtuMs, PtuLink::serial);  // completes the line's "TP"
    std::vector<PtuChunk> all;
    for (std::int64_t t = 0; t <= 200 * kPtuMs; t += kPtuMs)
        for (auto& c : dev.poll(t)) all.push_back(std::move(c));
    CHECK(bytes_for(all, PtuLink::tcp).empty());
    CHECK(bytes_for(all, PtuLink::serial) == "PP * Current Pan position is 0\r\nTP * Current Tilt position is 0\r\n");
}

TEST_CASE("ptu sim: the power-up text goes out its configured delay after the pty appears", "[sim][ptu]") {
    PtuConfig cfg;
    cfg.power_up_text_delay_ms = 300.0;
    PtuDevice dev(cfg, 0);
    dev.serial_attached(0);
    CHECK(dev.poll(299 * kPtuMs).empty());
    std::string serial;
    for (auto& c : dev.poll(2000 * kPtuMs)) serial += c.bytes;
    CHECK(serial == cfg.power_up_text);
    // Without a delay it went out while the port was being made: nobody receives it.
    PtuDevice at_once(PtuConfig{}, 0);
    at_once.serial_attached(0);
    CHECK(at_once.poll(2000 * kPtuMs).empty());
}

TEST_CASE("ptu sim: B sets both speeds and moves both axes, a refused B changes nothing", "[sim][ptu][motion]") {
    PtuHarness h = quiet(true);
    CHECK(h.send("B ") == "* 0,0,1000,1000\r\n");
    CHECK(h.send("B2000,-1000,2000,3000 ") == "*\r\n");
    CHECK(h.send("PS TS ") == "* 2000\r\n* 3000\r\n");
    CHECK(h.send("A PP TP ", 3000) == "*\r\n* 2000\r\n* -1000\r\n");
    CHECK(h.send("B ") == "* 2000,-1000,2000,3000\r\n");
    // Refusals: a position or speed outside the limits, malformed arguments. Nothing moves.
    CHECK(h.send("B30000,0,1000,1000 ") == "! Maximum allowable Pan position is 27067\r\n");
    CHECK(h.send("B0,-30000,1000,1000 ") == "! Minimum allowable Tilt position is -27999\r\n");
    CHECK(h.send("B0,0,13000,1000 ") == "! Pan speed cannot exceed 12000 positions/sec\r\n");
    for (const char* bad : {"B0,0,1000 ", "B0,0,1000,1000,5 ", "B0,-,1000,1000 ", "B0,0,1000,1000+ ", "B0,,1000,1000 ", "B0,0,1000,1000, "})
        CHECK(h.send(bad) == "! Illegal argument\r\n");
    CHECK(h.send("PS TS ") == "* 2000\r\n* 3000\r\n");
    h.run(2000);
    CHECK(h.send("PP TP ") == "* 2000\r\n* -1000\r\n");
    CHECK(h.send("BOGUS ") == "! Illegal Command Entered\r\n");
}

TEST_CASE("ptu sim: the factory base speed is 1000 positions/s, jumped to from rest", "[sim][ptu][motion]") {
    PtuHarness h(PtuConfig{});
    h.send("ED FT ", 100);
    CHECK(h.send("PB TB ", 100) == "* 1000\r\n* 1000\r\n");
    const std::int64_t t0 = h.now;
    h.device.receive("PS3000 PP10000 ", t0);
    h.run(100);
    // The move starts at 1000 pos/s at once, then ramps at PA (2000 pos/s^2).
    CHECK(h.device.sample(Axis::pan, t0 + 1000).velocity_pos_per_s == Approx(1000.0).margin(0.01));
    CHECK(h.device.sample(Axis::pan, t0 + 20 * kPtuMs).velocity_pos_per_s == Approx(1040.0));
}

TEST_CASE("ptu sim: a reset homes through the index as long as the motion model says", "[sim][ptu][motion]") {
    // Defaults: reset speed 4000, PA 2000, index 5600 (pan) / 2800 (tilt) beyond home. Each leg is
    // a triangle (peak sqrt(PA * d) below 4000): 2 * sqrt(d / PA) s, two legs per axis.
    const double pan_s = 4.0 * std::sqrt(5600.0 / 2000.0), tilt_s = 4.0 * std::sqrt(2800.0 / 2000.0);
    struct Case {
        const char* command;
        const char* reply;
        double seconds;
    };
    for (const Case c : {Case{"R ", "!T!T!P!P*\r\n", pan_s + tilt_s}, Case{"RS ", "!T!T!P!P*\r\n", pan_s},
                         Case{"RP ", "!P!P*\r\n", pan_s}, Case{"RT ", "!T!T*\r\n", tilt_s}}) {
        INFO(c.command);
        PtuConfig cfg;
        cfg.baud = 1'000'000.0;
        PtuHarness h(cfg);
        h.send("ED FT ");
        const std::int64_t t0 = h.now;
        h.device.receive(c.command, t0);
        h.device.receive("PP ", t0);  // waits for the reset
        const auto done_ns = t0 + static_cast<std::int64_t>(c.seconds * 1e9);
        CHECK(h.run((c.seconds - 0.01) * 1000.0).empty());
        CHECK(h.run(50.0) == std::string(c.reply) + "* 0\r\n");
        CHECK(std::abs(h.now - done_ns) < 60 * kPtuMs);
        if (std::string(c.command) == "R ") {
            // Tilt first: the pan waits at home until the tilt is done, then seeks its index.
            CHECK(h.device.pan_counts_at(t0 + static_cast<std::int64_t>(0.9 * tilt_s * 1e9)) == 0.0);
            CHECK(h.device.tilt_counts_at(t0 + static_cast<std::int64_t>(0.5 * tilt_s * 1e9)) == Approx(2800.0));
            CHECK(h.device.pan_counts_at(t0 + static_cast<std::int64_t>((tilt_s + 0.5 * pan_s) * 1e9)) ==
                  Approx(5600.0));
        }
    }
}

TEST_CASE("ptu sim: PD adds to the desired or to the current speed, as configured", "[sim][ptu]") {
    for (const PtuSpeedDelta mode : {PtuSpeedDelta::desired, PtuSpeedDelta::current}) {
        INFO(to_string(mode));
        PtuConfig cfg = fast_ptu_config();
        cfg.pd_adds_to = mode;
        PtuHarness h = quiet(true, cfg);
        // Ramping towards 4000 pos/s at 2000 pos/s^2: 0.5 s in, the axis turns at ~1000 pos/s.
        CHECK(h.send("PS4000 PP20000 ", 500) == "*\r\n*\r\n");
        CHECK(h.send("PD500 ") == "*\r\n");
        const std::string ps = h.send("PS ");
        if (mode == PtuSpeedDelta::desired) {
            CHECK(ps == "* 4500\r\n");
        } else {
            const int speed = std::stoi(ps.substr(2));
            CHECK(speed >= 1500);
            CHECK(speed <= 1520);
        }
    }
}
