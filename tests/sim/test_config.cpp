// The TOML configuration: the shipped room file, every section, and errors with positions.
#include "r2d/sim/config.hpp"
#include "r2d/sim/rig_truth.hpp"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <numbers>

using namespace r2d::sim;

namespace {
const ConfigError& error_of(const r2d::Result<SimConfig>& r) {
    REQUIRE_FALSE(r);
    return r.error();
}
const SimConfig& config_of(const r2d::Result<SimConfig>& r) {
    if (!r) FAIL(r.error().message);
    return *r;
}
/// One bad configuration "f.toml" and the start of the error it must give.
struct ErrorRow {
    const char* text;
    const char* expected;
};
void check_error_rows(std::initializer_list<ErrorRow> rows) {
    for (const ErrorRow& row : rows) {
        INFO(row.text);
        const auto result = parse_config(row.text, "f.toml");
        CHECK_THAT(error_of(result).message, Catch::StartsWith(row.expected));
    }
}
}  // namespace

TEST_CASE("the shipped room configuration loads", "[sim][config]") {
    const auto r = load_config(R2D_SOURCE_DIR "/config/sim/utm30lx-room.toml");
    const SimConfig& c = config_of(r);
    CHECK(c.room.max_xy_m.x() - c.room.min_xy_m.x() == 6.0);
    CHECK(c.room.max_xy_m.y() - c.room.min_xy_m.y() == 8.0);
    CHECK(c.room.height_m == 3.0);
    CHECK(c.boxes.size() == 2);
    CHECK(c.sensor_pose.position_m.z() == 1.0);
    // Rolled 90 deg: the sensor's y axis (the scan's left) points up.
    CHECK((c.sensor_pose.orientation * Eigen::Vector3d::UnitY()).z() == Approx(1.0));
    CHECK(c.device.identity.pp.amax == 1080);
    CHECK(c.device.range.sigma_mm == 10.0);
    CHECK(c.device.timing.reply_timing == ReplyTiming::immediate);
    CHECK(c.device.timing.scan_clock == ScanClock::true_time);
    CHECK(c.device.timing.scan_timer_phase_ms == 0.5);
}

TEST_CASE("every section is read", "[sim][config]") {
    const auto r = parse_config(R"(
seed = 99
[sensor]
position_m = [0, 0, 1.5]
rpy_deg = [0, 0, 90]
[scene.room]
min_xy_m = [-1, -2]
max_xy_m = [1, 2]
height_m = 2.5
ceiling_tilt_deg = 5
[[scene.box]]
min_m = [0.5, 0.5, 0]
max_m = [0.9, 0.9, 1]
reflectivity = 0.2
[range]
sigma_mm = 3
max_range_m = 20
[device]
serial = "H0902680"
afrt = 562
amax = 1100
[timing]
scan_period_ms = 25.05
timer_start_ms = 16777000
timestamp_reference = "rear"
reply_timing = "scan_grid"
scan_clock = "timer"
scan_timer_phase_ms = 0.25
[protocol]
tm_mode_status = "10"
ii_time_format = "scip4"
cluster_rule = "floor"
rt_supported = true
[faults]
corrupt_rate = 0.01
trouble = true
)",
                                "inline.toml");
    const SimConfig& c = config_of(r);
    CHECK(c.device.seed == 99);
    CHECK(c.room.height_m == 2.5);
    CHECK(c.room.ceiling_tilt_deg == 5);
    REQUIRE(c.boxes.size() == 1);
    CHECK(c.boxes[0].reflectivity == 0.2);
    CHECK(c.device.range.sigma_mm == 3);
    CHECK(c.device.identity.serial == "H0902680");
    CHECK(c.device.identity.pp.afrt == 562);
    CHECK(c.device.timing.scan_period_ms == 25.05);
    CHECK(c.device.timing.timer_start_ms == 16777000);
    CHECK(c.device.timing.timestamp_reference == TimestampReference::rear);
    CHECK(c.device.timing.reply_timing == ReplyTiming::scan_grid);
    CHECK(c.device.timing.scan_clock == ScanClock::timer);
    CHECK(c.device.timing.scan_timer_phase_ms == 0.25);
    CHECK(c.device.protocol.tm_mode_status.text() == "10");
    CHECK(c.device.protocol.ii_time_scip4);
    CHECK(c.device.protocol.cluster_floor);
    CHECK(c.device.protocol.rt_supported);
    CHECK(c.device.faults.corrupt_rate == 0.01);
    CHECK(c.device.faults.trouble);
    CHECK((c.sensor_pose.orientation * Eigen::Vector3d::UnitX()).y() == Approx(1.0));
}

