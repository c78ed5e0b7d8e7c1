#include "r2d/daemon/daemon.hpp"

#include "r2d/calib/bias.hpp"
#include "r2d/calib/json.hpp"
#include "r2d/calib/pipeline.hpp"
#include "r2d/common/log.hpp"
#include "r2d/daemon/capture.hpp"
#include "r2d/daemon/hotplug.hpp"
#include "r2d/daemon/online_bias.hpp"
#include "r2d/daemon/protocol_objects.hpp"
#include "r2d/daemon/state_store.hpp"
#include "r2d/daemon/sweep_scheduler.hpp"
#include "r2d/daemon/worker.hpp"
#include "r2d/ptu_d48e/driver.hpp"
#include "r2d/transport/serial.hpp"
#include "r2d/transport/tcp.hpp"
#include "r2d/utm30lx/driver.hpp"

#include <boost/asio/post.hpp>

#include <fcntl.h>
#include <unistd.h>
#include <boost/asio/steady_timer.hpp>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <numbers>
#include <sstream>
#include <utility>

namespace r2d::daemon {

namespace {

using nlohmann::json;
using namespace std::chrono_literals;

constexpr double kRadToDeg = 180.0 / std::numbers::pi;
constexpr double kDegToRad = std::numbers::pi / 180.0;
constexpr const char* kCalibrationInProgress = "a calibration is already in progress (CALIBRATE cancel stops it)";

std::unique_ptr<transport::Transport> make_transport(boost::asio::io_context& io, const DeviceAddress& address,
                                                     unsigned serial_baud) {
    if (address.is_tcp())
        return std::make_unique<transport::TcpTransport>(io, address.host, std::to_string(address.port));
    transport::SerialOptions o;
    o.baud = serial_baud;
    return std::make_unique<transport::SerialTransport>(io, address.path, o);
}

utm30lx::DriverOptions lidar_options(const LidarSection& s) {
    utm30lx::DriverOptions o;
    o.scan_command = s.scan_command == ScanCommand::me ? scip::Command::me : scip::Command::md;
    o.stamp_at_rear = s.stamp_at_rear;
    o.clock_period = std::chrono::milliseconds(static_cast<std::int64_t>(std::llround(s.clock_period_s * 1000.0)));
    o.stream_timeout = std::chrono::milliseconds(s.stream_timeout_ms);
    o.request_timeout = std::chrono::milliseconds(s.request_timeout_ms);
    o.backoff_initial = std::chrono::milliseconds(s.backoff_initial_ms);
    o.backoff_max = std::chrono::milliseconds(s.backoff_max_ms);
    return o;
}

ptu_d48e::DriverOptions ptu_options(const PtuSection& s) {
    ptu_d48e::DriverOptions o;
    o.link_baud = static_cast<unsigned>(s.baud);
    o.request_paced = s.request_paced_effective();
    o.poll_period = std::chrono::milliseconds(s.poll_period_ms);
    o.query_timeout = std::chrono::milliseconds(s.query_timeout_ms);
    o.backoff_initial = std::chrono::milliseconds(s.backoff_initial_ms);
    o.backoff_max = std::chrono::milliseconds(s.backoff_max_ms);
    return o;
}

BiasCorrectionMode correction_mode(const DaemonConfig& c) {
    return c.correction.tilt_mode == TiltMode::tilt ? BiasCorrectionMode::tilt : BiasCorrectionMode::software;
}

SchedulerOptions scheduler_options(const DaemonConfig& c, const calib::RigInstallation& rig) {
    SchedulerOptions o;
    o.motion = c.scan.pattern == ScanPattern::continuous ? PanMotion::continuous : PanMotion::step_and_scan;
    o.speed_deg_s = c.scan.speed_deg_s;
    o.step_deg = c.scan.step_deg;
    o.scans_per_step = c.scan.scans_per_step;
    o.calibration_sweeps = c.calibration.sweeps;
    o.correction = correction_mode(c);
    o.tilt_zero_rad = rig.tilt_zero_error_rad;
    return o;
}

OnlineBiasOptions online_options(const DaemonConfig& c, const calib::RigInstallation& rig) {
    OnlineBiasOptions o;
    o.deadband_rad = c.online_bias.deadband_deg * kDegToRad;
    o.k_sigma = c.online_bias.k_sigma;
    o.max_step_rad = c.online_bias.max_step_deg * kDegToRad;
    o.max_sigma_rad = c.online_bias.max_sigma_deg * kDegToRad;
    o.tilt_zero_rad = rig.tilt_zero_error_rad;
    o.mode = correction_mode(c);
    return o;
}

CaptureOptions capture_options(const DaemonConfig& c) {
    CaptureOptions o;
    // Step-and-scan rests the pan during each scan: no stall test there.
    if (c.scan.pattern == ScanPattern::step) o.min_pan_rate_rad_per_s = 0.0;
    return o;
}

std::int64_t unix_minus_monotonic_ns() {
    const std::int64_t mono = transport::monotonic_now_ns();
    return unix_now_ns() - mono;
}

/// Joins consecutive sweeps into one (the full calibration of several sweeps): every sweep is
/// re-based to the first one's epoch. The pan is unwrapped continuously by the PTU model, so the
/// joined sweep stays monotonic unless the model restarted between them (then check() says so).
calib::Sweep join_sweeps(const std::vector<std::shared_ptr<const calib::Sweep>>& sweeps) {
    calib::Sweep joined = *sweeps.front();
    for (std::size_t i = 1; i < sweeps.size(); ++i) {
        calib::Sweep next = *sweeps[i];
        const double shift_s = static_cast<double>(next.epoch_ns - joined.epoch_ns) * 1e-9;
        next.time_s += shift_s;
        for (calib::SweepScan& s : next.scans) s.stamp_s += shift_s;
        next.epoch_ns = joined.epoch_ns;
        joined.append(next);
    }
    return joined;
}

double sigma_of(const calib::CalibrationResult& r, calib::Param p) {
    for (const calib::ParamEstimate& e : r.params)
        if (e.param == p) return e.sigma;
    return 0.0;
}

double alpha_sigma_from_state(const CalibrationState& s) {
    for (std::size_t i = 0; i < s.covariance_params.size(); ++i)
        if (s.covariance_params[i] == calib::Param::alpha && s.covariance.rows() > static_cast<Eigen::Index>(i))
            return std::sqrt(std::max(0.0, s.covariance(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(i))));
    return 0.0;
}

}  // namespace

// ---------------------------------------------------------------------------------------------

struct Daemon::Impl final : ControlBackend {
    enum class Mode : std::uint8_t { idle, capture, calibrate };

