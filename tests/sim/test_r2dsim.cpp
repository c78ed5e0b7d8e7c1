// The r2dsim program: its CLI contract, config errors, control socket and truth file.
#include "posix_client.hpp"

#include "support/child_process.hpp"
#include "support/scan_truth.hpp"
#include "support/sim_process.hpp"

#include "r2d/scip/decoder.hpp"

#include <nlohmann/json.hpp>

#include <fstream>
#include <regex>
#include <vector>

using namespace r2d::sim::test;
using r2d::test_support::ExitStatus;
using r2d::test_support::ProgramResult;
using r2d::test_support::run_program;
using r2d::test_support::SimProcess;
using r2d::test_support::StopResult;

namespace {

/// Runs r2dsim to its end (at most 10 s; a program still running then is killed).
ProgramResult run_r2dsim(const std::vector<std::string>& args) { return run_program(R2DSIM_PATH, args); }

/// SIGTERM must end the simulator by itself, with exit code 0, well within the grace period.
void check_clean_exit_on_sigterm(SimProcess& sim) {
    const StopResult end = sim.stop(std::chrono::seconds(10));
    INFO("r2dsim ended: " << end.description);
    CHECK(end.how == StopResult::How::ended_on_sigterm);
    CHECK(end.status == ExitStatus::exited(0));
}

}  // namespace

TEST_CASE("r2dsim: config errors exit 2 naming file:line:column and the key", "[sim][r2dsim]") {
    TempDir dir;
    const std::string cfg = dir.file("bad.toml");
    std::ofstream(cfg) << "seed = 3\n[timing]\nscan_period_ms = 25\n  bogus_key = 1\n";
    const auto p = run_r2dsim({"--config", cfg, "--tcp", "127.0.0.1:0"});
    CHECK(p.status == ExitStatus::exited(2));
    CHECK_THAT(p.stderr_text, Catch::Contains(cfg + ":4:3: key 'timing.bogus_key': unknown key"));

    std::ofstream(cfg, std::ios::trunc) << "[range]\nsigma_mm = \"x\"\n";
    const auto q = run_r2dsim({"--config", cfg});
    CHECK(q.status == ExitStatus::exited(2));
    CHECK_THAT(q.stderr_text, Catch::Contains(cfg + ":2:12: key 'range.sigma_mm': expected a number"));

    CHECK(run_r2dsim({"--config", dir.file("none.toml")}).status == ExitStatus::exited(2));
    CHECK(run_r2dsim({"--tcp", "localhost"}).status == ExitStatus::exited(2));
    CHECK(run_r2dsim({"--no-tcp"}).status == ExitStatus::exited(2));
    CHECK(run_r2dsim({"--frobnicate"}).status == ExitStatus::exited(2));
}

TEST_CASE("r2dsim: ready line, control socket, truth file, clean exit on SIGTERM", "[sim][r2dsim]") {
    TempDir dir;
    const std::string link = dir.file("tty"), sock = dir.file("ctl.sock"), truth = dir.file("truth.jsonl");
    SimProcess p(R2DSIM_PATH,
                 {"--config", R2D_SOURCE_DIR "/config/sim/utm30lx-room.toml", "--seed", "5", "--tcp", "127.0.0.1:0",
                  "--pty", link, "--control", sock, "--scan-truth", truth, "--log-level", "warn"},
                 std::chrono::seconds(10));
    // The ready line is the first thing on stdout, exactly in this form.
    CHECK(p.stdout_before_ready().empty());
    const std::string& ready = p.ready().text;
    std::smatch m;
    const std::regex re("ready tcp=127\\.0\\.0\\.1:([0-9]+) pty=" + link + " control=" + sock +
                        " priority=(fifo:10|nice:-10|normal)");
    REQUIRE(std::regex_match(ready, m, re));
    const auto port = static_cast<std::uint16_t>(std::stoi(m[1]));
    CHECK(p.ready().tcp_port == port);
    CHECK(exists(link));

    // Bad control requests are answered, and the socket keeps working.
    {
        Fd c(unix_connect(sock));
        REQUIRE(c.fd >= 0);
        write_all(c.fd, "bogus\ncorrupt 7\n" + std::string(5000, 'x') + "\nstall -1\nstats\n");
        const std::string replies = read_until(c.fd, "ok {", 5000);
        const std::string rest = read_until(c.fd, "}\n", 5000);
        CHECK_THAT(replies, Catch::StartsWith("error: unknown request 'bogus'"));
        CHECK_THAT(replies, Catch::Contains("\nerror: usage: corrupt RATE"));
        CHECK_THAT(replies, Catch::Contains("\nerror: request too long\n"));
        CHECK_THAT(replies, Catch::Contains("\nerror: usage: stall MS"));
    }
    CHECK(p.control("corrupt 1") == "ok");

    Fd t(tcp_connect(port));
    REQUIRE(t.fd >= 0);
    write_all(t.fd, "MD0000108001002\n");
    const std::string bytes = read_until(t.fd, "MD0000108001000\n99b\n") + read_until(t.fd, "\n\n", 2000);
    struct Sink {
        int replies = 0, checksum_errors = 0;
        void on_reply(const r2d::scip::Reply&) { ++replies; }
        void on_error(const r2d::scip::DecodeError& e) {
            if (e.kind == r2d::scip::DecodeErrorKind::bad_checksum) ++checksum_errors;
        }
    } sink;
    r2d::scip::Decoder dec;
    dec.feed_all(bytes, sink);
    CHECK(sink.replies == 1);          // the acknowledgement
    CHECK(sink.checksum_errors == 2);  // both scans corrupted
    std::vector<r2d::test_support::TruthScan> lines;
    REQUIRE(eventually([&] {
        lines = r2d::test_support::read_truth_file(truth);
        return lines.size() == 2;
    }));
    CHECK(lines[0].corrupted);
    CHECK(lines[1].ranges_mm.size() == 1081);
    const auto stats = p.stats();
    CHECK(stats["scans_sent"] == 2);
    CHECK(stats["scans_corrupted"] == 2);

    check_clean_exit_on_sigterm(p);
    CHECK_FALSE(exists(link));
    CHECK_FALSE(exists(sock));
}

