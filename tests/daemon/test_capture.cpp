// The capture pipeline against the simulator's truth: a synthesised sweep of the §3.1 room
// (sim/rig.hpp, the same forward model and range model r2dsim uses) turned back into the
// UTM-30LX driver's Scans, with a PanAt from the true pan trajectory. Noiseless ranges, so the
// only error left in a corrected point is the sensor's 1 mm range quantisation (±0.5 mm along
// the ray, hence ≤ 0.5 mm from the plane it hit) plus float rounding of the published coordinates.
#include "daemon_test_util.hpp"

#include "r2d/calib/sweep_file.hpp"
#include "r2d/daemon/capture.hpp"
#include "r2d/ptu_d48e/pan_model.hpp"
#include "r2d/sim/reference_scenes.hpp"
#include "r2d/sim/rig.hpp"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <numbers>
#include <random>

using namespace r2d;
using daemon::CaptureOptions;
using daemon::CapturePipeline;
using daemon::CloudFramePtr;
using daemon::CloudKind;
using daemon::IncompleteReason;
using daemon::SweepHalf;
using daemon::SweepInfo;
using sim::reference::deg;

namespace {

constexpr std::int64_t kBaseNs = 5'000'000'000'000;  // the host clock when the synthetic stream starts
constexpr double kQuantisationM = 0.5e-3;            // half of the 1 mm range quantum
// Coordinates are published as float: half an ulp at 4 m is 2.4e-7 m per coordinate.
constexpr double kFloatM = 1e-6;
constexpr double kPanSigmaRad = 1e-5;                // what the truth PanAt reports as its σ

struct Stream {
    calib::Sweep truth;                 // the synthesised sweep (epoch 0)
    std::vector<utm30lx::Scan> scans;
    double speed_rad_per_s = 0.0;
    double pan_start_rad = 0.0;
    calib::RigInstallation installation;
    double tilt_rad = 0.0;
};

// 21°/s: 0.525° per scan, so neither 180° nor 360° of travel falls on a scan (no ties at the
// half boundaries): the first followed scan is 343, the next sweep starts at scan 686.
constexpr double kSpeedDeg = 21.0;
constexpr std::size_t kScansPerSweep = 686;
constexpr std::size_t kFirstFollowed = 343;

std::vector<utm30lx::Scan> scans_of(const calib::Sweep& sweep, std::uint64_t connection = 1) {
    auto geometry = std::make_shared<const calib::ScanGeometry>(sweep.geometry);
    std::vector<utm30lx::Scan> out;
    for (Eigen::Index s = 0; s < sweep.scan_count(); ++s) {
        utm30lx::Scan scan;
        scan.seq = sweep.scans[static_cast<std::size_t>(s)].seq;
        scan.connection = connection;
        const double stamp_s = sweep.scans[static_cast<std::size_t>(s)].stamp_s;
        scan.sensor_stamp_ms = 1000 + static_cast<std::uint64_t>(std::llround(stamp_s * 1000.0));
        scan.sensor_stamp_raw_ms = static_cast<std::uint32_t>(scan.sensor_stamp_ms & 0xffffff);
        scan.host_step0_ns = kBaseNs + std::llround(stamp_s * 1e9);
        scan.timing_settled = true;
        scan.host_receive_ns = scan.host_step0_ns + 20'000'000;
        scan.step_period_ns = sweep.geometry.step_period_s() * 1e9;
        scan.start_step = static_cast<std::uint16_t>(sweep.geometry.first_step());
        scan.end_step = static_cast<std::uint16_t>(sweep.geometry.last_step());
        scan.cluster = 1;
        scan.geometry = geometry;
        for (std::int32_t step = sweep.geometry.first_step(); step <= sweep.geometry.last_step(); ++step) {
            const Eigen::Index k = sweep.index(s, step);
            const double r = sweep.range_m[k];
            scan.ranges_mm.push_back(std::isnan(r) ? 1u : static_cast<std::uint32_t>(std::llround(r * 1000.0)));
            scan.intensities.push_back(sweep.intensity[k]);
        }
        out.push_back(std::move(scan));
    }
    return out;
}

Stream make_stream(double speed_deg, double turns, const calib::RigInstallation& installation, double tilt_rad) {
    Stream st;
    sim::SweepSpec spec;
    spec.rig.installation = installation;
    spec.rig.placement.pan_origin_m = {0.0, 0.0, 1.0};
    spec.range.sigma_mm = 0.0;
    spec.pan_speed_rad_per_s = deg(speed_deg);
    spec.pan_start_rad = deg(10.0);
    spec.travel_rad = turns * 2.0 * std::numbers::pi;
    spec.tilt_rad = tilt_rad;
    spec.pan_sigma_rad = 0.0;
    st.truth = sim::synthesize_sweep(sim::reference::analysis_room(), spec);
    st.scans = scans_of(st.truth);
    st.speed_rad_per_s = spec.pan_speed_rad_per_s;
    st.pan_start_rad = spec.pan_start_rad;
    st.installation = installation;
    st.tilt_rad = tilt_rad;
    return st;
}

double truth_pan_at(const Stream& st, std::int64_t host_ns) {
    return st.pan_start_rad + st.speed_rad_per_s * static_cast<double>(host_ns - kBaseNs) * 1e-9;
}

daemon::PanAt truth_pan(const Stream& st) {
    return [&st](std::int64_t host_ns) -> std::optional<ptu_d48e::PanEstimate> {
        ptu_d48e::PanEstimate e;
        e.unwrapped_rad = truth_pan_at(st, host_ns);
        e.angle_rad = ptu_d48e::wrap_pi(e.unwrapped_rad);
        e.sigma_rad = kPanSigmaRad;
        e.rate_rad_per_s = st.speed_rad_per_s;
        e.degree = 1;
        return e;
    };
}

const Stream& forward_stream() {
    static const Stream st = make_stream(kSpeedDeg, 2.05, sim::reference::busy_installation(), deg(-3.0));
    return st;
}
const Stream& backward_stream() {
    static const Stream st = make_stream(-kSpeedDeg, 1.1, sim::reference::busy_installation(), deg(-3.0));
    return st;
}

// Distance of a pan-frame point to the nearest surface of the analysis room (rig at (0, 0, 1)).
double room_distance_m(double x, double y, double z) {
    const double zw = z + 1.0;
    return std::min({std::abs(x + 3.0), std::abs(x - 3.0), std::abs(y + 2.5), std::abs(y - 2.5), std::abs(zw),
                     std::abs(zw - 3.0)});
}

struct FrameMeta {
    CloudKind kind;
    std::uint64_t sweep_id;
    SweepHalf half;
    bool complete;
    std::string reason;
    std::uint64_t first_scan, last_scan;
    std::size_t points;
    bool calibration_changed;
    std::uint64_t calibration_version;
    std::int64_t received_ns;
    double tilt_rad;
    daemon::TiltSource tilt_source;
};

struct Collector {
    std::vector<FrameMeta> scans, halves;
    std::vector<CloudFramePtr> half_frames;
    std::vector<std::pair<std::shared_ptr<const calib::Sweep>, SweepInfo>> sweeps;
    std::vector<SweepInfo> incomplete;
    double max_room_distance_m = 0.0;
    std::size_t keep_half_frames = 0;  // the first N half frames are kept (the rest recycle)
    bool measure = false;

