// Line-level faults (status, timestamp and info checksums, truncated blocks, missing empty
// lines), the intensity-mode quirk and the start-up fault schedule, each with its counter.
#include "sim_test_util.hpp"

#include "r2d/scip/encoding.hpp"
#include "r2d/sim/server.hpp"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

using namespace r2d::sim;
using namespace r2d::sim::test;
using r2d::scip::checksum;

namespace {

/// "KEY:value;c": the checksum covers the text before the ';'.
bool info_line_ok(const std::string& l) {
    return l.size() >= 3 && l[l.size() - 2] == ';' && l.back() == checksum(std::string_view(l).substr(0, l.size() - 2));
}

/// Positions where two equally long strings differ.
std::vector<std::size_t> differences(const std::string& a, const std::string& b) {
    REQUIRE(a.size() == b.size());
    std::vector<std::size_t> d;
    for (std::size_t i = 0; i < a.size(); ++i)
        if (a[i] != b[i]) d.push_back(i);
    return d;
}

std::vector<OutputChunk> scans_of(std::vector<OutputChunk> chunks) {
    std::vector<OutputChunk> s;
    for (auto& c : chunks)
        if (c.kind == ChunkKind::scan) s.push_back(std::move(c));
    return s;
}

/// Scan blocks of an MD stream over `ms`, from a device with `configure` applied before it.
template <class F>
std::vector<OutputChunk> md_scans(double ms, F configure, Harness& h, const char* request = "MD0000108001000\n") {
    configure(h.device);
    h.device.receive(request, 0);
    return scans_of(h.chunks(ms));
}

}  // namespace

TEST_CASE("corrupt_line status: only the status checksum of replies and scans changes", "[sim][faults][lines]") {
    Harness h, ref;
    h.device.set_line_corrupt_rate(LineKind::status, 1.0);
    CHECK(h.device.line_corrupt_rate(LineKind::status) == 1.0);
    const std::string bm = h.send("BM\n");
    REQUIRE(bm.size() == 8);
    CHECK(bm.substr(0, 5) == "BM\n00");
    CHECK(bm[5] != 'P');
    CHECK(bm[5] >= 0x30);
    CHECK(bm[5] <= 0x6F);
    CHECK(bm.substr(6) == "\n\n");
    CHECK(ref.send("BM\n") == "BM\n00P\n\n");

    const auto bad = md_scans(100, [](Utm30lxDevice&) {}, h);
    const auto good = md_scans(100, [](Utm30lxDevice&) {}, ref);
    REQUIRE(bad.size() == 3);  // due at 43.75, 68.75, 93.75 ms
    REQUIRE(good.size() == 3);
    for (std::size_t i = 0; i < bad.size(); ++i) {
        const auto d = differences(bad[i].bytes, good[i].bytes);
        REQUIRE(d.size() == 1);
        CHECK(d[0] == 16 + 2);  // the checksum of "99b"
        CHECK(bad[i].scan->status_corrupted);
        CHECK_FALSE(bad[i].scan->timestamp_corrupted);
        CHECK_FALSE(bad[i].scan->corrupted);
    }
    // BM, the MD acknowledgement and three scans.
    CHECK(h.device.counters().status_lines_corrupted == 5);
    CHECK(ref.device.counters().status_lines_corrupted == 0);
}

TEST_CASE("corrupt_line status also hits hardware-fault blocks", "[sim][faults][lines]") {
    Harness h;
    h.device.receive("MD0000108001000\n", 0);
    h.run(50);
    h.device.hw_fault(55, 30, h.now);
    h.device.set_line_corrupt_rate(LineKind::status, 1.0);
    const auto chunks = scans_of(h.chunks(30));
    REQUIRE(chunks.size() == 1);
    REQUIRE(chunks[0].bytes.size() == std::string("MD0000108001000\n55Z\n\n").size());
    CHECK(chunks[0].bytes.substr(0, 18) == "MD0000108001000\n55");
    CHECK(chunks[0].bytes[18] != 'Z');
    CHECK(h.device.counters().status_lines_corrupted == 1);
    CHECK(h.device.counters().hw_fault_blocks == 1);
}

