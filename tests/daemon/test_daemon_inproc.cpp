// r2dlidard in-process (inproc_rig.hpp): the real Daemon with its real parts (rig, scheduler,
// capture pipeline, calibration controller, bias stage, applied calibration and state file,
// modes and requests) on scripted devices and a manual clock. Each mode and transition, the
// calibration's start, cancel, failure, result and a result that comes after its run was
// cancelled, the online bias decisions, each device fault in the middle of a sweep, SIGHUP
// reload and the stop, deterministically and without sleeping: the pan turns at 90°/s, so a
// sweep is 4 s of manual time and a few milliseconds of real time.
#include "inproc_rig.hpp"

#include "r2d/daemon/state_store.hpp"

#include <catch2/catch.hpp>

#include <algorithm>

#include <fstream>
#include <variant>

using namespace r2d;
using namespace r2d::daemon;
using namespace std::chrono_literals;
using test::FakeDevices;
using test::ManualClock;
using test::RecordingPublisher;
using nlohmann::json;

namespace {

constexpr double kSpeedDegS = 90.0;
constexpr double kTrueAlphaDeg = 3.75;

/// Marks δt estimated at `latency_s` (σ 0.05 ms) in `r`, as the joint pipeline reports it.
void estimate_latency(calib::CalibrationResult& r, double latency_s) {
    r.installation.latency_s = latency_s;
    for (calib::ParamEstimate& e : r.params)
        if (e.param == calib::Param::latency) {
            e.value = latency_s;
            e.sigma = 0.05e-3;
            e.estimated = true;
            e.observable = true;
        }
}

/// The daemon on the fakes. Jobs run after every 25 ms of manual time unless `hold_jobs`.
struct Bench {
    explicit Bench(std::function<void(DaemonConfig&)> configure = {}) {
        config.state.directory = state_dir.path().string();
        config.scan.speed_deg_s = kSpeedDegS;
        config.calibration.run_at_start = RunAtStart::never;
        // One sweep at the capture speed per calibration unless a test asks for the speed pattern.
        config.calibration.sweeps = 1;
        config.calibration.pan_speeds_deg_s.clear();
        config.correction.tilt_mode = TiltMode::software;
        config.log.level = log::Level::warn;
        if (configure) configure(config);
        DaemonEnvironment env;
        env.clock = &clock;
        env.devices = &devices;
        env.jobs = &jobs;
        env.publisher = &publisher;
        env.usb_hotplug = false;
        env.solver = [this](calib::Pipeline, const calib::Sweep& sweep, const calib::RigInstallation& initial) {
            ++solves;
            solved_scans = static_cast<std::size_t>(sweep.scan_count());
            solved_rates_rad_s = sweep.pan_rate_rad_per_s();
            solved_times_settled = sweep.scan_times_settled;
            calib::PipelineOutcome o;
            o.result = calib::make_result("joint", initial);
            o.result.ok = solver_ok;
            o.result.failure = solver_ok ? "" : "too few valid rays";
            o.result.installation.alpha_rad = units::deg_to_rad(kTrueAlphaDeg);
            if (solver_latency_s) estimate_latency(o.result, *solver_latency_s);
            return o;
        };
        env.bias = [this](const calib::Sweep&, const calib::BiasOptions&) {
            ++bias_runs;
            return bias_result;
        };
        daemon = std::make_unique<Daemon>(io, config, config_path, env);
    }
    ~Bench() {
        daemon.reset();
        clock.run_ready();
    }

    void start() {
        std::vector<ListenFd> none;
        REQUIRE(daemon->start(none));
    }
    /// Advances the clock by `d` in 25 ms slices, running the jobs after each (unless held).
    void run(std::chrono::milliseconds d) {
        for (auto left = d; left > 0ms; left -= 25ms) {
            clock.advance(std::min(left, std::chrono::milliseconds(25)));
            if (!hold_jobs) run_jobs();
        }
    }
    void run_jobs() {
        while (jobs.run_all() > 0) clock.run_ready();
    }
    /// Runs until `done` (checked every 25 ms) or `limit` of manual time.
    bool run_until(const std::function<bool()>& done, std::chrono::milliseconds limit = 30s) {
        for (auto t = 0ms; t < limit; t += 25ms) {
            if (done()) return true;
            run(25ms);
        }
        return done();
    }
    std::size_t count(const std::string& klass, const std::string& state = "") const {
        return publisher.of(klass, state).size();
    }
    std::vector<json> sweeps(bool complete) const {
        std::vector<json> out;
        for (const json& e : publisher.of("SWEEP"))
            if (e["complete"] == complete) out.push_back(e);
        return out;
    }
    bool sweep_completes(std::size_t how_many = 1, std::chrono::milliseconds limit = 30s) {
        const std::size_t before = sweeps(true).size();
        return run_until([&] { return sweeps(true).size() >= before + how_many; }, limit);
    }
    json request(const daemon::Reply& reply) const {
        if (!reply) return {{"error_field", reply.error().field}, {"error", reply.error().reason}};
        return *reply;
    }
    json mode(client::Mode m) { return request(daemon->backend().mode(ModeRequest{m, std::nullopt})); }
    json speed(double deg_s) { return request(daemon->backend().mode(ModeRequest{std::nullopt, deg_s})); }
    json calibrate(client::CalibrateAction a, std::optional<int> sweeps = std::nullopt) {
        return request(daemon->backend().calibrate(CalibrateRequest{a, sweeps}));
    }
    json status() { return daemon->backend().status(); }
    std::string mode_now() { return status()["mode"].get<std::string>(); }
    void write_config(const std::string& text) {
        std::ofstream(config_path) << text;
    }

    boost::asio::io_context io;
    ManualClock clock{io};
    FakeDevices devices{io, clock};
    ManualJobs jobs;
    RecordingPublisher publisher;
    test::TempDir state_dir;
    test::TempDir config_dir;
    std::string config_path = (config_dir.path() / "r2dlidard.toml").string();
    DaemonConfig config;
    bool hold_jobs = false;
    bool solver_ok = true;
    /// The δt the solver says it estimated (as the joint pipeline does when the pan speed varies).
    std::optional<double> solver_latency_s;
    Eigen::ArrayXd solved_rates_rad_s;  ///< per ray, of the last sweep solved
    bool solved_times_settled = false;  ///< of the last sweep solved
    int solves = 0, bias_runs = 0;
    std::size_t solved_scans = 0;
    calib::BiasResult bias_result;
    std::unique_ptr<Daemon> daemon;
};

calib::BiasResult bias_of(double alpha_deg, double sigma_deg) {
    calib::BiasResult r;
    r.ok = true;
    r.alpha_rad = units::deg_to_rad(alpha_deg);
    r.alpha_sigma_rad = units::deg_to_rad(sigma_deg);
    return r;
}

}  // namespace

