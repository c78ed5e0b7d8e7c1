// The online bias controller (daemon/online_bias.hpp): the sign of the tilt compensation through
// the forward model, the α in use converging under noise without churning (against a controller
// that churns), a knock held on its first whole sweep and applied on the second (a mixed sweep
// never), rejections with their reasons, the rate limit, tilt quantisation at the PTU-D48E's
// resolutions and limits, and the real bias stage on synthetic sweeps taken at a commanded tilt.
#include "r2d/daemon/online_bias.hpp"

#include "r2d/calib/bias.hpp"
#include "r2d/calib/rig_model.hpp"
#include "r2d/sim/reference_scenes.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

using namespace r2d;
using namespace r2d::daemon;
using r2d::sim::reference::deg;
using r2d::sim::reference::to_deg;

namespace {

// ptu-d48e.md §5.1: tilt arc-seconds per position at ⅛ (and auto) step and at ½ step; §5.2: tilt
// −90°…+30°, TN −27999 / TX 9333 in ⅛ units.
constexpr double kTiltEighthArcsec = 11.571429;
constexpr double kTiltHalfArcsec = 46.2857;
constexpr TiltAxisUnit kD48eEighth{kTiltEighthArcsec, -27999, 9333};
constexpr TiltAxisUnit kD48eHalf{kTiltHalfArcsec, -6999, 2333};

double arcsec(double a) { return a / 3600.0 * 3.14159265358979323846 / 180.0; }

calib::BiasResult good(double alpha_rad, double sigma_rad) {
    calib::BiasResult r;
    r.ok = true;
    r.alpha_rad = alpha_rad;
    r.alpha_sigma_rad = sigma_rad;
    return r;
}
calib::BiasResult failed(std::string why) {
    calib::BiasResult r;
    r.failure = std::move(why);
    return r;
}

/// The fan's angle to the pan axis as the forward model builds it: the centreline beam (θ = 0)
/// through rig_model.hpp's chain at commanded tilt τ, measured in H (x toward +x_L).
double effective_alpha_from_model(const calib::RigInstallation& rig, double tilt_rad) {
    const Eigen::Vector3d u = calib::beam_direction_in_lidar(0.0, rig);
    const Eigen::Vector3d h = calib::mount_vector_in_head<double>(calib::lidar_vector_in_mount<double>(u, rig), tilt_rad, rig);
    return std::atan2(h.x(), h.z());
}

}  // namespace

TEST_CASE("the tilt enters with the sign of rig_model.hpp: alpha_measured = alpha_eff - tau - tau0") {
    struct Case {
        double alpha_deg, tilt_deg, tilt_zero_deg;
    };
    const auto c = GENERATE(Case{3.75, 0.0, 0.0}, Case{3.75, -3.75, 0.0}, Case{3.75, -3.0, 0.2}, Case{-2.0, 5.0, -0.3},
                            Case{0.0, 10.0, 0.0});
    calib::RigInstallation rig;
    rig.alpha_rad = deg(c.alpha_deg);
    rig.tilt_zero_error_rad = deg(c.tilt_zero_deg);
    rig.tilt_lever_arm_m = {0.0, 0.0, 0.05};  // moves the optical centre only
    rig.t_m = {0.02, -0.01, 0.0};
    OnlineBiasOptions o;
    o.tilt_zero_rad = rig.tilt_zero_error_rad;
    const OnlineBias ob(o);
    const double alpha_eff = effective_alpha_from_model(rig, deg(c.tilt_deg));
    INFO("alpha " << c.alpha_deg << " tilt " << c.tilt_deg << " tau0 " << c.tilt_zero_deg << ": alpha_eff "
                  << to_deg(alpha_eff));
    // The model's composition is exact about one axis: α_eff = α + τ + τ₀ ...
    CHECK(alpha_eff == Approx(rig.alpha_rad + deg(c.tilt_deg) + rig.tilt_zero_error_rad).margin(1e-12));
    // ... so the controller recovers the installation's α from the sweep's.
    CHECK(ob.alpha_from_effective(alpha_eff, deg(c.tilt_deg)) == Approx(rig.alpha_rad).margin(1e-12));
    // And the tilt it commands for that α levels the centreline to within half a position.
    const auto cmd = quantise_tilt(rig.alpha_rad + rig.tilt_zero_error_rad, kD48eEighth);
    REQUIRE(cmd);
    CHECK(std::abs(effective_alpha_from_model(rig, cmd->tilt_rad)) <= arcsec(kTiltEighthArcsec) / 2.0 + 1e-12);
}

