#include "r2d/daemon/sweep_scheduler.hpp"

#include "r2d/common/log.hpp"
#include "r2d/common/units.hpp"
#include "r2d/ptu_d48e/pan_model.hpp"

#include <boost/asio/post.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <mutex>

namespace r2d::daemon {

namespace asio = boost::asio;
using ptu_d48e::Axis;
using ptu_d48e::CommandErrorKind;
using ptu_d48e::CommandResult;
using ptu_d48e::State;

namespace {
using units::kPi;
constexpr double kTwoPi = 2.0 * kPi;
constexpr double kArcsecPerRad = 180.0 * 3600.0 / kPi;

constexpr double deg(double d) { return units::deg_to_rad(d); }
constexpr double to_deg(double r) { return units::rad_to_deg(r); }

std::string fixed(double v, int decimals) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
    return buf;
}

/// Wraps degrees to [−180, 180).
double wrap_deg(double d) {
    double w = std::fmod(d + 180.0, 360.0);
    if (w < 0.0) w += 360.0;
    return w - 180.0;
}
}  // namespace

std::string_view to_string(SchedulerMode m) noexcept {
    switch (m) {
        case SchedulerMode::idle: return "idle";
        case SchedulerMode::capture: return "capture";
    }
    return "?";
}

std::string_view to_string(PanMotion m) noexcept {
    switch (m) {
        case PanMotion::continuous: return "continuous";
        case PanMotion::step_and_scan: return "step_and_scan";
    }
    return "?";
}

std::string_view to_string(SweepEvent::Kind k) noexcept {
    switch (k) {
        case SweepEvent::Kind::started: return "started";
        case SweepEvent::Kind::completed: return "completed";
        case SweepEvent::Kind::interrupted: return "interrupted";
    }
    return "?";
}

Result<> validate(const SchedulerOptions& o) {
    if (!(o.speed_deg_s > 0.0) || !std::isfinite(o.speed_deg_s)) return r2d::fail("speed_deg_s must be > 0");
    if (!(o.step_deg > 0.0) || !(o.step_deg <= 180.0)) return r2d::fail("step_deg must be in (0, 180]");
    if (!std::isfinite(o.step_start_deg)) return r2d::fail("step_start_deg must be finite");
    if (o.scans_per_step < 1) return r2d::fail("scans_per_step must be >= 1");
    if (!std::isfinite(o.tilt_zero_rad)) return r2d::fail("tilt_zero must be finite");
    if (o.progress_period.count() <= 0) return r2d::fail("progress_period must be > 0");
    if (!(o.at_speed_tolerance > 0.0) || !(o.at_speed_tolerance < 1.0)) return r2d::fail("at_speed_tolerance must be in (0, 1)");
    if (o.pan_fault_limit.count() <= 0) return r2d::fail("pan_fault_limit must be > 0");
    if (o.pan_settle.count() < 0) return r2d::fail("pan_settle must be >= 0");
    if (o.retry_delay.count() <= 0) return r2d::fail("retry_delay must be > 0");
    return {};
}

std::string SchedulerStatus::describe() const {
    std::string s(to_string(mode));
    if (mode != SchedulerMode::idle) {
        s += " " + std::string(to_string(motion));
        if (sweep_active)
            s += ", sweep at " + fixed(sweep_travel_deg, 1) + "°";
        else
            s += motion_steady ? ", waiting for a steady pan" : ", motion not yet acknowledged";
    }
    s += ", PTU " + std::string(ptu_d48e::to_string(ptu_state));
    s += ", tilt " + (tilt_known ? fixed(to_deg(commanded_tilt_rad), 4) + "°" : std::string("unknown"));
    if (tilt_moving) s += " (moving)";
    s += " (" + std::string(to_string(correction)) + ")";
    if (command_failures > 0) s += ", " + std::to_string(command_failures) + " command failures";
    if (limit_hits > 0)
        s += ", " + std::to_string(limit_hits) + " limit hits (" + std::to_string(limit_recoveries) + " recovered)";
    return s;
}