    static std::string_view mode_name(Mode m) {
        switch (m) {
        case Mode::idle: return "idle";
        case Mode::capture: return "capture";
        case Mode::calibrate: return "calibrate";
        }
        return "?";
    }

    /// A full calibration: sweeps collected in calibrate mode, then the pipeline on the worker.
    struct CalibrationRun {
        bool active = false;     ///< collecting or running
        bool running = false;    ///< the pipeline runs on the worker
        int wanted = 0;
        Mode then = Mode::capture;
        std::int64_t started_unix_ns = 0;
        std::vector<std::shared_ptr<const calib::Sweep>> sweeps;
        std::uint64_t generation = 0;  ///< a cancelled run's late result is recognised by this
    };

    Impl(boost::asio::io_context& io, DaemonConfig config, std::string config_path)
        : io_(io),
          config_(std::move(config)),
          config_path_(std::move(config_path)),
          logger_("r2dlidard"),
          status_timer_(io),
          watchdog_timer_(io),
          schedule_timer_(io),
          stop_timer_(io),
          alive_(std::make_shared<bool>(true)),
          server_(io, *this, server_options(config_)),
          worker_(8) {}

    ~Impl() override {
        worker_.stop();
        *alive_ = false;
    }

    static ControlServerOptions server_options(const DaemonConfig& c) {
        ControlServerOptions o;
        o.max_request_bytes = static_cast<std::size_t>(c.control.max_request_bytes);
        o.max_clients = static_cast<std::size_t>(c.control.max_clients);
        o.max_queued_frames = static_cast<std::size_t>(c.control.client_queue_frames);
        o.max_queued_bytes = static_cast<std::size_t>(c.control.client_queue_bytes);
        return o;
    }

    // ---- start and stop ---------------------------------------------------------------------

    std::optional<std::string> start(std::vector<ListenFd>& activated) {
        log::set_level(config_.log.level);
        auto listener = open_unix_listener(activated, "control", config_.control.socket,
                                           static_cast<mode_t>(config_.control.socket_mode));
        if (auto* error = std::get_if<std::string>(&listener)) return "control socket: " + *error;
        // The server gets a duplicate; the listener stays here, so that a node we bound ourselves is
        // unlinked when the daemon ends (and only if it is still ours: UnixListener checks).
        listener_ = std::get<UnixListener>(std::move(listener));
        const int fd = ::fcntl(listener_.fd(), F_DUPFD_CLOEXEC, 3);
        if (fd < 0) return "control socket: dup: " + std::string(std::strerror(errno));
        if (auto error = server_.listen_unix_fd(fd)) return "control socket: " + *error;
        logger_.info("control socket " + listener_.path() + (listener_.inherited() ? " (from systemd)" : ""));
        if (config_.control.tcp) {
            auto bound = server_.listen_tcp(config_.control.tcp->host, config_.control.tcp->port);
            if (auto* error = std::get_if<std::string>(&bound)) return "control TCP listener: " + *error;
            logger_.info("control TCP listener on " + config_.control.tcp->host + ":" +
                         std::to_string(std::get<std::uint16_t>(bound)));
        }

        load_state();
        make_devices();
        make_hotplug();
        set_mode(initial_mode(), "start");

        notifier_.ready();
        status_tick();
        watchdog_tick();
        arm_schedule();
        return std::nullopt;
    }

    void stop(std::function<void()> on_stopped) {
        if (stopping_) return;
        stopping_ = true;
        on_stopped_ = std::move(on_stopped);
        notifier_.stopping();
        logger_.info("stopping");
        status_timer_.cancel();
        schedule_timer_.cancel();
        calibration_ = CalibrationRun{};
        // The pan must not keep spinning without the daemon: halt it, then close the devices.
        // A PTU that is not there (or does not answer) gets one second.
        if (ptu_ && ptu_->status().state == ptu_d48e::State::ready) {
            ptu_->halt([this, alive = alive_](const ptu_d48e::CommandResult& r) {
                if (!*alive) return;
                if (!r.ok()) logger_.warn("halt on stop: " + r.describe());
                finish_stop();
            });
            stop_timer_.expires_after(1s);
            stop_timer_.async_wait([this, alive = alive_](const boost::system::error_code& ec) {
                if (!ec && *alive) finish_stop();
            });
        } else {
            boost::asio::post(io_, [this, alive = alive_] {
                if (*alive) finish_stop();
            });
        }
    }

    void finish_stop() {
        if (stopped_) return;
        stopped_ = true;
        stop_timer_.cancel();
        watchdog_timer_.cancel();
        if (hotplug_) hotplug_->stop();
        if (scheduler_) scheduler_->stop();
        if (lidar_) lidar_->stop();
        if (ptu_) ptu_->stop();
        server_.stop();
        // The running job (a calibration) finishes; queued sweeps are dropped; then the state.
        worker_.stop();
        if (auto error = store_->save(state_)) logger_.error("saving the state: " + error->message);
        logger_.info("stopped");
        if (on_stopped_) on_stopped_();
    }

