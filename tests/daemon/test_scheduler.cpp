// The sweep scheduler against the real simulated PTU: r2dsim's PTU-D48E on TCP, a PtuDriver on
// its own io thread (support/ptu_live.hpp, as the PTU driver's end-to-end tests use it), the
// scheduler on the same io_context, and r2dsim's PTU truth file as the ground truth: the pan turns
// at the configured speed and direction and a sweep is 360° of true pan, idle halts it, step-and-
// scan dwells at each step for its scans and goes one way round, the tilt goes to the quantised −α
// in tilt mode and stays in software mode, idle after capture halts the pan, and a PTU unplug during capture is recovered (motion and sweeps resume). Pans run at 75°/s (the unit's PU
// is 77°/s) so that a sweep takes ~5 s; every wait is bounded.
#include "support/ptu_live.hpp"
#include "support/sim_process.hpp"

#include "r2d/common/text.hpp"
#include "r2d/daemon/sweep_scheduler.hpp"
#include "r2d/transport/tcp.hpp"

#include <boost/asio/steady_timer.hpp>
#include <catch2/catch.hpp>

#include <cmath>
#include <mutex>
#include <optional>
#include <vector>

using namespace r2d;
using namespace r2d::daemon;
using namespace std::chrono_literals;
using ptu_d48e::State;
using test_support::Live;
using test_support::SimProcess;
using test_support::TruthLine;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kPanArcsec = 23.142857;   // ptu-d48e.md §5.1, ⅛ step (r2dsim's default)
constexpr double kTiltArcsec = 11.571429;
constexpr double kSpeedDegS = 75.0;
double deg(double d) { return d * kPi / 180.0; }
double to_deg(double r) { return r * 180.0 / kPi; }
std::int64_t pan_counts_per_s(double deg_s) { return std::lround(deg_s * 3600.0 / kPanArcsec); }

/// Everything the scheduler reported, from the io thread.
struct Recorder {
    mutable std::mutex mutex;
    std::vector<SweepEvent> sweeps;
    std::vector<std::pair<bool, double>> tilts;
    std::vector<std::string> failures;

    SchedulerCallbacks callbacks() {
        SchedulerCallbacks c;
        c.on_sweep = [this](const SweepEvent& e) {
            std::lock_guard l(mutex);
            sweeps.push_back(e);
        };
        c.on_tilt = [this](bool moving, double t) {
            std::lock_guard l(mutex);
            tilts.emplace_back(moving, t);
        };
        c.on_failure = [this](const std::string& f) {
            std::lock_guard l(mutex);
            failures.push_back(f);
        };
        return c;
    }
    template <typename F>
    auto with(F f) const {
        std::lock_guard l(mutex);
        return f(*this);
    }
    /// The first event of `kind` after index `from` in the list, waiting up to `limit`.
    std::optional<SweepEvent> wait_sweep(SweepEvent::Kind kind, std::size_t from, std::chrono::milliseconds limit,
                                         std::size_t* at = nullptr) const {
        const auto end = std::chrono::steady_clock::now() + limit;
        do {
            {
                std::lock_guard l(mutex);
                for (std::size_t i = from; i < sweeps.size(); ++i)
                    if (sweeps[i].kind == kind) {
                        if (at) *at = i;
                        return sweeps[i];
                    }
            }
            std::this_thread::sleep_for(20ms);
        } while (std::chrono::steady_clock::now() < end);
        return std::nullopt;
    }
    std::size_t sweep_count() const {
        std::lock_guard l(mutex);
        return sweeps.size();
    }
};