struct SweepScheduler::Impl : std::enable_shared_from_this<Impl> {
    Impl(asio::io_context& io_, Clock& clock_, PanTiltUnit& ptu_, SchedulerOptions o, SchedulerCallbacks c)
        : io(io_), clock(clock_), ptu(ptu_), opt(std::move(o)), cb(std::move(c)), progress_timer(clock_.make_timer()),
          retry_timer(clock_.make_timer()), tilt_retry_timer(clock_.make_timer()) {}

    asio::io_context& io;
    Clock& clock;
    PanTiltUnit& ptu;
    SchedulerOptions opt;
    SchedulerCallbacks cb;
    log::Logger log{"sched"};
    std::unique_ptr<Timer> progress_timer, retry_timer, tilt_retry_timer;
    bool running = false;

    SchedulerMode mode = SchedulerMode::idle;

    State ptu_state = State::absent;
    bool ready = false;
    std::uint64_t connection = 0;
    /// Motion plan generation: completions of an older plan are ignored.
    std::uint64_t gen = 0;
    bool motion_steady = false;

    // Step-and-scan.
    enum class StepPhase : std::uint8_t { none, moving, dwelling };
    StepPhase step_phase = StepPhase::none;
    std::int64_t step_index = 0;
    std::int64_t arrival_ns = 0;
    int scans_at_step = 0;
    std::uint64_t steps_done = 0;
    std::int64_t sweep_steps = 0;

    // Tilt.
    double alpha_rad = 0.0;
    std::optional<std::int64_t> tilt_target;   ///< tilt mode: the position to keep
    std::optional<std::int64_t> tilt_reached;  ///< counts reached or reported on this unit
    double tilt_rad = 0.0;
    bool tilt_known = false;
    bool tilt_moving = false;
    std::uint64_t tilt_gen = 0;

    // Sweeps.
    bool sweep_active = false;
    std::int64_t sweep_start_ns = 0;
    double sweep_start_pan = 0.0;
    double travel = 0.0;
    double last_angle = 0.0;
    std::int64_t pan_fault_since_ns = 0;  ///< 0: no fault
    std::int64_t at_speed_since_ns = 0;   ///< 0: not (yet) at speed while no sweep runs
    std::uint64_t sweeps_completed = 0, sweeps_interrupted = 0;

    std::uint64_t failures = 0;
    std::string last_failure;
    std::uint64_t limit_hits = 0, limit_recoveries = 0;

    mutable std::mutex mutex;
    SchedulerStatus snap;

    // ---- helpers ---------------------------------------------------------------------------------

    bool moving_mode() const { return mode == SchedulerMode::capture; }
    double direction() const { return opt.reverse ? -1.0 : 1.0; }
    std::int64_t steps_per_sweep() const {
        return std::max<std::int64_t>(1, static_cast<std::int64_t>(std::ceil(360.0 / opt.step_deg - 1e-9)));
    }
    double step_angle_deg(std::int64_t i) const {
        return wrap_deg(opt.step_start_deg + direction() * static_cast<double>(i) * opt.step_deg);
    }

    template <typename F>
    void user(const char* what, F&& f) {
        try {
            f();
        } catch (const std::exception& e) {
            log.error(std::string("callback ") + what + " threw: " + e.what());
        } catch (...) {
            log.error(std::string("callback ") + what + " threw");
        }
    }

    /// User callbacks go through the io queue: one may call back into the scheduler.
    template <typename F>
    void post_user(const char* what, F f) {
        asio::post(io, [w = weak_from_this(), what, f = std::move(f)]() mutable {
            if (auto self = w.lock()) self->user(what, f);
        });
    }