TEST_CASE("the rig truth names the scan clock and its phase", "[sim][config]") {
    const auto r = parse_config("[timing]\nscan_clock = \"timer\"\nscan_timer_phase_ms = 0.75\n", "f.toml");
    const auto timing = nlohmann::json::parse(rig_truth_json(config_of(r), false, false)).at("timing");
    CHECK(timing.at("scan_clock") == "timer");
    CHECK(timing.at("scan_timer_phase_ms") == 0.75);
    const auto by_default = nlohmann::json::parse(rig_truth_json(SimConfig{}, false, false)).at("timing");
    CHECK(by_default.at("scan_clock") == "true");
}

TEST_CASE("configuration errors name file:line:column and the key", "[sim][config]") {
    check_error_rows({
        {"[timing]\nscan_period_msx = 25\n", "f.toml:2:1: key 'timing.scan_period_msx': unknown key"},
        {"colour = 1\n", "f.toml:1:1: key 'colour': unknown key"},
        {"[timing]\nscan_period_ms = \"fast\"\n", "f.toml:2:18: key 'timing.scan_period_ms': expected a number"},
        {"[range]\nsigma_mm = -1\n", "f.toml:2:12: key 'range.sigma_mm': value -1 is outside 0..10000"},
        {"[protocol]\nhs_status = \"0\"\n", "f.toml:2:13: key 'protocol.hs_status': expected a two-character status"},
        {"[timing]\nreply_timing = \"grid\"\n", "f.toml:2:16: key 'timing.reply_timing': expected one of \"immediate\" \"scan_grid\""},
        {"[timing]\nscan_clock = \"moon\"\n", "f.toml:2:14: key 'timing.scan_clock': expected one of \"true\" \"timer\""},
        {"[timing]\nscan_timer_phase_ms = 1.0\n", "f.toml:2:23: key 'timing.scan_timer_phase_ms': value 1 is outside 0..1: a phase within the millisecond must be below 1"},
        {"[timing]\nscan_timer_phase_ms = -0.1\n", "f.toml:2:23: key 'timing.scan_timer_phase_ms': value -0.1 is outside 0..1"},
        {"[timing]\nscan_timer_phase_ms = \"half\"\n", "f.toml:2:23: key 'timing.scan_timer_phase_ms': expected a number"},
        {"[protocol]\ncluster_rule = \"round\"\n", "f.toml:2:16: key 'protocol.cluster_rule': expected one of \"ceil\" \"floor\""},
        {"[sensor]\nposition_m = [1, 2]\n", "f.toml:2:14: key 'sensor.position_m': expected an array of 3 numbers"},
        {"[sensor]\nposition_m = [9, 0, 1]\n", "f.toml:2:14: key 'sensor.position_m': the sensor is outside the room"},
        {"[[scene.box]]\nmin_m = [0, 0, 0]\nmax_m = [1, 1, 1]\ncolour = 2\n", "f.toml:4:1: key 'scene.box[0].colour': unknown key"},
        {"[device]\namax = 2000\n", "f.toml:1:1: key 'device': AMAX-AMIN must be below ARES"},
        {"[timing]\ntimer_start_ms = 1.5\n", "f.toml:2:18: key 'timing.timer_start_ms': expected an integer"},
        {"[timing\n", "f.toml:1:"},
        {"seed = \n", "f.toml:1:"},
    });
    const auto missing = load_config("/nonexistent/x.toml");
    CHECK_THAT(error_of(missing).message,
               Catch::StartsWith("/nonexistent/x.toml: cannot open"));
}

