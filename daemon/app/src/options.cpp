#include "options.hpp"

#include "r2d/common/units.hpp"

#include <cstdlib>
#include <string>

namespace r2d::daemon {

BiasCorrectionMode correction_mode(const DaemonConfig& c) {
    return c.correction.tilt_mode == TiltMode::tilt ? BiasCorrectionMode::tilt : BiasCorrectionMode::software;
}

CaptureOptions capture_options(const DaemonConfig& c) {
    CaptureOptions o;
    // Step-and-scan rests the pan during each scan: no stall test there.
    if (c.scan.pattern == ScanPattern::step) o.min_pan_rate_rad_per_s = 0.0;
    return o;
}

SchedulerOptions scheduler_options(const DaemonConfig& c, const calib::RigInstallation& rig) {
    SchedulerOptions o;
    o.motion = c.scan.pattern == ScanPattern::continuous ? PanMotion::continuous : PanMotion::step_and_scan;
    o.speed_deg_s = c.scan.speed_deg_s;
    o.step_deg = c.scan.step_deg;
    o.scans_per_step = c.scan.scans_per_step;
    o.correction = correction_mode(c);
    o.tilt_zero_rad = rig.tilt_zero_error_rad;
    return o;
}

OnlineBiasOptions online_options(const DaemonConfig& c, const calib::RigInstallation& rig) {
    OnlineBiasOptions o;
    const OnlineBiasSection& b = c.online_bias;
    o.filter.gate_sigma = b.k_sigma;
    o.filter.drift_deg_per_hour = b.drift_deg_per_hour;
    o.filter.cusum_slack = b.cusum_slack;
    o.filter.cusum_threshold = b.cusum_threshold;
    o.deadband_rad = units::deg_to_rad(b.deadband_deg);
    o.apply_k_sigma = b.apply_k_sigma;
    o.max_step_rad = units::deg_to_rad(c.online_bias.max_step_deg);
    o.max_sigma_rad = units::deg_to_rad(c.online_bias.max_sigma_deg);
    o.tilt_zero_rad = rig.tilt_zero_error_rad;
    o.mode = correction_mode(c);
    return o;
}

calib::BiasOptions bias_stage_options(const DaemonConfig& c) {
    calib::BiasOptions o;
    o.min_pairs = c.online_bias.min_pairs;
    o.change.t_threshold = c.online_bias.mixed_sweep_t;
    return o;
}

ControlServerOptions server_options(const DaemonConfig& c) {
    ControlServerOptions o;
    o.max_request_bytes = static_cast<std::size_t>(c.control.max_request_bytes);
    o.max_clients = static_cast<std::size_t>(c.control.max_clients);
    o.max_queued_frames = static_cast<std::size_t>(c.control.client_queue_frames);
    o.max_queued_bytes = static_cast<std::size_t>(c.control.client_queue_bytes);
    return o;
}

CalibrationController::Options calibration_options(const DaemonConfig& c) {
    const bool joint = c.calibration.pipeline == CalibrationPipeline::joint;
    return {c.calibration.sweeps, joint ? calib::Pipeline::joint : calib::Pipeline::paper,
            std::string(to_string(c.calibration.pipeline))};
}

StateStore::Options state_options(const DaemonConfig& c) {
    StateStore::Options o;
    o.directory = resolve_state_directory(c.state, std::getenv("STATE_DIRECTORY"));
    o.alpha_history_limit = static_cast<std::size_t>(c.state.alpha_history);
    o.defaults.installation = c.calibration.initial.to_installation();
    return o;
}

Mode initial_mode(const DaemonConfig& c, bool calibrated) {
    const RunAtStart r = c.calibration.run_at_start;
    if (c.scan.start_mode == StartMode::calibrate || r == RunAtStart::always ||
        (r == RunAtStart::if_uncalibrated && !calibrated))
        return Mode::calibrate;
    return c.scan.start_mode == StartMode::idle ? Mode::idle : Mode::capture;
}

}  // namespace r2d::daemon