TEST_CASE("in-process: capture pans at the configured speed and publishes complete sweeps with one id everywhere",
          "[daemon][inproc]") {
    Bench b;
    b.bias_result = bias_of(0.0, 0.001);
    b.start();
    CHECK(b.mode_now() == "capture");
    REQUIRE(b.sweep_completes(2));
    CHECK(b.devices.ptu().rate_rad_s() == Approx(units::deg_to_rad(kSpeedDegS)));
    const auto complete = b.sweeps(true);
    // 360° at 90°/s is 4 s: 160 scans of 25 ms.
    CHECK(complete[0]["scans"].get<int>() == Approx(160).margin(2));
    CHECK(complete[1]["sweep"].get<std::uint64_t>() == complete[0]["sweep"].get<std::uint64_t>() + 1);
    // The BIAS event of each sweep names the sweep's id, as SWEEP does.
    b.run_until([&] { return b.count("BIAS") >= 2; });
    const auto bias = b.publisher.of("BIAS");
    REQUIRE(bias.size() >= 2);
    CHECK(bias[0]["sweep"] == complete[0]["sweep"]);
    CHECK(bias[1]["sweep"] == complete[1]["sweep"]);
    CHECK(b.publisher.scan_frames > 300);
    CHECK(b.publisher.half_sweeps >= 4);
    const json s = b.status();
    CHECK(s["capture"]["sweeps_complete"].get<int>() >= 2);
    CHECK(s["bias"]["sweep"] == bias.back()["sweep"]);
    CHECK(s["devices"][0]["state"] == "streaming");
    CHECK(s["devices"][1]["state"] == "ready");
    // The state file's α history names the same sweeps.
    bool stopped = false;
    b.daemon->stop([&] { stopped = true; });
    b.run(100ms);
    REQUIRE(stopped);
    StateStore::Options o;
    o.directory = b.state_dir.path();
    const auto loaded = StateStore(o).load();
    REQUIRE(loaded.state.alpha_history.size() >= bias.size());
    for (std::size_t i = 0; i < bias.size(); ++i)
        CHECK(loaded.state.alpha_history[i].sweep_id == bias[i]["sweep"].get<std::uint64_t>());
}

TEST_CASE("in-process: every mode and every transition between them", "[daemon][inproc]") {
    Bench b([](DaemonConfig& c) { c.scan.start_mode = StartMode::idle; });
    b.start();
    b.run(500ms);
    CHECK(b.mode_now() == "idle");
    CHECK(b.devices.ptu().rate_rad_s() == 0.0);

    SECTION("idle → capture → idle") {
        CHECK(b.mode(client::Mode::capture)["mode"] == "capture");
        REQUIRE(b.sweep_completes());
        CHECK(b.mode(client::Mode::idle)["mode"] == "idle");
        b.run(200ms);
        CHECK(b.devices.ptu().rate_rad_s() == 0.0);
        const auto cut = b.sweeps(false);
        REQUIRE_FALSE(cut.empty());
        CHECK(cut.back()["reason"].get<std::string>().find("restarted") != std::string::npos);
    }
    SECTION("idle → calibrate → (result) → idle") {
        CHECK(b.mode(client::Mode::calibrate)["mode"] == "calibrate");
        b.run(100ms);
        CHECK(b.devices.ptu().rate_rad_s() > 0.0);  // calibrate mode pans as capture does
        REQUIRE(b.run_until([&] { return b.count("CALIBRATE", "result") == 1; }));
        b.run(100ms);
        CHECK(b.mode_now() == "idle");
        CHECK(b.devices.ptu().rate_rad_s() == 0.0);
    }
    SECTION("capture → calibrate → (result) → capture, the pan never stops") {
        b.mode(client::Mode::capture);
        REQUIRE(b.sweep_completes());
        CHECK(b.mode(client::Mode::calibrate)["mode"] == "calibrate");
        REQUIRE(b.run_until([&] {
            CHECK(b.devices.ptu().rate_rad_s() > 0.0);
            return b.count("CALIBRATE", "result") == 1;
        }));
        CHECK(b.mode_now() == "capture");
    }
    SECTION("calibrate → capture and calibrate → idle cancel the run") {
        b.mode(client::Mode::calibrate);
        b.run(1s);
        CHECK(b.mode(client::Mode::capture)["mode"] == "capture");
        auto cancelled = b.publisher.of("CALIBRATE", "cancelled");
        REQUIRE(cancelled.size() == 1);
        CHECK(cancelled[0]["reason"] == "mode capture (request)");
        b.mode(client::Mode::calibrate);
        CHECK(b.mode(client::Mode::idle)["mode"] == "idle");
        cancelled = b.publisher.of("CALIBRATE", "cancelled");
        REQUIRE(cancelled.size() == 2);
        CHECK(cancelled[1]["reason"] == "mode idle (request)");
        CHECK(b.solves == 0);
    }
    SECTION("PTU halt from capture: idle; goto refused while the scheduler moves the unit") {
        b.mode(client::Mode::capture);
        b.run(200ms);
        PtuRequest go;
        go.action = client::PtuAction::go_to;
        go.pan_deg = 10.0;
        CHECK(b.request(b.daemon->backend().ptu(go))["error_field"] == "action");
        PtuRequest halt;
        halt.action = client::PtuAction::halt;
        CHECK(b.request(b.daemon->backend().ptu(halt)) == json{{"action", "halt"}, {"mode", "idle"}});
        b.run(100ms);
        CHECK(b.devices.ptu().rate_rad_s() == 0.0);
        go.tilt_deg = 100.0;  // beyond TX
        CHECK(b.request(b.daemon->backend().ptu(go))["error_field"] == "tilt_deg");
        go.tilt_deg = -3.0;
        CHECK(b.request(b.daemon->backend().ptu(go)) == json{{"action", "goto"}, {"pan_deg", 10.0}, {"tilt_deg", -3.0}});
        b.run(200ms);
        CHECK(b.devices.ptu().tilt_counts() == std::lround(-3.0 * 3600.0 / test::FakePtu::kTiltArcsec));
    }
    SECTION("MODE speed above the unit's PU is refused whole; a valid one restarts the sweep") {
        b.mode(client::Mode::capture);
        b.run(1s);
        const json refused = b.request(b.daemon->backend().mode(ModeRequest{client::Mode::idle, 95.0}));
        CHECK(refused["error_field"] == "speed_deg_s");
        CHECK(b.mode_now() == "capture");  // the mode named with it did not change either
        CHECK(b.speed(45.0) == json{{"mode", "capture"}, {"speed_deg_s", 45.0}});
        b.run(100ms);
        CHECK(b.devices.ptu().rate_rad_s() == Approx(units::deg_to_rad(45.0)));
    }
}