TEST_CASE("corrupt_line timestamp: scan blocks and TM1 only", "[sim][faults][lines]") {
    Harness h, ref;
    const auto bad = md_scans(100, [](Utm30lxDevice& d) { d.set_line_corrupt_rate(LineKind::timestamp, 1.0); }, h);
    const auto good = md_scans(100, [](Utm30lxDevice&) {}, ref);
    REQUIRE(bad.size() == 3);
    for (std::size_t i = 0; i < bad.size(); ++i) {
        const auto d = differences(bad[i].bytes, good[i].bytes);
        REQUIRE(d.size() == 1);
        CHECK(d[0] == 16 + 4 + 4);  // the timestamp line's checksum
        CHECK(bad[i].scan->timestamp_corrupted);
        CHECK_FALSE(line_ok(split_lines(bad[i].bytes)[2]));
    }
    CHECK(h.device.counters().timestamp_lines_corrupted == 3);  // not the acknowledgement
    // The scan started at 100 ms is finished first, its timestamp corrupted too.
    const std::string rest = h.send("QT\n", 60);
    REQUIRE(rest.size() > 8);
    CHECK(rest.substr(rest.size() - 8) == "QT\n00P\n\n");
    CHECK(h.device.counters().timestamp_lines_corrupted == 4);

    CHECK(h.send("TM0\n") == "TM0\n00P\n\n");
    const std::string tm1 = h.send("TM1\n");
    const auto lines = split_lines(tm1);
    REQUIRE(lines.size() == 4);  // echo, status, timestamp, empty line
    CHECK(lines[1] == "00P");
    CHECK(lines[3].empty());
    REQUIRE(lines[2].size() == 5);
    CHECK_FALSE(line_ok(lines[2]));
    CHECK(h.device.counters().timestamp_lines_corrupted == 5);
}

TEST_CASE("corrupt_line info: one KEY:value line of VV, PP and II", "[sim][faults][lines]") {
    Harness h, ref;
    h.device.set_line_corrupt_rate(LineKind::info, 1.0);
    for (const char* req : {"VV\n", "PP\n", "II\n"}) {
        INFO(req);
        const std::string bad = h.send(req);
        const std::string good = ref.send(req);
        const auto d = differences(bad, good);
        REQUIRE(d.size() == 1);
        // The altered byte is the last of an info line, after the status line.
        CHECK(d[0] > std::string(req).size() + 3);
        CHECK(bad[d[0] + 1] == '\n');
        CHECK(bad[d[0] - 1] == ';');
        int failing = 0;
        const auto lines = split_lines(bad);
        for (std::size_t i = 2; i + 1 < lines.size(); ++i) failing += info_line_ok(lines[i]) ? 0 : 1;
        CHECK(failing == 1);
        for (const auto& l : split_lines(good))
            if (l.find(':') != std::string::npos) CHECK(info_line_ok(l));
    }
    CHECK(h.send("BM\n") == "BM\n00P\n\n");
    CHECK(h.device.counters().info_lines_corrupted == 3);
}

TEST_CASE("line corruption rates are exact counts over a stream", "[sim][faults][lines]") {
    Harness h;
    h.device.set_line_corrupt_rate(LineKind::status, 0.5);
    h.device.set_line_corrupt_rate(LineKind::timestamp, 0.5);
    h.device.set_line_corrupt_rate(LineKind::data, 0.5);
    h.device.receive("MD0000108001000\n", 0);
    std::uint64_t status_bad = 0, stamp_bad = 0, data_bad = 0;
    for (const auto& c : h.chunks(2000)) {
        const auto lines = split_lines(c.bytes);
        status_bad += line_ok(lines[1]) ? 0 : 1;
        if (!c.scan) continue;
        stamp_bad += line_ok(lines[2]) ? 0 : 1;
        CHECK(c.scan->timestamp_corrupted == !line_ok(lines[2]));
        CHECK(c.scan->status_corrupted == !line_ok(lines[1]));
        data_bad += c.scan->corrupted ? 1 : 0;
    }
    const Counters& n = h.device.counters();
    CHECK(n.scans_sent == 79);
    CHECK(n.status_lines_corrupted == status_bad);
    CHECK(n.timestamp_lines_corrupted == stamp_bad);
    CHECK(n.scans_corrupted == data_bad);
    CHECK(status_bad > 20);
    CHECK(status_bad < 60);
    CHECK(stamp_bad > 20);
    CHECK(stamp_bad < 60);
}

