// Speed of the calibration stages on one core (issue 4 item 9): one 360° sweep (720 scans ×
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
#include "r2d/sim/rig.hpp"
#include "r2d/sim/scene.hpp"

#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <functional>
#include <numbers>
#include <string>
#include <vector>

namespace {

using namespace r2d;
constexpr double kDeg = std::numbers::pi / 180.0;

double median_of(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    const std::size_t n = v.size();
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/// Median wall time of `reps` calls, seconds (one untimed warm-up call first).
double time_median_s(int reps, const std::function<void()>& f) {
    f();
    std::vector<double> t;
    for (int i = 0; i < reps; ++i) {
        const auto t0 = std::chrono::steady_clock::now();
        f();
        t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    return median_of(t);
}

}  // namespace

int main(int argc, char** argv) {
    CLI::App app{"Speed of the calibration stages on one 360° sweep, one core"};
    int reps = 7;
    int pipeline_reps = 3;
    double sigma_mm = 10.0;
    app.add_option("--reps", reps, "timed repetitions of the bias stage and the correction")->check(CLI::PositiveNumber);
    app.add_option("--pipeline-reps", pipeline_reps, "timed repetitions of each pipeline")->check(CLI::PositiveNumber);
    app.add_option("--sigma", sigma_mm, "range noise, mm");
    CLI11_PARSE(app, argc, argv);

    // calibration.md §3.1: 6 × 5 m, ceiling 2 m above the LIDAR, floor 1 m below; a 0.2° tilt.
    sim::Room room;
    room.min_xy_m = {-3.0, -2.5};
    room.max_xy_m = {3.0, 2.5};
    room.height_m = 3.0;
    room.ceiling_tilt_deg = 0.2;
    room.ceiling_tilt_axis_deg = 30.0;
    const sim::Scene scene(room, {});
    sim::SweepSpec spec;
    spec.rig.placement.pan_origin_m = {0.0, 0.0, 1.0};
    calib::RigInstallation& truth = spec.rig.installation;
    truth.alpha_rad = 3.0 * kDeg;
    truth.gamma_rad = 0.5 * kDeg;
    truth.t_m = {0.020, -0.015, 0.0};
    truth.range_offset_m = 0.010;
    spec.range.sigma_mm = sigma_mm;
    spec.pan_quantum_rad = calib::kPtuPanArcsecPerPosition / 3600.0 * kDeg;
    const calib::Sweep sweep = sim::synthesize_sweep(scene, spec);
    Eigen::Index valid = 0;
    for (Eigen::Index k = 0; k < sweep.ray_count(); ++k) valid += sweep.valid(k) ? 1 : 0;
    std::printf("one sweep: %lld scans × %lld steps = %lld rays (%lld valid), σ %.0f mm; one core\n",
                static_cast<long long>(sweep.scan_count()), static_cast<long long>(sweep.steps_per_scan()),
                static_cast<long long>(sweep.ray_count()), static_cast<long long>(valid), sigma_mm);

    const calib::RigInstallation zero{};
    bool bias_ok = false, paper_ok = false, joint_ok = false;
    const double bias_s = time_median_s(reps, [&] { bias_ok = calib::find_bias_angle(sweep).ok; });
    calib::PipelineOptions options;
    options.compute_metrics = false;
    const double paper_s = time_median_s(pipeline_reps, [&] {
        paper_ok = calib::run_pipeline(calib::Pipeline::paper, sweep, zero, options).result.ok;
    });
    const double joint_s = time_median_s(pipeline_reps, [&] {
        joint_ok = calib::run_pipeline(calib::Pipeline::joint, sweep, zero, options).result.ok;
    });
    options.compute_metrics = true;
    const double joint_metrics_s = time_median_s(1, [&] {
        (void)calib::run_pipeline(calib::Pipeline::joint, sweep, zero, options);
    });
    const calib::Corrector corrector(sweep.geometry, truth);
    Eigen::Matrix3Xd points(3, sweep.ray_count());
    const double correct_s = time_median_s(reps, [&] { corrector.correct_sweep(sweep, points); });
    const double mpoints = static_cast<double>(sweep.ray_count()) / correct_s / 1e6;

    // No verdict on the time of a stage whose result is not ok: a failure can be fast.
    const auto mark = [](bool pass, bool ok = true) { return !ok ? "no verdict (result not ok)" : pass ? "PASS" : "MISS"; };
    const auto ms = [](double s) {
        char b[32];
        std::snprintf(b, sizeof b, "%.1f ms", s * 1e3);
        return std::string(b);
    };
    std::printf("\n%-44s %-12s %-11s %s\n", "stage", "median", "target", "");
    std::printf("%-44s %-12s %-11s %s\n", "bias stage (find_bias_angle)", ms(bias_s).c_str(), "< 50 ms",
                mark(bias_s < 0.050, bias_ok));
    std::printf("%-44s %-12s %-11s %s\n", "paper pipeline (bias + Alismail)", ms(paper_s).c_str(), "< 3000 ms",
                mark(paper_s < 3.0, paper_ok));
    std::printf("%-44s %-12s %-11s %s\n", "joint pipeline", ms(joint_s).c_str(), "< 5000 ms",
                mark(joint_s < 5.0, joint_ok));
    std::printf("%-44s %-12s %-11s %s\n", "joint pipeline + quality metrics (1 run)", ms(joint_metrics_s).c_str(), "—",
                "");
    char rate[32];
    std::snprintf(rate, sizeof rate, "%.1f M/s", mpoints);
    std::printf("%-44s %-12s %-11s %s\n", "correction (Corrector::correct_sweep)", rate, ">= 20 M/s",
                mark(mpoints >= 20.0));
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