TEST_CASE("in-process: a calibration collects its sweeps, solves on the job queue and adopts the result",
          "[daemon][inproc]") {
    Bench b;
    b.start();
    b.run(300ms);
    const json started = b.calibrate(client::CalibrateAction::start, 2);
    CHECK(started == json{{"state", "started"}, {"sweeps", 2}});
    CHECK(b.calibrate(client::CalibrateAction::start)["error"] == std::string(kCalibrationInProgress));
    CHECK(b.request(b.daemon->backend().mode(ModeRequest{client::Mode::calibrate, std::nullopt}))["error_field"] == "mode");
    REQUIRE(b.run_until([&] { return b.count("CALIBRATE", "result") == 1; }));
    CHECK(b.solves == 1);
    CHECK(b.solved_scans >= 2 * 158);  // both sweeps joined
    const auto progress = b.publisher.of("CALIBRATE", "progress");
    REQUIRE(progress.size() >= 4);  // sweep 0/2, 1/2, 2/2, solving
    CHECK(progress.front()["sweep"] == 0);
    CHECK(progress.back()["stage"] == "solving");
    CHECK(progress.back()["progress"].get<double>() == Approx(2.0 / 3.0));
    const json result = b.publisher.of("CALIBRATE", "result").front();
    CHECK(result["alpha_deg"].get<double>() == Approx(kTrueAlphaDeg));
    // The two sweeps solved are named by the ids their SWEEP events carried.
    REQUIRE(result["sweep_ids"].size() == 2);
    std::vector<std::uint64_t> complete_ids;
    for (const json& e : b.sweeps(true)) complete_ids.push_back(e["sweep"].get<std::uint64_t>());
    for (const json& id : result["sweep_ids"])
        CHECK(std::find(complete_ids.begin(), complete_ids.end(), id.get<std::uint64_t>()) != complete_ids.end());
    CHECK(progress[2]["sweep_ids"] == result["sweep_ids"]);
    CHECK(b.mode_now() == "capture");
    const json s = b.status();
    CHECK(s["calibration"]["calibrated"] == true);
    CHECK(s["calibration"]["alpha_deg"].get<double>() == Approx(kTrueAlphaDeg));
    CHECK(s["calibration"]["version"].get<int>() == 2);
    // The online α filter restarts at the calibration's α, naming its last sweep.
    CHECK(s["bias_filter"]["alpha_deg"].get<double>() == Approx(kTrueAlphaDeg));
    CHECK(s["bias_filter"]["last_change"]["kind"] == "calibration");
    CHECK(s["bias_filter"]["last_change"]["sweep"] == result["sweep_ids"].back());
    const json query = b.calibrate(client::CalibrateAction::query);
    CHECK(query["state"] == "idle");
    CHECK(query["last"]["ok"] == true);
    // The state file has it.
    StateStore::Options o;
    o.directory = b.state_dir.path();
    b.run(50ms);
    const auto loaded = StateStore(o).load();
    CHECK(loaded.state.pipeline == "joint");
    CHECK(units::rad_to_deg(loaded.state.installation.alpha_rad) == Approx(kTrueAlphaDeg));
}

TEST_CASE("in-process: a calibration that fails, one cancelled, one whose result comes after its cancel",
          "[daemon][inproc]") {
    Bench b;
    b.start();
    b.run(300ms);
    SECTION("the pipeline fails: a failed event, the installation stays, back to capture") {
        b.solver_ok = false;
        b.calibrate(client::CalibrateAction::start, 1);
        REQUIRE(b.run_until([&] { return b.count("CALIBRATE", "failed") == 1; }));
        CHECK(b.publisher.of("CALIBRATE", "failed")[0]["reason"] == "too few valid rays");
        CHECK(b.count("CALIBRATE", "result") == 0);
        CHECK(b.mode_now() == "capture");
        CHECK(b.status()["calibration"]["alpha_deg"] == 0.0);
        CHECK(b.calibrate(client::CalibrateAction::query)["last"]["failure"] == "too few valid rays");
    }
    SECTION("cancelled while collecting: nothing solved") {
        b.calibrate(client::CalibrateAction::start, 1);
        b.run(2s);
        CHECK(b.calibrate(client::CalibrateAction::cancel) == json{{"state", "cancelled"}});
        CHECK(b.publisher.of("CALIBRATE", "cancelled")[0]["reason"] == "request");
        CHECK(b.calibrate(client::CalibrateAction::cancel)["error"] == "no calibration is in progress");
        b.run(10s);
        CHECK(b.solves == 0);
        CHECK(b.mode_now() == "capture");
    }
    SECTION("cancelled while solving: the late result is discarded") {
        b.hold_jobs = true;
        b.calibrate(client::CalibrateAction::start, 1);
        REQUIRE(b.run_until([&] { return b.calibrate(client::CalibrateAction::query)["stage"] == "solving"; }));
        CHECK(b.status()["calibration"]["run"]["state"] == "running");
        b.calibrate(client::CalibrateAction::cancel);
        b.run_jobs();  // the pipeline finishes after all
        b.run(100ms);
        CHECK(b.solves == 1);
        CHECK(b.count("CALIBRATE", "result") == 0);
        CHECK(b.status()["calibration"]["calibrated"] == false);
        CHECK(b.status()["calibration"]["alpha_deg"] == 0.0);
        CHECK(b.mode_now() == "capture");
        // A new run is possible at once and its result is taken.
        b.hold_jobs = false;
        b.calibrate(client::CalibrateAction::start, 1);
        REQUIRE(b.run_until([&] { return b.count("CALIBRATE", "result") == 1; }));
    }
    SECTION("the job queue refuses the pipeline: failed, the worker is busy") {
        b.calibrate(client::CalibrateAction::start, 1);
        b.jobs.refuse(true);
        REQUIRE(b.run_until([&] { return b.count("CALIBRATE", "failed") == 1; }));
        CHECK(b.publisher.of("CALIBRATE", "failed")[0]["reason"] == "the worker is busy");
    }
}

