// The rig inside r2dsim, end to end: the UTM-30LX mounted on the PTU through a busy installation
// in a room with a tilted ceiling, the PTU commanded over TCP to tilt and then pan at a known
// speed, the LIDAR streaming over TCP. From the three truth files (scan truth, PTU trajectory, rig
// truth) every noiseless range is re-projected through calib's forward model at its own ray time:
// the points lie on the room's planes, and the skew inside each scan is the commanded pan speed.
#include "posix_client.hpp"

#include "support/child_process.hpp"
#include "support/scan_truth.hpp"
#include "support/sim_process.hpp"

#include "r2d/calib/rig_model.hpp"
#include "r2d/calib/scan_geometry.hpp"
#include "r2d/calib/sweep_file.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <numbers>

using namespace r2d::sim::test;
using r2d::test_support::SimProcess;

namespace {

constexpr double kPanSpeedPositions = 3111.0;  // PS, positions/s: 20.0°/s at 23.142857"/position
constexpr double kArcsec = std::numbers::pi / (180.0 * 3600.0);

Eigen::Vector3d vec3(const nlohmann::json& a) { return {a.at(0).get<double>(), a.at(1).get<double>(), a.at(2).get<double>()}; }

struct PtuSample {
    std::int64_t sim_ns;
    double pan_rad, tilt_rad, pan_vel, tilt_vel;
};

struct Plane {
    Eigen::Vector3d normal;
    double offset_m;
};

// Linear interpolation of the PTU trajectory at `t_ns` (exact while both axes move at constant
// speed, which is all the test uses); nullopt outside the samples or across a speed change.
std::optional<std::pair<double, double>> pan_tilt_at(const std::vector<PtuSample>& s, double t_ns) {
    const auto it = std::upper_bound(s.begin(), s.end(), t_ns, [](double t, const PtuSample& p) { return t < static_cast<double>(p.sim_ns); });
    if (it == s.begin() || it == s.end()) return std::nullopt;
    const PtuSample& a = *(it - 1);
    const PtuSample& b = *it;
    if (a.pan_vel != kPanSpeedPositions || b.pan_vel != kPanSpeedPositions || a.tilt_vel != 0.0 || b.tilt_vel != 0.0)
        return std::nullopt;
    const double u = (t_ns - static_cast<double>(a.sim_ns)) / static_cast<double>(b.sim_ns - a.sim_ns);
    return std::make_pair(a.pan_rad + u * (b.pan_rad - a.pan_rad), a.tilt_rad + u * (b.tilt_rad - a.tilt_rad));
}

std::string command(int fd, const std::string& cmd) {
    write_all(fd, cmd);
    return read_until(fd, "\r\n", 5000);
}

}  // namespace

