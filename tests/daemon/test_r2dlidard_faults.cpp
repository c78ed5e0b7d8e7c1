// r2dlidard under faults during capture (issue 5): the real r2dsim rig (config/sim/rig.toml) on
// TCP, the real r2dlidard capturing at 60°/s (a 360° sweep in 6 s) and a client watching events
// and half-sweep clouds. The faults come from r2dsim's control socket. For every fault the daemon
// must keep running (its process alive, STATUS answered), report it (DEVICE events, the device
// counters), recover (streaming / ready again, complete sweeps again), and never publish a complete
// half sweep or sweep across the fault: the sweep in progress is marked incomplete with a reason.
//   1. LIDAR unplug 1500 ms mid-sweep.
//   2. PTU stall 1500 ms mid-sweep.
//   3. checksum bursts on the LIDAR (corrupt 0.2 for 1 s).
//   4. PTU error replies: a spurious limit event (the pan reset and resumed), and a goto the unit refuses.
//   5. SIGHUP with a broken, an unchanged, then a valid changed configuration.
// A garbage state file, which needs no devices nor real time, is tested in process
// (test_daemon_inproc).
#include "r2dlidard_harness.hpp"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <time.h>

using namespace std::chrono_literals;
using nlohmann::json;
using r2d::client::Message;
using r2d::test::NotifyCollector;
using r2d::test::NotifySocket;
using r2d::test::TempDir;

