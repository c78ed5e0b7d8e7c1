// The bias stage (Algorithm 1, FindBiasAngle, with the ceiling-tilt fix) against the truth of the
// simulator's rig. Tolerances come from the noise: |error| < 5σ of the estimator's own reported
// σ, that σ against the Fisher bound of the very pairs it used and against calibration.md §3.3,
// and every bias the model predicts (ceiling tilt, δρ) computed from the same pairs. Each sweep is
// synthesised once and shared by the sections that read it.
#include "calib_scenes.hpp"

#include "r2d/calib/bias.hpp"
#include "r2d/common/units.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

using namespace r2d;
using namespace r2d::calib;
using calib::test::deg;
using calib::test::to_deg;

namespace {

using r2d::units::kPi;

RigInstallation with_alpha(double alpha_deg) {
    RigInstallation rig;
    rig.alpha_rad = deg(alpha_deg);
    return rig;
}

/// The paper's synthetic case: α = 5° under a flat ceiling 2 m above, nothing else in range.
const Sweep& ceiling_only_5deg() {
    static const Sweep s = test::sweep_of(test::ceiling_only_room(), with_alpha(5.0), 10.0, 11,
                                          test::kCeilingOnlyRigHeightM);
    return s;
}

/// The §3.1 room, α = 3.75°, and mount offsets the symmetric-pair estimator must ignore (§4.3).
RigInstallation mounted_3_75() {
    RigInstallation rig = with_alpha(3.75);
    rig.gamma_rad = deg(0.5);
    rig.t_m = {0.020, 0.010, 0.0};
    rig.tilt_lever_arm_m = {0.0, 0.0, 0.05};
    return rig;
}
const Sweep& room_mounted() {
    static const Sweep s = test::sweep_of(test::analysis_room(), mounted_3_75(), 10.0, 12);
    return s;
}

/// §4.4: the ceiling tilted by 0.5°. The room's tilt axis at 180° leans the ceiling's upward
/// normal toward azimuth 90° (R_axis(β)·ẑ leans toward axis − 90°), i.e. φ₀ = 90°.
constexpr double kTiltDeg = 0.5;
constexpr double kTiltAzimuthDeg = 90.0;
const Sweep& room_tilted() {
    static const Sweep s = test::sweep_of(test::analysis_room(kTiltDeg, kTiltAzimuthDeg + 90.0), with_alpha(2.0), 10.0, 13);
    return s;
}

const Sweep& room_sigma30() {
    static const Sweep s = test::sweep_of(test::analysis_room(), with_alpha(-3.0), 30.0, 14);
    return s;
}

constexpr double kRangeOffsetM = 0.020;
const Sweep& room_range_offset() {
    static const Sweep s = [] {
        RigInstallation rig = with_alpha(5.0);
        rig.range_offset_m = kRangeOffsetM;
        return test::sweep_of(test::analysis_room(), rig, 10.0, 15);
    }();
    return s;
}

/// The ceiling-only scene (ceiling at z = 52 m, rig at 50 m) with clutter: lamps hanging 0.3 m
/// under the ceiling, and a large flat panel only 0.10 m under it on the +x side — within the
/// first gate (0.15 m), so only a recompute with a tighter one removes it.
sim::Scene cluttered_ceiling() {
    const sim::Scene base = test::ceiling_only_room();
    std::vector<sim::Box> boxes;
    const auto lamp = [&](double x, double y) {
        boxes.push_back(sim::Box{{x - 0.25, y - 0.25, 51.60}, {x + 0.25, y + 0.25, 51.70}, 0.5});
    };
    lamp(-1.5, 1.0);
    lamp(2.0, -1.8);
    lamp(-0.6, -2.0);
    lamp(1.2, 1.6);
    lamp(-2.4, -0.4);
    boxes.push_back(sim::Box{{0.6, -1.5, 51.85}, {3.0, 1.5, 51.90}, 0.5});
    return sim::Scene(base.room(), boxes);
}
const Sweep& clutter_5deg() {
    static const Sweep s = test::sweep_of(cluttered_ceiling(), with_alpha(5.0), 10.0, 16, test::kCeilingOnlyRigHeightM);
    return s;
}

/// A short sweep (20° of pan, 40 scans) of `scene`: enough for the degenerate and bad-input cases.
Sweep short_sweep(const sim::Scene& scene, double alpha_deg, double rig_height_m) {
    return test::sweep_of(scene, with_alpha(alpha_deg), 10.0, 17, rig_height_m, 20.0);
}
const Sweep& short_ceiling_sweep() {
    static const Sweep s = short_sweep(test::ceiling_only_room(), 5.0, test::kCeilingOnlyRigHeightM);
    return s;
}

/// Per-pair Fisher information for α, S²/(σ²·(cos²(θ−α) + cos²(θ+α))), summed: 1/√ of it is the
/// bound of the pairs' estimator with the tilt known.
double pair_bound_rad(const std::vector<RayPair>& pairs, double alpha_rad, double sigma_m) {
    double info = 0.0;
    for (const RayPair& p : pairs) {
        const double s = pair_residual_derivative(p, alpha_rad);
        const double c1 = std::cos(p.theta_rad - alpha_rad), c2 = std::cos(p.theta_rad + alpha_rad);
        info += s * s / (sigma_m * sigma_m * (c1 * c1 + c2 * c2));
    }
    return 1.0 / std::sqrt(info);
}

/// The linearised estimator's answer to a residual perturbation δf per pair:
/// Σ w·S·(−δf) / Σ w·S² (what α moves by when f is shifted by δf).
template <typename Perturbation>
double predicted_shift_rad(const std::vector<RayPair>& pairs, double alpha_rad, Perturbation&& delta_f) {
    double num = 0.0, den = 0.0;
    for (const RayPair& p : pairs) {
        const double s = pair_residual_derivative(p, alpha_rad);
        const double c1 = std::cos(p.theta_rad - alpha_rad), c2 = std::cos(p.theta_rad + alpha_rad);
        const double w = 1.0 / (c1 * c1 + c2 * c2);
        num -= w * s * delta_f(p);
        den += w * s * s;
    }
    return num / den;
}

// Range noise of the sweeps: σ plus the 1 mm quantisation (uniform: 1/√12 mm).
double noise_m(double sigma_mm) { return std::sqrt(sigma_mm * sigma_mm + 1.0 / 12.0) / 1000.0; }

}  // namespace