TEST_CASE("in-process: a calibration at start, then the configured mode", "[daemon][inproc]") {
    Bench b([](DaemonConfig& c) {
        c.calibration.run_at_start = RunAtStart::if_uncalibrated;
        c.scan.start_mode = StartMode::capture;
    });
    b.start();
    CHECK(b.mode_now() == "calibrate");
    REQUIRE(b.run_until([&] { return b.count("CALIBRATE", "result") == 1; }));
    CHECK(b.mode_now() == "capture");
}

TEST_CASE("in-process: a calibration pans its sweeps at two speeds and applies the timing offset it recovers",
          "[daemon][inproc]") {
    // Capture at 90°/s; the calibration's sweeps at 60°/s, then 30°/s; then capture at 90°/s again.
    Bench b([](DaemonConfig& c) {
        c.calibration.sweeps = 2;
        c.calibration.pan_speeds_deg_s = {60.0, 30.0};
    });
    b.solver_latency_s = 0.003;
    b.start();
    // A real pan takes a while to change speed, and the pan model lags meanwhile.
    b.devices.ptu().set_pan_acceleration(60.0);
    REQUIRE(b.sweep_completes());
    // Before: the stamps are the first rays' times (the fake's first ray is 18.75 ms before receipt).
    const auto applied_latency_ns = [&] {
        return b.publisher.last_scan_received_ns - 18'750'000 - b.publisher.last_scan_stamp_ns;
    };
    CHECK(std::abs(applied_latency_ns()) < 1000);
    b.calibrate(client::CalibrateAction::start);
    std::vector<double> rates_deg_s;
    REQUIRE(b.run_until(
        [&] {
            rates_deg_s.push_back(units::rad_to_deg(b.devices.ptu().rate_rad_s()));
            return b.count("CALIBRATE", "result") == 1;
        },
        60s));
    CHECK(b.solves == 1);
    // The pan went 90 → 60 → 30 → 90.
    const auto panned_at = [&](double deg_s) {
        return std::any_of(rates_deg_s.begin(), rates_deg_s.end(), [&](double r) { return std::abs(r - deg_s) < 1e-9; });
    };
    CHECK(panned_at(60.0));
    CHECK(panned_at(30.0));
    CHECK(b.devices.ptu().rate_rad_s() == Approx(units::deg_to_rad(kSpeedDegS)));
    // The joined sweep holds both speeds and no scan of a change between them: each sweep
    // started once the pan was steady (the scans at the joint between the two see across it).
    REQUIRE(b.solved_rates_rad_s.size() > 0);
    std::size_t slow = 0, fast = 0, other = 0;
    for (Eigen::Index k = 0; k < b.solved_rates_rad_s.size(); k += 361) {
        const double r = units::rad_to_deg(b.solved_rates_rad_s[k]);
        if (std::abs(r - 60.0) < 0.6) ++fast;
        else if (std::abs(r - 30.0) < 0.3) ++slow;
        else ++other;
    }
    CHECK(fast == Approx(240).margin(3));  // 360° at 60°/s: 6 s of 25 ms scans
    CHECK(slow == Approx(480).margin(3));
    CHECK(other <= 2);
    // A sweep cut at each change of speed, not counted.
    bool restarted = false;
    for (const json& e : b.sweeps(false)) restarted |= e["reason"].get<std::string>().find("restarted") != std::string::npos;
    CHECK(restarted);
    // The result carries δt with its σ; the daemon applies it to the clouds and keeps it.
    const json result = b.publisher.of("CALIBRATE", "result").front();
    CHECK(result["parameters"]["latency"]["estimated"] == true);
    CHECK(result["parameters"]["latency"]["value"].get<double>() == Approx(3.0));
    CHECK(result["parameters"]["latency"]["sigma"].get<double>() == Approx(0.05));
    CHECK(b.status()["calibration"]["installation"]["latency_s"].get<double>() == Approx(0.003));
    const std::uint64_t frames = b.publisher.scan_frames;
    b.run(200ms);
    REQUIRE(b.publisher.scan_frames > frames);
    CHECK(applied_latency_ns() == Approx(3'000'000).margin(1000));
    b.run(50ms);
    StateStore::Options o;
    o.directory = b.state_dir.path();
    CHECK(StateStore(o).load().state.installation.latency_s == Approx(0.003));
}

TEST_CASE("in-process: a calibration that would estimate the timing offset waits a while for settled scan times",
          "[daemon][inproc]") {
    Bench b([](DaemonConfig& c) {
        c.calibration.sweeps = 2;
        c.calibration.pan_speeds_deg_s = {60.0, 30.0};
        c.calibration.timing_settle_wait_s = 40.0;
    });
    b.start();
    REQUIRE(b.sweep_completes());
    b.devices.lidar().set_timing_settled(false);
    SECTION("the times settle within the wait: only settled sweeps count") {
        b.calibrate(client::CalibrateAction::start);
        b.run(25s);  // two sweeps' worth at 60°/s, none counted
        CHECK(b.count("CALIBRATE", "result") == 0);
        CHECK(b.solves == 0);
        b.devices.lidar().set_timing_settled(true);
        REQUIRE(b.run_until([&] { return b.count("CALIBRATE", "result") == 1; }, 60s));
        CHECK(b.solves == 1);
        CHECK(b.solved_times_settled);
    }
    SECTION("they do not: after the wait the sweeps count, unsettled (the pipeline then holds δt)") {
        b.calibrate(client::CalibrateAction::start);
        b.run(35s);
        CHECK(b.solves == 0);
        REQUIRE(b.run_until([&] { return b.count("CALIBRATE", "result") == 1; }, 60s));
        CHECK(b.solves == 1);
        CHECK_FALSE(b.solved_times_settled);
    }
}

