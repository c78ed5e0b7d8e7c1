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

#include <algorithm>
#include <atomic>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <fstream>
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

/// r2dctl started with its stdout and stderr on pipes.
struct Child {
    pid_t pid = -1;
    int out_fd = -1;
    int err_fd = -1;
};

Child spawn(const std::vector<std::string>& args) {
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
    return {pid, out_pipe[0], err_pipe[0]};
}

/// Collects a child's stdout and stderr until it ends. `limit` bounds a hang only (the child is
/// killed after it, and the test fails on the exit code), it is not a measurement.
Run collect(Child child, std::chrono::seconds limit = 30s) {
    Run run;
    pollfd fds[2] = {{child.out_fd, POLLIN, 0}, {child.err_fd, POLLIN, 0}};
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
            ::kill(child.pid, SIGKILL);
            ::close(p.fd);
        }
    int status = 0;
    ::waitpid(child.pid, &status, 0);
    run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    return run;
}

/// Runs r2dctl with `args` to the end, collecting stdout and stderr.
Run r2dctl(const std::vector<std::string>& args, std::chrono::seconds limit = 30s) { return collect(spawn(args), limit); }

/// The summary line of a gap-free recording.
constexpr const char* no_gaps_summary = "0 frames dropped by the daemon: no gaps";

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
                CHECK(r.err.find(no_gaps_summary) != std::string::npos);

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
    CHECK(r.err.find(no_gaps_summary) != std::string::npos);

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

namespace {

/// The scans of a recording of scan frames of `points` points each: each block of rows must be
/// one whole published scan with the published values (make_frame), in increasing order.
/// Returns their sequence numbers.
std::vector<std::uint64_t> recorded_scans(const cf::Element& e, std::size_t points) {
    REQUIRE(e.count % points == 0);
    std::vector<std::uint64_t> seqs;
    for (std::size_t k = 0; k < e.count / points; ++k) {
        const std::uint64_t seq = seq_at(e, k * points);
        if (!seqs.empty()) REQUIRE(seq > seqs.back());
        const auto frame = r2d::test::make_frame(r2d::daemon::CloudKind::scan, seq, points);
        REQUIRE(r2d::test::compare_points(e, k * points, std::span<const r2d::daemon::CloudPoint>(frame->points)) == "");
        seqs.push_back(seq);
    }
    return seqs;
}

/// Publishes scan frames of `points` points every `pace` until destroyed.
class ScanPublisher {
public:
    ScanPublisher(ServerFixture& f, std::size_t points, std::chrono::microseconds pace)
        : thread_([this, &f, points, pace] {
              for (std::uint64_t seq = 1; !done_; ++seq) {
                  f.on_io([&] { f.server().publish_cloud(r2d::test::make_frame(r2d::daemon::CloudKind::scan, seq, points)); });
                  std::this_thread::sleep_for(pace);
              }
          }) {}
    ScanPublisher(const ScanPublisher&) = delete;
    ScanPublisher& operator=(const ScanPublisher&) = delete;
    ~ScanPublisher() {
        done_ = true;
        thread_.join();
    }

private:
    std::atomic<bool> done_{false};
    std::thread thread_;
};

std::vector<std::string> names_in(const std::filesystem::path& dir) {
    std::vector<std::string> out;
    for (const auto& e : std::filesystem::directory_iterator(dir)) out.push_back(e.path().filename().string());
    std::sort(out.begin(), out.end());
    return out;
}

}  // namespace