TEST_CASE("the pair residual vanishes at the true alpha, with d1 at -theta and d2 at +theta") {
    // The ray at nominal −θ fires at −θ + α, i.e. θ − α from the vertical: d1 = h/cos(θ − α).
    const double h = 2.0, theta = deg(30.0), alpha = deg(2.0);
    const RayPair p{0, theta, h / std::cos(theta - alpha), h / std::cos(theta + alpha), 0.0};
    CHECK(pair_residual(p, alpha) == Approx(0.0).margin(1e-12));
    CHECK(std::abs(pair_residual(p, -alpha)) > 0.05);  // the opposite sign is far off
    const double step = 1e-6;
    const double numeric = (pair_residual(p, alpha + step) - pair_residual(p, alpha - step)) / (2 * step);
    CHECK(pair_residual_derivative(p, alpha) == Approx(numeric).epsilon(1e-6));
}

TEST_CASE("alpha = 5 degrees under a flat ceiling: recovered with the sign, within 5 sigma, sigma near the bound") {
    const Sweep& sweep = ceiling_only_5deg();
    const double truth = deg(5.0);
    const BiasResult r = find_bias_angle(sweep);
    INFO(r.failure);
    REQUIRE(r.ok);
    INFO("alpha " << to_deg(r.alpha_rad) << " deg, sigma " << to_deg(r.alpha_sigma_rad) << " deg, pairs "
                  << r.front.pairs_used << ", E2 " << r.e2_m * 1e3 << " mm (excess " << r.e2_excess_m * 1e3 << " mm)");
    CHECK(r.alpha_rad > 0.0);
    CHECK(std::abs(r.alpha_rad - truth) < 5.0 * r.alpha_sigma_rad);
    // The paper's best synthetic error is 0.0095°; 5σ here is well inside it.
    CHECK(std::abs(to_deg(r.alpha_rad - truth)) < 0.0095);
    CHECK(r.recomputes == 0);
    CHECK(r.e2_excess_m < BiasOptions{}.epsilon_m);
    CHECK(std::abs(r.alpha_front_minus_followed_rad) <
          5.0 * std::hypot(r.front.alpha_sigma_rad, r.followed.alpha_sigma_rad));

    SECTION("the reported sigma on a half sweep with the tilt fitted is within 2x of the 180 degree bound (0.0015 deg)") {
        // §3.3's bound leaves the ceiling plane free (its tilt too), as the tilt fit does.
        CHECK(to_deg(r.front.alpha_sigma_rad) > 0.0015 / 2.0);
        CHECK(to_deg(r.front.alpha_sigma_rad) < 0.0015 * 2.0);
        // On a half revolution α and the tilt are correlated: ≈ 5.3-fold variance.
        CHECK(r.front.alpha_variance_inflation == Approx(5.3).epsilon(0.1));
    }
    SECTION("on the whole revolution sigma is within 2x of the 360 degree bound (0.00044 deg) and error < 5 sigma") {
        const std::vector<Eigen::Index> all = all_scans(sweep);
        const BiasEstimate e = estimate_bias(sweep, all);
        REQUIRE(e.ok);
        INFO("alpha " << to_deg(e.alpha_rad) << " sigma " << to_deg(e.alpha_sigma_rad));
        CHECK(std::abs(e.alpha_rad - truth) < 5.0 * e.alpha_sigma_rad);
        CHECK(to_deg(e.alpha_sigma_rad) > 0.00044 / 2.0);
        CHECK(to_deg(e.alpha_sigma_rad) < 0.00044 * 2.0);
        CHECK(e.alpha_variance_inflation < 1.1);  // a full turn decorrelates α and the tilt
        CHECK(to_deg(e.ceiling_tilt_rad) < 5.0 * to_deg(e.ceiling_tilt_sigma_rad) + 1e-9);
        // The reported σ is the pairs' own Fisher bound (the estimator is efficient per pair).
        const std::vector<RayPair> pairs = extract_ceiling_pairs(sweep, all, truth, BiasOptions{});
        CHECK(static_cast<int>(pairs.size()) == Approx(e.pairs_used).epsilon(0.01));
        CHECK(e.alpha_sigma_rad / pair_bound_rad(pairs, truth, noise_m(10.0)) == Approx(1.0).margin(0.1));
    }
    SECTION("the paper as published (no tilt fit) on the level ceiling: unbiased, sigma = the pairs' bound") {
        BiasOptions o;
        o.fit_ceiling_tilt = false;
        const BiasResult p = find_bias_angle(sweep, o);
        REQUIRE(p.ok);
        CHECK(std::abs(p.alpha_rad - truth) < 5.0 * p.alpha_sigma_rad);
        const SweepHalves halves = separate(sweep);
        const std::vector<RayPair> pairs = extract_ceiling_pairs(sweep, halves.front, truth, o);
        CHECK(p.alpha_sigma_rad / pair_bound_rad(pairs, truth, noise_m(10.0)) == Approx(1.0).margin(0.1));
    }
    SECTION("the extracted pairs are symmetric, in the window, and satisfy f = 0 to the noise") {
        const SweepHalves halves = separate(sweep);
        const std::vector<RayPair> pairs = extract_ceiling_pairs(sweep, halves.front, truth, BiasOptions{});
        REQUIRE(pairs.size() > 1000);
        double sum2 = 0.0;
        std::size_t outside_window = 0;
        for (const RayPair& p : pairs) {
            if (p.theta_rad < deg(5.0) - 1e-12 || p.theta_rad > deg(60.0) + 1e-12) ++outside_window;
            const double f = pair_residual(p, truth);
            sum2 += f * f;
        }
        CHECK(outside_window == 0);
        // f's variance is σ²·(cos²(θ−α) + cos²(θ+α)) ≤ 2σ².
        CHECK(std::sqrt(sum2 / static_cast<double>(pairs.size())) < std::sqrt(2.0) * noise_m(10.0) * 1.05);
    }
}