    void publish() {
        SchedulerStatus s;
        s.mode = mode;
        s.motion = opt.motion;
        s.correction = opt.correction;
        s.ptu_state = ptu_state;
        s.motion_steady = motion_steady;
        s.tilt_moving = tilt_moving;
        s.tilt_known = tilt_known;
        s.commanded_tilt_rad = tilt_rad;
        s.tilt_target_counts = opt.correction == BiasCorrectionMode::tilt ? tilt_target : std::nullopt;
        s.alpha_rad = alpha_rad;
        s.sweep_active = sweep_active;
        s.sweep_travel_deg = to_deg(travel);
        s.sweeps_completed = sweeps_completed;
        s.sweeps_interrupted = sweeps_interrupted;
        s.step_index = step_index;
        s.steps_done = steps_done;
        s.command_failures = failures;
        s.limit_hits = limit_hits;
        s.limit_recoveries = limit_recoveries;
        s.last_failure = last_failure;
        std::lock_guard lock(mutex);
        snap = std::move(s);
    }

    void report_failure(const std::string& what) {
        ++failures;
        last_failure = what;
        log.warn(what);
        if (cb.on_failure) post_user("on_failure", [f = cb.on_failure, what] { f(what); });
    }

    // ---- sweeps ---------------------------------------------------------------------------------

    SweepEvent event(SweepEvent::Kind k, std::int64_t host_ns) const {
        SweepEvent e;
        e.kind = k;
        e.start_host_ns = sweep_start_ns;
        e.host_ns = host_ns;
        e.start_pan_rad = sweep_start_pan;
        e.travel_rad = travel;
        e.tilt_rad = tilt_rad;
        return e;
    }
    void emit(SweepEvent e) {
        if (cb.on_sweep) post_user("on_sweep", [f = cb.on_sweep, e = std::move(e)] { f(e); });
    }

    void start_sweep(std::int64_t host_ns, double start_pan_rad) {
        sweep_active = true;
        sweep_start_ns = host_ns;
        sweep_start_pan = start_pan_rad;
        travel = 0.0;
        last_angle = start_pan_rad;
        sweep_steps = 0;
        pan_fault_since_ns = 0;
        emit(event(SweepEvent::Kind::started, host_ns));
    }

    void interrupt(const std::string& reason) {
        if (!sweep_active) return;
        sweep_active = false;
        ++sweeps_interrupted;
        SweepEvent e = event(SweepEvent::Kind::interrupted, clock.now_ns());
        e.reason = reason;
        log.info("sweep interrupted at " + fixed(to_deg(travel), 1) + "°: " + reason);
        emit(std::move(e));
        travel = 0.0;
        at_speed_since_ns = 0;
    }

    /// A whole sweep ended at `host_ns`.
    void complete_sweep(std::int64_t host_ns) {
        sweep_active = false;
        ++sweeps_completed;
        SweepEvent e = event(SweepEvent::Kind::completed, host_ns);
        e.travel_rad = std::copysign(kTwoPi, travel == 0.0 ? direction() : travel);
        emit(std::move(e));
    }

    // ---- commands ---------------------------------------------------------------------------------

    /// A completion for a motion command of plan `g`: failures are reported and, while the PTU
    /// stays ready, the plan is re-issued after retry_delay (a reconnect re-plans by itself).
    PanTiltUnit::Completion motion_done(std::uint64_t g, std::string what, std::function<void(const CommandResult&)> on_ok) {
        return [w = weak_from_this(), g, what = std::move(what), on_ok = std::move(on_ok)](const CommandResult& r) {
            auto self = w.lock();
            if (!self || !self->running) return;
            if (!r.ok()) {
                // A plan that was replaced, or a connection that ended (the reconnect re-plans):
                // nothing to report or retry here.
                if (g != self->gen || r.error == CommandErrorKind::disconnected || r.error == CommandErrorKind::stopped) return;
                self->report_failure(what + ": " + r.describe());
                self->arm_retry(g);
                self->publish();
                return;
            }
            if (g != self->gen) return;
            if (on_ok) on_ok(r);
            self->publish();
        };
    }

    void arm_retry(std::uint64_t g) {
        retry_timer->start(opt.retry_delay, [w = weak_from_this(), g] {
            auto self = w.lock();
            if (!self || !self->running || g != self->gen || !self->ready) return;
            self->log.info("re-issuing the motion after a failure");
            self->plan();
        });
    }

