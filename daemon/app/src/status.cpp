// What r2dlidard says about itself: STATUS and DEVICES (built by daemon/protocol from what the
// parts report), the one-line status systemd shows, the status push and the watchdog pings.
#include "daemon_impl.hpp"

#include "r2d/common/units.hpp"
#include "r2d/daemon/protocol_objects.hpp"

#include <chrono>
#include <cstdio>
#include <sstream>

namespace r2d::daemon {

nlohmann::json Daemon::Impl::devices() {
    const LidarSource* lidar = rig_->lidar();
    const PanTiltUnit* ptu = rig_->ptu();
    const std::string ptu_path = config_.ptu.device.to_string();
    return protocol::devices(
        protocol::lidar_device(config_.lidar.device.to_string(), lidar ? std::optional(lidar->status()) : std::nullopt,
                               scan_rate_hz_),
        ptu ? protocol::ptu_device(ptu_path, ptu->status(), ptu->pan_at(env_.clock->now_ns()))
            : protocol::ptu_device(ptu_path, std::nullopt, std::nullopt));
}

nlohmann::json Daemon::Impl::status() {
    protocol::StatusInputs in;
    in.mode = to_string(modes_->mode());
    in.devices = devices();
    if (const SweepScheduler* s = rig_->scheduler()) in.scheduler = s->status().describe();
    if (const CapturePipeline* c = rig_->capture()) {
        in.capture = c->counters();
        in.sweep = c->progress();
    }
    const CalibrationState& state = applied_->state();
    in.calibration = {state.calibrated(), state.pipeline,    state.unix_ns,
                      applied_->version(), state.installation, bias_->online().alpha_sigma_rad(),
                      applied_->path().string(), applied_->source()};
    if (calibration_->active())
        in.run = protocol::CalibrationRunStatus{calibration_->solving(), calibration_->sweeps_done(),
                                                calibration_->sweeps_wanted()};
    if (bias_->last()) in.bias = protocol::BiasStatus{bias_->last_sweep(), *bias_->last()};
    if (config_.online_bias.enabled) in.bias_filter = bias_->online().filter_state();
    in.worker = env_.jobs->stats();
    const ControlServerStats cs = env_.publisher->stats();
    in.clients = cs.clients;
    in.frames_dropped = cs.frames_dropped;
    if (const HotplugMonitor* h = rig_->hotplug()) in.usb_hotplug = h->status().describe();
    return protocol::status(in);
}

void Daemon::Impl::status_soon() {
    // A state change shows in systemctl status at once; the periodic tick does the rest.
    if (phase_ == Phase::running) notifier_.status(status_line());
}

void Daemon::Impl::status_tick() {
    if (phase_ != Phase::running) return;
    const std::int64_t now = env_.clock->now_ns();
    if (const CapturePipeline* c = rig_->capture()) {
        const std::uint64_t scans = c->counters().scans_in;
        if (last_rate_ns_ != 0 && now > last_rate_ns_)
            scan_rate_hz_ = static_cast<double>(scans - last_rate_scans_) * 1e9 / static_cast<double>(now - last_rate_ns_);
        last_rate_scans_ = scans;
        rig_->refresh_unix_offset();
    }
    last_rate_ns_ = now;
    notifier_.status(status_line());
    env_.publisher->publish_status(status());
    status_timer_->start(std::chrono::seconds(1), [this] { status_tick(); });
}

void Daemon::Impl::watchdog_tick() {
    const auto interval = notifier_.watchdog_ping_interval();
    if (!interval || phase_ == Phase::stopped) return;
    notifier_.watchdog();
    watchdog_timer_->start(*interval, [this] { watchdog_tick(); });
}

std::string Daemon::Impl::status_line() const {
    std::ostringstream s;
    const Mode mode = modes_->mode();
    s << to_string(mode);
    if (mode == Mode::calibrate)
        s << (calibration_->solving() ? " (running)"
                                      : " (" + std::to_string(calibration_->sweeps_done()) + "/" +
                                            std::to_string(calibration_->sweeps_wanted()) + " sweeps)");
    s << "; lidar " << (rig_->lidar() ? to_string(rig_->lidar()->status().state) : "none");
    char rate[32];
    std::snprintf(rate, sizeof rate, " %.1f Hz", scan_rate_hz_);
    s << rate;
    s << "; ptu " << (rig_->ptu() ? to_string(rig_->ptu()->status().state) : "none");
    s << "; α " << deg_text(applied_->installation().alpha_rad);
    if (const CapturePipeline* c = rig_->capture())
        s << "; sweeps " << c->counters().sweeps_complete << " complete, " << c->counters().sweeps_incomplete
          << " incomplete";
    s << "; clients " << env_.publisher->stats().clients;
    return s.str();
}

}  // namespace r2d::daemon