/// r2dsim with its PTU on TCP, the driver, and a scheduler built on the io thread.
class Bench {
public:
    explicit Bench(SchedulerOptions options, ptu_d48e::DriverOptions driver_options = fast_driver())
        : truth_path_(test_support::temp_path("sched-truth")),
          sim_(R2DSIM_PATH, {"--no-tcp", "--pty", test_support::temp_path("sched-utm"), "--ptu-tcp", "127.0.0.1:0",
                             "--ptu-truth", truth_path_, "--control", test_support::temp_path("sched-ctl"), "--log-level",
                             "warn"}),
          live_(maker(sim_.ready().field("ptu_tcp")), driver_options, [this](State s, const std::string&) {
              if (scheduler_) scheduler_->on_ptu_state(s);
          }) {
        // Built at once, before the PTU is ready: it must wait in the requested mode.
        live_.on_io([&] {
            clock_ = std::make_unique<SteadyClock>(live_.io());
            unit_ = std::make_unique<PtuDriverUnit>(live_.driver());
            scheduler_ = std::make_unique<SweepScheduler>(live_.io(), *clock_, *unit_, options, rec.callbacks());
        });
    }
    ~Bench() {
        live_.on_io([&] {
            scan_timer_.reset();
            scheduler_.reset();
        });
        std::filesystem::remove(truth_path_);
    }

    static ptu_d48e::DriverOptions fast_driver() {
        ptu_d48e::DriverOptions o = test_support::e2e_options();
        o.poll_period = 20ms;
        o.pan_acceleration = 40000;  // at speed within 0.3 s
        o.tilt_speed = 4000;
        return o;
    }

    /// Runs `fn(scheduler)` on the io thread.
    void on(const std::function<void(SweepScheduler&)>& fn) {
        live_.on_io([&] { fn(*scheduler_); });
    }
    SchedulerStatus status() const { return scheduler_->status(); }
    bool wait_status(const std::function<bool(const SchedulerStatus&)>& pred, std::chrono::milliseconds limit) const {
        const auto end = std::chrono::steady_clock::now() + limit;
        while (std::chrono::steady_clock::now() < end) {
            if (pred(status())) return true;
            std::this_thread::sleep_for(20ms);
        }
        return pred(status());
    }
    /// Plays the UTM-30LX: a scan every 25 ms, its first ray stamped now.
    void start_scans() {
        live_.on_io([&] {
            scan_timer_ = std::make_unique<boost::asio::steady_timer>(live_.io());
            tick();
        });
    }
    std::vector<TruthLine> truth() const { return test_support::read_truth(truth_path_); }
    std::string control(const std::string& request) const { return sim_.control(request); }
    Live& live() { return live_; }

    Recorder rec;

private:
    static Live::Maker maker(const std::string& endpoint) {
        return [endpoint](boost::asio::io_context& io) -> std::unique_ptr<transport::Transport> {
            const auto hp = text::parse_host_port(endpoint);
            if (!hp) throw std::runtime_error("bad endpoint " + endpoint + ": " + hp.error().message);
            return std::make_unique<transport::TcpTransport>(io, hp->host, std::to_string(hp->port));
        };
    }
    void tick() {
        scan_timer_->expires_after(25ms);
        scan_timer_->async_wait([this](const boost::system::error_code& ec) {
            if (ec || !scan_timer_) return;
            scheduler_->on_scan(transport::monotonic_now_ns());
            tick();
        });
    }

    std::string truth_path_;
    SimProcess sim_;
    std::unique_ptr<SteadyClock> clock_;
    std::unique_ptr<PtuDriverUnit> unit_;
    std::unique_ptr<SweepScheduler> scheduler_;
    std::unique_ptr<boost::asio::steady_timer> scan_timer_;
    Live live_;
};

/// True pan travel between two host instants (unwrapped over the truth lines, interpolated at
/// both ends), radians.
double true_travel(const std::vector<TruthLine>& truth, std::int64_t from_ns, std::int64_t to_ns) {
    double travel = 0.0;
    double prev = test_support::truth_at(truth, from_ns);
    for (const auto& t : truth) {
        if (t.host_ns <= from_ns) continue;
        if (t.host_ns >= to_ns) break;
        travel += ptu_d48e::wrap_pi(t.pan_rad - prev);
        prev = t.pan_rad;
    }
    return travel + ptu_d48e::wrap_pi(test_support::truth_at(truth, to_ns) - prev);
}