    std::optional<std::int32_t> pan_counts_per_s(double deg_per_s) const {
        const ptu_d48e::Status s = ptu.status();
        if (!s.unit_valid || !(s.unit.pan_resolution_arcsec > 0.0)) return std::nullopt;
        return static_cast<std::int32_t>(std::lround(deg_per_s * 3600.0 / s.unit.pan_resolution_arcsec));
    }

    /// Issues the motion of the current mode from scratch (mode change, reconnect, retry).
    void plan(bool reconnect = false) {
        ++gen;
        retry_timer->cancel();
        motion_steady = false;
        step_phase = StepPhase::none;
        pan_fault_since_ns = 0;
        at_speed_since_ns = 0;
        if (!running || !ready) {
            publish();
            return;
        }
        const std::uint64_t g = gen;
        if (!moving_mode()) {
            ptu.halt(motion_done(g, "halt (idle)", [this](const CommandResult&) { motion_steady = true; }));
            resume_tilt_after_halt();
        } else if (opt.motion == PanMotion::continuous) {
            const double v = direction() * opt.speed_deg_s;
            const auto counts = pan_counts_per_s(v);
            const ptu_d48e::Status s = ptu.status();
            if (reconnect && counts && s.pan_velocity && *s.pan_velocity == *counts) {
                // The driver re-applied the velocity during its handshake.
                motion_steady = true;
            } else {
                ptu.pan_continuous(v, motion_done(g, "continuous pan at " + fixed(v, 3) + "°/s",
                                                  [this](const CommandResult&) { motion_steady = true; }));
            }
        } else {
            const auto counts = pan_counts_per_s(opt.speed_deg_s);
            if (!counts || *counts <= 0) {
                report_failure("step-and-scan: the pan resolution is unknown or the speed rounds to 0 positions/s");
                arm_retry(g);
                publish();
                return;
            }
            // Out of velocity mode (H, CI), the move speed, then the current step.
            ptu.halt(motion_done(g, "halt before step-and-scan", {}));
            resume_tilt_after_halt();
            ptu.set_speed(Axis::pan, *counts, motion_done(g, "step-and-scan pan speed", {}));
            move_step(g);
        }
        publish();
    }

    /// H stops both axes: a tilt move still under way (awaited by polling while the pan spun)
    /// is commanded again behind it.
    void resume_tilt_after_halt() {
        if (tilt_moving && tilt_target && opt.correction == BiasCorrectionMode::tilt) command_tilt(*tilt_target);
    }

    void move_step(std::uint64_t g) {
        step_phase = StepPhase::moving;
        scans_at_step = 0;
        const double target = step_angle_deg(step_index);
        ptu.move_to_deg(Axis::pan, target, true,
                        motion_done(g, "step " + std::to_string(step_index) + " to " + fixed(target, 3) + "°",
                                    [this](const CommandResult&) {
                                        motion_steady = true;
                                        arrived(clock.now_ns());
                                    }));
    }

    /// The pan is at the current step (or the tilt settled while it was): the dwell starts.
    void arrived(std::int64_t now_ns) {
        step_phase = StepPhase::dwelling;
        arrival_ns = now_ns;
        scans_at_step = 0;
        if (!sweep_active && !tilt_moving && moving_mode()) start_sweep(now_ns, deg(step_angle_deg(step_index)));
    }

    void step_complete() {
        ++steps_done;
        if (sweep_active) {
            ++sweep_steps;
            travel = direction() * static_cast<double>(sweep_steps) * deg(opt.step_deg);
            if (sweep_steps >= steps_per_sweep()) complete_sweep(clock.now_ns());
        }
        step_index = (step_index + 1) % steps_per_sweep();
        move_step(gen);
        publish();
    }

    // ---- tilt ----------------------------------------------------------------------------------

