// r2dlidard in-process on a manual clock: scripted devices (a UTM-30LX streaming a scan every
// 25 ms, a PTU-D48E whose pan turns exactly as commanded), a manual job queue, a publisher that
// records what the clients would get, and quick estimators whose answers the test chooses. The
// test advances the clock; every timer fires at its instant and the io queue is run after each,
// so a run is deterministic and takes milliseconds of real time. Nothing sleeps, nothing is
// spawned, no socket is opened.
#pragma once

#include "daemon_test_util.hpp"

#include "r2d/calib/pipeline.hpp"
#include "r2d/common/units.hpp"
#include "r2d/daemon/daemon.hpp"

#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <utility>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace r2d::test {

using namespace std::chrono_literals;
using nlohmann::json;

/// Host time that only the test moves. Timers fire in order of their instants, each with the
/// clock at its instant, and the io queue is run after each.
class ManualClock final : public daemon::Clock {
public:
    explicit ManualClock(boost::asio::io_context& io, std::int64_t start_ns = 1'000'000'000'000) : io_(io), now_(start_ns) {}

    [[nodiscard]] std::int64_t now_ns() const override { return now_; }
    [[nodiscard]] std::unique_ptr<daemon::Timer> make_timer() override {
        auto entry = std::make_shared<Entry>();
        entries_.push_back(entry);
        return std::make_unique<ManualTimer>(*this, entry);
    }

    /// Runs what is ready on the io queue.
    void run_ready() {
        io_.restart();
        io_.poll();
    }

    /// Moves the clock `by` ahead, firing every timer that falls due on the way.
    void advance(std::chrono::nanoseconds by) {
        const std::int64_t target = now_ + by.count();
        for (;;) {
            run_ready();
            std::shared_ptr<Entry> next;
            for (const auto& weak : entries_)
                if (auto e = weak.lock(); e && e->armed && e->due_ns <= target && (!next || e->due_ns < next->due_ns ||
                                                                                   (e->due_ns == next->due_ns && e->seq < next->seq)))
                    next = e;
            if (!next) break;
            now_ = std::max(now_, next->due_ns);
            next->armed = false;
            auto fire = std::move(next->fire);
            fire();
        }
        now_ = target;
        run_ready();
        std::erase_if(entries_, [](const std::weak_ptr<Entry>& w) { return w.expired(); });
    }

private:
    struct Entry {
        bool armed = false;
        std::int64_t due_ns = 0;
        std::uint64_t seq = 0;
        std::function<void()> fire;
    };
    class ManualTimer final : public daemon::Timer {
    public:
        ManualTimer(ManualClock& clock, std::shared_ptr<Entry> entry) : clock_(clock), entry_(std::move(entry)) {}
        void start(std::chrono::nanoseconds after, std::function<void()> fire) override {
            entry_->armed = true;
            entry_->due_ns = clock_.now_ + after.count();
            entry_->seq = ++clock_.seq_;
            entry_->fire = std::move(fire);
        }
        void cancel() override {
            entry_->armed = false;
            entry_->fire = nullptr;
        }

    private:
        ManualClock& clock_;
        std::shared_ptr<Entry> entry_;
    };

    boost::asio::io_context& io_;
    std::int64_t now_;
    std::uint64_t seq_ = 0;
    std::vector<std::weak_ptr<Entry>> entries_;
};

/// A UTM-30LX that opens after 50 ms and then streams a scan every 25 ms (step 360..720 of the
/// UTM-30LX's grid, every range 3 m). The test unplugs it or makes it lose scans.
class FakeLidar final : public daemon::LidarSource {
public:
    FakeLidar(ManualClock& clock, ScanSink on_scan, StateSink on_state)
        : clock_(clock), on_scan_(std::move(on_scan)), on_state_(std::move(on_state)), timer_(clock.make_timer()) {
        calib::PpValues pp;
        pp.amin = 360;
        pp.amax = 720;
        geometry_ = std::make_shared<const calib::ScanGeometry>(calib::ScanGeometry::from_pp(pp).value());
    }

    void start() override { open_after(50ms); }
    void stop() override {
        timer_->cancel();
        set_state(utm30lx::State::absent, "stopped by the host");
    }
    bool retry_now() override { return false; }
    [[nodiscard]] utm30lx::Status status() const override {
        utm30lx::Status s;
        s.state = state_;
        s.identity.model = "UTM-30LX(fake)";
        s.counters.scans_ok = seq_;
        s.connection = connection_;
        return s;
    }