TEST_CASE("in-process: a calibration at one pan speed does not wait for settled scan times", "[daemon][inproc]") {
    Bench b([](DaemonConfig& c) { c.calibration.pan_speeds_deg_s = {}; });
    b.start();
    REQUIRE(b.sweep_completes());
    b.devices.lidar().set_timing_settled(false);
    b.calibrate(client::CalibrateAction::start, 1);
    REQUIRE(b.run_until([&] { return b.count("CALIBRATE", "result") == 1; }, 10s));
    CHECK_FALSE(b.solved_times_settled);
}

TEST_CASE("in-process: a MODE speed during a calibration's sweeps waits for their end", "[daemon][inproc]") {
    Bench b([](DaemonConfig& c) {
        c.calibration.sweeps = 2;
        c.calibration.pan_speeds_deg_s = {60.0, 30.0};
    });
    b.start();
    b.run(300ms);
    b.calibrate(client::CalibrateAction::start);
    b.run(1s);
    CHECK(b.devices.ptu().rate_rad_s() == Approx(units::deg_to_rad(60.0)));
    CHECK(b.speed(45.0) == json{{"mode", "calibrate"}, {"speed_deg_s", 45.0}});
    b.run(100ms);
    CHECK(b.devices.ptu().rate_rad_s() == Approx(units::deg_to_rad(60.0)));
    REQUIRE(b.run_until([&] { return b.count("CALIBRATE", "result") == 1; }, 60s));
    b.run(100ms);
    CHECK(b.devices.ptu().rate_rad_s() == Approx(units::deg_to_rad(45.0)));
    // Cancelled while the pattern drives the pan: back to the capture speed at once.
    b.calibrate(client::CalibrateAction::start);
    b.run(1s);
    CHECK(b.devices.ptu().rate_rad_s() == Approx(units::deg_to_rad(60.0)));
    b.calibrate(client::CalibrateAction::cancel);
    b.run(100ms);
    CHECK(b.devices.ptu().rate_rad_s() == Approx(units::deg_to_rad(45.0)));
}

TEST_CASE("in-process: the online bias decisions after each sweep in capture mode", "[daemon][inproc]") {
    Bench b;
    b.start();
    SECTION("a step is applied, then noise within the deadband keeps it") {
        b.bias_result = bias_of(1.0, 0.005);
        REQUIRE(b.run_until([&] { return b.count("BIAS") >= 1; }));
        json e = b.publisher.of("BIAS").back();
        CHECK(e["verdict"] == "applied");
        CHECK(e["changed"] == true);
        CHECK(e["alpha_deg"].get<double>() == Approx(1.0));
        CHECK(b.status()["calibration"]["alpha_deg"].get<double>() == Approx(1.0));
        const auto version = b.status()["calibration"]["version"].get<int>();
        b.bias_result = bias_of(1.001, 0.005);
        REQUIRE(b.run_until([&] { return b.count("BIAS") >= 2; }));
        e = b.publisher.of("BIAS").back();
        CHECK(e["verdict"] == "within_deadband");
        CHECK(e["changed"] == false);
        CHECK(b.status()["calibration"]["version"].get<int>() == version);
    }
    SECTION("a knock is held on its first sweep and applied on the next; STATUS and the state file show the filter") {
        b.bias_result = bias_of(1.0, 0.005);
        REQUIRE(b.run_until([&] { return b.count("BIAS") >= 1; }));
        b.bias_result = bias_of(1.2, 0.005);
        REQUIRE(b.run_until([&] { return b.count("BIAS") >= 2; }));
        json e = b.publisher.of("BIAS").back();
        CHECK(e["verdict"] == "held");
        CHECK(e["step"] == "held");
        CHECK(e["alpha_deg"].get<double>() == Approx(1.0));
        CHECK(e["innovation_sigma"].get<double>() > 3.0);
        REQUIRE(b.run_until([&] { return b.count("BIAS") >= 3; }));
        e = b.publisher.of("BIAS").back();
        INFO(e.dump());
        CHECK(e["verdict"] == "applied");
        CHECK(e["reason"].get<std::string>().rfind("change confirmed: ", 0) == 0);
        CHECK(e["alpha_deg"].get<double>() == Approx(1.2));
        CHECK(e["filter"]["last_change"]["kind"] == "confirmed");
        CHECK(e["filter"]["last_change"]["sweep"] == e["sweep"]);
        const json filter = b.status()["bias_filter"];
        CHECK(filter["sweeps_fused"] == 2);
        CHECK(filter["alpha_deg"].get<double>() == Approx(1.2));
        CHECK(filter["sigma_deg"].get<double>() == Approx(0.005 / std::sqrt(2.0)).epsilon(0.01));
        b.run(100ms);
        const json saved = json::parse(test::read_file(b.state_dir.path() / "state.json"), nullptr, false);
        INFO(saved.dump());
        REQUIRE(saved.contains("online_alpha"));
        CHECK(saved["online_alpha"]["last_change"]["kind"] == "confirmed");
        CHECK(saved["online_alpha"]["alpha_rad"].get<double>() == Approx(units::deg_to_rad(1.2)));
    }
    SECTION("a mixed sweep is rejected with its own reason, and the filter is left as it was") {
        b.bias_result = calib::BiasResult{};
        b.bias_result.failure = "mixed sweep: α changed by +0.0500° ± 0.0040° (t = 12.5 > 5.0) at pan 90.0°";
        REQUIRE(b.run_until([&] { return b.count("BIAS") >= 1; }));
        const json e = b.publisher.of("BIAS").back();
        CHECK(e["verdict"] == "rejected");
        CHECK(e["reason"].get<std::string>().rfind("mixed sweep: ", 0) == 0);
        CHECK_FALSE(e.contains("step"));
        CHECK(b.status()["bias_filter"]["sweeps_fused"] == 0);
    }
    SECTION("a large step is rate-limited") {
        b.bias_result = bias_of(5.0, 0.005);
        REQUIRE(b.run_until([&] { return b.count("BIAS") >= 1; }));
        const json e = b.publisher.of("BIAS").back();
        CHECK(e["verdict"] == "rate_limited");
        CHECK(e["alpha_deg"].get<double>() == Approx(2.0));  // max_step_deg
    }
    SECTION("a failed or too uncertain estimate is rejected and α stays") {
        b.bias_result = calib::BiasResult{};
        b.bias_result.failure = "too few ceiling pairs (12 < 200)";
        REQUIRE(b.run_until([&] { return b.count("BIAS") >= 1; }));
        json e = b.publisher.of("BIAS").back();
        CHECK(e["verdict"] == "rejected");
        CHECK(e["reason"].get<std::string>().rfind("no ceiling", 0) == 0);
        b.bias_result = bias_of(1.0, 0.5);
        REQUIRE(b.run_until([&] { return b.count("BIAS") >= 2; }));
        e = b.publisher.of("BIAS").back();
        CHECK(e["verdict"] == "rejected");
        CHECK(b.status()["calibration"]["alpha_deg"] == 0.0);
    }
    SECTION("no bias stage in calibrate or idle mode") {
        b.mode(client::Mode::idle);
        b.run(10s);
        b.mode(client::Mode::calibrate);
        b.hold_jobs = true;  // the calibration's pipeline waits; the sweeps after it get no bias stage either
        b.run(10s);
        CHECK(b.bias_runs == 0);
        CHECK(b.jobs.stats().queued == 1);  // the calibration alone
    }
    SECTION("tilt mode: an applied α moves the tilt to −α") {
        Bench t([](DaemonConfig& c) { c.correction.tilt_mode = TiltMode::tilt; });
        t.bias_result = bias_of(1.0, 0.005);
        t.start();
        REQUIRE(t.run_until([&] { return t.count("BIAS") >= 1; }));
        t.run(500ms);
        CHECK(t.publisher.of("BIAS").back()["verdict"] == "applied");
        const double alpha_deg = t.publisher.of("BIAS").back()["alpha_deg"].get<double>();
        CHECK(t.devices.ptu().tilt_counts() == std::lround(-alpha_deg * 3600.0 / test::FakePtu::kTiltArcsec));
    }
    SECTION("tilt mode: α moving within a tilt position keeps the tilt, a larger change moves it") {
        Bench t([](DaemonConfig& c) { c.correction.tilt_mode = TiltMode::tilt; });
        const double position_deg = test::FakePtu::kTiltArcsec / 3600.0;
        // The bias stage sees α plus the tilt the sweep was taken at.
        const auto seen_at_tilt = [&](double alpha_deg, double sigma_deg) {
            return bias_of(alpha_deg + static_cast<double>(t.devices.ptu().tilt_counts()) * position_deg, sigma_deg);
        };
        t.bias_result = bias_of(1.0, 0.005);  // at tilt 0 (the fake PTU exists once started)
        t.start();
        REQUIRE(t.run_until([&] { return t.count("BIAS") >= 1; }));
        t.run(500ms);
        const auto first = t.devices.ptu().tilt_counts();
        CHECK(first == std::lround(-1.0 / position_deg));
        t.bias_result = seen_at_tilt(1.0 + 0.6 * position_deg, 0.0001);
        REQUIRE(t.run_until([&] { return t.count("BIAS") >= 2; }));
        t.run(500ms);
        INFO(t.publisher.of("BIAS").back().dump());
        CHECK(t.publisher.of("BIAS").back()["changed"] == true);
        CHECK(t.devices.ptu().tilt_counts() == first);
        t.bias_result = seen_at_tilt(1.0 + 2.5 * position_deg, 0.0001);
        REQUIRE(t.run_until([&] { return t.count("BIAS") >= 4; }));  // held, then confirmed
        t.run(500ms);
        CHECK(t.publisher.of("BIAS").back()["verdict"] == "applied");
        CHECK(t.devices.ptu().tilt_counts() == std::lround(-(1.0 + 2.5 * position_deg) / position_deg));
    }
}

