// Runtime of the Alismail stage and the joint stage on one synthetic 360° sweep (~780k rays) of
// the calibration.md §3.1 room, realistic installation, σ 10 mm: median and best seconds over a
// few runs, with the errors against the truth and the reported σ. Run it on an idle core
// (taskset -c 0). Figures only, no pass/fail.
//
//   calib_stage_bench [runs=5] [sigma_mm=10] [seed=1] [consistency_seeds=0] [joint_max_points=default]
//
// With consistency_seeds = N > 0 it also runs both stages on N more sweeps (seeds 100…) and
// prints, per parameter, the mean and RMS of (estimate − truth)/σ: a consistent σ gives a mean
// near 0 and an RMS near 1.
#include "r2d/calib/alismail.hpp"
#include "r2d/calib/joint.hpp"
#include "r2d/sim/reference_scenes.hpp"

#include <algorithm>
#include <cmath>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <numbers>
#include <vector>

namespace {

using namespace r2d::calib;

RigInstallation truth_installation() { return r2d::sim::reference::realistic_installation(); }

Sweep room_sweep(double sigma_mm, std::uint64_t seed) {
    return r2d::sim::reference::sweep_of(r2d::sim::reference::analysis_room(), truth_installation(), sigma_mm, seed);
}

double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0.0 : v[v.size() / 2];
}

void print_result(const char* label, const CalibrationResult& r) {
    std::printf("  %s: ok=%d iterations=%d %s\n", label, r.ok ? 1 : 0, r.iterations, r.failure.c_str());
    const RigInstallation truth = truth_installation();
    for (const ParamEstimate& e : r.params) {
        if (!e.estimated) {
            std::printf("    %-8s not estimated%s\n", std::string(name(e.param)).c_str(),
                        e.observable ? "" : " (unobservable)");
            continue;
        }
        const double s = display_scale(e.param);
        std::printf("    %-8s error %+10.5f %s  sigma %9.5f  (%.2f sigma)\n", std::string(name(e.param)).c_str(),
                    (e.value - get(truth, e.param)) * s, std::string(display_unit(e.param)).c_str(), e.sigma * s,
                    e.sigma > 0 ? (e.value - get(truth, e.param)) / e.sigma : 0.0);
    }
}

}  // namespace

int main(int argc, char** argv) {
    const int runs = argc > 1 ? std::max(1, std::atoi(argv[1])) : 5;
    const double sigma_mm = argc > 2 ? std::atof(argv[2]) : 10.0;
    const auto seed = static_cast<std::uint64_t>(argc > 3 ? std::atoll(argv[3]) : 1);
    const Sweep sweep = room_sweep(sigma_mm, seed);
    std::printf("calib_stage_bench: %lld rays (%lld scans), sigma %.1f mm, %d runs\n",
                static_cast<long long>(sweep.ray_count()), static_cast<long long>(sweep.scan_count()), sigma_mm, runs);

    // The paper's pipeline start for Alismail: α and δρ from the earlier stages, mount unknown.
    RigInstallation paper_start = truth_installation();
    paper_start.gamma_rad = 0.0;
    paper_start.t_m.setZero();
    // The joint stage from zero (α 3.75°, t 22 mm, δρ 15 mm of error).
    const RigInstallation zero{};

    JointOptions joint_options;
    if (argc > 5) joint_options.max_points = std::atoi(argv[5]);
    std::vector<double> t_alismail, t_joint;
    CalibrationResult last_alismail;
    JointResult last_joint;
    for (int i = 0; i < runs; ++i) {
        auto a0 = std::chrono::steady_clock::now();
        last_alismail = alismail_calibrate(sweep, paper_start);
        auto a1 = std::chrono::steady_clock::now();
        last_joint = joint_calibrate(sweep, zero, joint_options);
        auto a2 = std::chrono::steady_clock::now();
        t_alismail.push_back(std::chrono::duration<double>(a1 - a0).count());
        t_joint.push_back(std::chrono::duration<double>(a2 - a1).count());
    }
    std::printf("alismail_calibrate: median %.3f s, best %.3f s (target < 3 s)\n", median(t_alismail),
                *std::min_element(t_alismail.begin(), t_alismail.end()));
    print_result("alismail (gamma, tx, ty; alpha, drho at truth)", last_alismail);
    std::printf("joint_calibrate:    median %.3f s, best %.3f s (target < 5 s)\n", median(t_joint),
                *std::min_element(t_joint.begin(), t_joint.end()));
    print_result("joint (from zero)", last_joint.result);

    const int seeds = argc > 4 ? std::atoi(argv[4]) : 0;
    if (seeds > 0) {
        const RigInstallation truth = truth_installation();
        const Param ap[] = {Param::gamma, Param::tx, Param::ty};
        const Param jp[] = {Param::alpha, Param::gamma, Param::tx, Param::ty, Param::drho};
        double a_sum[3] = {}, a_sq[3] = {}, j_sum[5] = {}, j_sq[5] = {};
        int j_ok = 0, a_ok = 0;
        for (int s = 0; s < seeds; ++s) {
            const Sweep sw = room_sweep(sigma_mm, 100 + static_cast<std::uint64_t>(s));
            const CalibrationResult a = alismail_calibrate(sw, paper_start);
            const JointResult j = joint_calibrate(sw, zero, joint_options);
            a_ok += a.ok ? 1 : 0;
            j_ok += j.result.ok ? 1 : 0;
            for (int k = 0; k < 3; ++k) {
                const ParamEstimate& e = a.estimate(ap[k]);
                const double z = e.sigma > 0 ? (e.value - get(truth, ap[k])) / e.sigma : 0.0;
                a_sum[k] += z;
                a_sq[k] += z * z;
            }
            for (int k = 0; k < 5; ++k) {
                const ParamEstimate& e = j.result.estimate(jp[k]);
                const double z = e.sigma > 0 ? (e.value - get(truth, jp[k])) / e.sigma : 0.0;
                j_sum[k] += z;
                j_sq[k] += z * z;
            }
        }
        std::printf("consistency over %d seeds: alismail ok %d, joint ok %d; (error/sigma) mean, rms\n", seeds, a_ok,
                    j_ok);
        for (int k = 0; k < 3; ++k)
            std::printf("  alismail %-6s %+6.2f %5.2f\n", std::string(name(ap[k])).c_str(), a_sum[k] / seeds,
                        std::sqrt(a_sq[k] / seeds));
        for (int k = 0; k < 5; ++k)
            std::printf("  joint    %-6s %+6.2f %5.2f\n", std::string(name(jp[k])).c_str(), j_sum[k] / seeds,
                        std::sqrt(j_sq[k] / seeds));
    }
    return 0;
}