namespace {
constexpr std::int64_t kSweepNs = 18'000'000'000;  // 360° at 20°/s
}  // namespace

TEST_CASE("noise alone: the alpha in use converges on the truth and changes only past the filter's sigma") {
    struct Case {
        const char* name;
        double sigma_deg;  // each sweep's σ
    };
    const auto c = GENERATE(Case{"10 mm range noise", 0.0015}, Case{"30 mm range noise", 0.0045});
    INFO(c.name);
    const double truth = deg(3.75);
    const double sigma = deg(c.sigma_deg);
    // A calibration 2σ off, with an honest σ; the filter must pull the α in use onto the truth.
    OnlineBias right({}, truth + 2.0 * sigma, sigma);
    OnlineBiasOptions churning;
    churning.apply_k_sigma = 0.0;
    OnlineBias wrong(churning, truth + 2.0 * sigma, sigma);
    std::mt19937_64 rng(20261216);
    std::normal_distribution<double> z(0.0, 1.0);
    constexpr int kSweeps = 2000;
    int right_moves = 0, wrong_moves = 0, not_fused = 0;
    double sum_sq = 0.0;
    for (int i = 1; i <= kSweeps; ++i) {
        const double measured = truth + sigma * z(rng);
        const BiasDecision d = right.update(good(measured, sigma), 0.0, i * kSweepNs, static_cast<std::uint64_t>(i));
        right_moves += d.changed() ? 1 : 0;
        not_fused += d.verdict == BiasVerdict::held || d.verdict == BiasVerdict::rejected ? 1 : 0;
        if (d.changed()) {
            // The α in use moves onto the filter's, and only when they differed by more than its σ.
            CHECK(d.alpha_rad == d.filter.alpha_rad);
            CHECK(std::abs(d.alpha_rad - d.alpha_before_rad) > d.filter.alpha_sigma_rad);
        }
        wrong_moves += wrong.update(good(measured, sigma), 0.0, i * kSweepNs, static_cast<std::uint64_t>(i)).changed() ? 1 : 0;
        if (i > 10) sum_sq += std::pow(right.alpha_rad() - truth, 2);
    }
    const double rms = std::sqrt(sum_sq / (kSweeps - 10));
    INFO("RMS(alpha - truth) " << rms / sigma << " sigma, moves " << right_moves << " (churning: " << wrong_moves << ")");
    CHECK(rms < 0.4 * sigma);
    CHECK_FALSE(right.filter_state().last_change);
    CHECK(not_fused < 20);        // 0.27 % of sweeps lie beyond 3σ
    CHECK(right_moves < 200);     // the correction does not churn with every sweep ...
    CHECK(wrong_moves > 1900);    // ... as it would with apply_k_sigma 0
}