    /// The device goes away (`reason`, e.g. "timeout") and is back after `back_after`.
    void unplug(const std::string& reason, std::chrono::milliseconds back_after) {
        timer_->cancel();
        set_state(utm30lx::State::backoff, reason);
        open_after(back_after);
    }
    /// The next `n` scans are lost on the way (their seq and stamps go by).
    void lose_scans(int n) { lose_ = n; }
    /// What the scans say of their times (utm30lx::Scan::timing_settled); exact times: settled.
    void set_timing_settled(bool settled) { timing_settled_ = settled; }

private:
    void open_after(std::chrono::nanoseconds after) {
        timer_->start(after, [this] {
            ++connection_;
            set_state(utm30lx::State::streaming, "");
            tick();
        });
    }
    void tick() {
        timer_->start(25ms, [this] {
            emit();
            tick();
        });
    }
    void emit() {
        ++stamp_ticks_;
        const std::uint64_t seq = seq_++;
        if (lose_ > 0) {
            --lose_;
            return;
        }
        utm30lx::Scan scan;
        scan.seq = seq;
        scan.connection = connection_;
        scan.command = scip::Command::md;
        scan.sensor_stamp_ms = 1000 + 25 * stamp_ticks_;
        scan.sensor_stamp_raw_ms = static_cast<std::uint32_t>(scan.sensor_stamp_ms & 0xffffff);
        scan.host_receive_ns = clock_.now_ns();
        scan.host_step0_ns = clock_.now_ns() - 25'000'000;
        scan.timing_settled = timing_settled_;
        scan.step_period_ns = geometry_->step_period_s() * 1e9;
        scan.start_step = static_cast<std::uint16_t>(geometry_->first_step());
        scan.end_step = static_cast<std::uint16_t>(geometry_->last_step());
        scan.cluster = 1;
        scan.ranges_mm.assign(static_cast<std::size_t>(geometry_->step_count()), 3000);
        scan.geometry = geometry_;
        on_scan_(scan);
    }
    void set_state(utm30lx::State s, const std::string& reason) {
        state_ = s;
        if (on_state_) on_state_(s, reason);
    }

    ManualClock& clock_;
    ScanSink on_scan_;
    StateSink on_state_;
    std::unique_ptr<daemon::Timer> timer_;
    std::shared_ptr<const calib::ScanGeometry> geometry_;
    utm30lx::State state_ = utm30lx::State::absent;
    std::uint64_t connection_ = 0;
    std::uint64_t seq_ = 0;
    std::uint64_t stamp_ticks_ = 0;
    int lose_ = 0;
    bool timing_settled_ = true;
};

/// A PTU-D48E (⅛ step: 23.142857″ pan, 11.571429″ tilt per position, PU 14000 positions/s =
/// 90°/s) that is ready 50 ms after it opens. Its pan turns exactly as commanded from the instant
/// of the command (or, after set_pan_acceleration, ramps to a new velocity at that acceleration),
/// and its model answers for any instant while it is ready; a tilt move takes 100 ms. The test
/// unplugs it or makes it report a limit.
class FakePtu final : public daemon::PanTiltUnit {
public:
    static constexpr double kPanArcsec = 23.142857;
    static constexpr double kTiltArcsec = 11.571429;

    FakePtu(boost::asio::io_context& io, ManualClock& clock, StateSink on_state, LimitSink on_limit)
        : io_(io), clock_(clock), on_state_(std::move(on_state)), on_limit_(std::move(on_limit)),
          open_timer_(clock.make_timer()), tilt_timer_(clock.make_timer()) {}

