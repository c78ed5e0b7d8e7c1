// The joint stage against the simulator's truth: every observable parameter of the §3.1 room
// with a realistic installation, from the zero start and from 5° / 50 mm off, within 5σ of its
// own σ, σ near the Cramér–Rao bound of calibration.md §3.3; δt reported as the gauge it is under
// a constant pan speed; γ and t reported unobservable in the degenerate rooms; bad sweeps fail
// with a reason. δt recovered with an honest σ from a sweep at two pan speeds, and kept at its
// prior (reported as a gauge) at one.
#include "calib_scenes.hpp"

#include "r2d/calib/joint.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

using namespace r2d::calib;
using r2d::calib::test::deg;
using r2d::calib::test::realistic_installation;

namespace {

const Sweep& joint_room_sweep() {
    static const Sweep s = test::sweep_of(test::analysis_room(), realistic_installation(), 10.0, 21);
    return s;
}
const Sweep& joint_ceiling_only_sweep() {
    static const Sweep s = test::sweep_of(test::ceiling_only_room(), realistic_installation(), 10.0, 22,
                                          test::kCeilingOnlyRigHeightM);
    return s;
}
const Sweep& joint_ceiling_floor_sweep() {
    static const Sweep s = test::sweep_of(test::ceiling_and_floor_room(), realistic_installation(), 10.0, 23);
    return s;
}

// calibration.md §3.3, 360°, full room, σ 10 mm, with every ray; the stage uses max_points of them.
double crb_full_room(Param p, double rays_used, double rays_total) {
    const double scale = std::sqrt(rays_total / rays_used);
    switch (p) {
        case Param::alpha: return deg(0.00025) * scale;
        case Param::gamma: return deg(0.0022) * scale;
        case Param::tx: return 0.018e-3 * scale;
        case Param::ty: return 0.039e-3 * scale;
        case Param::drho: return 0.064e-3 * scale;
        case Param::latency: return 0.0;
    }
    return 0.0;
}

void check_recovered(const JointResult& jr, const Sweep& sweep) {
    const CalibrationResult& r = jr.result;
    const RigInstallation truth = realistic_installation();
    const double used = r.diagnostic("residuals").value_or(1.0);
    for (Param p : {Param::alpha, Param::gamma, Param::tx, Param::ty, Param::drho}) {
        const ParamEstimate& e = r.estimate(p);
        const double crb = crb_full_room(p, used, static_cast<double>(sweep.ray_count()));
        INFO(name(p) << ": estimate " << e.value * display_scale(p) << " truth " << get(truth, p) * display_scale(p)
                     << " sigma " << e.sigma * display_scale(p) << " CRB(at this ray count) " << crb * display_scale(p)
                     << " " << display_unit(p));
        CHECK(e.estimated);
        CHECK(e.observable);
        REQUIRE(e.sigma > 0.0);
        CHECK(std::abs(e.value - get(truth, p)) < 5.0 * e.sigma);
        // The reported σ is the bound for the data used, within a factor 3 either way.
        CHECK(e.sigma < 3.0 * crb);
        CHECK(e.sigma > crb / 3.0);
    }
}

}  // namespace

TEST_CASE("joint recovers alpha, gamma, t and drho in the analysis room from the zero start") {
    const JointResult jr = joint_calibrate(joint_room_sweep(), RigInstallation{});
    INFO(jr.result.failure);
    REQUIRE(jr.result.ok);
    CHECK(jr.result.pipeline == "joint");
    check_recovered(jr, joint_room_sweep());
    // Constant pan speed: δt only shifts the pan zero, so it is reported, not solved.
    CHECK_FALSE(jr.result.estimate(Param::latency).observable);
    CHECK_FALSE(jr.result.estimate(Param::latency).estimated);
    CHECK(jr.result.diagnostic("latency_gauge").value_or(0.0) == 1.0);
    // The six faces of the room, with member RMS at the noise.
    REQUIRE(jr.planes.size() == 6);
    for (const FittedPlane& f : jr.planes) CHECK(f.rms_m < 0.012);
}

TEST_CASE("joint converges from 5 degrees and 50 mm of initial error") {
    RigInstallation start = realistic_installation();
    start.alpha_rad -= deg(5.0);
    start.gamma_rad += deg(1.0);
    start.t_m += Eigen::Vector3d(0.05, -0.05, 0.0);
    start.range_offset_m = 0.0;
    const JointResult jr = joint_calibrate(joint_room_sweep(), start);
    INFO(jr.result.failure);
    REQUIRE(jr.result.ok);
    check_recovered(jr, joint_room_sweep());
}