TEST_CASE("in-process: each device fault in the middle of a sweep ends it incomplete, capture recovers",
          "[daemon][inproc]") {
    Bench b;
    b.start();
    REQUIRE(b.sweep_completes());
    b.run(2s);  // half way through the next sweep
    std::string expected;
    SECTION("LIDAR disconnect") {
        b.devices.lidar().unplug("EOF", 500ms);
        expected = "LIDAR backoff";
    }
    SECTION("LIDAR timeout") {
        b.devices.lidar().unplug("no data for 250 ms", 500ms);
        expected = "LIDAR backoff";
    }
    SECTION("LIDAR loses scans") {
        b.devices.lidar().lose_scans(5);
        expected = "lost_scans";
    }
    SECTION("PTU disconnect") {
        b.devices.ptu().unplug("EOF", 500ms);
        expected = "PTU backoff";
    }
    SECTION("PTU timeout") {
        b.devices.ptu().unplug("PP: no reply within 1000 ms, twice", 500ms);
        expected = "PTU backoff";
    }
    SECTION("PTU pan limit: the pan is reset and the capture's pan resumed, each reported") {
        b.devices.ptu().limit(ptu::Axis::pan);
        expected = "PTU pan axis hit a limit";
        b.run(50ms);
        const std::vector<json> hit = b.publisher.of("DEVICE");
        REQUIRE(hit.size() >= 2);
        CHECK(hit[hit.size() - 2] == json{{"class", "DEVICE"}, {"device", "ptu"}, {"error", "pan axis hit a limit"}});
        CHECK(hit.back() == json{{"class", "DEVICE"},
                                 {"device", "ptu"},
                                 {"error", "pan axis hit a limit: resetting it, then resuming capture continuous"}});
        CHECK(b.devices.ptu().resets() == 1);
        CHECK(b.devices.ptu().last_reset() == ptu::ResetTarget::pan);
        b.run(300ms);
        CHECK(b.publisher.of("DEVICE").back() == json{{"class", "DEVICE"},
                                                      {"device", "ptu"},
                                                      {"state", "ready"},
                                                      {"reason", "limit recovery: the pan axis is reset, capture continuous resumed"}});
        CHECK(b.devices.ptu().rate_rad_s() == Approx(units::deg_to_rad(kSpeedDegS)));
        CHECK(b.status()["scheduler"].get<std::string>().find("1 limit hits (1 recovered)") != std::string::npos);
    }
    b.run(200ms);
    const auto cut = b.sweeps(false);
    REQUIRE_FALSE(cut.empty());
    INFO(cut.back().dump());
    CHECK(cut.back()["reason"].get<std::string>().find(expected) != std::string::npos);
    // The devices are back and a whole sweep follows, with a later id.
    REQUIRE(b.sweep_completes());
    CHECK(b.sweeps(true).back()["sweep"].get<std::uint64_t>() > cut.back()["sweep"].get<std::uint64_t>());
}