// SIGINT and SIGTERM end a recording cleanly: the file holds the whole scans received until
// then, read back by the independent reader with every value as published, the summary says it
// was interrupted and how many points it holds, and no temporary is left beside it. (That the
// summary says "interrupted" is what shows it stopped at the signal: no elapsed-time check.)
TEST_CASE("r2dctl record --seconds 30 ends on SIGINT or SIGTERM with a valid file of the scans so far, exit 0", "[r2dctl][signal]") {
    constexpr std::size_t kPoints = 100;
    for (const int sig : {SIGINT, SIGTERM}) {
        ServerFixture f;
        r2d::test::TempDir out;
        const ScanPublisher publisher(f, kPoints, 3ms);
        const bool ascii = sig == SIGTERM;
        const std::string name = sig == SIGINT ? "int.ply" : "term.pcd";
        std::vector<std::string> args = {"--socket", f.socket_path(), "record", "--seconds", "30", "-o", (out / name).string()};
        if (ascii) args.emplace_back("--ascii");
        INFO("signal " << sig << ", " << name << (ascii ? " --ascii" : ""));
        const Child child = spawn(args);
        // r2dctl is the only client: once 300 frames went to its queue (more than the queue and
        // the socket buffer hold), it has read some.
        REQUIRE(f.wait_until([](const r2d::daemon::ControlServerStats& s) { return s.frames_queued >= 300; }));
        REQUIRE(::kill(child.pid, sig) == 0);
        const Run r = collect(child, 40s);
        INFO(r.err);
        REQUIRE(r.exit_code == 0);
        CHECK(r.err.find(sig == SIGINT ? "interrupted by SIGINT" : "interrupted by SIGTERM") != std::string::npos);
        CHECK(r.err.find("the file holds the whole scans recorded until then") != std::string::npos);
        CHECK(r.err.find(no_gaps_summary) != std::string::npos);
        CHECK(r.err.find("0 incomplete half sweeps skipped") != std::string::npos);

        const cf::CloudFile file = read_back((out / name).string());
        const cf::Element& e = file.elements.at(0);
        CHECK(r2d::test::check_documented_header(file, !ascii, {"x", "y", "z", "intensity", "t", "scan", "beam"}, e.count) == "");
        const auto seqs = recorded_scans(e, kPoints);
        REQUIRE_FALSE(seqs.empty());
        CHECK(seqs.back() - seqs.front() + 1 == seqs.size());  // consecutive: nothing lost
        CHECK(r.err.find(std::to_string(e.count) + " points from " + std::to_string(seqs.size()) + " scans written to") != std::string::npos);
        CHECK(names_in(out.path()) == std::vector<std::string>{name});
    }
}

// Interrupted before the first whole sweep: no file (one already at the path is left as it
// was), "nothing recorded", and 128 + the signal, the shell's code for death by that signal.
TEST_CASE("r2dctl record interrupted before anything was recorded writes nothing and exits 128 + the signal", "[r2dctl][signal]") {
    for (const int sig : {SIGINT, SIGTERM}) {
        ServerFixture f;  // publishes nothing: no sweep ever arrives
        r2d::test::TempDir out;
        const auto path = out / "before.ply";
        { std::ofstream(path) << "an earlier recording\n"; }
        const Child child = spawn({"--socket", f.socket_path(), "record", "--sweeps", "1", "-o", path.string()});
        REQUIRE(f.wait_until([](const r2d::daemon::ControlServerStats& s) { return s.requests >= 1; }));  // its WATCH
        REQUIRE(::kill(child.pid, sig) == 0);
        const Run r = collect(child, 40s);
        INFO(r.err);
        CHECK(r.exit_code == 128 + sig);
        CHECK(r.err.find("nothing recorded") != std::string::npos);
        CHECK(r.err.find("nothing written to " + path.string()) != std::string::npos);
        std::ifstream in(path);
        std::string kept;
        std::getline(in, kept);
        CHECK(kept == "an earlier recording");
        CHECK(names_in(out.path()) == std::vector<std::string>{"before.ply"});
    }
}

// An output that cannot be written is refused before anything is recorded (before connecting,
// so even without a daemon), with the path and the system's reason, exit 1, and nothing left.
TEST_CASE("r2dctl record to an unwritable place: a clear error, exit 1, no stray temporaries", "[r2dctl]") {
    ServerFixture f;
    r2d::test::TempDir out;
    { std::ofstream(out / "plain") << "x"; }
    std::filesystem::create_directory(out / "dir.ply");
    struct Case {
        std::string path;
        std::string reason;
    };
    std::vector<Case> cases = {{(out / "missing" / "x.ply").string(), std::strerror(ENOENT)},
                               {(out / "plain" / "x.pcd").string(), std::strerror(ENOTDIR)},
                               {(out / "dir.ply").string(), std::strerror(EISDIR)}};
    if (::geteuid() != 0) {  // root writes into a read-only directory all the same
        std::filesystem::create_directory(out / "ro");
        std::filesystem::permissions(out / "ro", std::filesystem::perms::owner_read | std::filesystem::perms::owner_exec);
        cases.push_back({(out / "ro" / "x.ply").string(), std::strerror(EACCES)});
    }
    const auto before = names_in(out.path());
    for (const Case& c : cases) {
        for (const std::string& socket : {f.socket_path(), std::string("/nonexistent/r2dlidard.sock")}) {
            const Run r = r2dctl({"--socket", socket, "record", "--scans", "1", "-o", c.path});
            INFO(c.path << " via " << socket << ": " << r.err);
            CHECK(r.exit_code == 1);
            CHECK(r.err.find(c.path) != std::string::npos);
            CHECK(r.err.find(c.reason) != std::string::npos);
        }
    }
    CHECK(names_in(out.path()) == before);
    CHECK(std::filesystem::is_empty(out / "dir.ply"));
    CHECK(f.stats().requests == 0);  // refused before connecting
}

