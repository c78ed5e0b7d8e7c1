#include "r2d/sim/rig_truth.hpp"

#include "r2d/common/units.hpp"
#include "rig_json.hpp"

#include <nlohmann/json.hpp>

namespace r2d::sim {

namespace {

nlohmann::ordered_json vec(const Eigen::Vector3d& v, double scale = 1.0) {
    return nlohmann::ordered_json::array({v.x() * scale, v.y() * scale, v.z() * scale});
}

const char* kind_name(SurfaceKind k) {
    switch (k) {
        case SurfaceKind::floor: return "floor";
        case SurfaceKind::ceiling: return "ceiling";
        case SurfaceKind::wall: return "wall";
        case SurfaceKind::box: return "box";
    }
    return "?";
}

const char* step_mode_name(ptu::StepMode m) {
    switch (m) {
        case ptu::StepMode::full: return "full";
        case ptu::StepMode::half: return "half";
        case ptu::StepMode::quarter: return "quarter";
        case ptu::StepMode::eighth: return "eighth";
        case ptu::StepMode::automatic: return "auto";
    }
    return "?";
}

}  // namespace

nlohmann::ordered_json detail::installation_json(const calib::RigInstallation& inst) {
    nlohmann::ordered_json in;
    in["alpha_rad"] = inst.alpha_rad;
    in["gamma_rad"] = inst.gamma_rad;
    in["psi_rad"] = inst.psi_rad;
    in["t_m"] = vec(inst.t_m);
    in["range_offset_m"] = inst.range_offset_m;
    in["latency_s"] = inst.latency_s;
    in["tilt_lever_arm_m"] = vec(inst.tilt_lever_arm_m);
    in["tilt_zero_error_rad"] = inst.tilt_zero_error_rad;
    in["tilt_axis"] = vec(inst.tilt_axis);
    in["alpha_deg"] = units::rad_to_deg(inst.alpha_rad);
    in["gamma_deg"] = units::rad_to_deg(inst.gamma_rad);
    in["psi_deg"] = units::rad_to_deg(inst.psi_rad);
    in["t_mm"] = vec(inst.t_m, 1000.0);
    in["range_offset_mm"] = inst.range_offset_m * 1000.0;
    in["latency_ms"] = inst.latency_s * 1000.0;
    in["tilt_zero_error_deg"] = units::rad_to_deg(inst.tilt_zero_error_rad);
    return in;
}

std::string rig_truth_json(const SimConfig& config, bool mounted, bool ptu_enabled, const std::vector<RigChange>& history) {
    nlohmann::ordered_json j;
    j["format"] = "r2dsim-rig-truth";
    j["version"] = kRigTruthVersion;
    j["mounted"] = mounted;
    j["installation"] = detail::installation_json(history.empty() ? config.rig.truth.installation : history.back().installation);
    if (history.size() > 1) {
        nlohmann::ordered_json h = nlohmann::ordered_json::array();
        for (const RigChange& c : history)
            h.push_back(nlohmann::ordered_json{{"from_ns", c.from_ns}, {"installation", detail::installation_json(c.installation)}});
        j["history"] = std::move(h);
    }
    const RigPlacement& place = config.rig.truth.placement;
    j["placement"] = {{"pan_origin_m", vec(place.pan_origin_m)}, {"pan_zero_yaw_rad", place.pan_zero_yaw_rad}};
    if (!mounted) {
        const Pose& p = config.sensor_pose;
        j["sensor_pose"] = {{"position_m", vec(p.position_m)},
                            {"quaternion_wxyz", {p.orientation.w(), p.orientation.x(), p.orientation.y(), p.orientation.z()}}};
    }
    const Scene scene(config.room, config.boxes);
    nlohmann::ordered_json surfaces = nlohmann::ordered_json::array();
    for (const RoomSurface& s : scene.surfaces())
        surfaces.push_back(nlohmann::ordered_json{{"kind", kind_name(s.kind)}, {"index", s.index},
                                                  {"normal", vec(s.normal)}, {"offset_m", s.offset_m}});
    nlohmann::ordered_json boxes = nlohmann::ordered_json::array();
    for (const Box& b : config.boxes)
        boxes.push_back(nlohmann::ordered_json{{"min_m", vec(b.min_m)}, {"max_m", vec(b.max_m)}, {"reflectivity", b.reflectivity}});
    const Room& room = config.room;
    j["scene"] = {{"room",
                   {{"min_xy_m", {room.min_xy_m.x(), room.min_xy_m.y()}},
                    {"max_xy_m", {room.max_xy_m.x(), room.max_xy_m.y()}},
                    {"height_m", room.height_m},
                    {"ceiling_tilt_deg", room.ceiling_tilt_deg},
                    {"ceiling_tilt_axis_deg", room.ceiling_tilt_axis_deg}}},
                  {"surfaces", std::move(surfaces)},
                  {"boxes", std::move(boxes)}};
    const Timing& t = config.device.timing;
    j["timing"] = {{"scan_period_ms", t.scan_period_ms},
                   {"clock_gain", t.clock_gain},
                   {"scan_clock", t.scan_clock == ScanClock::timer ? "timer" : "true"},
                   {"scan_timer_phase_ms", t.scan_timer_phase_ms},
                   {"timer_start_ms", t.timer_start_ms},
                   {"stamp_latency_ms", t.stamp_latency_ms},
                   {"timestamp_reference", t.timestamp_reference == TimestampReference::step0 ? "step0" : "rear"}};
    const RangeModel& r = config.device.range;
    j["range"] = {{"sigma_mm", r.sigma_mm}, {"offset_mm", r.range_offset_m * 1000.0}, {"max_range_m", r.max_range_m}};
    if (ptu_enabled) {
        const PtuConfig& p = config.ptu.device;
        j["ptu"] = {{"pan_eighth_arcsec", p.pan.eighth_arcsec},
                    {"tilt_eighth_arcsec", p.tilt.eighth_arcsec},
                    {"pan_step_mode", step_mode_name(p.pan.step_mode)},
                    {"tilt_step_mode", step_mode_name(p.tilt.step_mode)},
                    {"encoder_quantum_counts", p.encoder_quantum_counts}};
    }
    return j.dump(2);
}

}  // namespace r2d::sim