/// The truth lines in [from, to].
std::vector<TruthLine> between(const std::vector<TruthLine>& truth, std::int64_t from_ns, std::int64_t to_ns) {
    std::vector<TruthLine> out;
    for (const auto& t : truth)
        if (t.host_ns >= from_ns && t.host_ns <= to_ns) out.push_back(t);
    return out;
}

std::int64_t now_ns() { return transport::monotonic_now_ns(); }

}  // namespace

TEST_CASE("capture: continuous pan at the configured speed and direction, 360° sweeps of true pan, an unplug "
          "recovered, then idle halts the pan",
          "[daemon][scheduler][e2e]") {
    SchedulerOptions o;
    o.speed_deg_s = kSpeedDegS;
    o.reverse = true;
    Bench b(o);
    b.on([](SweepScheduler& s) { s.start(SchedulerMode::capture); });
    CHECK(b.status().mode == SchedulerMode::capture);  // whatever the PTU's state

    // A whole sweep: the completed event spans 360° of true pan, turning the negative way.
    std::size_t at = 0;
    const auto done = b.rec.wait_sweep(SweepEvent::Kind::completed, 0, 20s, &at);
    REQUIRE(done);
    CHECK(done->travel_rad == Approx(-2.0 * kPi));
    const auto truth = b.truth();
    const double travel = to_deg(true_travel(truth, done->start_host_ns, done->host_ns));
    INFO("true travel over the sweep " << travel << "°; at the start the scheduler had " << to_deg(done->start_pan_rad)
         << "°, the truth " << to_deg(test_support::truth_at(truth, done->start_host_ns)) << "°; at the end the truth "
         << to_deg(test_support::truth_at(truth, done->host_ns)) << "°");
    // The boundary instants come from the pan model at the progress tick (extrapolated a poll
    // ahead: a few hundredths of a degree, 0.04° seen at the start) and the overshoot back-dated
    // at the model's rate; 0.3° is ~4 ms of host-stamp error at 75°/s.
    CHECK(travel == Approx(-360.0).margin(0.3));
    // The unit turns at the commanded velocity (exact in the truth's profile) over the sweep.
    // (A sweep may start in the last few per cent of the ramp: the model's rate is within
    // at_speed_tolerance of the command by then.)
    for (const auto& t : between(truth, done->start_host_ns + 200'000'000, done->host_ns))
        REQUIRE(t.pan_vel_pos_per_s == Approx(-pan_counts_per_s(kSpeedDegS)).margin(1.0));
    CHECK(b.status().sweeps_completed >= 1);
    CHECK(b.live().status().pan_velocity == -pan_counts_per_s(kSpeedDegS));

    // Unplug the PTU for 600 ms: the sweep in progress is interrupted, the driver reconnects, the
    // motion goes on and a new whole sweep completes after the reconnect.
    const auto reconnects = b.live().status().counters.reconnects;
    const std::size_t before_unplug = b.rec.sweep_count();
    REQUIRE(b.control("ptu unplug 600").rfind("ok", 0) == 0);
    const auto cut = b.rec.wait_sweep(SweepEvent::Kind::interrupted, before_unplug, 10s);
    REQUIRE(cut);
    CHECK(cut->reason.rfind("PTU ", 0) == 0);
    REQUIRE(b.live().wait([&](const ptu_d48e::Status& s) { return s.state == State::ready && s.counters.reconnects > reconnects; }, 15s));
    const std::int64_t back_ns = now_ns();
    std::size_t from = before_unplug;
    std::optional<SweepEvent> after;
    for (;;) {
        std::size_t i = 0;
        after = b.rec.wait_sweep(SweepEvent::Kind::completed, from, 15s, &i);
        if (!after || after->start_host_ns >= back_ns - 200'000'000) break;
        from = i + 1;
    }
    REQUIRE(after);
    const auto truth2 = b.truth();
    CHECK(to_deg(true_travel(truth2, after->start_host_ns, after->host_ns)) == Approx(-360.0).margin(0.3));
    CHECK(b.status().ptu_state == State::ready);
    CHECK(b.status().motion_steady);

    // Idle: the sweep in progress is interrupted by the mode change and the pan halted. (The
    // daemon's calibrate mode keeps this capture motion: its calibration controller counts the
    // capture pipeline's sweeps, tests/daemon/test_daemon_inproc.cpp.)
    const std::size_t before_idle = b.rec.sweep_count();
    b.on([](SweepScheduler& s) { s.set_mode(SchedulerMode::idle); });
    CHECK(b.status().mode == SchedulerMode::idle);
    const auto cut_by_idle = b.rec.wait_sweep(SweepEvent::Kind::interrupted, before_idle, 5s);
    REQUIRE(cut_by_idle);
    CHECK(cut_by_idle->reason == "mode idle");
    REQUIRE(b.wait_status([](const SchedulerStatus& s) { return s.mode == SchedulerMode::idle && s.motion_steady; }, 5s));
    std::this_thread::sleep_for(800ms);  // the stop ramp, then still
    const auto truth3 = b.truth();
    REQUIRE(truth3.size() > 40);
    for (std::size_t i = truth3.size() - 40; i < truth3.size(); ++i) CHECK(truth3[i].pan_vel_pos_per_s == 0.0);
    CHECK_FALSE(b.live().status().pan_velocity);
    const auto failures = b.rec.with([](const Recorder& r) { return r.failures; });
    std::string listed;
    for (const auto& f : failures) listed += f + "\n";
    INFO(listed);
    CHECK(failures.empty());
    CHECK(b.status().command_failures == 0);
}

