#include "r2d/sim/config.hpp"

#include "r2d/common/units.hpp"
#include "r2d/config/toml_reader.hpp"

#include <toml++/toml.h>

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>

namespace r2d::sim {

namespace {

using r2d::config::ConfigFailure;
using r2d::config::TableReader;

/// A two-character SCIP status such as "00" or "0E".
void read_status(TableReader& r, std::string_view key, scip::Status& out) {
    const toml::node* n = r.find(key);
    if (!n) return;
    const auto bad = [](char c) { return !((c >= '0' && c <= '9') || (c >= 'A' && c <= 'Z')); };
    if (!n->is_string() || n->as_string()->get().size() != 2 || bad(n->as_string()->get()[0]) ||
        bad(n->as_string()->get()[1]))
        r.fail(*n, key, "expected a two-character status such as \"00\" or \"0E\"");
    const std::string& s = n->as_string()->get();
    out = scip::Status::of(s[0], s[1]);
}

void read_device(TableReader& r, DeviceConfig& d) {
    Identity& id = d.identity;
    r.string("vendor", id.vendor);
    r.string("product", id.product);
    r.string("firmware", id.firmware);
    r.string("protocol", id.protocol);
    r.string("serial", id.serial);
    r.string("model", id.model);
    r.integer("dmin_mm", id.pp.dmin_mm, 1, 262143);
    r.integer("dmax_mm", id.pp.dmax_mm, 1, 262143);
    r.integer("ares", id.pp.ares, 1, 65535);
    r.integer("amin", id.pp.amin, 0, 9999);
    r.integer("amax", id.pp.amax, 0, 9999);
    r.integer("afrt", id.pp.afrt, 0, 9999);
    r.integer("scan_rpm", id.pp.scan_rpm, 1, 100000);
    r.string("ii_scsp", id.ii_scsp);
    r.string("ii_mesm", id.ii_mesm);
    r.string("ii_sbps", id.ii_sbps);
    r.string("ii_stat", id.ii_stat);
    r.string("ii_trouble_stat", id.ii_trouble_stat);
}

/// A key whose value is one of `names`, stored as the enum of the same order.
template <class Enum>
void read_enum(TableReader& r, std::string_view key, std::initializer_list<std::string_view> names, Enum& out) {
    int v = static_cast<int>(out);
    r.choice(key, names, v);
    out = static_cast<Enum>(v);
}

/// A fraction of a millisecond, 0 <= value < 1 (number() checks a closed range only).
void read_ms_phase(TableReader& r, std::string_view key, double& out) {
    const toml::node* n = r.find(key);
    double v = out;
    r.number(key, v, 0.0, 1.0);
    if (n && v >= 1.0) r.fail(*n, key, "value 1 is outside 0..1: a phase within the millisecond must be below 1");
    out = v;
}

void read_timing(TableReader& r, Timing& t) {
    r.number("scan_period_ms", t.scan_period_ms, 1.0, 10000.0);
    r.number("clock_gain", t.clock_gain, 0.5, 2.0);
    read_enum(r, "scan_clock", {"true", "timer"}, t.scan_clock);
    read_ms_phase(r, "scan_timer_phase_ms", t.scan_timer_phase_ms);
    int reply = static_cast<int>(t.reply_timing);
    r.choice("reply_timing", {"immediate", "scan_grid"}, reply);
    t.reply_timing = static_cast<ReplyTiming>(reply);
    r.number("reply_delay_ms", t.reply_delay_ms, 0.0, 10000.0);
    r.number("reply_jitter_ms", t.reply_jitter_ms, 0.0, 10000.0);
    r.number("boot_delay_ms", t.boot_delay_ms, 0.0, 600000.0);
    r.integer("timer_start_ms", t.timer_start_ms, 0, (1 << 24) - 1);
    r.number("stamp_latency_ms", t.stamp_latency_ms, -1000.0, 1000.0);
    int ref = static_cast<int>(t.timestamp_reference);
    r.choice("timestamp_reference", {"step0", "rear"}, ref);
    t.timestamp_reference = static_cast<TimestampReference>(ref);
}

void read_protocol(TableReader& r, ProtocolOptions& p) {
    read_status(r, "scip20_status", p.scip20_status);
    read_status(r, "tm_mode_status", p.tm_mode_status);
    r.boolean("tm1_answers_outside_adjust", p.tm1_answers_outside_adjust);
    r.boolean("two_char_supported", p.two_char_supported);
    r.boolean("ge_supported", p.ge_supported);
    read_status(r, "unsupported_status", p.unsupported_status);
    read_status(r, "hs_status", p.hs_status);
    read_status(r, "ss_already_set_status", p.ss_already_set_status);
    r.integer("initial_bit_rate", p.initial_bit_rate, 1, 999999);
    r.boolean("rt_supported", p.rt_supported);
    r.boolean("db_supported", p.db_supported);
    read_status(r, "repeated_command_status", p.repeated_command_status);
    int rule = p.cluster_floor ? 1 : 0;
    r.choice("cluster_rule", {"ceil", "floor"}, rule);
    p.cluster_floor = rule == 1;
    int scsp = p.scsp_checksum_truncated ? 1 : 0;
    r.choice("ii_scsp_checksum", {"full", "truncated"}, scsp);
    p.scsp_checksum_truncated = scsp == 1;
    int fmt = p.ii_time_scip4 ? 1 : 0;
    r.choice("ii_time_format", {"hex6", "scip4"}, fmt);
    p.ii_time_scip4 = fmt == 1;
}

void read_range(TableReader& r, RangeModel& m) {
    r.number("sigma_mm", m.sigma_mm, 0.0, 10000.0);
    r.number("max_range_m", m.max_range_m, 0.0, 1000.0);
    r.number("intensity_gain", m.intensity_gain, 0.0, 1e9);
    r.number("intensity_near_m", m.intensity_near_m, 0.001, 100.0);
    r.integer("intensity_min", m.intensity_min, 0, 262143);
    r.integer("intensity_max", m.intensity_max, 0, 262143);
    double offset_mm = m.range_offset_m * 1000.0;
    r.number("offset_mm", offset_mm, -1000.0, 1000.0);
    m.range_offset_m = offset_mm / 1000.0;
}

void read_rig(TableReader& r, RigSection& rig) {
    rig.section_given = true;
    if (r.find("mounted")) {
        bool mounted = true;
        r.boolean("mounted", mounted);
        rig.mounted = mounted;
    }
    calib::RigInstallation& inst = rig.truth.installation;
    const auto angle = [&](std::string_view key, double& out_rad, double limit_deg) {
        double v = out_rad / units::kRadPerDeg;
        r.number(key, v, -limit_deg, limit_deg);
        out_rad = units::deg_to_rad(v);
    };
    angle("alpha_deg", inst.alpha_rad, 45.0);
    angle("gamma_deg", inst.gamma_rad, 45.0);
    angle("psi_deg", inst.psi_rad, 180.0);
    angle("tilt_zero_error_deg", inst.tilt_zero_error_rad, 45.0);
    const auto millimetres = [&](std::string_view key, Eigen::Vector3d& out_m) {
        Eigen::Vector3d mm = out_m * 1000.0;
        const toml::node* n = r.find(key);
        r.vector<3>(key, mm);
        if (n && (mm.array().abs() > 1000.0).any()) r.fail(*n, key, "each component must be within -1000..1000 mm");
        out_m = mm / 1000.0;
    };
    millimetres("t_mm", inst.t_m);
    millimetres("tilt_lever_arm_mm", inst.tilt_lever_arm_m);
    const toml::node* axis = r.find("tilt_axis");
    r.vector<3>("tilt_axis", inst.tilt_axis);
    if (axis && inst.tilt_axis.norm() < 1e-9) r.fail(*axis, "tilt_axis", "must not be the zero vector");
    inst.tilt_axis.normalize();
    r.vector<3>("pan_origin_m", rig.truth.placement.pan_origin_m);
    angle("pan_zero_yaw_deg", rig.truth.placement.pan_zero_yaw_rad, 360.0);
}

constexpr std::int64_t kMaxFaultMs = 3'600'000;  // as the control socket accepts

void read_schedule(TableReader& faults, std::string_view file, std::vector<ScheduledFault>& out) {
    const toml::node* n = faults.find("schedule");
    if (!n) return;
    const toml::array* arr = n->as_array();
    if (!arr || !arr->is_array_of_tables()) faults.fail(*n, "schedule", "expected [[faults.schedule]] tables");
    for (std::size_t i = 0; i < arr->size(); ++i) {
        const toml::table& t = *arr->get(i)->as_table();
        TableReader r(t, "faults.schedule[" + std::to_string(i) + "]", file);
        const auto require = [&](std::string_view key) {
            if (!t.get(key)) r.fail(t, key, "missing (every schedule entry needs at_ms, kind and duration_ms)");
        };
        require("at_ms");
        require("kind");
        require("duration_ms");
        ScheduledFault f;
        r.integer("at_ms", f.at_ms, 0, 864'000'000);  // up to 10 days after start-up
        int kind = 0;
        r.choice("kind", {"stall", "unplug", "hwfault", "freeze"}, kind);
        f.kind = static_cast<TimedFault>(kind);
        r.integer("duration_ms", f.duration_ms, 0, kMaxFaultMs);
        const toml::node* code = t.get("code");
        if (f.kind == TimedFault::hwfault) {
            if (!code) r.fail(t, "code", "missing (a hwfault entry needs a status code 21..97)");
            r.integer("code", f.code, 21, 97);
        } else if (code) {
            r.find("code");
            r.fail(*code, "code", "only a hwfault entry takes a code");
        }
        r.reject_unknown();
        out.push_back(f);
    }
}

void read_faults(TableReader& r, std::string_view file, InitialFaults& f) {
    r.number("corrupt_rate", f.corrupt_rate, 0.0, 1.0);
    r.number("drop_rate", f.drop_rate, 0.0, 1.0);
    r.boolean("trouble", f.trouble);
    r.number("corrupt_status_rate", f.corrupt_status_rate, 0.0, 1.0);
    r.number("corrupt_timestamp_rate", f.corrupt_timestamp_rate, 0.0, 1.0);
    r.number("corrupt_info_rate", f.corrupt_info_rate, 0.0, 1.0);
    r.number("truncate_rate", f.truncate_rate, 0.0, 1.0);
    r.number("missing_empty_line_rate", f.missing_empty_line_rate, 0.0, 1.0);
    r.boolean("intensity_quirk", f.intensity_quirk.enabled);
    r.number("intensity_quirk_max_span_per_cluster_deg", f.intensity_quirk.max_span_per_cluster_deg, 0.25, 360.0);
    read_status(r, "intensity_quirk_status", f.intensity_quirk.status);
    read_schedule(r, file, f.schedule);
}

void read_room(TableReader& r, Room& room) {
    r.vector<2>("min_xy_m", room.min_xy_m);
    r.vector<2>("max_xy_m", room.max_xy_m);
    r.number("height_m", room.height_m, 0.01, 1000.0);
    r.number("ceiling_tilt_deg", room.ceiling_tilt_deg, -45.0, 45.0);
    r.number("ceiling_tilt_axis_deg", room.ceiling_tilt_axis_deg, -360.0, 360.0);
    r.number("floor_reflectivity", room.floor_reflectivity, 0.0, 1.0);
    r.number("ceiling_reflectivity", room.ceiling_reflectivity, 0.0, 1.0);
    r.number("wall_reflectivity", room.wall_reflectivity, 0.0, 1.0);
}

void read_ptu_axis(TableReader& r, std::string_view axis, PtuAxisConfig& a) {
    const std::string x(axis);
    constexpr std::int64_t kBig = 100'000'000;
    r.number(x + "_resolution_arcsec", a.eighth_arcsec, 0.001, 3600.0);
    int mode = static_cast<int>(a.step_mode);
    r.choice(x + "_step_mode", {"full", "half", "quarter", "eighth", "auto"}, mode);
    a.step_mode = static_cast<ptu::StepMode>(mode);
    r.integer(x + "_min", a.min_counts, -kBig, kBig);
    r.integer(x + "_max", a.max_counts, -kBig, kBig);
    r.integer(x + "_user_min", a.user_min_counts, -kBig, kBig);
    r.integer(x + "_user_max", a.user_max_counts, -kBig, kBig);
    r.integer(x + "_max_speed", a.upper_speed, 1, kBig);
    r.integer(x + "_min_speed", a.lower_speed, 0, kBig);
    r.integer(x + "_speed", a.speed, 0, kBig);
    r.integer(x + "_acceleration", a.acceleration, 1, kBig);
    r.integer(x + "_base_speed", a.base_speed, 0, kBig);
    r.integer(x + "_reset_speed", a.reset_speed, 1, kBig);
    r.integer(x + "_reset_seek", a.reset_seek_counts, -kBig, kBig);
}

void read_ptu(TableReader& r, PtuSection& p) {
    r.boolean("enabled", p.enabled);
    r.string("tcp", p.tcp);
    r.number("truth_period_ms", p.truth_period_ms, 1.0, 60000.0);
    PtuConfig& d = p.device;
    r.number("baud", d.baud, 50.0, 1'000'000.0);
    read_ptu_axis(r, "pan", d.pan);
    read_ptu_axis(r, "tilt", d.tilt);
    int limits = static_cast<int>(d.limits);
    r.choice("limits", {"factory", "disabled", "user"}, limits);
    d.limits = static_cast<ptu::LimitMode>(limits);
    int wrap = static_cast<int>(d.wrap);
    r.choice("wrap", {"unbounded", "modulo", "symmetric", "int16"}, wrap);
    d.wrap = static_cast<PtuWrapMode>(wrap);
    r.boolean("pce_enforces_pan_limits", d.pce_enforces_pan_limits);
    r.boolean("po_from_target", d.po_from_target);
    r.boolean("echo", d.echo);
    r.boolean("tcp_echo", d.tcp_echo);
    for (const auto& [key, fb] : {std::pair{"feedback", &d.feedback}, std::pair{"tcp_feedback", &d.tcp_feedback}}) {
        bool verbose = *fb == ptu::Feedback::verbose;
        read_enum(r, key, {"terse", "verbose"}, verbose);
        *fb = verbose ? ptu::Feedback::verbose : ptu::Feedback::terse;
    }
    read_enum(r, "tcp_replies", {"whole", "paced"}, d.tcp_replies);
    read_enum(r, "banner_on", {"every_connect", "first_connect", "never"}, d.banner_on);
    read_enum(r, "pd_adds_to", {"desired", "current"}, d.pd_adds_to);
    r.number("power_up_text_delay_ms", d.power_up_text_delay_ms, 0.0, 600000.0);
    const auto lines = [&](std::string_view key, std::string& out) {
        const toml::node* n = r.find(key);
        if (!n) return;
        const toml::array* a = n->as_array();
        if (!a) r.fail(*n, key, "expected an array of strings (one per line)");
        std::string text;
        for (const toml::node& e : *a) {
            if (!e.is_string()) r.fail(e, key, "expected an array of strings (one per line)");
            for (const char c : e.as_string()->get())
                if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) > 0x7E)
                    r.fail(e, key, "only printable ASCII is allowed");
            text += e.as_string()->get() + "\r\n";
        }
        out = text;
    };
    lines("banner", d.banner);
    lines("power_up_text", d.power_up_text);
    r.string("version", d.version);
    r.string("unit_status", d.unit_status);
    r.string("network_info", d.network_info);
    r.string("acceleration_units", d.acceleration_units);
    r.number("latency_ms", d.latency_ms, 0.0, 10000.0);
    r.number("latency_jitter_ms", d.latency_jitter_ms, 0.0, 10000.0);
    r.number("encoder_quantum_counts", d.encoder_quantum_counts, 0.0, 1'000'000.0);
    if (r.find("seed")) p.seed_given = true;
    r.integer("seed", d.seed, 0, std::numeric_limits<std::int64_t>::max());
}