TEST_CASE("a 1 degree mount knock is held on the first whole sweep, applied on the second, and then holds") {
    struct Case {
        const char* name;
        double step_deg;
        bool mixed_sweep_rejected;  // the sweep during which it happened
        BiasCorrectionMode mode;
    };
    const auto c = GENERATE(Case{"+1°, mixed sweep rejected, software", 1.0, true, BiasCorrectionMode::software},
                            Case{"+1°, a mixed sweep that slipped through, software", 1.0, false, BiasCorrectionMode::software},
                            Case{"-1°, mixed sweep rejected, tilt", -1.0, true, BiasCorrectionMode::tilt},
                            Case{"+1°, a mixed sweep that slipped through, tilt", 1.0, false, BiasCorrectionMode::tilt});
    INFO(c.name);
    OnlineBiasOptions o;
    o.mode = c.mode;
    calib::RigInstallation rig;
    rig.alpha_rad = deg(3.75);
    const double sigma = deg(0.0015);
    OnlineBias ob(o, rig.alpha_rad, deg(0.0005));
    ob.set_tilt_unit(kD48eEighth);
    std::mt19937_64 rng(7);
    std::normal_distribution<double> z(0.0, 1.0);
    std::uint64_t sweep_id = 0;
    // What the bias stage sees on a sweep at the tilt the controller commands (tilt mode) or at 0.
    const auto sweep = [&](double true_alpha_rad) {
        rig.alpha_rad = true_alpha_rad;
        const double tau = ob.tilt_command() ? ob.tilt_command()->tilt_rad : 0.0;
        ++sweep_id;
        return ob.update(good(effective_alpha_from_model(rig, tau) + sigma * z(rng), sigma), tau,
                         static_cast<std::int64_t>(sweep_id) * kSweepNs, sweep_id);
    };
    for (int i = 0; i < 5; ++i) CHECK(sweep(deg(3.75)).accepted());
    const double settled_before = ob.alpha_rad();
    const double after = deg(3.75 + c.step_deg);
    // The sweep during which it happened: rejected as mixed, or (had the change test missed it)
    // half-way, which the filter holds and never applies.
    ++sweep_id;
    if (c.mixed_sweep_rejected) {
        const BiasDecision d = ob.update(failed("mixed sweep: α changed by +1.0000° ± 0.0030° (t = 300.0 > 5.0) at pan 90.0°"),
                                         0.0, static_cast<std::int64_t>(sweep_id) * kSweepNs, sweep_id);
        CHECK(d.verdict == BiasVerdict::rejected);
        CHECK(d.reason.rfind("mixed sweep: ", 0) == 0);
    } else {
        const double tau = ob.tilt_command() ? ob.tilt_command()->tilt_rad : 0.0;
        calib::RigInstallation half = rig;
        half.alpha_rad = deg(3.75 + c.step_deg / 2.0);
        const BiasDecision d = ob.update(good(effective_alpha_from_model(half, tau), sigma), tau,
                                         static_cast<std::int64_t>(sweep_id) * kSweepNs, sweep_id);
        CHECK(d.verdict == BiasVerdict::held);
    }
    CHECK(ob.alpha_rad() == settled_before);
    // The first whole sweep after: held as a candidate (a lone outlier would look the same).
    {
        const BiasDecision d = sweep(after);
        INFO(d.describe());
        CHECK(d.verdict == BiasVerdict::held);
        CHECK(d.reason.rfind("held: ", 0) == 0);
        CHECK(ob.alpha_rad() == settled_before);
    }
    // The second confirms it: applied.
    {
        const BiasDecision d = sweep(after);
        INFO(d.describe());
        CHECK(d.verdict == BiasVerdict::applied);
        CHECK(d.reason.rfind("change confirmed: ", 0) == 0);
        CHECK(std::abs(ob.alpha_rad() - after) < 3.0 * sigma);
        REQUIRE(d.filter.last_change);
        CHECK(d.filter.last_change->sweep == sweep_id);
        if (c.mode == BiasCorrectionMode::tilt) {
            REQUIRE(d.tilt);
            CHECK(d.tilt->counts == tilt_command_counts(ob.alpha_rad(), kTiltEighthArcsec));
        } else {
            CHECK_FALSE(d.tilt);
        }
    }
    // Then it holds, at the new tilt too, and its σ falls: over 22 sweeps 1/√22 ≈ 0.21 of a
    // sweep's σ were α constant, more with the drift rate still uncertain.
    for (int i = 0; i < 20; ++i) {
        const BiasDecision d = sweep(after);
        INFO(d.describe());
        CHECK((d.verdict == BiasVerdict::within_deadband || d.verdict == BiasVerdict::applied));
        CHECK(std::abs(ob.alpha_rad() - after) < 3.0 * sigma);
    }
    CHECK(ob.alpha_sigma_rad() < sigma / 2.5);
}