    void start() override { open_after(50ms); }
    void stop() override {
        drop_pending(ptu_d48e::CommandErrorKind::stopped);
        open_timer_->cancel();
        set_state(ptu_d48e::State::absent, "stopped by the host");
    }
    bool retry_now() override { return false; }
    [[nodiscard]] ptu_d48e::Status status() const override {
        ptu_d48e::Status s;
        s.state = state_;
        s.connection = connection_;
        s.unit_valid = state_ == ptu_d48e::State::ready;
        s.unit.pan_resolution_arcsec = kPanArcsec;
        s.unit.tilt_resolution_arcsec = kTiltArcsec;
        s.unit.pan_min = -27067;
        s.unit.pan_max = 27067;
        s.unit.tilt_min = -14000;
        s.unit.tilt_max = 9600;
        s.unit.pan_speed_max = 14001;
        s.pan_velocity = velocity_counts_;
        s.counters.commands_ok = commands_;
        return s;
    }
    [[nodiscard]] std::optional<ptu_d48e::PanEstimate> pan_at(std::int64_t host_ns) const override {
        if (state_ != ptu_d48e::State::ready) return std::nullopt;
        ptu_d48e::PanEstimate e;
        e.unwrapped_rad = unwrapped_at(host_ns);
        e.angle_rad = ptu_d48e::wrap_pi(e.unwrapped_rad);
        e.rate_rad_per_s = rate_at(host_ns);
        e.sigma_rad = 1e-4;
        e.degree = 1;
        return e;
    }
    /// Its tilt moves linearly from where it was to the target over the 100 ms of a move.
    [[nodiscard]] std::optional<ptu_d48e::TiltEstimate> tilt_at(std::int64_t host_ns) const override {
        if (state_ != ptu_d48e::State::ready) return std::nullopt;
        const double rad_per_count = units::arcsec_to_rad(kTiltArcsec);
        ptu_d48e::TiltEstimate e;
        e.sigma_rad = 0.29 * rad_per_count;
        e.still = host_ns < tilt_move_start_ns_ || host_ns >= tilt_move_end_ns_;
        double counts = static_cast<double>(host_ns < tilt_move_start_ns_ ? tilt_from_counts_ : tilt_counts_);
        if (!e.still) {
            const double f = static_cast<double>(host_ns - tilt_move_start_ns_) / static_cast<double>(tilt_move_end_ns_ - tilt_move_start_ns_);
            counts = tilt_from_counts_ + f * (tilt_counts_ - tilt_from_counts_);
        }
        e.angle_rad = counts * rad_per_count;
        return e;
    }

    void move_to(ptu::Axis axis, std::int32_t counts, bool, Completion done) override {
        if (axis == ptu::Axis::pan) {
            set_rate(0.0, true);
            angle_ref_rad_ = units::arcsec_to_rad(counts * kPanArcsec);
            return ok(std::move(done));
        }
        tilt_from_counts_ = tilt_counts_;
        tilt_counts_ = counts;
        tilt_move_start_ns_ = clock_.now_ns();
        tilt_move_end_ns_ = tilt_move_start_ns_ + 100'000'000;
        pending_ = std::move(done);
        tilt_timer_->start(100ms, [this] {
            if (auto d = std::exchange(pending_, nullptr)) ok(std::move(d));
        });
    }
    void move_to_deg(ptu::Axis axis, double degrees, bool await, Completion done) override {
        const double arcsec = axis == ptu::Axis::pan ? kPanArcsec : kTiltArcsec;
        move_to(axis, static_cast<std::int32_t>(std::lround(units::deg_to_arcsec(degrees) / arcsec)), await, std::move(done));
    }
    void set_speed(ptu::Axis, std::int32_t, Completion done) override { ok(std::move(done)); }
    void pan_continuous(double deg_per_s, Completion done) override {
        set_rate(units::deg_to_rad(deg_per_s));
        velocity_counts_ = static_cast<std::int32_t>(std::lround(units::deg_to_arcsec(deg_per_s) / kPanArcsec));
        ok(std::move(done));
    }
    void halt(Completion done) override {
        set_rate(0.0);
        velocity_counts_.reset();
        ok(std::move(done));
    }
    /// A reset homes the axis: still at 0 after 200 ms.
    void reset(ptu::ResetTarget target, Completion done) override {
        drop_pending(ptu_d48e::CommandErrorKind::stopped);  // a reset ends a tilt move under way
        ++resets_;
        last_reset_ = target;
        if (target != ptu::ResetTarget::tilt) {
            set_rate(0.0, true);
            velocity_counts_.reset();
            angle_ref_rad_ = 0.0;
        }
        if (target != ptu::ResetTarget::pan) {
            tilt_from_counts_ = tilt_counts_;
            tilt_counts_ = 0;
            tilt_move_start_ns_ = clock_.now_ns();
            tilt_move_end_ns_ = tilt_move_start_ns_ + 200'000'000;
        }
        pending_ = std::move(done);
        tilt_timer_->start(200ms, [this] {
            if (auto d = std::exchange(pending_, nullptr)) ok(std::move(d));
        });
    }
    void raw(const std::string& request, std::chrono::milliseconds, Completion done) override {
        ptu_d48e::CommandResult r;
        r.command = request;
        if (request == "TP") r.value = tilt_counts_;
        reply(std::move(done), std::move(r));
    }