TEST_CASE("alpha = 3.75 degrees in the 3.1 room: mount offsets t = (20, 10) mm and gamma do not bias it") {
    const Sweep& sweep = room_mounted();
    const double truth = mounted_3_75().alpha_rad;
    const BiasResult r = find_bias_angle(sweep);
    INFO(r.failure);
    REQUIRE(r.ok);
    INFO("alpha " << to_deg(r.alpha_rad) << " deg, sigma " << to_deg(r.alpha_sigma_rad) << " deg, pairs "
                  << r.front.pairs_used << " rejected " << r.front.pairs_rejected);
    CHECK(std::abs(r.alpha_rad - truth) < 5.0 * r.alpha_sigma_rad);
    // In the room the walls cut the ceiling at 51–63°: fewer pairs than under an open ceiling,
    // still within 2x of the 180° bound.
    CHECK(to_deg(r.alpha_sigma_rad) < 0.0015 * 2.0);
    // Wall rays were seen and kept out of the pairs.
    CHECK(r.front.pairs_rejected > 1000);
    CHECK(std::abs(r.alpha_front_minus_followed_rad) <
          5.0 * std::hypot(r.front.alpha_sigma_rad, r.followed.alpha_sigma_rad));
}

TEST_CASE("a ceiling tilted 0.5 degrees toward azimuth 90: the half-pan bias, the front/followed diagnostic, the fix") {
    const Sweep& sweep = room_tilted();
    const double truth = deg(2.0);
    const double beta = deg(kTiltDeg), phi0 = deg(kTiltAzimuthDeg);
    const SweepHalves halves = separate(sweep);

    SECTION("without the fix scan_front is biased by -(2/pi) beta sin phi0, and the difference is twice that") {
        BiasOptions o;
        o.fit_ceiling_tilt = false;
        // The estimate of the first attempt, at the default gates: recomputes tighten the gates
        // around a model that lacks the lean, which only selects pairs differently.
        o.max_recomputes = 0;
        const BiasResult r = find_bias_angle(sweep, o);
        INFO(r.failure);
        INFO("front " << to_deg(r.front.alpha_rad) << " followed " << to_deg(r.followed.alpha_rad) << " diff "
                      << to_deg(r.alpha_front_minus_followed_rad));
        REQUIRE(r.front.ok);
        REQUIRE(r.followed.ok);
        // The exact prediction: the lean −β·cos(φ − φ₀) of each pair, averaged by the estimator's
        // own weights over the pairs it used.
        const auto lean = [&](const RayPair& p) { return -beta * std::cos(p.pan_rad - phi0); };
        const std::vector<RayPair> front_pairs = extract_ceiling_pairs(sweep, halves.front, truth, o);
        const std::vector<RayPair> followed_pairs = extract_ceiling_pairs(sweep, halves.followed, truth, o);
        const auto lean_f = [&](const RayPair& p) { return pair_residual_derivative(p, truth) * lean(p); };
        const double front_pred = truth - predicted_shift_rad(front_pairs, truth, lean_f);
        const double followed_pred = truth - predicted_shift_rad(followed_pairs, truth, lean_f);
        INFO("predicted front " << to_deg(front_pred) << " followed " << to_deg(followed_pred));
        CHECK(std::abs(r.front.alpha_rad - front_pred) < 5.0 * r.front.alpha_sigma_rad);
        CHECK(std::abs(r.followed.alpha_rad - followed_pred) < 5.0 * r.followed.alpha_sigma_rad);
        // The closed forms of §4.4 assume the same information in every scan; in the 6 × 5 m
        // room the scans along y (where the lean is largest for φ₀ = 90°) meet the walls sooner
        // and weigh less, so they hold to within 10%.
        CHECK(to_deg(r.front.alpha_rad - truth) == Approx(to_deg(-2.0 / kPi * beta)).epsilon(0.1));
        CHECK(to_deg(r.alpha_front_minus_followed_rad) == Approx(to_deg(-4.0 / kPi * beta)).epsilon(0.1));
        // A front α that far off does not validate on scan_followed: reported, not accepted.
        CHECK_FALSE(r.ok);
        CHECK_THAT(r.failure, Catch::Contains("validation failed"));
        CHECK(r.recomputes == o.max_recomputes);
        // The other two remedies of §4.4: average the halves, or use the whole revolution.
        const double mean_halves = 0.5 * (r.front.alpha_rad + r.followed.alpha_rad);
        CHECK(std::abs(mean_halves - truth) < 5.0 * std::hypot(r.front.alpha_sigma_rad, r.followed.alpha_sigma_rad));
        const BiasEstimate full = estimate_bias(sweep, all_scans(sweep), o);
        REQUIRE(full.ok);
        INFO("full revolution without the fit " << to_deg(full.alpha_rad) << " +- " << to_deg(full.alpha_sigma_rad));
        CHECK(std::abs(full.alpha_rad - truth) < 5.0 * full.alpha_sigma_rad);
    }
    SECTION("with the tilt fitted scan_front alone is unbiased, and beta and phi0 are recovered") {
        const BiasResult r = find_bias_angle(sweep);
        INFO(r.failure);
        REQUIRE(r.ok);
        INFO("alpha " << to_deg(r.alpha_rad) << " sigma " << to_deg(r.alpha_sigma_rad) << " beta "
                      << to_deg(r.front.ceiling_tilt_rad) << " +- " << to_deg(r.front.ceiling_tilt_sigma_rad)
                      << " toward " << to_deg(r.front.ceiling_tilt_azimuth_rad));
        CHECK(r.alpha_rad > 0.0);  // +2° is recovered as +2°
        CHECK(std::abs(r.alpha_rad - truth) < 5.0 * r.alpha_sigma_rad);
        CHECK(std::abs(r.front.ceiling_tilt_rad - beta) < 5.0 * r.front.ceiling_tilt_sigma_rad);
        CHECK(std::abs(r.front.ceiling_tilt_azimuth_rad - phi0) < 5.0 * r.front.ceiling_tilt_sigma_rad / beta);
        CHECK(std::abs(r.alpha_front_minus_followed_rad) <
              5.0 * std::hypot(r.front.alpha_sigma_rad, r.followed.alpha_sigma_rad));
    }
}