TEST_CASE("step-and-scan: each step is reached and held for its scans, one way round, an unplug mid-sweep is "
          "recovered, idle halts",
          "[daemon][scheduler][e2e]") {
    SchedulerOptions o;
    o.motion = PanMotion::step_and_scan;
    o.speed_deg_s = kSpeedDegS;
    o.step_deg = 120.0;
    o.step_start_deg = 30.0;
    o.scans_per_step = 3;
    Bench b(o);
    b.start_scans();
    b.on([](SweepScheduler& s) { s.start(SchedulerMode::capture); });
    const auto first = b.rec.wait_sweep(SweepEvent::Kind::completed, 0, 25s);
    REQUIRE(first);
    CHECK(first->travel_rad == Approx(2.0 * kPi));
    CHECK(first->start_pan_rad == Approx(deg(30.0)));
    // The truth over the sweep: plateaus (velocity 0) at the steps' positions 30°, 150°, −90°,
    // each at least the three scans long, and between them motion the positive way only.
    const auto truth = between(b.truth(), first->start_host_ns - 100'000'000, first->host_ns);
    REQUIRE(truth.size() > 100);
    struct Plateau {
        std::int64_t counts, from_ns, to_ns;
    };
    std::vector<Plateau> plateaus;
    for (const auto& t : truth) {
        CHECK(t.pan_vel_pos_per_s >= 0.0);
        if (t.pan_vel_pos_per_s != 0.0) continue;
        if (!plateaus.empty() && plateaus.back().counts == t.pan_counts && t.host_ns - plateaus.back().to_ns < 20'000'000)
            plateaus.back().to_ns = t.host_ns;
        else
            plateaus.push_back({t.pan_counts, t.host_ns, t.host_ns});
    }
    std::vector<std::int64_t> held;
    for (const auto& p : plateaus) {
        INFO("plateau at " << p.counts << " for " << (p.to_ns - p.from_ns) / 1e6 << " ms");
        // Three scans stamped after the arrival: at least two scan periods of standing still.
        // The truth's count is the axis' own, unwrapped: one turn is 56000 positions.
        if (p.to_ns - p.from_ns >= 50'000'000) held.push_back(((p.counts + 28000) % 56000 + 56000) % 56000 - 28000);
    }
    const auto c = [](double d) { return static_cast<std::int64_t>(std::lround(d * 3600.0 / kPanArcsec)); };
    CHECK(held == std::vector<std::int64_t>{c(30.0), c(150.0), c(-90.0)});
    CHECK(b.status().steps_done >= 3);

    // Unplug while the next sweep is under way: the move or dwell in progress is lost with the
    // link, the scheduler re-issues the step after the reconnect and the steps go on.
    REQUIRE(b.wait_status([](const SchedulerStatus& s) { return s.steps_done >= 4; }, 10s));
    const auto steps = b.status().steps_done;
    const std::size_t before_unplug = b.rec.sweep_count();
    REQUIRE(b.control("ptu unplug 600").rfind("ok", 0) == 0);
    const auto cut = b.rec.wait_sweep(SweepEvent::Kind::interrupted, before_unplug, 10s);
    REQUIRE(cut);
    CHECK(cut->reason.rfind("PTU ", 0) == 0);
    REQUIRE(b.wait_status([&](const SchedulerStatus& s) { return s.steps_done >= steps + 3; }, 20s));
    const auto whole = b.rec.wait_sweep(SweepEvent::Kind::completed, before_unplug, 20s);
    REQUIRE(whole);
    CHECK(whole->start_host_ns > cut->host_ns);

    // Idle: halted, and no more steps.
    b.on([](SweepScheduler& s) { s.set_mode(SchedulerMode::idle); });
    REQUIRE(b.wait_status([](const SchedulerStatus& s) { return s.mode == SchedulerMode::idle && s.motion_steady; }, 10s));
    const auto idle_steps = b.status().steps_done;
    std::this_thread::sleep_for(1500ms);
    CHECK(b.status().steps_done == idle_steps);
    const auto t3 = b.truth();
    REQUIRE(t3.size() > 40);
    for (std::size_t i = t3.size() - 40; i < t3.size(); ++i) CHECK(t3[i].pan_vel_pos_per_s == 0.0);
}

