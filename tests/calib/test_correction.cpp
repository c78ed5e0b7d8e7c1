// The vectorised correction against the templated chain (rig_model.hpp point_in_pan), ray by
// ray, with an installation in which every parameter is non-zero — the tilt's lever arm, zero
// error and a tilt axis off y included — so a term dropped or applied in the wrong frame shows.
#include "calib_scenes.hpp"

#include "r2d/calib/correction.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <random>

using namespace r2d::calib;
using r2d::calib::test::deg;

using r2d::calib::test::kNaN;

namespace {

// Rounding of a 30 m chain in double precision is ~1e-14 m; a real term dropped is ≥ 1e-6 m.
constexpr double kExactM = 1e-12;

RigInstallation correction_installation() {
    RigInstallation rig;
    rig.alpha_rad = deg(3.75);
    rig.gamma_rad = deg(-0.6);
    rig.psi_rad = deg(0.3);
    rig.t_m = {0.021, -0.013, 0.007};
    rig.range_offset_m = 0.012;
    rig.latency_s = 0.004;
    rig.tilt_lever_arm_m = {0.004, -0.003, 0.05};
    rig.tilt_zero_error_rad = deg(0.2);
    rig.tilt_axis = Eigen::Vector3d(0.08, 0.99, -0.05);  // normalised on use
    return rig;
}

double worst_difference_m(const Eigen::Matrix3Xd& a, const Eigen::Matrix3Xd& b) {
    return (a - b).cwiseAbs().maxCoeff();
}

}  // namespace

TEST_CASE("correct_scan equals point_in_pan ray by ray for a busy installation") {
    const ScanGeometry geometry = ScanGeometry::utm30lx();
    const RigInstallation rig = correction_installation();
    const Corrector corrector(geometry, rig);
    const Eigen::Index n = geometry.step_count();

    std::mt19937_64 rng(42);
    std::uniform_real_distribution<double> range(0.05, 30.0), pan(-7.0, 7.0);
    Eigen::ArrayXd ranges(n), pans(n);
    for (Eigen::Index j = 0; j < n; ++j) {
        ranges[j] = range(rng);
        pans[j] = pan(rng);  // arbitrary per ray: the corrector must not assume smooth motion
    }
    for (const double tilt : {0.0, deg(-12.5), deg(30.0)}) {
        Eigen::Matrix3Xd got(3, n), want(3, n);
        corrector.correct_scan(ranges, pans, tilt, got);
        for (Eigen::Index j = 0; j < n; ++j)
            want.col(j) = point_in_pan(ranges[j], geometry.angle_rad(geometry.first_step() + static_cast<int>(j)),
                                       pans[j], tilt, rig);
        INFO("tilt " << tilt);
        CHECK(worst_difference_m(got, want) < kExactM);
    }

    SECTION("the comparison is sharp: a 1 µrad change of any angle is seen") {
        RigInstallation other = rig;
        other.tilt_zero_error_rad += 1e-6;
        Eigen::Matrix3Xd got(3, n), shifted(3, n);
        corrector.correct_scan(ranges, pans, deg(10.0), got);
        Corrector(geometry, other).correct_scan(ranges, pans, deg(10.0), shifted);
        CHECK(worst_difference_m(got, shifted) > 1e3 * kExactM);
    }
}

