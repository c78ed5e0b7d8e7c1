// What r2dlidard's configuration (docs/config.md) means for each part: their options, and the
// mode the daemon starts in.
#pragma once

#include "r2d/calib/rig_model.hpp"
#include "r2d/daemon/calibration_controller.hpp"
#include "r2d/daemon/capture.hpp"
#include "r2d/daemon/config.hpp"
#include "r2d/daemon/control_server.hpp"
#include "r2d/daemon/online_bias.hpp"
#include "r2d/daemon/state_store.hpp"
#include "r2d/daemon/sweep_scheduler.hpp"

namespace r2d::daemon {

[[nodiscard]] BiasCorrectionMode correction_mode(const DaemonConfig& c);
/// `rig`: the installation in use (τ₀).
[[nodiscard]] OnlineBiasOptions online_options(const DaemonConfig& c, const calib::RigInstallation& rig);
/// The online bias stage's estimator options ([online_bias] min_pairs, mixed_sweep_t).
[[nodiscard]] calib::BiasOptions bias_stage_options(const DaemonConfig& c);
[[nodiscard]] SchedulerOptions scheduler_options(const DaemonConfig& c, const calib::RigInstallation& rig);
[[nodiscard]] CaptureOptions capture_options(const DaemonConfig& c);
[[nodiscard]] ControlServerOptions server_options(const DaemonConfig& c);
[[nodiscard]] CalibrationController::Options calibration_options(const DaemonConfig& c);
/// The state directory: [state] directory, else $STATE_DIRECTORY (systemd's), else the default.
[[nodiscard]] StateStore::Options state_options(const DaemonConfig& c);
/// The mode at start; start_mode "calibrate" is one calibration, then idle (docs/config.md).
[[nodiscard]] Mode initial_mode(const DaemonConfig& c, bool calibrated);

}  // namespace r2d::daemon