/// [scene]: the room and its boxes.
void read_scene(TableReader& scene, std::string_view file, SimConfig& cfg) {
    if (const toml::table* room = scene.table("room")) {
        TableReader r(*room, "scene.room", file);
        read_room(r, cfg.room);
        r.reject_unknown();
        if ((cfg.room.max_xy_m.array() <= cfg.room.min_xy_m.array()).any())
            r.fail(*room, "max_xy_m", "must exceed min_xy_m in x and y");
    }
    if (const toml::node* boxes = scene.find("box")) {
        const toml::array* arr = boxes->as_array();
        if (!arr || !arr->is_array_of_tables()) scene.fail(*boxes, "box", "expected [[scene.box]] tables");
        for (std::size_t i = 0; i < arr->size(); ++i) {
            const toml::table& bt = *arr->get(i)->as_table();
            TableReader r(bt, "scene.box[" + std::to_string(i) + "]", file);
            Box b;
            r.vector<3>("min_m", b.min_m);
            r.vector<3>("max_m", b.max_m);
            r.number("reflectivity", b.reflectivity, 0.0, 1.0);
            r.reject_unknown();
            if ((b.max_m.array() <= b.min_m.array()).any()) r.fail(bt, "max_m", "must exceed min_m on every axis");
            cfg.boxes.push_back(b);
        }
    }
}