TEST_CASE("truncate: a block cut inside a data line, the rest unsent, bytes counted", "[sim][faults][lines]") {
    Harness h, ref;
    const auto cut = md_scans(1000, [](Utm30lxDevice& d) { d.set_truncate_rate(0.5); }, h);
    const auto full = md_scans(1000, [](Utm30lxDevice&) {}, ref);
    REQUIRE(cut.size() == full.size());
    REQUIRE(cut.size() == 39);
    std::uint64_t truncated = 0, missing = 0;
    for (std::size_t i = 0; i < cut.size(); ++i) {
        const std::string& got = cut[i].bytes;
        const std::string& want = full[i].bytes;
        REQUIRE(want.size() == kMdBlockBytes);
        CHECK(cut[i].scan->truncated == (got.size() != want.size()));
        CHECK(want.compare(0, got.size(), got) == 0);  // a prefix
        if (!cut[i].scan->truncated) continue;
        ++truncated;
        missing += want.size() - got.size();
        // The cut lies inside a data line: the unfinished line is shorter than its full form
        // and keeps at least one character; header lines are whole.
        const std::size_t last_lf = got.rfind('\n');
        const std::size_t data_begin = 16 + 4 + 6;
        CHECK(last_lf >= data_begin - 1);
        const std::size_t partial = got.size() - last_lf - 1;
        const std::size_t full_line = want.find('\n', last_lf + 1) - last_lf - 1;
        CHECK(partial >= 1);
        CHECK(partial < full_line);
    }
    CHECK(truncated == h.device.counters().scans_truncated);
    CHECK(missing == h.device.counters().bytes_truncated);
    CHECK(truncated > 8);
    CHECK(truncated < 31);
    CHECK(h.device.counters().scans_sent == 39);
}

TEST_CASE("truncate at rate 1 on a short block: exact bytes", "[sim][faults][lines]") {
    Harness h;
    h.device.set_truncate_rate(1.0);
    h.device.receive("MD0540054001000\n", 0);
    const auto scans = scans_of(h.chunks(50));
    REQUIRE(scans.size() == 1);
    // One step: echo with the remaining count, 99b, the stamp of 25 ms, then the data line
    // "xxx" + checksum of which 1 or 2 characters remain.
    const std::string head = "MD0540054001000\n99b\n" + [] {
        std::string s = r2d::scip::encode(25, 4);
        return s + checksum(s) + "\n";
    }();
    const std::string& got = scans[0].bytes;
    REQUIRE(got.size() > head.size());
    CHECK(got.compare(0, head.size(), head) == 0);
    const std::size_t kept = got.size() - head.size();
    CHECK(kept >= 1);
    CHECK(kept <= 3);
    CHECK(got.find('\n', head.size()) == std::string::npos);
    CHECK(h.device.counters().bytes_truncated == 3 + 1 + 1 + 1 - kept);  // 3 data, checksum, LF, LF
}

TEST_CASE("missing_empty_line: the block ends with one LF", "[sim][faults][lines]") {
    Harness h, ref;
    const auto bad = md_scans(300, [](Utm30lxDevice& d) { d.set_missing_empty_line_rate(1.0); }, h);
    const auto good = md_scans(300, [](Utm30lxDevice&) {}, ref);
    REQUIRE(bad.size() == 11);
    for (std::size_t i = 0; i < bad.size(); ++i) {
        CHECK(bad[i].bytes == good[i].bytes.substr(0, good[i].bytes.size() - 1));
        CHECK(bad[i].bytes.substr(bad[i].bytes.size() - 2) != "\n\n");
        CHECK(bad[i].scan->missing_empty_line);
    }
    CHECK(h.device.counters().scans_missing_empty_line == 11);
    CHECK(h.device.counters().scans_truncated == 0);
    // Replies keep their empty line.
    const std::string rest = h.send("QT\n", 60);
    REQUIRE(rest.size() >= 8);
    CHECK(rest.substr(rest.size() - 8) == "QT\n00P\n\n");
}

TEST_CASE("a truncated block is never also counted as missing its empty line", "[sim][faults][lines]") {
    Harness h;
    const auto scans = md_scans(200, [](Utm30lxDevice& d) {
        d.set_truncate_rate(1.0);
        d.set_missing_empty_line_rate(1.0);
    }, h);
    REQUIRE(scans.size() == 7);
    for (const auto& s : scans) {
        CHECK(s.scan->truncated);
        CHECK_FALSE(s.scan->missing_empty_line);
    }
    CHECK(h.device.counters().scans_truncated == 7);
    CHECK(h.device.counters().scans_missing_empty_line == 0);
}

