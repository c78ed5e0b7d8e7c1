// Correction throughput on one core (the target: ≥ 20 million points/s): correct_scan on a
// 1081-ray scan and correct_sweep on a 360° sweep of the §3.1 room, with a busy installation
// (latency on, so the sweep path includes the pan-rate term). Prints figures; never fails on time.
#include "r2d/calib/correction.hpp"
#include "r2d/sim/reference_scenes.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <numbers>
#include <vector>

using namespace r2d;
using Clock = std::chrono::steady_clock;

namespace {


// Median of `repeats` timings of `body`, seconds.
template <typename Body>
double median_seconds(int repeats, Body&& body) {
    std::vector<double> t;
    for (int i = 0; i < repeats; ++i) {
        const auto start = Clock::now();
        body();
        t.push_back(std::chrono::duration<double>(Clock::now() - start).count());
    }
    std::nth_element(t.begin(), t.begin() + repeats / 2, t.end());
    return t[static_cast<std::size_t>(repeats / 2)];
}

}  // namespace

int main() {
    const calib::Sweep sweep =
        sim::reference::sweep_of(sim::reference::analysis_room(), sim::reference::busy_installation(), 10.0);
    const calib::Corrector corrector(sweep.geometry, sim::reference::busy_installation());

    // correct_scan: every scan of the sweep in turn, 20 passes per timing.
    const Eigen::Index steps = sweep.steps_per_scan();
    Eigen::Matrix3Xd scan_points(3, steps);
    double checksum = 0.0;
    const int passes = 5;
    const double scan_s = median_seconds(7, [&] {
        for (int p = 0; p < passes; ++p)
            for (Eigen::Index s = 0; s < sweep.scan_count(); ++s) {
                corrector.correct_scan(sweep.range_m.segment(s * steps, steps), sweep.pan_rad.segment(s * steps, steps),
                                       0.0, scan_points);
                checksum += scan_points(2, 540);
            }
    });
    const double scan_points_total = static_cast<double>(passes) * static_cast<double>(sweep.ray_count());

    Eigen::Matrix3Xd sweep_points(3, sweep.ray_count());
    const double sweep_s = median_seconds(9, [&] {
        corrector.correct_sweep(sweep, sweep_points);
        checksum += sweep_points(2, 540);
    });

    std::printf("correction on one core, %lld scans x %lld steps (%lld rays), median of repeats\n",
                static_cast<long long>(sweep.scan_count()), static_cast<long long>(steps),
                static_cast<long long>(sweep.ray_count()));
    std::printf("  correct_scan   %8.1f Mpoints/s  (%.3f us per scan)\n", scan_points_total / scan_s / 1e6,
                scan_s / (passes * static_cast<double>(sweep.scan_count())) * 1e6);
    std::printf("  correct_sweep  %8.1f Mpoints/s  (%.2f ms per 360 deg sweep, latency term on)\n",
                static_cast<double>(sweep.ray_count()) / sweep_s / 1e6, sweep_s * 1e3);
    std::printf("  target         %8.1f Mpoints/s   (checksum %.3f)\n", 20.0, checksum);
    return 0;
}
