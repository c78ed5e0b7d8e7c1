// r2dlidard itself: the two device drivers, the sweep scheduler, the capture pipeline, the online
// bias controller, the full calibration, the state file, the control server and systemd's side,
// wired on one io_context. Everything that could take long (an optimiser, a sweep file, fsync)
// runs on the calibration worker, so the capture path never waits for it.
//
// Data flow: UTM-30LX scan → CapturePipeline (pan model per ray, correction) → scan frames and
// half-sweep frames → ControlServer; each complete 360° sweep → worker: the bias stage (online α,
// capture mode) or the collection of a full calibration (calibrate mode), and the recorder.
#pragma once

#include "r2d/daemon/config.hpp"
#include "r2d/daemon/control_server.hpp"
#include "r2d/daemon/notify.hpp"

#include <boost/asio/io_context.hpp>

#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace r2d::daemon {

/// The daemon's release, reported by VERSION and --version.
inline constexpr const char* kRelease = "0.1.0";

class Daemon {
public:
    /// `config_path` is re-read on reload(); empty: the configuration cannot be reloaded.
    Daemon(boost::asio::io_context& io, DaemonConfig config, std::string config_path);
    ~Daemon();
    Daemon(const Daemon&) = delete;
    Daemon& operator=(const Daemon&) = delete;

    /// Opens the control socket (from `activated`, systemd's, or bound at the configured path) and
    /// the optional TCP listener, loads the state file, starts the drivers, the scheduler and the
    /// timers, and tells systemd READY=1. The devices need not be there: they are picked up when
    /// they appear. Returns the error that makes starting impossible (the socket cannot be
    /// opened), after which the daemon must not be run.
    [[nodiscard]] std::optional<std::string> start(std::vector<ListenFd>& activated);

    /// A clean stop (SIGTERM): the pan is halted, the LIDAR stops streaming, the state is saved,
    /// the clients are closed; then `on_stopped` runs on the io thread (main stops the loop).
    void stop(std::function<void()> on_stopped);

    /// SIGHUP: re-reads the configuration file. An invalid file is logged and the running
    /// configuration kept; a valid one is applied (devices whose settings changed are reopened).
    void reload();

    struct Impl;

private:
    std::unique_ptr<Impl> impl_;
};

}  // namespace r2d::daemon