TEST_CASE("tilt mode commands the tilt to the quantised -alpha (a tilt move interrupts the sweep), software mode "
          "never touches it",
          "[daemon][scheduler][e2e]") {
    SECTION("tilt mode, while the pan turns") {
        SchedulerOptions o;
        o.speed_deg_s = kSpeedDegS;
        o.correction = BiasCorrectionMode::tilt;
        Bench b(o);
        b.on([](SweepScheduler& s) {
            s.start(SchedulerMode::capture);
            s.apply_alpha(deg(3.75));
        });
        REQUIRE(b.wait_status([](const SchedulerStatus& s) { return s.tilt_known && !s.tilt_moving; }, 15s));
        const std::int64_t expected = tilt_command_counts(deg(3.75), kTiltArcsec);
        CHECK(expected == -1167);
        CHECK(b.status().tilt_target_counts == expected);
        CHECK(b.status().commanded_tilt_rad == Approx(-1167 * kTiltArcsec / 3600.0 * kPi / 180.0));
        std::this_thread::sleep_for(200ms);
        const auto truth = b.truth();
        REQUIRE_FALSE(truth.empty());
        CHECK(truth.back().tilt_counts == expected);
        CHECK(truth.back().tilt_vel_pos_per_s == 0.0);

        // A sweep under way when α changes is interrupted ("tilt moving"), and "tilt moving" and
        // "tilt settled" are reported.
        REQUIRE(b.rec.wait_sweep(SweepEvent::Kind::started, 0, 10s));
        const std::size_t before = b.rec.sweep_count();
        b.on([](SweepScheduler& s) { s.apply_alpha(deg(2.0)); });
        const auto cut = b.rec.wait_sweep(SweepEvent::Kind::interrupted, before, 5s);
        REQUIRE(cut);
        CHECK(cut->reason == "tilt moving");
        REQUIRE(b.wait_status([](const SchedulerStatus& s) { return !s.tilt_moving && s.tilt_target_counts == -622; }, 10s));
        const auto tilts = b.rec.with([](const Recorder& r) { return r.tilts; });
        REQUIRE(tilts.size() >= 4);
        CHECK(tilts.back().first == false);
        CHECK(tilts.back().second == Approx(-622 * kTiltArcsec / 3600.0 * kPi / 180.0));
        CHECK(tilts[tilts.size() - 2].first == true);
        // The next sweep is at the new tilt.
        const auto next = b.rec.wait_sweep(SweepEvent::Kind::started, before, 5s);
        REQUIRE(next);
        CHECK(next->tilt_rad == Approx(tilts.back().second));

        // An α within the same position moves nothing.
        const std::size_t tilt_events = tilts.size();
        b.on([](SweepScheduler& s) { s.apply_alpha(deg(2.0) - 0.2 * kTiltArcsec / 3600.0 * kPi / 180.0); });
        std::this_thread::sleep_for(300ms);
        CHECK(b.rec.with([](const Recorder& r) { return r.tilts.size(); }) == tilt_events);
        CHECK(b.status().tilt_target_counts == -622);

        // After a reconnect the tilt is commanded again (the driver does not re-apply positions;
        // a power-cycled unit would have lost it), and reported moving until it is there.
        const auto reconnects = b.live().status().counters.reconnects;
        REQUIRE(b.control("ptu unplug 500").rfind("ok", 0) == 0);
        REQUIRE(b.live().wait([&](const ptu_d48e::Status& s) { return s.state == State::ready && s.counters.reconnects > reconnects; }, 15s));
        REQUIRE(b.wait_status([&](const SchedulerStatus& s) {
            return s.ptu_state == State::ready && !s.tilt_moving && b.rec.with([](const Recorder& r) { return r.tilts.size(); }) >= tilt_events + 2;
        }, 10s));
        const auto again = b.rec.with([](const Recorder& r) { return r.tilts; });
        CHECK(again[tilt_events].first == true);
        CHECK(again.back().first == false);
        CHECK(again.back().second == Approx(-622 * kTiltArcsec / 3600.0 * kPi / 180.0));
        std::this_thread::sleep_for(100ms);
        CHECK(b.truth().back().tilt_counts == -622);
        CHECK(b.rec.with([](const Recorder& r) { return r.failures; }).empty());
    }
    SECTION("software mode") {
        SchedulerOptions o;
        o.speed_deg_s = kSpeedDegS;
        o.correction = BiasCorrectionMode::software;
        Bench b(o);
        b.on([](SweepScheduler& s) {
            s.start(SchedulerMode::capture);
            s.apply_alpha(deg(3.75));
        });
        REQUIRE(b.rec.wait_sweep(SweepEvent::Kind::started, 0, 15s));
        b.on([](SweepScheduler& s) { s.apply_alpha(deg(-1.0)); });
        std::this_thread::sleep_for(500ms);
        const auto truth = b.truth();
        REQUIRE(truth.size() > 100);
        for (const auto& t : truth) REQUIRE(t.tilt_counts == 0);
        const SchedulerStatus s = b.status();
        CHECK(s.tilt_known);  // read from the unit (TP)
        CHECK(s.commanded_tilt_rad == 0.0);
        CHECK_FALSE(s.tilt_target_counts);
        CHECK_FALSE(s.tilt_moving);
        CHECK(s.alpha_rad == deg(-1.0));
        CHECK(b.rec.with([](const Recorder& r) { return r.tilts.size(); }) == 0);
    }
}