/// Where the keys the cross-key checks point at were given (null: not given).
struct CrossKeyNodes {
    const toml::node* sensor = nullptr;
    const toml::node* scene = nullptr;
    const toml::node* rig = nullptr;
};

/// The checks across sections: the identity's geometry, the range's intensities, the sensor and
/// the rig's pan axis inside the room.
void check_cross_keys(const toml::table& root, std::string_view file, const SimConfig& cfg, const CrossKeyNodes& at) {
    const toml::node* sensor_node = at.sensor;
    const toml::node* scene_node = at.scene;
    const toml::node* rig_node = at.rig;
    if (const auto geometry = calib::ScanGeometry::from_pp(cfg.device.identity.pp); !geometry) {
        const std::string& err = geometry.error().message;
        const toml::node* dev = root.get("device");
        TableReader r(root, "", file);
        if (dev) r.fail(*dev, "device", err);
        throw ConfigFailure(std::string(file) + ": key 'device': " + err);
    }
    if (cfg.device.range.intensity_min > cfg.device.range.intensity_max) {
        TableReader r(root, "", file);
        const toml::node* range = root.get("range");
        if (range) r.fail(*range, "range.intensity_min", "must not exceed intensity_max");
    }
    const Scene scene(cfg.room, cfg.boxes);
    if (!scene.contains(cfg.sensor_pose.position_m)) {
        TableReader r(root, "", file);
        const std::string what = "the sensor is outside the room or inside a box";
        if (sensor_node) r.fail(*sensor_node, "sensor.position_m", what);
        if (scene_node) r.fail(*scene_node, "sensor.position_m", what);
        throw ConfigFailure(std::string(file) + ": key 'sensor.position_m': " + what);
    }
    if (cfg.rig.section_given && !scene.contains(cfg.rig.truth.placement.pan_origin_m)) {
        TableReader r(root, "", file);
        const toml::table& rig = *rig_node->as_table();
        const toml::node* origin = rig.get("pan_origin_m");
        r.fail(origin ? *origin : *rig_node, "rig.pan_origin_m", "the pan axis origin is outside the room or inside a box");
    }
}