    static FrameMeta meta(const daemon::CloudFrame& f) {
        return {f.kind, f.sweep_id, f.half, f.complete, f.incomplete_reason, f.first_scan, f.last_scan,
                f.points.size(), f.calibration_changed, f.calibration_version, f.received_ns, f.tilt_rad, f.tilt_source};
    }
    CapturePipeline::Sinks sinks() {
        CapturePipeline::Sinks s;
        s.on_scan_frame = [this](CloudFramePtr f) {
            scans.push_back(meta(*f));
            if (measure)
                for (const auto& p : f->points)
                    max_room_distance_m = std::max(max_room_distance_m, room_distance_m(p.x_m, p.y_m, p.z_m));
        };
        s.on_half_sweep = [this](CloudFramePtr f) {
            halves.push_back(meta(*f));
            if (half_frames.size() < keep_half_frames) half_frames.push_back(f);
        };
        s.on_sweep = [this](std::shared_ptr<const calib::Sweep> sw, const SweepInfo& info) {
            sweeps.emplace_back(std::move(sw), info);
        };
        s.on_sweep_incomplete = [this](const SweepInfo& info) { incomplete.push_back(info); };
        return s;
    }
};

// The pipeline's sweep against the synthesised scans [first, first + count): the same rays.
void check_sweep_equals_truth(const calib::Sweep& got, const Stream& st, std::size_t first, std::size_t count) {
    REQUIRE(got.check());
    REQUIRE(static_cast<std::size_t>(got.scan_count()) == count);
    const calib::Sweep& t = st.truth;
    const Eigen::Index steps = t.steps_per_scan();
    REQUIRE(got.steps_per_scan() == steps);
    double max_time_ns = 0, max_pan = 0;
    std::size_t range_mismatch = 0, intensity_mismatch = 0, tilt_mismatch = 0, sigma_mismatch = 0;
    for (std::size_t s = 0; s < count; ++s) {
        const auto ts = static_cast<Eigen::Index>(first + s);
        CHECK(got.scans[s].seq == t.scans[static_cast<std::size_t>(ts)].seq);
        for (Eigen::Index j = 0; j < steps; ++j) {
            const Eigen::Index kg = static_cast<Eigen::Index>(s) * steps + j, kt = ts * steps + j;
            const double rg = got.range_m[kg], rt = t.range_m[kt];
            if (!((std::isnan(rg) && std::isnan(rt)) || rg == rt)) ++range_mismatch;
            if (got.intensity[kg] != t.intensity[kt]) ++intensity_mismatch;
            if (got.tilt_rad[kg] != t.tilt_rad[kt]) ++tilt_mismatch;
            if (got.pan_sigma_rad[kg] != kPanSigmaRad) ++sigma_mismatch;
            const double time_got_ns = static_cast<double>(got.epoch_ns - kBaseNs) + got.time_s[kg] * 1e9;
            max_time_ns = std::max(max_time_ns, std::abs(time_got_ns - t.time_s[kt] * 1e9));
            max_pan = std::max(max_pan, std::abs(got.pan_rad[kg] - t.pan_rad[kt]));
        }
    }
    CHECK(range_mismatch == 0);
    CHECK(intensity_mismatch == 0);
    CHECK(tilt_mismatch == 0);
    CHECK(sigma_mismatch == 0);
    // Host times are whole nanoseconds (Scan::ray_host_ns rounds): 0.5 ns, plus the double's
    // rounding of time_s. The pan follows from the time (21°/s · 1 ns = 4e-10 rad).
    CHECK(max_time_ns < 1.0);
    CHECK(max_pan < 1e-9);
}

}  // namespace

TEST_CASE("capture: corrected scan points lie on the room's planes, deskewed ray by ray") {
    const Stream& st = forward_stream();
    Collector c;
    c.measure = true;
    CapturePipeline pipeline(CaptureOptions{}, c.sinks());
    pipeline.set_installation(st.installation, 7);
    const auto pan = truth_pan(st);
    for (std::size_t i = 0; i < kScansPerSweep; ++i) pipeline.on_scan(st.scans[i], pan, st.tilt_rad);
    REQUIRE(c.scans.size() == kScansPerSweep);
    CHECK(c.scans.front().calibration_version == 7);
    INFO("max distance to the room's planes " << c.max_room_distance_m * 1e3 << " mm");
    CHECK(c.max_room_distance_m <= kQuantisationM + kFloatM);
    CHECK(pipeline.counters().rays_valid > kScansPerSweep * 1000);

    SECTION("one pan per scan (no deskew) misses by far more") {
        // The same rays, corrected with the centre ray's pan for the whole scan.
        const calib::Corrector corrector(st.truth.geometry, st.installation);
        const Eigen::Index steps = st.truth.steps_per_scan();
        Eigen::Matrix3Xd points(3, steps);
        double worst = 0.0;
        for (Eigen::Index s = 0; s < static_cast<Eigen::Index>(kScansPerSweep); ++s) {
            const Eigen::ArrayXd ranges = st.truth.range_m.segment(s * steps, steps);
            const double centre = st.truth.pan_rad[st.truth.index(s, 540)] -
                                  st.installation.latency_s * st.speed_rad_per_s;
            corrector.correct_scan(ranges, Eigen::ArrayXd::Constant(steps, centre), st.tilt_rad, points);
            for (Eigen::Index j = 0; j < steps; ++j)
                if (std::isfinite(points(0, j)))
                    worst = std::max(worst, room_distance_m(points(0, j), points(1, j), points(2, j)));
        }
        INFO("without deskew: " << worst * 1e3 << " mm");
        CHECK(worst > 10.0 * (kQuantisationM + kFloatM));
    }
}