TEST_CASE("r2dsim ctl: one request, the reply printed, exit 0 on ok and 1 on error", "[sim][r2dsim][ctl]") {
    TempDir dir;
    const std::string sock = dir.file("ctl.sock"), cfg = dir.file("scenario.toml");
    // A scripted scenario without any control client: unplugged from 300 ms to 500 ms.
    std::ofstream(cfg) << "[[faults.schedule]]\nat_ms = 300\nkind = \"unplug\"\nduration_ms = 200\n";
    SimProcess sim(R2DSIM_PATH, {"--config", cfg, "--tcp", "127.0.0.1:0", "--control", sock, "--log-level", "warn"},
                   std::chrono::seconds(10));
    REQUIRE_THAT(sim.ready().text, Catch::StartsWith("ready tcp="));

    const auto ctl = [&](std::vector<std::string> args, std::string& out, std::string& err) {
        args.insert(args.begin(), "ctl");
        const ProgramResult c = run_r2dsim(args);
        out = c.stdout_text;
        err = c.stderr_text;
        return c.status;
    };
    const auto exit_code = ExitStatus::exited;
    std::string out, err;
    CHECK(ctl({sock, "corrupt_line status 0.5"}, out, err) == exit_code(0));
    CHECK(out == "ok\n");
    CHECK(err.empty());
    CHECK(ctl({sock, "truncate", "0.25"}, out, err) == exit_code(0));  // words are joined
    CHECK(out == "ok\n");
    CHECK(ctl({sock, "stall", "-1"}, out, err) == exit_code(1));  // an option-like word is still the request
    CHECK(out == "error: usage: stall MS (0..3600000)\n");
    CHECK(ctl({sock, "bogus"}, out, err) == exit_code(1));
    CHECK_THAT(out, Catch::StartsWith("error: unknown request 'bogus'"));
    CHECK(ctl({dir.file("absent.sock"), "stats"}, out, err) == exit_code(1));
    CHECK(out.empty());
    CHECK_THAT(err, Catch::StartsWith("r2dsim ctl: cannot connect to " + dir.file("absent.sock") + ": "));
    CHECK(ctl({sock, "stats\nclear"}, out, err) == exit_code(2));
    CHECK_THAT(err, Catch::Contains("one line"));
    CHECK(ctl({sock}, out, err) == exit_code(2));

    // The scheduled unplug happened on its own; stats through the client.
    REQUIRE(eventually([&] {
        if (ctl({sock, "stats"}, out, err) != exit_code(0)) return false;
        const auto j = nlohmann::json::parse(out.substr(3));
        return j["unplugs"] == 1 && j["scheduled_faults_applied"] == 1;
    }, 10000));
    CHECK_THAT(out, Catch::StartsWith("ok {\"scans_sent\":0,"));

    check_clean_exit_on_sigterm(sim);
}
