// The pan-angle model on synthetic samples: constant speed both ways, the +-180 deg wrap, the
// count wrap, noise against the reported uncertainty, and the growth of sigma when extrapolating.
#include "r2d/common/units.hpp"
#include "r2d/ptu_d48e/driver.hpp"
#include "r2d/ptu_d48e/pan_model.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <random>

using namespace r2d::ptu_d48e;

namespace {
using r2d::units::kPi;
constexpr double kCountsPerTurn = 56000.0;
constexpr double kRadPerCount = 2.0 * kPi / kCountsPerTurn;
constexpr std::int64_t kT0 = 5'000'000'000'000;  // an arbitrary monotonic origin

double deg(double rad) { return rad * 180.0 / kPi; }

/// Difference of two angles, wrapped.
double angle_error(double a, double b) { return wrap_pi(a - b); }

PanModelOptions options() {
    PanModelOptions o;
    o.rad_per_count = kRadPerCount;
    return o;
}

/// True angle (unbounded, radians) of a constant-speed pan.
struct Motion {
    double start_rad;
    double rate_rad_per_s;
    [[nodiscard]] double at(std::int64_t t_ns) const { return start_rad + rate_rad_per_s * static_cast<double>(t_ns - kT0) * 1e-9; }
};

/// The counts a unit reporting modulo one turn, wrapped to +-28000 (a wrap at +-180 deg), gives.
std::int64_t counts_pm180(double rad) {
    const double c = std::floor(rad / kRadPerCount + 0.5);
    double m = std::fmod(c + 28000.0, 56000.0);
    if (m < 0) m += 56000.0;
    return static_cast<std::int64_t>(m) - 28000;
}
}  // namespace

TEST_CASE("wrap_pi maps any angle to above -pi and up to pi", "[ptu_model]") {
    CHECK(wrap_pi(0.0) == Approx(0.0));
    CHECK(wrap_pi(kPi) == Approx(kPi));
    CHECK(wrap_pi(-kPi) == Approx(kPi));
    CHECK(wrap_pi(3 * kPi / 2) == Approx(-kPi / 2));
    CHECK(wrap_pi(-7 * kPi) == Approx(kPi));
}

