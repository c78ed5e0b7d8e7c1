// The online α filter (daemon/bias_filter.hpp) on sequences with known answers: the running
// weighted mean without drift, a held outlier dropped, a knock held then confirmed at the mean of
// its two sweeps, disagreeing outliers that do not confirm each other, the CUSUM on a lasting shift
// inside the gate, a drift ramp followed without lag, and noise alone over a long run.
#include "r2d/daemon/bias_filter.hpp"

#include "r2d/common/units.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

using namespace r2d;
using namespace r2d::daemon;

namespace {

constexpr std::int64_t kFilterSweepNs = 18'000'000'000;  // 360° at 20°/s
double deg_rad(double d) { return units::deg_to_rad(d); }

BiasFilterOptions no_drift() {
    BiasFilterOptions o;
    o.drift_deg_per_hour = 0.0;
    return o;
}

/// Feeds `alphas` (each with σ `sigma`), one sweep apart from sweep `first`; the last update.
BiasFilterUpdate feed(BiasFilter& f, const std::vector<double>& alphas, double sigma, std::uint64_t& sweep) {
    BiasFilterUpdate u;
    for (const double a : alphas) {
        ++sweep;
        u = f.update({a, sigma, static_cast<std::int64_t>(sweep) * kFilterSweepNs, sweep});
    }
    return u;
}

}  // namespace

TEST_CASE("without drift the filter is the running weighted mean and its sigma") {
    BiasFilter f(no_drift());
    CHECK_FALSE(f.initialised());
    const double s = deg_rad(0.0015);
    const double a = deg_rad(3.75);
    // σ 1, 1, 2 (relative): weights 1, 1, 1/4.
    std::uint64_t sweep = 0;
    const BiasFilterUpdate first = feed(f, {a + 0.5 * s}, s, sweep);
    CHECK(first.step == BiasFilterStep::initialised);
    CHECK(f.alpha_rad() == Approx(a + 0.5 * s).margin(1e-15));
    CHECK(feed(f, {a - 0.5 * s}, s, sweep).step == BiasFilterStep::fused);
    const BiasFilterUpdate third = f.update({a + 1.0 * s, 2.0 * s, 3 * kFilterSweepNs, 3});
    CHECK(third.step == BiasFilterStep::fused);
    const double expected = (a + 0.5 * s + a - 0.5 * s + 0.25 * (a + s)) / 2.25;
    CHECK(f.alpha_rad() == Approx(expected).margin(1e-15));
    CHECK(f.alpha_sigma_rad() == Approx(s / std::sqrt(2.25)).epsilon(1e-12));
    const BiasFilterState st = f.state();
    CHECK(st.sweeps_fused == 3);
    CHECK(st.rate_rad_per_s == 0.0);
    CHECK_FALSE(st.last_change);
}

TEST_CASE("a reset with a known sigma starts there, one without is uninitialised") {
    BiasFilter f(no_drift());
    f.reset(deg_rad(2.0), deg_rad(0.001), BiasChangeRecord{BiasChangeKind::calibration, 7, 0.0, deg_rad(2.0)});
    CHECK(f.initialised());
    CHECK(f.alpha_sigma_rad() == Approx(deg_rad(0.001)));
    REQUIRE(f.state().last_change);
    CHECK(f.state().last_change->kind == BiasChangeKind::calibration);
    CHECK(f.state().last_change->sweep == 7);
    // One measurement of equal σ halves the variance.
    CHECK(f.update({deg_rad(2.0) + deg_rad(0.001), deg_rad(0.001), kFilterSweepNs, 8}).step == BiasFilterStep::fused);
    CHECK(f.alpha_rad() == Approx(deg_rad(2.0005)).margin(1e-15));
    f.reset(deg_rad(1.0), 0.0);
    CHECK_FALSE(f.initialised());
    CHECK(f.alpha_sigma_rad() == 0.0);
    CHECK(f.update({deg_rad(1.5), deg_rad(0.002), kFilterSweepNs, 9}).step == BiasFilterStep::initialised);
    CHECK(f.alpha_rad() == deg_rad(1.5));
}