    /// The link goes (`reason`: "EOF", "timeout", ...) and the unit is back after `back_after`.
    void unplug(const std::string& reason, std::chrono::milliseconds back_after) {
        drop_pending(ptu_d48e::CommandErrorKind::disconnected);
        set_state(ptu_d48e::State::backoff, reason);
        open_after(back_after);
    }
    /// A `!P` or `!T`: the axis hit a limit.
    void limit(ptu::Axis axis) { on_limit_(axis); }
    [[nodiscard]] std::int32_t tilt_counts() const noexcept { return tilt_counts_; }
    [[nodiscard]] int resets() const noexcept { return resets_; }
    [[nodiscard]] std::optional<ptu::ResetTarget> last_reset() const noexcept { return last_reset_; }
    /// The commanded pan rate (reached after the ramp, when there is an acceleration).
    [[nodiscard]] double rate_rad_s() const noexcept { return rate_rad_s_; }
    /// From now on the pan ramps to a new velocity at this acceleration (0: at once).
    void set_pan_acceleration(double deg_s2) { accel_rad_s2_ = units::deg_to_rad(deg_s2); }

private:
    double unwrapped_at(std::int64_t t_ns) const {
        // A ramp from rate0_ at the acceleration until the commanded rate, then that rate.
        const double dt = static_cast<double>(t_ns - t_ref_ns_) * 1e-9;
        const double ramp = std::min(dt, ramp_s_);
        const double a = ramp_s_ > 0.0 ? (rate_rad_s_ - rate0_rad_s_) / ramp_s_ : 0.0;
        return angle_ref_rad_ + rate0_rad_s_ * ramp + 0.5 * a * ramp * ramp + rate_rad_s_ * (dt - ramp);
    }
    double rate_at(std::int64_t t_ns) const {
        const double dt = static_cast<double>(t_ns - t_ref_ns_) * 1e-9;
        if (!(ramp_s_ > 0.0) || dt >= ramp_s_) return rate_rad_s_;
        return rate0_rad_s_ + (rate_rad_s_ - rate0_rad_s_) * std::max(dt, 0.0) / ramp_s_;
    }
    /// `at_once`: a position move, a reset or a reconnect stops the pan without a ramp.
    void set_rate(double rate, bool at_once = false) {
        const std::int64_t now = clock_.now_ns();
        const double from = at_once ? rate : rate_at(now);
        angle_ref_rad_ = unwrapped_at(now);
        t_ref_ns_ = now;
        rate0_rad_s_ = from;
        rate_rad_s_ = rate;
        ramp_s_ = accel_rad_s2_ > 0.0 ? std::abs(rate - from) / accel_rad_s2_ : 0.0;
    }
    void open_after(std::chrono::nanoseconds after) {
        open_timer_->start(after, [this] {
            ++connection_;
            set_rate(0.0, true);  // a unit that reconnects is still; the scheduler commands it again
            velocity_counts_.reset();
            set_state(ptu_d48e::State::ready, "");
        });
    }
    void ok(Completion done) { reply(std::move(done), ptu_d48e::CommandResult{}); }
    void reply(Completion done, ptu_d48e::CommandResult r) {
        ++commands_;
        if (done) boost::asio::post(io_, [done = std::move(done), r = std::move(r)] { done(r); });
    }
    void drop_pending(ptu_d48e::CommandErrorKind kind) {
        tilt_timer_->cancel();
        if (auto d = std::exchange(pending_, nullptr)) {
            ptu_d48e::CommandResult r;
            r.error = kind;
            boost::asio::post(io_, [d = std::move(d), r] { d(r); });
        }
    }
    void set_state(ptu_d48e::State s, const std::string& reason) {
        state_ = s;
        if (on_state_) on_state_(s, reason);
    }

