// The running rig's installation changed through the control socket (`rig set`, `rig show`):
// the timeline in RigPose, the request parser and its errors, and end to end in r2dsim: α is
// stepped by +1° mid-run, and every noiseless range re-projected through the installation in
// force at its own ray time lies on the room's planes, those before the change through the old
// α, those after through the new one (and not through the other).
#include "posix_client.hpp"

#include "support/scan_truth.hpp"
#include "support/sim_process.hpp"

#include "r2d/calib/rig_model.hpp"
#include "r2d/calib/scan_geometry.hpp"
#include "r2d/sim/config.hpp"
#include "r2d/sim/rig.hpp"
#include "r2d/sim/rig_control.hpp"
#include "r2d/sim/rig_truth.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <numbers>
#include <thread>

using namespace r2d::sim;
using namespace r2d::sim::test;
using r2d::test_support::SimProcess;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
constexpr double kArcsec = std::numbers::pi / (180.0 * 3600.0);
constexpr double kPanSpeedPositions = 3111.0;  // PS, positions/s: 20.0°/s at 23.142857"/position

nlohmann::json ok_json(const std::string& reply) {
    INFO(reply);
    REQUIRE(reply.rfind("ok {", 0) == 0);
    return nlohmann::json::parse(reply.substr(3));
}

Eigen::Vector3d vec3(const nlohmann::json& a) { return {a.at(0).get<double>(), a.at(1).get<double>(), a.at(2).get<double>()}; }

r2d::calib::RigInstallation installation_of(const nlohmann::json& in) {
    r2d::calib::RigInstallation inst;
    inst.alpha_rad = in.at("alpha_rad");
    inst.gamma_rad = in.at("gamma_rad");
    inst.psi_rad = in.at("psi_rad");
    inst.t_m = vec3(in.at("t_m"));
    inst.range_offset_m = in.at("range_offset_m");
    inst.latency_s = in.at("latency_s");
    inst.tilt_lever_arm_m = vec3(in.at("tilt_lever_arm_m"));
    inst.tilt_zero_error_rad = in.at("tilt_zero_error_rad");
    inst.tilt_axis = vec3(in.at("tilt_axis"));
    return inst;
}

struct PtuSample {
    std::int64_t sim_ns;
    double pan_rad, tilt_rad, pan_vel, tilt_vel;
};

// Linear interpolation of the PTU trajectory (exact at constant speed, all the test uses);
// nullopt outside the samples or where the pan is not at the commanded speed.
std::optional<double> pan_at(const std::vector<PtuSample>& s, double t_ns) {
    const auto it = std::upper_bound(s.begin(), s.end(), t_ns, [](double t, const PtuSample& p) { return t < static_cast<double>(p.sim_ns); });
    if (it == s.begin() || it == s.end()) return std::nullopt;
    const PtuSample& a = *(it - 1);
    const PtuSample& b = *it;
    if (a.pan_vel != kPanSpeedPositions || b.pan_vel != kPanSpeedPositions || a.tilt_vel != 0.0 || b.tilt_vel != 0.0)
        return std::nullopt;
    const double u = (t_ns - static_cast<double>(a.sim_ns)) / static_cast<double>(b.sim_ns - a.sim_ns);
    return a.pan_rad + u * (b.pan_rad - a.pan_rad);
}

std::string command(int fd, const std::string& cmd) {
    write_all(fd, cmd);
    return read_until(fd, "\r\n", 5000);
}

}  // namespace