namespace {

constexpr double kSpeedDegS = 60.0;

std::int64_t monotonic_ns() {
    timespec ts{};
    ::clock_gettime(CLOCK_MONOTONIC, &ts);
    return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

/// A half-sweep cloud as the client saw it: its span in host CLOCK_MONOTONIC.
struct HalfFrame {
    std::uint64_t sweep_id = 0;
    std::string half;
    bool complete = false;
    std::string reason;
    std::int64_t first_ns = 0;
    std::int64_t last_ns = 0;
};

/// r2dsim and r2dlidard (capture at 60°/s, no calibration at start) with a client watching
/// events and half sweeps; everything the client reads is kept.
class FaultRig {
public:
    /// `before_start` runs after the configuration is written, before the daemon starts.
    explicit FaultRig(const std::function<void(FaultRig&)>& before_start = {},
                      const std::string& tilt_mode = "software")
        : sim_(r2d::test::start_rig_sim(R2DSIM_PATH, R2D_SOURCE_DIR, dir_)),
          settings_(r2d::test::settings_for(*sim_, dir_)),
          config_path_((dir_ / "r2dlidard.toml").string()),
          manager_(dir_ / "notify.sock") {
        settings_.speed_deg_s = kSpeedDegS;
        settings_.start_mode = "capture";
        settings_.tilt_mode = tilt_mode;
        write_config(settings_);
        REQUIRE(manager_.ok());
        if (before_start) before_start(*this);
        daemon_ = r2d::test::start_daemon(R2DLIDARD_PATH, config_path_, manager_);
        notifications_ = std::make_unique<NotifyCollector>(manager_);
        REQUIRE(notifications_->wait_for("READY=1", 1, 20s));
        client_.emplace(r2d::client::Connection::connect_unix(settings_.socket));
        r2d::client::WatchRequest watch;
        watch.events = true;
        watch.sweeps = true;
        REQUIRE(client_->request(watch).cls == "WATCH");
    }

    void write_config(const r2d::test::DaemonSettings& s) {
        r2d::test::write_plain_file(config_path_, r2d::test::daemon_config_text(s));
    }

    /// Reads until `pred`, keeping events and half-sweep frames.
    Message next(std::chrono::milliseconds timeout, const std::function<bool(const Message&)>& pred) {
        return r2d::test::wait_for(*client_, timeout, pred, [this](const Message& m) { keep(m); });
    }
    /// The first event from index `from` on that satisfies `pred`, among those already read or
    /// else the next ones (the daemon's order of events is not the test's business).
    json event_since(std::size_t from, std::chrono::milliseconds timeout, const std::function<bool(const json&)>& pred) {
        for (std::size_t i = from; i < events_.size(); ++i)
            if (pred(events_[i])) return events_[i];
        return next(timeout, [&](const Message& m) { return m.cls != "CLOUD" && pred(m.json); }).json;
    }
    /// Reads everything for `duration` (no message needed).
    void drain(std::chrono::milliseconds duration) {
        const auto end = std::chrono::steady_clock::now() + duration;
        for (;;) {
            const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - std::chrono::steady_clock::now());
            if (left <= 0ms) return;
            try {
                keep(client_->read(left));
            } catch (const r2d::client::ClientError& e) {
                if (e.kind() != r2d::client::ClientError::Kind::timeout) throw;
                return;
            }
        }
    }
    Message complete_sweep(std::chrono::milliseconds timeout = 40s) {
        return next(timeout, [](const Message& m) { return m.cls == "SWEEP" && m.json.value("complete", false); });
    }

    /// The daemon still runs and answers STATUS; returns the STATUS.
    json alive_status() {
        REQUIRE_FALSE(daemon_->ended().has_value());
        const Message status = client_->request(r2d::client::StatusRequest{}, 10s);
        REQUIRE(status.cls == "STATUS");
        return status.json;
    }

    static const json& device(const json& status, const std::string& name) { return r2d::test::device_status(status, name); }

    /// Events of `cls` seen so far from index `from` on.
    std::vector<json> events(const std::string& cls, std::size_t from = 0) const {
        std::vector<json> out;
        for (std::size_t i = from; i < events_.size(); ++i)
            if (events_[i].at("class") == cls) out.push_back(events_[i]);
        return out;
    }
    [[nodiscard]] std::size_t event_count() const { return events_.size(); }
    [[nodiscard]] const std::vector<HalfFrame>& frames() const { return frames_; }

    /// No complete half sweep has rays on both sides of [begin_ns, end_ns], nor inside it
    /// after `grace_ns` (the time the daemon needs to notice the fault at all).
    /// Returns the count of half sweeps that overlap the window.
    std::size_t check_no_complete_half_across(std::int64_t begin_ns, std::int64_t end_ns, std::int64_t grace_ns) const {
        std::size_t overlapping = 0;
        for (const HalfFrame& f : frames_) {
            const bool across = f.first_ns < begin_ns && f.last_ns > end_ns;
            const bool inside = f.last_ns > begin_ns + grace_ns && f.first_ns < end_ns;
            if (!across && !inside) continue;
            ++overlapping;
            INFO("half sweep " << f.sweep_id << " " << f.half << " [" << (f.first_ns - begin_ns) * 1e-9 << " s, "
                               << (f.last_ns - begin_ns) * 1e-9 << " s] from the fault's start");
            CHECK_FALSE(f.complete);
            CHECK_FALSE(f.reason.empty());
        }
        // The half in progress when the fault began was published, cut: incomplete, its rays
        // starting before the fault and running up to it (within the detection grace).
        const bool cut = std::any_of(frames_.begin(), frames_.end(), [&](const HalfFrame& f) {
            return !f.complete && f.first_ns < begin_ns && f.last_ns > begin_ns - 500'000'000 &&
                   f.last_ns < end_ns;
        });
        INFO(overlapping << " half sweeps overlap the fault, " << frames_.size() << " seen");
        CHECK(cut);
        return overlapping;
    }

    r2d::test_support::SimProcess& sim() { return *sim_; }
    r2d::test_support::ChildProcess& daemon() { return *daemon_; }
    NotifyCollector& notifications() { return *notifications_; }
    r2d::client::Connection& client() { return *client_; }
    r2d::test::DaemonSettings& settings() { return settings_; }
    const TempDir& dir() const { return dir_; }

private:
    void keep(const Message& m) {
        if (m.cls == "CLOUD" && m.cloud && m.cloud->header.kind == r2d::client::CloudKind::sweep) {
            HalfFrame f;
            const auto& h = m.cloud->header;
            f.sweep_id = h.sweep_id;
            f.half = std::string(r2d::client::to_string(h.half));
            f.complete = h.complete;
            f.reason = h.incomplete_reason;
            f.first_ns = h.stamp_ns;
            float last_s = 0.0F;
            for (const r2d::client::Point& p : m.cloud->points()) last_s = std::max(last_s, p.t_s);
            f.last_ns = h.stamp_ns + static_cast<std::int64_t>(static_cast<double>(last_s) * 1e9);
            frames_.push_back(f);
        } else if (m.cls != "CLOUD" && m.cls != "STATUS") {
            events_.push_back(m.json);
        }
    }

    TempDir dir_;
    std::unique_ptr<r2d::test_support::SimProcess> sim_;
    r2d::test::DaemonSettings settings_;
    std::string config_path_;
    NotifySocket manager_;
    std::unique_ptr<r2d::test_support::ChildProcess> daemon_;
    std::unique_ptr<NotifyCollector> notifications_;
    std::optional<r2d::client::Connection> client_;
    std::vector<json> events_;
    std::vector<HalfFrame> frames_;
};

std::uint64_t counter(const json& device, const std::string& name) {
    return device.at("counters").at(name).get<std::uint64_t>();
}

/// Waits for a complete sweep, then until `into_s` into the next one: a fault then hits a sweep
/// in progress.
void wait_mid_sweep(FaultRig& rig, double into_s = 1.5) {
    (void)rig.complete_sweep();
    rig.drain(std::chrono::milliseconds(static_cast<int>(into_s * 1000)));
}

}  // namespace

