// r2dlidard's operating mode and the requests that steer it (docs/protocol.md MODE, CALIBRATE,
// PTU): idle (pan still), capture (the capture motion, clouds, online bias) and calibrate (the
// capture motion while the calibration controller collects its sweeps and solves). Every change
// of mode goes through here: a request, the start, the calibration schedule, a run's end.
#pragma once

#include "r2d/common/log.hpp"
#include "r2d/common/result.hpp"
#include "r2d/daemon/calibration_controller.hpp"
#include "r2d/daemon/config.hpp"
#include "r2d/daemon/control_server.hpp"

#include "calibration_pans.hpp"
#include "rig.hpp"

#include <nlohmann/json.hpp>

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

namespace r2d::daemon {

class Modes {
public:
    struct Callbacks {
        std::function<void(const nlohmann::json&)> publish;  ///< DEVICE errors of PTU requests
        std::function<void()> status_changed;
    };

    /// `config` is the daemon's: MODE's pan speed is kept in it. `clock` times the calibration's
    /// changes of pan speed.
    Modes(DaemonConfig& config, Rig& rig, CalibrationController& calibration, Clock& clock, Callbacks callbacks);

    [[nodiscard]] Mode mode() const noexcept { return mode_; }

    /// Enters idle or capture (a calibration in progress is cancelled, naming `why`).
    void enter(Mode mode, std::string_view why);
    /// Enters calibrate with a new run of `sweeps` (0: the configured count) that returns to `then`.
    Result<int> calibrate(int sweeps, Mode then, std::string_view why);
    /// The calibration schedule's turn: a run from capture, back to capture.
    void scheduled_calibration();
    /// A complete sweep while the calibration collects: counted unless the pan is changing to the
    /// next sweep's speed ([calibration] pan_speeds_deg_s), or its scan times have not settled
    /// while the run waits for them (CalibrationPans::waits_for_settled_times).
    void calibration_sweep(std::shared_ptr<const calib::Sweep> sweep, std::uint64_t sweep_id);

    // The requests (ControlBackend's).
    Reply mode_request(const ModeRequest& request);
    Reply calibrate_request(const CalibrateRequest& request);
    Reply ptu_request(const PtuRequest& request);

private:
    void switch_to(Mode mode, std::string_view why);
    [[nodiscard]] Result<> pan_speed_allowed(double speed_deg_s) const;
    [[nodiscard]] Expected<void, BackendError> ptu_goto_allowed(const PtuRequest& request) const;

    DaemonConfig& config_;
    Rig& rig_;
    CalibrationController& calibration_;
    CalibrationPans pans_;
    Callbacks callbacks_;
    log::Logger logger_{"r2dlidard"};
    Mode mode_ = Mode::idle;
    /// PTU request completions reach this object only while it exists.
    std::shared_ptr<int> token_ = std::make_shared<int>(0);
};

}  // namespace r2d::daemon
