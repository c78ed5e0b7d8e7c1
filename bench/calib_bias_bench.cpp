// The bias stage (find_bias_angle: Algorithm 1 with the ceiling-tilt fix) on one synthetic 360°
// sweep of the calibration.md §3.1 room (720 scans × 1081 rays, σ 10 mm, α = 3.75°, ceiling tilted
// 0.3°), timed on one thread. Prints the median and best wall time over the runs and the estimate.
// Figures only, no pass/fail; the target is 50 ms per sweep. The thread CPU time is printed
// beside the wall time: on a shared machine the wall clock also counts other processes. The
// default options (ceiling tilt and range offset fitted, δρ = 12 mm in the rig) are timed, then
// the same with fit_range_offset off, to show what the extra unknowns cost.
//
//   calib_bias_bench [runs=20]
#include "r2d/calib/bias.hpp"
#include "r2d/common/units.hpp"
#include "r2d/sim/reference_scenes.hpp"

#include <time.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <numbers>
#include <vector>

int main(int argc, char** argv) {
    using namespace r2d;
    const int runs = argc > 1 ? std::max(1, std::atoi(argv[1])) : 20;
    const double sigma_mm = argc > 2 ? std::max(0.0, std::atof(argv[2])) : 10.0;

    const sim::Scene scene = sim::reference::analysis_room(0.3, 30.0);
    sim::SweepSpec spec;
    spec.rig.installation.alpha_rad = r2d::units::deg_to_rad(3.75);
    spec.rig.installation.range_offset_m = 0.012;
    spec.rig.placement.pan_origin_m = {0.0, 0.0, 1.0};
    spec.range.sigma_mm = sigma_mm;
    spec.seed = 7;
    const calib::Sweep sweep = sim::synthesize_sweep(scene, spec);

    // CPU time of this thread as well as wall time: on a shared machine the wall clock also
    // counts the time other processes hold the core.
    const auto thread_cpu_ms = [] {
        timespec ts{};
        clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
        return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
    };
    struct Variant {
        bool fit_range_offset;
        bool detect_change;
    };
    for (const Variant variant : {Variant{true, true}, Variant{false, true}, Variant{false, false}}) {
    const bool fit_range_offset = variant.fit_range_offset;
    calib::BiasOptions options;
    options.fit_range_offset = fit_range_offset;
    options.detect_change = variant.detect_change;
    std::vector<double> ms, cpu_ms;
    calib::BiasResult result;
    for (int i = 0; i < runs; ++i) {
        const double c0 = thread_cpu_ms();
        const auto t0 = std::chrono::steady_clock::now();
        result = calib::find_bias_angle(sweep, options);
        const auto t1 = std::chrono::steady_clock::now();
        cpu_ms.push_back(thread_cpu_ms() - c0);
        ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
    }
    std::sort(ms.begin(), ms.end());
    std::sort(cpu_ms.begin(), cpu_ms.end());
    std::printf("find_bias_angle on one 360 deg sweep (%lld scans, %lld rays), %d runs, fit_range_offset %s, change test %s\n",
                static_cast<long long>(sweep.scan_count()), static_cast<long long>(sweep.ray_count()), runs,
                fit_range_offset ? "on (default)" : "off", variant.detect_change ? "on (default)" : "off");
    std::printf("  wall: median %.2f ms   best %.2f ms   worst %.2f ms   (target < 50 ms)\n", ms[ms.size() / 2],
                ms.front(), ms.back());
    std::printf("  thread CPU: median %.2f ms   best %.2f ms\n", cpu_ms[cpu_ms.size() / 2], cpu_ms.front());
    std::printf("  ok %d  alpha %.5f deg (truth 3.75)  sigma %.5f deg  pairs front %d followed %d  recomputes %d\n",
                result.ok ? 1 : 0, result.alpha_rad * r2d::units::kDegPerRad, result.alpha_sigma_rad * r2d::units::kDegPerRad, result.front.pairs_used,
                result.followed.pairs_used, result.recomputes);
    std::printf("  LM iterations front %d followed %d\n", result.front.iterations, result.followed.iterations);
    std::printf("  ceiling tilt %.4f deg toward %.2f deg  alpha_front - alpha_followed %.5f deg  E2 %.2f mm (excess %.3f mm)\n",
                result.front.ceiling_tilt_rad * r2d::units::kDegPerRad, result.front.ceiling_tilt_azimuth_rad * r2d::units::kDegPerRad,
                result.alpha_front_minus_followed_rad * r2d::units::kDegPerRad, result.e2_m * 1000.0, result.e2_excess_m * 1000.0);
    std::printf("  delta rho %.3f mm (truth 12, %s)  sigma %.3f mm  ceiling height %.4f m\n",
                result.range_offset_m * 1000.0, fit_range_offset ? "fitted" : "held at 0",
                result.range_offset_sigma_m * 1000.0, result.front.ceiling_height_m);
    if (!result.ok) std::printf("  failure: %s\n", result.failure.c_str());
    }
    return 0;
}