TEST_CASE("faults: a LIDAR unplugged mid-sweep", "[daemon][faults]") {
    FaultRig rig;
    wait_mid_sweep(rig);
    const json before = rig.alive_status();
    const std::size_t from = rig.event_count();
    const std::int64_t fault_ns = monotonic_ns();
    REQUIRE(rig.sim().control("unplug 1500").rfind("ok", 0) == 0);
    const std::int64_t fault_end_ns = fault_ns + 1'500'000'000;

    // Reported: the LIDAR leaves streaming, and the sweep in progress ends incomplete.
    const json left = rig.event_since(from, 10s, [](const json& e) {
        return e.at("class") == "DEVICE" && e.value("device", "") == "lidar" && e.value("state", "") != "streaming";
    });
    INFO(left.dump());
    const json incomplete = rig.event_since(from, 10s, [](const json& e) {
        return e.at("class") == "SWEEP" && !e.value("complete", true);
    });
    INFO(incomplete.dump());
    CHECK_FALSE(incomplete.value("reason", "").empty());
    (void)rig.alive_status();
    // Recovered: streaming again, then a complete sweep.
    (void)rig.event_since(from, 20s, [](const json& e) {
        return e.at("class") == "DEVICE" && e.value("device", "") == "lidar" && e.value("state", "") == "streaming";
    });
    const Message whole = rig.complete_sweep();
    const json after = rig.alive_status();
    const json& lidar_before = FaultRig::device(before, "lidar");
    const json& lidar_after = FaultRig::device(after, "lidar");
    INFO(lidar_after.dump());
    CHECK(lidar_after.at("state") == "streaming");
    CHECK(counter(lidar_after, "connection_losses") + counter(lidar_after, "timeouts") >
          counter(lidar_before, "connection_losses") + counter(lidar_before, "timeouts"));
    CHECK(counter(lidar_after, "reconnects") > counter(lidar_before, "reconnects"));
    CHECK(after.at("capture").at("sweeps_incomplete").get<std::uint64_t>() >
          before.at("capture").at("sweeps_incomplete").get<std::uint64_t>());
    // No complete SWEEP event between the fault and the recovery's sweep, and no complete half
    // across the gap (an unplug is seen at once: the connection closes).
    for (const json& s : rig.events("SWEEP", from)) {
        if (s.at("sweep") == whole.json.at("sweep")) break;
        INFO(s.dump());
        CHECK_FALSE(s.at("complete").get<bool>());
    }
    const std::size_t overlapping = rig.check_no_complete_half_across(fault_ns, fault_end_ns, 0);
    std::printf("unplug 1500 ms: connection_losses +%llu, open_failures +%llu, reconnects +%llu, sweeps_incomplete +%llu, "
                "first incomplete reason \"%s\", %zu half sweeps overlapping\n",
                static_cast<unsigned long long>(counter(lidar_after, "connection_losses") - counter(lidar_before, "connection_losses")),
                static_cast<unsigned long long>(counter(lidar_after, "open_failures") - counter(lidar_before, "open_failures")),
                static_cast<unsigned long long>(counter(lidar_after, "reconnects") - counter(lidar_before, "reconnects")),
                static_cast<unsigned long long>(after.at("capture").at("sweeps_incomplete").get<std::uint64_t>() -
                                                before.at("capture").at("sweeps_incomplete").get<std::uint64_t>()),
                incomplete.value("reason", "").c_str(), overlapping);
}