TEST_CASE("r2dsim rig: every ray is cast from the PTU's pose at its own instant", "[sim][rig][r2dsim]") {
    TempDir dir;
    const std::string config = dir.file("rig.toml"), scans = dir.file("scans.jsonl"), ptu = dir.file("ptu.jsonl"),
                      rig = dir.file("rig.json");
    {
        std::ofstream out(config);
        out << R"(seed = 3
[range]
sigma_mm = 10
offset_mm = 15
[timing]
stamp_latency_ms = 2.5
[rig]
alpha_deg = 3.75
gamma_deg = 0.4
psi_deg = 0.2
t_mm = [20, -10, 30]
tilt_lever_arm_mm = [0, 5, 60]
tilt_zero_error_deg = 0.3
pan_origin_m = [0.3, -0.2, 1.1]
pan_zero_yaw_deg = 15
[scene.room]
min_xy_m = [-3.0, -2.5]
max_xy_m = [3.0, 2.5]
height_m = 3.0
ceiling_tilt_deg = 0.4
ceiling_tilt_axis_deg = 30
)";
    }
    SimProcess sim(R2DSIM_PATH, {"--config", config, "--tcp", "127.0.0.1:0", "--ptu-tcp", "127.0.0.1:0", "--scan-truth",
                                 scans, "--ptu-truth", ptu, "--rig-truth", rig, "--log-level", "warn"});
    Fd unit(tcp_connect(sim.ready().port("ptu_tcp")));
    REQUIRE(unit.fd >= 0);
    read_until(unit.fd, "Initializing...\r\n", 5000);
    CHECK(command(unit.fd, "ED ").find('*') != std::string::npos);
    for (const char* c : {"FT ", "PCE ", "TP-500 ", "A ", "CV ", "PS3111 "}) {
        INFO(c);
        const std::string reply = command(unit.fd, c);
        CHECK(reply.find('*') != std::string::npos);
        CHECK(reply.find('!') == std::string::npos);
    }
    // 3111 positions/s at 2000 positions/s²: full speed after 1.6 s. Then 1.5 s of scans.
    std::this_thread::sleep_for(std::chrono::milliseconds(1900));
    Fd lidar(tcp_connect(sim.ready().tcp_port));
    REQUIRE(lidar.fd >= 0);
    write_all(lidar.fd, "MD0000108000000\n");
    const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(1500);
    while (std::chrono::steady_clock::now() < until) (void)read_once(lidar.fd, 100);
    sim.stop();

    // The truths.
    nlohmann::json truth;
    std::ifstream(rig) >> truth;
    REQUIRE(truth.at("format") == "r2dsim-rig-truth");
    REQUIRE(truth.at("mounted") == true);
    r2d::calib::RigInstallation inst;
    const auto& in = truth.at("installation");
    inst.alpha_rad = in.at("alpha_rad");
    inst.gamma_rad = in.at("gamma_rad");
    inst.psi_rad = in.at("psi_rad");
    inst.t_m = vec3(in.at("t_m"));
    inst.range_offset_m = in.at("range_offset_m");
    inst.latency_s = in.at("latency_s");
    inst.tilt_lever_arm_m = vec3(in.at("tilt_lever_arm_m"));
    inst.tilt_zero_error_rad = in.at("tilt_zero_error_rad");
    inst.tilt_axis = vec3(in.at("tilt_axis"));
    CHECK(in.at("alpha_deg").get<double>() == Approx(3.75));
    CHECK(inst.range_offset_m == Approx(0.015));
    CHECK(inst.latency_s == Approx(0.0025));
    Eigen::Isometry3d world_from_pan = Eigen::Isometry3d::Identity();
    world_from_pan.linear() =
        Eigen::AngleAxisd(truth.at("placement").at("pan_zero_yaw_rad").get<double>(), Eigen::Vector3d::UnitZ()).toRotationMatrix();
    world_from_pan.translation() = vec3(truth.at("placement").at("pan_origin_m"));
    std::vector<Plane> planes;
    for (const auto& s : truth.at("scene").at("surfaces")) planes.push_back({vec3(s.at("normal")), s.at("offset_m")});
    REQUIRE(planes.size() == 6);
    const double period_s = truth.at("timing").at("scan_period_ms").get<double>() / 1000.0;

    std::vector<PtuSample> traj;
    {
        std::ifstream f(ptu);
        std::string line;
        while (std::getline(f, line)) {
            const auto j = nlohmann::json::parse(line);
            traj.push_back({j.at("sim_ns"), j.at("pan_rad"), j.at("tilt_rad"), j.at("pan_vel_pos_per_s"), j.at("tilt_vel_pos_per_s")});
        }
    }
    REQUIRE(traj.size() > 400);
    CHECK(traj.back().tilt_rad == Approx(-500 * 11.571429 * kArcsec));

    const auto lidar_scans = r2d::test_support::read_truth_file(scans);
    REQUIRE(lidar_scans.size() >= 20);
    const auto geometry = r2d::calib::ScanGeometry::utm30lx().with_scan_period_s(period_s);
    const auto distance_to_room = [&](const Eigen::Vector3d& p_world) {
        double best = std::numeric_limits<double>::infinity();
        for (const Plane& pl : planes) best = std::min(best, std::abs(pl.normal.dot(p_world) - pl.offset_m));
        return best;
    };

    // Re-project: with the pan at each ray's own time, and (for contrast) with one pan per scan.
    // `skew_scale` scales the pan motion inside the scan: 1 is the truth.
    const auto scan_residual = [&](const r2d::test_support::TruthScan& s, double skew_scale, double& worst_m) -> int {
        const auto at0 = pan_tilt_at(traj, static_cast<double>(s.step0_ns));
        const auto at1 = pan_tilt_at(traj, static_cast<double>(s.step0_ns) + geometry.step_time_offset_s(1080) * 1e9);
        if (!at0 || !at1) return 0;
        int used = 0;
        for (int step = s.start_step; step <= s.end_step; ++step) {
            const double range = s.truth_range_m[static_cast<std::size_t>(step - s.start_step)];
            if (!std::isfinite(range)) continue;
            const double t_ns = static_cast<double>(s.step0_ns) + geometry.step_time_offset_s(step) * 1e9;
            const auto pt = pan_tilt_at(traj, t_ns);
            const double pan = at0->first + skew_scale * (pt->first - at0->first);
            const Eigen::Vector3d p = world_from_pan * r2d::calib::point_in_pan(range, geometry.angle_rad(step), pan, pt->second, inst);
            worst_m = std::max(worst_m, distance_to_room(p));
            ++used;
        }
        return used;
    };
    double worst_m = 0.0, worst_unskewed_m = 0.0;
    int rays = 0, scans_used = 0;
    for (const auto& s : lidar_scans) {
        const int n = scan_residual(s, 1.0, worst_m);
        if (n == 0) continue;
        (void)scan_residual(s, 0.0, worst_unskewed_m);
        rays += n;
        ++scans_used;
    }
    INFO("scans " << scans_used << ", rays " << rays);
    REQUIRE(scans_used >= 20);
    CHECK(worst_m < 1e-6);  // every hit point on a plane of the room
    // One pan angle per scan misses the walls by up to ω·T·(3/4)·range ≈ 0.375°·3 m ≈ 2 cm.
    CHECK(worst_unskewed_m > 0.005);

    // The skew is the commanded speed: the pan rate inside each scan that puts its points on the
    // planes, found by a golden-section search over 0..2× the commanded rate.
    const double commanded = kPanSpeedPositions * 23.142857 * kArcsec;
    int fitted = 0;
    for (const auto& s : lidar_scans) {
        const auto cost = [&](double scale) {
            double worst = 0.0;
            return scan_residual(s, scale, worst) > 0 ? worst : -1.0;
        };
        if (cost(1.0) < 0.0) continue;
        double lo = 0.0, hi = 2.0;
        const double g = (std::sqrt(5.0) - 1.0) / 2.0;
        for (int i = 0; i < 60; ++i) {
            const double a = hi - g * (hi - lo), b = lo + g * (hi - lo);
            if (cost(a) < cost(b)) hi = b;
            else lo = a;
        }
        const double rate = commanded * (lo + hi) / 2.0;
        CHECK(rate == Approx(commanded).epsilon(1e-4));
        if (++fitted == 5) break;
    }
    CHECK(fitted == 5);
}