    boost::asio::io_context& io_;
    ManualClock& clock_;
    StateSink on_state_;
    LimitSink on_limit_;
    std::unique_ptr<daemon::Timer> open_timer_, tilt_timer_;
    int resets_ = 0;
    std::optional<ptu::ResetTarget> last_reset_;
    ptu_d48e::State state_ = ptu_d48e::State::absent;
    std::uint64_t connection_ = 0;
    std::uint64_t commands_ = 0;
    double angle_ref_rad_ = 0.0;
    std::int64_t t_ref_ns_ = 0;
    double rate_rad_s_ = 0.0;
    double rate0_rad_s_ = 0.0;   ///< the rate at t_ref_ns_, where the ramp starts
    double ramp_s_ = 0.0;
    double accel_rad_s2_ = 0.0;
    std::optional<std::int32_t> velocity_counts_;
    std::int32_t tilt_counts_ = 0;
    std::int32_t tilt_from_counts_ = 0;  ///< where the last tilt move started
    std::int64_t tilt_move_start_ns_ = 0, tilt_move_end_ns_ = 0;
    Completion pending_;
};

/// Makes the fakes; the latest of each is at hand for the test's script.
class FakeDevices final : public daemon::DeviceFactory {
public:
    FakeDevices(boost::asio::io_context& io, ManualClock& clock) : io_(io), clock_(clock) {}
    [[nodiscard]] std::unique_ptr<daemon::LidarSource> lidar(const daemon::LidarSection&, daemon::LidarSource::ScanSink on_scan,
                                                             daemon::LidarSource::StateSink on_state) override {
        auto made = std::make_unique<FakeLidar>(clock_, std::move(on_scan), std::move(on_state));
        lidar_ = made.get();
        ++lidars_made;
        return made;
    }
    [[nodiscard]] std::unique_ptr<daemon::PanTiltUnit> ptu(const daemon::PtuSection&, daemon::PanTiltUnit::StateSink on_state,
                                                           daemon::PanTiltUnit::LimitSink on_limit) override {
        auto made = std::make_unique<FakePtu>(io_, clock_, std::move(on_state), std::move(on_limit));
        ptu_ = made.get();
        ++ptus_made;
        return made;
    }
    FakeLidar& lidar() { return *lidar_; }
    FakePtu& ptu() { return *ptu_; }
    int lidars_made = 0, ptus_made = 0;

private:
    boost::asio::io_context& io_;
    ManualClock& clock_;
    FakeLidar* lidar_ = nullptr;
    FakePtu* ptu_ = nullptr;
};

/// What the clients would get.
class RecordingPublisher final : public daemon::Publisher {
public:
    void publish_cloud(const daemon::CloudFramePtr& frame) override {
        if (frame->kind == daemon::CloudKind::scan) {
            ++scan_frames;
            scans.push_back({frame->first_scan, frame->sweep_id, frame->tilt_rad, frame->tilt_source});
            last_scan_stamp_ns = frame->stamp_ns;
            last_scan_received_ns = frame->received_ns;
        } else {
            ++half_sweeps;
        }
    }
    void publish_status(const json& status) override { statuses.push_back(status); }
    void publish_event(const json& event) override { events.push_back(event); }
    [[nodiscard]] daemon::ControlServerStats stats() const override { return {}; }

    /// The events of `klass` (and `state`, when given) in order.
    [[nodiscard]] std::vector<json> of(const std::string& klass, const std::string& state = "") const {
        std::vector<json> out;
        for (const json& e : events)
            if (e.value("class", "") == klass && (state.empty() || e.value("state", "") == state)) out.push_back(e);
        return out;
    }

    /// What a scan frame said about itself.
    struct ScanFrame {
        std::uint64_t scan, sweep_id;
        double tilt_rad;
        daemon::TiltSource tilt_source;
    };
    std::vector<json> events;
    std::vector<json> statuses;
    std::vector<ScanFrame> scans;
    std::uint64_t scan_frames = 0, half_sweeps = 0;
    /// The last scan frame's stamp (its first ray's time less the latency applied) and receipt.
    std::int64_t last_scan_stamp_ns = 0, last_scan_received_ns = 0;
};


}  // namespace r2d::test