TEST_CASE("joint on half a pan: no global start (it needs both halves), LM from a close start") {
    static const Sweep half = test::sweep_of(test::analysis_room(), realistic_installation(), 10.0, 24, 1.0, 180.0);
    RigInstallation start = realistic_installation();
    start.alpha_rad += deg(0.2);
    start.t_m += Eigen::Vector3d(0.005, -0.005, 0.0);
    start.range_offset_m = 0.0;
    const JointResult jr = joint_calibrate(half, start);
    const CalibrationResult& r = jr.result;
    INFO(r.failure);
    REQUIRE(r.ok);
    CHECK(r.diagnostic("global_start_skipped").value_or(0.0) == 1.0);
    for (Param p : {Param::alpha, Param::gamma, Param::tx, Param::ty, Param::drho}) {
        const ParamEstimate& e = r.estimate(p);
        INFO(name(p) << ": error " << (e.value - get(realistic_installation(), p)) * display_scale(p) << " sigma "
                     << e.sigma * display_scale(p));
        CHECK(e.observable);
        CHECK(std::abs(e.value - get(realistic_installation(), p)) < 5.0 * e.sigma);
    }
}

TEST_CASE("joint reports gamma and t unobservable where the scene cannot determine them") {
    for (const Sweep* s : {&joint_ceiling_only_sweep(), &joint_ceiling_floor_sweep()}) {
        RigInstallation start;  // zero: the priors the result must keep
        const JointResult jr = joint_calibrate(*s, start);
        const CalibrationResult& r = jr.result;
        INFO(r.failure);
        // α is still determined by the ceiling (and floor), so the stage succeeds for it.
        REQUIRE(r.ok);
        const ParamEstimate& a = r.estimate(Param::alpha);
        CHECK(a.observable);
        CHECK(std::abs(a.value - realistic_installation().alpha_rad) < 5.0 * a.sigma);
        for (Param p : {Param::gamma, Param::tx, Param::ty}) {
            INFO(name(p) << " sensitivity " << r.diagnostic("sensitivity_" + std::string(name(p))).value_or(-1));
            CHECK_FALSE(r.estimate(p).observable);
            CHECK_FALSE(r.estimate(p).estimated);
            CHECK(r.estimate(p).value == 0.0);  // the prior, not invented
        }
    }
}

namespace {

// Half the pan at 20°/s, half at 60°/s (the daemon's calibration pattern): a latency δt turns the
// two halves' points by δt·ω each about the pan axis, by different angles, so δt is observable.
constexpr double kSlowDegS = 20.0, kFastDegS = 60.0;
// The target of the timing estimate (a stamp latency of 0–5 ms recovered within this).
constexpr double kLatencyTargetS = 0.1e-3;

Sweep two_speed_room_sweep(double latency_s, std::uint64_t seed) {
    RigInstallation truth = realistic_installation();
    truth.latency_s = latency_s;
    return test::sweep_at_speeds(test::analysis_room(), truth, 10.0, seed, {kSlowDegS, kFastDegS});
}

/// δt of `latency_s` from the zero start: within 4σ, σ meeting the target, the geometry intact.
void check_latency_recovered(double latency_s, std::uint64_t seed) {
    const double latency_ms = latency_s * 1000.0;
    const Sweep sweep = two_speed_room_sweep(latency_s, seed);
    const JointResult jr = joint_calibrate(sweep, RigInstallation{});
    const CalibrationResult& r = jr.result;
    INFO(r.failure);
    REQUIRE(r.ok);
    CHECK_FALSE(r.diagnostic("latency_gauge"));
    const ParamEstimate& e = r.estimate(Param::latency);
    INFO("latency truth " << latency_ms << " ms, estimate " << e.value * 1000.0 << " ms, sigma " << e.sigma * 1000.0
                          << " ms");
    REQUIRE(e.estimated);
    CHECK(e.observable);
    REQUIRE(e.sigma > 0.0);
    // Within the stage's own σ (4σ: a 1-in-15000 miss for an honest σ)...
    CHECK(std::abs(e.value - latency_s) < 4.0 * e.sigma);
    // ...and that σ, at this noise and these speeds, meets the target at 2σ.
    CHECK(2.0 * e.sigma < kLatencyTargetS);
    // The geometry is still recovered with δt among the unknowns.
    RigInstallation truth = realistic_installation();
    truth.latency_s = latency_s;
    for (Param p : {Param::alpha, Param::gamma, Param::tx, Param::ty, Param::drho}) {
        const ParamEstimate& g = r.estimate(p);
        INFO(name(p) << ": error " << (g.value - get(truth, p)) * display_scale(p) << " sigma " << g.sigma * display_scale(p));
        CHECK(std::abs(g.value - get(truth, p)) < 5.0 * g.sigma);
    }
}

}  // namespace

TEST_CASE("joint recovers a 1 ms timing offset from a sweep at two pan speeds") { check_latency_recovered(0.001, 31); }

TEST_CASE("joint recovers a 5 ms timing offset from a sweep at two pan speeds") { check_latency_recovered(0.005, 33); }