TEST_CASE("r2dsim sweep writes a synthetic sweep file with its truth", "[sim][rig][r2dsim]") {
    using r2d::test_support::run_program;
    TempDir dir;
    const std::string out = dir.file("sweep.r2dsweep");
    const auto ok = run_program(R2DSIM_PATH, {"sweep", "--config", R2D_SOURCE_DIR "/config/sim/rig.toml", "--out", out,
                                              "--travel-deg", "20", "--seed", "5"},
                                std::chrono::seconds(60));
    INFO(ok.stderr_text);
    REQUIRE(ok.status == r2d::test_support::ExitStatus::exited(0));
    CHECK(ok.stdout_text.find("40 scans") != std::string::npos);  // 20° at 0.5° per scan
    std::ifstream in(out, std::ios::binary);
    const r2d::calib::SweepReadResult read = r2d::calib::read_sweep(in);
    REQUIRE(read.error.empty());
    REQUIRE(read.sweep);
    const r2d::calib::Sweep& sweep = *read.sweep;
    CHECK(sweep.scan_count() == 40);
    REQUIRE(read.meta.truth);
    CHECK(read.meta.truth->alpha_rad * 180 / std::numbers::pi == Approx(3.75));
    CHECK(read.meta.truth->range_offset_m == Approx(0.008));
    // The pan angle is the encoder's: whole positions of 23.142857".
    const double quantum = 23.142857 * kArcsec;
    for (Eigen::Index k = 0; k < sweep.ray_count(); k += 997) {
        const double positions = sweep.pan_rad[k] / quantum;
        CHECK(std::abs(positions - std::round(positions)) < 1e-6);
    }

    // Bad requests: a zero speed (usage, 2); an unwritable file (1).
    const auto zero = run_program(R2DSIM_PATH, {"sweep", "--out", out, "--speed-deg", "0"});
    CHECK(zero.status == r2d::test_support::ExitStatus::exited(2));
    CHECK(zero.stderr_text.find("--speed-deg") != std::string::npos);
    const auto unwritable = run_program(R2DSIM_PATH, {"sweep", "--out", dir.file("no/such/dir/x"), "--travel-deg", "5"});
    CHECK(unwritable.status == r2d::test_support::ExitStatus::exited(1));
    CHECK(unwritable.stderr_text.find("cannot create") != std::string::npos);
    const auto bad_config = run_program(R2DSIM_PATH, {"sweep", "--out", out, "--config", dir.file("missing.toml")});
    CHECK(bad_config.status == r2d::test_support::ExitStatus::exited(2));
}
