#include "r2d/daemon/daemon.hpp"

#include "daemon_impl.hpp"
#include "options.hpp"

#include "r2d/calib/bias.hpp"
#include "r2d/calib/pipeline.hpp"
#include "r2d/common/log.hpp"
#include "r2d/common/units.hpp"
#include "r2d/daemon/applied_calibration.hpp"
#include "r2d/daemon/protocol_objects.hpp"
#include "r2d/daemon/state_store.hpp"

#include <boost/asio/post.hpp>

#include <fcntl.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <utility>

namespace r2d::daemon {

namespace {

using nlohmann::json;
using namespace std::chrono_literals;

double sigma_of(const calib::CalibrationResult& r, calib::Param p) {
    for (const calib::ParamEstimate& e : r.params)
        if (e.param == p) return e.sigma;
    return 0.0;
}

/// δt as the result gives it: estimated with its σ, or held at its prior (a gauge under one speed).
std::string latency_text(const calib::CalibrationResult& r) {
    const calib::ParamEstimate& e = r.estimate(calib::Param::latency);
    char b[96];
    if (e.estimated)
        std::snprintf(b, sizeof b, "%.4f ± %.4f ms", e.value * 1000.0, e.sigma * 1000.0);
    else if (r.diagnostic("latency_unsettled_times"))
        std::snprintf(b, sizeof b, "%.4f ms (held: the LIDAR's scan times had not settled)", r.installation.latency_s * 1000.0);
    else
        std::snprintf(b, sizeof b, "%.4f ms (held: not observable)", r.installation.latency_s * 1000.0);
    return b;
}

/// What the control socket is: the listener stays here (a node we bound is unlinked at exit, and
/// only if it is still ours), the server gets a duplicate.
Result<UnixListener> open_control(ControlServer& server, const DaemonConfig& c, std::vector<ListenFd>& activated,
                                  const log::Logger& logger) {
    auto opened = open_unix_listener(activated, "control", c.control.socket, static_cast<mode_t>(c.control.socket_mode));
    if (!opened) return fail("control socket: " + opened.error().message);
    UnixListener listener = std::move(*opened);
    const int fd = ::fcntl(listener.fd(), F_DUPFD_CLOEXEC, 3);
    if (fd < 0) return fail("control socket: dup: " + std::string(std::strerror(errno)));
    if (auto adopted = server.listen_unix_fd(fd); !adopted) return fail("control socket: " + adopted.error().message);
    logger.info("control socket " + listener.path() + (listener.inherited() ? " (from systemd)" : ""));
    if (c.control.tcp) {
        auto bound = server.listen_tcp(c.control.tcp->host, c.control.tcp->port);
        if (!bound) return fail("control TCP listener: " + bound.error().message);
        logger.info("control TCP listener on " + c.control.tcp->host + ":" + std::to_string(*bound));
    }
    return Result<UnixListener>(std::move(listener));
}

template <class T, class Base>
T& adopt_owned(std::unique_ptr<T> made, std::unique_ptr<Base>& owner) {
    T& made_ref = *made;
    owner = std::move(made);
    return made_ref;
}

}  // namespace

Daemon::Impl::Impl(boost::asio::io_context& io, DaemonConfig config, std::string config_path, DaemonEnvironment env)
    : io_(io), config_(std::move(config)), config_path_(std::move(config_path)), env_(std::move(env)) {
    if (!env_.clock) env_.clock = &adopt_owned(std::make_unique<SteadyClock>(io_), own_clock_);
    if (!env_.devices) env_.devices = &adopt_owned(std::make_unique<DriverFactory>(io_), own_devices_);
    if (!env_.jobs) env_.jobs = &adopt_owned(std::make_unique<Worker>(8), own_worker_);
    if (!env_.publisher) env_.publisher = &adopt_owned(std::make_unique<ControlServer>(io_, *this, server_options(config_)), server_);
    if (!env_.solver)
        env_.solver = [](calib::Pipeline p, const calib::Sweep& s, const calib::RigInstallation& initial) {
            return calib::run_pipeline(p, s, initial);
        };
    if (!env_.bias)
        env_.bias = [](const calib::Sweep& s, const calib::BiasOptions& o) { return calib::find_bias_angle(s, o); };
    for (auto* t : {&status_timer_, &watchdog_timer_, &schedule_timer_, &stop_timer_}) *t = env_.clock->make_timer();
}

Result<> Daemon::Impl::start(std::vector<ListenFd>& activated) {
    log::set_level(config_.log.level);
    if (server_) {
        auto listener = open_control(*server_, config_, activated, logger_);
        if (!listener) return fail(listener.error().message);
        listener_ = std::move(*listener);
    }
    applied_.emplace(io_, *env_.jobs, state_options(config_));
    calibration_.emplace(io_, *env_.jobs, env_.solver, calibration_options(config_), calibration_callbacks());
    bias_.emplace(io_, *env_.jobs, *applied_, env_.bias, online_options(config_, applied_->installation()),
                  bias_stage_options(config_), bias_callbacks());
    rig_.emplace(io_, *env_.clock, *env_.devices, *env_.jobs, config_, *applied_, rig_callbacks());
    modes_.emplace(config_, *rig_, *calibration_, *env_.clock,
                   Modes::Callbacks{[this](const json& e) { publish_event(e); }, [this] { status_soon(); }});
    phase_ = Phase::running;
    rig_->start(env_.usb_hotplug);
    const Mode first = initial_mode(config_, applied_->state().calibrated());
    if (first == Mode::calibrate) {
        const bool capture_after = config_.scan.start_mode == StartMode::capture;
        (void)modes_->calibrate(0, capture_after ? Mode::capture : Mode::idle, "start");
    } else {
        modes_->enter(first, "start");
    }
    notifier_.ready();
    status_tick();
    watchdog_tick();
    arm_schedule();
    return {};
}

CalibrationController::Callbacks Daemon::Impl::calibration_callbacks() {
    CalibrationController::Callbacks c;
    c.installation = [this] { return applied_->installation(); };
    c.publish = [this](const json& e) { publish_event(e); };
    c.adopt = [this](const calib::PipelineOutcome& outcome, const json& metrics,
                     const std::vector<std::uint64_t>& sweep_ids) {
        const calib::CalibrationResult& r = outcome.result;
        applied_->adopt(r, metrics, unix_now_ns());
        bias_->reset(applied_->installation().alpha_rad, sigma_of(r, calib::Param::alpha),
                     sweep_ids.empty() ? 0 : sweep_ids.back());
        rig_->apply_installation();
        applied_->save_soon();
        logger_.info("calibration (" + r.pipeline + ") done in " + std::to_string(r.seconds) + " s: α " +
                     deg_text(applied_->installation().alpha_rad) + " ± " +
                     deg_text(sigma_of(r, calib::Param::alpha)) + ", δt " + latency_text(r));
    };
    c.ended = [this](Mode then, CalibrationController::Ending ending) {
        modes_->enter(then, ending == CalibrationController::Ending::done ? "calibration done" : "calibration failed");
    };
    return c;
}

BiasStage::Callbacks Daemon::Impl::bias_callbacks() {
    return {[this] { return phase_ == Phase::running && modes_->mode() != Mode::calibrate; },
            [this](const json& e) { publish_event(e); }, [this] { rig_->apply_installation(); }};
}

Rig::Callbacks Daemon::Impl::rig_callbacks() {
    Rig::Callbacks c;
    c.publish = [this](const json& e) { publish_event(e); };
    c.publish_cloud = [this](CloudFramePtr f) { env_.publisher->publish_cloud(f); };
    c.status_changed = [this] { status_soon(); };
    c.capturing = [this] { return phase_ == Phase::running; };
    c.sweep = [this](std::shared_ptr<const calib::Sweep> sweep, const SweepInfo& info) {
        if (calibration_->collecting()) return modes_->calibration_sweep(std::move(sweep), info.id);
        if (modes_->mode() == Mode::capture && config_.online_bias.enabled)
            bias_->estimate(std::move(sweep), info.id, info.tilts_rad);
    };
    c.ptu_ready = [this](std::optional<TiltAxisUnit> unit) { bias_->set_tilt_unit(unit); };
    return c;
}

void Daemon::Impl::stop(std::function<void()> on_stopped) {
    if (phase_ != Phase::running) return;
    phase_ = Phase::stopping;
    on_stopped_ = std::move(on_stopped);
    notifier_.stopping();
    logger_.info("stopping");
    status_timer_->cancel();
    schedule_timer_->cancel();
    calibration_->drop();
    // The pan must not keep spinning without the daemon: halt it, then close the devices.
    // A PTU that is not there (or does not answer) gets one second.
    PanTiltUnit* ptu = rig_->ptu();
    if (ptu && ptu->status().state == ptu_d48e::State::ready) {
        ptu->halt(guarded([this](const ptu_d48e::CommandResult& r) {
            if (!r.ok()) logger_.warn("halt on stop: " + r.describe());
            finish_stop();
        }));
        stop_timer_->start(1s, [this] { finish_stop(); });
    } else {
        boost::asio::post(io_, guarded([this] { finish_stop(); }));
    }
}

void Daemon::Impl::finish_stop() {
    if (phase_ == Phase::stopped) return;
    phase_ = Phase::stopped;
    stop_timer_->cancel();
    watchdog_timer_->cancel();
    rig_->stop();
    if (server_) server_->stop();
    // The running job (a calibration) finishes; queued sweeps are dropped; then the state.
    env_.jobs->stop();
    if (auto saved = applied_->save_now(); !saved) logger_.error(saved.error().message);
    logger_.info("stopped");
    if (on_stopped_) on_stopped_();
}

void Daemon::Impl::publish_event(const json& event) {
    if (phase_ != Phase::stopped) env_.publisher->publish_event(event);
}

void Daemon::Impl::arm_schedule() {
    schedule_timer_->cancel();
    if (config_.calibration.schedule_h <= 0.0) return;
    const auto period = std::chrono::seconds(static_cast<std::int64_t>(config_.calibration.schedule_h * 3600.0));
    schedule_timer_->start(period, [this] {
        if (phase_ != Phase::running) return;
        modes_->scheduled_calibration();
        arm_schedule();
    });
}

void Daemon::Impl::reload() {
    if (config_path_.empty()) {
        logger_.warn("SIGHUP: no configuration file to reload");
        return;
    }
    notifier_.reloading();
    auto loaded = load_daemon_config(config_path_);
    if (!loaded) {
        logger_.error("reload refused, the running configuration stays: " + loaded.error().message);
        notifier_.ready();
        return;
    }
    DaemonConfig next = std::move(*loaded);
    const std::vector<std::string> changed = changed_keys(config_, next);
    if (changed.empty()) {
        // Nothing to rebuild: the sweep in progress, the online estimate's state and the
        // calibration schedule's countdown all carry on.
        logger_.info("reload: the configuration is unchanged");
        notifier_.ready();
        return;
    }
    const auto section_changed = [&](std::string_view section) {
        return std::any_of(changed.begin(), changed.end(), [&](const std::string& key) {
            return key.compare(0, section.size() + 1, std::string(section) + ".") == 0;
        });
    };
    for (const std::string& key : changed) logger_.info("reload: " + key + " changed");
    config_ = std::move(next);
    log::set_level(config_.log.level);
    if (section_changed("control"))
        logger_.warn("reload: [control] changes take effect at the next start (the socket stays open)");
    rig_->reconfigure(section_changed("lidar"), section_changed("ptu"),
                      section_changed("scan") || section_changed("correction"));
    bias_->set_options(online_options(config_, applied_->installation()), bias_stage_options(config_));
    if (rig_->ptu()) bias_->set_tilt_unit(rig_->tilt_unit());
    calibration_->set_options(calibration_options(config_));
    rig_->make_recorder();
    arm_schedule();
    logger_.info("configuration reloaded from " + config_path_);
    notifier_.ready();
}

json Daemon::Impl::version() { return protocol::version(kRelease); }

Daemon::Daemon(boost::asio::io_context& io, DaemonConfig config, std::string config_path, DaemonEnvironment environment)
    : impl_(std::make_shared<Impl>(io, std::move(config), std::move(config_path), std::move(environment))) {}

Daemon::~Daemon() = default;

Result<> Daemon::start(std::vector<ListenFd>& activated) { return impl_->start(activated); }

void Daemon::stop(std::function<void()> on_stopped) { impl_->stop(std::move(on_stopped)); }

void Daemon::reload() { impl_->reload(); }

ControlBackend& Daemon::backend() { return *impl_; }

}  // namespace r2d::daemon
