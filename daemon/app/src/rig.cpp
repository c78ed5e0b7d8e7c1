#include "rig.hpp"

#include "options.hpp"

#include "r2d/common/units.hpp"
#include "r2d/daemon/daemon.hpp"
#include "r2d/daemon/protocol_objects.hpp"
#include "r2d/daemon/state_store.hpp"

#include <boost/asio/post.hpp>

#include <cstdint>
#include <cstdio>
#include <utility>

namespace r2d::daemon {

Rig::Rig(boost::asio::io_context& io, Clock& clock, DeviceFactory& devices, JobQueue& jobs, const DaemonConfig& config,
         const AppliedCalibration& applied, Callbacks callbacks)
    : io_(io),
      clock_(clock),
      devices_(devices),
      jobs_(jobs),
      config_(config),
      applied_(applied),
      callbacks_(std::move(callbacks)) {}

Rig::~Rig() = default;

void Rig::start(bool usb_hotplug) {
    make_recorder();
    make_ptu();
    make_lidar();
    capture_.emplace(capture_options(config_), capture_sinks());
    refresh_unix_offset();
    capture_->set_installation(applied_.installation(), applied_.version());
    if (usb_hotplug) make_hotplug();
}

void Rig::stop() {
    if (hotplug_) hotplug_->stop();
    if (scheduler_) scheduler_->stop();
    if (lidar_) lidar_->stop();
    if (ptu_) ptu_->stop();
}

void Rig::reconfigure(bool lidar, bool ptu, bool motion_changed) {
    if (lidar) {
        logger_.info("reload: [lidar] changed, reopening the LIDAR");
        make_lidar();
    }
    if (ptu) {
        logger_.info("reload: [ptu] changed, reopening the PTU");
        make_ptu();
    } else if (scheduler_) {
        const auto set = scheduler_->set_options(scheduler_options(config_, applied_.installation()));
        if (!set) logger_.error("reload: scan settings refused: " + set.error().message);
        // As MODE speed_deg_s does: the sweep in progress must not span the pan's change of
        // speed (the pan model lags while the pan accelerates).
        else if (capture_ && motion_changed) capture_->restart();
    }
}

Result<> Rig::set_speed(double speed_deg_s) {
    if (!scheduler_) return {};
    DaemonConfig next = config_;
    next.scan.speed_deg_s = speed_deg_s;
    return scheduler_->set_options(scheduler_options(next, applied_.installation()));
}

void Rig::set_motion(bool capturing) {
    capturing_motion_ = capturing;
    // Calibrate mode keeps the capture motion: the calibration controller counts the capture
    // pipeline's complete sweeps.
    if (scheduler_) scheduler_->set_mode(capturing ? SchedulerMode::capture : SchedulerMode::idle);
}

void Rig::restart_sweep() {
    if (capture_) capture_->restart();
}

void Rig::apply_installation() {
    if (capture_) capture_->set_installation(applied_.installation(), applied_.version());
    if (scheduler_) scheduler_->apply_alpha(applied_.installation().alpha_rad);
}

void Rig::refresh_unix_offset() {
    if (capture_) capture_->set_unix_offset_ns(unix_now_ns() - clock_.now_ns());
}

std::optional<TiltAxisUnit> Rig::tilt_unit() const {
    if (!ptu_) return std::nullopt;
    const ptu_d48e::Status s = ptu_->status();
    if (!s.unit_valid) return std::nullopt;
    return TiltAxisUnit{s.unit.tilt_resolution_arcsec, s.unit.tilt_min, s.unit.tilt_max};
}

// ---- devices ------------------------------------------------------------------------------------

void Rig::make_lidar() {
    if (lidar_) lidar_->stop();
    if (capture_) capture_->interrupt("LIDAR reopened");
    lidar_.reset();
    lidar_ = devices_.lidar(
        config_.lidar, [this](const utm30lx::Scan& scan) { on_scan(scan); },
        [this](utm30lx::State state, const std::string& reason) { on_lidar_state(state, reason); });
    lidar_->start();
}

void Rig::make_ptu() {
    if (scheduler_) scheduler_->stop();
    scheduler_.reset();
    if (ptu_) ptu_->stop();
    if (capture_) capture_->interrupt("PTU reopened");
    ptu_.reset();
    ptu_ = devices_.ptu(
        config_.ptu, [this](ptu_d48e::State state, const std::string& reason) { on_ptu_state(state, reason); },
        [this](ptu::Axis axis) { on_ptu_limit(axis); });
    make_scheduler();
    ptu_->start();
    pan_at_ = [ptu = ptu_.get()](std::int64_t host_ns) { return ptu->pan_at(host_ns); };
}

void Rig::make_scheduler() {
    SchedulerCallbacks callbacks;
    callbacks.on_sweep = [this](const SweepEvent& e) {
        if (e.kind == SweepEvent::Kind::interrupted) logger_.info("scheduler: sweep interrupted: " + e.reason);
    };
    callbacks.on_tilt = [this](bool moving, double tilt_rad) {
        // The scans taken while the tilt moves have no known tilt: no sweep may contain them.
        if (moving && capture_) capture_->interrupt("tilt moving");
        if (!moving) {
            if (capture_) capture_->restart();
            logger_.info("tilt at " + deg_text(tilt_rad));
        }
    };
    callbacks.on_failure = [this](const std::string& what) {
        throttle_.log(logger_, log::Level::warn, "scheduler", "scheduler: " + what);
        callbacks_.publish(protocol::device_error("ptu", what));
    };
    callbacks.on_recovered = [this](const std::string& what) {
        logger_.info("scheduler: " + what);
        callbacks_.publish(protocol::device_state("ptu", "ready", what));
    };
    scheduler_ = std::make_unique<SweepScheduler>(io_, clock_, *ptu_, scheduler_options(config_, applied_.installation()),
                                                  std::move(callbacks));
    scheduler_->start(SchedulerMode::idle);
    scheduler_->apply_alpha(applied_.installation().alpha_rad);
    set_motion(capturing_motion_);
}

/// USB arrivals skip the drivers' backoff; without USB access (a container, TCP devices) the
/// drivers' own periodic retry finds the devices.
void Rig::make_hotplug() {
    hotplug_ = std::make_unique<HotplugMonitor>(io_, HotplugOptions{}, [this](const HotplugEvent& e) {
        logger_.info("USB " + describe(e));
        if (e.kind != HotplugEvent::Kind::arrived) return;
        if (e.role == UsbRole::lidar && lidar_ && !config_.lidar.device.is_tcp()) lidar_->retry_now();
        if (e.role == UsbRole::serial_adapter && ptu_ && !config_.ptu.device.is_tcp()) ptu_->retry_now();
    });
    logger_.info("USB hotplug " + hotplug_->status().describe());
}

void Rig::make_recorder() {
    recorder_.reset();
    if (config_.record.directory.empty() || !config_.record.sweeps) return;
    RecorderOptions o;
    o.directory = config_.record.directory;
    o.keep_files = config_.record.keep > 0 ? static_cast<std::size_t>(config_.record.keep) : SIZE_MAX;
    o.source = std::string("r2dlidard ") + kRelease;
    recorder_ = std::make_shared<SweepRecorder>(o);
}

// ---- device events ------------------------------------------------------------------------------

void Rig::on_lidar_state(utm30lx::State state, const std::string& reason) {
    if (state != utm30lx::State::streaming && capture_) capture_->interrupt("LIDAR " + std::string(to_string(state)));
    if (state != utm30lx::State::streaming && scheduler_)
        scheduler_->interrupt_sweep("LIDAR " + std::string(to_string(state)));
    logger_.info("LIDAR " + std::string(to_string(state)) + (reason.empty() ? "" : ": " + reason));
    callbacks_.publish(protocol::device_state("lidar", to_string(state), reason));
    callbacks_.status_changed();
}

void Rig::on_ptu_state(ptu_d48e::State state, const std::string& reason) {
    if (state != ptu_d48e::State::ready && capture_) capture_->interrupt("PTU " + std::string(to_string(state)));
    // Forwarded through the queue: the scheduler must not issue commands from inside the
    // driver's own state change.
    boost::asio::post(io_, [this, token = std::weak_ptr<int>(token_), state] {
        if (token.expired() || !scheduler_ || !ptu_) return;
        if (state == ptu_d48e::State::ready) {
            const auto unit = tilt_unit();
            tilt_rad_per_count_ = unit ? units::arcsec_to_rad(unit->resolution_arcsec) : 0.0;
            callbacks_.ptu_ready(unit);
        }
        scheduler_->on_ptu_state(state);
    });
    logger_.info("PTU " + std::string(to_string(state)) + (reason.empty() ? "" : ": " + reason));
    callbacks_.publish(protocol::device_state("ptu", to_string(state), reason));
    callbacks_.status_changed();
}

/// A `!P` / `!T` outside a reset: the unit says the axis hit a limit and its position may be
/// lost until a reset, so the sweep in progress cannot be trusted whole; the scheduler resets the
/// axis and resumes the motion, and the next sweep starts afresh (the pan model re-learns the
/// position from the next polls).
void Rig::on_ptu_limit(ptu::Axis axis) {
    const std::string what = std::string(axis == ptu::Axis::pan ? "pan" : "tilt") + " axis hit a limit";
    if (capture_) capture_->interrupt("PTU " + what);
    logger_.warn("PTU " + what);
    callbacks_.publish(protocol::device_error("ptu", what));
    if (scheduler_) scheduler_->on_limit(axis);
}

void Rig::on_scan(const utm30lx::Scan& scan) {
    if (!callbacks_.capturing() || !capture_) return;
    if (scheduler_) scheduler_->on_scan(scan.ray_host_ns(0));
    capture_->on_scan(scan, pan_at_, scan_tilt(scan));
}

ScanTilt Rig::scan_tilt(const utm30lx::Scan& scan) const {
    if (!scheduler_) return ScanTilt{};
    const SweepScheduler::TiltNow s = scheduler_->tilt_now();
    const CommandedTilt commanded{s.commanded_rad, s.known, s.moving};
    if (!ptu_ || !(tilt_rad_per_count_ > 0.0) || scan.ranges_mm.empty()) return choose_scan_tilt(commanded, std::nullopt, 0.0);
    const std::int64_t middle_ns = scan.ray_host_ns(scan.ranges_mm.size() / 2);
    return choose_scan_tilt(commanded, ptu_->tilt_at(middle_ns), tilt_rad_per_count_);
}

// ---- capture outputs ----------------------------------------------------------------------------

CapturePipeline::Sinks Rig::capture_sinks() {
    CapturePipeline::Sinks s;
    s.on_scan_frame = [this](CloudFramePtr f) { callbacks_.publish_cloud(std::move(f)); };
    s.on_half_sweep = [this](CloudFramePtr f) { callbacks_.publish_cloud(std::move(f)); };
    s.on_sweep = [this](std::shared_ptr<const calib::Sweep> sweep, const SweepInfo& info) {
        on_sweep(std::move(sweep), info);
    };
    s.on_sweep_incomplete = [this](const SweepInfo& info) {
        logger_.info("sweep " + std::to_string(info.id) + " incomplete: " + info.incomplete_reason);
        callbacks_.publish(protocol::sweep_event(info));
    };
    return s;
}

void Rig::on_sweep(std::shared_ptr<const calib::Sweep> sweep, const SweepInfo& info) {
    callbacks_.publish(protocol::sweep_event(info));
    if (recorder_) record(sweep, info);
    callbacks_.sweep(std::move(sweep), info);
}

void Rig::record(const std::shared_ptr<const calib::Sweep>& sweep, const SweepInfo& info) {
    const std::int64_t unix_ns = info.stamp_ns + (unix_now_ns() - clock_.now_ns());
    auto job = [this, recorder = recorder_, sweep, info, unix_ns, token = std::weak_ptr<int>(token_)] {
        RecordResult r = recorder->record(*sweep, info, unix_ns);
        boost::asio::post(io_, [this, token, r = std::move(r), id = info.id] {
            if (token.expired()) return;
            if (r.path)
                logger_.info("sweep " + std::to_string(id) + " recorded: " + r.path->string());
            else
                logger_.error("sweep " + std::to_string(id) + " not recorded: " + r.error);
            for (const std::string& w : r.warnings) logger_.warn("recorder: " + w);
        });
    };
    if (!jobs_.submit("record sweep " + std::to_string(info.id), std::move(job)))
        logger_.warn("sweep " + std::to_string(info.id) + " not recorded: the worker is busy");
}

}  // namespace r2d::daemon