TEST_CASE("faults: the PTU stalls mid-sweep", "[daemon][faults]") {
    FaultRig rig;
    wait_mid_sweep(rig);
    const json before = rig.alive_status();
    const std::size_t from = rig.event_count();
    const std::int64_t fault_ns = monotonic_ns();
    REQUIRE(rig.sim().control("ptu stall 1500").rfind("ok", 0) == 0);
    const std::int64_t fault_end_ns = fault_ns + 1'500'000'000;

    const json incomplete = rig.event_since(from, 10s, [](const json& e) {
        return e.at("class") == "SWEEP" && !e.value("complete", true);
    });
    INFO(incomplete.dump());
    CHECK_FALSE(incomplete.value("reason", "").empty());
    const Message whole = rig.complete_sweep();
    const json after = rig.alive_status();
    const json& ptu_before = FaultRig::device(before, "ptu");
    const json& ptu_after = FaultRig::device(after, "ptu");
    INFO(ptu_after.dump());
    CHECK(ptu_after.at("state") == "ready");
    // Reported: the unanswered queries count as timeouts (and the link may have been reopened).
    CHECK(counter(ptu_after, "timeouts") > counter(ptu_before, "timeouts"));
    // A poll unanswered twice (2 × poll_timeout 300 ms, well inside the 1.5 s stall) is a lost
    // link: the PTU left ready, and came back.
    bool left_ready = false, back_ready = false;
    for (const json& d : rig.events("DEVICE", from)) {
        if (d.at("device") != "ptu" || !d.contains("state")) continue;
        if (d.at("state") != "ready") left_ready = true;
        else if (left_ready) back_ready = true;
    }
    CHECK(left_ready);
    CHECK(back_ready);
    for (const json& s : rig.events("SWEEP", from)) {
        if (s.at("sweep") == whole.json.at("sweep")) break;
        INFO(s.dump());
        CHECK_FALSE(s.at("complete").get<bool>());
    }
    // A stalled PTU goes on turning; the pan model extrapolates from its last position reply
    // for up to max_extrapolation_ns (250 ms, pan_model.hpp) and then has no answer (no_pan).
    // The last reply came at most a poll period (20 ms) plus its 9600 baud transfer (~15 ms)
    // before the stall: no complete half may hold rays later than 300 ms into it.
    const std::size_t overlapping = rig.check_no_complete_half_across(fault_ns, fault_end_ns, 300'000'000);
    std::printf("ptu stall 1500 ms: timeouts +%llu, retries +%llu, connection_losses +%llu, reconnects +%llu, "
                "first incomplete reason \"%s\", %zu half sweeps overlapping\n",
                static_cast<unsigned long long>(counter(ptu_after, "timeouts") - counter(ptu_before, "timeouts")),
                static_cast<unsigned long long>(counter(ptu_after, "retries") - counter(ptu_before, "retries")),
                static_cast<unsigned long long>(counter(ptu_after, "connection_losses") - counter(ptu_before, "connection_losses")),
                static_cast<unsigned long long>(counter(ptu_after, "reconnects") - counter(ptu_before, "reconnects")),
                incomplete.value("reason", "").c_str(), overlapping);
}

TEST_CASE("faults: checksum bursts on the LIDAR", "[daemon][faults]") {
    FaultRig rig;
    wait_mid_sweep(rig);
    const json before = rig.alive_status();
    const std::size_t from = rig.event_count();
    REQUIRE(rig.sim().control("corrupt 0.2").rfind("ok", 0) == 0);
    rig.drain(1000ms);
    REQUIRE(rig.sim().control("clear").rfind("ok", 0) == 0);
    // The sweep in progress may stay complete: a dropped scan is a seq gap of one, and up to
    // max_missed_scans (2) in a row are allowed. Three or more in a row end it as lost_scans,
    // nothing else may.
    const json first = rig.event_since(from, 20s, [](const json& e) { return e.at("class") == "SWEEP"; });
    INFO(first.dump());
    if (!first.at("complete").get<bool>()) CHECK(first.at("reason").get<std::string>().rfind("lost_scans", 0) == 0);
    const Message whole = rig.complete_sweep();
    const json after = rig.alive_status();
    const json& lidar_before = FaultRig::device(before, "lidar");
    const json& lidar_after = FaultRig::device(after, "lidar");
    INFO(lidar_after.dump());
    CHECK(lidar_after.at("state") == "streaming");
    const std::uint64_t dropped = counter(lidar_after, "dropped_checksum") - counter(lidar_before, "dropped_checksum");
    // 40 scans at 20 %: 8 expected; 1..20 is far outside any binomial doubt.
    CHECK(dropped >= 1);
    CHECK(dropped <= 20);
    // Dropped scans are not a lost connection.
    CHECK(counter(lidar_after, "connection_losses") == counter(lidar_before, "connection_losses"));
    for (const json& d : rig.events("DEVICE", from)) {
        INFO(d.dump());
        CHECK(d.at("device") != "lidar");
    }
    std::printf("corrupt 0.2 for 1 s: dropped_checksum +%llu, sweep in progress %s%s%s, next sweep %llu complete\n",
                static_cast<unsigned long long>(dropped), first.at("complete").get<bool>() ? "complete" : "incomplete",
                first.contains("reason") ? ": " : "", first.value("reason", "").c_str(),
                static_cast<unsigned long long>(whole.json.at("sweep").get<std::uint64_t>()));
}