TEST_CASE("constant speed in both directions across the +-180 deg wrap", "[ptu_model]") {
    const double rate_deg = GENERATE(20.0, -20.0, 60.0, -5.0);
    const Motion m{kPi - 0.05 * (rate_deg > 0 ? 1 : -1) - (rate_deg > 0 ? 0 : 2 * kPi - 0.1), rate_deg * kPi / 180.0};
    PanModel model(options());
    // Polls every 15 ms for 2 s, exact stamps: the only error is the count quantisation.
    for (int i = 0; i < 134; ++i) {
        const std::int64_t t = kT0 + i * 15'000'000LL;
        REQUIRE(model.add({t, counts_pm180(m.at(t)), 0}) != PanModel::AddResult::rejected);
    }
    double worst = 0;
    for (std::int64_t t = kT0 + 100'000'000; t < kT0 + 1'950'000'000; t += 1'000'000) {
        const auto e = model.at(t);
        REQUIRE(e);
        worst = std::max(worst, std::abs(angle_error(e->angle_rad, m.at(t))));
        CHECK(e->rate_rad_per_s == Approx(m.rate_rad_per_s).epsilon(0.002));
        CHECK(e->extrapolation_ns == 0);
    }
    INFO("worst error " << deg(worst) << " deg");
    CHECK(deg(worst) < 0.0033);  // half a count
    // It did cross +-180 deg: the unwrapped angle moved by rate * 2 s without a jump.
    const auto a = model.at(kT0 + 100'000'000), b = model.at(kT0 + 1'900'000'000);
    REQUIRE(a);
    REQUIRE(b);
    CHECK(b->unwrapped_rad - a->unwrapped_rad == Approx(m.rate_rad_per_s * 1.8).epsilon(0.001));
}

TEST_CASE("a 16-bit count wrap is unwrapped with count_modulus", "[ptu_model]") {
    PanModelOptions o = options();
    o.count_modulus = 65536;
    PanModel model(o);
    const double rate = 30.0 * kPi / 180.0;
    auto counts16 = [](double rad) {
        const auto c = static_cast<std::int64_t>(std::floor(rad / kRadPerCount + 0.5));
        return static_cast<std::int64_t>(static_cast<std::int16_t>(static_cast<std::uint16_t>(c & 0xFFFF)));
    };
    const double start = 32700 * kRadPerCount;  // just below the 16-bit wrap at 32767
    for (int i = 0; i < 100; ++i) {
        const std::int64_t t = kT0 + i * 20'000'000LL;
        model.add({t, counts16(start + rate * i * 0.02), 0});
    }
    const auto e = model.at(kT0 + 1'500'000'000);
    REQUIRE(e);
    CHECK(deg(std::abs(angle_error(e->angle_rad, start + rate * 1.5))) < 0.002);
    CHECK(e->rate_rad_per_s == Approx(rate).epsilon(0.002));
}

TEST_CASE("noise: the reported sigma matches the actual error", "[ptu_model]") {
    // Stamp noise: the reading instant is uniform within +-3 ms of the stamp.
    std::mt19937_64 rng(42);
    std::uniform_real_distribution<double> jitter(-3e6, 3e6);
    const Motion m{0.3, 20.0 * kPi / 180.0};
    PanModel model(options());
    for (int i = 0; i < 400; ++i) {
        const std::int64_t stamp = kT0 + i * 15'000'000LL;
        const auto truth_t = stamp + static_cast<std::int64_t>(jitter(rng));
        model.add({stamp, static_cast<std::int64_t>(std::floor(m.at(truth_t) / kRadPerCount + 0.5)), 3'000'000});
    }
    double sum_sq_err = 0, sum_sq_sigma = 0, sum_sq_rate_err = 0, sum_sq_rate_sigma = 0;
    int n = 0;
    for (std::int64_t t = kT0 + 200'000'000; t < kT0 + 5'800'000'000; t += 1'000'000, ++n) {
        const auto e = model.at(t);
        REQUIRE(e);
        const double err = angle_error(e->angle_rad, m.at(t));
        sum_sq_err += err * err;
        sum_sq_sigma += e->sigma_rad * e->sigma_rad;
        const double rate_err = e->rate_rad_per_s - m.rate_rad_per_s;
        sum_sq_rate_err += rate_err * rate_err;
        sum_sq_rate_sigma += e->rate_sigma_rad_per_s * e->rate_sigma_rad_per_s;
    }
    const double rms_err = std::sqrt(sum_sq_err / n), rms_sigma = std::sqrt(sum_sq_sigma / n);
    const double rms_rate_err = std::sqrt(sum_sq_rate_err / n), rms_rate_sigma = std::sqrt(sum_sq_rate_sigma / n);
    INFO("rms error " << deg(rms_err) << " deg, rms sigma " << deg(rms_sigma) << " deg; rate: rms error "
                      << deg(rms_rate_err) << " deg/s, rms sigma " << deg(rms_rate_sigma) << " deg/s");
    // Consistent: neither over-confident nor wildly pessimistic (the systematic stamp term makes
    // sigma larger than the error of zero-mean jitter).
    CHECK(rms_sigma >= 0.8 * rms_err);
    CHECK(rms_sigma <= 6.0 * rms_err + 1e-6);
    // The speed has no systematic term: its sigma is the fit's alone, and the jitter is the
    // only error, so the two agree (about 30 independent 12-sample windows in the average, from
    // a fixed seed; the chi-square scaling only ever widens sigma).
    CHECK(rms_rate_sigma >= 0.8 * rms_rate_err);
    CHECK(rms_rate_sigma <= 1.5 * rms_rate_err);
}

TEST_CASE("a speed change shows in the residual-based sigma", "[ptu_model]") {
    PanModel model(options());
    for (int i = 0; i < 100; ++i) {
        const double s = i * 0.015;
        // 20 deg/s, then 40 deg/s after 0.75 s.
        const double rad = (s < 0.75 ? 20.0 * s : 15.0 + 40.0 * (s - 0.75)) * kPi / 180.0;
        model.add({kT0 + i * 15'000'000LL, static_cast<std::int64_t>(std::floor(rad / kRadPerCount + 0.5)), 0});
    }
    const auto steady = model.at(kT0 + 300'000'000), knee = model.at(kT0 + 750'000'000);
    REQUIRE(steady);
    REQUIRE(knee);
    CHECK(knee->sigma_rad > 5 * steady->sigma_rad);
}

TEST_CASE("extrapolation: sigma grows, and stops at the limit", "[ptu_model]") {
    PanModelOptions o = options();
    o.max_extrapolation_ns = 200'000'000;
    PanModel model(o);
    const Motion m{1.0, -20.0 * kPi / 180.0};
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> jitter(-2e6, 2e6);
    std::int64_t last = 0;
    for (int i = 0; i < 60; ++i) {
        last = kT0 + i * 15'000'000LL;
        model.add({last, static_cast<std::int64_t>(std::floor(m.at(last + static_cast<std::int64_t>(jitter(rng))) / kRadPerCount + 0.5)), 2'000'000});
    }
    const auto inside = model.at(last - 30'000'000);
    const auto near = model.at(last + 20'000'000);
    const auto far = model.at(last + 190'000'000);
    REQUIRE(inside);
    REQUIRE(near);
    REQUIRE(far);
    CHECK(near->extrapolation_ns == 20'000'000);
    CHECK(far->sigma_rad > near->sigma_rad);
    CHECK(near->sigma_rad > inside->sigma_rad);
    CHECK(std::abs(angle_error(far->angle_rad, m.at(last + 190'000'000))) < 4 * far->sigma_rad);
    CHECK_FALSE(model.at(last + 210'000'000));
    CHECK_FALSE(model.at(kT0 - 210'000'000));
}

TEST_CASE("samples: out of order rejected, a long gap restarts, one sample is too few", "[ptu_model]") {
    PanModel model(options());
    CHECK_FALSE(model.at(kT0));
    CHECK(model.add({kT0, 100, 0}) == PanModel::AddResult::added);
    CHECK_FALSE(model.at(kT0));
    CHECK(model.add({kT0, 100, 0}) == PanModel::AddResult::rejected);
    CHECK(model.add({kT0 + 10'000'000, 110, 0}) == PanModel::AddResult::added);
    CHECK(model.at(kT0 + 5'000'000));
    CHECK(model.add({kT0 + 3'000'000'000, 5000, 0}) == PanModel::AddResult::restarted);
    CHECK(model.size() == 1);
}

TEST_CASE("quadratic fit follows an acceleration", "[ptu_model]") {
    PanModelOptions o = options();
    o.degree = 2;
    PanModel model(o);
    const double acc = 2000 * kRadPerCount;  // PA2000
    for (int i = 0; i < 80; ++i) {
        const double s = i * 0.015;
        model.add({kT0 + i * 15'000'000LL, static_cast<std::int64_t>(std::floor(0.5 * acc * s * s / kRadPerCount + 0.5)), 0});
    }
    const auto e = model.at(kT0 + 600'000'000);
    REQUIRE(e);
    CHECK(e->degree == 2);
    CHECK(deg(std::abs(e->unwrapped_rad - 0.5 * acc * 0.36)) < 0.002);
    CHECK(e->rate_rad_per_s == Approx(acc * 0.6).epsilon(0.01));
}

TEST_CASE("poll stamp: midpoint of the interval without the wire times", "[ptu_model]") {
    // "PP " is 3 bytes, "* 1234\r\n" 8 bytes: at 9600 baud 1.0417 ms a byte.
    const auto s = poll_stamp(1'000'000'000, 1'020'000'000, 3, 8, 9600, 9600);
    const std::int64_t lo = 1'000'000'000 + 3 * 1'041'666, hi = 1'020'000'000 - 8 * 1'041'666;
    CHECK(s.host_ns == lo + (hi - lo) / 2);
    CHECK(s.halfwidth_ns == (hi - lo) / 2);
    const auto raw = poll_stamp(100, 300, 3, 8, 0, 0);
    CHECK(raw.host_ns == 200);
    CHECK(raw.halfwidth_ns == 100);
    // Bounds that cross (a link faster than assumed): their midpoint, no interval.
    const auto fast = poll_stamp(0, 1'000'000, 3, 8, 9600, 9600);
    CHECK(fast.host_ns == (3 * 1'041'666 + 1'000'000 - 8 * 1'041'666) / 2);
    CHECK(fast.halfwidth_ns == 0);
    // An unpaced request (r2dsim): only the reply's wire time comes off.
    const auto sim = poll_stamp(0, 10'000'000, 3, 8, 0, 9600);
    CHECK(sim.host_ns == (10'000'000 - 8 * 1'041'666) / 2);
}
