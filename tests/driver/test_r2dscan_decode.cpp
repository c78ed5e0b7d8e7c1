// r2dscan --decode: any recorded stream of device bytes (a raw capture of r2dsim's output,
// hand-made bytes with garbage and damaged blocks, our byte log) decodes to replies and scans,
// each error reported, with an exact summary and documented exit codes.
#include "scripted_sensor.hpp"

#include "sim/posix_client.hpp"
#include "support/child_process.hpp"
#include "support/scan_truth.hpp"
#include "support/sim_process.hpp"

#include "r2d/scip/reply_encoder.hpp"
#include "r2d/transport/bytelog.hpp"

#include <catch2/catch.hpp>

#include <fstream>
#include <sstream>

using r2d::test::TempPath;
using r2d::test_support::ExitStatus;

namespace {

r2d::test_support::ProgramResult run_r2dscan_decode(const std::vector<std::string>& args) {
    return r2d::test_support::run_program(R2DSCAN_PATH, args, std::chrono::seconds(30));
}

void write_file(const std::string& path, const std::string& bytes) {
    std::ofstream f(path, std::ios::binary);
    f << bytes;
    REQUIRE(f.good());
}

/// The output lines that contain `needle`.
std::vector<std::string> lines_with(const std::string& text, const std::string& needle) {
    std::vector<std::string> out;
    std::istringstream in(text);
    for (std::string line; std::getline(in, line);)
        if (line.find(needle) != std::string::npos) out.push_back(line);
    return out;
}

/// Reads until the block starting with `head` has arrived whole (or 5 s have passed).
std::string read_through_block(int fd, const std::string& head) {
    std::string all;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    for (;;) {
        const auto at = all.find(head);
        if (at != std::string::npos && all.find("\n\n", at) != std::string::npos) return all;
        if (std::chrono::steady_clock::now() >= deadline) return all;
        const auto r = r2d::sim::test::read_once(fd, 100);
        if (r.eof) return all;
        all += r.bytes;
    }
}

std::string vv_reply() {
    std::string out = "VV\n";
    r2d::scip::append_status_line(out, r2d::scip::Status::of('0', '0'));
    r2d::scip::append_info_line(out, "VEND", "Hokuyo Automatic Co.,Ltd.");
    r2d::scip::append_info_line(out, "PROT", "SCIP 2.0");
    out += '\n';
    return out;
}

/// A scan block of `values` 3-character ranges (i mm for value i).
std::string md_block(const std::string& echo, std::uint32_t stamp_ms, std::size_t values, bool single = false) {
    std::vector<std::uint32_t> ranges(values);
    for (std::size_t i = 0; i < values; ++i) ranges[i] = static_cast<std::uint32_t>(100 + i);
    std::string out = echo + "\n";
    r2d::scip::append_status_line(out, single ? r2d::scip::Status::of('0', '0') : r2d::scip::Status::of('9', '9'));
    r2d::scip::append_timestamp_line(out, stamp_ms);
    r2d::scip::append_data_lines(out, ranges, {}, 3);
    out += '\n';
    return out;
}

}  // namespace