TEST_CASE("alpha = -10 degrees from a start at 0, panning the other way under a tilted ceiling") {
    // The edge of the documented convergence range, with the pan decreasing (scan_front is
    // [0°, −180°)) and a 0.3° ceiling tilt toward azimuth −60° (room tilt axis at 30°).
    static const Sweep sweep = [] {
        sim::Room room = test::ceiling_only_room().room();
        room.ceiling_tilt_deg = 0.3;
        room.ceiling_tilt_axis_deg = 30.0;
        sim::SweepSpec spec;
        spec.rig.installation = with_alpha(-10.0);
        spec.rig.placement.pan_origin_m = {0.0, 0.0, test::kCeilingOnlyRigHeightM};
        spec.range.sigma_mm = 10.0;
        spec.pan_speed_rad_per_s = -deg(20.0);
        spec.seed = 19;
        return sim::synthesize_sweep(sim::Scene(room, {}), spec);
    }();
    const BiasResult r = find_bias_angle(sweep);
    INFO(r.failure);
    REQUIRE(r.ok);
    INFO("alpha " << to_deg(r.alpha_rad) << " sigma " << to_deg(r.alpha_sigma_rad) << " beta "
                  << to_deg(r.front.ceiling_tilt_rad) << " toward " << to_deg(r.front.ceiling_tilt_azimuth_rad));
    CHECK(std::abs(r.alpha_rad - deg(-10.0)) < 5.0 * r.alpha_sigma_rad);
    CHECK(std::abs(r.front.ceiling_tilt_rad - deg(0.3)) < 5.0 * r.front.ceiling_tilt_sigma_rad);
    CHECK(std::abs(r.front.ceiling_tilt_azimuth_rad - deg(-60.0)) <
          5.0 * r.front.ceiling_tilt_sigma_rad / deg(0.3));
}

