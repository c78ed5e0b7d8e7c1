// The timing offset δt recovered by the joint stage from sweeps whose pan changes speed: for each
// simulated stamp latency, the recovered δt, its error against the truth and its reported σ,
// over a few seeds, and the consistency of σ (mean and RMS of error/σ over every run). The room
// of calibration.md §3.1, the realistic installation, from the zero start. Figures only, no
// pass/fail.
//
//   calib_latency_bench [seeds=3] [sigma_mm=10] [speed_a_deg_s=20] [speed_b_deg_s=40]
//                       [travel_per_speed_deg=180] [latencies_ms=0,1,2,3,4,5] [max_points=default]
//
// speed_b = speed_a is the degenerate case: one constant speed, where δt is a gauge (reported,
// not solved).
#include "r2d/calib/joint.hpp"
#include "r2d/sim/reference_scenes.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <sstream>
#include <string>
#include <vector>

namespace {

using namespace r2d::calib;

std::vector<double> parse_list(const std::string& text) {
    std::vector<double> out;
    std::stringstream in(text);
    std::string item;
    while (std::getline(in, item, ',')) out.push_back(std::atof(item.c_str()));
    return out;
}

struct LatencyRun {
    bool ok = false;
    bool estimated = false;
    double value_ms = 0.0;
    double sigma_ms = 0.0;
    double seconds = 0.0;
};

struct BenchSetup {
    double sigma_mm = 10.0;
    std::vector<double> speeds_deg_s;
    double travel_deg = 180.0;
    JointOptions joint;
};

LatencyRun run_once(double latency_ms, std::uint64_t seed, const BenchSetup& setup) {
    RigInstallation truth = r2d::sim::reference::realistic_installation();
    truth.latency_s = latency_ms / 1000.0;
    const Sweep sweep = r2d::sim::reference::sweep_at_speeds(r2d::sim::reference::analysis_room(), truth,
                                                             setup.sigma_mm, seed, setup.speeds_deg_s, setup.travel_deg);
    const auto t0 = std::chrono::steady_clock::now();
    const JointResult jr = joint_calibrate(sweep, RigInstallation{}, setup.joint);
    LatencyRun r;
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    r.ok = jr.result.ok;
    const ParamEstimate& e = jr.result.estimate(Param::latency);
    r.estimated = e.estimated;
    r.value_ms = e.value * 1000.0;
    r.sigma_ms = e.sigma * 1000.0;
    if (!r.ok) std::printf("    seed %llu: failed: %s\n", static_cast<unsigned long long>(seed), jr.result.failure.c_str());
    return r;
}

}  // namespace

int main(int argc, char** argv) {
    std::setvbuf(stdout, nullptr, _IOLBF, 0);  // rows as they come, also into a file
    const int seeds = argc > 1 ? std::max(1, std::atoi(argv[1])) : 3;
    BenchSetup setup;
    setup.sigma_mm = argc > 2 ? std::atof(argv[2]) : 10.0;
    const double speed_a = argc > 3 ? std::atof(argv[3]) : 20.0;
    const double speed_b = argc > 4 ? std::atof(argv[4]) : 40.0;
    setup.speeds_deg_s = {speed_a, speed_b};
    setup.travel_deg = argc > 5 ? std::atof(argv[5]) : 180.0;
    const std::vector<double> latencies = parse_list(argc > 6 ? argv[6] : "0,1,2,3,4,5");
    if (argc > 7) setup.joint.max_points = std::atoi(argv[7]);
    std::printf("calib_latency_bench: %d seed(s), sigma %.1f mm, %.0f deg at %.1f deg/s then %.0f deg at %.1f deg/s, "
                "max_points %d\n",
                seeds, setup.sigma_mm, setup.travel_deg, speed_a, setup.travel_deg, speed_b, setup.joint.max_points);
    std::printf("  truth_ms  seed  recovered_ms  error_ms  sigma_ms  error/sigma  seconds\n");
    double sum_z = 0.0, sum_z2 = 0.0, worst_abs_ms = 0.0;
    int runs = 0, gauges = 0;
    for (double latency_ms : latencies)
        for (int s = 0; s < seeds; ++s) {
            const auto seed = static_cast<std::uint64_t>(100 + s);
            const LatencyRun r = run_once(latency_ms, seed, setup);
            if (!r.ok) continue;
            if (!r.estimated) {
                ++gauges;
                std::printf("  %8.3f  %4llu  not estimated (latency_gauge: one pan speed)  %7.2f\n", latency_ms,
                            static_cast<unsigned long long>(seed), r.seconds);
                continue;
            }
            const double err = r.value_ms - latency_ms;
            const double z = r.sigma_ms > 0.0 ? err / r.sigma_ms : 0.0;
            std::printf("  %8.3f  %4llu  %12.5f  %+8.5f  %8.5f  %+11.2f  %7.2f\n", latency_ms,
                        static_cast<unsigned long long>(seed), r.value_ms, err, r.sigma_ms, z, r.seconds);
            sum_z += z;
            sum_z2 += z * z;
            worst_abs_ms = std::max(worst_abs_ms, std::abs(err));
            ++runs;
        }
    if (runs > 0)
        std::printf("  %d runs: max |error| %.5f ms, error/sigma mean %+.2f RMS %.2f\n", runs, worst_abs_ms,
                    sum_z / runs, std::sqrt(sum_z2 / runs));
    if (gauges > 0) std::printf("  %d runs reported delta-t as a gauge\n", gauges);
    return 0;
}
