// The pipelines end to end on in-process sweeps of the §3.1 room: each recovers the installation
// within a few of its own reported standard deviations, reports its diagnostics, measures its
// quality on the corrected sweep, and turns bad input into ok = false with a reason.
#include "calib_scenes.hpp"

#include "r2d/calib/pipeline.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

using namespace r2d::calib;
using r2d::calib::test::deg;
using r2d::calib::test::to_deg;

using r2d::calib::test::kNaN;

namespace {

constexpr double kPipelineSigmaMm = 10.0;

RigInstallation truth() {
    RigInstallation rig;
    rig.alpha_rad = deg(3.0);
    rig.gamma_rad = deg(-0.5);
    rig.t_m = {0.018, -0.012, 0.0};
    return rig;
}

const Sweep& pipeline_room_sweep() {
    static const Sweep sweep = test::sweep_of(test::analysis_room(), truth(), kPipelineSigmaMm, 3);
    return sweep;
}

// What range noise alone leaves on the §3.1 room's ceiling (2 m above the rig, flat): a reading's
// noise σ along the ray is σ·cos(incidence) along the normal, so over the ceiling's rays the mean
// |deviation| is σ·√(2/π)·mean(cos) and the share within ±15 mm mean(erf(15 mm/(√2·σ·cos))).
struct NoiseFloor {
    double mean_abs_m = 0.0;
    double within_fraction = 0.0;
};
NoiseFloor ceiling_noise_floor(const Sweep& sweep, const RigInstallation& rig) {
    const double sigma_m = kPipelineSigmaMm * 1e-3;
    double sum_cos = 0.0, sum_within = 0.0;
    int n = 0;
    for (Eigen::Index s = 0; s < sweep.scan_count(); ++s)
        for (std::int32_t step = sweep.geometry.first_step(); step <= sweep.geometry.last_step(); ++step) {
            const Eigen::Index k = sweep.index(s, step);
            if (!sweep.valid(k)) continue;
            const Ray ray = ray_in_pan(sweep.theta_rad(step), sweep.pan_rad[k], sweep.tilt_rad[k], rig);
            const Eigen::Vector3d p = ray.origin_m + (sweep.range_m[k] + rig.range_offset_m) * ray.direction;
            if (std::abs(p.z() - 2.0) > 0.06 || ray.direction.z() <= 0.0) continue;
            const double c = ray.direction.z();
            sum_cos += c;
            sum_within += std::erf(0.015 / (std::sqrt(2.0) * sigma_m * c));
            ++n;
        }
    return {sigma_m * std::sqrt(2.0 / std::numbers::pi) * sum_cos / n, sum_within / n};
}

// |estimate − truth| within `k` reported sigmas, for an estimated, observable parameter.
void check_recovered(const CalibrationResult& r, Param p, double k = 5.0) {
    const ParamEstimate& e = r.estimate(p);
    const double scale = display_scale(p);
    INFO(name(p) << ": estimate " << e.value * scale << " truth " << get(truth(), p) * scale << " sigma "
                 << e.sigma * scale << " " << display_unit(p));
    REQUIRE(e.estimated);
    REQUIRE(e.observable);
    REQUIRE(e.sigma > 0.0);
    CHECK(std::abs(e.value - get(truth(), p)) < k * e.sigma);
}

}  // namespace

TEST_CASE("pipeline names") {
    for (const Pipeline p : {Pipeline::uncalibrated, Pipeline::paper, Pipeline::joint})
        CHECK(pipeline_from_name(to_string(p)) == p);
    CHECK_FALSE(pipeline_from_name("zeng"));
    CHECK_FALSE(pipeline_from_name(""));
}

TEST_CASE("bad input is a failed result with a reason, for every pipeline") {
    Sweep empty;
    Sweep no_returns = test::sweep_of(test::analysis_room(), truth(), kPipelineSigmaMm, 4, 1.0, 20.0);
    no_returns.range_m.setConstant(kNaN);
    Sweep bad_time = test::sweep_of(test::analysis_room(), truth(), kPipelineSigmaMm, 4, 1.0, 20.0);
    bad_time.time_s[100] = kNaN;
    Sweep wrong_size = bad_time;
    wrong_size.time_s[100] = 0.0;
    wrong_size.pan_rad.conservativeResize(10);
    RigInstallation nan_initial;
    nan_initial.gamma_rad = kNaN;

    struct Case {
        const char* legend;
        const Sweep* sweep;
        RigInstallation initial;
        const char* reason;
    };
    const Case cases[] = {
        {"no scans", &empty, {}, "too few valid rays"},
        {"no returns", &no_returns, {}, "too few valid rays: 0"},
        {"NaN ray time", &bad_time, {}, "invalid sweep: time_s of ray 100"},
        {"arrays of the wrong size", &wrong_size, {}, "invalid sweep: pan_rad"},
        {"NaN initial", &pipeline_room_sweep(), nan_initial, "initial installation"},
    };
    for (const Case& c : cases)
        for (const Pipeline p : {Pipeline::uncalibrated, Pipeline::paper, Pipeline::joint}) {
            PipelineOutcome out;
            REQUIRE_NOTHROW(out = run_pipeline(p, *c.sweep, c.initial));
            INFO(c.legend << ", " << to_string(p) << ": " << out.result.failure);
            CHECK_FALSE(out.result.ok);
            CHECK(out.result.pipeline == to_string(p));
            CHECK(out.result.failure.find(c.reason) != std::string::npos);
            CHECK(out.result.params.size() == kAllParams.size());
        }
}