TEST_CASE("faults: PTU error replies", "[daemon][faults]") {
    FaultRig rig;
    wait_mid_sweep(rig);
    const json before = rig.alive_status();
    const std::size_t from = rig.event_count();
    // A spurious limit event (!P) in the middle of the continuous pan: the unit says the pan's
    // position may be lost, so the sweep in progress is cut; reported as a DEVICE error.
    REQUIRE(rig.sim().control("ptu limit_event P").rfind("ok", 0) == 0);
    const json limit = rig.event_since(from, 10s, [](const json& e) {
        return e.at("class") == "DEVICE" && e.value("device", "") == "ptu" && e.contains("error");
    });
    INFO(limit.dump());
    CHECK(limit.at("error").get<std::string>().find("limit") != std::string::npos);
    const json cut = rig.event_since(from, 10s, [](const json& e) { return e.at("class") == "SWEEP"; });
    INFO(cut.dump());
    CHECK_FALSE(cut.at("complete").get<bool>());
    CHECK(cut.value("reason", "").find("limit") != std::string::npos);
    const json after_limit = rig.alive_status();
    const json& ptu_after_limit = FaultRig::device(after_limit, "ptu");
    INFO(ptu_after_limit.dump());
    CHECK(ptu_after_limit.at("state") == "ready");
    CHECK(counter(ptu_after_limit, "limit_events") == counter(FaultRig::device(before, "ptu"), "limit_events") + 1);
    // The scheduler homes the pan (R P: the reset's own !P is no limit event) and pans again.
    const json recovered = rig.event_since(from, 60s, [](const json& e) {
        return e.at("class") == "DEVICE" && e.value("device", "") == "ptu" && e.value("state", "") == "ready" &&
               e.value("reason", "").rfind("limit recovery: ", 0) == 0;
    });
    CHECK(recovered.at("reason") == "limit recovery: the pan axis is reset, capture continuous resumed");
    (void)rig.complete_sweep();
    CHECK(counter(FaultRig::device(rig.alive_status(), "ptu"), "limit_events") ==
          counter(FaultRig::device(before, "ptu"), "limit_events") + 1);

    // In idle mode: a goto beyond the unit's own limits is an ERROR naming the field
    // (docs/protocol.md), and a speed above the unit's PU gets its `!` reply, which comes back
    // as a DEVICE error event; the daemon goes on.
    r2d::client::ModeRequest idle;
    idle.mode = r2d::client::Mode::idle;
    REQUIRE(rig.client().request(idle).cls == "MODE");
    const json unit = FaultRig::device(rig.alive_status(), "ptu").at("unit");
    const double tilt_max_deg = unit.at("tilt_max").get<double>() * unit.at("tilt_resolution_arcsec").get<double>() / 3600.0;
    REQUIRE(tilt_max_deg < 89.0);
    r2d::client::PtuRequest beyond;
    beyond.action = r2d::client::PtuAction::go_to;
    beyond.tilt_deg = 89.5;
    const Message beyond_reply = rig.client().request(beyond);
    INFO(beyond_reply.json.dump());
    CHECK(beyond_reply.cls == "ERROR");
    CHECK(beyond_reply.json.value("field", "") == "tilt_deg");

    // rig.toml's PTU: PU 12000 positions/s at 23.142857"/position, 77.1°/s.
    r2d::client::PtuRequest too_fast;
    too_fast.action = r2d::client::PtuAction::go_to;
    too_fast.pan_deg = 10.0;
    too_fast.speed_deg_s = 95.0;
    const Message too_fast_reply = rig.client().request(too_fast);
    INFO(too_fast_reply.json.dump());
    CHECK(too_fast_reply.cls == "PTU");
    const Message refused = rig.next(10s, [](const Message& m) {
        return m.cls == "DEVICE" && m.json.value("device", "") == "ptu" && m.json.contains("error");
    });
    INFO(refused.json.dump());
    CHECK(refused.json.at("error").get<std::string>().find("PS") != std::string::npos);
    const json after = rig.alive_status();
    const json& ptu_after = FaultRig::device(after, "ptu");
    CHECK(ptu_after.at("state") == "ready");
    CHECK(counter(ptu_after, "device_errors") > counter(ptu_after_limit, "device_errors"));
    // And capture resumes.
    r2d::client::ModeRequest capture;
    capture.mode = r2d::client::Mode::capture;
    REQUIRE(rig.client().request(capture).cls == "MODE");
    (void)rig.complete_sweep();
    (void)rig.alive_status();
}

