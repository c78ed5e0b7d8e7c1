// The joint stage against the simulator's truth: every observable parameter of the §3.1 room
// with a realistic installation, from the zero start and from 5° / 50 mm off, within 5σ of its
// own σ, σ near the Cramér–Rao bound of calibration.md §3.3; δt reported as the gauge it is under
// a constant pan speed; γ and t reported unobservable in the degenerate rooms; bad sweeps fail
// with a reason.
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