TEST_CASE("capture: halves split at 180° of travel, sweeps at 360°, the sweep equals the synthesised rays") {
    const Stream& st = forward_stream();
    Collector c;
    // Only the first is kept: the later halves reuse released buffers, and their point counts
    // below show a recycled buffer starts empty.
    c.keep_half_frames = 1;
    CaptureOptions options;
    options.recycle_buffers = true;
    options.unix_offset_ns = 1'700'000'000'000'000'000;
    CapturePipeline pipeline(options, c.sinks());
    pipeline.set_installation(st.installation, 3);
    const auto pan = truth_pan(st);
    for (const auto& scan : st.scans) pipeline.on_scan(scan, pan, st.tilt_rad);

    // Scan frames: sweep 1 is scans 0..685, sweep 2 from 686; the half by the centre ray's travel.
    REQUIRE(c.scans.size() == st.scans.size());
    const double step_rad = std::abs(st.speed_rad_per_s) * st.truth.geometry.scan_period_s();
    for (std::size_t i = 0; i < c.scans.size(); ++i) {
        const std::uint64_t sweep = 1 + i / kScansPerSweep;
        const double travel = static_cast<double>(i % kScansPerSweep) * step_rad;
        INFO("scan " << i << " travel " << travel * 180 / std::numbers::pi << " deg");
        CHECK(c.scans[i].sweep_id == sweep);
        CHECK(c.scans[i].half == (travel < std::numbers::pi ? SweepHalf::front : SweepHalf::followed));
        // The driver's read completion, passed through for the clients' latency (docs/protocol.md).
        CHECK(c.scans[i].received_ns == st.scans[i].host_receive_ns);
    }
    CHECK(c.scans[kFirstFollowed - 1].half == SweepHalf::front);
    CHECK(c.scans[kFirstFollowed].half == SweepHalf::followed);

    // Half frames: front 0..342, followed 343..685, then the second sweep's halves (the stream
    // ends in the third sweep's front half).
    REQUIRE(c.halves.size() == 4);
    CHECK(c.halves[0].first_scan == 0);
    CHECK(c.halves[0].received_ns == 0);  // a half sweep has no single read completion
    CHECK(c.halves[0].last_scan == kFirstFollowed - 1);
    CHECK(c.halves[0].half == SweepHalf::front);
    CHECK(c.halves[1].first_scan == kFirstFollowed);
    CHECK(c.halves[1].last_scan == kScansPerSweep - 1);
    CHECK(c.halves[1].half == SweepHalf::followed);
    CHECK(c.halves[2].first_scan == kScansPerSweep);
    CHECK(c.halves[2].sweep_id == 2);
    CHECK(c.halves[3].last_scan == 2 * kScansPerSweep - 1);
    for (const auto& h : c.halves) {
        CHECK(h.kind == CloudKind::half_sweep);
        CHECK(h.complete);
        CHECK(!h.calibration_changed);
        std::size_t points = 0;
        for (std::uint64_t s = h.first_scan; s <= h.last_scan; ++s) points += c.scans[s].points;
        CHECK(h.points == points);
    }
    // A half frame's times count from its own stamp; the unix stamp is the offset one.
    const auto& front = *c.half_frames[0];
    CHECK(front.stamp_unix_ns == front.stamp_ns + options.unix_offset_ns);
    CHECK(front.stamp_ns == kBaseNs - std::llround(st.installation.latency_s * 1e9) +
                                std::llround(st.truth.scans[0].stamp_s * 1e9));
    CHECK(front.points.front().t_s >= 0.0F);
    CHECK(front.points.back().scan == kFirstFollowed - 1);
    CHECK(front.points.back().t_s ==
          Approx((kFirstFollowed - 1) * 0.025 + front.points.back().beam * 0.025 / 1440).margin(1e-5));

    // The raw sweep: complete, the synthesised rays, and calib::separate agrees with the frames.
    REQUIRE(c.sweeps.size() == 2);
    CHECK(c.sweeps[1].second.id == 2);
    CHECK(c.sweeps[1].second.first_seq == kScansPerSweep);
    check_sweep_equals_truth(*c.sweeps[1].first, st, kScansPerSweep, kScansPerSweep);
    const auto& [sweep, info] = c.sweeps[0];
    CHECK(info.complete);
    CHECK(info.id == 1);
    CHECK(info.scan_count == kScansPerSweep);
    CHECK(info.first_seq == 0);
    CHECK(info.last_seq == kScansPerSweep - 1);
    CHECK(info.pan_direction == 1);
    CHECK(info.tilts_rad == std::vector<double>{st.tilt_rad});
    CHECK(info.pan_travel_rad == Approx((kScansPerSweep - 1) * step_rad).epsilon(1e-9));
    check_sweep_equals_truth(*sweep, st, 0, kScansPerSweep);
    const calib::SweepHalves halves = calib::separate(*sweep);
    CHECK(halves.front.size() == kFirstFollowed);
    CHECK(halves.followed.size() == kScansPerSweep - kFirstFollowed);
    CHECK(pipeline.counters().sweeps_complete == 2);
    CHECK(pipeline.counters().sweeps_incomplete == 0);
    CHECK(pipeline.counters().half_sweeps_complete == 4);
    REQUIRE(pipeline.progress());
    CHECK(pipeline.progress()->id == 3);
}

TEST_CASE("capture: a sweep longer than the pan rate at its start predicted (the arrays grow)") {
    // The model claims three times the real speed at every scan: the sweep's arrays are sized
    // for a third of the scans it gets and grow (twice) on the way; the rays must survive that.
    const Stream& st = forward_stream();
    const auto pan = truth_pan(st);
    Collector c;
    CapturePipeline pipeline(CaptureOptions{}, c.sinks());
    pipeline.set_installation(st.installation, 1);
    for (std::size_t i = 0; i <= kScansPerSweep; ++i)
        pipeline.on_scan(st.scans[i],
                         [&](std::int64_t t) {
                             auto e = pan(t);
                             e->rate_rad_per_s *= 3.0;
                             return e;
                         },
                         st.tilt_rad);
    REQUIRE(c.sweeps.size() == 1);
    check_sweep_equals_truth(*c.sweeps[0].first, st, 0, kScansPerSweep);
}

TEST_CASE("capture: a sweep with one scan whose time had not settled says so, the next sweep does not") {
    const Stream& st = forward_stream();
    const auto pan = truth_pan(st);
    Collector c;
    CapturePipeline pipeline(CaptureOptions{}, c.sinks());
    pipeline.set_installation(st.installation, 1);
    for (std::size_t i = 0; i <= 2 * kScansPerSweep; ++i) {
        utm30lx::Scan scan = st.scans[i];
        scan.timing_settled = i != 100;  // the driver's clock model still settling at scan 100
        pipeline.on_scan(scan, pan, st.tilt_rad);
    }
    REQUIRE(c.sweeps.size() == 2);
    CHECK_FALSE(c.sweeps[0].first->scan_times_settled);
    CHECK(c.sweeps[1].first->scan_times_settled);
}

TEST_CASE("capture: the other pan direction") {
    const Stream& st = backward_stream();
    Collector c;
    c.measure = true;
    CapturePipeline pipeline(CaptureOptions{}, c.sinks());
    pipeline.set_installation(st.installation, 1);
    const auto pan = truth_pan(st);
    for (const auto& scan : st.scans) pipeline.on_scan(scan, pan, st.tilt_rad);
    CHECK(c.max_room_distance_m <= kQuantisationM + kFloatM);
    REQUIRE(c.sweeps.size() == 1);
    CHECK(c.sweeps[0].second.pan_direction == -1);
    check_sweep_equals_truth(*c.sweeps[0].first, st, 0, kScansPerSweep);
    REQUIRE(c.halves.size() >= 2);
    CHECK(c.halves[0].last_scan == kFirstFollowed - 1);
    CHECK(c.halves[1].first_scan == kFirstFollowed);
}