    void reload() {
        if (config_path_.empty()) {
            logger_.warn("SIGHUP: no configuration file to reload");
            return;
        }
        notifier_.reloading();
        auto loaded = load_daemon_config(config_path_);
        if (auto* error = std::get_if<config::ConfigError>(&loaded)) {
            logger_.error("reload refused, the running configuration stays: " + error->message);
            notifier_.ready();
            return;
        }
        DaemonConfig next = std::get<DaemonConfig>(std::move(loaded));
        const std::vector<std::string> changed = changed_keys(config_, next);
        const auto section_changed = [&](std::string_view section) {
            return std::any_of(changed.begin(), changed.end(), [&](const std::string& key) {
                return key.compare(0, section.size() + 1, std::string(section) + ".") == 0;
            });
        };
        const bool lidar_changed = section_changed("lidar");
        const bool ptu_changed = section_changed("ptu");
        const bool control_changed = section_changed("control");
        if (changed.empty()) {
            // Nothing to rebuild: the sweep in progress, the online estimate's state and the
            // calibration schedule's countdown all carry on.
            logger_.info("reload: the configuration is unchanged");
            notifier_.ready();
            return;
        }
        for (const std::string& key : changed) logger_.info("reload: " + key + " changed");
        config_ = std::move(next);
        log::set_level(config_.log.level);
        if (control_changed)
            logger_.warn("reload: [control] changes take effect at the next start (the socket stays open)");
        if (lidar_changed) {
            logger_.info("reload: [lidar] changed, reopening the LIDAR");
            make_lidar();
        }
        if (ptu_changed) {
            logger_.info("reload: [ptu] changed, reopening the PTU");
            make_ptu();
        } else if (scheduler_) {
            const std::string error = scheduler_->set_options(scheduler_options(config_, installation_));
            if (!error.empty()) logger_.error("reload: scan settings refused: " + error);
            // As MODE speed_deg_s does: the sweep in progress must not span the pan's change of
            // speed (the pan model lags while the pan accelerates).
            else if (capture_ && (section_changed("scan") || section_changed("correction"))) capture_->restart();
        }
        online_ = OnlineBias(online_options(config_, installation_), online_.alpha_rad(), online_.alpha_sigma_rad());
        if (ptu_) online_.set_tilt_unit(tilt_unit());
        make_recorder();
        arm_schedule();
        logger_.info("configuration reloaded from " + config_path_);
        notifier_.ready();
    }

    // ---- state ------------------------------------------------------------------------------

    void load_state() {
        StateStore::Options o;
        o.directory = resolve_state_directory(config_.state, std::getenv("STATE_DIRECTORY"));
        o.alpha_history_limit = static_cast<std::size_t>(config_.state.alpha_history);
        o.defaults.installation = config_.calibration.initial.to_installation();
        std::error_code ec;
        std::filesystem::create_directories(o.directory, ec);  // systemd's StateDirectory= does it for the service
        if (ec) logger_.warn("state directory " + o.directory.string() + ": " + ec.message());
        store_.emplace(o);
        StateStore::Loaded loaded = store_->load();
        state_ = std::move(loaded.state);
        state_source_ = std::string(to_string(loaded.source));
        installation_ = state_.installation;
        online_ = OnlineBias(online_options(config_, installation_), installation_.alpha_rad,
                             alpha_sigma_from_state(state_));
        logger_.info("state " + store_->path().string() + ": " + state_source_ +
                     (state_.calibrated() ? ", calibrated by " + state_.pipeline + " at " + iso8601_utc(state_.unix_ns)
                                          : ", not calibrated") +
                     ", α " + format_deg(installation_.alpha_rad));
        ++calibration_version_;
    }

    /// Saves a copy of the state on the worker (fsync must not stall the capture path).
    void save_state() {
        if (!store_) return;
        const StateStore* store = &*store_;
        CalibrationState copy = state_;
        if (!worker_.submit("save state", [this, store, copy = std::move(copy), alive = alive_]() {
                auto error = store->save(copy);
                if (error)
                    boost::asio::post(io_, [this, alive, message = error->message] {
                        if (*alive) logger_.error("saving the state: " + message);
                    });
            }))
            logger_.warn("the worker is busy: the state is saved at the next change or at stop");
    }

    // ---- devices ----------------------------------------------------------------------------

    void make_devices() {
        make_recorder();
        make_ptu();
        make_lidar();
        capture_.emplace(capture_options(config_), capture_sinks());
        capture_->set_unix_offset_ns(unix_minus_monotonic_ns());
        capture_->set_installation(installation_, calibration_version_);
    }

    void make_lidar() {
        if (lidar_) lidar_->stop();
        if (capture_) capture_->interrupt("LIDAR reopened");
        lidar_.reset();
        lidar_ = std::make_unique<utm30lx::Utm30lxDriver>(
            io_, make_transport(io_, config_.lidar.device, 115200), lidar_options(config_.lidar),
            [this](const utm30lx::Scan& scan) { on_scan(scan); },
            [this](utm30lx::State state, const std::string& reason) { on_lidar_state(state, reason); });
        lidar_->start();
    }

    void make_ptu() {
        if (scheduler_) scheduler_->stop();
        scheduler_.reset();
        if (ptu_) ptu_->stop();
        if (capture_) capture_->interrupt("PTU reopened");
        ptu_.reset();
        ptu_ = std::make_unique<ptu_d48e::PtuDriver>(
            io_, make_transport(io_, config_.ptu.device, static_cast<unsigned>(config_.ptu.baud)),
            ptu_options(config_.ptu),
            [this](ptu_d48e::State state, const std::string& reason) { on_ptu_state(state, reason); },
            [this](ptu::Axis axis) { on_ptu_limit(axis); });
        SchedulerCallbacks callbacks;
        callbacks.on_sweep = [this](const SweepEvent& e) {
            if (e.kind == SweepEvent::Kind::interrupted)
                logger_.info("scheduler: sweep " + std::to_string(e.index) + " interrupted: " + e.reason);
        };
        callbacks.on_tilt = [this](bool moving, double tilt_rad) {
            // The scans taken while the tilt moves have no known tilt: no sweep may contain them.
            if (moving && capture_) capture_->interrupt("tilt moving");
            if (!moving) {
                if (capture_) capture_->restart();
                logger_.info("tilt at " + format_deg(tilt_rad));
            }
        };
        callbacks.on_failure = [this](const std::string& what) {
            throttle_.log(logger_, log::Level::warn, "scheduler", "scheduler: " + what);
            publish_event(protocol::device_error("ptu", what));
        };
        scheduler_ = std::make_unique<SweepScheduler>(io_, *ptu_, scheduler_options(config_, installation_),
                                                      std::move(callbacks));
        scheduler_->start(SchedulerMode::idle);
        scheduler_->apply_alpha(installation_.alpha_rad);
        apply_scheduler_mode();
        ptu_->start();
        pan_at_ = [ptu = ptu_.get()](std::int64_t host_ns) { return ptu->pan_at(host_ns); };
    }