TEST_CASE("RigPose: each beam goes through the installation in force at its own instant", "[sim][rig][rig_control]") {
    PtuDevice ptu(PtuConfig{}, 0);
    RigTruth truth;
    truth.installation.alpha_rad = 3.75 * kDeg;
    RigPose rig(ptu, truth);
    REQUIRE(rig.history().size() == 1);
    CHECK(rig.history()[0].from_ns == 0);

    r2d::calib::RigInstallation next = truth.installation;
    next.alpha_rad = 4.75 * kDeg;
    rig.set_installation(next, 1'000'000'000);
    CHECK(rig.truth().installation.alpha_rad == next.alpha_rad);
    CHECK(rig.installation_at(0).alpha_rad == truth.installation.alpha_rad);
    CHECK(rig.installation_at(999'999'999).alpha_rad == truth.installation.alpha_rad);
    CHECK(rig.installation_at(1'000'000'000).alpha_rad == next.alpha_rad);
    CHECK(rig.installation_at(-5).alpha_rad == truth.installation.alpha_rad);
    // The poses differ by exactly the change: the sensor turned 1° about its y axis.
    const Pose before = rig.pose_at(999'999'999);
    const Pose after = rig.pose_at(1'000'000'000);
    CHECK(before.orientation.angularDistance(after.orientation) == Approx(1.0 * kDeg).epsilon(1e-6));

    // Time does not run back: an earlier instant is moved up to the latest change; a second
    // change at the same instant replaces the first.
    r2d::calib::RigInstallation third = next;
    third.gamma_rad = 0.5 * kDeg;
    rig.set_installation(third, 500);
    REQUIRE(rig.history().size() == 2);
    CHECK(rig.history()[1].from_ns == 1'000'000'000);
    CHECK(rig.installation_at(1'000'000'000).gamma_rad == third.gamma_rad);
    rig.set_installation(next, 2'000'000'000);
    REQUIRE(rig.history().size() == 3);
    CHECK(rig.installation_at(1'500'000'000).gamma_rad == third.gamma_rad);
    CHECK(rig.installation_at(2'000'000'000).gamma_rad == next.gamma_rad);

    // Bounded: the oldest gives way, the next then covers from time 0.
    std::vector<RigChange> h{{0, truth.installation}};
    for (int i = 1; i <= 10; ++i) {
        r2d::calib::RigInstallation x = truth.installation;
        x.alpha_rad = i * kDeg;
        append_rig_change(h, x, i * 100, 4);
    }
    REQUIRE(h.size() == 4);
    CHECK(h.front().from_ns == 0);
    CHECK(h.front().installation.alpha_rad == Approx(7 * kDeg));
    CHECK(h.back().from_ns == 1000);
}

TEST_CASE("rig control requests: show, set, shorthand, several keys, and every bad request", "[sim][rig][rig_control]") {
    PtuDevice ptu(PtuConfig{}, 0);
    RigTruth truth;
    truth.installation.alpha_rad = 3.75 * kDeg;
    truth.installation.t_m = {0.012, -0.007, 0.040};
    RigPose rig(ptu, truth);

    const auto shown = ok_json(handle_rig_control_request("rig show", &rig, 5));
    CHECK(shown.at("from_ns") == 0);
    CHECK(shown.at("sim_ns") == 5);
    CHECK(shown.at("changes") == 0);
    CHECK(shown.at("installation").at("alpha_deg").get<double>() == Approx(3.75));
    CHECK(shown.at("installation").at("t_mm").at(0).get<double>() == Approx(12.0));

    const auto set = ok_json(handle_rig_control_request("rig set alpha_deg 4.75\r", &rig, 1000));
    CHECK(set.at("from_ns") == 1000);
    CHECK(set.at("changes") == 1);
    CHECK(set.at("installation").at("alpha_deg").get<double>() == Approx(4.75));
    CHECK(rig.installation_at(999).alpha_rad == Approx(3.75 * kDeg));
    CHECK(rig.installation_at(1000).alpha_rad == Approx(4.75 * kDeg));

    const auto shorthand = ok_json(handle_rig_control_request("rig gamma_deg -0.5", &rig, 2000));
    CHECK(shorthand.at("installation").at("gamma_deg").get<double>() == Approx(-0.5));
    CHECK(shorthand.at("installation").at("alpha_deg").get<double>() == Approx(4.75));  // kept

    const auto several = ok_json(handle_rig_control_request("rig set tx_mm 15 ty_mm -3.5 tz_mm 41 psi_deg 0.2", &rig, 3000));
    CHECK(several.at("changes") == 3);
    CHECK(rig.truth().installation.t_m.x() == Approx(0.015));
    CHECK(rig.truth().installation.t_m.y() == Approx(-0.0035));
    CHECK(rig.truth().installation.t_m.z() == Approx(0.041));
    CHECK(rig.truth().installation.psi_rad == Approx(0.2 * kDeg));
    CHECK(rig.installation_at(2999).t_m.x() == Approx(0.012));

    struct Bad {
        const char* line;
        const char* says;
    };
    const std::vector<Bad> bad = {
        {"rig", "expected 'rig show' or 'rig set KEY VALUE"},
        {"rig set", "expected 'rig show' or 'rig set KEY VALUE"},
        {"rig set alpha_deg", "expected 'rig show' or 'rig set KEY VALUE"},
        {"rig show now", "rig show takes no arguments"},
        {"rig set show 1", "unknown key 'show'"},
        {"rig set beta_deg 1", "unknown key 'beta_deg'"},
        {"rig set alpha_rad 0.1", "unknown key 'alpha_rad'"},
        {"rig set alpha_deg abc", "rig alpha_deg: expected a number, got 'abc'"},
        {"rig set alpha_deg 1.5x", "expected a number, got '1.5x'"},
        {"rig set alpha_deg nan", "expected a number, got 'nan'"},
        {"rig set alpha_deg inf", "expected a number, got 'inf'"},
        {"rig set alpha_deg 1e999", "expected a number, got '1e999'"},
        {"rig set alpha_deg 45.5", "rig alpha_deg: expected degrees -45..45, got '45.5'"},
        {"rig set alpha_deg -46", "expected degrees -45..45, got '-46'"},
        {"rig set gamma_deg 90", "expected degrees -45..45"},
        {"rig set psi_deg 181", "expected degrees -180..180"},
        {"rig set tx_mm 1000.5", "expected millimetres -1000..1000"},
        // One bad pair spoils the request: the good pair before it is not applied either.
        {"rig set alpha_deg 1 gamma_deg 99", "rig gamma_deg: expected degrees -45..45"},
        {"rig set alpha_deg 1 gamma_deg", "expected 'rig show' or 'rig set KEY VALUE"},
        {"ptu stats", "not a rig request"},
    };
    const r2d::calib::RigInstallation kept = rig.truth().installation;
    for (const Bad& b : bad) {
        INFO(b.line);
        const std::string reply = handle_rig_control_request(b.line, &rig, 4000);
        CHECK(reply.rfind("error: ", 0) == 0);
        CHECK(reply.find(b.says) != std::string::npos);
    }
    CHECK(rig.history().size() == 4);
    CHECK(rig.truth().installation.alpha_rad == kept.alpha_rad);
    CHECK(rig.truth().installation.gamma_rad == kept.gamma_rad);

    // Not mounted: every request is an error.
    CHECK(handle_rig_control_request("rig show", nullptr, 0).find("error: the LIDAR is not mounted") == 0);
    CHECK(handle_rig_control_request("rig set alpha_deg 1", nullptr, 0).find("error: the LIDAR is not mounted") == 0);

    // The hook sees the history the change would make, and a refusal leaves the rig unchanged.
    std::vector<RigChange> seen;
    const auto refused = handle_rig_control_request("rig set alpha_deg 2", &rig, 5000, [&](const std::vector<RigChange>& h) {
        seen = h;
        return std::string("cannot replace 'x': Read-only file system");
    });
    CHECK(refused == "error: rig: cannot replace 'x': Read-only file system; nothing changed");
    REQUIRE(seen.size() == 5);
    CHECK(seen.back().from_ns == 5000);
    CHECK(seen.back().installation.alpha_rad == Approx(2 * kDeg));
    CHECK(rig.history().size() == 4);
    CHECK(rig.truth().installation.alpha_rad == kept.alpha_rad);
    const auto accepted = handle_rig_control_request("rig set alpha_deg 2", &rig, 5000, [](const std::vector<RigChange>&) { return std::string(); });
    CHECK(ok_json(accepted).at("changes") == 4);

    CHECK(is_rig_request("  rig show"));
    CHECK_FALSE(is_rig_request("rigs show"));
    CHECK_FALSE(is_rig_request(""));
}

TEST_CASE("rig truth with a history: the latest installation, then every one with its instant", "[sim][rig][rig_control]") {
    SimConfig config;
    config.rig.truth.installation.alpha_rad = 3.75 * kDeg;
    const auto plain = nlohmann::json::parse(rig_truth_json(config, true, true));
    CHECK_FALSE(plain.contains("history"));
    CHECK(plain.at("installation").at("alpha_deg").get<double>() == Approx(3.75));
    std::vector<RigChange> history{{0, config.rig.truth.installation}};
    r2d::calib::RigInstallation next = config.rig.truth.installation;
    next.alpha_rad = 4.75 * kDeg;
    append_rig_change(history, next, 123'456'789, RigPose::kMaxHistory);
    const auto changed = nlohmann::json::parse(rig_truth_json(config, true, true, history));
    CHECK(changed.at("installation").at("alpha_deg").get<double>() == Approx(4.75));
    REQUIRE(changed.at("history").size() == 2);
    CHECK(changed.at("history")[0].at("from_ns") == 0);
    CHECK(changed.at("history")[0].at("installation").at("alpha_deg").get<double>() == Approx(3.75));
    CHECK(changed.at("history")[1].at("from_ns") == 123'456'789);
    CHECK(installation_of(changed.at("history")[1].at("installation")).alpha_rad == Approx(4.75 * kDeg));
}

TEST_CASE("r2dsim: a +1° step of α mid-run changes the beams from that instant on", "[sim][rig][rig_control][r2dsim]") {
    TempDir dir;
    const std::string ctl = dir.file("ctl"), scans = dir.file("scans.jsonl"), ptu = dir.file("ptu.jsonl"),
                      rig = dir.file("rig.json");
    SimProcess sim(R2DSIM_PATH, {"--config", R2D_SOURCE_DIR "/config/sim/rig.toml", "--tcp", "127.0.0.1:0", "--ptu-tcp",
                                 "127.0.0.1:0", "--control", ctl, "--scan-truth", scans, "--ptu-truth", ptu,
                                 "--rig-truth", rig, "--log-level", "warn"});
    const auto before_json = ok_json(sim.control("rig show"));
    const double alpha0_deg = before_json.at("installation").at("alpha_deg").get<double>();
    CHECK(alpha0_deg == Approx(3.75));  // config/sim/rig.toml
    CHECK(before_json.at("changes") == 0);

    const std::string ptu_port = sim.ready().field("ptu_tcp");
    Fd unit(tcp_connect(static_cast<std::uint16_t>(std::stoi(ptu_port.substr(ptu_port.rfind(':') + 1)))));
    REQUIRE(unit.fd >= 0);
    read_until(unit.fd, "Initializing...\r\n", 5000);
    CHECK(command(unit.fd, "ED ").find('*') != std::string::npos);
    for (const char* c : {"FT ", "PCE ", "CV ", "PS3111 "}) {
        INFO(c);
        const std::string reply = command(unit.fd, c);
        CHECK(reply.find('*') != std::string::npos);
        CHECK(reply.find('!') == std::string::npos);
    }
    // Full speed after 1.6 s at PA 2000; then about 1 s of scans on each side of the change.
    std::this_thread::sleep_for(std::chrono::milliseconds(1900));
    Fd lidar(tcp_connect(sim.ready().tcp_port));
    REQUIRE(lidar.fd >= 0);
    write_all(lidar.fd, "MD0000108000000\n");
    const auto drain_for = [&](std::chrono::milliseconds d) {
        const auto until = std::chrono::steady_clock::now() + d;
        while (std::chrono::steady_clock::now() < until) (void)read_once(lidar.fd, 50);
    };
    drain_for(std::chrono::milliseconds(1000));
    const auto changed = ok_json(sim.control("rig set alpha_deg " + std::to_string(alpha0_deg + 1.0)));
    const std::int64_t change_ns = changed.at("from_ns");
    CHECK(change_ns == changed.at("sim_ns").get<std::int64_t>());
    CHECK(changed.at("changes") == 1);
    CHECK(changed.at("installation").at("alpha_deg").get<double>() == Approx(alpha0_deg + 1.0));
    // Bad requests over the socket: an error, and nothing changes.
    for (const char* bad : {"rig set alpha_deg 46", "rig set alpha_deg -45.01", "rig set beta_deg 1",
                            "rig set alpha_deg one", "rig alpha_deg"}) {
        INFO(bad);
        CHECK(sim.control(bad).rfind("error: ", 0) == 0);
    }
    const auto after_json = ok_json(sim.control("rig show"));
    CHECK(after_json.at("changes") == 1);
    CHECK(after_json.at("from_ns") == change_ns);
    CHECK(after_json.at("installation").at("alpha_deg").get<double>() == Approx(alpha0_deg + 1.0));
    drain_for(std::chrono::milliseconds(1000));
    sim.stop();

    // The rewritten rig truth: the new installation, and the history with the change's instant.
    nlohmann::json truth;
    std::ifstream(rig) >> truth;
    REQUIRE(truth.at("format") == "r2dsim-rig-truth");
    CHECK(truth.at("installation").at("alpha_deg").get<double>() == Approx(alpha0_deg + 1.0));
    REQUIRE(truth.at("history").size() == 2);
    CHECK(truth.at("history")[1].at("from_ns") == change_ns);
    const r2d::calib::RigInstallation old_inst = installation_of(truth.at("history")[0].at("installation"));
    const r2d::calib::RigInstallation new_inst = installation_of(truth.at("history")[1].at("installation"));
    CHECK(old_inst.alpha_rad == Approx(alpha0_deg * kDeg));
    CHECK(new_inst.alpha_rad - old_inst.alpha_rad == Approx(1.0 * kDeg));
    CHECK(new_inst.gamma_rad == old_inst.gamma_rad);
    CHECK(new_inst.t_m == old_inst.t_m);

    Eigen::Isometry3d world_from_pan = Eigen::Isometry3d::Identity();
    world_from_pan.linear() =
        Eigen::AngleAxisd(truth.at("placement").at("pan_zero_yaw_rad").get<double>(), Eigen::Vector3d::UnitZ()).toRotationMatrix();
    world_from_pan.translation() = vec3(truth.at("placement").at("pan_origin_m"));
    std::vector<std::pair<Eigen::Vector3d, double>> planes;
    for (const auto& s : truth.at("scene").at("surfaces")) planes.emplace_back(vec3(s.at("normal")), s.at("offset_m").get<double>());
    REQUIRE(planes.size() == 6);
    const auto distance_to_room = [&](const Eigen::Vector3d& p) {
        double best = std::numeric_limits<double>::infinity();
        for (const auto& [n, d] : planes) best = std::min(best, std::abs(n.dot(p) - d));
        return best;
    };
    std::vector<PtuSample> traj;
    {
        std::ifstream f(ptu);
        std::string line;
        while (std::getline(f, line)) {
            const auto j = nlohmann::json::parse(line);
            traj.push_back({j.at("sim_ns"), j.at("pan_rad"), j.at("tilt_rad"), j.at("pan_vel_pos_per_s"), j.at("tilt_vel_pos_per_s")});
        }
    }
    const auto geometry = r2d::calib::ScanGeometry::utm30lx().with_scan_period_s(
        truth.at("timing").at("scan_period_ms").get<double>() / 1000.0);

    // Per scan, the worst distance to the room through the installation in force at each ray's
    // time ("truth") and through the other one ("swapped").
    int scans_before = 0, scans_after = 0, scans_straddling = 0;
    double worst_truth_m = 0.0;
    double least_swapped_before_m = 1e9, least_swapped_after_m = 1e9;
    for (const auto& s : r2d::test_support::read_truth_file(scans)) {
        const double t_first = static_cast<double>(s.step0_ns) + geometry.step_time_offset_s(s.start_step) * 1e9;
        const double t_last = static_cast<double>(s.step0_ns) + geometry.step_time_offset_s(s.end_step) * 1e9;
        if (!pan_at(traj, t_first) || !pan_at(traj, t_last)) continue;
        double scan_truth = 0.0, scan_swapped = 0.0;
        for (int step = s.start_step; step <= s.end_step; ++step) {
            const double range = s.truth_range_m[static_cast<std::size_t>(step - s.start_step)];
            if (!std::isfinite(range)) continue;
            const double t_ns = static_cast<double>(s.step0_ns) + geometry.step_time_offset_s(step) * 1e9;
            const double pan = *pan_at(traj, t_ns);
            const bool after = t_ns >= static_cast<double>(change_ns);
            const auto residual = [&](const r2d::calib::RigInstallation& inst) {
                return distance_to_room(world_from_pan * r2d::calib::point_in_pan(range, geometry.angle_rad(step), pan, 0.0, inst));
            };
            scan_truth = std::max(scan_truth, residual(after ? new_inst : old_inst));
            scan_swapped = std::max(scan_swapped, residual(after ? old_inst : new_inst));
        }
        worst_truth_m = std::max(worst_truth_m, scan_truth);
        if (t_last < static_cast<double>(change_ns)) {
            ++scans_before;
            least_swapped_before_m = std::min(least_swapped_before_m, scan_swapped);
        } else if (t_first >= static_cast<double>(change_ns)) {
            ++scans_after;
            least_swapped_after_m = std::min(least_swapped_after_m, scan_swapped);
        } else {
            ++scans_straddling;
        }
    }
    WARN("scans before the change " << scans_before << ", after " << scans_after << ", straddling " << scans_straddling
         << "; worst miss through the right α " << worst_truth_m << " m; least worst-ray miss through the wrong α: before "
         << least_swapped_before_m << " m, after " << least_swapped_after_m << " m");
    REQUIRE(scans_before >= 10);
    REQUIRE(scans_after >= 10);
    CHECK(scans_straddling <= 1);
    // Through the right installation every hit point is on a plane of the room (noiseless ranges,
    // exact trajectory: the residual is rounding).
    CHECK(worst_truth_m < 1e-6);
    // Through the wrong one, every scan misses by centimetres: 1° at the 2-3 m to the walls is
    // 3.5-5 cm along the fan, of which the oblique hits keep a large part off the planes.
    CHECK(least_swapped_before_m > 0.01);
    CHECK(least_swapped_after_m > 0.01);
}
