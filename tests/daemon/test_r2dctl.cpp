// r2dctl (tools/r2dctl.cpp) run as a program against the in-process control server: the
// commands, their output, and the exit codes for success, refusal, usage and no daemon.
#include "control_test_util.hpp"

#include <catch2/catch.hpp>

#include <poll.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>

using namespace std::chrono_literals;
using nlohmann::json;
using r2d::test::ServerFixture;

namespace {

struct Run {
    int exit_code = -1;
    std::string out;
    std::string err;
};

/// Runs r2dctl with `args` to the end, collecting stdout and stderr.
Run r2dctl(const std::vector<std::string>& args) {
    int out_pipe[2];
    int err_pipe[2];
    REQUIRE(::pipe(out_pipe) == 0);
    REQUIRE(::pipe(err_pipe) == 0);
    std::vector<std::string> argv_s = {R2DCTL_PATH};
    argv_s.insert(argv_s.end(), args.begin(), args.end());
    const pid_t pid = ::fork();
    REQUIRE(pid >= 0);
    if (pid == 0) {
        ::dup2(out_pipe[1], STDOUT_FILENO);
        ::dup2(err_pipe[1], STDERR_FILENO);
        ::close(out_pipe[0]);
        ::close(err_pipe[0]);
        std::vector<char*> argv;
        for (auto& a : argv_s) argv.push_back(a.data());
        argv.push_back(nullptr);
        ::execv(argv[0], argv.data());
        ::_exit(127);
    }
    ::close(out_pipe[1]);
    ::close(err_pipe[1]);
    Run run;
    pollfd fds[2] = {{out_pipe[0], POLLIN, 0}, {err_pipe[0], POLLIN, 0}};
    int open_fds = 2;
    char buf[4096];
    while (open_fds > 0) {
        if (::poll(fds, 2, 30'000) <= 0) break;  // bounds a hang only
        for (int i = 0; i < 2; ++i) {
            if (fds[i].fd < 0 || fds[i].revents == 0) continue;
            const ssize_t n = ::read(fds[i].fd, buf, sizeof buf);
            if (n <= 0) {
                ::close(fds[i].fd);
                fds[i].fd = -1;
                --open_fds;
            } else {
                (i == 0 ? run.out : run.err).append(buf, static_cast<std::size_t>(n));
            }
        }
    }
    for (auto& p : fds)
        if (p.fd >= 0) {
            ::kill(pid, SIGKILL);
            ::close(p.fd);
        }
    int status = 0;
    ::waitpid(pid, &status, 0);
    run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    return run;
}

}  // namespace

TEST_CASE("r2dctl status, devices and config print the daemon's objects", "[r2dctl]") {
    ServerFixture f;
    Run r = r2dctl({"--socket", f.socket_path(), "status"});
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    const json status = json::parse(r.out);
    CHECK(status["class"] == "STATUS");
    CHECK(status["mode"] == "idle");
    CHECK_FALSE(status.contains("id"));

    r = r2dctl({"--socket", f.socket_path(), "--compact", "devices"});
    REQUIRE(r.exit_code == 0);
    CHECK(std::count(r.out.begin(), r.out.end(), '\n') == 1);
    CHECK(json::parse(r.out)["devices"][0]["model"] == "UTM-30LX");

    r = r2dctl({"--socket", f.socket_path(), "config"});
    REQUIRE(r.exit_code == 0);
    CHECK(json::parse(r.out)["config"]["pan"]["speed_deg_s"] == 20.0);
}

TEST_CASE("r2dctl mode, calibrate and ptu: success, the daemon's refusal, bad usage", "[r2dctl]") {
    ServerFixture f;
    Run r = r2dctl({"--socket", f.socket_path(), "mode", "capture", "--speed", "25"});
    REQUIRE(r.exit_code == 0);
    CHECK(json::parse(r.out)["mode"] == "capture");

    r = r2dctl({"--socket", f.socket_path(), "mode", "--speed", "80"});
    CHECK(r.exit_code == 1);  // the backend's own limit
    CHECK(r.err.find("speed_deg_s") != std::string::npos);
    r = r2dctl({"--socket", f.socket_path(), "mode", "--speed", "500"});
    CHECK(r.exit_code == 1);  // the protocol's range, refused by the server
    CHECK(r.err.find("(0, 100]") != std::string::npos);
    CHECK(r2dctl({"--socket", f.socket_path(), "mode", "fly"}).exit_code == 2);
    CHECK(r2dctl({"--socket", f.socket_path(), "mode"}).exit_code == 2);

    r = r2dctl({"--socket", f.socket_path(), "calibrate", "--sweeps", "2"});
    REQUIRE(r.exit_code == 0);
    CHECK(json::parse(r.out)["state"] == "started");
    CHECK(r2dctl({"--socket", f.socket_path(), "calibrate"}).exit_code == 1);  // already running
    CHECK(json::parse(r2dctl({"--socket", f.socket_path(), "calibrate", "--query"}).out)["state"] == "running");
    CHECK(r2dctl({"--socket", f.socket_path(), "calibrate", "--query", "--cancel"}).exit_code == 2);

    r = r2dctl({"--socket", f.socket_path(), "ptu", "goto", "--pan", "45", "--tilt", "-3.75"});
    REQUIRE(r.exit_code == 0);
    CHECK(json::parse(r.out)["tilt_deg"] == -3.75);
    CHECK(r2dctl({"--socket", f.socket_path(), "ptu", "goto", "--tilt", "-60"}).exit_code == 1);
    CHECK(r2dctl({"--socket", f.socket_path(), "ptu", "goto"}).exit_code == 2);
    CHECK(r2dctl({"--socket", f.socket_path(), "ptu", "halt"}).exit_code == 0);
    CHECK(r2dctl({"--socket", f.socket_path(), "ptu"}).exit_code == 2);

    const auto ptus = f.on_io([&] { return f.backend.ptu_requests; });
    REQUIRE(ptus.size() == 3);
    CHECK(ptus[0].pan_deg == 45.0);
}

TEST_CASE("r2dctl watch prints NDJSON and stops after -n clouds", "[r2dctl]") {
    ServerFixture f;
    std::atomic<bool> done{false};
    std::thread publisher([&] {
        // Until r2dctl has what it wants (it connects at some point: publish all along).
        for (std::uint64_t seq = 1; !done; ++seq) {
            f.on_io([&] { f.server().publish_cloud(r2d::test::make_frame(r2d::daemon::CloudKind::scan, seq, 100)); });
            std::this_thread::sleep_for(2ms);
        }
    });
    const Run r = r2dctl({"--socket", f.socket_path(), "watch", "--scans", "--fields", "x,y,z", "-n", "3"});
    done = true;
    publisher.join();
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    std::istringstream lines(r.out);
    std::string line;
    int clouds = 0;
    while (std::getline(lines, line)) {
        const json j = json::parse(line);  // every line is one JSON object
        if (j["class"] == "CLOUD") {
            ++clouds;
            CHECK(j["point_step"] == 12);
            CHECK(j["count"] == 100);
        }
    }
    CHECK(clouds == 3);
    CHECK(r2dctl({"--socket", f.socket_path(), "watch"}).exit_code == 2);  // nothing to watch
    CHECK(r2dctl({"--socket", f.socket_path(), "watch", "--scans", "--fields", "rgb"}).exit_code == 2);
}

TEST_CASE("r2dctl calibrate --wait follows the events to the result", "[r2dctl]") {
    ServerFixture f;
    std::atomic<bool> done{false};
    std::thread daemon_side([&] {
        // Once the calibration has started, report progress and then the result.
        while (!done && !f.on_io([&] { return f.backend.calibrating; })) std::this_thread::sleep_for(2ms);
        f.on_io([&] {
            f.server().publish_event({{"class", "CALIBRATE"}, {"state", "progress"}, {"stage", "sweep"}, {"progress", 0.5}});
            f.server().publish_event({{"class", "CALIBRATE"}, {"state", "result"}, {"accepted", true}, {"alpha_deg", 3.75}});
        });
    });
    const Run r = r2dctl({"--socket", f.socket_path(), "calibrate", "--wait"});
    done = true;
    daemon_side.join();
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    CHECK(json::parse(r.out)["alpha_deg"] == 3.75);
    CHECK(r.err.find("\"progress\"") != std::string::npos);  // not a terminal: progress as JSON lines
}

TEST_CASE("r2dctl record writes N scans or N sweeps to PLY and PCD", "[r2dctl]") {
    ServerFixture f;
    r2d::test::TempDir out;
    std::atomic<bool> done{false};
    std::thread publisher([&] {
        // Scans, and a half sweep every 8 scans alternating followed/front (the first is a
        // followed half, which a sweep recording must skip). Only every third sweep is whole:
        // the others' followed halves are marked incomplete and carry 30 points instead of 50,
        // so a recording that kept any part of them could not have 100 points.
        for (std::uint64_t seq = 1; !done; ++seq) {
            f.on_io([&] {
                f.server().publish_cloud(r2d::test::make_frame(r2d::daemon::CloudKind::scan, seq, 100));
                if (seq % 8 == 0) {
                    const std::uint64_t k = seq / 8;
                    const bool whole = (k / 2) % 3 == 0;
                    const bool bad = !whole && k % 2 == 1;
                    auto half = std::make_shared<r2d::daemon::CloudFrame>(
                        *r2d::test::make_frame(r2d::daemon::CloudKind::half_sweep, seq, bad ? 30 : 50));
                    half->half = k % 2 == 1 ? r2d::daemon::SweepHalf::followed : r2d::daemon::SweepHalf::front;
                    half->sweep_id = k / 2;
                    half->complete = !bad;
                    if (!half->complete) half->incomplete_reason = "lost scans";
                    f.server().publish_cloud(half);
                }
            });
            std::this_thread::sleep_for(1ms);
        }
    });
    const std::string pcd = (out / "scans.pcd").string();
    Run r = r2dctl({"--socket", f.socket_path(), "record", "--scans", "3", "--ascii", "--fields", "x,y,z", "-o", pcd});
    INFO(r.err);
    CHECK(r.exit_code == 0);
    const std::string pcd_text = r2d::test::read_file(pcd);
    CHECK(pcd_text.find("FIELDS x y z\n") != std::string::npos);
    CHECK(pcd_text.find("POINTS 300\n") != std::string::npos);

    const std::string ply = (out / "sweeps.ply").string();
    r = r2dctl({"--socket", f.socket_path(), "record", "--sweeps", "1", "-o", ply});
    CHECK(r.exit_code == 0);
    INFO(r.err);
    const std::string ply_text = r2d::test::read_file(ply);
    CHECK(ply_text.find("element vertex 100\n") != std::string::npos);  // two halves of 50
    const auto body = ply_text.substr(ply_text.find("end_header\n") + 11);
    CHECK(body.size() == 100 * 26);
    done = true;
    publisher.join();

    CHECK(r2dctl({"--socket", f.socket_path(), "record", "--scans", "1", "-o", (out / "x.las").string()}).exit_code == 2);
    CHECK(r2dctl({"--socket", f.socket_path(), "record", "-o", ply}).exit_code == 2);
    CHECK(r2dctl({"--socket", f.socket_path(), "record", "--scans", "1", "--seconds", "1", "-o", ply}).exit_code == 2);
}

TEST_CASE("r2dctl without a daemon exits 3 with a message", "[r2dctl]") {
    const Run r = r2dctl({"--socket", "/nonexistent/r2dlidard.sock", "status"});
    CHECK(r.exit_code == 3);
    CHECK(r.err.find("cannot connect") != std::string::npos);
}