namespace {

// A stream with a fault at scan kFault (mid front half of sweep 1), fed through a fresh pipeline.
constexpr std::size_t kFault = 100;
constexpr std::size_t kFaultStreamScans = 900;

struct FaultRun {
    Collector c;
    std::unique_ptr<CapturePipeline> pipeline;
};

template <typename Feed>
std::unique_ptr<FaultRun> run_with(Feed&& feed, CaptureOptions options = {}) {
    auto run = std::make_unique<FaultRun>();
    run->pipeline = std::make_unique<CapturePipeline>(options, run->c.sinks());
    run->pipeline->set_installation(forward_stream().installation, 1);
    feed(*run->pipeline);
    return run;
}

// Sweep 1 incomplete for `reason` and never published whole; sweep 2 starts at `restart_scan`
// and completes.
void check_interrupted(const FaultRun& run, IncompleteReason reason, std::uint64_t restart_scan) {
    const Collector& c = run.c;
    REQUIRE(c.incomplete.size() == 1);
    const SweepInfo& bad = c.incomplete[0];
    CHECK(bad.id == 1);
    CHECK(!bad.complete);
    REQUIRE(bad.reason);
    CHECK(*bad.reason == reason);
    CHECK(bad.incomplete_reason.find(std::string(daemon::to_string(reason))) == 0);
    // Its front half is published as incomplete, its followed half never.
    REQUIRE(!c.halves.empty());
    CHECK(c.halves[0].sweep_id == 1);
    CHECK(c.halves[0].half == SweepHalf::front);
    CHECK(!c.halves[0].complete);
    CHECK(c.halves[0].reason == bad.incomplete_reason);
    for (const auto& h : c.halves) CHECK(!(h.sweep_id == 1 && h.half == SweepHalf::followed));
    // The next sweep is whole.
    REQUIRE(c.sweeps.size() == 1);
    const auto& [sweep, info] = c.sweeps[0];
    CHECK(info.id == 2);
    CHECK(info.complete);
    CHECK(info.first_seq == restart_scan);
    CHECK(sweep->check());
    CHECK(run.pipeline->counters().sweeps_incomplete == 1);
    CHECK(run.pipeline->counters().sweeps_incomplete_by_reason[static_cast<std::size_t>(reason)] == 1);
    CHECK(run.pipeline->counters().sweeps_complete == 1);
}

}  // namespace