TEST_CASE("r2dscan --decode: a raw capture of r2dsim's output decodes to its replies and scans",
          "[driver][tool][decode]") {
    TempPath truth("r2d-decode-truth");
    TempPath capture("r2d-decode-raw");
    std::string bytes;
    {
        r2d::test_support::SimProcess sim(R2DSIM_PATH, {"--config", R2D_SOURCE_DIR "/config/sim/utm30lx-room.toml",
                                                        "--tcp", "127.0.0.1:0", "--scan-truth", truth.str(),
                                                        "--log-level", "warn"});
        // Another program's session, captured as the bytes the device sent: nothing of ours.
        r2d::sim::test::Fd fd(r2d::sim::test::tcp_connect(sim.ready().tcp_port));
        REQUIRE(fd.fd >= 0);
        r2d::sim::test::write_all(fd.fd, "VV\nPP\nII\nMD0000108002005\n");
        bytes = read_through_block(fd.fd, "MD0000108002000\n99b\n");  // the last of the 5 scans
        r2d::sim::test::write_all(fd.fd, "QT\n");
        bytes += r2d::sim::test::read_until(fd.fd, "QT\n00P\n\n");
        sim.stop();
    }
    write_file(capture.str(), bytes);
    const auto blocks = r2d::test_support::read_truth_file(truth.str());
    REQUIRE(blocks.size() == 5);

    const auto run = run_r2dscan_decode({"--decode", capture.str()});
    INFO(run.stdout_text << run.stderr_text);
    CHECK(run.status == ExitStatus::exited(0));
    CHECK(lines_with(run.stdout_text, "reply VV status=00 VEND=\"Hokuyo Automatic Co.,Ltd.\"").size() == 1);
    CHECK(lines_with(run.stdout_text, "reply PP status=00 MODL=").size() == 1);
    CHECK(lines_with(run.stdout_text, "reply QT status=00").size() == 1);
    const auto scans = lines_with(run.stdout_text, " scan MD stamp=");
    REQUIRE(scans.size() == 5);
    for (std::size_t i = 0; i < scans.size(); ++i) {
        CAPTURE(scans[i]);
        const auto& b = blocks[i];
        CHECK(scans[i].find("stamp=" + std::to_string(b.timestamp_ms) + "ms steps=0-1080 cluster=2 values=541 remaining=" +
                            std::to_string(4 - i) + " first=" + std::to_string(b.ranges_mm.front()) + "mm") !=
              std::string::npos);
    }
    CHECK(lines_with(run.stdout_text, "summary: " + std::to_string(bytes.size()) +
                                          " bytes; 5 replies, 5 scans, 0 errors (bad checksum 0, malformed line 0, "
                                          "unexpected echo 0, oversize line 0, truncated block 0, oversize block 0); 0 bytes discarded "
                                          "(0 incomplete at the end)")
              .size() == 1);
}

TEST_CASE("r2dscan --decode: garbage, a truncated block and a cut-off end are reported exactly",
          "[driver][tool][decode]") {
    const std::string garbage = std::string("\x01\x7fjunk from the line") + "\n";
    const std::string full = md_block("MD0000108001000", 1000, 1081);
    const std::string truncated = full.substr(0, full.find('\n', 200) + 1) + "\n";  // ended after two data lines
    const std::string gd = md_block("GD0000000401", 1050, 5, true);
    const std::string cut_off = full.substr(0, 300);
    const std::string bytes = garbage + vv_reply() + truncated + gd + cut_off;
    TempPath file("r2d-decode-hand");
    write_file(file.str(), bytes);

    const auto run = run_r2dscan_decode({"--decode", file.str(), "--format", "raw"});
    INFO(run.stdout_text << run.stderr_text);
    CHECK(run.status == ExitStatus::exited(3));
    const auto errors = lines_with(run.stdout_text, " error ");
    REQUIRE(errors.size() == 2);
    CHECK(errors[0].find("error unexpected echo: not the echo of a SCIP command") != std::string::npos);
    CHECK(errors[0].find("(" + std::to_string(garbage.size()) + " bytes discarded)") != std::string::npos);
    CHECK(errors[1].find("error truncated block in MD0000108001000: scan data ended early") != std::string::npos);
    CHECK(errors[1].find("(" + std::to_string(truncated.size()) + " bytes discarded)") != std::string::npos);
    CHECK(lines_with(run.stdout_text, "scan GD stamp=1050ms steps=0-4 cluster=1 values=5 first=100mm").size() == 1);
    CHECK(lines_with(run.stdout_text, "incomplete: " + std::to_string(cut_off.size()) + " bytes").size() == 1);
    const std::size_t discarded = garbage.size() + truncated.size() + cut_off.size();
    CHECK(lines_with(run.stdout_text, "summary: " + std::to_string(bytes.size()) +
                                          " bytes; 1 replies, 1 scans, 2 errors (bad checksum 0, malformed line 0, "
                                          "unexpected echo 1, oversize line 0, truncated block 1, oversize block 0); " +
                                          std::to_string(discarded) + " bytes discarded (" +
                                          std::to_string(cut_off.size()) + " incomplete at the end)")
              .size() == 1);

    SECTION("--quiet keeps only the errors and the summary") {
        const auto quiet = run_r2dscan_decode({"--decode", file.str(), "--quiet"});
        CHECK(quiet.status == ExitStatus::exited(3));
        CHECK(lines_with(quiet.stdout_text, " reply VV").empty());
        CHECK(lines_with(quiet.stdout_text, " scan GD").empty());
        CHECK(lines_with(quiet.stdout_text, " error ").size() == 2);
        CHECK(lines_with(quiet.stdout_text, "summary: ").size() == 1);
    }
    SECTION("read as a byte log it is refused") {
        const auto as_log = run_r2dscan_decode({"--decode", file.str(), "--format", "bytelog"});
        CHECK(as_log.status == ExitStatus::exited(1));
        CHECK(as_log.stderr_text.find("not a byte log (bad magic") != std::string::npos);
    }
}