TEST_CASE("the line faults, the intensity quirk and the fault schedule are read", "[sim][config]") {
    const auto r = parse_config(R"(
[faults]
corrupt_status_rate = 0.1
corrupt_timestamp_rate = 0.2
corrupt_info_rate = 0.3
truncate_rate = 0.04
missing_empty_line_rate = 0.05
intensity_quirk = true
intensity_quirk_max_span_per_cluster_deg = 190
intensity_quirk_status = "0E"
[[faults.schedule]]
at_ms = 2000
kind = "unplug"
duration_ms = 1500
[[faults.schedule]]
at_ms = 500
kind = "hwfault"
code = 55
duration_ms = 300
[[faults.schedule]]
at_ms = 0
kind = "stall"
duration_ms = 0
[[faults.schedule]]
at_ms = 9000
kind = "freeze"
duration_ms = 80
)",
                                "inline.toml");
    const InitialFaults& f = config_of(r).device.faults;
    CHECK(f.corrupt_status_rate == 0.1);
    CHECK(f.corrupt_timestamp_rate == 0.2);
    CHECK(f.corrupt_info_rate == 0.3);
    CHECK(f.truncate_rate == 0.04);
    CHECK(f.missing_empty_line_rate == 0.05);
    CHECK(f.intensity_quirk.enabled);
    CHECK(f.intensity_quirk.max_span_per_cluster_deg == 190.0);
    CHECK(f.intensity_quirk.status.text() == "0E");
    REQUIRE(f.schedule.size() == 4);  // in file order; the device sorts them
    CHECK(f.schedule[0].at_ms == 2000);
    CHECK(f.schedule[0].kind == TimedFault::unplug);
    CHECK(f.schedule[0].duration_ms == 1500);
    CHECK(f.schedule[1].kind == TimedFault::hwfault);
    CHECK(f.schedule[1].code == 55);
    CHECK(f.schedule[2].kind == TimedFault::stall);
    CHECK(f.schedule[3].kind == TimedFault::freeze);

    // The defaults: nothing on.
    const InitialFaults d = config_of(parse_config("", "empty.toml")).device.faults;
    CHECK(d.corrupt_status_rate == 0.0);
    CHECK(d.truncate_rate == 0.0);
    CHECK_FALSE(d.intensity_quirk.enabled);
    CHECK(d.intensity_quirk.max_span_per_cluster_deg == 95.0);
    CHECK(d.intensity_quirk.status.text() == "0A");
    CHECK(d.schedule.empty());
}

TEST_CASE("fault schedule and line fault errors name file:line:column and the key", "[sim][config]") {
    check_error_rows({
        {"[faults]\ntruncate_rate = 2\n", "f.toml:2:17: key 'faults.truncate_rate': value 2 is outside 0..1"},
        {"[faults]\nintensity_quirk = 1\n", "f.toml:2:19: key 'faults.intensity_quirk': expected true or false"},
        {"[faults]\nintensity_quirk_status = \"A\"\n", "f.toml:2:26: key 'faults.intensity_quirk_status': expected a two"},
        {"[faults]\nschedule = 3\n", "f.toml:2:12: key 'faults.schedule': expected [[faults.schedule]] tables"},
        {"[[faults.schedule]]\nat_ms = 1\nduration_ms = 5\n",
         "f.toml:1:1: key 'faults.schedule[0].kind': missing"},
        {"[[faults.schedule]]\nat_ms = 1\nkind = \"explode\"\nduration_ms = 5\n",
         "f.toml:3:8: key 'faults.schedule[0].kind': expected one of \"stall\" \"unplug\" \"hwfault\" \"freeze\""},
        {"[[faults.schedule]]\nat_ms = -1\nkind = \"stall\"\nduration_ms = 5\n",
         "f.toml:2:9: key 'faults.schedule[0].at_ms': value -1 is outside 0..864000000"},
        {"[[faults.schedule]]\nat_ms = 1\nkind = \"stall\"\nduration_ms = 3600001\n",
         "f.toml:4:15: key 'faults.schedule[0].duration_ms': value 3600001 is outside 0..3600000"},
        {"[[faults.schedule]]\nat_ms = 1\nkind = \"hwfault\"\nduration_ms = 5\n",
         "f.toml:1:1: key 'faults.schedule[0].code': missing"},
        {"[[faults.schedule]]\nat_ms = 1\nkind = \"hwfault\"\nduration_ms = 5\ncode = 98\n",
         "f.toml:5:8: key 'faults.schedule[0].code': value 98 is outside 21..97"},
        {"[[faults.schedule]]\nat_ms = 1\nkind = \"stall\"\nduration_ms = 5\ncode = 50\n",
         "f.toml:5:8: key 'faults.schedule[0].code': only a hwfault entry takes a code"},
        {"[[faults.schedule]]\nat_ms = 1\nkind = \"stall\"\nduration_ms = 5\n[[faults.schedule]]\nat_ms = 2\n"
         "kind = \"freeze\"\nduration_ms = 5\nwhen = 3\n",
         "f.toml:9:1: key 'faults.schedule[1].when': unknown key"},
    });
}