TEST_CASE("capture: faults mark the sweep in progress incomplete, the next one is whole") {
    const Stream& st = forward_stream();
    const auto pan = truth_pan(st);

    SECTION("lost scans: a seq gap") {
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i)
                if (i < kFault || i >= kFault + 5) p.on_scan(st.scans[i], pan, st.tilt_rad);
        });
        check_interrupted(*run, IncompleteReason::lost_scans, kFault + 5);
        CHECK(run->pipeline->counters().missed_scans == 5);
        check_sweep_equals_truth(*run->c.sweeps[0].first, st, kFault + 5, kScansPerSweep);
    }
    SECTION("lost scans: a sensor-stamp jump with consecutive seq (blocks dropped by the driver)") {
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i) {
                utm30lx::Scan scan = st.scans[i];
                if (i >= kFault) {
                    scan.sensor_stamp_ms += 4 * 25;  // four periods lost before scan kFault
                    scan.host_step0_ns += 100'000'000;
                }
                p.on_scan(scan, [&](std::int64_t t) { return pan(i >= kFault ? t - 100'000'000 : t); }, st.tilt_rad);
            }
        });
        check_interrupted(*run, IncompleteReason::lost_scans, kFault);
    }
    SECTION("a gap within max_missed_scans keeps the sweep, without the missing scans") {
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i)
                if (i != kFault && i != kFault + 1) p.on_scan(st.scans[i], pan, st.tilt_rad);
        });
        REQUIRE(run->c.sweeps.size() == 1);
        CHECK(run->c.incomplete.empty());
        CHECK(run->c.sweeps[0].second.missed_scans == 2);
        CHECK(run->c.sweeps[0].second.scan_count == kScansPerSweep - 2);
        CHECK(run->c.sweeps[0].first->check());
    }
    SECTION("a new driver connection") {
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i) {
                utm30lx::Scan scan = st.scans[i];
                if (i >= kFault) scan.connection = 2;
                p.on_scan(scan, pan, st.tilt_rad);
            }
        });
        check_interrupted(*run, IncompleteReason::reconnect, kFault);
    }
    SECTION("no pan estimate (pan_at nullopt) for three scans") {
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i) {
                const bool gone = i >= kFault && i < kFault + 3;
                p.on_scan(st.scans[i],
                          [&](std::int64_t t) { return gone ? std::nullopt : pan(t); }, st.tilt_rad);
            }
        });
        check_interrupted(*run, IncompleteReason::no_pan, kFault + 3);
        CHECK(run->pipeline->counters().pan_misses == 3);
        CHECK(run->c.scans.size() == kFaultStreamScans - 3);  // no frame without a pan
    }
    SECTION("a pan estimate with a sigma above the bound") {
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i)
                p.on_scan(st.scans[i],
                          [&](std::int64_t t) {
                              auto e = pan(t);
                              if (i == kFault) e->sigma_rad = 2.0 * CaptureOptions{}.max_pan_sigma_rad;
                              return e;
                          },
                          st.tilt_rad);
        });
        check_interrupted(*run, IncompleteReason::no_pan, kFault + 1);
    }
    SECTION("interrupt() mid-half") {
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i) {
                if (i == kFault) p.interrupt("mode changed to idle");
                p.on_scan(st.scans[i], pan, st.tilt_rad);
            }
        });
        check_interrupted(*run, IncompleteReason::interrupted, kFault);
        CHECK(run->c.incomplete[0].incomplete_reason == "interrupted: mode changed to idle");
        CHECK(run->c.incomplete[0].scan_count == kFault);
        CHECK(run->c.halves[0].last_scan == kFault - 1);
    }
    SECTION("restart()") {
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i) {
                if (i == kFault) p.restart();
                p.on_scan(st.scans[i], pan, st.tilt_rad);
            }
        });
        check_interrupted(*run, IncompleteReason::restarted, kFault);
    }
    SECTION("the commanded tilt changes") {
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i)
                p.on_scan(st.scans[i], pan, i >= kFault ? st.tilt_rad + deg(0.1) : st.tilt_rad);
        });
        check_interrupted(*run, IncompleteReason::tilt_changed, kFault);
        CHECK(run->c.incomplete[0].tilts_rad == std::vector<double>{st.tilt_rad, st.tilt_rad + deg(0.1)});
        CHECK(run->c.sweeps[0].second.tilts_rad == std::vector<double>{st.tilt_rad + deg(0.1)});
    }
    SECTION("the tilt moves: its scans are published with the PTU model's tilt and in no sweep") {
        // Ten scans while the tilt moves by 0.1°, then at rest at the new tilt.
        constexpr std::size_t kMoving = 10;
        auto tilt_of = [&](std::size_t i) -> daemon::ScanTilt {
            if (i < kFault) return st.tilt_rad;
            if (i >= kFault + kMoving) return st.tilt_rad + deg(0.1);
            return daemon::ScanTilt::measured(st.tilt_rad + deg(0.01) * static_cast<double>(i - kFault), false);
        };
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i) p.on_scan(st.scans[i], pan, tilt_of(i));
        });
        check_interrupted(*run, IncompleteReason::tilt_changed, kFault + kMoving);
        CHECK(run->pipeline->counters().scans_tilt_moving == kMoving);
        for (const FrameMeta& f : run->c.scans) {
            if (f.first_scan < kFault || f.first_scan >= kFault + kMoving) {
                CHECK(f.tilt_source == daemon::TiltSource::commanded);
                continue;
            }
            CHECK(f.sweep_id == 0);  // no sweep holds them
            CHECK(f.tilt_source == daemon::TiltSource::measured);
            CHECK(f.tilt_rad == tilt_of(f.first_scan).tilt_rad);
        }
        for (const FrameMeta& h : run->c.halves) CHECK(h.tilt_rad == (h.sweep_id == 1 ? st.tilt_rad : st.tilt_rad + deg(0.1)));
    }
    SECTION("the tilt moves with nothing to place it: those scans are dropped and counted") {
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i)
                p.on_scan(st.scans[i], pan, i >= kFault && i < kFault + 4 ? daemon::ScanTilt::unknown() : daemon::ScanTilt(st.tilt_rad));
        });
        check_interrupted(*run, IncompleteReason::tilt_changed, kFault + 4);
        CHECK(run->pipeline->counters().scans_tilt_unknown == 4);
        CHECK(run->pipeline->counters().scans_published == kFaultStreamScans - 4);
    }
    SECTION("the scan geometry changes") {
        calib::PpValues pp = st.truth.geometry.pp();
        pp.dmax_mm = 30000;
        auto other = std::make_shared<const calib::ScanGeometry>(
            calib::ScanGeometry::from_pp(pp).value());
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i) {
                utm30lx::Scan scan = st.scans[i];
                if (i >= kFault) scan.geometry = other;
                p.on_scan(scan, pan, st.tilt_rad);
            }
        });
        check_interrupted(*run, IncompleteReason::geometry_changed, kFault);
    }
    SECTION("a malformed scan") {
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i) {
                utm30lx::Scan scan = st.scans[i];
                if (i == kFault) scan.ranges_mm.pop_back();
                p.on_scan(scan, pan, st.tilt_rad);
            }
        });
        check_interrupted(*run, IncompleteReason::bad_scan, kFault + 1);
        CHECK(run->pipeline->counters().scans_rejected == 1);
    }
    SECTION("the pan reverses") {
        // Forward until scan kFault's time, then back at the same speed.
        const std::int64_t turn_ns = st.scans[kFault].host_step0_ns;
        auto run = run_with([&](CapturePipeline& p) {
            const daemon::PanAt reversing = [&](std::int64_t t) {
                auto e = pan(std::min(t, turn_ns));
                if (t > turn_ns) {
                    e->unwrapped_rad -= st.speed_rad_per_s * static_cast<double>(t - turn_ns) * 1e-9;
                    e->angle_rad = ptu_d48e::wrap_pi(e->unwrapped_rad);
                    e->rate_rad_per_s = -st.speed_rad_per_s;
                }
                return e;
            };
            for (std::size_t i = 0; i < kFaultStreamScans; ++i) p.on_scan(st.scans[i], reversing, st.tilt_rad);
        });
        // Scan kFault straddles the turn: its centre ray (9.4 ms after step 0) is back by less
        // than the previous centre ray (15.6 ms before the turn) was short of it, so the
        // reversal shows at the next scan, which starts the next sweep the other way.
        check_interrupted(*run, IncompleteReason::pan_reversed, kFault + 1);
        CHECK(run->c.sweeps[0].second.pan_direction == -1);
    }
    SECTION("the pan model restarts (its unwrapped angle jumps by a turn)") {
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i)
                p.on_scan(st.scans[i],
                          [&](std::int64_t t) {
                              auto e = pan(t);
                              if (i >= kFault) e->unwrapped_rad -= 2.0 * std::numbers::pi;
                              return e;
                          },
                          st.tilt_rad);
        });
        check_interrupted(*run, IncompleteReason::no_pan, kFault);
        CHECK(run->c.incomplete[0].incomplete_reason.find("restarted") != std::string::npos);
    }
    SECTION("the sensor's interval: stamps two periods apart are not lost scans") {
        CaptureOptions options;
        options.sensor_interval = 1;
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < kFaultStreamScans; ++i) {
                utm30lx::Scan scan = st.scans[i];
                scan.sensor_stamp_ms = 1000 + 50 * i;  // the sensor skips every other scan
                p.on_scan(scan, pan, st.tilt_rad);
            }
        }, options);
        CHECK(run->c.incomplete.empty());
        CHECK(run->pipeline->counters().missed_scans == 0);
        CHECK(run->c.sweeps.size() == 1);
    }
    SECTION("a sweep longer than max_sweep_scans") {
        CaptureOptions options;
        options.max_sweep_scans = 300;
        auto run = run_with([&](CapturePipeline& p) {
            for (std::size_t i = 0; i < 700; ++i) p.on_scan(st.scans[i], pan, st.tilt_rad);
        }, options);
        REQUIRE(run->c.incomplete.size() == 2);
        CHECK(*run->c.incomplete[0].reason == IncompleteReason::too_long);
        CHECK(run->c.incomplete[0].scan_count == 300);
        CHECK(run->c.incomplete[1].first_seq == 300);
        CHECK(run->c.sweeps.empty());
        CHECK(run->c.scans[300].sweep_id == 2);
    }
    SECTION("the pan stops") {
        const std::int64_t stop_ns = st.scans[kFault].host_step0_ns;
        CaptureOptions stall_options;
        stall_options.max_pan_stall_s = 0.26;  // not a whole number of scan periods: no tie
        auto run = run_with([&](CapturePipeline& p) {
            const daemon::PanAt stopping = [&](std::int64_t t) {
                auto e = pan(std::min(t, stop_ns));
                if (t > stop_ns) e->rate_rad_per_s = 0.0;
                return e;
            };
            for (std::size_t i = 0; i < 200; ++i) p.on_scan(st.scans[i], stopping, st.tilt_rad);
        }, stall_options);
        REQUIRE(run->c.incomplete.size() == 1);
        CHECK(*run->c.incomplete[0].reason == IncompleteReason::pan_stopped);
        // Scan kFault is the first at rest; the stall exceeds 0.26 s at scan kFault + 11, so the
        // sweep ends with scan kFault + 10...
        CHECK(run->c.incomplete[0].last_seq == kFault + 10);
        // ...and no sweep starts while the pan rests: the scans are published outside any sweep.
        CHECK(!run->pipeline->progress());
        CHECK(run->c.scans.back().sweep_id == 0);
        CHECK(run->pipeline->counters().scans_idle == 200 - (kFault + 11));
    }
}