TEST_CASE("a rejected sweep keeps alpha and says why") {
    struct Case {
        calib::BiasResult result;
        double tilt_rad;
        const char* reason_prefix;
    };
    calib::BiasResult nan_alpha = good(std::numeric_limits<double>::quiet_NaN(), deg(0.001));
    const auto c = GENERATE_COPY(
        Case{failed("scan_front: too few ceiling pairs: 12 of 40000 candidate pairs in the window passed the ceiling gate"), 0.0,
             "no ceiling: "},
        Case{failed("validation failed: on scan_followed α_front adds a line error of 7 mm"), 0.0, "validation failed: "},
        Case{failed("mixed sweep: α changed by +0.0500° ± 0.0040° (t = 12.5 > 5.0) at pan 90.0°"), 0.0, "mixed sweep: "},
        Case{failed("mixed sweep: α changed by -0.5578° ± 0.0081° (t = 69.1 > 5.0) at pan 196.2°; scan_followed "
                    "(validation): too few ceiling pairs: 3 of 100"),
             0.0, "mixed sweep: "},
        Case{failed("scan_followed (validation): too few ceiling pairs: 3 of 100"), 0.0, "no ceiling: "},
        Case{failed("scan_followed is empty: the sweep covers only 90° of pan"), 0.0, "validation failed: "},
        Case{failed("LM did not converge (max_iterations)"), 0.0, "bias stage failed: "},
        Case{failed(""), 0.0, "bias stage failed: "},
        Case{good(deg(3.0), deg(0.06)), 0.0, "σ too large: "},
        Case{good(deg(3.0), 0.0), 0.0, "bias stage gave a non-finite α or a σ that is not positive"},
        Case{nan_alpha, 0.0, "bias stage gave a non-finite"},
        Case{good(deg(3.0), deg(0.001)), std::numeric_limits<double>::infinity(), "the sweep's commanded tilt"});
    OnlineBias ob({}, deg(3.75), deg(0.001));
    const BiasDecision d = ob.update(c.result, c.tilt_rad, kSweepNs, 1);
    INFO(d.describe());
    CHECK(d.verdict == BiasVerdict::rejected);
    CHECK_FALSE(d.accepted());
    CHECK(d.reason.rfind(c.reason_prefix, 0) == 0);
    CHECK_FALSE(d.filter_step);
    CHECK(d.alpha_rad == deg(3.75));
    CHECK(ob.alpha_rad() == deg(3.75));
    CHECK(ob.alpha_sigma_rad() == deg(0.001));
    CHECK(ob.filter_state().sweeps_fused == 0);
}

TEST_CASE("the rate limit moves at most max_step per sweep toward the filter, once the change is confirmed") {
    struct Case {
        double from_deg, to_deg;
        int sweeps_to_converge;  // the first is held, the second confirms, then max_step per sweep
    };
    const auto c = GENERATE(Case{3.75, 8.75, 4}, Case{3.75, -1.0, 4}, Case{0.0, 3.75, 3}, Case{3.75, 5.74, 2});
    INFO(c.from_deg << "° -> " << c.to_deg << "°");
    OnlineBias ob({}, deg(c.from_deg), deg(0.001));
    const double max_step = ob.options().max_step_rad;
    int sweeps = 0;
    while (std::abs(ob.alpha_rad() - deg(c.to_deg)) > 1e-12 && sweeps < 10) {
        const double before = ob.alpha_rad();
        ++sweeps;
        const BiasDecision d = ob.update(good(deg(c.to_deg), deg(0.001)), 0.0, sweeps * kSweepNs, static_cast<std::uint64_t>(sweeps));
        INFO(d.describe());
        if (sweeps == 1) {
            CHECK(d.verdict == BiasVerdict::held);
            continue;
        }
        CHECK(std::abs(d.alpha_rad - before) <= max_step + 1e-15);
        CHECK((d.alpha_rad - before) * (deg(c.to_deg) - before) > 0.0);
        if (std::abs(deg(c.to_deg) - before) > max_step) {
            CHECK(d.verdict == BiasVerdict::rate_limited);
            CHECK(d.reason.rfind("rate-limited: applied ", 0) == 0);
            CHECK(d.reason.find("2.0000° of ") != std::string::npos);
        } else {
            CHECK(d.verdict == BiasVerdict::applied);
        }
    }
    CHECK(sweeps == c.sweeps_to_converge);
    CHECK(ob.filter_state().alpha_rad == Approx(deg(c.to_deg)).margin(1e-12));
}