TEST_CASE("the rig section: installation, placement, and when the LIDAR is mounted", "[sim][config][rig]") {
    constexpr double kDeg = std::numbers::pi / 180.0;
    const SimConfig c = config_of(parse_config(R"(
[range]
offset_mm = 15
[timing]
stamp_latency_ms = 3.5
[rig]
alpha_deg = 3.75
gamma_deg = -0.5
psi_deg = 0.25
t_mm = [20, -10, 5]
tilt_lever_arm_mm = [0, 0, 60]
tilt_zero_error_deg = 0.3
tilt_axis = [0, -2, 0]
pan_origin_m = [0.5, -0.25, 1.2]
pan_zero_yaw_deg = 30
)", "rig.toml"));
    const r2d::calib::RigInstallation& in = c.rig.truth.installation;
    CHECK(in.alpha_rad == Approx(3.75 * kDeg));
    CHECK(in.gamma_rad == Approx(-0.5 * kDeg));
    CHECK(in.psi_rad == Approx(0.25 * kDeg));
    CHECK(in.t_m.isApprox(Eigen::Vector3d(0.020, -0.010, 0.005)));
    CHECK(in.tilt_lever_arm_m.isApprox(Eigen::Vector3d(0, 0, 0.060)));
    CHECK(in.tilt_zero_error_rad == Approx(0.3 * kDeg));
    CHECK(in.tilt_axis.isApprox(Eigen::Vector3d(0, -1, 0)));  // normalised
    CHECK(in.range_offset_m == Approx(0.015));                // from [range] offset_mm
    CHECK(in.latency_s == Approx(0.0035));                    // from [timing] stamp_latency_ms
    CHECK(c.device.range.range_offset_m == Approx(0.015));
    CHECK(c.device.timing.stamp_latency_ms == 3.5);
    CHECK(c.rig.truth.placement.pan_origin_m.isApprox(Eigen::Vector3d(0.5, -0.25, 1.2)));
    CHECK(c.rig.truth.placement.pan_zero_yaw_rad == Approx(30 * kDeg));
    // A [rig] section mounts the LIDAR whenever the PTU runs.
    CHECK(rig_mounted(c, true));
    CHECK_FALSE(rig_mounted(c, false));

    // Without [rig]: mounted when the PTU runs, unless [sensor] places the LIDAR.
    const SimConfig bare = config_of(parse_config("", "empty.toml"));
    CHECK(rig_mounted(bare, true));
    CHECK_FALSE(rig_mounted(bare, false));
    const SimConfig placed = config_of(parse_config("[sensor]\nposition_m = [0, 0, 1]\n", "s.toml"));
    CHECK_FALSE(rig_mounted(placed, true));
    const SimConfig forced = config_of(parse_config("[rig]\nmounted = false\n", "m.toml"));
    CHECK_FALSE(rig_mounted(forced, true));
    const SimConfig shipped = config_of(load_config(R2D_SOURCE_DIR "/config/sim/rig.toml"));
    CHECK(rig_mounted(shipped, shipped.ptu.enabled));
}

TEST_CASE("rig section errors name file:line:column and the key", "[sim][config][rig]") {
    check_error_rows({
        {"[rig]\nalpha_deg = 50\n", "f.toml:2:13: key 'rig.alpha_deg': value 50 is outside -45..45"},
        {"[rig]\nt_mm = [0, 0]\n", "f.toml:2:8: key 'rig.t_mm': expected an array of 3 numbers"},
        {"[rig]\nt_mm = [0, 2000, 0]\n", "f.toml:2:8: key 'rig.t_mm': each component must be within -1000..1000 mm"},
        {"[rig]\ntilt_axis = [0, 0, 0]\n", "f.toml:2:13: key 'rig.tilt_axis': must not be the zero vector"},
        {"[rig]\nmounted = 1\n", "f.toml:2:11: key 'rig.mounted': expected true or false"},
        {"[rig]\nbias_deg = 1\n", "f.toml:2:1: key 'rig.bias_deg': unknown key"},
        {"[rig]\npan_origin_m = [10, 0, 1]\n", "f.toml:2:16: key 'rig.pan_origin_m': the pan axis origin is outside the room"},
        {"[range]\noffset_mm = 2000\n", "f.toml:2:13: key 'range.offset_mm': value 2000 is outside -1000..1000"},
        {"[timing]\nstamp_latency_ms = \"late\"\n", "f.toml:2:20: key 'timing.stamp_latency_ms': expected a number"},
    });
}