TEST_CASE("capture: error codes and readings below DMIN or above DMAX are dropped") {
    const Stream& st = forward_stream();
    const auto pan = truth_pan(st);
    const std::vector<std::uint32_t> bad = {1, 2, 3, 4, 5, 19, 22, 60001};
    constexpr std::size_t kEdited = 5;
    std::size_t invalid_in_truth = 0;
    for (std::size_t i = 0; i <= kScansPerSweep; ++i)
        for (std::uint32_t r : st.scans[i].ranges_mm) invalid_in_truth += r < 23 ? 1 : 0;
    auto run = run_with([&](CapturePipeline& p) {
        for (std::size_t i = 0; i <= kScansPerSweep; ++i) {
            utm30lx::Scan scan = st.scans[i];
            if (i == kEdited) {
                for (std::size_t b = 0; b < bad.size(); ++b) scan.ranges_mm[600 + b] = bad[b];
                scan.ranges_mm[700] = 23;  // DMIN itself is a valid reading
            }
            p.on_scan(scan, pan, st.tilt_rad);
        }
    });
    REQUIRE(run->c.sweeps.size() == 1);
    const calib::Sweep& sweep = *run->c.sweeps[0].first;
    for (std::size_t b = 0; b < bad.size(); ++b)
        CHECK(std::isnan(sweep.range_m[sweep.index(kEdited, static_cast<std::int32_t>(600 + b))]));
    CHECK(sweep.range_m[sweep.index(kEdited, 700)] == 0.023);
    std::size_t invalid_edited = 0;
    for (std::size_t b = 0; b < bad.size(); ++b) invalid_edited += st.scans[kEdited].ranges_mm[600 + b] < 23 ? 0 : 1;
    invalid_edited -= st.scans[kEdited].ranges_mm[700] < 23 ? 1 : 0;
    CHECK(run->pipeline->counters().rays_invalid == invalid_in_truth + invalid_edited);
    // Beams 600..607 of the edited scan are not in its frame; beam 700 is.
    const std::size_t valid_truth =
        static_cast<std::size_t>(std::count_if(st.scans[kEdited].ranges_mm.begin(), st.scans[kEdited].ranges_mm.end(),
                                               [](std::uint32_t r) { return r >= 23; }));
    CHECK(run->c.scans[kEdited].points == valid_truth - invalid_edited);
}

TEST_CASE("capture: malformed scans are rejected with a count, never a crash") {
    const Stream& st = forward_stream();
    const auto pan = truth_pan(st);
    const utm30lx::Scan& good = st.scans[0];
    std::vector<std::pair<const char*, utm30lx::Scan>> cases;
    const auto add = [&](const char* name, auto&& edit) {
        utm30lx::Scan s = good;
        edit(s);
        cases.emplace_back(name, std::move(s));
    };
    add("no geometry", [](utm30lx::Scan& s) { s.geometry.reset(); });
    add("cluster 0", [](utm30lx::Scan& s) { s.cluster = 0; });
    add("even cluster", [](utm30lx::Scan& s) {
        s.cluster = 2;
        s.ranges_mm.resize(541);
        s.intensities.resize(541);
    });
    add("end beyond the geometry", [](utm30lx::Scan& s) {
        s.end_step = 1081;
        s.ranges_mm.push_back(1000);
        s.intensities.push_back(0);
    });
    add("start after end", [](utm30lx::Scan& s) { s.start_step = 1080, s.end_step = 0; });
    add("too many ranges", [](utm30lx::Scan& s) { s.ranges_mm.push_back(1000); });
    add("no ranges", [](utm30lx::Scan& s) { s.ranges_mm.clear(); });
    add("intensities do not match", [](utm30lx::Scan& s) { s.intensities.pop_back(); });
    add("zero step period", [](utm30lx::Scan& s) { s.step_period_ns = 0.0; });
    add("NaN step period", [](utm30lx::Scan& s) { s.step_period_ns = std::numeric_limits<double>::quiet_NaN(); });
    for (const auto& [name, scan] : cases) {
        INFO(name);
        Collector c;
        CapturePipeline pipeline(CaptureOptions{}, c.sinks());
        pipeline.on_scan(scan, pan, st.tilt_rad);
        CHECK(pipeline.counters().scans_rejected == 1);
        CHECK(c.scans.empty());
        pipeline.on_scan(st.scans[1], pan, st.tilt_rad);  // and the next good scan is fine
        CHECK(c.scans.size() == 1);
    }
    // No pan source at all is a pan miss, not a crash.
    Collector c;
    CapturePipeline pipeline(CaptureOptions{}, c.sinks());
    pipeline.on_scan(good, daemon::PanAt{}, st.tilt_rad);
    CHECK(pipeline.counters().pan_misses == 1);
}

TEST_CASE("capture: clustered scans (odd cluster) without intensities (MD)") {
    // Cluster 3 over steps 0..1080: value i covers steps 3i..3i+2 and stands for its centre step
    // 3i+1; the last value (steps 1080..1082) centres beyond step 1080 and has no slot.
    const Stream& st = forward_stream();
    const auto pan = truth_pan(st);
    Collector c;
    c.measure = true;
    CapturePipeline pipeline(CaptureOptions{}, c.sinks());
    pipeline.set_installation(st.installation, 1);
    for (std::size_t n = 0; n <= kScansPerSweep; ++n) {
        utm30lx::Scan scan = st.scans[n];
        scan.command = scip::Command::md;
        scan.cluster = 3;
        scan.intensities.clear();
        std::vector<std::uint32_t> clustered;
        for (std::size_t i = 0; i < 361; ++i) clustered.push_back(i < 360 ? scan.ranges_mm[3 * i + 1] : 1000u);
        scan.ranges_mm = clustered;
        pipeline.on_scan(scan, pan, st.tilt_rad);
    }
    CHECK(c.max_room_distance_m <= kQuantisationM + kFloatM);
    REQUIRE(c.sweeps.size() == 1);
    const calib::Sweep& sweep = *c.sweeps[0].first;
    CHECK(sweep.check());
    bool layout = true;
    for (std::int32_t step = 0; step <= 1080; ++step) {
        const double r = sweep.range_m[sweep.index(3, step)];
        const double truth = st.truth.range_m[st.truth.index(3, step)];
        layout = layout && (step % 3 == 1 ? (r == truth || (std::isnan(r) && std::isnan(truth))) : std::isnan(r));
        layout = layout && sweep.intensity[sweep.index(3, step)] == 0;
    }
    CHECK(layout);
}

TEST_CASE("capture: a new installation applies from the next scan and is carried by the frames") {
    const Stream& st = forward_stream();
    const auto pan = truth_pan(st);
    auto run = run_with([&](CapturePipeline& p) {
        for (std::size_t i = 0; i < 400; ++i) {
            if (i == 200) {
                calib::RigInstallation other = st.installation;
                other.alpha_rad += deg(1.0);
                p.set_installation(other, 2);
            }
            p.on_scan(st.scans[i], pan, st.tilt_rad);
        }
    });
    CHECK(run->c.scans[199].calibration_version == 1);
    CHECK(run->c.scans[200].calibration_version == 2);
    REQUIRE(!run->c.halves.empty());
    CHECK(run->c.halves[0].calibration_version == 1);
    CHECK(run->c.halves[0].calibration_changed);
    CHECK(run->c.halves[0].complete);  // the mount parameters never interrupt a sweep
}

