#include "modes.hpp"

#include "r2d/common/units.hpp"
#include "r2d/daemon/protocol_objects.hpp"

#include <cmath>
#include <cstdio>
#include <utility>

namespace r2d::daemon {

namespace {

/// Fails when `deg` is outside the axis's limits [min, max] counts at `arcsec` per count.
Result<> within_limits(double deg, std::int64_t min_counts, std::int64_t max_counts, double arcsec) {
    const double min_deg = units::arcsec_to_deg(static_cast<double>(min_counts) * arcsec);
    const double max_deg = units::arcsec_to_deg(static_cast<double>(max_counts) * arcsec);
    if (deg >= min_deg && deg <= max_deg) return {};
    char b[96];
    std::snprintf(b, sizeof b, "outside the PTU's limits [%.3f, %.3f]°", min_deg, max_deg);
    return r2d::fail(b);
}

}  // namespace

Modes::Modes(DaemonConfig& config, Rig& rig, CalibrationController& calibration, Clock& clock, Callbacks callbacks)
    : config_(config), rig_(rig), calibration_(calibration), pans_(config, rig, clock), callbacks_(std::move(callbacks)) {}

void Modes::enter(Mode mode, std::string_view why) {
    if (mode_ == Mode::calibrate && calibration_.active())
        (void)calibration_.cancel("mode " + std::string(to_string(mode)) + " (" + std::string(why) + ")");
    switch_to(mode, why);
}

Result<int> Modes::calibrate(int sweeps, Mode then, std::string_view why) {
    auto started = calibration_.start(sweeps, then, why);
    if (!started) return started;
    switch_to(Mode::calibrate, why);
    pans_.begin([this](double speed_deg_s) { return static_cast<bool>(pan_speed_allowed(speed_deg_s)); });
    return started;
}

void Modes::calibration_sweep(std::shared_ptr<const calib::Sweep> sweep, std::uint64_t sweep_id) {
    if (!pans_.collecting()) {
        logger_.info("calibration: sweep " + std::to_string(sweep_id) + " not counted (the pan is changing speed)");
        return;
    }
    if (!sweep->scan_times_settled && pans_.waits_for_settled_times()) {
        logger_.info("calibration: sweep " + std::to_string(sweep_id) +
                     " not counted (the LIDAR's scan times have not settled: δt would be held)");
        return;
    }
    calibration_.on_sweep(std::move(sweep), sweep_id);
    pans_.collected(calibration_.sweeps_done(), calibration_.collecting());
}

void Modes::scheduled_calibration() {
    if (mode_ == Mode::capture) (void)calibrate(0, Mode::capture, "schedule");
}

void Modes::switch_to(Mode mode, std::string_view why) {
    const Mode before = mode_;
    mode_ = mode;
    if (mode != Mode::calibrate) pans_.end();
    rig_.set_motion(mode != Mode::idle);
    // A sweep from before the change must not count for the calibration (nor for the bias).
    if (before != mode || mode == Mode::calibrate) rig_.restart_sweep();
    if (before != mode) logger_.info("mode " + std::string(to_string(mode)) + " (" + std::string(why) + ")");
    callbacks_.status_changed();
}

Reply Modes::mode_request(const ModeRequest& request) {
    // Refused before anything changes: a MODE that names both is done whole or not at all.
    if (request.mode && *request.mode == Mode::calibrate && calibration_.active())
        return refuse("mode", std::string(kCalibrationInProgress));
    if (request.speed_deg_s) {
        if (auto allowed = pan_speed_allowed(*request.speed_deg_s); !allowed) return refuse("speed_deg_s", allowed.error().message);
        // While a calibration's sweeps set the pan speed, the new capture speed waits for its end.
        if (!pans_.active()) {
            if (auto set = rig_.set_speed(*request.speed_deg_s); !set) return refuse("speed_deg_s", set.error().message);
            rig_.restart_sweep();
        }
        config_.scan.speed_deg_s = *request.speed_deg_s;
    }
    if (request.mode) {
        if (*request.mode != Mode::calibrate)
            enter(*request.mode, "request");
        else if (auto started = calibrate(0, mode_, "request"); !started)
            return refuse("mode", started.error().message);
    }
    return protocol::mode_answer(to_string(mode_), config_.scan.speed_deg_s);
}

Reply Modes::calibrate_request(const CalibrateRequest& request) {
    switch (request.action) {
    case client::CalibrateAction::start: {
        auto started = calibrate(request.sweeps.value_or(0), mode_, "request");
        if (!started) return refuse("action", started.error().message);
        return protocol::calibrate_started(*started);
    }
    case client::CalibrateAction::cancel: {
        auto then = calibration_.cancel("request");
        if (!then) return refuse("action", then.error().message);
        enter(*then, "calibration cancelled");
        return protocol::calibrate_cancelled();
    }
    case client::CalibrateAction::query:
        break;
    }
    return protocol::calibrate_query({calibration_.active(), calibration_.solving(), calibration_.sweeps_done(),
                                      calibration_.sweeps_wanted(), calibration_.progress(), calibration_.last()});
}

/// Fails for a continuous pan speed above what the PTU says it can do (its PU), when it has said.
Result<> Modes::pan_speed_allowed(double speed_deg_s) const {
    const PanTiltUnit* ptu = rig_.ptu();
    if (!ptu) return {};
    const ptu_d48e::Status s = ptu->status();
    if (!s.unit_valid || s.unit.pan_speed_max <= 0 || s.unit.pan_resolution_arcsec <= 0.0) return {};
    const double max_deg_s = units::arcsec_to_deg(static_cast<double>(s.unit.pan_speed_max) * s.unit.pan_resolution_arcsec);
    if (speed_deg_s <= max_deg_s) return {};
    char b[96];
    std::snprintf(b, sizeof b, "above the PTU's maximum pan speed %.3f deg/s", max_deg_s);
    return r2d::fail(b);
}

/// A goto the daemon refuses before sending: a speed without the unit's resolution, targets
/// beyond the unit's own limits (docs/protocol.md). What the unit still refuses (its `!`
/// replies, e.g. a speed above its PU) comes back as a DEVICE error event, since the answer to
/// the request has gone by then.
Expected<void, BackendError> Modes::ptu_goto_allowed(const PtuRequest& request) const {
    const ptu_d48e::Status s = rig_.ptu()->status();
    // The speed is sent in positions/s: it needs the unit's resolution (known once ready).
    if (request.speed_deg_s && !(s.unit_valid && s.unit.pan_resolution_arcsec > 0.0))
        return refuse("speed_deg_s", "the PTU's pan resolution is not known yet");
    if (!s.unit_valid) return {};
    const ptu_d48e::UnitInfo& u = s.unit;
    if (request.pan_deg)
        if (auto within = within_limits(*request.pan_deg, u.pan_min, u.pan_max, u.pan_resolution_arcsec); !within)
            return refuse("pan_deg", within.error().message);
    if (request.tilt_deg)
        if (auto within = within_limits(*request.tilt_deg, u.tilt_min, u.tilt_max, u.tilt_resolution_arcsec); !within)
            return refuse("tilt_deg", within.error().message);
    return {};
}

Reply Modes::ptu_request(const PtuRequest& request) {
    PanTiltUnit* ptu = rig_.ptu();
    if (!ptu || ptu->status().state != ptu_d48e::State::ready)
        return refuse("", "the PTU is not ready (" + std::string(ptu ? to_string(ptu->status().state) : "none") + ")");
    if (request.action == client::PtuAction::halt) {
        if (mode_ != Mode::idle) enter(Mode::idle, "PTU halt");
        ptu->halt({});
        return protocol::ptu_halted(to_string(mode_));
    }
    if (mode_ != Mode::idle)
        return refuse("action", std::string("the scheduler moves the PTU in mode ") + std::string(to_string(mode_)) +
                                    ": set MODE idle first");
    if (auto allowed = ptu_goto_allowed(request); !allowed) return tl::unexpected(std::move(allowed.error()));
    const auto report = [this, token = std::weak_ptr<int>(token_)](const ptu_d48e::CommandResult& r) {
        if (token.expired() || r.ok()) return;
        logger_.error("PTU request: " + r.describe());
        callbacks_.publish(protocol::device_error("ptu", r.describe()));
    };
    if (request.speed_deg_s)
        ptu->set_speed(ptu::Axis::pan,
                       static_cast<std::int32_t>(std::lround(units::deg_to_arcsec(*request.speed_deg_s) /
                                                             ptu->status().unit.pan_resolution_arcsec)),
                       report);
    if (request.pan_deg) ptu->move_to_deg(ptu::Axis::pan, *request.pan_deg, false, report);
    if (request.tilt_deg) ptu->move_to_deg(ptu::Axis::tilt, *request.tilt_deg, false, report);
    return protocol::ptu_goto(request.pan_deg, request.tilt_deg);
}

}  // namespace r2d::daemon