// Frames the daemon drops are gaps in the file; the summary counts them, and the count is the
// file's: the scans missing between the first and the last recorded one. r2dctl is stopped
// (SIGSTOP) until its queue has dropped frames, then continued. Without --no-gaps it records its
// N scans and exits 0; with --no-gaps it stops at the first DROPPED report and exits 5, the file
// holding the consecutive scans before the gap.
TEST_CASE("r2dctl record reports the frames the daemon dropped as gaps, and --no-gaps stops at the first with exit 5",
          "[r2dctl][queue]") {
    constexpr std::size_t kPoints = 300;
    for (const bool no_gaps : {false, true}) {
        ServerFixture f;
        r2d::test::TempDir out;
        const ScanPublisher publisher(f, kPoints, 2ms);
        const std::string path = (out / "gaps.ply").string();
        std::vector<std::string> args = {"--socket", f.socket_path(), "record", "--scans", "1000", "-o", path};
        if (no_gaps) args.emplace_back("--no-gaps");
        INFO((no_gaps ? "--no-gaps" : "gaps allowed"));
        const Child child = spawn(args);
        // Recording: 200 frames queued and not dropped are more than the queue (8) and the socket
        // buffer (some 25 of these) hold, so r2dctl has read some before it is stopped.
        REQUIRE(f.wait_until([](const r2d::daemon::ControlServerStats& s) { return s.frames_queued - s.frames_dropped >= 200; }));
        REQUIRE(::kill(child.pid, SIGSTOP) == 0);
        const bool dropped = f.wait_until([](const r2d::daemon::ControlServerStats& s) { return s.frames_dropped >= 20; });
        REQUIRE(::kill(child.pid, SIGCONT) == 0);
        REQUIRE(dropped);
        const Run r = collect(child, 60s);
        INFO(r.err);
        const cf::CloudFile file = read_back(path);
        const auto seqs = recorded_scans(file.elements.at(0), kPoints);
        REQUIRE(seqs.size() >= 2);
        const std::uint64_t missing = seqs.back() - seqs.front() + 1 - seqs.size();
        CHECK(f.stats().frames_dropped >= missing);
        if (!no_gaps) {
            REQUIRE(r.exit_code == 0);
            CHECK(seqs.size() == 1000);
            CHECK(missing >= 20);
            CHECK(r.err.find("the file has gaps (" + std::to_string(missing) + " frames missing between recorded ones)") != std::string::npos);
            CHECK(r.err.find("the file has a gap here") != std::string::npos);  // the live warning
        } else {
            REQUIRE(r.exit_code == 5);
            CHECK(missing == 0);  // the gap-free part before the first gap
            CHECK(seqs.size() < 1000);
            CHECK(r.err.find("stopped at the first gap (--no-gaps): the file holds the gap-free part recorded before it") != std::string::npos);
            CHECK(r.err.find("the file has gaps (") != std::string::npos);
        }
        CHECK(names_in(out.path()) == std::vector<std::string>{"gaps.ply"});
    }
}

