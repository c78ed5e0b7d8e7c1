// Fault injection in the device core, each with its exact counter.
#include "sim_test_util.hpp"

#include "r2d/scip/decoder.hpp"
#include "r2d/scip/encoding.hpp"

#include <catch2/catch.hpp>

using namespace r2d::sim;
using namespace r2d::sim::test;
using r2d::scip::checksum;

namespace {

/// Number of data lines (after the timestamp) whose checksum fails.
int bad_data_lines(const std::string& block) {
    const auto lines = split_lines(block);
    int bad = 0;
    for (std::size_t i = 3; i + 1 < lines.size(); ++i)
        if (!lines[i].empty() && !line_ok(lines[i])) ++bad;
    return bad;
}

std::vector<OutputChunk> stream(Harness& h, double ms) {
    h.device.receive("MD0000108001000\n", h.now);
    return h.chunks(ms);
}

}  // namespace

TEST_CASE("corrupt: exactly one data line checksum per chosen block", "[sim][faults]") {
    Harness h;
    h.device.set_corrupt_rate(0.5);
    const auto chunks = stream(h, 2000);
    std::uint64_t corrupted = 0, scans = 0;
    for (const auto& c : chunks) {
        if (c.kind != ChunkKind::scan) continue;
        ++scans;
        const int bad = bad_data_lines(c.bytes);
        CHECK(bad == (c.scan->corrupted ? 1 : 0));
        corrupted += c.scan->corrupted ? 1 : 0;
        // The echo, status and timestamp lines stay intact.
        const auto lines = split_lines(c.bytes);
        CHECK(lines[1] == "99b");
        CHECK(lines[2].back() == checksum(lines[2].substr(0, 4)));
    }
    CHECK(scans == 79);  // blocks due at 43.75 + 25k ms up to 2000 ms
    CHECK(corrupted == h.device.counters().scans_corrupted);
    CHECK(corrupted > 20);
    CHECK(corrupted < 60);
    CHECK(h.device.counters().scans_sent == 79);
}

TEST_CASE("drop: dropped bytes are counted exactly", "[sim][faults]") {
    Harness h;
    h.device.set_drop_rate(0.0005);
    const auto chunks = stream(h, 1000);
    std::uint64_t missing = 0, damaged = 0;
    const std::size_t full_size = kMdBlockBytes;
    for (const auto& c : chunks) {
        if (c.kind != ChunkKind::scan) continue;
        missing += full_size - c.bytes.size();
        damaged += c.scan->damaged_by_drop ? 1 : 0;
        CHECK(c.scan->damaged_by_drop == (c.bytes.size() != full_size));
    }
    CHECK(missing == h.device.counters().bytes_dropped);
    CHECK(damaged == h.device.counters().scans_damaged_by_drop);
    CHECK(missing > 0);
}

TEST_CASE("garbage: one burst between blocks, never an LF inside", "[sim][faults]") {
    Harness h;
    h.device.receive("MD0000108001000\n", 0);
    h.run(40);
    h.device.inject_garbage(200, h.now);
    const auto chunks = h.chunks(60);
    int bursts = 0;
    for (const auto& c : chunks) {
        if (c.kind != ChunkKind::garbage) {
            CHECK(c.bytes.substr(c.bytes.size() - 2) == "\n\n");
            continue;
        }
        ++bursts;
        REQUIRE(c.bytes.size() == 201);
        CHECK(c.bytes.find('\n') == 200);
    }
    CHECK(bursts == 1);
    CHECK(h.device.counters().garbage_bytes == 201);
    CHECK(h.device.counters().garbage_bursts == 1);
}

TEST_CASE("stall: no replies and no scans for N ms, the scans counted", "[sim][faults]") {
    Harness h;
    h.device.receive("MD0000108001000\n", 0);
    h.run(50);  // one block (scan of 25 ms, sent at 43.75 ms)
    const auto sent_before = h.device.counters().scans_sent;
    h.device.stall(200, h.now);
    h.device.receive("VV\n", h.now + kMs);  // ignored while stalled
    const auto during = h.chunks(199);
    CHECK(during.empty());
    const auto after = h.chunks(100);
    CHECK(h.device.counters().scans_stalled == 8);  // blocks due at 68.75 .. 243.75 ms
    CHECK(h.device.counters().requests_ignored == 1);
    CHECK(h.device.counters().scans_sent == sent_before + after.size());
    REQUIRE_FALSE(after.empty());
    CHECK(after.front().kind == ChunkKind::scan);
}