    std::optional<TiltCommand> wanted_tilt() const {
        if (opt.correction != BiasCorrectionMode::tilt) return std::nullopt;
        const ptu_d48e::Status s = ptu.status();
        if (!s.unit_valid) return std::nullopt;
        return quantise_tilt(alpha_rad + opt.tilt_zero_rad,
                             TiltAxisUnit{s.unit.tilt_resolution_arcsec, s.unit.tilt_min, s.unit.tilt_max});
    }

    double tilt_counts_to_rad(std::int64_t counts) const {
        const ptu_d48e::Status s = ptu.status();
        return static_cast<double>(counts) * s.unit.tilt_resolution_arcsec / kArcsecPerRad;
    }

    /// Tilt mode: brings the tilt to the position for the current α (when ready and known).
    void keep_tilt(bool force) {
        if (!running || !ready) return;
        const auto want = wanted_tilt();
        if (!want) {
            if (opt.correction == BiasCorrectionMode::tilt) {
                report_failure("tilt: cannot compute a command (tilt resolution or limits unknown or invalid)");
            }
            return;
        }
        if (want->clamped)
            log.warn("tilt: −(α + τ₀) = " + fixed(-to_deg(alpha_rad + opt.tilt_zero_rad), 4) +
                     "° is outside the tilt limits; commanding " + std::to_string(want->counts) + ", residual " +
                     fixed(to_deg(want->residual_rad), 4) + "° left to software");
        if (!force && tilt_target == want->counts && (tilt_moving || tilt_reached == want->counts)) return;
        // The online α follows its filter in steps of its σ, far below a tilt position: the tilt
        // stays while the wanted position is the reached one's neighbour, since software corrects
        // the residual exactly and a tilt move ends the sweep in progress.
        if (!force && !tilt_moving && tilt_reached && !want->clamped && std::llabs(want->counts - *tilt_reached) <= 1) return;
        tilt_target = want->counts;
        command_tilt(want->counts);
    }

    void command_tilt(std::int64_t counts) {
        const std::uint64_t tg = ++tilt_gen;
        tilt_retry_timer->cancel();
        if (!tilt_moving) {
            tilt_moving = true;
            interrupt("tilt moving");
            if (step_phase == StepPhase::dwelling) scans_at_step = 0;
            if (cb.on_tilt) post_user("on_tilt", [f = cb.on_tilt, t = tilt_rad] { f(true, t); });
        }
        log.info("tilt to " + std::to_string(counts) + " positions for α " + fixed(to_deg(alpha_rad), 4) + "°");
        ptu.move_to(Axis::tilt, static_cast<std::int32_t>(counts), true,
                    [w = weak_from_this(), tg, counts](const CommandResult& r) {
                        auto self = w.lock();
                        if (!self || !self->running || tg != self->tilt_gen) return;
                        self->tilt_settled(r, counts);
                    });
        publish();
    }

    void tilt_settled(const CommandResult& r, std::int64_t counts) {
        if (!r.ok()) {
            tilt_moving = false;
            if (r.error == CommandErrorKind::disconnected || r.error == CommandErrorKind::stopped) {
                publish();  // the reconnect commands it again
                return;
            }
            report_failure("tilt to " + std::to_string(counts) + ": " + r.describe());
            // A lost connection re-commands on ready; otherwise try again later.
            if (ready) {
                const std::uint64_t tg = tilt_gen;
                tilt_retry_timer->start(opt.retry_delay, [w = weak_from_this(), tg] {
                    auto self = w.lock();
                    if (!self || !self->running || tg != self->tilt_gen || !self->ready) return;
                    self->keep_tilt(true);
                });
            }
            publish();
            return;
        }
        tilt_moving = false;
        tilt_reached = counts;
        tilt_rad = tilt_counts_to_rad(counts);
        tilt_known = true;
        log.info("tilt at " + std::to_string(counts) + " positions (" + fixed(to_deg(tilt_rad), 4) + "°)");
        if (cb.on_tilt) post_user("on_tilt", [f = cb.on_tilt, t = tilt_rad] { f(false, t); });
        // A dwell spoilt by the tilt move starts again now.
        if (step_phase == StepPhase::dwelling) arrived(clock.now_ns());
        publish();
    }