TEST_CASE("uncalibrated: the initial installation as is, and its metrics tell a wrong one from the truth") {
    const PipelineOutcome zero = run_pipeline(Pipeline::uncalibrated, pipeline_room_sweep(), RigInstallation{});
    REQUIRE(zero.result.ok);
    CHECK(zero.result.installation.alpha_rad == 0.0);
    for (const ParamEstimate& e : zero.result.params) CHECK_FALSE(e.estimated);
    REQUIRE(zero.metrics.has_ceiling);

    // Corrected with the truth, the ceiling is at the noise floor (5% covers the plane fit and
    // the 1 mm quantisation), and so is the share inside ±15 mm (its binomial standard error is
    // < 0.1%; 1% covers the same).
    const PipelineOutcome exact = run_pipeline(Pipeline::uncalibrated, pipeline_room_sweep(), truth());
    REQUIRE(exact.result.ok);
    REQUIRE(exact.metrics.has_ceiling);
    const DeviationStats& at_truth = exact.metrics.ceiling.stats;
    const NoiseFloor floor = ceiling_noise_floor(pipeline_room_sweep(), truth());
    CHECK(at_truth.mean_abs_m == Approx(floor.mean_abs_m).epsilon(0.05));
    CHECK(at_truth.within_fraction == Approx(floor.within_fraction).margin(0.01));

    // With α = 3° uncorrected the two half sweeps see the ceiling ±α·r apart; the segmentation's
    // 6 cm gate keeps only the nearer part of it, but what is kept is still far off the floor:
    // many times the standard error of a mean |dev| (σ·0.6/√n, < 0.1 mm here).
    const DeviationStats& wrong = zero.metrics.ceiling.stats;
    const double se_m = 0.6 * kPipelineSigmaMm * 1e-3 / std::sqrt(static_cast<double>(wrong.points));
    CHECK(wrong.mean_abs_m > at_truth.mean_abs_m + 20.0 * se_m);
    CHECK(wrong.thickness_m > at_truth.thickness_m + 0.01);
}

TEST_CASE("paper: α from the bias stage, γ and t from Alismail, within their sigmas, front/followed diagnostics") {
    const PipelineOutcome out = run_pipeline(Pipeline::paper, pipeline_room_sweep(), RigInstallation{});
    INFO(out.result.failure);
    REQUIRE(out.result.ok);
    CHECK(out.result.pipeline == "paper");
    REQUIRE(out.bias);
    CHECK(out.bias->ok);
    check_recovered(out.result, Param::alpha);
    CHECK(out.result.installation.alpha_rad == out.bias->alpha_rad);
    check_recovered(out.result, Param::gamma);
    check_recovered(out.result, Param::tx);
    check_recovered(out.result, Param::ty);
    // δρ from the bias stage's pair sums (Alismail holds it: it cannot observe it).
    check_recovered(out.result, Param::drho);
    CHECK(out.result.installation.range_offset_m == out.bias->range_offset_m);
    CHECK(out.result.estimate(Param::drho).sigma == out.bias->range_offset_sigma_m);
    for (const Param p : out.result.covariance_params) CHECK(p != Param::drho);
    for (const char* key : {"alpha_front_deg", "alpha_followed_deg", "alpha_front_minus_followed_deg", "e2_mm",
                            "drho_front_mm", "drho_front_minus_followed_mm", "ceiling_height_m"})
        CHECK(out.result.diagnostic(key).has_value());
    const double front = *out.result.diagnostic("alpha_front_deg");
    const double followed = *out.result.diagnostic("alpha_followed_deg");
    CHECK(*out.result.diagnostic("alpha_front_minus_followed_deg") == Approx(front - followed).margin(1e-12));
    CHECK(front == Approx(to_deg(out.result.estimate(Param::alpha).value)).margin(1e-12));
    REQUIRE(out.metrics.has_ceiling);
    CHECK(out.result.seconds > 0.0);
}

TEST_CASE("joint: every observable parameter within its sigma, and the ceiling at the noise floor") {
    const PipelineOutcome out = run_pipeline(Pipeline::joint, pipeline_room_sweep(), RigInstallation{});
    INFO(out.result.failure);
    REQUIRE(out.result.ok);
    CHECK(out.result.pipeline == "joint");
    for (const Param p : {Param::alpha, Param::gamma, Param::tx, Param::ty}) check_recovered(out.result, p);
    CHECK_FALSE(out.planes.empty());
    REQUIRE(out.metrics.has_ceiling);
    // The corrected ceiling's mean |deviation| from its own fitted plane is at the noise floor
    // within 5% (the target), and so is the share within ±15 mm.
    const NoiseFloor floor = ceiling_noise_floor(pipeline_room_sweep(), truth());
    CHECK(out.metrics.ceiling.stats.mean_abs_m == Approx(floor.mean_abs_m).epsilon(0.05));
    CHECK(out.metrics.ceiling.stats.within_fraction == Approx(floor.within_fraction).margin(0.01));
}

TEST_CASE("a ceiling-only scene: the paper pipeline does not invent γ and t") {
    const Sweep sweep =
        test::sweep_of(test::ceiling_only_room(), truth(), kPipelineSigmaMm, 5, test::kCeilingOnlyRigHeightM);
    const PipelineOutcome out = run_pipeline(Pipeline::paper, sweep, RigInstallation{});
    INFO(out.result.failure);
    if (out.result.ok)
        for (const Param p : {Param::gamma, Param::tx, Param::ty}) {
            INFO(name(p));
            CHECK_FALSE(out.result.estimate(p).observable);
        }
    else
        CHECK_FALSE(out.result.failure.empty());
}
