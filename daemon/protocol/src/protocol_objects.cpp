#include "r2d/daemon/protocol_objects.hpp"

#include "r2d/calib/json.hpp"
#include "r2d/common/units.hpp"
#include "r2d/daemon/state_store.hpp"

#include <utility>

namespace r2d::daemon::protocol {

using units::rad_to_deg;

namespace {

json lidar_counters(const utm30lx::Counters& c) {
    return {{"scans", c.scans_ok},
            {"dropped_checksum", c.dropped_checksum},
            {"dropped_malformed", c.dropped_malformed},
            {"dropped_truncated", c.dropped_truncated},
            {"garbage", c.garbage_errors},
            {"hw_fault_blocks", c.hw_fault_blocks},
            {"recovery_blocks", c.recovery_blocks},
            {"other_status_blocks", c.other_status_blocks},
            {"stuck_stamps", c.stuck_stamps},
            {"missed_scans", c.missed_scans},
            {"timeouts", c.timeouts},
            {"connection_losses", c.connection_losses},
            {"open_failures", c.open_failures},
            {"handshake_failures", c.handshake_failures},
            {"reconnects", c.reconnects},
            {"bytes", c.bytes_received}};
}

json ptu_counters(const ptu_d48e::Counters& c) {
    return {{"commands", c.commands_ok},
            {"device_errors", c.device_errors},
            {"timeouts", c.timeouts},
            {"retries", c.retries},
            {"resyncs", c.resyncs},
            {"late_replies", c.late_replies},
            {"connection_losses", c.connection_losses},
            {"open_failures", c.open_failures},
            {"reconnects", c.reconnects},
            {"limit_events", c.pan_limit_events + c.tilt_limit_events},
            {"decode_errors", c.decode_errors},
            {"polls", c.polls},
            {"bytes", c.bytes_received}};
}

json capture_counters(const CaptureCounters& c) {
    return {{"scans", c.scans_in},
            {"scans_published", c.scans_published},
            {"pan_misses", c.pan_misses},
            {"rays_valid", c.rays_valid},
            {"sweeps_complete", c.sweeps_complete},
            {"sweeps_incomplete", c.sweeps_incomplete},
            {"missed_scans", c.missed_scans},
            {"scans_tilt_moving", c.scans_tilt_moving},
            {"scans_tilt_unknown", c.scans_tilt_unknown}};
}

json calibration_status(const CalibrationStatus& c) {
    return {{"calibrated", c.calibrated},
            {"pipeline", c.pipeline},
            {"time", c.unix_ns ? json(iso8601_utc(c.unix_ns)) : json(nullptr)},
            {"version", c.version},
            {"installation", calib::installation_json(c.installation)},
            {"alpha_deg", rad_to_deg(c.installation.alpha_rad)},
            {"alpha_sigma_deg", rad_to_deg(c.alpha_sigma_rad)},
            {"state_file", c.state_file},
            {"state_loaded", c.state_loaded}};
}

}  // namespace

json lidar_device(const std::string& path, const std::optional<utm30lx::Status>& status, double scan_rate_hz) {
    // "name" is the protocol's (docs/protocol.md, DEVICES); "device" as in the DEVICE events.
    json j = {{"name", "lidar"}, {"device", "lidar"}, {"path", path}};
    if (!status) return j;
    const utm30lx::Status& s = *status;
    j["state"] = to_string(s.state);
    j["last_error"] = s.last_error;
    j["model"] = s.identity.model;
    j["vendor"] = s.identity.vendor;
    j["product"] = s.identity.product;
    j["firmware"] = s.identity.firmware;
    j["protocol"] = s.identity.protocol;
    j["serial"] = s.identity.serial;
    j["sensor_status"] = s.identity.sensor_status;
    j["scan_rate_hz"] = scan_rate_hz;
    j["clock"] = {{"valid", s.clock_valid},
                  {"offset_ns", s.clock_offset_ns},
                  {"spread_ns", s.clock_spread_ns},
                  {"drift_ppm", s.drift_ppm ? json(*s.drift_ppm) : json(nullptr)},
                  {"drift_sigma_ppm", s.drift_sigma_ppm ? json(*s.drift_sigma_ppm) : json(nullptr)},
                  {"stamp_width_ms", s.stamp_width_ms},
                  {"timing_settled", s.timing_settled}};
    j["counters"] = lidar_counters(s.counters);
    return j;
}

json ptu_device(const std::string& path, const std::optional<ptu_d48e::Status>& status,
                const std::optional<ptu_d48e::PanEstimate>& pan) {
    json j = {{"name", "ptu"}, {"device", "ptu"}, {"path", path}};
    if (!status) return j;
    const ptu_d48e::Status& s = *status;
    j["state"] = to_string(s.state);
    j["last_error"] = s.last_error;
    j["model"] = "PTU-D48E";
    j["firmware"] = s.unit.version;
    if (s.unit_valid)
        j["unit"] = {{"pan_resolution_arcsec", s.unit.pan_resolution_arcsec},
                     {"tilt_resolution_arcsec", s.unit.tilt_resolution_arcsec},
                     {"tilt_min", s.unit.tilt_min},
                     {"tilt_max", s.unit.tilt_max}};
    if (pan)
        j["pan"] = {{"deg", rad_to_deg(pan->angle_rad)},
                    {"rate_deg_s", rad_to_deg(pan->rate_rad_per_s)},
                    {"sigma_deg", rad_to_deg(pan->sigma_rad)}};
    j["counters"] = ptu_counters(s.counters);
    return j;
}

json devices(json lidar, json ptu) { return json::array({std::move(lidar), std::move(ptu)}); }

json status(const StatusInputs& in) {
    json j;
    j["mode"] = in.mode;
    j["devices"] = in.devices;
    if (in.scheduler) j["scheduler"] = *in.scheduler;
    if (in.capture) {
        j["capture"] = capture_counters(*in.capture);
        if (const auto& p = in.sweep)
            j["sweep"] = {{"id", p->id},
                          {"half", p->half == SweepHalf::front ? "front" : "followed"},
                          {"scans", p->scan_count},
                          {"travel_deg", rad_to_deg(p->pan_travel_rad)}};
    }
    j["calibration"] = calibration_status(in.calibration);
    if (in.run)
        j["calibration"]["run"] = {{"state", in.run->solving ? "running" : "collecting"},
                                   {"sweeps_done", in.run->sweeps_done},
                                   {"sweeps_wanted", in.run->sweeps_wanted}};
    if (in.bias)
        j["bias"] = {{"sweep", in.bias->sweep},
                     {"verdict", to_string(in.bias->decision.verdict)},
                     {"reason", in.bias->decision.reason},
                     {"measured_deg", rad_to_deg(in.bias->decision.alpha_measured_rad)}};
    if (in.bias_filter) j["bias_filter"] = bias_filter(*in.bias_filter);
    const JobQueue::Stats& w = in.worker;
    j["worker"] = {{"queued", w.queued}, {"running", w.running_name}, {"done", w.done}, {"refused", w.refused}};
    j["clients"] = in.clients;
    if (in.usb_hotplug) j["usb_hotplug"] = *in.usb_hotplug;
    j["frames_dropped"] = in.frames_dropped;
    return j;
}

json version(std::string_view release) { return {{"release", release}}; }

json mode_answer(std::string_view mode, double speed_deg_s) { return {{"mode", mode}, {"speed_deg_s", speed_deg_s}}; }

json calibrate_started(int sweeps) { return {{"state", "started"}, {"sweeps", sweeps}}; }

json calibrate_cancelled() { return {{"state", "cancelled"}}; }

json calibrate_query(const CalibrateQuery& q) {
    json j = {{"state", q.active ? "running" : "idle"},
              {"stage", q.active ? (q.solving ? "solving" : "sweep") : ""},
              {"sweep", q.sweeps_done},
              {"of", q.sweeps_wanted},
              {"progress", q.progress}};
    if (!q.last.is_null()) j["last"] = q.last;
    return j;
}

json ptu_halted(std::string_view mode) { return {{"action", "halt"}, {"mode", mode}}; }

json ptu_goto(std::optional<double> pan_deg, std::optional<double> tilt_deg) {
    json j = {{"action", "goto"}};
    if (pan_deg) j["pan_deg"] = *pan_deg;
    if (tilt_deg) j["tilt_deg"] = *tilt_deg;
    return j;
}

json calibrate_progress(std::string_view stage, const std::vector<std::uint64_t>& sweep_ids, int sweeps_wanted,
                        double progress, std::string_view pipeline) {
    return {{"class", "CALIBRATE"},   {"state", "progress"},     {"stage", stage},
            {"sweep", sweep_ids.size()}, {"of", sweeps_wanted},  {"sweep_ids", sweep_ids},
            {"progress", progress},   {"pipeline", pipeline}};
}

json calibration_record(const calib::CalibrationResult& r, const json& metrics) {
    json j = {{"pipeline", r.pipeline},
              {"ok", r.ok},
              {"seconds", r.seconds},
              {"params", calib::params_json(r)},
              {"covariance", calib::covariance_json(r)}};
    if (r.ok)
        j["metrics"] = metrics;
    else
        j["failure"] = r.failure;
    return j;
}

json calibrate_result(const calib::CalibrationResult& r, const json& metrics, const std::vector<std::uint64_t>& sweep_ids) {
    return {{"class", "CALIBRATE"},
            {"state", "result"},
            {"accepted", true},
            {"sweep_ids", sweep_ids},
            {"pipeline", r.pipeline},
            {"seconds", r.seconds},
            {"alpha_deg", rad_to_deg(r.installation.alpha_rad)},
            {"parameters", calib::params_json(r)},
            {"covariance", calib::covariance_json(r)},
            {"installation", calib::installation_json(r.installation)},
            {"metrics", metrics}};
}

json calibrate_failed(std::string_view reason) {
    return {{"class", "CALIBRATE"}, {"state", "failed"}, {"accepted", false}, {"reason", reason}};
}

json calibrate_cancelled_event(std::string_view reason) {
    return {{"class", "CALIBRATE"}, {"state", "cancelled"}, {"reason", reason}};
}

json bias_filter(const BiasFilterState& f) {
    constexpr double kSecondsPerHour = 3600.0;
    json j = {{"initialised", f.initialised},
              {"alpha_deg", rad_to_deg(f.alpha_rad)},
              {"sigma_deg", rad_to_deg(f.alpha_sigma_rad)},
              {"rate_deg_per_hour", rad_to_deg(f.rate_rad_per_s) * kSecondsPerHour},
              {"rate_sigma_deg_per_hour", rad_to_deg(f.rate_sigma_rad_per_s) * kSecondsPerHour},
              {"sweeps_fused", f.sweeps_fused},
              {"innovation_rms", f.innovation_rms},
              {"cusum_up", f.cusum_up},
              {"cusum_down", f.cusum_down},
              {"candidate_held", f.candidate_held}};
    if (const auto& c = f.last_change)
        j["last_change"] = {{"kind", to_string(c->kind)},
                            {"sweep", c->sweep},
                            {"from_deg", rad_to_deg(c->from_rad)},
                            {"to_deg", rad_to_deg(c->to_rad)}};
    return j;
}

json bias_event(std::uint64_t sweep_id, const BiasDecision& d, double tilt_rad, double front_minus_followed_rad) {
    json j = {{"class", "BIAS"},
            {"sweep", sweep_id},
            {"accepted", d.accepted()},
            {"changed", d.changed()},
            {"verdict", to_string(d.verdict)},
            {"reason", d.reason},
            {"alpha_deg", rad_to_deg(d.alpha_rad)},
            {"alpha_before_deg", rad_to_deg(d.alpha_before_rad)},
            {"measured_deg", rad_to_deg(d.alpha_measured_rad)},
            {"measured_sigma_deg", rad_to_deg(d.alpha_measured_sigma_rad)},
            {"threshold_deg", rad_to_deg(d.threshold_rad)},
            {"tilt_deg", rad_to_deg(tilt_rad)},
            {"front_minus_followed_deg", rad_to_deg(front_minus_followed_rad)},
            {"filter", bias_filter(d.filter)}};
    if (const auto& step = d.filter_step) {
        j["step"] = to_string(step->step);
        j["predicted_deg"] = rad_to_deg(step->predicted_rad);
        j["innovation_sigma"] = step->innovation_sigma;
    }
    return j;
}

json device_state(std::string_view device, std::string_view state, std::string_view reason) {
    return {{"class", "DEVICE"}, {"device", device}, {"state", state}, {"reason", reason}};
}

json device_error(std::string_view device, std::string_view error) {
    return {{"class", "DEVICE"}, {"device", device}, {"error", error}};
}

json sweep_event(const SweepInfo& info) {
    json j = {{"class", "SWEEP"}, {"sweep", info.id}, {"complete", info.complete}, {"scans", info.scan_count}};
    if (!info.complete) j["reason"] = info.incomplete_reason;
    return j;
}

}  // namespace r2d::daemon::protocol
