// The change test of the bias stage (bias_change.hpp): a sweep during which α changed is found
// and failed as a mixed sweep, at the scan where the simulator changed it; a sweep with one α,
// also under a leaning ceiling, is not. Tolerances from the test's own σ of the step.
#include "calib_scenes.hpp"

#include "r2d/calib/bias.hpp"
#include "r2d/calib/bias_change.hpp"
#include "r2d/sim/rig.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <cstdint>

using namespace r2d;
using namespace r2d::calib;
using calib::test::deg;
using calib::test::to_deg;

namespace {

constexpr double kSweepS = 18.0;  // 360° at the default 20°/s

/// The §3.1 room at α, σ `sigma_mm`; α + `knock_deg` from `knock_fraction` of the sweep's time on
/// (none when knock_deg is 0); the ceiling leaning by `lean_deg`.
Sweep knocked_sweep(double alpha_deg, double knock_deg, double knock_fraction, double sigma_mm, std::uint64_t seed,
                    double lean_deg = 0.0) {
    sim::SweepSpec spec;
    spec.rig.installation = test::realistic_installation();
    spec.rig.installation.alpha_rad = deg(alpha_deg);
    spec.rig.placement.pan_origin_m = {0.0, 0.0, 1.0};
    spec.range.sigma_mm = sigma_mm;
    spec.seed = seed;
    if (knock_deg != 0.0) {
        RigInstallation knocked = spec.rig.installation;
        knocked.alpha_rad += deg(knock_deg);
        spec.installation_changes.push_back({static_cast<std::int64_t>(knock_fraction * kSweepS * 1e9), knocked});
    }
    return sim::synthesize_sweep(test::analysis_room(lean_deg, 30.0), spec);
}

}  // namespace

TEST_CASE("a sweep with one alpha shows no change, at 10 and 30 mm and under a leaning ceiling") {
    struct Row {
        double sigma_mm;
        double lean_deg;
        std::uint64_t seed;
    };
    for (const Row row : {Row{10.0, 0.0, 31}, Row{10.0, 0.8, 32}, Row{30.0, 0.0, 33}, Row{30.0, 0.8, 34}}) {
        const Sweep sweep = knocked_sweep(3.75, 0.0, 0.0, row.sigma_mm, row.seed, row.lean_deg);
        const BiasResult r = find_bias_angle(sweep);
        INFO("sigma " << row.sigma_mm << " mm, lean " << row.lean_deg << " deg: " << r.failure << ", max t "
                      << r.change.max_t << ", chi2 " << r.change.between_scan_chi2);
        REQUIRE(r.ok);
        CHECK(r.change.evaluated);
        CHECK_FALSE(r.change.detected);
        CHECK(r.change.max_t < BiasOptions{}.change.t_threshold);
        // The within-scan scale is the range noise (the normalised residual's σ).
        CHECK(r.change.within_scan_sigma_m * 1000.0 == Approx(row.sigma_mm).epsilon(0.15));
        // The lean is in the model: the scans agree with it to within their noise.
        CHECK(r.change.between_scan_chi2 < 1.3);
        CHECK(r.change.scans_used > 600);
    }
}

TEST_CASE("a knock at a known scan is found there and the sweep is failed as mixed, whichever half it falls in") {
    for (const double fraction : {0.25, 0.5, 0.75}) {
        const Sweep sweep = knocked_sweep(3.75, 0.05, fraction, 10.0, 41 + static_cast<std::uint64_t>(fraction * 8));
        const BiasResult r = find_bias_angle(sweep);
        INFO("knock at " << fraction << ": " << r.failure << ", max t " << r.change.max_t << " at "
                         << r.change.change_fraction << ", step " << to_deg(r.change.step_rad) << " +- "
                         << to_deg(r.change.step_sigma_rad));
        CHECK_FALSE(r.ok);
        CHECK_THAT(r.failure, Catch::StartsWith("mixed sweep: "));
        REQUIRE(r.change.detected);
        CHECK(r.change.change_fraction == Approx(fraction).margin(0.03));
        CHECK(std::abs(r.change.step_rad - deg(0.05)) < 5.0 * r.change.step_sigma_rad);
    }
}

TEST_CASE("the 3.75 to 4.75 degree knock a quarter into the sweep is failed as mixed, not applied part-way") {
    const Sweep sweep = knocked_sweep(3.75, 1.0, 0.25, 10.0, 51);
    const BiasResult r = find_bias_angle(sweep);
    INFO(r.failure);
    CHECK_FALSE(r.ok);
    CHECK_THAT(r.failure, Catch::StartsWith("mixed sweep: α changed by +1.0"));
    CHECK(r.change.change_fraction == Approx(0.25).margin(0.01));
}

TEST_CASE("the change test reports a sweep too short to test instead of passing it") {
    const Sweep sweep = knocked_sweep(3.75, 0.0, 0.0, 10.0, 61);
    const Sweep short_sweep = test::head(sweep, 30);
    const BiasChange c = test_bias_change(short_sweep, deg(3.75), 0.015, BiasOptions{});
    CHECK_FALSE(c.evaluated);
    CHECK_FALSE(c.detected);
    CHECK_THAT(c.failure, Catch::Contains("needs 40 scans"));
}