    /// USB arrivals skip the drivers' backoff; without USB access (a container, TCP devices) the
    /// drivers' own periodic retry finds the devices.
    void make_hotplug() {
        hotplug_ = std::make_unique<HotplugMonitor>(io_, HotplugOptions{}, [this](const HotplugEvent& e) {
            logger_.info("USB " + describe(e));
            if (e.kind != HotplugEvent::Kind::arrived) return;
            if (e.role == UsbRole::lidar && lidar_ && !config_.lidar.device.is_tcp()) lidar_->retry_now();
            if (e.role == UsbRole::serial_adapter && ptu_ && !config_.ptu.device.is_tcp()) ptu_->retry_now();
        });
        logger_.info("USB hotplug " + hotplug_->status().describe());
    }

    void make_recorder() {
        recorder_.reset();
        if (config_.record.directory.empty() || !config_.record.sweeps) return;
        RecorderOptions o;
        o.directory = config_.record.directory;
        o.keep_files = config_.record.keep > 0 ? static_cast<std::size_t>(config_.record.keep) : SIZE_MAX;
        o.source = std::string("r2dlidard ") + kRelease;
        recorder_ = std::make_shared<SweepRecorder>(o);
    }

    std::optional<TiltAxisUnit> tilt_unit() const {
        const ptu_d48e::Status s = ptu_->status();
        if (!s.unit_valid) return std::nullopt;
        return TiltAxisUnit{s.unit.tilt_resolution_arcsec, s.unit.tilt_min, s.unit.tilt_max};
    }

    void on_lidar_state(utm30lx::State state, const std::string& reason) {
        if (state != utm30lx::State::streaming && capture_) capture_->interrupt("LIDAR " + std::string(to_string(state)));
        if (state != utm30lx::State::streaming && scheduler_)
            scheduler_->interrupt_sweep("LIDAR " + std::string(to_string(state)));
        logger_.info("LIDAR " + std::string(to_string(state)) + (reason.empty() ? "" : ": " + reason));
        publish_event(protocol::device_state("lidar", to_string(state), reason));
        status_soon();
    }

    void on_ptu_state(ptu_d48e::State state, const std::string& reason) {
        if (state != ptu_d48e::State::ready && capture_) capture_->interrupt("PTU " + std::string(to_string(state)));
        // Forwarded through the queue: the scheduler must not issue commands from inside the
        // driver's own state change.
        boost::asio::post(io_, [this, alive = alive_, state] {
            if (!*alive || !scheduler_ || !ptu_) return;
            if (state == ptu_d48e::State::ready) online_.set_tilt_unit(tilt_unit());
            scheduler_->on_ptu_state(state);
        });
        logger_.info("PTU " + std::string(to_string(state)) + (reason.empty() ? "" : ": " + reason));
        publish_event(protocol::device_state("ptu", to_string(state), reason));
        status_soon();
    }

    /// A `!P` / `!T` outside a reset: the unit says the axis hit a limit and its position may be
    /// lost until a reset, so the sweep in progress cannot be trusted whole; the next one starts
    /// afresh (the pan model re-learns the position from the next polls).
    void on_ptu_limit(ptu::Axis axis) {
        const std::string what = std::string(axis == ptu::Axis::pan ? "pan" : "tilt") + " axis hit a limit";
        if (capture_) capture_->interrupt("PTU " + what);
        logger_.warn("PTU " + what);
        publish_event(protocol::device_error("ptu", what));
    }

    void on_scan(const utm30lx::Scan& scan) {
        if (stopping_ || !capture_) return;
        if (scheduler_) scheduler_->on_scan(scan.ray_host_ns(0));
        const double tilt_rad = scheduler_ ? scheduler_->commanded_tilt_rad() : 0.0;
        capture_->on_scan(scan, pan_at_, tilt_rad);
    }

    // ---- capture outputs --------------------------------------------------------------------

    CapturePipeline::Sinks capture_sinks() {
        CapturePipeline::Sinks s;
        s.on_scan_frame = [this](CloudFramePtr f) { server_.publish_cloud(f); };
        s.on_half_sweep = [this](CloudFramePtr f) { server_.publish_cloud(f); };
        s.on_sweep = [this](std::shared_ptr<const calib::Sweep> sweep, const SweepInfo& info) {
            on_sweep(std::move(sweep), info);
        };
        s.on_sweep_incomplete = [this](const SweepInfo& info) {
            logger_.info("sweep " + std::to_string(info.id) + " incomplete: " + info.incomplete_reason);
            publish_event(protocol::sweep_event(info));
        };
        return s;
    }

    void on_sweep(std::shared_ptr<const calib::Sweep> sweep, const SweepInfo& info) {
        publish_event(protocol::sweep_event(info));
        if (recorder_) record(sweep, info);
        if (mode_ == Mode::calibrate && calibration_.active && !calibration_.running) {
            collect_calibration_sweep(std::move(sweep), info);
            return;
        }
        if (mode_ == Mode::capture && config_.online_bias.enabled) estimate_bias(std::move(sweep), info);
    }

