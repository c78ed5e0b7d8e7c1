// Alismail & Browning's self-calibration against the simulator's truth: the §3.1 room with a
// realistic installation recovers γ, t_x, t_y (and α in the 4-DOF variant) within 5σ of its own
// reported σ, that σ is no better than the Cramér–Rao bound (calibration.md §3.3), the degenerate
// rooms report γ and t unobservable, and bad sweeps fail with a reason.
#include "calib_scenes.hpp"

#include "r2d/calib/alismail.hpp"

// The estimators' shared chain with its analytic Jacobian (internal to r2d_calib).
#include "../../calib/src/cloud_tools.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

using namespace r2d::calib;
using r2d::calib::test::deg;
using r2d::calib::test::realistic_installation;

namespace {

// The paper's start: α (and δρ) known from earlier stages, the mount offsets unknown.
RigInstallation paper_start() {
    RigInstallation rig = realistic_installation();
    rig.gamma_rad = 0.0;
    rig.t_m.setZero();
    return rig;
}

const Sweep& alismail_room_sweep() {
    static const Sweep s = test::sweep_of(test::analysis_room(), realistic_installation(), 10.0, 11);
    return s;
}
const Sweep& alismail_ceiling_only_sweep() {
    static const Sweep s = test::sweep_of(test::ceiling_only_room(), realistic_installation(), 10.0, 12,
                                          test::kCeilingOnlyRigHeightM);
    return s;
}
const Sweep& alismail_ceiling_floor_sweep() {
    static const Sweep s = test::sweep_of(test::ceiling_and_floor_room(), realistic_installation(), 10.0, 13);
    return s;
}

double error_in_sigmas(const CalibrationResult& r, Param p, const RigInstallation& truth) {
    const ParamEstimate& e = r.estimate(p);
    return std::abs(e.value - get(truth, p)) / e.sigma;
}

}  // namespace

TEST_CASE("Alismail recovers gamma and t in the analysis room within 5 sigma of its own sigma") {
    const RigInstallation truth = realistic_installation();
    const CalibrationResult r = alismail_calibrate(alismail_room_sweep(), paper_start());
    INFO(r.failure);
    REQUIRE(r.ok);
    CHECK(r.pipeline == "alismail");
    for (Param p : {Param::gamma, Param::tx, Param::ty}) {
        const ParamEstimate& e = r.estimate(p);
        INFO(name(p) << ": estimate " << e.value * display_scale(p) << " truth " << get(truth, p) * display_scale(p)
                     << " sigma " << e.sigma * display_scale(p) << " " << display_unit(p));
        CHECK(e.estimated);
        CHECK(e.observable);
        REQUIRE(e.sigma > 0.0);
        CHECK(error_in_sigmas(r, p, truth) < 5.0);
    }
    // The CRB of the full room at σ 10 mm (§3.3) is a floor no estimator beats; the subsampled
    // self-consistency cost sits above it.
    CHECK(r.estimate(Param::gamma).sigma > 0.5 * deg(0.0022));
    CHECK(r.estimate(Param::tx).sigma > 0.5 * 0.018e-3);
    CHECK(r.estimate(Param::ty).sigma > 0.5 * 0.039e-3);
    // Parameters not solved for are reported as such, at the prior's value.
    CHECK_FALSE(r.estimate(Param::alpha).estimated);
    CHECK(r.estimate(Param::alpha).value == paper_start().alpha_rad);
    CHECK(r.covariance.rows() == 3);
    CHECK(r.diagnostic("rms_residual_mm").value_or(0.0) > 5.0);

    SECTION("the 4-DOF variant (calidar's default) also recovers alpha from 0.5 degrees off") {
        AlismailOptions o;
        o.params = {Param::alpha, Param::gamma, Param::tx, Param::ty};
        RigInstallation start = paper_start();
        start.alpha_rad += deg(0.5);
        const CalibrationResult r4 = alismail_calibrate(alismail_room_sweep(), start, o);
        INFO(r4.failure);
        REQUIRE(r4.ok);
        for (Param p : o.params) {
            const ParamEstimate& e = r4.estimate(p);
            INFO(name(p) << ": estimate " << e.value * display_scale(p) << " truth "
                         << get(truth, p) * display_scale(p) << " sigma " << e.sigma * display_scale(p));
            CHECK(error_in_sigmas(r4, p, truth) < 5.0);
        }
    }
}