TEST_CASE("a command the unit refuses is reported and retried with the mode kept, and new options recover", "[daemon][scheduler][e2e]") {
    SchedulerOptions o;
    o.speed_deg_s = 80.0;  // 12444 positions/s > the unit's PU of 12000
    o.retry_delay = 300ms;
    Bench b(o);
    b.on([](SweepScheduler& s) { s.start(SchedulerMode::capture); });
    REQUIRE(b.wait_status([](const SchedulerStatus& s) { return s.command_failures >= 2; }, 15s));
    const auto failures = b.rec.with([](const Recorder& r) { return r.failures; });
    REQUIRE_FALSE(failures.empty());
    INFO(failures.front());
    CHECK(failures.front().rfind("continuous pan at 80.000°/s: ", 0) == 0);
    CHECK(failures.front().find("cannot exceed 12000") != std::string::npos);
    CHECK(b.status().mode == SchedulerMode::capture);
    CHECK_FALSE(b.status().motion_steady);
    CHECK(b.rec.sweep_count() == 0);

    // A bad reload is refused and the running options stay; a good one recovers at once.
    SchedulerOptions bad = o;
    bad.scans_per_step = 0;
    r2d::Result<> refused;
    b.on([&](SweepScheduler& s) { refused = s.set_options(bad); });
    REQUIRE_FALSE(refused);
    CHECK(refused.error().message == "scans_per_step must be >= 1");
    SchedulerOptions good = o;
    good.speed_deg_s = 60.0;
    b.on([&](SweepScheduler& s) { CHECK(s.set_options(good)); });
    REQUIRE(b.rec.wait_sweep(SweepEvent::Kind::started, 0, 10s));
    CHECK(b.live().status().pan_velocity == pan_counts_per_s(60.0));

    // The same options again (a SIGHUP with the configuration unchanged) leave the sweep alone.
    const std::size_t events = b.rec.sweep_count();
    b.on([&](SweepScheduler& s) { CHECK(s.set_options(good)); });
    CHECK_FALSE(b.rec.wait_sweep(SweepEvent::Kind::interrupted, events, 500ms));
}