TEST_CASE("tilt quantisation at the PTU-D48E's tilt resolutions and limits") {
    SECTION("the paper's 3.75° at ⅛ step: 1167 positions down, residual under half a position") {
        CHECK(tilt_command_counts(deg(3.75), kTiltEighthArcsec) == -1167);  // 13500″ / 11.571429″ = 1166.67
        const auto c = quantise_tilt(deg(3.75), kD48eEighth);
        REQUIRE(c);
        CHECK(c->counts == -1167);
        CHECK_FALSE(c->clamped);
        CHECK(c->tilt_rad == Approx(-arcsec(1167 * kTiltEighthArcsec)));
        CHECK(c->residual_rad == Approx(deg(3.75) - arcsec(1167 * kTiltEighthArcsec)).margin(1e-15));
        CHECK(to_deg(c->residual_rad) == Approx(3.75 - 1167 * kTiltEighthArcsec / 3600.0).margin(1e-9));  // −0.00107°
    }
    SECTION("at ½ step: 292 positions") {
        CHECK(tilt_command_counts(deg(3.75), kTiltHalfArcsec) == -292);  // 291.67
        CHECK(tilt_command_counts(deg(-3.75), kTiltHalfArcsec) == 292);
    }
    SECTION("every α within the range: residual at most half a position, commanded = −α rounded") {
        for (const TiltAxisUnit& unit : {kD48eEighth, kD48eHalf}) {
            const double half = arcsec(unit.resolution_arcsec) / 2.0;
            for (double a_deg = -25.0; a_deg <= 25.0; a_deg += 0.0137) {
                const auto c = quantise_tilt(deg(a_deg), unit);
                REQUIRE(c);
                CHECK_FALSE(c->clamped);
                CHECK(std::abs(c->residual_rad) <= half * (1.0 + 1e-9));
                CHECK(c->residual_rad == Approx(deg(a_deg) + c->tilt_rad).margin(1e-15));
            }
        }
    }
    SECTION("half-way rounds away from zero") {
        CHECK(tilt_command_counts(arcsec(2.5 * kTiltEighthArcsec), kTiltEighthArcsec) == -3);
        CHECK(tilt_command_counts(arcsec(-2.5 * kTiltEighthArcsec), kTiltEighthArcsec) == 3);
    }
    SECTION("outside the tilt range the command is the limit, and the residual says how much is left") {
        const auto up = quantise_tilt(deg(-40.0), kD48eEighth);  // −α = +40° > +30°
        REQUIRE(up);
        CHECK(up->clamped);
        CHECK(up->counts == 9333);
        CHECK(to_deg(up->residual_rad) == Approx(-40.0 + 9333 * kTiltEighthArcsec / 3600.0));
        const auto down = quantise_tilt(deg(100.0), kD48eEighth);  // −100° < −90°
        REQUIRE(down);
        CHECK(down->clamped);
        CHECK(down->counts == -27999);
    }
    SECTION("an unusable unit or α gives no command") {
        CHECK_FALSE(quantise_tilt(deg(1.0), TiltAxisUnit{0.0, -100, 100}));
        CHECK_FALSE(quantise_tilt(deg(1.0), TiltAxisUnit{-11.0, -100, 100}));
        CHECK_FALSE(quantise_tilt(deg(1.0), TiltAxisUnit{11.57, 100, -100}));
        CHECK_FALSE(quantise_tilt(std::numeric_limits<double>::quiet_NaN(), kD48eEighth));
        CHECK(tilt_command_counts(deg(1.0), 0.0) == 0);
    }
    SECTION("software mode never gives a tilt command; tilt mode without a unit neither") {
        OnlineBiasOptions o;
        OnlineBias sw(o, deg(3.75), 0.0);
        sw.set_tilt_unit(kD48eEighth);
        CHECK_FALSE(sw.tilt_command());
        CHECK_FALSE(sw.update(good(deg(3.0), deg(0.001)), 0.0, kSweepNs, 1).tilt);
        o.mode = BiasCorrectionMode::tilt;
        OnlineBias tm(o, deg(3.75), 0.0);
        CHECK_FALSE(tm.tilt_command());
        tm.set_tilt_unit(kD48eEighth);
        REQUIRE(tm.tilt_command());
        CHECK(tm.tilt_command()->counts == -1167);
        o.tilt_zero_rad = deg(0.2);  // the command levels α + τ₀
        OnlineBias tz(o, deg(3.75), 0.0);
        tz.set_tilt_unit(kD48eEighth);
        CHECK(tz.tilt_command()->counts == tilt_command_counts(deg(3.95), kTiltEighthArcsec));
    }
}