    /// Software mode: what the unit's tilt is (TP), so that the rays are stamped with it.
    void query_tilt() {
        const std::uint64_t tg = ++tilt_gen;
        ptu.raw("TP", std::chrono::milliseconds(1000), [w = weak_from_this(), tg](const CommandResult& r) {
            auto self = w.lock();
            if (!self || !self->running || tg != self->tilt_gen) return;
            if (!r.ok() || !r.value) {
                if (r.error != CommandErrorKind::disconnected && r.error != CommandErrorKind::stopped)
                    self->report_failure("tilt position query: " + r.describe());
                return;
            }
            self->tilt_reached = *r.value;
            self->tilt_rad = self->tilt_counts_to_rad(*r.value);
            self->tilt_known = true;
            self->publish();
        });
    }

    // ---- limit hits ------------------------------------------------------------------------------

    static std::string axis_name(Axis axis) { return axis == Axis::pan ? "pan" : "tilt"; }
    std::string motion_text() const {
        return std::string(to_string(mode)) + (moving_mode() ? " " + std::string(to_string(opt.motion)) : "");
    }

    /// A `!P` / `!T`: the axis stopped at a limit and its position may be lost. The sweep is cut,
    /// the axis homed (reset), then the mode's motion issued again from scratch; both reported.
    void limit_hit(Axis axis) {
        interrupt(axis_name(axis) + " axis hit a limit");
        if (!ready) return;  // the reconnect re-plans
        ++gen;
        retry_timer->cancel();
        motion_steady = false;
        ++limit_hits;
        report_failure(axis_name(axis) + " axis hit a limit: resetting it, then resuming " + motion_text());
        const std::uint64_t g = gen;
        ptu.reset(axis == Axis::pan ? ptu::ResetTarget::pan : ptu::ResetTarget::tilt,
                  [w = weak_from_this(), g, axis](const CommandResult& r) {
                      auto self = w.lock();
                      if (!self || !self->running || g != self->gen) return;  // re-planned meanwhile
                      self->limit_reset_done(axis, r);
                  });
        publish();
    }

    void limit_reset_done(Axis axis, const CommandResult& r) {
        if (!r.ok()) {
            if (r.error == CommandErrorKind::disconnected || r.error == CommandErrorKind::stopped) return;
            report_failure("limit recovery: reset of the " + axis_name(axis) + " axis: " + r.describe());
            arm_retry(gen);
            publish();
            return;
        }
        if (axis == Axis::tilt) {  // homed: the tilt is where the reset left it, to be commanded or read again
            tilt_reached.reset();
            tilt_known = false;
            tilt_moving = false;
        }
        ++limit_recoveries;
        const std::string what = "limit recovery: the " + axis_name(axis) + " axis is reset, " + motion_text() + " resumed";
        log.info(what);
        if (cb.on_recovered) post_user("on_recovered", [f = cb.on_recovered, what] { f(what); });
        plan();
        if (axis == Axis::tilt) {
            if (opt.correction == BiasCorrectionMode::tilt) keep_tilt(true);
            else query_tilt();
        }
    }

    // ---- progress of a continuous sweep -------------------------------------------------------

    void arm_progress() {
        progress_timer->start(opt.progress_period, [w = weak_from_this()] {
            auto self = w.lock();
            if (!self || !self->running) return;
            self->user("progress", [&] { self->progress(); });
            self->arm_progress();
        });
    }