TEST_CASE("capture: the scan quadratic against the PTU pan model (exact when asked on time, as close to the truth when late)") {
    // The PTU driver's model fed as the driver feeds it: a position poll every 20 ms, counts
    // quantised to the encoder's 1/8 step, each stamped at the midpoint of an interval of ±4 ms
    // in which the unit read the position (uniformly). The pan moves at 20°/s with a slow
    // oscillation of the speed (a real motor is not perfectly constant).
    // The daemon asks right after the scan arrived (~20 ms after its last ray): the model's
    // window is then its newest samples for every ray, one polynomial over the whole scan. Asked
    // later (a backlog, a replay), the nearest samples differ from ray to ray and the model is
    // piecewise: the harder case for one quadratic.
    const std::int64_t lag_ns = GENERATE(as<std::int64_t>{}, 20'000'000, 500'000'000);
    ptu_d48e::PanModel model;
    const double rad_per_count = model.options().rad_per_count;
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> within(-4e-3, 4e-3);
    const auto truth = [](double t_s) { return deg(20.0) * t_s + deg(0.2) * std::sin(2.0 * std::numbers::pi * 0.5 * t_s); };
    constexpr std::int64_t kPollNs = 20'000'000;
    std::int64_t next_poll_ns = 0;
    const auto feed_until = [&](std::int64_t t_ns) {
        for (; next_poll_ns <= t_ns; next_poll_ns += kPollNs) {
            const double read_s = static_cast<double>(next_poll_ns) * 1e-9 + within(rng);
            ptu_d48e::PanSample sample;
            sample.host_ns = next_poll_ns;
            sample.counts = std::llround(truth(read_s) / rad_per_count);
            sample.stamp_halfwidth_ns = 4'000'000;
            model.add(sample);
        }
    };
    const calib::ScanGeometry g = calib::ScanGeometry::utm30lx();
    double worst_sigma = 0.0, worst_rad = 0.0, sigma_sum = 0.0;
    double curve_truth_sq = 0.0, model_truth_sq = 0.0;
    std::size_t rays = 0;
    for (int s = 40; s < 400; ++s) {
        const std::int64_t step0 = static_cast<std::int64_t>(s) * 25'000'000;
        // The driver answers a scan about 20 ms after its last ray (the block's transfer).
        feed_until(step0 + 18'750'000 + lag_ns);
        const auto at = [&](int step) { return step0 + std::llround(step * g.step_period_s() * 1e9); };
        const auto a = model.at(at(0)), b = model.at(at(540)), c = model.at(at(1080));
        REQUIRE((a && b && c));
        const daemon::PanCurve curve = daemon::PanCurve::through(at(0), *a, at(540), *b, at(1080), *c);
        for (int step = 0; step <= 1080; step += 8) {
            const auto e = model.at(at(step));
            REQUIRE(e);
            const double q = curve.unwrapped_rad(curve.seconds_from_middle(at(step)));
            const double err = std::abs(q - e->unwrapped_rad);
            worst_rad = std::max(worst_rad, err);
            worst_sigma = std::max(worst_sigma, err / e->sigma_rad);
            sigma_sum += e->sigma_rad;
            const double t_s = static_cast<double>(at(step)) * 1e-9;
            curve_truth_sq += std::pow(q - truth(t_s), 2);
            model_truth_sq += std::pow(e->unwrapped_rad - truth(t_s), 2);
            ++rays;
        }
    }
    const double rms_curve = std::sqrt(curve_truth_sq / static_cast<double>(rays));
    const double rms_model = std::sqrt(model_truth_sq / static_cast<double>(rays));
    INFO("lag " << lag_ns / 1'000'000 << " ms: quadratic vs per-ray model: max " << worst_rad << " rad = " << worst_sigma << " sigma (mean sigma "
                                          << sigma_sum / static_cast<double>(rays) << " rad); rms vs truth: quadratic "
                                          << rms_curve << ", per-ray model " << rms_model);
    // Asked as the daemon asks, the quadratic is the model: "far below σ" (a tenth of it would
    // add 1% to the angle's variance) with room to spare.
    if (lag_ns == 20'000'000) CHECK(worst_sigma < 0.1);
    // Asked late, the per-ray model itself steps by a fraction of σ where its window moves
    // (~0.25σ here) and the quadratic passes between the steps; what matters is that it is as
    // close to the true trajectory as the per-ray model.
    CHECK(rms_curve < rms_model * 1.01);
}

TEST_CASE("capture: the pipeline's own interpolation check with the PTU model") {
    const Stream& st = forward_stream();
    ptu_d48e::PanModel model;
    const double rad_per_count = model.options().rad_per_count;
    std::int64_t next_ns = kBaseNs - 500'000'000;
    const auto feed_until = [&](std::int64_t t_ns) {
        for (; next_ns <= t_ns; next_ns += 20'000'000)
            model.add({next_ns, std::llround(truth_pan_at(st, next_ns) / rad_per_count), 2'000'000});
    };
    Collector c;
    CapturePipeline pipeline(CaptureOptions{}, c.sinks());
    pipeline.set_installation(st.installation, 1);
    for (std::size_t i = 0; i < 200; ++i) {
        feed_until(st.scans[i].host_step0_ns + 40'000'000);
        pipeline.on_scan(st.scans[i], [&](std::int64_t t) { return model.at(t); }, st.tilt_rad);
    }
    const auto& k = pipeline.counters();
    CHECK(k.pan_interpolation_checks == 200);
    INFO("max " << k.pan_interpolation_max_error_rad << " rad, " << k.pan_interpolation_max_error_sigma << " sigma");
    CHECK(k.pan_interpolation_max_error_sigma < 0.1);
    CHECK(k.pan_misses == 0);
}

// ---- the recorder ------------------------------------------------------------------------------

namespace {

calib::Sweep small_sweep(std::size_t scans, double pan0) {
    calib::Sweep s;
    s.epoch_ns = 123456789;
    s.resize(static_cast<Eigen::Index>(scans));
    for (Eigen::Index i = 0; i < s.ray_count(); ++i) {
        s.range_m[i] = (i % 7 == 0) ? std::numeric_limits<double>::quiet_NaN() : 1.0 + 1e-3 * static_cast<double>(i % 1000);
        s.time_s[i] = 1e-5 * static_cast<double>(i);
        s.pan_rad[i] = pan0 + 1e-6 * static_cast<double>(i);
        s.pan_sigma_rad[i] = 1e-4;
        s.tilt_rad[i] = -0.05;
        s.intensity[i] = static_cast<std::uint16_t>(i % 5000);
    }
    for (std::size_t k = 0; k < scans; ++k) s.scans[k] = {100 + k, 0.025 * static_cast<double>(k)};
    return s;
}

bool same_bits(const Eigen::ArrayXd& a, const Eigen::ArrayXd& b) {
    if (a.size() != b.size()) return false;
    for (Eigen::Index i = 0; i < a.size(); ++i)
        if (!((std::isnan(a[i]) && std::isnan(b[i])) || a[i] == b[i])) return false;
    return true;
}

}  // namespace