SimConfig read_root(const toml::table& root, std::string_view file) {
    SimConfig cfg;
    TableReader top(root, "", file);
    top.integer("seed", cfg.device.seed, 0, std::numeric_limits<std::int64_t>::max());

    const auto section = [&](std::string_view key, auto&& body) {
        if (const toml::table* t = top.table(key)) {
            TableReader r(*t, std::string(key), file);
            body(r);
            r.reject_unknown();
        }
    };
    section("device", [&](TableReader& r) { read_device(r, cfg.device); });
    section("ptu", [&](TableReader& r) { read_ptu(r, cfg.ptu); });
    section("timing", [&](TableReader& r) { read_timing(r, cfg.device.timing); });
    section("protocol", [&](TableReader& r) { read_protocol(r, cfg.device.protocol); });
    section("range", [&](TableReader& r) { read_range(r, cfg.device.range); });
    section("faults", [&](TableReader& r) { read_faults(r, file, cfg.device.faults); });
    const toml::node* rig_node = root.get("rig");
    section("rig", [&](TableReader& r) { read_rig(r, cfg.rig); });
    cfg.rig.truth.installation.range_offset_m = cfg.device.range.range_offset_m;
    cfg.rig.truth.installation.latency_s = cfg.device.timing.stamp_latency_ms / 1000.0;
    Eigen::Vector3d position = cfg.sensor_pose.position_m;
    Eigen::Vector3d rpy_deg(90.0, 0.0, 0.0);
    const toml::node* sensor_node = nullptr;
    section("sensor", [&](TableReader& r) {
        cfg.rig.sensor_given = true;
        sensor_node = r.find("position_m");
        r.vector<3>("position_m", position);
        r.vector<3>("rpy_deg", rpy_deg);
    });
    cfg.sensor_pose = Pose::from_rpy_deg(position, rpy_deg);

    const toml::node* scene_node = root.get("scene");
    section("scene", [&](TableReader& scene) { read_scene(scene, file, cfg); });
    top.reject_unknown();
    check_cross_keys(root, file, cfg, {sensor_node, scene_node, rig_node});
    return cfg;
}

}  // namespace

Result<SimConfig> parse_config(std::string_view text, std::string_view source_name) {
    return config::parse_toml<SimConfig>(text, source_name, read_root);
}

Result<SimConfig> load_config(const std::string& path) {
    return config::read_config_file(path).and_then([&](const std::string& text) { return parse_config(text, path); });
}

}  // namespace r2d::sim