    void progress() {
        if (!(moving_mode() && opt.motion == PanMotion::continuous && ready && motion_steady && !tilt_moving)) return;
        const std::int64_t now = clock.now_ns();
        const auto est = ptu.pan_at(now);
        const double commanded = direction() * deg(opt.speed_deg_s);
        const bool at_speed = est && std::abs(est->rate_rad_per_s - commanded) <= opt.at_speed_tolerance * std::abs(commanded);
        if (!sweep_active) {
            if (!at_speed) {
                at_speed_since_ns = 0;
            } else if (at_speed_since_ns == 0) {
                at_speed_since_ns = now;
            } else if (now - at_speed_since_ns >= std::chrono::nanoseconds(opt.pan_settle).count()) {
                start_sweep(now, est->angle_rad);
            }
            publish();
            return;
        }
        if (est) {
            travel += ptu_d48e::wrap_pi(est->angle_rad - last_angle);
            last_angle = est->angle_rad;
        }
        if (!at_speed) {
            if (pan_fault_since_ns == 0) pan_fault_since_ns = now;
            if (now - pan_fault_since_ns > std::chrono::nanoseconds(opt.pan_fault_limit).count()) {
                interrupt(est ? "pan at " + fixed(to_deg(est->rate_rad_per_s), 2) + "°/s, commanded " + fixed(to_deg(commanded), 2) + "°/s"
                              : std::string("pan angle unknown"));
                publish();
                return;
            }
        } else {
            pan_fault_since_ns = 0;
        }
        if (std::abs(travel) >= kTwoPi) {
            // The 360° crossing, back-dated by the overshoot at the current rate.
            const double over = std::abs(travel) - kTwoPi;
            const double rate = est ? std::abs(est->rate_rad_per_s) : std::abs(commanded);
            const std::int64_t crossing = now - static_cast<std::int64_t>(over / std::max(rate, 1e-6) * 1e9);
            const double next_start = sweep_start_pan;
            const double rest = travel - std::copysign(kTwoPi, travel);
            complete_sweep(crossing);
            // Contiguous: the next sweep starts at the crossing, where this one started.
            start_sweep(crossing, next_start);
            travel = rest;
        }
        publish();
    }

    // ---- public operations ----------------------------------------------------------------------

    void note_ptu(State s) {
        ptu_state = s;
        const ptu_d48e::Status st = ptu.status();
        const bool now_ready = s == State::ready;
        if (now_ready && (!ready || st.connection != connection)) {
            const bool reconnect = connection != 0;
            ready = true;
            connection = st.connection;
            log.info("PTU ready (connection " + std::to_string(connection) + "): issuing " + std::string(to_string(mode)));
            // The motion first (its H would stop a tilt move queued before it), then the tilt:
            // the driver does not re-apply positions, and a power-cycled unit has lost them.
            tilt_moving = false;
            plan(reconnect);
            if (opt.correction == BiasCorrectionMode::tilt)
                keep_tilt(true);
            else
                query_tilt();
        } else if (!now_ready && ready) {
            ready = false;
            ++gen;  // in-flight commands fail with `disconnected`; the reconnect re-plans
            ++tilt_gen;
            motion_steady = false;
            step_phase = StepPhase::none;
            tilt_moving = false;
            retry_timer->cancel();
            tilt_retry_timer->cancel();
            interrupt("PTU " + std::string(ptu_d48e::to_string(s)));
        }
        publish();
    }

    void change_mode(SchedulerMode m) {
        if (m == mode) return;
        mode = m;
        interrupt("mode " + std::string(to_string(m)));
        plan();
        publish();
    }
};

SweepScheduler::SweepScheduler(asio::io_context& io, Clock& clock, PanTiltUnit& ptu, SchedulerOptions options,
                               SchedulerCallbacks callbacks)
    : impl_(std::make_shared<Impl>(io, clock, ptu, std::move(options), std::move(callbacks))) {
    if (const auto valid = validate(impl_->opt); !valid) {
        impl_->report_failure("invalid scheduler options (defaults used): " + valid.error().message);
        impl_->opt = SchedulerOptions{};
    }
    impl_->publish();
}

SweepScheduler::~SweepScheduler() { stop(); }

void SweepScheduler::start(SchedulerMode mode) {
    auto& d = *impl_;
    if (d.running) return;
    d.running = true;
    d.arm_progress();
    d.mode = mode;
    d.note_ptu(d.ptu.status().state);
    if (!d.ready) d.plan();
}

void SweepScheduler::stop() {
    auto& d = *impl_;
    d.user("stop", [&] {
        d.running = false;
        ++d.gen;
        ++d.tilt_gen;
        d.progress_timer->cancel();
        d.retry_timer->cancel();
        d.tilt_retry_timer->cancel();
        d.interrupt("scheduler stopped");
        d.publish();
    });
}