TEST_CASE("bad options are refused by every update") {
    OnlineBiasOptions o;
    o.max_step_rad = 0.0;
    CHECK(validate(o).error().message == "max_step must be > 0");
    OnlineBias ob(o, deg(1.0), 0.0);
    const BiasDecision d = ob.update(good(deg(2.0), deg(0.001)), 0.0, kSweepNs, 1);
    CHECK(d.verdict == BiasVerdict::rejected);
    CHECK(d.reason.rfind("bad options: ", 0) == 0);
    CHECK(ob.alpha_rad() == deg(1.0));
    CHECK(validate(OnlineBiasOptions{}));
}

TEST_CASE("the real bias stage on sweeps taken at a commanded tilt recovers the installation's alpha") {
    // calibration.md §3.1's room, the paper's 3.75° installation with a tilt-zero error, swept at
    // 0 and at the quantised −α the tilt mode would command. The bias stage sees α + τ + τ₀.
    calib::RigInstallation rig = sim::reference::realistic_installation();
    rig.tilt_zero_error_rad = deg(0.2);
    rig.tilt_lever_arm_m = {0.0, 0.0, 0.05};
    OnlineBiasOptions o;
    o.mode = BiasCorrectionMode::tilt;
    o.tilt_zero_rad = rig.tilt_zero_error_rad;
    const auto cmd = quantise_tilt(rig.alpha_rad + rig.tilt_zero_error_rad, kD48eEighth);
    REQUIRE(cmd);
    const double tilt_rad = GENERATE_COPY(0.0, cmd->tilt_rad, deg(-2.0));
    INFO("commanded tilt " << to_deg(tilt_rad) << "°");
    sim::SweepSpec spec;
    spec.rig.installation = rig;
    spec.range.sigma_mm = 10.0;
    spec.tilt_rad = tilt_rad;
    spec.seed = 31;
    const calib::Sweep sweep = sim::synthesize_sweep(sim::reference::analysis_room(), spec);
    // The installation's 15 mm range offset is given to the stage as known: unknown, it moves
    // α_eff by ≈ δρ·sin α_eff·cos θ / h (bias.hpp; 0.02° at α_eff 3.95°, ≈ 0 at the levelled
    // tilt), which is the stage's known limit and not what this test is about.
    calib::BiasOptions bias_options;
    bias_options.range_offset_m = rig.range_offset_m;
    const calib::BiasResult r = calib::find_bias_angle(sweep, bias_options);
    INFO(r.failure);
    REQUIRE(r.ok);
    OnlineBias ob(o, deg(3.70), deg(0.03));  // a previous estimate, within its σ of the truth
    ob.set_tilt_unit(kD48eEighth);
    const BiasDecision d = ob.update(r, tilt_rad, kSweepNs, 1);
    INFO(d.describe());
    CHECK(std::abs(d.alpha_measured_rad - rig.alpha_rad) < 5.0 * r.alpha_sigma_rad);
    CHECK(d.alpha_measured_sigma_rad == r.alpha_sigma_rad);
    // The stage itself saw the effective bias.
    CHECK(std::abs(r.alpha_rad - (rig.alpha_rad + tilt_rad + rig.tilt_zero_error_rad)) < 5.0 * r.alpha_sigma_rad);
    REQUIRE(d.tilt);
    CHECK(d.tilt->counts == tilt_command_counts(d.alpha_rad + rig.tilt_zero_error_rad, kTiltEighthArcsec));
}