TEST_CASE("recorder: a sweep file that read_sweep reads back identically") {
    test::TempDir dir;
    // A real sweep of the pipeline.
    const Stream& st = forward_stream();
    auto run = run_with([&](CapturePipeline& p) {
        const auto pan = truth_pan(st);
        for (std::size_t i = 0; i <= kScansPerSweep; ++i) p.on_scan(st.scans[i], pan, st.tilt_rad);
    });
    REQUIRE(run->c.sweeps.size() == 1);
    const auto& [sweep, info] = run->c.sweeps[0];
    daemon::SweepRecorder recorder({dir.path(), 3, "r2dlidard test", "H1234567"});
    const std::int64_t unix_ns = 1'781'600'000'123'000'000;  // 2026-06-16T08:53:20.123Z
    const daemon::RecordResult result = recorder.record(*sweep, info, unix_ns);
    REQUIRE(result.error.empty());
    REQUIRE(result.path);
    CHECK(result.path->filename().string() == "sweep-20260616T085320.123Z-00000001.r2dsweep");
    std::ifstream in(*result.path, std::ios::binary);
    const calib::SweepReadResult back = calib::read_sweep(in);
    REQUIRE(back.error.empty());
    REQUIRE(back.sweep);
    const calib::Sweep& r = *back.sweep;
    CHECK(r.epoch_ns == sweep->epoch_ns);
    CHECK(r.scan_count() == sweep->scan_count());
    CHECK(r.geometry.scan_period_s() == sweep->geometry.scan_period_s());
    CHECK(same_bits(r.range_m, sweep->range_m));
    CHECK(same_bits(r.time_s, sweep->time_s));
    CHECK(same_bits(r.pan_rad, sweep->pan_rad));
    CHECK(same_bits(r.pan_sigma_rad, sweep->pan_sigma_rad));
    CHECK(same_bits(r.tilt_rad, sweep->tilt_rad));
    CHECK((r.intensity == sweep->intensity).all());
    bool seqs = true;
    for (std::size_t i = 0; i < sweep->scans.size(); ++i)
        seqs = seqs && r.scans[i].seq == sweep->scans[i].seq && r.scans[i].stamp_s == sweep->scans[i].stamp_s;
    CHECK(seqs);
    CHECK(back.meta.source == "r2dlidard test");
    CHECK(back.meta.device == "H1234567");
    CHECK(back.meta.created_utc == "2026-06-16T08:53:20.123Z");
    const auto note = [&](const std::string& key) {
        for (const auto& [k, v] : back.meta.notes)
            if (k == key) return v;
        return std::string("<missing>");
    };
    CHECK(note("sweep_id") == "1");
    CHECK(note("last_seq") == std::to_string(kScansPerSweep - 1));
    // No temporary file is left beside it.
    CHECK(recorder.files().size() == 1);
    std::size_t entries = 0;
    for ([[maybe_unused]] const auto& e : std::filesystem::directory_iterator(dir.path())) ++entries;
    CHECK(entries == 1);
}

TEST_CASE("recorder: keeps the newest K files, leaves other files alone") {
    test::TempDir dir;
    std::ofstream(dir / "notes.txt") << "not a sweep\n";
    daemon::SweepRecorder recorder({dir.path(), 3, "r2dlidard", ""});
    const calib::Sweep sweep = small_sweep(4, 0.0);
    SweepInfo info;
    std::vector<std::filesystem::path> written;
    for (std::uint64_t id = 1; id <= 5; ++id) {
        info.id = id;
        const auto r = recorder.record(sweep, info, 1'781'600'000'000'000'000 + static_cast<std::int64_t>(id) * 9'000'000'000);
        REQUIRE(r.error.empty());
        CHECK(r.warnings.empty());
        written.push_back(*r.path);
    }
    const auto files = recorder.files();
    REQUIRE(files.size() == 3);
    CHECK(files[0].string() == written[2].string());
    CHECK(files[2].string() == written[4].string());
    CHECK(!std::filesystem::exists(written[0]));
    CHECK(std::filesystem::exists(dir / "notes.txt"));
}

TEST_CASE("recorder: errors are messages, never exceptions") {
    test::TempDir dir;
    const calib::Sweep sweep = small_sweep(2, 0.0);
    SweepInfo info;
    info.id = 9;
    SECTION("a directory that does not exist") {
        daemon::SweepRecorder recorder({dir / "missing", 3, "r2dlidard", ""});
        const auto r = recorder.record(sweep, info, 0);
        CHECK(!r.path);
        CHECK(r.error.find("missing") != std::string::npos);
        std::string error;
        CHECK(recorder.files(&error).empty());
        CHECK(!error.empty());
    }
    SECTION("a directory that is a file (works as root too)") {
        std::ofstream(dir / "file") << "x";
        daemon::SweepRecorder recorder({dir / "file", 3, "r2dlidard", ""});
        const auto r = recorder.record(sweep, info, 0);
        CHECK(!r.path);
        CHECK(!r.error.empty());
    }
    SECTION("a sweep that fails check()") {
        calib::Sweep broken = sweep;
        broken.pan_rad[3] = std::numeric_limits<double>::infinity();
        daemon::SweepRecorder recorder({dir.path(), 3, "r2dlidard", ""});
        const auto r = recorder.record(broken, info, 0);
        CHECK(!r.path);
        CHECK(r.error.find("pan_rad") != std::string::npos);
        CHECK(recorder.files().empty());
    }
}

TEST_CASE("capture: a scan's tilt is the scheduler's at rest and the PTU model's while it moves") {
    using daemon::choose_scan_tilt;
    using daemon::CommandedTilt;
    using ptu_d48e::TiltEstimate;
    const double count = units::arcsec_to_rad(11.571429);
    const CommandedTilt at_rest{-300 * count, true, false};
    const CommandedTilt moving{-300 * count, true, true};
    struct Row {
        const char* what;
        CommandedTilt commanded;
        std::optional<TiltEstimate> model;
        double tilt_rad;
        daemon::TiltSource source;
        bool at_rest, known;
    };
    const Row rows[] = {
        {"no model: the commanded tilt", at_rest, std::nullopt, -300 * count, daemon::TiltSource::commanded, true, true},
        {"the model agrees at rest", at_rest, TiltEstimate{-300.2 * count, 0.3 * count, true}, -300 * count,
         daemon::TiltSource::commanded, true, true},
        {"the model places it elsewhere at rest (moved by a goto)", at_rest, TiltEstimate{-250 * count, 0.3 * count, true},
         -250 * count, daemon::TiltSource::measured, true, true},
        {"the scheduler's move: the model's value", moving, TiltEstimate{-280 * count, 5 * count, false}, -280 * count,
         daemon::TiltSource::measured, false, true},
        {"the model says it moves though the scheduler does not", at_rest, TiltEstimate{-290 * count, 5 * count, false},
         -290 * count, daemon::TiltSource::measured, false, true},
        {"moving with no model: unknown", moving, std::nullopt, 0.0, daemon::TiltSource::measured, false, false},
        {"a tilt never reported, the model at rest", CommandedTilt{0.0, false, false}, TiltEstimate{12 * count, 0.3 * count, true},
         12 * count, daemon::TiltSource::measured, true, true},
    };
    for (const Row& r : rows) {
        INFO(r.what);
        const daemon::ScanTilt t = choose_scan_tilt(r.commanded, r.model, count);
        CHECK(t.known == r.known);
        CHECK(t.at_rest == r.at_rest);
        CHECK(t.source == r.source);
        if (r.known) CHECK(t.tilt_rad == Approx(r.tilt_rad).margin(1e-12));
    }
}