TEST_CASE("sigma = 30 mm: alpha = -3 degrees within 5 sigma, sigma three times the 10 mm bound") {
    const Sweep& sweep = room_sigma30();
    const BiasResult r = find_bias_angle(sweep);
    INFO(r.failure);
    REQUIRE(r.ok);
    INFO("alpha " << to_deg(r.alpha_rad) << " sigma " << to_deg(r.alpha_sigma_rad) << " E2 " << r.e2_m * 1e3);
    CHECK(r.alpha_rad < 0.0);
    CHECK(std::abs(r.alpha_rad - deg(-3.0)) < 5.0 * r.alpha_sigma_rad);
    CHECK(to_deg(r.alpha_sigma_rad) > 3.0 * 0.0015 / 2.0);
    CHECK(to_deg(r.alpha_sigma_rad) < 3.0 * 0.0015 * 2.0);
    // E2 carries the noise (≈ 1.2σ); the validated excess does not.
    CHECK(r.e2_m > 0.025);
    CHECK(r.e2_excess_m < BiasOptions{}.epsilon_m);
}

TEST_CASE("lamps and a low panel under the ceiling are rejected and alpha stays unbiased") {
    const Sweep& sweep = clutter_5deg();
    const double truth = deg(5.0);
    SECTION("the default gates: lamps fail the median gate, the panel goes on the recompute") {
        const BiasResult r = find_bias_angle(sweep);
        INFO(r.failure);
        REQUIRE(r.ok);
        INFO("alpha " << to_deg(r.alpha_rad) << " sigma " << to_deg(r.alpha_sigma_rad) << " recomputes "
                      << r.recomputes << " rejected " << r.front.pairs_rejected);
        CHECK(std::abs(r.alpha_rad - truth) < 5.0 * r.alpha_sigma_rad);
        CHECK(r.recomputes >= 1);
        CHECK(r.front.pairs_rejected > 1000);
    }
    SECTION("without the gates the same data give a biased alpha (the test can fail)") {
        BiasOptions o;
        o.ceiling_gate_m = 10.0;
        o.huber_m = 10.0;
        const BiasEstimate e = estimate_bias(sweep, separate(sweep).front, o);
        REQUIRE(e.ok);
        INFO("alpha " << to_deg(e.alpha_rad) << " sigma " << to_deg(e.alpha_sigma_rad));
        CHECK(std::abs(e.alpha_rad - truth) > 10.0 * e.alpha_sigma_rad);
    }
}

TEST_CASE("a range offset of 20 mm, fit_range_offset off: the predicted small bias without it, none with it given") {
    const Sweep& sweep = room_range_offset();
    const double truth = deg(5.0);
    BiasOptions off;
    off.fit_range_offset = false;
    const BiasResult r = find_bias_angle(sweep, off);
    INFO(r.failure);
    REQUIRE(r.ok);
    CHECK_FALSE(r.front.range_offset_fitted);
    CHECK(r.range_offset_m == 0.0);
    CHECK(r.range_offset_sigma_m == 0.0);
    // The readings are δρ short: f carries −δρ·(cos(θ−α) − cos(θ+α)) = −2·δρ·sin θ·sin α.
    const std::vector<RayPair> pairs = extract_ceiling_pairs(sweep, separate(sweep).front, truth, BiasOptions{});
    const double predicted = predicted_shift_rad(
        pairs, truth, [&](const RayPair& p) { return -2.0 * kRangeOffsetM * std::sin(p.theta_rad) * std::sin(truth); });
    INFO("alpha " << to_deg(r.alpha_rad) << " sigma " << to_deg(r.alpha_sigma_rad) << " predicted bias "
                  << to_deg(predicted));
    // ≈ δρ·sin α·cos θ / h: a few hundredths of a degree, far above σ (documented in BiasOptions).
    CHECK(std::abs(r.alpha_rad - truth - predicted) < 5.0 * r.alpha_sigma_rad);
    CHECK(std::abs(predicted) > 5.0 * r.alpha_sigma_rad);
    CHECK(std::abs(to_deg(predicted)) < 0.06);
    BiasOptions known = off;
    known.range_offset_m = kRangeOffsetM;
    const BiasResult k = find_bias_angle(sweep, known);
    REQUIRE(k.ok);
    CHECK(std::abs(k.alpha_rad - truth) < 5.0 * k.alpha_sigma_rad);
    CHECK(k.range_offset_m == kRangeOffsetM);
    // With the offset fitted (the default) the same sweep needs no δρ given.
    const BiasResult fitted = find_bias_angle(sweep);
    INFO(fitted.failure);
    REQUIRE(fitted.ok);
    INFO("fitted: alpha " << to_deg(fitted.alpha_rad) << " +- " << to_deg(fitted.alpha_sigma_rad) << " drho "
                          << fitted.range_offset_m * 1e3 << " +- " << fitted.range_offset_sigma_m * 1e3 << " mm");
    CHECK(std::abs(fitted.alpha_rad - truth) < 5.0 * fitted.alpha_sigma_rad);
    CHECK(std::abs(fitted.range_offset_m - kRangeOffsetM) < 5.0 * fitted.range_offset_sigma_m);
}