void SweepScheduler::set_mode(SchedulerMode mode) {
    impl_->user("set_mode", [&] { impl_->change_mode(mode); });
}

Result<> SweepScheduler::set_options(const SchedulerOptions& options) {
    auto& d = *impl_;
    if (auto valid = validate(options); !valid) {
        d.report_failure("scheduler options refused: " + valid.error().message);
        d.publish();
        return valid;
    }
    d.user("set_options", [&] {
        if (options == d.opt) return;  // a reload that changed nothing here must not cut the sweep
        const bool tilt_changed = options.correction != d.opt.correction || options.tilt_zero_rad != d.opt.tilt_zero_rad;
        d.opt = options;
        d.interrupt("options changed");
        d.step_index = 0;
        if (tilt_changed && d.ready) {
            if (d.opt.correction == BiasCorrectionMode::tilt)
                d.keep_tilt(false);
            else
                d.tilt_target.reset();
        }
        d.plan();
    });
    return {};
}

void SweepScheduler::apply_alpha(double alpha_rad) {
    auto& d = *impl_;
    d.user("apply_alpha", [&] {
        if (!std::isfinite(alpha_rad)) {
            d.report_failure("apply_alpha: α is not finite; ignored");
            return;
        }
        d.alpha_rad = alpha_rad;
        if (d.opt.correction == BiasCorrectionMode::tilt) d.keep_tilt(false);
        d.publish();
    });
}

void SweepScheduler::on_scan(std::int64_t first_ray_host_ns) {
    auto& d = *impl_;
    d.user("on_scan", [&] {
        if (!d.running || !d.ready || !d.moving_mode() || d.opt.motion != PanMotion::step_and_scan) return;
        if (d.step_phase != Impl::StepPhase::dwelling || d.tilt_moving || first_ray_host_ns < d.arrival_ns) return;
        // A scan the pipeline cannot place (the pan model restarts after the link was busy with
        // the move's await) does not count toward the dwell.
        if (!d.ptu.pan_at(first_ray_host_ns)) return;
        if (++d.scans_at_step >= d.opt.scans_per_step) d.step_complete();
    });
}

void SweepScheduler::on_ptu_state(ptu_d48e::State state) {
    // Deferred: the daemon forwards this from the driver's StateSink, i.e. from inside the
    // driver's own state change, where issuing commands would re-enter it.
    asio::post(impl_->io, [w = std::weak_ptr<Impl>(impl_), state] {
        auto self = w.lock();
        if (!self || !self->running) return;
        self->user("on_ptu_state", [&] { self->note_ptu(state); });
    });
}

void SweepScheduler::on_limit(ptu::Axis axis) {
    // Deferred like on_ptu_state: the limit sink is called from inside the driver.
    asio::post(impl_->io, [w = std::weak_ptr<Impl>(impl_), axis] {
        auto self = w.lock();
        if (!self || !self->running) return;
        self->user("on_limit", [&] { self->limit_hit(axis); });
    });
}

void SweepScheduler::interrupt_sweep(const std::string& reason) {
    auto& d = *impl_;
    d.user("interrupt_sweep", [&] {
        d.interrupt(reason);
        // Step-and-scan starts its next sweep at the current step's next arrival or dwell.
        if (d.opt.motion == PanMotion::step_and_scan && d.step_phase == Impl::StepPhase::dwelling)
            d.arrived(d.clock.now_ns());
        d.publish();
    });
}

SweepScheduler::TiltNow SweepScheduler::tilt_now() const {
    std::lock_guard lock(impl_->mutex);
    return {impl_->snap.commanded_tilt_rad, impl_->snap.tilt_known, impl_->snap.tilt_moving};
}

SchedulerStatus SweepScheduler::status() const {
    std::lock_guard lock(impl_->mutex);
    return impl_->snap;
}

}  // namespace r2d::daemon