TEST_CASE("correct_scan gives NaN columns for readings without a return and rejects wrong sizes") {
    const ScanGeometry geometry = ScanGeometry::utm30lx();
    const Corrector corrector(geometry, correction_installation());
    const Eigen::Index n = geometry.step_count();
    Eigen::ArrayXd ranges = Eigen::ArrayXd::Constant(n, 2.0), pans = Eigen::ArrayXd::Zero(n);
    ranges[0] = kNaN;
    ranges[1] = 0.0;
    ranges[2] = -1.0;
    ranges[3] = std::numeric_limits<double>::infinity();
    pans[4] = kNaN;
    Eigen::Matrix3Xd points(3, n);
    corrector.correct_scan(ranges, pans, 0.0, points);
    for (int j = 0; j < 5; ++j) {
        INFO("column " << j);
        CHECK(points.col(j).array().isNaN().all());
    }
    CHECK(points.rightCols(n - 5).allFinite());

    Eigen::Matrix3Xd short_points(3, n - 1);
    CHECK_THROWS_AS(corrector.correct_scan(ranges, pans, 0.0, short_points), std::invalid_argument);
    CHECK_THROWS_AS(corrector.correct_scan(ranges.head(n - 1), pans.head(n - 1), 0.0, points.leftCols(n - 1)),
                    std::invalid_argument);

    SECTION("a strided output view gets the same values") {
        Eigen::MatrixXd wide = Eigen::MatrixXd::Zero(4, n);
        corrector.correct_scan(ranges, pans, 0.0, wide.topRows(3));
        CHECK(worst_difference_m(wide.topRows(3).rightCols(n - 5), points.rightCols(n - 5)) == 0.0);
        CHECK(wide.row(3).isZero());
    }
}

TEST_CASE("correct_sweep applies the latency through the pan rate and the tilt per scan") {
    RigInstallation rig = correction_installation();
    r2d::sim::SweepSpec spec;
    spec.rig.installation = rig;
    spec.range.sigma_mm = 10.0;
    spec.travel_rad = deg(40.0);  // 80 scans: enough to see every path
    spec.tilt_rad = deg(4.0);
    Sweep sweep = r2d::sim::synthesize_sweep(test::analysis_room(), spec);
    REQUIRE(sweep.check());
    // A tilt that changes between scans (held within each), and a few invalid rays.
    for (Eigen::Index s = 40; s < sweep.scan_count(); ++s)
        sweep.tilt_rad.segment(s * sweep.steps_per_scan(), sweep.steps_per_scan()).setConstant(deg(-3.0));
    sweep.range_m[5] = kNaN;
    sweep.time_s[77] = kNaN;

    const Corrector corrector(sweep.geometry, rig);
    const Eigen::Matrix3Xd got = corrector.correct_sweep(sweep);
    REQUIRE(got.cols() == sweep.ray_count());

    const Eigen::ArrayXd rate = sweep.pan_rate_rad_per_s();
    double worst = 0.0;
    Eigen::Index nan_columns = 0;
    for (Eigen::Index s = 0; s < sweep.scan_count(); ++s)
        for (std::int32_t step = sweep.geometry.first_step(); step <= sweep.geometry.last_step(); ++step) {
            const Eigen::Index k = sweep.index(s, step);
            if (!sweep.valid(k)) {
                nan_columns += got.col(k).array().isNaN().all() ? 1 : 0;
                continue;
            }
            const double pan_true = sweep.pan_rad[k] - rig.latency_s * rate[k];
            const Eigen::Vector3d want =
                point_in_pan(sweep.range_m[k], sweep.theta_rad(step), pan_true, sweep.tilt_rad[k], rig);
            worst = std::max(worst, (got.col(k) - want).cwiseAbs().maxCoeff());
        }
    CHECK(worst < kExactM);
    CHECK(nan_columns == 2);

    SECTION("the latency term is really applied (without it the points move by ~ρ·δt·ω)") {
        RigInstallation no_latency = rig;
        no_latency.latency_s = 0.0;
        const Eigen::Matrix3Xd without = Corrector(sweep.geometry, no_latency).correct_sweep(sweep);
        const Eigen::ArrayXd moved = (got - without).colwise().norm().transpose().array();
        const double most_m = moved.isNaN().select(0.0, moved).maxCoeff();
        // ≥ 1 m reach · 4 ms · 20°/s ≈ 1.4 mm at the nearest wall.
        CHECK(most_m > 1e-3);
    }
    SECTION("a sweep whose geometry differs from the corrector's is refused") {
        PpValues pp = ScanGeometry::utm30lx().pp();
        pp.amax = 1000;
        const auto other = ScanGeometry::from_pp(pp);
        REQUIRE(other.has_value());
        const Corrector narrow(*other, rig);
        Eigen::Matrix3Xd points(3, sweep.ray_count());
        CHECK_THROWS_AS(narrow.correct_sweep(sweep, points), std::invalid_argument);
    }
}