TEST_CASE("Alismail reports gamma and t unobservable in a ceiling-only and a ceiling+floor scene") {
    for (const Sweep* s : {&alismail_ceiling_only_sweep(), &alismail_ceiling_floor_sweep()}) {
        const CalibrationResult r = alismail_calibrate(*s, paper_start());
        INFO(r.failure);
        CHECK_FALSE(r.ok);
        CHECK(r.failure.find("unobservable") != std::string::npos);
        for (Param p : {Param::gamma, Param::tx, Param::ty}) {
            INFO(name(p) << " sensitivity " << r.diagnostic("sensitivity_" + std::string(name(p))).value_or(-1));
            CHECK_FALSE(r.estimate(p).observable);
            CHECK_FALSE(r.estimate(p).estimated);
            CHECK(r.estimate(p).value == get(paper_start(), p));  // not invented
        }
    }
    SECTION("with alpha free as well, alpha is still solved from the ceiling's two halves") {
        AlismailOptions o;
        o.params = {Param::alpha, Param::gamma, Param::tx, Param::ty};
        const CalibrationResult r = alismail_calibrate(alismail_ceiling_floor_sweep(), paper_start(), o);
        INFO(r.failure);
        CHECK(r.ok);
        CHECK(r.estimate(Param::alpha).observable);
        CHECK_FALSE(r.estimate(Param::gamma).observable);
        CHECK_FALSE(r.estimate(Param::tx).observable);
        CHECK(error_in_sigmas(r, Param::alpha, realistic_installation()) < 5.0);
    }
}

TEST_CASE("Alismail fails with a reason on bad sweeps") {
    SECTION("empty") {
        const CalibrationResult r = alismail_calibrate(Sweep{}, paper_start());
        CHECK_FALSE(r.ok);
        CHECK(r.failure.find("empty") != std::string::npos);
    }
    SECTION("all NaN ranges") {
        Sweep s = alismail_room_sweep();
        s.range_m.setConstant(std::numeric_limits<double>::quiet_NaN());
        const CalibrationResult r = alismail_calibrate(s, paper_start());
        CHECK_FALSE(r.ok);
        CHECK(r.failure.find("too few") != std::string::npos);
    }
    SECTION("too few rays: all but a handful out of range") {
        Sweep s = alismail_room_sweep();
        for (Eigen::Index k = 0; k < s.ray_count(); ++k)
            if (k % 2000 != 0) s.range_m[k] = std::numeric_limits<double>::quiet_NaN();
        const CalibrationResult r = alismail_calibrate(s, paper_start());
        CHECK_FALSE(r.ok);
        CHECK(r.failure.find("too few") != std::string::npos);
    }
    SECTION("a sweep failing check()") {
        Sweep s = alismail_room_sweep();
        s.pan_rad[1234] = std::numeric_limits<double>::quiet_NaN();
        s.time_s[1234] = std::numeric_limits<double>::infinity();
        const CalibrationResult r = alismail_calibrate(s, paper_start());
        CHECK_FALSE(r.ok);
        CHECK(r.failure.find("invalid sweep") != std::string::npos);
    }
    SECTION("half a pan has no second half") {
        static const Sweep half = test::sweep_of(test::analysis_room(), realistic_installation(), 10.0, 5, 1.0, 180.0);
        const CalibrationResult r = alismail_calibrate(half, paper_start());
        CHECK_FALSE(r.ok);
        CHECK(r.failure.find("half sweeps") != std::string::npos);
    }
    SECTION("no parameters") {
        AlismailOptions o;
        o.params.clear();
        const CalibrationResult r = alismail_calibrate(alismail_room_sweep(), paper_start(), o);
        CHECK_FALSE(r.ok);
        CHECK_FALSE(r.failure.empty());
    }
}

TEST_CASE("the estimators' ray chain matches rig_model's point_in_pan and its Jacobian matches finite differences") {
    RigInstallation rig;
    rig.alpha_rad = deg(2.0);
    rig.gamma_rad = deg(-0.7);
    rig.psi_rad = deg(0.3);
    rig.t_m = {0.03, -0.02, 0.01};
    rig.range_offset_m = 0.012;
    rig.latency_s = 0.004;
    rig.tilt_lever_arm_m = {0.0, 0.01, 0.05};
    rig.tilt_zero_error_rad = deg(0.4);
    const double range = 3.2, theta = deg(37.0), pan = deg(123.0), tilt = deg(5.0), rate = deg(20.0);
    const detail::RayChain chain(rig);
    Eigen::Matrix<double, 3, 6> j;
    const Eigen::Vector3d p = chain.point(range, theta, pan, tilt, rate, j);
    const Eigen::Vector3d expected = point_in_pan(range, theta, pan - rig.latency_s * rate, tilt, rig);
    CHECK((p - expected).norm() < 1e-12);
    CHECK((chain.point(range, theta, pan, tilt, rate) - p).norm() < 1e-12);
    for (Param q : kAllParams) {
        const double h = q == Param::latency ? 1e-6 : 1e-7;
        RigInstallation plus = rig, minus = rig;
        set(plus, q, get(rig, q) + h);
        set(minus, q, get(rig, q) - h);
        const Eigen::Vector3d numeric = (detail::RayChain(plus).point(range, theta, pan, tilt, rate) -
                                         detail::RayChain(minus).point(range, theta, pan, tilt, rate)) /
                                        (2 * h);
        INFO(name(q));
        CHECK((j.col(static_cast<int>(q)) - numeric).norm() < 1e-6 * std::max(1.0, numeric.norm()));
    }
}