    void record(const std::shared_ptr<const calib::Sweep>& sweep, const SweepInfo& info) {
        const std::int64_t unix_ns = info.stamp_ns + unix_minus_monotonic_ns();
        if (!worker_.submit("record sweep " + std::to_string(info.id),
                            [this, recorder = recorder_, sweep, info, unix_ns, alive = alive_] {
                                RecordResult r = recorder->record(*sweep, info, unix_ns);
                                boost::asio::post(io_, [this, alive, r = std::move(r), id = info.id] {
                                    if (!*alive) return;
                                    if (r.path) logger_.info("sweep " + std::to_string(id) + " recorded: " + r.path->string());
                                    else logger_.error("sweep " + std::to_string(id) + " not recorded: " + r.error);
                                    for (const std::string& w : r.warnings) logger_.warn("recorder: " + w);
                                });
                            }))
            logger_.warn("sweep " + std::to_string(info.id) + " not recorded: the worker is busy");
    }

    // ---- online bias ------------------------------------------------------------------------

    void estimate_bias(std::shared_ptr<const calib::Sweep> sweep, const SweepInfo& info) {
        if (info.tilts_rad.size() != 1) return;  // a complete sweep has one tilt; be safe
        calib::BiasOptions options;
        options.min_pairs = config_.online_bias.min_pairs;
        // The pair residual carries −2·δρ·sinθ·sinα: δρ is either known from the last full
        // calibration (which estimated it, σ ≈ 0.1 mm) or fitted from the pairs' sums here.
        options.range_offset_m = installation_.range_offset_m;
        options.fit_range_offset = !range_offset_calibrated();
        const double tilt_rad = info.tilts_rad.front();
        if (!worker_.submit("bias " + std::to_string(info.id),
                            [this, sweep = std::move(sweep), options, tilt_rad, id = info.id, alive = alive_] {
                                calib::BiasResult result = calib::find_bias_angle(*sweep, options);
                                boost::asio::post(io_, [this, alive, result = std::move(result), tilt_rad, id] {
                                    if (*alive) on_bias(result, tilt_rad, id);
                                });
                            })) {
            logger_.warn("sweep " + std::to_string(info.id) + ": no bias estimate, the worker is busy");
        }
    }

    void on_bias(const calib::BiasResult& result, double tilt_rad, std::uint64_t sweep_id) {
        if (stopping_ || mode_ == Mode::calibrate) return;  // a calibration supersedes it
        const BiasDecision d = online_.update(result, tilt_rad);
        last_bias_ = d;
        last_bias_sweep_ = sweep_id;
        AlphaRecord record;
        record.unix_ns = unix_now_ns();
        record.alpha_rad = d.verdict == BiasVerdict::rejected && d.alpha_measured_rad == 0.0 ? std::nan("")
                                                                                            : d.alpha_measured_rad;
        record.sigma_rad = std::isnan(record.alpha_rad) ? std::nan("") : d.alpha_measured_sigma_rad;
        record.accepted = d.accepted();
        record.reason = d.reason.empty() ? std::string(to_string(d.verdict)) : d.reason;
        store_->append_alpha(state_, record);
        logger_.info("sweep " + std::to_string(sweep_id) + " bias: " + d.describe());
        publish_event(protocol::bias_event(sweep_id, d, tilt_rad, result.alpha_front_minus_followed_rad));
        if (d.changed()) {
            installation_.alpha_rad = d.alpha_rad;
            state_.installation.alpha_rad = d.alpha_rad;
            apply_installation();
        }
        save_state();
    }

    /// Whether the applied δρ comes from a calibration that estimated it.
    bool range_offset_calibrated() const {
        return std::find(state_.covariance_params.begin(), state_.covariance_params.end(), calib::Param::drho) !=
               state_.covariance_params.end();
    }

    void apply_installation() {
        ++calibration_version_;
        if (capture_) capture_->set_installation(installation_, calibration_version_);
        if (scheduler_) scheduler_->apply_alpha(installation_.alpha_rad);
    }

    // ---- full calibration -------------------------------------------------------------------

    Mode initial_mode() const {
        const StartMode m = config_.scan.start_mode;
        if (m == StartMode::calibrate) return Mode::calibrate;
        const RunAtStart r = config_.calibration.run_at_start;
        if (r == RunAtStart::always || (r == RunAtStart::if_uncalibrated && !state_.calibrated()))
            return Mode::calibrate;
        return m == StartMode::idle ? Mode::idle : Mode::capture;
    }

    /// start_mode "calibrate" is one calibration, then idle (docs/config.md).
    Mode after_start_calibration() const {
        return config_.scan.start_mode == StartMode::capture ? Mode::capture : Mode::idle;
    }

    /// Enters a mode. Calibrate starts a calibration of `sweeps` (0: the configured count).
    std::optional<std::string> set_mode(Mode m, const std::string& why, int sweeps = 0) {
        if (m == Mode::calibrate) {
            // A run in progress is never restarted behind its requester's back (docs/protocol.md).
            if (calibration_.active) return std::string(kCalibrationInProgress);
            const Mode then = why == "start" ? after_start_calibration() : mode_;
            calibration_ = CalibrationRun{};
            calibration_.active = true;
            calibration_.wanted = sweeps > 0 ? sweeps : config_.calibration.sweeps;
            calibration_.then = then == Mode::calibrate ? Mode::capture : then;
            calibration_.started_unix_ns = unix_now_ns();
            calibration_.generation = ++calibration_generation_;
            logger_.info("calibration: collecting " + std::to_string(calibration_.wanted) + " sweep(s) (" + why + ")");
            publish_calibration("sweep");
        } else if (mode_ == Mode::calibrate && calibration_.active) {
            cancel_calibration("mode " + std::string(mode_name(m)) + " (" + why + ")");
        }
        const Mode before = mode_;
        mode_ = m;
        apply_scheduler_mode();
        // A sweep from before the change must not count for the calibration (nor for the bias).
        if (capture_ && (before != m || m == Mode::calibrate)) capture_->restart();
        if (before != m) logger_.info("mode " + std::string(mode_name(m)) + " (" + why + ")");
        status_soon();
        return std::nullopt;
    }

