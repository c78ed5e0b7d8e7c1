// The r2dsim program: its CLI contract, config errors, control socket and truth file.
#include "posix_client.hpp"

#include "r2d/scip/decoder.hpp"

#include <nlohmann/json.hpp>

#include <csignal>
#include <fstream>
#include <regex>
#include <sys/wait.h>
#include <vector>

using namespace r2d::sim::test;

namespace {

struct Process {
    pid_t pid = -1;
    Fd out, err;

    explicit Process(std::vector<std::string> args) {
        int o[2], e[2];
        REQUIRE(::pipe2(o, O_CLOEXEC) == 0);
        REQUIRE(::pipe2(e, O_CLOEXEC) == 0);
        args.insert(args.begin(), R2DSIM_PATH);
        pid = ::fork();
        REQUIRE(pid >= 0);
        if (pid == 0) {
            ::dup2(o[1], 1);
            ::dup2(e[1], 2);
            std::vector<char*> argv;
            for (auto& a : args) argv.push_back(a.data());
            argv.push_back(nullptr);
            ::execv(argv[0], argv.data());
            ::_exit(127);
        }
        ::close(o[1]);
        ::close(e[1]);
        out.reset(o[0]);
        err.reset(e[0]);
    }
    ~Process() {
        if (pid > 0) {
            ::kill(pid, SIGKILL);
            ::waitpid(pid, nullptr, 0);
        }
    }
    /// Exit code, or -1 when it did not exit within the timeout.
    int wait(int timeout_ms = 10000) {
        int status = 0;
        const bool done = eventually([&] { return ::waitpid(pid, &status, WNOHANG) == pid; }, timeout_ms);
        if (!done) return -1;
        pid = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    }
    std::string stderr_text() { return read_until(err.fd, "\x01never", 3000); }
};

}  // namespace

TEST_CASE("r2dsim: config errors exit 2 naming file:line:column and the key", "[sim][r2dsim]") {
    TempDir dir;
    const std::string cfg = dir.file("bad.toml");
    std::ofstream(cfg) << "seed = 3\n[timing]\nscan_period_ms = 25\n  bogus_key = 1\n";
    Process p({"--config", cfg, "--tcp", "127.0.0.1:0"});
    CHECK(p.wait() == 2);
    CHECK_THAT(p.stderr_text(), Catch::Contains(cfg + ":4:3: key 'timing.bogus_key': unknown key"));

    std::ofstream(cfg, std::ios::trunc) << "[range]\nsigma_mm = \"x\"\n";
    Process q({"--config", cfg});
    CHECK(q.wait() == 2);
    CHECK_THAT(q.stderr_text(), Catch::Contains(cfg + ":2:12: key 'range.sigma_mm': expected a number"));

    Process missing({"--config", dir.file("none.toml")});
    CHECK(missing.wait() == 2);
    Process bad_tcp({"--tcp", "localhost"});
    CHECK(bad_tcp.wait() == 2);
    Process no_transport({"--no-tcp"});
    CHECK(no_transport.wait() == 2);
    Process bad_option({"--frobnicate"});
    CHECK(bad_option.wait() == 2);
}

TEST_CASE("r2dsim: ready line, control socket, truth file, clean exit on SIGTERM", "[sim][r2dsim]") {
    TempDir dir;
    const std::string link = dir.file("tty"), sock = dir.file("ctl.sock"), truth = dir.file("truth.jsonl");
    Process p({"--config", R2D_SOURCE_DIR "/config/sim/utm30lx-room.toml", "--seed", "5", "--tcp", "127.0.0.1:0",
               "--pty", link, "--control", sock, "--scan-truth", truth, "--log-level", "warn"});
    const std::string ready = read_until(p.out.fd, "\n", 10000);
    std::smatch m;
    const std::regex re("ready tcp=127\\.0\\.0\\.1:([0-9]+) pty=" + link + " control=" + sock + "\n");
    REQUIRE(std::regex_match(ready, m, re));
    const auto port = static_cast<std::uint16_t>(std::stoi(m[1]));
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
    CHECK(control(sock, "corrupt 1") == "ok");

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
    std::vector<nlohmann::json> lines;
    REQUIRE(eventually([&] {
        std::ifstream in(truth);
        lines.clear();
        for (std::string l; std::getline(in, l);) lines.push_back(nlohmann::json::parse(l));
        return lines.size() == 2;
    }));
    CHECK(lines[0]["corrupted"] == true);
    CHECK(lines[1]["ranges_mm"].size() == 1081);
    const auto stats = nlohmann::json::parse(control(sock, "stats").substr(3));
    CHECK(stats["scans_sent"] == 2);
    CHECK(stats["scans_corrupted"] == 2);

    ::kill(p.pid, SIGTERM);
    CHECK(p.wait() == 0);
    CHECK_FALSE(exists(link));
    CHECK_FALSE(exists(sock));
}

TEST_CASE("r2dsim ctl: one request, the reply printed, exit 0 on ok and 1 on error", "[sim][r2dsim][ctl]") {
    TempDir dir;
    const std::string sock = dir.file("ctl.sock"), cfg = dir.file("scenario.toml");
    // A scripted scenario without any control client: unplugged from 300 ms to 500 ms.
    std::ofstream(cfg) << "[[faults.schedule]]\nat_ms = 300\nkind = \"unplug\"\nduration_ms = 200\n";
    Process sim({"--config", cfg, "--tcp", "127.0.0.1:0", "--control", sock, "--log-level", "warn"});
    REQUIRE_THAT(read_until(sim.out.fd, "\n", 10000), Catch::StartsWith("ready tcp="));

    const auto ctl = [&](std::vector<std::string> args, std::string& out, std::string& err) {
        args.insert(args.begin(), "ctl");
        Process c(std::move(args));
        const int rc = c.wait();
        out = read_until(c.out.fd, "\x01never", 2000);
        err = c.stderr_text();
        return rc;
    };
    std::string out, err;
    CHECK(ctl({sock, "corrupt_line status 0.5"}, out, err) == 0);
    CHECK(out == "ok\n");
    CHECK(err.empty());
    CHECK(ctl({sock, "truncate", "0.25"}, out, err) == 0);  // words are joined
    CHECK(out == "ok\n");
    CHECK(ctl({sock, "stall", "-1"}, out, err) == 1);  // an option-like word is still the request
    CHECK(out == "error: usage: stall MS (0..3600000)\n");
    CHECK(ctl({sock, "bogus"}, out, err) == 1);
    CHECK_THAT(out, Catch::StartsWith("error: unknown request 'bogus'"));
    CHECK(ctl({dir.file("absent.sock"), "stats"}, out, err) == 1);
    CHECK(out.empty());
    CHECK_THAT(err, Catch::StartsWith("r2dsim ctl: cannot connect to " + dir.file("absent.sock") + ": "));
    CHECK(ctl({sock, "stats\nclear"}, out, err) == 2);
    CHECK_THAT(err, Catch::Contains("one line"));
    CHECK(ctl({sock}, out, err) == 2);

    // The scheduled unplug happened on its own; stats through the client.
    REQUIRE(eventually([&] {
        if (ctl({sock, "stats"}, out, err) != 0) return false;
        const auto j = nlohmann::json::parse(out.substr(3));
        return j["unplugs"] == 1 && j["scheduled_faults_applied"] == 1;
    }, 10000));
    CHECK_THAT(out, Catch::StartsWith("ok {\"scans_sent\":0,"));

    ::kill(sim.pid, SIGTERM);
    CHECK(sim.wait() == 0);
}
