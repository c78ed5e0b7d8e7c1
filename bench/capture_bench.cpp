// CapturePipeline::on_scan per scan (1081 rays) on one core: the pan model's evaluations, the
// deskew, the correction, the scan frame, the half-sweep and raw-sweep assembly. Scans come from
// an in-process synthesised sweep of the §3.1 room (20°/s, 10 mm noise), the pan from the PTU
// driver's own PanModel fed with 20 ms polls of quantised counts, as in the daemon. Prints µs per
// scan (p50, p99, max) for a few configurations; the max includes the scans that finish a half
// or a sweep. Figures only: it never fails on time.
#include "r2d/daemon/capture.hpp"
#include "r2d/ptu_d48e/pan_model.hpp"
#include "r2d/sim/reference_scenes.hpp"
#include "r2d/sim/rig.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <numbers>
#include <string>
#include <vector>

using namespace r2d;

namespace {

constexpr std::int64_t kBaseNs = 1'000'000'000'000;

std::vector<utm30lx::Scan> scans_of(const calib::Sweep& sweep) {
    auto geometry = std::make_shared<const calib::ScanGeometry>(sweep.geometry);
    std::vector<utm30lx::Scan> out;
    for (Eigen::Index s = 0; s < sweep.scan_count(); ++s) {
        utm30lx::Scan scan;
        scan.seq = sweep.scans[static_cast<std::size_t>(s)].seq;
        scan.connection = 1;
        const double stamp_s = sweep.scans[static_cast<std::size_t>(s)].stamp_s;
        scan.sensor_stamp_ms = 1000 + static_cast<std::uint64_t>(std::llround(stamp_s * 1000.0));
        scan.host_step0_ns = kBaseNs + std::llround(stamp_s * 1e9);
        scan.step_period_ns = sweep.geometry.step_period_s() * 1e9;
        scan.start_step = 0;
        scan.end_step = 1080;
        scan.geometry = geometry;
        for (std::int32_t step = 0; step <= 1080; ++step) {
            const Eigen::Index k = sweep.index(s, step);
            const double r = sweep.range_m[k];
            scan.ranges_mm.push_back(std::isnan(r) ? 1u : static_cast<std::uint32_t>(std::llround(r * 1000.0)));
            scan.intensities.push_back(sweep.intensity[k]);
        }
        out.push_back(std::move(scan));
    }
    return out;
}

struct Figures {
    double p50_us, p99_us, max_us, max_boundary_us;
};

Figures run(const std::vector<utm30lx::Scan>& scans, const calib::RigInstallation& installation, double tilt_rad,
            double speed_rad_per_s, daemon::CaptureOptions options, bool model_pan) {
    ptu_d48e::PanModel model;
    const double rad_per_count = model.options().rad_per_count;
    std::int64_t next_poll_ns = kBaseNs - 500'000'000;
    const auto truth = [&](std::int64_t t_ns) { return speed_rad_per_s * static_cast<double>(t_ns - kBaseNs) * 1e-9; };

    std::size_t frames = 0, halves = 0, sweeps = 0;
    bool boundary = false;
    daemon::CapturePipeline::Sinks sinks;
    sinks.on_scan_frame = [&](daemon::CloudFramePtr f) { frames += f->points.empty() ? 0 : 1; };
    sinks.on_half_sweep = [&](daemon::CloudFramePtr) {
        ++halves;
        boundary = true;
    };
    sinks.on_sweep = [&](std::shared_ptr<const calib::Sweep>, const daemon::SweepInfo&) { ++sweeps; };
    daemon::CapturePipeline pipeline(options, sinks);
    pipeline.set_installation(installation, 1);

    const daemon::PanAt model_at = [&](std::int64_t t) { return model.at(t); };
    const daemon::PanAt truth_at = [&](std::int64_t t) -> std::optional<ptu_d48e::PanEstimate> {
        ptu_d48e::PanEstimate e;
        e.unwrapped_rad = truth(t);
        e.angle_rad = ptu_d48e::wrap_pi(e.unwrapped_rad);
        e.sigma_rad = 1e-4;
        e.rate_rad_per_s = speed_rad_per_s;
        return e;
    };
    std::vector<double> us;
    std::vector<double> boundary_us;
    us.reserve(scans.size());
    for (const auto& scan : scans) {
        // The PTU driver has the polls up to the scan's arrival (~20 ms after its last ray).
        for (; next_poll_ns <= scan.host_step0_ns + 40'000'000; next_poll_ns += 20'000'000)
            model.add({next_poll_ns, std::llround(truth(next_poll_ns) / rad_per_count), 2'000'000});
        boundary = false;
        const auto t0 = std::chrono::steady_clock::now();
        pipeline.on_scan(scan, model_pan ? model_at : truth_at, tilt_rad);
        const auto t1 = std::chrono::steady_clock::now();
        const double dt = std::chrono::duration<double, std::micro>(t1 - t0).count();
        us.push_back(dt);
        if (boundary) boundary_us.push_back(dt);
    }
    if (frames == 0 || (options.assemble_sweeps && sweeps == 0)) std::fprintf(stderr, "warning: nothing published\n");
    std::vector<double> sorted = us;
    std::sort(sorted.begin(), sorted.end());
    const auto q = [&](double f) { return sorted[static_cast<std::size_t>(f * static_cast<double>(sorted.size() - 1))]; };
    return {q(0.5), q(0.99), sorted.back(), boundary_us.empty() ? 0.0 : *std::max_element(boundary_us.begin(), boundary_us.end())};
}

}  // namespace

int main(int argc, char** argv) {
    const int repeats = argc > 1 ? std::max(1, std::atoi(argv[1])) : 3;
    sim::SweepSpec spec;
    spec.rig.installation = sim::reference::busy_installation();
    spec.range.sigma_mm = 10.0;
    spec.tilt_rad = sim::reference::deg(-3.75);
    spec.travel_rad = 3.1 * 2.0 * std::numbers::pi;  // three complete sweeps
    const calib::Sweep sweep = sim::synthesize_sweep(sim::reference::analysis_room(), spec);
    const std::vector<utm30lx::Scan> scans = scans_of(sweep);
    std::printf("capture_bench: %zu scans of %d rays (20 deg/s: 3 sweeps), %d repeats, one core\n", scans.size(),
                1081, repeats);
    struct Config {
        const char* name;
        daemon::CaptureOptions options;
        bool model_pan;
    };
    std::vector<Config> configs;
    configs.push_back({"full (PTU model, halves, sweep, interpolation check)", {}, true});
    daemon::CaptureOptions no_check;
    no_check.check_pan_interpolation = false;
    configs.push_back({"no interpolation check (3 pan_at per scan)", no_check, true});
    daemon::CaptureOptions scans_only;
    scans_only.assemble_sweeps = false;
    scans_only.publish_half_sweeps = false;
    configs.push_back({"scan frames only", scans_only, true});
    configs.push_back({"full, pan_at free (truth, no model fit)", {}, false});
    for (const auto& c : configs) {
        for (int r = 0; r < repeats; ++r) {
            const Figures f = run(scans, spec.rig.installation, spec.tilt_rad, spec.pan_speed_rad_per_s, c.options,
                                  c.model_pan);
            std::printf("  %-55s  p50 %7.1f us  p99 %7.1f us  max %7.1f us  (max at a half/sweep end %7.1f us)\n",
                        c.name, f.p50_us, f.p99_us, f.max_us, f.max_boundary_us);
        }
    }
    return 0;
}