namespace {

/// The §3.1 room, α = 4°, range offset `drho_m`.
Sweep room_with_offset(double drho_m, std::uint64_t seed) {
    RigInstallation rig = with_alpha(4.0);
    rig.range_offset_m = drho_m;
    return test::sweep_of(test::analysis_room(), rig, 10.0, seed);
}

}  // namespace

TEST_CASE("delta rho = +-15 mm, alpha = 4 degrees: alpha, delta rho and the ceiling height from scan_front within 5 sigma") {
    const double truth = deg(4.0);
    for (const double drho : {0.015, -0.015}) {
        const Sweep sweep = room_with_offset(drho, drho > 0 ? 21 : 22);
        INFO("truth drho " << drho * 1e3 << " mm");
        const BiasResult r = find_bias_angle(sweep);
        INFO(r.failure);
        REQUIRE(r.ok);
        INFO("alpha " << to_deg(r.alpha_rad) << " +- " << to_deg(r.alpha_sigma_rad) << " deg, drho "
                      << r.range_offset_m * 1e3 << " +- " << r.range_offset_sigma_m * 1e3 << " mm (inflation "
                      << r.front.range_offset_variance_inflation << "), h " << r.front.ceiling_height_m << " +- "
                      << r.front.ceiling_height_sigma_m << " m, pairs " << r.front.pairs_used);
        REQUIRE(r.front.range_offset_fitted);
        CHECK(std::abs(r.alpha_rad - truth) < 5.0 * r.alpha_sigma_rad);
        CHECK(std::abs(r.range_offset_m - drho) < 5.0 * r.range_offset_sigma_m);
        // The room's ceiling is 2 m above the optical centre (no γ, no tilt).
        CHECK(std::abs(r.front.ceiling_height_m - 2.0) < 5.0 * r.front.ceiling_height_sigma_m);
        // σ_δρ: the sums' bound σ/√(2N) (h known) times √inflation; a few tenths of a mm here, far
        // below what α needs (δρ·sin α·cos θ / h: 0.3 mm is 0.0003°).
        const double h_known_bound = noise_m(10.0) / std::sqrt(2.0 * r.front.pairs_used);
        CHECK(r.range_offset_sigma_m / (h_known_bound * std::sqrt(r.front.range_offset_variance_inflation)) ==
              Approx(1.0).margin(0.15));
        CHECK(r.range_offset_sigma_m < 0.0005);
        CHECK(r.front.range_offset_variance_inflation > 10.0);
        CHECK(r.front.range_offset_variance_inflation < 100.0);
        // The followed half agrees, and E2 was taken at the front's δρ.
        CHECK(std::abs(r.range_offset_front_minus_followed_m) <
              5.0 * std::hypot(r.front.range_offset_sigma_m, r.followed.range_offset_sigma_m));
        CHECK(r.e2_excess_m < BiasOptions{}.epsilon_m);

        // Off (the paper as published), the same data show the bias δρ·sin α·cos θ / h that the
        // fit removes: predicted from the pairs, many σ, of δρ's sign (the test can fail).
        BiasOptions off;
        off.fit_range_offset = false;
        const BiasResult p = find_bias_angle(sweep, off);
        REQUIRE(p.ok);
        const std::vector<RayPair> pairs = extract_ceiling_pairs(sweep, separate(sweep).front, truth, off);
        const double predicted = predicted_shift_rad(
            pairs, truth, [&](const RayPair& q) { return -2.0 * drho * std::sin(q.theta_rad) * std::sin(truth); });
        INFO("off: alpha " << to_deg(p.alpha_rad) << " +- " << to_deg(p.alpha_sigma_rad) << ", predicted bias "
                           << to_deg(predicted));
        CHECK(predicted * drho > 0.0);
        CHECK(std::abs(predicted) > 8.0 * r.alpha_sigma_rad);
        CHECK(std::abs(p.alpha_rad - truth - predicted) < 5.0 * p.alpha_sigma_rad);
        CHECK(std::abs(p.alpha_rad - truth) > 5.0 * p.alpha_sigma_rad);
    }
}