TEST_CASE("with no PTU the scheduler stays in the requested mode and waits, without failures", "[daemon][scheduler]") {
    // Nothing listens on port 1: the driver cycles through opening and backoff.
    ptu_d48e::DriverOptions d = test_support::e2e_options();
    Live live([](boost::asio::io_context& io) { return std::make_unique<transport::TcpTransport>(io, "127.0.0.1", "1"); }, d);
    Recorder rec;
    std::unique_ptr<SweepScheduler> sched;
    SteadyClock clock(live.io());
    PtuDriverUnit unit(live.driver());
    SchedulerOptions o;
    o.correction = BiasCorrectionMode::tilt;
    live.on_io([&] {
        sched = std::make_unique<SweepScheduler>(live.io(), clock, unit, o, rec.callbacks());
        sched->start(SchedulerMode::capture);
        sched->apply_alpha(deg(3.75));
    });
    std::this_thread::sleep_for(1s);
    const SchedulerStatus s = sched->status();
    CHECK(s.mode == SchedulerMode::capture);
    CHECK(s.ptu_state != State::ready);
    CHECK_FALSE(s.motion_steady);
    CHECK_FALSE(s.tilt_known);
    CHECK(s.alpha_rad == deg(3.75));
    CHECK(s.command_failures == 0);
    CHECK(rec.sweep_count() == 0);
    CHECK(rec.with([](const Recorder& r) { return r.tilts.size(); }) == 0);
    CHECK(live.status().counters.open_failures >= 1);
    INFO(s.describe());
    CHECK(s.describe().rfind("capture continuous, motion not yet acknowledged", 0) == 0);
    CHECK(s.describe().find(", tilt unknown") != std::string::npos);
    live.on_io([&] { sched.reset(); });
}