TEST_CASE("clear switches the line faults off too", "[sim][faults][lines]") {
    Harness h;
    for (const auto k : {LineKind::data, LineKind::status, LineKind::timestamp, LineKind::info})
        h.device.set_line_corrupt_rate(k, 1.0);
    h.device.set_truncate_rate(1.0);
    h.device.set_missing_empty_line_rate(1.0);
    h.device.set_intensity_quirk(true);
    h.device.clear_faults(0);
    for (const auto k : {LineKind::data, LineKind::status, LineKind::timestamp, LineKind::info})
        CHECK(h.device.line_corrupt_rate(k) == 0.0);
    CHECK(h.device.truncate_rate() == 0.0);
    CHECK(h.device.missing_empty_line_rate() == 0.0);
    CHECK_FALSE(h.device.intensity_quirk());
    const auto scans = md_scans(100, [](Utm30lxDevice&) {}, h);
    REQUIRE(scans.size() == 3);
    CHECK(scans[0].bytes.size() == kMdBlockBytes);
    const auto lines = split_lines(scans[0].bytes);
    for (std::size_t i = 1; i + 1 < lines.size(); ++i) CHECK(line_ok(lines[i]));  // all but the echo
}

TEST_CASE("intensity quirk: ME/GE wider than cluster x 95 deg are refused", "[sim][faults][quirk]") {
    Harness h;
    h.device.set_intensity_quirk(true);
    // 380 steps x 0.25 deg = 95 deg: allowed; 381 steps: refused with 0A.
    CHECK(h.send("ME0000038001000\n") == "ME0000038001000\n00P\n\n");
    CHECK(h.send("QT\n", 50).find("QT\n00P\n\n") != std::string::npos);
    CHECK(h.send("ME0000038101000\n") == "ME0000038101000\n0Aa\n\n");
    // The full 270 deg needs a cluster of 3 (285 deg); 2 (190 deg) is refused.
    CHECK(h.send("ME0000108002000\n") == "ME0000108002000\n0Aa\n\n");
    CHECK(h.send("ME0000108003000;t1\n") == "ME0000108003000;t1\n00P\n\n");
    CHECK(h.send("QT\n", 50).find("QT\n00P\n\n") != std::string::npos);
    // GE too, checked before the laser state; MD/GD are not affected.
    CHECK(h.send("GE0000108001\n") == "GE0000108001\n0Aa\n\n");
    CHECK(h.send("BM\n") == "BM\n00P\n\n");
    CHECK(h.send("GE0000108001\n") == "GE0000108001\n0Aa\n\n");
    CHECK(h.send("MD0000108001000\n") == "MD0000108001000\n00P\n\n");
    CHECK(h.device.counters().intensity_requests_refused == 4);
    // Parameter errors come first.
    CHECK(h.send("ME0000108001X00\n").find("ME0000108001X00\n06") == 0);
    h.device.set_intensity_quirk(false);
    CHECK(h.send("QT\n", 50).find("QT\n00P\n\n") != std::string::npos);
    CHECK(h.send("ME0000108001000\n") == "ME0000108001000\n00P\n\n");
    CHECK(h.device.counters().intensity_requests_refused == 4);
}

TEST_CASE("intensity quirk from the config: limit and status", "[sim][faults][quirk]") {
    DeviceConfig c = exact_config();
    c.faults.intensity_quirk.enabled = true;
    c.faults.intensity_quirk.max_span_per_cluster_deg = 190.0;  // firmware 1.16.01
    c.faults.intensity_quirk.status = r2d::scip::Status::of('5', '0');
    Harness h(c);
    CHECK(h.device.intensity_quirk());
    CHECK(h.send("ME0000076001000\n") == "ME0000076001000\n00P\n\n");
    CHECK(h.send("QT\n", 50).find("QT\n00P\n\n") != std::string::npos);
    CHECK(h.send("ME0000076101000\n") == "ME0000076101000\n50U\n\n");
    CHECK(h.device.counters().intensity_requests_refused == 1);
}

// ---- the start-up schedule ------------------------------------------------------------------

namespace {
DeviceConfig with_schedule(std::vector<ScheduledFault> schedule) {
    DeviceConfig c = exact_config();
    c.faults.schedule = std::move(schedule);
    return c;
}
}  // namespace

TEST_CASE("schedule: an idle device unplugs and re-plugs on time without any request", "[sim][faults][schedule]") {
    Harness h(with_schedule({{200, TimedFault::unplug, 100, 0}}));
    CHECK(h.device.next_event_ns() == 200 * kMs);  // a server arms its timer for it
    const auto chunks = h.chunks(400);
    REQUIRE(chunks.size() == 2);
    CHECK(chunks[0].kind == ChunkKind::unplug);
    CHECK(chunks[0].emit_ns == 200 * kMs);
    CHECK(chunks[1].kind == ChunkKind::replug);
    CHECK(chunks[1].emit_ns == 300 * kMs);
    CHECK(h.device.counters().unplugs == 1);
    CHECK(h.device.counters().scheduled_faults_applied == 1);
    CHECK_FALSE(h.device.next_event_ns());
}