TEST_CASE("alpha = 0 is no degeneracy for delta rho: it comes from the sums") {
    RigInstallation rig;
    rig.range_offset_m = 0.015;
    const Sweep sweep = test::sweep_of(test::ceiling_only_room(), rig, 10.0, 23, test::kCeilingOnlyRigHeightM, 180.0);
    BiasOptions o;
    o.fit_ceiling_tilt = false;  // half a revolution: estimate_bias on it alone
    const BiasEstimate e = estimate_bias(sweep, all_scans(sweep), o);
    INFO(e.failure);
    REQUIRE(e.ok);
    INFO("alpha " << to_deg(e.alpha_rad) << " +- " << to_deg(e.alpha_sigma_rad) << " drho " << e.range_offset_m * 1e3
                  << " +- " << e.range_offset_sigma_m * 1e3 << " mm, inflation " << e.range_offset_variance_inflation);
    CHECK(std::abs(e.alpha_rad) < 5.0 * e.alpha_sigma_rad);
    CHECK(std::abs(e.range_offset_m - 0.015) < 5.0 * e.range_offset_sigma_m);
    CHECK(e.range_offset_sigma_m < 0.0005);
    CHECK(std::abs(e.ceiling_height_m - 2.0) < 5.0 * e.ceiling_height_sigma_m);
}

TEST_CASE("scan_followed that disagrees with scan_front: validation fails after the recomputes, with the reason") {
    // The first half of the α = 5° sweep joined to a second half swept with α = 4°.
    sim::SweepSpec spec;
    spec.rig.installation = with_alpha(4.0);
    spec.rig.placement.pan_origin_m = {0.0, 0.0, test::kCeilingOnlyRigHeightM};
    spec.range.sigma_mm = 10.0;
    spec.seed = 18;
    spec.pan_start_rad = kPi;
    spec.start_time_s = 360 * 0.025;
    spec.travel_rad = kPi;
    Sweep spliced = test::head(ceiling_only_5deg(), 360);
    spliced.append(sim::synthesize_sweep(test::ceiling_only_room(), spec));
    REQUIRE(spliced.check());
    const BiasResult r = find_bias_angle(spliced);
    CHECK_FALSE(r.ok);
    CHECK_THAT(r.failure, Catch::Contains("validation failed"));
    CHECK(r.recomputes == BiasOptions{}.max_recomputes);
    CHECK(r.e2_excess_m > BiasOptions{}.epsilon_m);
    CHECK(to_deg(r.alpha_front_minus_followed_rad) == Approx(1.0).margin(0.01));
}