// Interrupted in the middle of --sweeps: the file holds whole sweeps only, each a front half and
// the followed half of the same sweep, with the published values; a front half held when the
// signal came is left out.
TEST_CASE("r2dctl record --sweeps interrupted by SIGINT keeps whole sweeps only", "[r2dctl][signal]") {
    constexpr std::size_t kHalfPoints = 50;
    ServerFixture f;
    r2d::test::TempDir out;
    std::atomic<bool> done{false};
    std::thread publisher([&] {
        // Half sweeps alternating front (odd seq) and followed (even seq), sweep id (seq + 1) / 2.
        for (std::uint64_t seq = 1; !done; ++seq) {
            auto half = std::make_shared<r2d::daemon::CloudFrame>(*r2d::test::make_frame(r2d::daemon::CloudKind::half_sweep, seq, kHalfPoints));
            half->half = seq % 2 == 1 ? r2d::daemon::SweepHalf::front : r2d::daemon::SweepHalf::followed;
            half->sweep_id = (seq + 1) / 2;
            f.on_io([&] { f.server().publish_cloud(half); });
            std::this_thread::sleep_for(3ms);
        }
    });
    const std::string path = (out / "sweeps.pcd").string();
    const Child child = spawn({"--socket", f.socket_path(), "record", "--sweeps", "100000", "-o", path});
    REQUIRE(f.wait_until([](const r2d::daemon::ControlServerStats& s) { return s.frames_queued >= 301; }));
    REQUIRE(::kill(child.pid, SIGINT) == 0);
    const Run r = collect(child, 40s);
    done = true;
    publisher.join();
    INFO(r.err);
    REQUIRE(r.exit_code == 0);
    CHECK(r.err.find("the file holds the whole sweeps recorded until then") != std::string::npos);
    const cf::CloudFile file = read_back(path);
    const cf::Element& e = file.elements.at(0);
    REQUIRE(e.count > 0);
    REQUIRE(e.count % (2 * kHalfPoints) == 0);
    std::uint64_t previous = 0;
    for (std::size_t k = 0; k < e.count / (2 * kHalfPoints); ++k) {
        const std::uint64_t front = seq_at(e, 2 * k * kHalfPoints);
        REQUIRE(front % 2 == 1);  // a front half
        REQUIRE(front > previous);
        REQUIRE(seq_at(e, (2 * k + 1) * kHalfPoints) == front + 1);  // its own followed half
        const auto a = r2d::test::make_frame(r2d::daemon::CloudKind::half_sweep, front, kHalfPoints);
        const auto b = r2d::test::make_frame(r2d::daemon::CloudKind::half_sweep, front + 1, kHalfPoints);
        REQUIRE(r2d::test::compare_points(e, 2 * k * kHalfPoints, std::span<const r2d::daemon::CloudPoint>(a->points)) == "");
        REQUIRE(r2d::test::compare_points(e, (2 * k + 1) * kHalfPoints, std::span<const r2d::daemon::CloudPoint>(b->points)) == "");
        previous = front;
    }
    CHECK(r.err.find(std::to_string(e.count) + " points from " + std::to_string(e.count / kHalfPoints) + " half sweeps written to") !=
          std::string::npos);
}

// The client library's interruptible read that r2dctl record loops on.
TEST_CASE("Connection::read_for returns a message, or nothing at its timeout or when the wake fd is readable", "[r2dctl][client]") {
    ServerFixture f;
    r2d::client::Connection c = f.connect();
    r2d::client::WatchRequest w;
    w.scans = true;
    REQUIRE(c.request(w, 10s).cls == "WATCH");
    int wake[2];
    REQUIRE(::pipe(wake) == 0);
    CHECK_FALSE(c.read_for(20ms, wake[0]));  // nothing published: the timeout
    std::thread waker([&] {
        std::this_thread::sleep_for(50ms);
        const char byte = 1;
        CHECK(::write(wake[1], &byte, 1) == 1);
    });
    CHECK_FALSE(c.read_for(std::nullopt, wake[0]));  // no timeout: only the wake fd ends it
    waker.join();
    char drained = 0;
    CHECK(::read(wake[0], &drained, 1) == 1);
    f.on_io([&] { f.server().publish_cloud(r2d::test::make_frame(r2d::daemon::CloudKind::scan, 7, 10)); });
    const auto m = c.read_for(10s, wake[0]);
    REQUIRE(m);
    REQUIRE(m->cloud);
    CHECK(m->cloud->header.first_scan == 7);
    ::close(wake[0]);
    ::close(wake[1]);
}

// The daemon goes away in the middle of a recording (its writes abandoned mid-frame): the file
// is finished with the whole scans received until then, and the exit code is 3.
TEST_CASE("r2dctl record whose connection breaks keeps the whole scans recorded and exits 3", "[r2dctl]") {
    constexpr std::size_t kPoints = 1081;
    ServerFixture f;
    r2d::test::TempDir out;
    const ScanPublisher publisher(f, kPoints, 3ms);
    const std::string path = (out / "broken.ply").string();
    const Child child = spawn({"--socket", f.socket_path(), "record", "--seconds", "30", "-o", path});
    REQUIRE(f.wait_until([](const r2d::daemon::ControlServerStats& s) { return s.frames_queued >= 100; }));
    f.on_io([&] { f.server().stop(); });
    const Run r = collect(child, 40s);
    INFO(r.err);
    CHECK(r.exit_code == 3);
    CHECK(r.err.find("the daemon closed the connection: the file holds what was recorded until then") != std::string::npos);
    const cf::CloudFile file = read_back(path);
    const auto seqs = recorded_scans(file.elements.at(0), kPoints);
    REQUIRE_FALSE(seqs.empty());
    CHECK(seqs.back() - seqs.front() + 1 == seqs.size());
    CHECK(names_in(out.path()) == std::vector<std::string>{"broken.ply"});
}