    void apply_scheduler_mode() {
        if (!scheduler_) return;
        // The daemon counts calibration sweeps from the capture pipeline's complete sweeps, so
        // the scheduler simply keeps the capture motion going while the daemon calibrates.
        scheduler_->set_mode(mode_ == Mode::idle ? SchedulerMode::idle : SchedulerMode::capture);
    }

    void collect_calibration_sweep(std::shared_ptr<const calib::Sweep> sweep, const SweepInfo& info) {
        calibration_.sweeps.push_back(std::move(sweep));
        logger_.info("calibration: sweep " + std::to_string(info.id) + " collected (" +
                     std::to_string(calibration_.sweeps.size()) + "/" + std::to_string(calibration_.wanted) + ")");
        publish_calibration("sweep");
        if (static_cast<int>(calibration_.sweeps.size()) < calibration_.wanted) return;
        run_calibration();
    }

    void run_calibration() {
        calibration_.running = true;
        publish_calibration("solving");
        const calib::Pipeline pipeline = config_.calibration.pipeline == CalibrationPipeline::joint
                                             ? calib::Pipeline::joint
                                             : calib::Pipeline::paper;
        auto sweeps = std::move(calibration_.sweeps);
        calibration_.sweeps.clear();
        const calib::RigInstallation initial = installation_;
        const std::uint64_t generation = calibration_.generation;
        if (!worker_.submit("calibration", [this, pipeline, sweeps = std::move(sweeps), initial, generation,
                                            alive = alive_] {
                auto outcome = std::make_shared<calib::PipelineOutcome>();
                calib::Sweep joined = join_sweeps(sweeps);
                *outcome = calib::run_pipeline(pipeline, joined, initial);
                boost::asio::post(io_, [this, alive, outcome, generation] {
                    if (*alive) finish_calibration(*outcome, generation);
                });
            })) {
            calibration_.running = false;
            finish_calibration_failed("the worker is busy");
        }
    }

    void finish_calibration(const calib::PipelineOutcome& outcome, std::uint64_t generation) {
        if (generation != calibration_.generation || !calibration_.active) {
            logger_.info("calibration: the result of a cancelled run is discarded");
            return;
        }
        const calib::CalibrationResult& r = outcome.result;
        json quality = r.ok ? calib::metrics_json(outcome.metrics) : json::object();
        last_calibration_ = protocol::calibration_record(r, quality);
        if (!r.ok) {
            finish_calibration_failed(r.failure);
            return;
        }
        // Only what the pipeline estimated changes; the tilt axis, lever arm and the rest stay.
        installation_ = r.installation;
        record_calibration(state_, r, unix_now_ns(), quality);
        state_.installation = installation_;
        online_.reset(installation_.alpha_rad, sigma_of(r, calib::Param::alpha));
        apply_installation();
        save_state();
        logger_.info("calibration (" + r.pipeline + ") done in " + std::to_string(r.seconds) + " s: α " +
                     format_deg(installation_.alpha_rad) + " ± " + format_deg(sigma_of(r, calib::Param::alpha)));
        publish_event(protocol::calibrate_result(r, quality));
        const Mode then = calibration_.then;
        calibration_ = CalibrationRun{};
        set_mode(then, "calibration done");
    }

    void finish_calibration_failed(const std::string& why) {
        logger_.error("calibration failed: " + why);
        publish_event(protocol::calibrate_failed(why));
        const Mode then = calibration_.then;
        calibration_ = CalibrationRun{};
        set_mode(then, "calibration failed");
    }

    void cancel_calibration(const std::string& why) {
        logger_.info("calibration cancelled: " + why);
        publish_event(protocol::calibrate_cancelled_event(why));
        calibration_ = CalibrationRun{};
        ++calibration_generation_;
    }

    /// Collecting sweep k of n is progress k/(n+1); solving is the last share.
    double calibration_progress() const {
        if (!calibration_.active || calibration_.wanted <= 0) return 0.0;
        const double share = 1.0 / (calibration_.wanted + 1);
        return calibration_.running ? calibration_.wanted * share
                                    : static_cast<double>(calibration_.sweeps.size()) * share;
    }

    void publish_calibration(const char* stage) {
        publish_event(protocol::calibrate_progress(stage, calibration_.sweeps.size(), calibration_.wanted,
                                                   calibration_progress(), to_string(config_.calibration.pipeline)));
    }

    void arm_schedule() {
        schedule_timer_.cancel();
        if (config_.calibration.schedule_h <= 0.0) return;
        schedule_timer_.expires_after(std::chrono::seconds(static_cast<std::int64_t>(config_.calibration.schedule_h * 3600.0)));
        schedule_timer_.async_wait([this, alive = alive_](const boost::system::error_code& ec) {
            if (ec || !*alive || stopping_) return;
            if (mode_ == Mode::capture) set_mode(Mode::calibrate, "schedule");
            arm_schedule();
        });
    }

    // ---- status, watchdog -------------------------------------------------------------------

    void status_soon() {
        // A state change shows in systemctl status at once; the periodic tick does the rest.
        if (!stopping_) notifier_.status(status_line());
    }

    void status_tick() {
        if (stopping_) return;
        const std::int64_t now = transport::monotonic_now_ns();
        if (capture_) {
            const std::uint64_t scans = capture_->counters().scans_in;
            if (last_rate_ns_ != 0 && now > last_rate_ns_)
                scan_rate_hz_ = static_cast<double>(scans - last_rate_scans_) * 1e9 / static_cast<double>(now - last_rate_ns_);
            last_rate_scans_ = scans;
            capture_->set_unix_offset_ns(unix_minus_monotonic_ns());
        }
        last_rate_ns_ = now;
        notifier_.status(status_line());
        server_.publish_status(status());
        status_timer_.expires_after(1s);
        status_timer_.async_wait([this, alive = alive_](const boost::system::error_code& ec) {
            if (!ec && *alive) status_tick();
        });
    }