TEST_CASE("degenerate scenes and bad inputs are reported with a reason") {
    SECTION("an empty sweep") {
        const BiasResult r = find_bias_angle(Sweep{});
        CHECK_FALSE(r.ok);
        CHECK_THAT(r.failure, Catch::Contains("empty sweep"));
        const std::vector<Eigen::Index> none;
        CHECK_THAT(estimate_bias(Sweep{}, none).failure, Catch::Contains("empty sweep"));
    }
    SECTION("a sweep that fails its checks: NaN pan, a negative range") {
        Sweep bad = short_ceiling_sweep();
        bad.pan_rad[bad.index(3, 540)] = std::numeric_limits<double>::quiet_NaN();
        const BiasResult r = find_bias_angle(bad);
        CHECK_FALSE(r.ok);
        CHECK_THAT(r.failure, Catch::Contains("invalid sweep") && Catch::Contains("pan_rad"));
        Sweep negative = short_ceiling_sweep();
        negative.range_m[negative.index(2, 500)] = -1.0;
        CHECK_THAT(find_bias_angle(negative).failure, Catch::Contains("invalid sweep") && Catch::Contains("range_m"));
        Sweep inf = short_ceiling_sweep();
        inf.range_m[inf.index(2, 500)] = std::numeric_limits<double>::infinity();
        CHECK_THAT(estimate_bias(inf, all_scans(inf)).failure, Catch::Contains("invalid sweep"));
    }
    SECTION("all ranges NaN (no returns at all): too few ceiling pairs") {
        Sweep blank = short_ceiling_sweep();
        blank.range_m.setConstant(std::numeric_limits<double>::quiet_NaN());
        const BiasResult r = find_bias_angle(blank);
        CHECK_FALSE(r.ok);
        CHECK_THAT(r.failure, Catch::Contains("too few ceiling pairs"));
    }
    SECTION("no ceiling in range (a room 100 m high): too few ceiling pairs, walls are not a ceiling") {
        sim::Room room;
        room.min_xy_m = {-3.0, -2.5};
        room.max_xy_m = {3.0, 2.5};
        room.height_m = 100.0;
        const Sweep s = short_sweep(sim::Scene(room, {}), 5.0, 1.0);
        const BiasResult r = find_bias_angle(s);
        CHECK_FALSE(r.ok);
        CHECK_THAT(r.failure, Catch::Contains("too few ceiling pairs"));
        CHECK(r.front.pairs_used < BiasOptions{}.min_pairs);
    }
    SECTION("too few pairs: one scan and a narrow window") {
        const Sweep& s = short_ceiling_sweep();
        BiasOptions o;
        o.max_abs_theta_deg = 20.0;  // 61 pairs per scan
        const std::vector<Eigen::Index> one{0};
        const BiasEstimate e = estimate_bias(s, one, o);
        CHECK_FALSE(e.ok);
        CHECK_THAT(e.failure, Catch::Contains("too few ceiling pairs"));
    }
    SECTION("a short pan cannot separate alpha from the ceiling tilt: unobservable with the fit, fine without") {
        const Sweep& s = short_ceiling_sweep();
        const std::vector<Eigen::Index> all = all_scans(s);
        const BiasEstimate with_tilt = estimate_bias(s, all);
        CHECK_FALSE(with_tilt.ok);
        CHECK_THAT(with_tilt.failure, Catch::Contains("unobservable"));
        BiasOptions o;
        o.fit_ceiling_tilt = false;
        const BiasEstimate level = estimate_bias(s, all, o);
        REQUIRE(level.ok);
        CHECK(std::abs(level.alpha_rad - deg(5.0)) < 5.0 * level.alpha_sigma_rad);
        // And Algorithm 1 needs the second half to validate on.
        const BiasResult r = find_bias_angle(s, o);
        CHECK_FALSE(r.ok);
        CHECK_THAT(r.failure, Catch::Contains("scan_followed is empty"));
    }
    SECTION("an angle window too narrow to tell delta rho from the ceiling height: unobservable, fine without the fit") {
        const std::vector<Eigen::Index> front = separate(ceiling_only_5deg()).front;
        BiasOptions o;
        o.min_abs_theta_deg = 5.0;
        o.max_abs_theta_deg = 12.0;  // cos θ varies by 2% over it
        const BiasEstimate narrow = estimate_bias(ceiling_only_5deg(), front, o);
        INFO("inflation " << narrow.range_offset_variance_inflation << " failure: " << narrow.failure);
        CHECK_FALSE(narrow.ok);
        CHECK_THAT(narrow.failure, Catch::Contains("δρ is unobservable"));
        CHECK(narrow.range_offset_variance_inflation > o.max_range_offset_variance_inflation);
        const BiasResult r = find_bias_angle(ceiling_only_5deg(), o);
        CHECK_FALSE(r.ok);
        CHECK_THAT(r.failure, Catch::Contains("δρ is unobservable"));
        // The default window separates them with a modest inflation.
        const BiasEstimate wide = estimate_bias(ceiling_only_5deg(), front);
        REQUIRE(wide.ok);
        CHECK(wide.range_offset_variance_inflation < 100.0);
        // Without the fit the narrow window still gives α (at the given δρ).
        o.fit_range_offset = false;
        const BiasEstimate level = estimate_bias(ceiling_only_5deg(), front, o);
        REQUIRE(level.ok);
        CHECK(std::abs(level.alpha_rad - deg(5.0)) < 5.0 * level.alpha_sigma_rad);
    }
    SECTION("out-of-range options and scan indices") {
        const Sweep& s = short_ceiling_sweep();
        BiasOptions o;
        o.min_abs_theta_deg = 40.0;
        o.max_abs_theta_deg = 30.0;
        CHECK_THAT(find_bias_angle(s, o).failure, Catch::Contains("options"));
        o = BiasOptions{};
        o.huber_m = 0.0;
        CHECK_THAT(find_bias_angle(s, o).failure, Catch::Contains("huber_m"));
        o = BiasOptions{};
        o.ceiling_gate_m = std::numeric_limits<double>::quiet_NaN();
        CHECK_THAT(find_bias_angle(s, o).failure, Catch::Contains("ceiling_gate_m"));
        o = BiasOptions{};
        o.max_range_offset_variance_inflation = 0.5;
        CHECK_THAT(find_bias_angle(s, o).failure, Catch::Contains("max_range_offset_variance_inflation"));
        o = BiasOptions{};
        o.range_offset_m = std::numeric_limits<double>::infinity();
        CHECK_THAT(find_bias_angle(s, o).failure, Catch::Contains("range_offset_m"));
        const std::vector<Eigen::Index> outside{0, 40};
        CHECK_THAT(estimate_bias(s, outside).failure, Catch::Contains("outside"));
        CHECK(extract_ceiling_pairs(s, outside, 0.0, BiasOptions{}).empty());
    }
}
