// r2dlidard itself: the parts wired on one io_context. The devices (a LIDAR source, a pan-tilt
// unit) feed the rig (scheduler, capture pipeline, recorder); each complete 360° sweep goes to the
// online bias stage (capture mode) or the calibration controller (calibrate mode), both of which
// run their estimators as jobs, so the capture path never waits for an optimiser, a sweep file
// or fsync; the applied calibration owns the installation and the state file; the control server
// serves the protocol whose objects daemon/protocol builds; systemd hears READY, STATUS and the
// watchdog.
//
// Data flow: UTM-30LX scan → CapturePipeline (pan model per ray, correction) → scan frames and
// half-sweep frames → ControlServer; each complete 360° sweep → the job queue: the bias stage
// (online α, capture mode) or the full calibration (calibrate mode), and the recorder.
#pragma once

#include "r2d/common/result.hpp"
#include "r2d/daemon/bias_stage.hpp"
#include "r2d/daemon/calibration_controller.hpp"
#include "r2d/daemon/clock.hpp"
#include "r2d/daemon/config.hpp"
#include "r2d/daemon/control_server.hpp"
#include "r2d/daemon/device_factory.hpp"
#include "r2d/daemon/notify.hpp"
#include "r2d/daemon/worker.hpp"

#include <boost/asio/io_context.hpp>

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace r2d::daemon {

/// The daemon's release, reported by VERSION and --version.
inline constexpr const char* kRelease = "0.1.0";

/// What the daemon runs on. r2dlidard leaves every member unset: CLOCK_MONOTONIC, the Asio
/// drivers, the worker thread, the control server on the configured socket, the configured
/// pipeline and calib::find_bias_angle, USB hotplug. The in-process tests bring a manual clock,
/// scripted devices, an inline job queue, a recording publisher and quick estimators. What is
/// given must outlive the daemon.
struct DaemonEnvironment {
    Clock* clock = nullptr;
    DeviceFactory* devices = nullptr;
    JobQueue* jobs = nullptr;
    /// Set: no control socket is opened; the clients' requests go to Daemon::backend().
    Publisher* publisher = nullptr;
    CalibrationController::Solver solver;
    BiasStage::Estimator bias;
    bool usb_hotplug = true;
};

class Daemon {
public:
    /// `config_path` is re-read on reload(); empty: the configuration cannot be reloaded.
    Daemon(boost::asio::io_context& io, DaemonConfig config, std::string config_path,
           DaemonEnvironment environment = {});
    ~Daemon();
    Daemon(const Daemon&) = delete;
    Daemon& operator=(const Daemon&) = delete;

    /// Opens the control socket (from `activated`, systemd's, or bound at the configured path) and
    /// the optional TCP listener, loads the state file, starts the drivers, the scheduler and the
    /// timers, and tells systemd READY=1. The devices need not be there: they are picked up when
    /// they appear. Returns the error that makes starting impossible (the socket cannot be
    /// opened), after which the daemon must not be run.
    [[nodiscard]] Result<> start(std::vector<ListenFd>& activated);

    /// A clean stop (SIGTERM): the pan is halted, the LIDAR stops streaming, the state is saved,
    /// the clients are closed; then `on_stopped` runs on the io thread (main stops the loop).
    void stop(std::function<void()> on_stopped);

    /// SIGHUP: re-reads the configuration file. An invalid file is logged and the running
    /// configuration kept; a valid one is applied (devices whose settings changed are reopened).
    void reload();

    /// What the control server asks of the daemon (the in-process tests ask it directly).
    [[nodiscard]] ControlBackend& backend();

    struct Impl;

private:
    std::shared_ptr<Impl> impl_;
};

}  // namespace r2d::daemon