TEST_CASE("faults: SIGHUP with a broken, an unchanged, then a valid changed configuration", "[daemon][faults]") {
    FaultRig rig;
    const std::string config_path = (rig.dir() / "r2dlidard.toml").string();
    wait_mid_sweep(rig);
    const std::size_t ready_before = rig.notifications().count("READY=1");
    // A broken file: refused, the running configuration stays, READY again, and the sweep in
    // progress goes on undisturbed.
    r2d::test::write_plain_file(config_path,
                                r2d::test::daemon_config_text(rig.settings()) + "[scan\nspeed_deg_s = \n");
    REQUIRE(::kill(rig.daemon().pid(), SIGHUP) == 0);
    REQUIRE(rig.notifications().wait_for("RELOADING=1", 1, 10s));
    REQUIRE(rig.notifications().wait_for("READY=1", ready_before + 1, 10s));
    (void)rig.alive_status();
    const json config_kept = rig.client().request(r2d::client::ConfigRequest{}).json;
    CHECK(config_kept.at("config").at("scan").at("speed_deg_s").get<double>() == Approx(kSpeedDegS));
    const Message undisturbed = rig.next(20s, [](const Message& m) { return m.cls == "SWEEP"; });
    INFO(undisturbed.json.dump());
    CHECK(undisturbed.json.at("complete").get<bool>());

    // The same configuration again, mid-sweep: nothing to apply, the sweep goes on.
    rig.write_config(rig.settings());
    rig.drain(1500ms);
    REQUIRE(::kill(rig.daemon().pid(), SIGHUP) == 0);
    REQUIRE(rig.notifications().wait_for("RELOADING=1", 2, 10s));
    REQUIRE(rig.notifications().wait_for("READY=1", ready_before + 2, 10s));
    const Message kept = rig.next(20s, [](const Message& m) { return m.cls == "SWEEP"; });
    INFO(kept.json.dump());
    CHECK(kept.json.at("complete").get<bool>());

    // A valid change (another pan speed) mid-sweep: applied; the sweep in progress is cut
    // (incomplete), the next ones are complete at the new speed.
    rig.drain(1500ms);
    r2d::test::DaemonSettings changed = rig.settings();
    changed.speed_deg_s = 45.0;
    rig.write_config(changed);
    REQUIRE(::kill(rig.daemon().pid(), SIGHUP) == 0);
    REQUIRE(rig.notifications().wait_for("RELOADING=1", 3, 10s));
    REQUIRE(rig.notifications().wait_for("READY=1", ready_before + 3, 10s));
    const json config_new = rig.client().request(r2d::client::ConfigRequest{}).json;
    CHECK(config_new.at("config").at("scan").at("speed_deg_s").get<double>() == Approx(45.0));
    const Message cut = rig.next(20s, [](const Message& m) { return m.cls == "SWEEP"; });
    INFO(cut.json.dump());
    CHECK_FALSE(cut.json.at("complete").get<bool>());
    (void)rig.complete_sweep(60s);
    const json status = rig.alive_status();
    const json& ptu = FaultRig::device(status, "ptu");
    INFO(ptu.dump());
    REQUIRE(ptu.contains("pan"));
    // The pan model's rate against the commanded speed: the PTU runs at whole positions/s
    // (23.14"), far inside 1°/s.
    CHECK(std::abs(ptu.at("pan").at("rate_deg_s").get<double>()) == Approx(45.0).margin(1.0));
    // RELOADING=1 and READY=1 alternate: every reload ends READY.
    const auto notes = rig.notifications().messages();
    int reloading = 0;
    for (const std::string& n : notes) {
        if (n.find("RELOADING=1") != std::string::npos) ++reloading;
        if (n.find("READY=1") != std::string::npos && reloading > 0) --reloading;
    }
    CHECK(reloading == 0);
}