TEST_CASE("one outlier is held, then dropped when the next sweep agrees with the filter") {
    BiasFilter f(no_drift());
    const double s = deg_rad(0.0015);
    std::uint64_t sweep = 0;
    feed(f, {0.0, 0.1 * s, -0.1 * s, 0.0}, s, sweep);
    const double before = f.alpha_rad();
    const BiasFilterUpdate held = feed(f, {6.0 * s}, s, sweep);
    CHECK(held.step == BiasFilterStep::held);
    CHECK(held.innovation_sigma > 5.0);
    CHECK(held.gate_rad == Approx(3.0 * std::sqrt(s * s + f.alpha_sigma_rad() * f.alpha_sigma_rad())));
    CHECK(f.alpha_rad() == before);
    CHECK(f.state().candidate_held);
    CHECK(feed(f, {0.0}, s, sweep).step == BiasFilterStep::fused);
    CHECK_FALSE(f.state().candidate_held);
    CHECK(f.state().sweeps_fused == 5);
    CHECK_FALSE(f.state().last_change);
}

TEST_CASE("a knock is held on its first sweep and confirmed on the second, at their weighted mean") {
    BiasFilter f(no_drift());
    const double s = deg_rad(0.0015);
    std::uint64_t sweep = 0;
    feed(f, std::vector<double>(10, deg_rad(3.75)), s, sweep);
    const double knocked = deg_rad(3.75) + 10.0 * s;
    CHECK(feed(f, {knocked + 0.5 * s}, s, sweep).step == BiasFilterStep::held);
    CHECK(f.alpha_rad() == Approx(deg_rad(3.75)).margin(1e-15));
    // The second sweep has σ 2: weights 1 and 1/4.
    ++sweep;
    const BiasFilterUpdate u = f.update({knocked - 1.0 * s, 2.0 * s, static_cast<std::int64_t>(sweep) * kFilterSweepNs, sweep});
    CHECK(u.step == BiasFilterStep::changed);
    const double mean = (knocked + 0.5 * s + 0.25 * (knocked - s)) / 1.25;
    CHECK(f.alpha_rad() == Approx(mean).margin(1e-15));
    CHECK(f.alpha_sigma_rad() == Approx(s / std::sqrt(1.25)).epsilon(1e-12));
    const BiasFilterState st = f.state();
    CHECK(st.sweeps_fused == 2);
    REQUIRE(st.last_change);
    CHECK(st.last_change->kind == BiasChangeKind::confirmed);
    CHECK(st.last_change->sweep == 12);
    CHECK(st.last_change->from_rad == Approx(deg_rad(3.75)).margin(1e-15));
    CHECK(st.last_change->to_rad == Approx(mean).margin(1e-15));
    CHECK(st.cusum_up == 0.0);
}

TEST_CASE("outliers that disagree with each other confirm nothing") {
    BiasFilter f(no_drift());
    const double s = deg_rad(0.0015);
    std::uint64_t sweep = 0;
    feed(f, std::vector<double>(10, 0.0), s, sweep);
    // Opposite sides, then the same side but 8σ apart: each replaces the candidate.
    for (const double z : {6.0 * s, -6.0 * s, 5.0 * s, 13.0 * s}) {
        INFO("z " << z / s << " sigma");
        CHECK(feed(f, {z}, s, sweep).step == BiasFilterStep::held);
    }
    CHECK(f.alpha_rad() == Approx(0.0).margin(1e-15));
    CHECK_FALSE(f.state().last_change);
}

TEST_CASE("the CUSUM finds a lasting shift inside the gate and restarts at the shifted sweeps' mean") {
    BiasFilter f(no_drift());
    const double s = deg_rad(0.003);
    std::uint64_t sweep = 0;
    feed(f, std::vector<double>(100, 0.0), s, sweep);
    // 2σ: inside the gate, every sweep. ν ≈ 2 at first (the filter's σ is σ/10), and the filter
    // absorbs the shift slowly (gain ≈ 1/100): the CUSUM gains ≈ 1.5 per sweep, crossing 8 on
    // the sixth.
    int detected_at = 0;
    for (int i = 1; i <= 20 && detected_at == 0; ++i) {
        const BiasFilterUpdate u = feed(f, {2.0 * s}, s, sweep);
        if (u.step == BiasFilterStep::changed) detected_at = i;
        else CHECK(u.step == BiasFilterStep::fused);
    }
    CHECK(detected_at == 6);
    REQUIRE(f.state().last_change);
    CHECK(f.state().last_change->kind == BiasChangeKind::cusum);
    CHECK(f.alpha_rad() == Approx(2.0 * s).margin(1e-12));
    CHECK(f.alpha_sigma_rad() == Approx(s / std::sqrt(6.0)).epsilon(1e-9));
    CHECK(f.state().sweeps_fused == 6);
}