TEST_CASE("schedule: stall, hwfault and freeze act as their control requests", "[sim][faults][schedule]") {
    // The same scenarios as the control-driven tests of test_faults.cpp, now from the config,
    // given out of order (they are applied in at_ms order).
    SECTION("stall") {
        Harness h(with_schedule({{50, TimedFault::stall, 200, 0}}));
        h.device.receive("MD0000108001000\n", 0);
        h.chunks(350);
        CHECK(h.device.counters().scans_stalled == 8);  // blocks due at 68.75 .. 243.75 ms
        CHECK(h.device.counters().scheduled_faults_applied == 1);
    }
    SECTION("hwfault") {
        Harness h(with_schedule({{50, TimedFault::hwfault, 100, 55}}));
        h.device.receive("MD0000108001000\n", 0);
        const auto chunks = h.chunks(250);
        std::vector<std::string> statuses;
        for (const auto& c : chunks) statuses.push_back(split_lines(c.bytes)[1]);
        REQUIRE(statuses.size() >= 8);
        CHECK(statuses[0] == "00P");  // the acknowledgement
        CHECK(statuses[1] == "99b");  // 43.75 ms
        CHECK(statuses[2] == "55Z");  // 68.75 .. 143.75 ms
        CHECK(statuses[5] == "55Z");
        CHECK(statuses[6] == "98a");
        CHECK(statuses[7] == "99b");
        CHECK(h.device.counters().hw_fault_blocks == 5);
    }
    SECTION("freeze, with entries out of order") {
        Harness h(with_schedule({{1000, TimedFault::freeze, 10, 0}, {30, TimedFault::freeze, 80, 0}}));
        h.device.receive("MD0000000100000\n", 0);
        std::vector<std::uint32_t> stamps;
        for (const auto& c : h.chunks(200))
            if (c.scan) stamps.push_back(c.scan->timestamp_ms);
        REQUIRE(stamps.size() >= 5);
        CHECK(stamps[0] == 25);
        CHECK(stamps[1] == 30);
        CHECK(stamps[2] == 30);
        CHECK(stamps[3] == 30);
        CHECK(stamps[4] == 125);
        CHECK(h.device.counters().scheduled_faults_applied == 1);
        h.chunks(900);
        CHECK(h.device.counters().scheduled_faults_applied == 2);
    }
}

TEST_CASE("schedule: an unplug while unplugged is not carried out or counted", "[sim][faults][schedule]") {
    Harness h(with_schedule({{100, TimedFault::unplug, 200, 0}, {150, TimedFault::unplug, 50, 0},
                             {200, TimedFault::stall, 10, 0}}));
    const auto chunks = h.chunks(500);
    REQUIRE(chunks.size() == 2);
    CHECK(chunks[1].kind == ChunkKind::replug);
    CHECK(chunks[1].emit_ns == 300 * kMs);
    CHECK(h.device.counters().unplugs == 1);
    CHECK(h.device.counters().scheduled_faults_applied == 2);  // the first unplug and the stall
}

TEST_CASE("schedule: times count from the first power-up, not from a re-plug", "[sim][faults][schedule]") {
    Harness h(with_schedule({{50, TimedFault::unplug, 100, 0}, {400, TimedFault::unplug, 10, 0}}));
    const auto chunks = h.chunks(500);
    REQUIRE(chunks.size() == 4);
    CHECK(chunks[2].kind == ChunkKind::unplug);
    CHECK(chunks[2].emit_ns == 400 * kMs);
    CHECK(h.device.counters().unplugs == 2);
}

TEST_CASE("the truth line reports the line faults of its block", "[sim][faults][lines]") {
    ScanRecord rec;
    rec.status_corrupted = true;
    rec.truncated = true;
    const auto j = nlohmann::json::parse(truth_json_line(rec, 7));
    CHECK(j["status_corrupted"] == true);
    CHECK(j["timestamp_corrupted"] == false);
    CHECK(j["truncated"] == true);
    CHECK(j["missing_empty_line"] == false);
    CHECK(j["corrupted"] == false);  // the existing keys stay
    CHECK(j["emit_ns"] == 7);
}