    void watchdog_tick() {
        const auto interval = notifier_.watchdog_ping_interval();
        if (!interval || stopped_) return;
        notifier_.watchdog();
        watchdog_timer_.expires_after(*interval);
        watchdog_timer_.async_wait([this, alive = alive_](const boost::system::error_code& ec) {
            if (!ec && *alive) watchdog_tick();
        });
    }

    std::string status_line() const {
        std::ostringstream s;
        s << mode_name(mode_);
        if (mode_ == Mode::calibrate)
            s << (calibration_.running ? " (running)" : " (" + std::to_string(calibration_.sweeps.size()) + "/" +
                                                           std::to_string(calibration_.wanted) + " sweeps)");
        s << "; lidar " << (lidar_ ? to_string(lidar_->status().state) : "none");
        char rate[32];
        std::snprintf(rate, sizeof rate, " %.1f Hz", scan_rate_hz_);
        s << rate;
        s << "; ptu " << (ptu_ ? to_string(ptu_->status().state) : "none");
        s << "; α " << format_deg(installation_.alpha_rad);
        if (capture_)
            s << "; sweeps " << capture_->counters().sweeps_complete << " complete, "
              << capture_->counters().sweeps_incomplete << " incomplete";
        s << "; clients " << server_.client_count();
        return s.str();
    }

    static std::string format_deg(double rad) {
        char b[32];
        std::snprintf(b, sizeof b, "%.4f°", rad * kRadToDeg);
        return b;
    }

    json lidar_json() const {
        return protocol::lidar_device(config_.lidar.device.to_string(),
                                      lidar_ ? std::optional(lidar_->status()) : std::nullopt, scan_rate_hz_);
    }

    json ptu_json() const {
        if (!ptu_) return protocol::ptu_device(config_.ptu.device.to_string(), std::nullopt, std::nullopt);
        return protocol::ptu_device(config_.ptu.device.to_string(), ptu_->status(),
                                    ptu_->pan_at(transport::monotonic_now_ns()));
    }

    // ---- ControlBackend ---------------------------------------------------------------------

    json version() override { return protocol::version(kRelease); }

    json status() override {
        protocol::StatusInputs in;
        in.mode = mode_name(mode_);
        in.devices = devices();
        if (scheduler_) in.scheduler = scheduler_->status().describe();
        if (capture_) {
            in.capture = capture_->counters();
            in.sweep = capture_->progress();
        }
        in.calibration = {state_.calibrated(),
                          state_.pipeline,
                          state_.unix_ns,
                          calibration_version_,
                          installation_,
                          online_.alpha_sigma_rad(),
                          store_ ? store_->path().string() : "",
                          state_source_};
        if (calibration_.active)
            in.run = protocol::CalibrationRunStatus{calibration_.running, calibration_.sweeps.size(),
                                                    calibration_.wanted};
        if (last_bias_) in.bias = protocol::BiasStatus{last_bias_sweep_, *last_bias_};
        in.worker = worker_.stats();
        const ControlServerStats cs = server_.stats();
        in.clients = cs.clients;
        in.frames_dropped = cs.frames_dropped;
        if (hotplug_) in.usb_hotplug = hotplug_->status().describe();
        return protocol::status(in);
    }

    json devices() override { return protocol::devices(lidar_json(), ptu_json()); }

    json config() override { return to_json(config_); }

    Reply mode(const ModeRequest& request) override {
        // Refused before anything changes: a MODE that names both is done whole or not at all.
        if (request.mode && *request.mode == client::Mode::calibrate && calibration_.active)
            return BackendError{"mode", kCalibrationInProgress};
        if (request.speed_deg_s) {
            if (auto error = pan_speed_refusal(*request.speed_deg_s)) return BackendError{"speed_deg_s", *error};
            DaemonConfig next = config_;
            next.scan.speed_deg_s = *request.speed_deg_s;
            if (scheduler_) {
                const std::string error = scheduler_->set_options(scheduler_options(next, installation_));
                if (!error.empty()) return BackendError{"speed_deg_s", error};
            }
            config_ = next;
            if (capture_) capture_->restart();
        }
        if (request.mode) {
            const Mode m = *request.mode == client::Mode::idle      ? Mode::idle
                           : *request.mode == client::Mode::capture ? Mode::capture
                                                                    : Mode::calibrate;
            if (auto error = set_mode(m, "request")) return BackendError{"mode", *error};
        }
        return protocol::mode_answer(mode_name(mode_), config_.scan.speed_deg_s);
    }

    /// A continuous pan speed above what the PTU says it can do (its PU), when it has said.
    std::optional<std::string> pan_speed_refusal(double speed_deg_s) const {
        if (!ptu_) return std::nullopt;
        const ptu_d48e::Status s = ptu_->status();
        if (!s.unit_valid || s.unit.pan_speed_max <= 0 || s.unit.pan_resolution_arcsec <= 0.0) return std::nullopt;
        const double max_deg_s = static_cast<double>(s.unit.pan_speed_max) * s.unit.pan_resolution_arcsec / 3600.0;
        if (speed_deg_s <= max_deg_s) return std::nullopt;
        char b[96];
        std::snprintf(b, sizeof b, "above the PTU's maximum pan speed %.3f deg/s", max_deg_s);
        return std::string(b);
    }

    Reply calibrate(const CalibrateRequest& request) override {
        switch (request.action) {
        case client::CalibrateAction::start:
            if (auto error = set_mode(Mode::calibrate, "request", request.sweeps.value_or(0)))
                return BackendError{"action", *error};
            return protocol::calibrate_started(calibration_.wanted);
        case client::CalibrateAction::cancel:
            if (!calibration_.active) return BackendError{"action", "no calibration is in progress"};
            {
                const Mode then = calibration_.then;
                cancel_calibration("request");
                set_mode(then, "calibration cancelled");
            }
            return protocol::calibrate_cancelled();
        case client::CalibrateAction::query:
            break;
        }
        return protocol::calibrate_query({calibration_.active, calibration_.running, calibration_.sweeps.size(),
                                          calibration_.wanted, calibration_progress(), last_calibration_});
    }