TEST_CASE("in-process: a device fault during a calibration's sweep does not count it", "[daemon][inproc]") {
    Bench b;
    b.start();
    b.run(300ms);
    b.calibrate(client::CalibrateAction::start, 1);
    b.run(2s);
    b.devices.lidar().unplug("EOF", 300ms);
    REQUIRE(b.run_until([&] { return b.count("CALIBRATE", "result") == 1; }));
    CHECK(b.solved_scans >= 158);  // one whole sweep, not the cut one
    CHECK(b.sweeps(false).size() >= 1);
}

TEST_CASE("in-process: SIGHUP reload, unchanged, broken and changed", "[daemon][inproc]") {
    Bench b;
    b.write_config("[scan]\nspeed_deg_s = 90.0\n[state]\ndirectory = \"" + b.state_dir.path().string() +
                   "\"\n[calibration]\nrun_at_start = \"never\"\n[correction]\ntilt_mode = \"software\"\n[log]\nlevel = \"warn\"\n");
    b.start();
    REQUIRE(b.sweep_completes());
    b.run(1s);
    const std::size_t cut_before = b.sweeps(false).size();
    SECTION("unchanged: the sweep in progress carries on") {
        b.daemon->reload();
        REQUIRE(b.sweep_completes());
        CHECK(b.sweeps(false).size() == cut_before);
        CHECK(b.devices.lidars_made == 1);
    }
    SECTION("broken: the running configuration stays") {
        b.write_config("[scan]\nspeed_deg_s = \"fast\"\n");
        b.daemon->reload();
        CHECK(b.daemon->backend().config()["scan"]["speed_deg_s"] == 90.0);
        REQUIRE(b.sweep_completes());
        CHECK(b.sweeps(false).size() == cut_before);
    }
    SECTION("changed: the new pan speed, the sweep restarts; a changed [lidar] reopens the LIDAR") {
        b.write_config("[scan]\nspeed_deg_s = 60.0\n[state]\ndirectory = \"" + b.state_dir.path().string() +
                       "\"\n[calibration]\nrun_at_start = \"never\"\n[correction]\ntilt_mode = \"software\"\n[log]\nlevel = "
                       "\"warn\"\n[lidar]\nstream_timeout_ms = 300\n");
        b.daemon->reload();
        b.run(100ms);
        CHECK(b.daemon->backend().config()["scan"]["speed_deg_s"] == 60.0);
        CHECK(b.devices.ptu().rate_rad_s() == Approx(units::deg_to_rad(60.0)));
        CHECK(b.devices.lidars_made == 2);
        CHECK(b.devices.ptus_made == 1);
        CHECK(b.sweeps(false).size() > cut_before);
        REQUIRE(b.sweep_completes(1, 30s));
    }
}

TEST_CASE("in-process: a garbage state file is set aside, the defaults used, then a valid state saved",
          "[daemon][inproc]") {
    const std::string garbage = "{\"version\": 1, \"installation\": [garbage\x01\x02";
    Bench b([&](DaemonConfig& c) { test::write_plain_file(std::filesystem::path(c.state.directory) / "state.json", garbage); });
    b.bias_result = bias_of(0.5, 0.005);
    b.start();
    const json s = b.status();
    INFO(s["calibration"].dump());
    CHECK(s["calibration"]["calibrated"] == false);
    CHECK(s["calibration"]["state_loaded"] == "corrupt");
    // Set aside, not lost: state.json.corrupt-* holds the garbage.
    std::optional<std::filesystem::path> aside;
    for (const auto& e : std::filesystem::directory_iterator(b.state_dir.path()))
        if (e.path().filename().string().rfind("state.json.corrupt-", 0) == 0) aside = e.path();
    REQUIRE(aside);
    CHECK(test::read_file(*aside) == garbage);
    // A BIAS decision saves a valid state.
    REQUIRE(b.run_until([&] { return b.count("BIAS") >= 1; }));
    b.run(100ms);
    const json saved = json::parse(test::read_file(b.state_dir.path() / "state.json"), nullptr, false);
    INFO(saved.dump());
    REQUIRE(saved.is_object());
    CHECK_FALSE(saved.value("alpha_history", json::array()).empty());
}

TEST_CASE("in-process: a tilt limit hit in tilt mode: the tilt is reset, then commanded to -alpha again",
          "[daemon][inproc]") {
    Bench b([](DaemonConfig& c) { c.correction.tilt_mode = TiltMode::tilt; });
    b.bias_result = bias_of(1.0, 0.005);
    b.start();
    REQUIRE(b.run_until([&] { return b.count("BIAS") >= 1; }));
    b.run(500ms);
    const auto levelled = b.devices.ptu().tilt_counts();
    REQUIRE(levelled == std::lround(-1.0 * 3600.0 / test::FakePtu::kTiltArcsec));
    b.devices.ptu().limit(ptu::Axis::tilt);
    b.run(50ms);
    CHECK(b.devices.ptu().last_reset() == ptu::ResetTarget::tilt);
    CHECK(b.devices.ptu().tilt_counts() == 0);  // homed
    b.run(500ms);
    CHECK(b.publisher.of("DEVICE").back()["reason"] == "limit recovery: the tilt axis is reset, capture continuous resumed");
    CHECK(b.devices.ptu().tilt_counts() == levelled);
    // A whole sweep follows at the levelled tilt.
    REQUIRE(b.sweep_completes());
}