TEST_CASE("joint at one constant speed reports the timing offset as a gauge and keeps the prior") {
    RigInstallation truth = realistic_installation();
    truth.latency_s = 0.003;
    const Sweep sweep = test::sweep_at_speeds(test::analysis_room(), truth, 10.0, 32, {kSlowDegS, kSlowDegS});
    RigInstallation start;
    start.latency_s = 0.001;  // a prior the stage must keep, not move
    const JointResult jr = joint_calibrate(sweep, start);
    const CalibrationResult& r = jr.result;
    INFO(r.failure);
    REQUIRE(r.ok);
    CHECK(r.diagnostic("latency_gauge").value_or(0.0) == 1.0);
    CHECK_FALSE(r.estimate(Param::latency).estimated);
    CHECK_FALSE(r.estimate(Param::latency).observable);
    CHECK(r.installation.latency_s == 0.001);
}

TEST_CASE("joint holds the timing offset of a sweep whose scan times had not settled, and says why") {
    RigInstallation truth = realistic_installation();
    truth.latency_s = 0.003;
    Sweep sweep = test::sweep_at_speeds(test::analysis_room(), truth, 10.0, 34, {kSlowDegS, kFastDegS});
    RigInstallation start;
    start.latency_s = 0.001;
    SECTION("settled: estimated") {
        const CalibrationResult r = joint_calibrate(sweep, start).result;
        REQUIRE(r.ok);
        CHECK(r.estimate(Param::latency).estimated);
        CHECK_FALSE(r.diagnostic("latency_unsettled_times"));
    }
    SECTION("not settled (nor a join with it): held at the prior, the geometry still solved") {
        Sweep joined = sweep;
        sweep.scan_times_settled = false;
        joined.append(sweep);  // a join is settled only when both parts are
        REQUIRE_FALSE(joined.scan_times_settled);
        const CalibrationResult r = joint_calibrate(sweep, start).result;
        INFO(r.failure);
        REQUIRE(r.ok);
        CHECK(r.diagnostic("latency_unsettled_times").value_or(0.0) == 1.0);
        CHECK_FALSE(r.estimate(Param::latency).estimated);
        CHECK(r.installation.latency_s == 0.001);
        CHECK(r.estimate(Param::alpha).estimated);
    }
}

TEST_CASE("joint's timing sigma is honest: the error over seeds scatters as the sigma says") {
    // Five sweeps with few rays each (a cheap, noisy estimate): the normalised errors z = error/σ
    // of an honest σ have an RMS near 1; with five of them, RMS² is χ²₅/5, within [0.082, 3.35]
    // at 99%, so a σ off by a factor 3.5 either way fails.
    JointOptions options;
    options.max_points = 40000;
    options.global_start = false;  // from the true geometry: the LM alone
    double sum_z2 = 0.0;
    constexpr int kSeeds = 5;
    for (int i = 0; i < kSeeds; ++i) {
        const Sweep sweep = two_speed_room_sweep(0.002, 40 + static_cast<std::uint64_t>(i));
        const JointResult jr = joint_calibrate(sweep, realistic_installation(), options);
        INFO(jr.result.failure);
        REQUIRE(jr.result.ok);
        const ParamEstimate& e = jr.result.estimate(Param::latency);
        REQUIRE(e.sigma > 0.0);
        const double z = (e.value - 0.002) / e.sigma;
        INFO("seed " << 40 + i << ": error " << (e.value - 0.002) * 1000.0 << " ms, sigma " << e.sigma * 1000.0 << " ms");
        sum_z2 += z * z;
    }
    const double rms_z = std::sqrt(sum_z2 / kSeeds);
    INFO("RMS of error/sigma over " << kSeeds << " seeds: " << rms_z);
    CHECK(rms_z > std::sqrt(0.082));
    CHECK(rms_z < std::sqrt(3.35));
}

TEST_CASE("joint fails with a reason on bad sweeps") {
    SECTION("empty") {
        const JointResult jr = joint_calibrate(Sweep{}, RigInstallation{});
        CHECK_FALSE(jr.result.ok);
        CHECK(jr.result.failure.find("empty") != std::string::npos);
    }
    SECTION("all NaN") {
        Sweep s = joint_room_sweep();
        s.range_m.setConstant(std::numeric_limits<double>::quiet_NaN());
        const JointResult jr = joint_calibrate(s, RigInstallation{});
        CHECK_FALSE(jr.result.ok);
        CHECK(jr.result.failure.find("too few") != std::string::npos);
    }
    SECTION("too few rays") {
        Sweep s = joint_room_sweep();
        for (Eigen::Index k = 0; k < s.ray_count(); ++k)
            if (k % 1000 != 0) s.range_m[k] = std::numeric_limits<double>::quiet_NaN();
        const JointResult jr = joint_calibrate(s, RigInstallation{});
        CHECK_FALSE(jr.result.ok);
        CHECK(jr.result.failure.find("too few") != std::string::npos);
    }
    SECTION("a sweep failing check()") {
        Sweep s = joint_room_sweep();
        s.range_m[77] = -1.0;
        const JointResult jr = joint_calibrate(s, RigInstallation{});
        CHECK_FALSE(jr.result.ok);
        CHECK(jr.result.failure.find("invalid sweep") != std::string::npos);
    }
}