TEST_CASE("unplug: gone for N ms, then back as after power-up", "[sim][faults]") {
    DeviceConfig c = exact_config();
    c.timing.timer_start_ms = 5000;
    c.timing.boot_delay_ms = 20;
    Harness h(c);
    h.run(30);
    h.device.receive("MD0000108001000\n", h.now);
    h.run(100);
    h.device.unplug(300, h.now);
    const std::int64_t unplugged_at = h.now;
    auto chunks = h.chunks(1);
    REQUIRE(chunks.size() == 1);
    CHECK(chunks[0].kind == ChunkKind::unplug);
    CHECK_FALSE(h.device.plugged());
    h.device.receive("VV\n", h.now);
    chunks = h.chunks(298);
    CHECK(chunks.empty());
    chunks = h.chunks(2);
    REQUIRE(chunks.size() == 1);
    CHECK(chunks[0].kind == ChunkKind::replug);
    CHECK(chunks[0].emit_ns == unplugged_at + 300 * kMs);
    CHECK(h.device.plugged());
    CHECK_FALSE(h.device.laser_on());
    CHECK_FALSE(h.device.streaming());
    CHECK(h.device.timer_ms(chunks[0].emit_ns) == 5000);
    CHECK(h.send("VV\n") == "");  // still booting
    h.run(20);
    CHECK(h.send("BM\n") == "BM\n00P\n\n");
    CHECK(h.device.counters().unplugs == 1);
}

TEST_CASE("hwfault: status blocks without data, then one 98, then 99 again", "[sim][faults]") {
    Harness h;
    h.device.receive("MD0000108001000\n", 0);
    h.run(50);
    h.device.hw_fault(55, 100, h.now);
    const auto chunks = h.chunks(200);
    std::vector<std::string> statuses;
    for (const auto& c : chunks) statuses.push_back(split_lines(c.bytes)[1]);
    REQUIRE(statuses.size() >= 7);
    // Blocks due at 68.75, 93.75, 118.75, 143.75 ms fall within the 100 ms from 50 ms.
    CHECK(statuses[0] == "55Z");
    CHECK(statuses[3] == "55Z");
    CHECK(statuses[4] == "98a");
    CHECK(statuses[5] == "99b");
    CHECK(chunks[0].bytes == "MD0000108001000\n55Z\n\n");
    CHECK(chunks[4].bytes == "MD0000108001000\n98a\n\n");
    CHECK(h.device.counters().hw_fault_blocks == 5);
}

TEST_CASE("freeze: the timestamp stands still for N ms", "[sim][faults]") {
    Harness h;
    h.device.receive("MD0000000100000\n", 0);
    h.run(30);
    h.device.freeze_timestamp(80, h.now);
    const auto chunks = h.chunks(200);
    std::vector<std::uint32_t> stamps;
    for (const auto& c : chunks)
        if (c.scan) stamps.push_back(c.scan->timestamp_ms);
    REQUIRE(stamps.size() >= 5);
    // The scan of 25 ms started before the freeze; those of 50, 75 and 100 ms lie in the
    // window from 30 ms to 110 ms and are all stamped 30; 125 runs again.
    CHECK(stamps[0] == 25);
    CHECK(stamps[1] == 30);
    CHECK(stamps[2] == 30);
    CHECK(stamps[3] == 30);
    CHECK(stamps[4] == 125);
}

TEST_CASE("trouble: STAT text, laser malfunction, scans refused", "[sim][faults]") {
    Harness h;
    h.device.set_trouble(true);
    const std::string ii = h.send("II\n");
    const std::string stat = "STAT:Trouble!! Error No. =[00->33]";
    CHECK(ii.find(stat + ";" + checksum(stat) + "\n") != std::string::npos);
    CHECK(split_lines(ii).size() == 10);
    CHECK(h.send("BM\n") == "BM\n01Q\n\n");
    CHECK(h.send("MD0000108001000\n") == "MD0000108001000\n50U\n\n");
    h.device.set_trouble(false);
    CHECK(h.send("II\n").find("STAT:Sensor works well.;8\n") != std::string::npos);
}

TEST_CASE("clear switches every fault off", "[sim][faults]") {
    Harness h;
    h.device.set_corrupt_rate(1);
    h.device.set_drop_rate(0.5);
    h.device.set_trouble(true);
    h.device.hw_fault(60, 100000, 0);
    h.device.clear_faults(0);
    const auto chunks = stream(h, 100);
    REQUIRE(chunks.size() >= 3);
    CHECK(split_lines(chunks[1].bytes)[1] == "98a");  // recovery is announced once
    CHECK(split_lines(chunks[2].bytes)[1] == "99b");
    CHECK(bad_data_lines(chunks[2].bytes) == 0);
    CHECK(h.device.counters().bytes_dropped == 0);
}

TEST_CASE("disconnect returns the device to idle", "[sim][faults]") {
    Harness h;
    stream(h, 60);
    CHECK(h.device.streaming());
    h.device.disconnect(h.now);
    CHECK_FALSE(h.device.streaming());
    CHECK_FALSE(h.device.laser_on());
    CHECK(h.chunks(100).empty());
}