TEST_CASE("in-process: scans taken while the tilt moves carry the PTU model's tilt and belong to no sweep",
          "[daemon][inproc]") {
    Bench b([](DaemonConfig& c) { c.correction.tilt_mode = TiltMode::tilt; });
    b.bias_result = bias_of(1.0, 0.005);
    b.start();
    REQUIRE(b.run_until([&] { return b.count("BIAS") >= 1; }));
    REQUIRE(b.publisher.of("BIAS").back()["verdict"] == "applied");
    REQUIRE(b.sweep_completes());
    const double position_rad = units::arcsec_to_rad(test::FakePtu::kTiltArcsec);
    const double target_rad = static_cast<double>(b.devices.ptu().tilt_counts()) * position_rad;
    REQUIRE(target_rad < -0.9 * units::deg_to_rad(1.0));
    // The fake's moves take 100 ms: a few 25 ms scans fall inside each (the first levels the
    // tilt at 0 at start, the last goes to the target).
    const auto& frames = b.publisher.scans;
    std::size_t last_move_begin = frames.size(), last_move_end = frames.size(), moving = 0;
    for (std::size_t i = 0; i < frames.size(); ++i) {
        if (frames[i].tilt_source != TiltSource::measured) continue;
        ++moving;
        CHECK(frames[i].sweep_id == 0);
        if (i == 0 || frames[i - 1].tilt_source != TiltSource::measured) last_move_begin = i;
        last_move_end = i + 1;
    }
    REQUIRE(last_move_end < frames.size());
    CHECK(last_move_end - last_move_begin >= 2);
    CHECK(last_move_end - last_move_begin <= 5);
    for (std::size_t i = last_move_begin; i < last_move_end; ++i) {
        CHECK(frames[i].tilt_rad < -0.5 * position_rad);  // between the old tilt (0) and the target
        CHECK(frames[i].tilt_rad > target_rad + 0.5 * position_rad);
    }
    for (std::size_t i = last_move_end; i < frames.size(); ++i) {
        CHECK(frames[i].tilt_source == TiltSource::commanded);
        CHECK(frames[i].tilt_rad == Approx(target_rad).margin(1e-9));
    }
    CHECK(b.status()["capture"]["scans_tilt_moving"].get<std::uint64_t>() == moving);
}

TEST_CASE("in-process: a restart resumes the online alpha filter from the state file", "[daemon][inproc]") {
    test::TempDir kept;
    std::uint64_t fused = 0;
    double sigma_deg = 0.0;
    {
        Bench b([&](DaemonConfig& c) { c.state.directory = kept.path().string(); });
        b.bias_result = bias_of(1.0, 0.005);
        b.start();
        REQUIRE(b.run_until([&] { return b.count("BIAS") >= 4; }));
        const json filter = b.status()["bias_filter"];
        fused = filter["sweeps_fused"].get<std::uint64_t>();
        sigma_deg = filter["sigma_deg"].get<double>();
        bool stopped = false;
        b.daemon->stop([&] { stopped = true; });
        b.run(100ms);
        REQUIRE(stopped);
    }
    CHECK(fused >= 4);
    Bench again([&](DaemonConfig& c) { c.state.directory = kept.path().string(); });
    again.start();
    const json filter = again.status()["bias_filter"];
    INFO(filter.dump());
    CHECK(filter["initialised"] == true);
    CHECK(filter["sweeps_fused"] == fused);
    CHECK(filter["sigma_deg"].get<double>() == Approx(sigma_deg).epsilon(1e-9));
    CHECK(filter["alpha_deg"].get<double>() == Approx(1.0));
    CHECK(again.status()["calibration"]["alpha_deg"].get<double>() == Approx(1.0));
}

TEST_CASE("in-process: stop halts the pan, saves the state and publishes nothing after", "[daemon][inproc]") {
    Bench b;
    b.start();
    REQUIRE(b.sweep_completes());
    bool stopped = false;
    b.daemon->stop([&] { stopped = true; });
    b.run(100ms);
    CHECK(stopped);
    CHECK(b.devices.ptu().rate_rad_s() == 0.0);
    const std::size_t events = b.publisher.events.size();
    b.run(5s);
    CHECK(b.publisher.events.size() == events);
    CHECK(std::filesystem::exists(b.state_dir.path() / "state.json"));
    b.daemon->stop([] { FAIL("a second stop"); });
}

TEST_CASE("in-process: stop before the PTU is ready ends at once", "[daemon][inproc]") {
    Bench b;
    b.start();
    bool stopped = false;
    b.daemon->stop([&] { stopped = true; });  // the PTU is not ready yet
    b.clock.run_ready();
    CHECK(stopped);
}

TEST_CASE("the calibration controller alone: one run at a time, a late result discarded, progress shares",
          "[daemon][inproc][calibration]") {
    boost::asio::io_context io;
    ManualJobs jobs;
    std::vector<json> events;
    std::vector<std::pair<Mode, CalibrationController::Ending>> ended;
    int adopted = 0;
    CalibrationController::Callbacks cb;
    cb.installation = [] { return calib::RigInstallation{}; };
    cb.publish = [&](const json& e) { events.push_back(e); };
    cb.adopt = [&](const calib::PipelineOutcome&, const json&, const std::vector<std::uint64_t>&) { ++adopted; };
    cb.ended = [&](Mode then, CalibrationController::Ending e) { ended.emplace_back(then, e); };
    const auto solver = [](calib::Pipeline, const calib::Sweep&, const calib::RigInstallation& initial) {
        calib::PipelineOutcome o;
        o.result = calib::make_result("joint", initial);
        o.result.ok = true;
        return o;
    };
    CalibrationController c(io, jobs, solver, {2, calib::Pipeline::joint, "joint"}, cb);
    const auto sweep = std::make_shared<const calib::Sweep>();
    const auto poll = [&] {
        io.restart();
        io.poll();
    };

    REQUIRE(c.start(0, Mode::calibrate, "request") == 2);  // calibrate returns to capture
    CHECK_FALSE(c.start(1, Mode::idle, "request"));
    CHECK(c.progress() == 0.0);
    c.on_sweep(sweep, 7);
    CHECK(c.progress() == Approx(1.0 / 3.0));
    c.on_sweep(sweep, 8);
    CHECK(c.solving());
    CHECK(c.progress() == Approx(2.0 / 3.0));
    c.on_sweep(sweep, 9);  // while solving: not collected
    CHECK(c.sweeps_done() == 0);
    REQUIRE(c.cancel("request") == Mode::capture);
    CHECK_FALSE(c.cancel("request"));
    jobs.run_all();
    poll();
    CHECK(adopted == 0);  // the cancelled run's result is discarded
    CHECK(ended.empty());
    CHECK(c.last().is_null());

    REQUIRE(c.start(1, Mode::idle, "request") == 1);
    c.on_sweep(sweep, 10);
    jobs.run_all();
    poll();
    CHECK(adopted == 1);
    REQUIRE(ended.size() == 1);
    CHECK(ended[0] == std::pair{Mode::idle, CalibrationController::Ending::done});
    CHECK_FALSE(c.active());
    CHECK(c.last()["ok"] == true);
    CHECK(events.back()["state"] == "result");
}