TEST_CASE("r2dscan --decode: a byte log decodes its device bytes connection by connection", "[driver][tool][decode]") {
    TempPath file("r2d-decode-log");
    const std::string vv = vv_reply();
    const std::string half = md_block("MD0000108001000", 2000, 1081).substr(0, 500);
    const std::string gd = md_block("GD0000000401", 3000, 5, true);
    {
        r2d::transport::ByteLogWriter w;
        REQUIRE(w.open(file.str(), "r2d byte log; hand-made"));
        using K = r2d::transport::RecordKind;
        REQUIRE(w.append(1'000'000'000, K::open, "tcp 127.0.0.1:10940"));
        REQUIRE(w.append(1'000'100'000, K::tx, "VV\njunk the host wrote\n"));  // never decoded
        REQUIRE(w.append(1'025'000'000, K::rx, vv.substr(0, 10)));
        REQUIRE(w.append(1'026'000'000, K::rx, vv.substr(10)));
        REQUIRE(w.append(1'100'000'000, K::rx, half));  // the connection ends inside a block
        REQUIRE(w.append(1'500'000'000, K::close, "timeout"));
        REQUIRE(w.append(2'000'000'000, K::open, "tcp 127.0.0.1:10940"));
        REQUIRE(w.append(2'050'000'000, K::rx, gd));
        REQUIRE(w.append(2'100'000'000, K::close, "closed by host"));
        w.close();
    }
    const auto run = run_r2dscan_decode({"--decode", file.str()});
    INFO(run.stdout_text << run.stderr_text);
    CHECK(run.status == ExitStatus::exited(3));  // a block was cut off by the connection's end
    CHECK(lines_with(run.stdout_text, "@" + std::to_string(vv.size()) + " t=0.026000s reply VV status=00").size() == 1);
    CHECK(lines_with(run.stdout_text, "incomplete: 500 bytes of an unfinished block or line at the end of a connection")
              .size() == 1);
    CHECK(lines_with(run.stdout_text, "t=1.050000s scan GD stamp=3000ms").size() == 1);
    CHECK(lines_with(run.stdout_text, " error ").empty());
    CHECK(lines_with(run.stdout_text, "summary: " + std::to_string(vv.size() + half.size() + gd.size()) +
                                          " bytes, 2 connections; 1 replies, 1 scans, 0 errors")
              .size() == 1);
}

TEST_CASE("r2dscan --decode: usage and file errors", "[driver][tool][decode]") {
    const auto both = run_r2dscan_decode({"--decode", "/tmp/x", "--tcp", "127.0.0.1:1"});
    CHECK(both.status == ExitStatus::exited(2));
    const auto missing = run_r2dscan_decode({"--decode", "/nonexistent/capture.bin"});
    CHECK(missing.status == ExitStatus::exited(1));
    CHECK(missing.stderr_text.find("r2dscan: --decode: /nonexistent/capture.bin: cannot open: No such file") !=
          std::string::npos);
    TempPath empty("r2d-decode-empty");
    write_file(empty.str(), "");
    const auto nothing = run_r2dscan_decode({"--decode", empty.str()});
    CHECK(nothing.status == ExitStatus::exited(3));  // nothing decoded
    CHECK(nothing.stdout_text.find("summary: 0 bytes; 0 replies, 0 scans, 0 errors") != std::string::npos);
}