TEST_CASE("a drift ramp is followed without lag, and its rate is estimated") {
    BiasFilter f;  // drift_deg_per_hour 0.01
    const double rate = deg_rad(0.01) / 3600.0;  // rad/s
    std::uint64_t sweep = 0;
    // Noise-free measurements on the ramp, σ as at 10 mm.
    const double s = deg_rad(0.0015);
    for (int i = 0; i < 2000; ++i) {
        ++sweep;
        const double t = static_cast<double>(sweep) * 18.0;
        const BiasFilterUpdate u = f.update({deg_rad(3.75) + rate * t, s, static_cast<std::int64_t>(sweep) * kFilterSweepNs, sweep});
        REQUIRE(u.step != BiasFilterStep::changed);
    }
    const double truth = deg_rad(3.75) + rate * static_cast<double>(sweep) * 18.0;
    CHECK(std::abs(f.alpha_rad() - truth) < 0.01 * s);
    CHECK(f.state().rate_rad_per_s == Approx(rate).epsilon(0.02));
}

TEST_CASE("noise alone: the filter's error falls with its sigma and no change is detected") {
    BiasFilter f;
    std::mt19937_64 rng(20261221);
    std::normal_distribution<double> z(0.0, 1.0);
    std::uniform_real_distribution<double> sigma_of(deg_rad(0.001), deg_rad(0.002));
    constexpr int kSweeps = 20000;  // 100 hours
    int changes = 0, held = 0;
    double sum_nu2 = 0.0;
    std::uint64_t sweep = 0;
    for (int i = 0; i < kSweeps; ++i) {
        ++sweep;
        const double sigma = sigma_of(rng);
        const BiasFilterUpdate u = f.update({deg_rad(3.75) + sigma * z(rng), sigma, static_cast<std::int64_t>(sweep) * kFilterSweepNs, sweep});
        changes += u.step == BiasFilterStep::changed ? 1 : 0;
        held += u.step == BiasFilterStep::held ? 1 : 0;
        sum_nu2 += u.innovation_sigma * u.innovation_sigma;
    }
    INFO("held " << held << ", changes " << changes);
    // Two sweeps in a row beyond 3σ: 7·10⁻⁶ per sweep; the CUSUM at 8: about 10⁻⁴.
    CHECK(changes <= 2);
    // One in 370 sweeps lies beyond 3σ: 54 expected.
    CHECK(held > 25);
    CHECK(held < 90);
    CHECK(sum_nu2 / kSweeps == Approx(1.0).epsilon(0.05));
    CHECK(std::abs(f.alpha_rad() - deg_rad(3.75)) < 4.0 * f.alpha_sigma_rad());
    // The steady state: the drift's random walk keeps about 0.25 of a sweep's σ.
    CHECK(f.alpha_sigma_rad() < 0.3 * deg_rad(0.0015));
}

TEST_CASE("a stamp before the last one is taken as the last one") {
    BiasFilter f;
    const double s = deg_rad(0.0015);
    f.update({0.0, s, 10 * kFilterSweepNs, 1});
    f.update({0.0, s, 11 * kFilterSweepNs, 2});
    const double sigma = f.alpha_sigma_rad();
    const BiasFilterUpdate u = f.update({0.0, s, 3 * kFilterSweepNs, 3});
    CHECK(u.step == BiasFilterStep::fused);
    CHECK(std::isfinite(f.alpha_rad()));
    CHECK(f.alpha_sigma_rad() < sigma);
}
