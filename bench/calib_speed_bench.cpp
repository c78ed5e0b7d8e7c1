// Speed of the calibration stages on one core: one 360° sweep (720 scans ×
// 1081 rays, ~780k rays) of the calibration.md §3.1 room, synthesised in process, then the median
// wall time of the bias stage (find_bias_angle), the paper pipeline, the joint pipeline, and the
// correction throughput (Corrector::correct_sweep). Figures only: the marks compare them with the
// issue's targets, the process never fails on them.
//
//   calib_speed_bench [--reps 7] [--pipeline-reps 3] [--sigma 10]
#include "r2d/calib/bias.hpp"
#include "r2d/calib/correction.hpp"
#include "r2d/calib/pipeline.hpp"
#include "r2d/calib/rig_model.hpp"
#include "r2d/common/units.hpp"
#include "r2d/sim/reference_scenes.hpp"

#include "r2d/common/cli.hpp"

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cstdio>
#include <functional>
#include <numbers>
#include <string>
#include <vector>

namespace {

using namespace r2d;

double median_of(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    const std::size_t n = v.size();
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

double process_cpu_s() {
    timespec ts{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

/// Median wall time and median CPU time of this (single-threaded) process over `reps` calls,
/// seconds (one untimed warm-up call first). On a shared machine the wall time includes waiting
/// for a core; the CPU time is the one core's work.
struct Timing {
    double wall_s = 0.0;
    double cpu_s = 0.0;
};
Timing time_median(int reps, const std::function<void()>& f) {
    f();
    std::vector<double> wall, cpu;
    for (int i = 0; i < reps; ++i) {
        const auto t0 = std::chrono::steady_clock::now();
        const double c0 = process_cpu_s();
        f();
        cpu.push_back(process_cpu_s() - c0);
        wall.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    return {median_of(wall), median_of(cpu)};
}

}  // namespace

int main(int argc, char** argv) {
    r2d::cli::App app{"Speed of the calibration stages on one 360° sweep, one core"};
    int reps = 7;
    int pipeline_reps = 3;
    double sigma_mm = 10.0;
    app.add_option("--reps", reps, "timed repetitions of the bias stage and the correction")->check(r2d::cli::positive());
    app.add_option("--pipeline-reps", pipeline_reps, "timed repetitions of each pipeline")->check(r2d::cli::positive());
    app.add_option("--sigma", sigma_mm, "range noise, mm");
    if (const auto exit_code = app.parse(argc, argv)) return *exit_code;

    // calibration.md §3.1: 6 × 5 m, ceiling 2 m above the LIDAR, floor 1 m below; a 0.2° tilt.
    const sim::Scene scene = sim::reference::analysis_room(0.2, 30.0);
    sim::SweepSpec spec;
    spec.rig.placement.pan_origin_m = {0.0, 0.0, 1.0};
    calib::RigInstallation& truth = spec.rig.installation;
    truth.alpha_rad = units::deg_to_rad(3.0);
    truth.gamma_rad = units::deg_to_rad(0.5);
    truth.t_m = {0.020, -0.015, 0.0};
    truth.range_offset_m = 0.010;
    spec.range.sigma_mm = sigma_mm;
    spec.pan_quantum_rad = units::arcsec_to_rad(calib::kPtuPanArcsecPerPosition);
    const calib::Sweep sweep = sim::synthesize_sweep(scene, spec);
    Eigen::Index valid = 0;
    for (Eigen::Index k = 0; k < sweep.ray_count(); ++k) valid += sweep.valid(k) ? 1 : 0;
    std::printf("one sweep: %lld scans × %lld steps = %lld rays (%lld valid), σ %.0f mm; one core\n",
                static_cast<long long>(sweep.scan_count()), static_cast<long long>(sweep.steps_per_scan()),
                static_cast<long long>(sweep.ray_count()), static_cast<long long>(valid), sigma_mm);

    const calib::RigInstallation zero{};
    bool bias_ok = false, paper_ok = false, joint_ok = false;
    const Timing bias = time_median(reps, [&] { bias_ok = calib::find_bias_angle(sweep).ok; });
    calib::PipelineOptions options;
    options.compute_metrics = false;
    const Timing paper = time_median(pipeline_reps, [&] {
        paper_ok = calib::run_pipeline(calib::Pipeline::paper, sweep, zero, options).result.ok;
    });
    const Timing joint = time_median(pipeline_reps, [&] {
        joint_ok = calib::run_pipeline(calib::Pipeline::joint, sweep, zero, options).result.ok;
    });
    options.compute_metrics = true;
    const Timing joint_metrics =
        time_median(1, [&] { (void)calib::run_pipeline(calib::Pipeline::joint, sweep, zero, options); });
    const calib::Corrector corrector(sweep.geometry, truth);
    Eigen::Matrix3Xd points(3, sweep.ray_count());
    const Timing correct = time_median(reps, [&] { corrector.correct_sweep(sweep, points); });
    const double rays = static_cast<double>(sweep.ray_count());

    // No verdict on the time of a stage whose result is not ok: a failure can be fast.
    const auto mark = [](bool pass, bool ok = true) { return !ok ? "no verdict (not ok)" : pass ? "PASS" : "MISS"; };
    const auto ms = [](double s) {
        char b[32];
        std::snprintf(b, sizeof b, "%.1f ms", s * 1e3);
        return std::string(b);
    };
    std::printf("\n%-42s %-11s %-11s %-11s %-20s %s\n", "stage", "wall", "CPU", "target", "wall", "CPU");
    const auto row = [&](const char* stage, const Timing& t, double target_s, const char* target, bool ok) {
        std::printf("%-42s %-11s %-11s %-11s %-20s %s\n", stage, ms(t.wall_s).c_str(), ms(t.cpu_s).c_str(), target,
                    mark(t.wall_s < target_s, ok), mark(t.cpu_s < target_s, ok));
    };
    row("bias stage (find_bias_angle)", bias, 0.050, "< 50 ms", bias_ok);
    row("paper pipeline (bias + Alismail)", paper, 3.0, "< 3000 ms", paper_ok);
    row("joint pipeline", joint, 5.0, "< 5000 ms", joint_ok);
    std::printf("%-42s %-11s %-11s %s\n", "joint pipeline + quality metrics (1 run)", ms(joint_metrics.wall_s).c_str(),
                ms(joint_metrics.cpu_s).c_str(), "—");
    char wall_rate[32], cpu_rate[32];
    std::snprintf(wall_rate, sizeof wall_rate, "%.1f M/s", rays / correct.wall_s / 1e6);
    std::snprintf(cpu_rate, sizeof cpu_rate, "%.1f M/s", rays / correct.cpu_s / 1e6);
    std::printf("%-42s %-11s %-11s %-11s %-20s %s\n", "correction (Corrector::correct_sweep)", wall_rate, cpu_rate,
                ">= 20 M/s", mark(rays / correct.wall_s / 1e6 >= 20.0), mark(rays / correct.cpu_s / 1e6 >= 20.0));
    // The machine is shared: the load says how much the medians are inflated.
    if (std::FILE* f = std::fopen("/proc/loadavg", "r")) {
        double load1 = 0;
        if (std::fscanf(f, "%lf", &load1) == 1) std::printf("load average (1 min) at the end: %.2f\n", load1);
        std::fclose(f);
    }
    std::printf("(medians of %d / %d timed repetitions after one warm-up; load on the machine inflates them)\n", reps,
                pipeline_reps);
    return 0;
}
