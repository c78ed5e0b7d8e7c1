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

#include <sys/resource.h>
#include <time.h>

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
        scan.timing_settled = true;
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
    double p50_us, p99_us, max_us, max_boundary_us;  ///< wall clock
    double cpu_p50_us, cpu_p99_us, cpu_max_us;       ///< this thread's CPU time (no preemption)
    double minor_faults_per_scan;
};

double thread_cpu_us() {
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) * 1e6 + static_cast<double>(ts.tv_nsec) * 1e-3;
}

long minor_faults() {
    rusage u{};
    getrusage(RUSAGE_THREAD, &u);
    return u.ru_minflt;
}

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
    // The daemon hands halves and sweeps to other threads; their memory is released there, so the
    // bench releases them outside the timed call.
    std::vector<daemon::CloudFramePtr> handed_halves;
    std::shared_ptr<const calib::Sweep> handed_sweep;
    sinks.on_half_sweep = [&](daemon::CloudFramePtr f) {
        ++halves;
        boundary = true;
        handed_halves.push_back(std::move(f));
    };
    sinks.on_sweep = [&](std::shared_ptr<const calib::Sweep> s, const daemon::SweepInfo&) {
        ++sweeps;
        handed_sweep = std::move(s);
    };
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
    std::vector<double> us, cpu_us;
    std::vector<double> boundary_us;
    us.reserve(scans.size());
    cpu_us.reserve(scans.size());
    long faults = 0;
    for (const auto& scan : scans) {
        // The PTU driver has the polls up to the scan's arrival (~20 ms after its last ray).
        for (; next_poll_ns <= scan.host_step0_ns + 40'000'000; next_poll_ns += 20'000'000)
            model.add({next_poll_ns, std::llround(truth(next_poll_ns) / rad_per_count), 2'000'000});
        boundary = false;
        const long f0 = minor_faults();
        const double c0 = thread_cpu_us();
        const auto t0 = std::chrono::steady_clock::now();
        pipeline.on_scan(scan, model_pan ? model_at : truth_at, tilt_rad);
        const auto t1 = std::chrono::steady_clock::now();
        cpu_us.push_back(thread_cpu_us() - c0);
        faults += minor_faults() - f0;
        handed_halves.clear();
        handed_sweep.reset();
        const double dt = std::chrono::duration<double, std::micro>(t1 - t0).count();
        us.push_back(dt);
        if (boundary) boundary_us.push_back(dt);
    }
    if (frames == 0 || (options.assemble_sweeps && sweeps == 0)) std::fprintf(stderr, "warning: nothing published\n");
    std::sort(us.begin(), us.end());
    std::sort(cpu_us.begin(), cpu_us.end());
    const auto q = [](const std::vector<double>& v, double f) {
        return v[static_cast<std::size_t>(f * static_cast<double>(v.size() - 1))];
    };
    return {q(us, 0.5),
            q(us, 0.99),
            us.back(),
            boundary_us.empty() ? 0.0 : *std::max_element(boundary_us.begin(), boundary_us.end()),
            q(cpu_us, 0.5),
            q(cpu_us, 0.99),
            cpu_us.back(),
            static_cast<double>(faults) / static_cast<double>(scans.size())};
}

}  // namespace

int main(int argc, char** argv) {
    const int repeats = argc > 1 ? std::max(1, std::atoi(argv[1])) : 3;
    sim::SweepSpec spec;
    spec.rig.installation = sim::reference::busy_installation();
    spec.range.sigma_mm = 10.0;
    spec.tilt_rad = sim::reference::deg(-3.75);
    spec.travel_rad = 6.1 * 2.0 * std::numbers::pi;  // six complete sweeps
    const calib::Sweep sweep = sim::synthesize_sweep(sim::reference::analysis_room(), spec);
    const std::vector<utm30lx::Scan> scans = scans_of(sweep);
    std::printf("capture_bench: %zu scans of %d rays (20 deg/s: 6 sweeps), %d repeats, one core\n", scans.size(),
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
    daemon::CaptureOptions recycled;
    recycled.recycle_buffers = true;
    configs.push_back({"full, half-frame buffers recycled", recycled, true});
    daemon::CaptureOptions small_pages;
    small_pages.huge_pages = false;
    configs.push_back({"full, no huge-page advice", small_pages, true});
    daemon::CaptureOptions halves_only;
    halves_only.assemble_sweeps = false;
    configs.push_back({"scan and half frames, no calib::Sweep", halves_only, true});
    daemon::CaptureOptions scans_only;
    scans_only.assemble_sweeps = false;
    scans_only.publish_half_sweeps = false;
    configs.push_back({"scan frames only", scans_only, true});
    configs.push_back({"full, pan_at free (truth, no model fit)", {}, false});
    // Warm-up (first-touch of the allocator's memory, caches), not reported.
    (void)run(scans, spec.rig.installation, spec.tilt_rad, spec.pan_speed_rad_per_s, configs[0].options, true);
    for (const auto& c : configs) {
        for (int r = 0; r < repeats; ++r) {
            const Figures f = run(scans, spec.rig.installation, spec.tilt_rad, spec.pan_speed_rad_per_s, c.options,
                                  c.model_pan);
            std::printf("  %-52s wall p50 %6.1f p99 %7.1f max %7.1f (half/sweep end %7.1f) | cpu p50 %6.1f p99 %6.1f "
                        "max %7.1f us | %4.1f page faults/scan\n",
                        c.name, f.p50_us, f.p99_us, f.max_us, f.max_boundary_us, f.cpu_p50_us, f.cpu_p99_us,
                        f.cpu_max_us, f.minor_faults_per_scan);
        }
    }
    return 0;
}
