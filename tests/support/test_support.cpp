// The test-support code itself: ready-line parsing, child processes, the truth-file reader.
// (Its use against the real r2dsim is covered by test_sim_r2dsim, test_driver_e2e and test_interop.)
#include "support/child_process.hpp"
#include "support/control.hpp"
#include "support/scan_truth.hpp"
#include "support/sim_process.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <unistd.h>

using namespace r2d::test_support;

TEST_CASE("parse_ready_line reads every field and keeps unknown ones", "[support]") {
    const auto r = parse_ready_line("ready tcp=127.0.0.1:40123 pty=/tmp/x/tty control=/tmp/x/ctl.sock future=1");
    CHECK(r.text == "ready tcp=127.0.0.1:40123 pty=/tmp/x/tty control=/tmp/x/ctl.sock future=1");
    CHECK(r.tcp_host == "127.0.0.1");
    CHECK(r.tcp_port == 40123);
    CHECK(r.pty_path == "/tmp/x/tty");
    CHECK(r.control_path == "/tmp/x/ctl.sock");
    CHECK(r.field("future") == "1");
    CHECK(r.field("tcp") == "127.0.0.1:40123");
    CHECK(r.field("absent").empty());

    const auto pty_only = parse_ready_line("ready pty=/dev/pts/3");
    CHECK(pty_only.tcp_port == 0);
    CHECK(pty_only.tcp_host.empty());
    CHECK(pty_only.control_path.empty());
    CHECK(pty_only.pty_path == "/dev/pts/3");
}

TEST_CASE("parse_ready_line rejects malformed lines, naming them", "[support]") {
    for (const std::string bad : {"", "hello tcp=1.2.3.4:5", "ready tcp", "ready =x", "ready tcp=localhost",
                                  "ready tcp=1.2.3.4:", "ready tcp=1.2.3.4:0", "ready tcp=1.2.3.4:65536",
                                  "ready tcp=1.2.3.4:12ab", "ready tcp=:80"}) {
        INFO("'" << bad << "'");
        CHECK_THROWS_WITH(parse_ready_line(bad), Catch::Contains("'" + bad + "'"));
    }
}

TEST_CASE("run_program collects stdout, stderr and the exit status", "[support]") {
    const auto r = run_program("/bin/sh", {"-c", "echo out; echo err >&2; exit 3"});
    CHECK(r.stdout_text == "out\n");
    CHECK(r.stderr_text == "err\n");
    CHECK(r.status == ExitStatus::exited(3));
    CHECK_FALSE(r.timed_out);

    const auto killed = run_program("/bin/sh", {"-c", "kill -9 $$"});
    CHECK(killed.status == ExitStatus::signalled(SIGKILL));
    CHECK(killed.status.describe() == "signal 9");

    const auto hung = run_program("/bin/sh", {"-c", "exec sleep 30"}, std::chrono::milliseconds(300));
    CHECK(hung.timed_out);
    CHECK(hung.status == ExitStatus::signalled(SIGTERM));

    CHECK_THROWS_WITH(run_program("/nonexistent/r2d-program", {}), Catch::Contains("cannot spawn /nonexistent/r2d-program"));
}

TEST_CASE("ChildProcess::stop says whether SIGTERM was enough", "[support]") {
    {
        ChildProcess obeys("/bin/sh", {"-c", "exec sleep 30"}, Capture::stdout_only);
        const auto end = obeys.stop(std::chrono::seconds(10));
        CHECK(end.how == StopResult::How::ended_on_sigterm);
        CHECK(end.status == ExitStatus::signalled(SIGTERM));
        CHECK(obeys.stop(std::chrono::seconds(10)).description == end.description);  // idempotent
    }
    {
        // The shell says "ready" once its trap is set, so SIGTERM cannot arrive before it.
        ChildProcess ignores("/bin/sh", {"-c", "trap '' TERM; echo ready; while :; do sleep 0.05; done"},
                             Capture::stdout_only);
        char c = 0;
        REQUIRE(::read(ignores.stdout_fd(), &c, 1) == 1);
        const auto end = ignores.stop(std::chrono::milliseconds(300));
        CHECK(end.how == StopResult::How::killed_after_grace);
        CHECK(end.status == ExitStatus::signalled(SIGKILL));
        CHECK_THAT(end.description, Catch::StartsWith("did not stop on SIGTERM within 300 ms"));
    }
    {
        ChildProcess quick("/bin/true", {}, Capture::stdout_only);
        REQUIRE(quick.wait_for_exit(std::chrono::seconds(10)));
        const auto end = quick.stop(std::chrono::seconds(1));
        CHECK(end.how == StopResult::How::ended_before_stop);
        CHECK(end.description == "had already ended: exit 0");
    }
}

TEST_CASE("SimProcess explains a program that prints no ready line", "[support]") {
    CHECK_THROWS_WITH(SimProcess("/bin/sh", {"-c", "echo starting; exit 4"}, std::chrono::seconds(10)),
                      Catch::Contains("closed its stdout before printing a ready line (") &&
                          Catch::Contains("exit 4") && Catch::Contains("starting"));
    CHECK_THROWS_WITH(SimProcess("/bin/sh", {"-c", "echo waiting; exec sleep 30"}, std::chrono::milliseconds(300)),
                      Catch::Contains("no ready line within 300 ms") && Catch::Contains("waiting"));
}

TEST_CASE("control_request without a simulator fails with the client's reason", "[support]") {
    CHECK_THROWS_WITH(control_request("/nonexistent/r2d-ctl.sock", "stats"),
                      Catch::Contains("got no reply") && Catch::Contains("cannot connect to /nonexistent/r2d-ctl.sock"));
    CHECK_THROWS_WITH(control_request("/nonexistent/r2d-ctl.sock", "stats\nclear"), Catch::Contains("one line"));
}

TEST_CASE("read_truth_file reads complete lines and names a malformed one", "[support]") {
    char pattern[] = "/tmp/r2d-support-truth-XXXXXX";
    const int fd = ::mkstemp(pattern);
    REQUIRE(fd >= 0);
    ::close(fd);
    const std::string path = pattern;
    const std::string good =
        R"({"seq":4,"timestamp_ms":100,"command":"ME","start":0,"end":2,"cluster":1,)"
        R"("ranges_mm":[1,2000,65533],"intensities":[7,8,9],"truth_range_m":[null,2.0,65.5],"corrupted":true,"emit_ns":5})";
    std::ofstream(path) << good << "\n\n" << R"({"seq":5,"timest)";  // the last line is still being written
    const auto scans = read_truth_file(path);
    REQUIRE(scans.size() == 1);
    CHECK(scans[0].seq == 4);
    CHECK(scans[0].timestamp_ms == 100);
    CHECK(scans[0].command == "ME");
    CHECK(scans[0].end_step == 2);
    CHECK(scans[0].ranges_mm == std::vector<std::int64_t>{1, 2000, 65533});
    CHECK(scans[0].intensities == std::vector<std::int64_t>{7, 8, 9});
    REQUIRE(scans[0].truth_range_m.size() == 3);
    CHECK(std::isnan(scans[0].truth_range_m[0]));
    CHECK(scans[0].corrupted);
    CHECK(scans[0].emit_ns == 5);

    std::ofstream(path, std::ios::trunc) << good << "\n" << R"({"seq":5})" << "\n";
    CHECK_THROWS_WITH(read_truth_file(path), Catch::Contains(path + " line 2"));
    std::remove(path.c_str());
    CHECK_THROWS_WITH(read_truth_file(path), Catch::Contains("cannot open"));
}
