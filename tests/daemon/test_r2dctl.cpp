// r2dctl (tools/r2dctl.cpp) run as a program against the in-process control server: the
// commands, their output, and the exit codes for success, refusal, usage and no daemon; the
// files of r2dctl record read back by the independent reader of tests/support; and the issue's
// stalled-client acceptance run with r2dctl record as the recorder.
#include "control_test_util.hpp"
#include "support/cloud_file_reader.hpp"
#include "support/documented_cloud_file.hpp"

#include <catch2/catch.hpp>

#include <poll.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <span>
#include <sstream>

using namespace std::chrono_literals;
using nlohmann::json;
using r2d::test::ServerFixture;

namespace {

struct Run {
    int exit_code = -1;
    std::string out;
    std::string err;
};

/// Runs r2dctl with `args` to the end, collecting stdout and stderr. `limit` bounds a hang only
/// (r2dctl is killed after it, and the test fails on the exit code), it is not a measurement.
Run r2dctl(const std::vector<std::string>& args, std::chrono::seconds limit = 30s) {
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
    const auto end = std::chrono::steady_clock::now() + limit;
    while (open_fds > 0) {
        const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now());
        if (left.count() <= 0 || ::poll(fds, 2, static_cast<int>(left.count())) <= 0) break;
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

namespace {

namespace cf = r2d::test::cloud_file;

/// Reads a file r2dctl wrote with the independent reader; a refusal fails the test with its reason.
cf::CloudFile read_back(const std::string& path) {
    auto read = cf::read_cloud_file_at(path);
    if (const auto* e = std::get_if<cf::ReadError>(&read)) FAIL(path << " is refused by the independent reader: " << e->message());
    return std::get<cf::CloudFile>(std::move(read));
}

/// The scan a row came from: its scan field, or else its x, which make_frame sets to the scan
/// number exactly for the first point of every frame.
std::uint64_t seq_at(const cf::Element& e, std::size_t row) {
    if (const cf::Column* scan = e.find("scan")) return scan->unsigned_integer(row);
    return static_cast<std::uint64_t>(e.column("x").real(row));
}

std::vector<std::string> split_fields(const std::string& list) {
    std::vector<std::string> out;
    std::istringstream in(list);
    for (std::string name; std::getline(in, name, ',');) out.push_back(name);
    return out;
}

}  // namespace

// Every file r2dctl record writes (PLY and PCD, binary and ASCII; scans, sweeps and seconds;
// several field selections) is read back by the independent reader of tests/support: its header
// is the documented one (docs/r2dctl.md, "Files") and its points are exactly the published ones
// (make_frame's points are a function of the scan number), in order, none lost or repeated.
TEST_CASE("r2dctl record writes N scans, N sweeps or S seconds to PLY and PCD, read back with the published values", "[r2dctl]") {
    ServerFixture f;
    r2d::test::TempDir out;
    std::atomic<bool> done{false};
    constexpr std::size_t kScanPoints = 100;
    constexpr std::size_t kHalfPoints = 50;
    const auto whole_sweep_front = [](std::uint64_t seq) { return seq % 8 == 0 && (seq / 8) % 2 == 0 && (seq / 16) % 3 == 0; };
    std::thread publisher([&] {
        // Scans, and a half sweep every 8 scans alternating followed/front (the first is a
        // followed half, which a sweep recording must skip). Only every third sweep is whole:
        // the others' followed halves are marked incomplete and carry 30 points instead of 50,
        // so a recording that kept any part of them could not have 100 points. The 3 ms pace
        // leaves r2dctl a queue of 8 frames, ~24 ms, plus the socket buffer to fall behind.
        for (std::uint64_t seq = 1; !done; ++seq) {
            f.on_io([&] {
                f.server().publish_cloud(r2d::test::make_frame(r2d::daemon::CloudKind::scan, seq, kScanPoints));
                if (seq % 8 == 0) {
                    const std::uint64_t k = seq / 8;
                    const bool whole = (k / 2) % 3 == 0;
                    const bool bad = !whole && k % 2 == 1;
                    auto half = std::make_shared<r2d::daemon::CloudFrame>(
                        *r2d::test::make_frame(r2d::daemon::CloudKind::half_sweep, seq, bad ? 30 : kHalfPoints));
                    half->half = k % 2 == 1 ? r2d::daemon::SweepHalf::followed : r2d::daemon::SweepHalf::front;
                    half->sweep_id = k / 2;
                    half->complete = !bad;
                    if (!half->complete) half->incomplete_reason = "lost scans";
                    f.server().publish_cloud(half);
                }
            });
            std::this_thread::sleep_for(3ms);
        }
    });
    const std::vector<std::string> selections = {"", "x,y,z", "beam,x", "t,scan,intensity"};
    int run = 0;
    for (const char* extension : {"ply", "pcd"}) {
        for (const bool ascii : {false, true}) {
            for (const char* what : {"--scans", "--sweeps", "--seconds"}) {
                if (std::string(what) == "--seconds" && (std::string(extension) == "ply") == ascii) continue;  // two are enough
                const std::string fields = selections[static_cast<std::size_t>(run) % selections.size()];
                const std::string path = (out / ("r" + std::to_string(run++) + "." + extension)).string();
                std::vector<std::string> args = {"--socket", f.socket_path(), "record", what, std::string(what) == "--seconds" ? "0.3" : "3",
                                                 "-o", path};
                if (std::string(what) == "--sweeps") args[4] = "1";
                if (ascii) args.emplace_back("--ascii");
                if (!fields.empty()) args.insert(args.end(), {"--fields", fields});
                INFO("r2dctl record " << what << " " << args[4] << (ascii ? " --ascii" : "") << " --fields '" << fields << "' -o " << path);
                const Run r = r2dctl(args);
                INFO(r.err);
                REQUIRE(r.exit_code == 0);
                CHECK(r.err.find("dropped") == std::string::npos);

                const cf::CloudFile file = read_back(path);
                CHECK(file.format == (std::string(extension) == "ply" ? cf::Format::ply : cf::Format::pcd));
                const auto names = r2d::test::documented_order(fields.empty() ? std::vector<std::string>{"x", "y", "z", "intensity", "t", "scan", "beam"}
                                                                              : split_fields(fields));
                const cf::Element& e = file.elements.at(0);
                CHECK(r2d::test::check_documented_header(file, !ascii, names, e.count) == "");
                if (std::string(what) == "--sweeps") {
                    // The front half of a whole sweep, then its followed half, 8 scans later.
                    REQUIRE(e.count == 2 * kHalfPoints);
                    const std::uint64_t front = seq_at(e, 0);
                    CHECK(whole_sweep_front(front));
                    CHECK(seq_at(e, kHalfPoints) == front + 8);
                    const auto a = r2d::test::make_frame(r2d::daemon::CloudKind::half_sweep, front, kHalfPoints);
                    const auto b = r2d::test::make_frame(r2d::daemon::CloudKind::half_sweep, front + 8, kHalfPoints);
                    CHECK(r2d::test::compare_points(e, 0, std::span<const r2d::daemon::CloudPoint>(a->points)) == "");
                    CHECK(r2d::test::compare_points(e, kHalfPoints, std::span<const r2d::daemon::CloudPoint>(b->points)) == "");
                } else {
                    // Consecutive scans, each whole: none lost, none repeated.
                    if (std::string(what) == "--scans") CHECK(e.count == 3 * kScanPoints);
                    REQUIRE(e.count % kScanPoints == 0);
                    REQUIRE(e.count > 0);
                    const std::uint64_t first = seq_at(e, 0);
                    for (std::size_t k = 0; k < e.count / kScanPoints; ++k) {
                        REQUIRE(seq_at(e, k * kScanPoints) == first + k);
                        const auto frame = r2d::test::make_frame(r2d::daemon::CloudKind::scan, first + k, kScanPoints);
                        REQUIRE(r2d::test::compare_points(e, k * kScanPoints, std::span<const r2d::daemon::CloudPoint>(frame->points)) == "");
                    }
                }
            }
        }
    }
    done = true;
    publisher.join();

    const std::string ply = (out / "x.ply").string();
    CHECK(r2dctl({"--socket", f.socket_path(), "record", "--scans", "1", "-o", (out / "x.las").string()}).exit_code == 2);
    CHECK(r2dctl({"--socket", f.socket_path(), "record", "-o", ply}).exit_code == 2);
    CHECK(r2dctl({"--socket", f.socket_path(), "record", "--scans", "1", "--seconds", "1", "-o", ply}).exit_code == 2);
    CHECK(r2dctl({"--socket", f.socket_path(), "record", "--scans", "1", "--fields", "rgb", "-o", ply}).exit_code == 2);
}

// The acceptance run, with r2dctl record as the recorder: 35 s of scan frames at the
// scanner's 40 Hz (1081 points each) under the daemon's default limits; a client that watches
// scans reads nothing for the first 30 s. The recording holds every published scan once, in
// order, with the published values; the stalled client's DROPPED reports plus the frames it got
// add up to what was published, and STATUS says the same. catch_discover_tests makes this a
// ctest entry of its own (it takes ~36 s).
TEST_CASE("r2dctl record loses nothing while another client stalls for 30 s at 40 Hz, and the stalled client's drops are counted and reported",
          "[r2dctl][queue]") {
    ServerFixture f;  // the daemon's default limits
    r2d::test::TempDir out;
    const std::string path = (out / "stall.ply").string();
    constexpr std::uint64_t kFrames = 40 * 35;
    constexpr std::size_t kPoints = 1081;

    r2d::client::Connection stalled = f.connect();
    r2d::client::WatchRequest watch;
    watch.scans = true;
    REQUIRE(stalled.request(watch, 10s).cls == "WATCH");

    std::atomic<bool> started{false};
    std::atomic<bool> give_up{false};
    std::chrono::steady_clock::time_point start;
    std::thread publisher([&] {
        // From the moment r2dctl's WATCH has been answered (the stalled client's was request 1).
        while (!give_up && f.stats().requests < 2) std::this_thread::sleep_for(2ms);
        if (give_up) return;
        start = std::chrono::steady_clock::now();
        started = true;
        for (std::uint64_t seq = 1; seq <= kFrames && !give_up; ++seq) {
            std::this_thread::sleep_until(start + std::chrono::microseconds(25'000 * seq));
            f.on_io([&] { f.server().publish_cloud(r2d::test::make_frame(r2d::daemon::CloudKind::scan, seq, kPoints)); });
        }
    });
    struct Stalled {
        std::uint64_t got = 0;
        std::uint64_t reported = 0;
        std::uint64_t last_total = 0;      // DROPPED "total_frames" of the last report
        std::uint64_t unannounced_gaps = 0;
        std::uint64_t out_of_order = 0;
        std::uint64_t bad_payloads = 0;
        std::string error;
    } st;
    std::thread stalled_reader([&] {
        while (!started && !give_up) std::this_thread::sleep_for(2ms);
        if (!started) return;
        std::this_thread::sleep_until(start + 30s);
        try {
            bool gap_reported = false;
            for (std::uint64_t last = 0; last < kFrames;) {
                const r2d::client::Message m = stalled.read(10s);
                if (m.cls == "DROPPED") {
                    st.reported += m.json.at("frames").get<std::uint64_t>();
                    st.last_total = m.json.at("total_frames").get<std::uint64_t>();
                    gap_reported = true;
                }
                if (!m.cloud) continue;
                const std::uint64_t seq = m.cloud->header.first_scan;
                if (seq <= last) ++st.out_of_order;
                if (seq != last + 1 && !gap_reported) ++st.unannounced_gaps;
                const auto pts = m.cloud->points();
                if (pts.size() != kPoints || pts.back().scan != seq) ++st.bad_payloads;
                gap_reported = false;
                last = seq;
                ++st.got;
            }
        } catch (const std::exception& e) {
            st.error = e.what();
        }
    });

    const Run r = r2dctl({"--socket", f.socket_path(), "record", "--scans", std::to_string(kFrames), "-o", path}, 120s);
    give_up = true;
    publisher.join();
    stalled_reader.join();
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    CHECK(r.err.find("dropped") == std::string::npos);

    // The recording: every published scan once, in order, every value as published.
    const cf::CloudFile file = read_back(path);
    const cf::Element& e = file.elements.at(0);
    CHECK(r2d::test::check_documented_header(file, true, {"x", "y", "z", "intensity", "t", "scan", "beam"}, kFrames * kPoints) == "");
    REQUIRE(e.count == kFrames * kPoints);
    for (std::uint64_t k = 0; k < kFrames; ++k) {
        REQUIRE(seq_at(e, k * kPoints) == k + 1);
        const auto frame = r2d::test::make_frame(r2d::daemon::CloudKind::scan, k + 1, kPoints);
        REQUIRE(r2d::test::compare_points(e, k * kPoints, std::span<const r2d::daemon::CloudPoint>(frame->points)) == "");
    }

    // The stalled client: whole frames in order, each gap announced, and the drops add up.
    INFO(st.error);
    REQUIRE(st.error.empty());
    INFO("the stalled client received " << st.got << " of " << kFrames << " frames, " << st.reported << " reported dropped");
    CHECK(st.reported > 0);
    CHECK(st.got + st.reported == kFrames);
    CHECK(st.last_total == st.reported);
    CHECK(st.unannounced_gaps == 0);
    CHECK(st.out_of_order == 0);
    CHECK(st.bad_payloads == 0);
    const r2d::client::Message status = stalled.request(r2d::client::StatusRequest{}, 10s);
    CHECK(status.json["client"]["dropped_frames"] == st.reported);
    CHECK(f.stats().frames_dropped == st.reported);  // the recorder's share is none
    CHECK(f.stats().frames_published == kFrames);
}

TEST_CASE("r2dctl without a daemon exits 3 with a message", "[r2dctl]") {
    const Run r = r2dctl({"--socket", "/nonexistent/r2dlidard.sock", "status"});
    CHECK(r.exit_code == 3);
    CHECK(r.err.find("cannot connect") != std::string::npos);
}
