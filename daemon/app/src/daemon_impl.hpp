// Daemon::Impl: the wiring of r2dlidard's parts (daemon.cpp) and its status (status.cpp).
#pragma once

#include "r2d/daemon/daemon.hpp"

#include "modes.hpp"
#include "rig.hpp"

#include "r2d/common/log.hpp"
#include "r2d/daemon/applied_calibration.hpp"
#include "r2d/daemon/bias_stage.hpp"
#include "r2d/daemon/calibration_controller.hpp"

#include <nlohmann/json.hpp>

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace r2d::daemon {

struct Daemon::Impl final : ControlBackend, std::enable_shared_from_this<Impl> {
    /// The daemon's one lifecycle: created → running (start) → stopping (stop: the pan halts) → stopped.
    enum class Phase : std::uint8_t { created, running, stopping, stopped };

    Impl(boost::asio::io_context& io, DaemonConfig config, std::string config_path, DaemonEnvironment env);

    Result<> start(std::vector<ListenFd>& activated);

    CalibrationController::Callbacks calibration_callbacks();
    BiasStage::Callbacks bias_callbacks();
    Rig::Callbacks rig_callbacks();
    void stop(std::function<void()> on_stopped);

    /// `f` called only while the daemon exists (a completion or a post that comes late).
    template <class F>
    auto guarded(F f) {
        return [self = weak_from_this(), f = std::move(f)](const auto&... args) {
            if (self.lock()) f(args...);
        };
    }

    void finish_stop();
    void reload();
    void publish_event(const nlohmann::json& event);
    void arm_schedule();

    // ---- status (status.cpp) ---------------------------------------------------------------------

    void status_soon();
    void status_tick();
    void watchdog_tick();
    [[nodiscard]] std::string status_line() const;

    // ---- ControlBackend ---------------------------------------------------------------------------

    nlohmann::json version() override;
    nlohmann::json status() override;
    nlohmann::json devices() override;
    nlohmann::json config() override { return to_json(config_); }
    Reply mode(const ModeRequest& request) override { return modes_->mode_request(request); }
    Reply calibrate(const CalibrateRequest& request) override { return modes_->calibrate_request(request); }
    Reply ptu(const PtuRequest& request) override { return modes_->ptu_request(request); }

    // ---- members ----------------------------------------------------------------------------------

    boost::asio::io_context& io_;
    DaemonConfig config_;
    std::string config_path_;
    DaemonEnvironment env_;
    log::Logger logger_{"r2dlidard"};
    Notifier notifier_;
    std::unique_ptr<Clock> own_clock_;
    std::unique_ptr<DeviceFactory> own_devices_;
    std::unique_ptr<ControlServer> server_;  ///< null when the environment brings a publisher
    UnixListener listener_;                  ///< the control socket's listening fd (the server has a duplicate)
    std::unique_ptr<Timer> status_timer_, watchdog_timer_, schedule_timer_, stop_timer_;

    std::optional<AppliedCalibration> applied_;
    std::optional<CalibrationController> calibration_;
    std::optional<BiasStage> bias_;
    std::optional<Rig> rig_;
    std::optional<Modes> modes_;

    Phase phase_ = Phase::created;
    std::function<void()> on_stopped_;
    std::int64_t last_rate_ns_ = 0;
    std::uint64_t last_rate_scans_ = 0;
    double scan_rate_hz_ = 0.0;

    /// Last: destroyed (joined) first, while everything its jobs touch exists.
    std::unique_ptr<Worker> own_worker_;
};

}  // namespace r2d::daemon