    Reply ptu(const PtuRequest& request) override {
        if (!ptu_ || ptu_->status().state != ptu_d48e::State::ready)
            return BackendError{"", "the PTU is not ready (" + std::string(ptu_ ? to_string(ptu_->status().state) : "none") + ")"};
        if (request.action == client::PtuAction::halt) {
            if (mode_ != Mode::idle) set_mode(Mode::idle, "PTU halt");
            ptu_->halt();
            return protocol::ptu_halted(mode_name(mode_));
        }
        if (mode_ != Mode::idle)
            return BackendError{"action", std::string("the scheduler moves the PTU in mode ") + std::string(mode_name(mode_)) +
                                              ": set MODE idle first"};
        // Targets beyond the unit's own limits are refused here (docs/protocol.md); what the
        // unit still refuses (its `!` replies, e.g. a speed above its PU) comes back as a DEVICE
        // error event, since the reply to the request has gone by then.
        const ptu_d48e::Status ptu_status = ptu_->status();
        // The speed is sent in positions/s: it needs the unit's resolution (known once ready).
        if (request.speed_deg_s && !(ptu_status.unit_valid && ptu_status.unit.pan_resolution_arcsec > 0.0))
            return BackendError{"speed_deg_s", "the PTU's pan resolution is not known yet"};
        if (ptu_status.unit_valid) {
            const ptu_d48e::UnitInfo& u = ptu_status.unit;
            const auto outside = [](double deg, std::int64_t min_counts, std::int64_t max_counts,
                                    double arcsec) -> std::optional<std::string> {
                const double min_deg = static_cast<double>(min_counts) * arcsec / 3600.0;
                const double max_deg = static_cast<double>(max_counts) * arcsec / 3600.0;
                if (deg >= min_deg && deg <= max_deg) return std::nullopt;
                char b[96];
                std::snprintf(b, sizeof b, "outside the PTU's limits [%.3f, %.3f]°", min_deg, max_deg);
                return std::string(b);
            };
            if (request.pan_deg)
                if (auto e = outside(*request.pan_deg, u.pan_min, u.pan_max, u.pan_resolution_arcsec))
                    return BackendError{"pan_deg", *e};
            if (request.tilt_deg)
                if (auto e = outside(*request.tilt_deg, u.tilt_min, u.tilt_max, u.tilt_resolution_arcsec))
                    return BackendError{"tilt_deg", *e};
        }
        const auto report = [this, alive = alive_](const ptu_d48e::CommandResult& r) {
            if (!*alive || r.ok()) return;
            logger_.error("PTU request: " + r.describe());
            publish_event(protocol::device_error("ptu", r.describe()));
        };
        if (request.speed_deg_s)
            ptu_->set_speed(ptu::Axis::pan,
                            static_cast<std::int32_t>(std::lround(*request.speed_deg_s * 3600.0 /
                                                                  ptu_status.unit.pan_resolution_arcsec)),
                            report);
        if (request.pan_deg) ptu_->move_to_deg(ptu::Axis::pan, *request.pan_deg, false, report);
        if (request.tilt_deg) ptu_->move_to_deg(ptu::Axis::tilt, *request.tilt_deg, false, report);
        return protocol::ptu_goto(request.pan_deg, request.tilt_deg);
    }

    void publish_event(const json& event) {
        if (!stopped_) server_.publish_event(event);
    }

    // ---- members ----------------------------------------------------------------------------

    boost::asio::io_context& io_;
    DaemonConfig config_;
    std::string config_path_;
    log::Logger logger_;
    log::Throttle throttle_;
    Notifier notifier_;
    boost::asio::steady_timer status_timer_, watchdog_timer_, schedule_timer_, stop_timer_;
    std::shared_ptr<bool> alive_;  ///< false once destroyed: late completions and posts do nothing

    std::optional<StateStore> store_;
    CalibrationState state_;
    std::string state_source_;
    calib::RigInstallation installation_;
    std::uint64_t calibration_version_ = 0;

    ControlServer server_;
    UnixListener listener_;  ///< the control socket's listening fd (the server has a duplicate)

    std::unique_ptr<utm30lx::Utm30lxDriver> lidar_;
    std::unique_ptr<ptu_d48e::PtuDriver> ptu_;
    std::unique_ptr<SweepScheduler> scheduler_;
    std::optional<CapturePipeline> capture_;
    PanAt pan_at_;
    OnlineBias online_;
    std::shared_ptr<SweepRecorder> recorder_;
    std::unique_ptr<HotplugMonitor> hotplug_;

    Mode mode_ = Mode::idle;
    CalibrationRun calibration_;
    std::uint64_t calibration_generation_ = 0;
    json last_calibration_;
    std::optional<BiasDecision> last_bias_;
    std::uint64_t last_bias_sweep_ = 0;

    std::int64_t last_rate_ns_ = 0;
    std::uint64_t last_rate_scans_ = 0;
    double scan_rate_hz_ = 0.0;

    bool stopping_ = false;
    bool stopped_ = false;
    std::function<void()> on_stopped_;

    Worker worker_;  ///< last: destroyed (joined) first, while everything its jobs touch exists
};

Daemon::Daemon(boost::asio::io_context& io, DaemonConfig config, std::string config_path)
    : impl_(std::make_unique<Impl>(io, std::move(config), std::move(config_path))) {}

Daemon::~Daemon() = default;

std::optional<std::string> Daemon::start(std::vector<ListenFd>& activated) { return impl_->start(activated); }

void Daemon::stop(std::function<void()> on_stopped) { impl_->stop(std::move(on_stopped)); }

void Daemon::reload() { impl_->reload(); }

}  // namespace r2d::daemon
