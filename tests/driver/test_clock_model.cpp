// The clock model on synthetic round trips with known offset, noise, delays and drift.
#include "r2d/utm30lx/clock_model.hpp"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <optional>
#include <random>

using r2d::utm30lx::ClockModel;
using r2d::utm30lx::ClockModelOptions;
using r2d::utm30lx::ClockSample;

namespace {

/// A simulated sensor clock: sensor_ns = offset0 + gain * host_ns, read truncated to whole ms.
struct SyntheticSensor {
    std::int64_t offset0_ns = 0;
    double gain = 1.0;
    std::uint64_t read_ms(std::int64_t host_ns) const {
        const double s = static_cast<double>(offset0_ns) + gain * static_cast<double>(host_ns);
        return static_cast<std::uint64_t>(std::floor(s / 1e6));
    }
    double offset_at(std::int64_t host_ns) const {
        return static_cast<double>(offset0_ns) + (gain - 1.0) * static_cast<double>(host_ns);
    }
};

/// One burst of `n` round trips starting at `t0`, each with the sensor answering `up` after the
/// request and the reply taking `down` back; jitter uniform in [0, jitter).
std::vector<ClockSample> burst(const SyntheticSensor& s, std::int64_t t0, int n, std::mt19937& rng,
                               std::int64_t up = 400'000, std::int64_t down = 400'000,
                               std::int64_t jitter = 300'000) {
    std::uniform_int_distribution<std::int64_t> j(0, jitter);
    std::vector<ClockSample> out;
    std::int64_t t = t0;
    for (int i = 0; i < n; ++i) {
        const std::int64_t at_sensor = t + up + j(rng);
        const std::int64_t back = at_sensor + down + j(rng);
        out.push_back({t, back, s.read_ms(at_sensor)});
        t = back + 1'100'000 + j(rng);  // next request a little later: varying ms phase
    }
    return out;
}

}  // namespace

TEST_CASE("clock model recovers a constant offset within the millisecond quantisation", "[driver][clock]") {
    std::mt19937 rng(1);
    SyntheticSensor s{.offset0_ns = -987'654'321'123, .gain = 1.0};
    ClockModel m;
    const std::int64_t t0 = 5'000'000'000'000;
    const auto est = m.add_burst(burst(s, t0, 15, rng));
    REQUIRE(est);
    REQUIRE(m.valid());
    CHECK(est->samples_used >= 3);
    // Truncation makes each sample read up to 1 ms low; symmetric delays leave the midpoint
    // unbiased otherwise.
    const double err = static_cast<double>(est->offset_ns) - s.offset_at(t0);
    CHECK(err <= 300'000);
    CHECK(err >= -1'300'000);
    CHECK(est->spread_ns <= 2'000'000);
    CHECK_FALSE(m.drift_ppm());  // one burst: no drift yet
    // A scan stamped with the same truncated timer maps back to its host time within ~1 ms.
    const std::int64_t scan_host = t0 + 2'000'000'000;
    const std::int64_t mapped = m.sensor_to_host_ns(s.read_ms(scan_host));
    CHECK(std::llabs(mapped - scan_host) <= 1'500'000);
}

TEST_CASE("clock model discards slow round trips", "[driver][clock]") {
    std::mt19937 rng(2);
    SyntheticSensor s{.offset0_ns = 123'000'000'000, .gain = 1.0};
    const std::int64_t t0 = 1'000'000'000'000;
    auto samples = burst(s, t0, 10, rng);
    // Three round trips delayed 40 ms on the way back only: their midpoints are 20 ms late, which
    // would bias the median if kept.
    for (int i : {1, 4, 7}) samples[static_cast<std::size_t>(i)].host_receive_ns += 40'000'000;
    ClockModel m;
    const auto est = m.add_burst(samples);
    REQUIRE(est);
    CHECK(est->samples_rejected == 3);
    CHECK(est->samples_used == 7);
    const double err = static_cast<double>(est->offset_ns) - s.offset_at(t0);
    CHECK(std::fabs(err + 500'000) <= 1'000'000);
}

TEST_CASE("clock model refuses a burst with too few usable round trips", "[driver][clock]") {
    ClockModelOptions o;
    o.min_samples = 3;
    o.max_rtt_ns = 10'000'000;
    ClockModel m(o);
    std::vector<ClockSample> samples{{0, 50'000'000, 1000}, {60'000'000, 120'000'000, 1100}};
    CHECK_FALSE(m.add_burst(samples));
    CHECK_FALSE(m.valid());
    CHECK_FALSE(m.add_burst(std::vector<ClockSample>{}));
    // Negative RTTs (clock read out of order) are ignored, not trusted.
    samples = {{10, 5, 1}, {20, 10, 2}, {30, 20, 3}};
    CHECK_FALSE(m.add_burst(samples));
}

TEST_CASE("clock model tracks drift from the offset history", "[driver][clock]") {
    std::mt19937 rng(3);
    // urg_sim's figure: the sensor clock gains 50 ppm.
    SyntheticSensor s{.offset0_ns = 7'000'000'000, .gain = 1.00005};
    ClockModel m;
    const std::int64_t t0 = 2'000'000'000'000;
    for (int k = 0; k <= 12; ++k) {
        const std::int64_t t = t0 + static_cast<std::int64_t>(k) * 5'000'000'000;  // every 5 s for 60 s
        REQUIRE(m.add_burst(burst(s, t, 10, rng)));
    }
    const auto drift = m.drift_ppm();
    REQUIRE(drift);
    CHECK(*drift == Approx(50.0).margin(15.0));
    // Predict a scan 3 s after the last burst: the drift line keeps it within ~1 ms, where the
    // last offset alone would already be 150 us further off.
    const std::int64_t scan_host = t0 + 63'000'000'000;
    const std::int64_t mapped = m.sensor_to_host_ns(s.read_ms(scan_host));
    CHECK(std::llabs(mapped - scan_host) <= 1'500'000);
    CHECK(std::llabs(m.offset_ns_at(scan_host) - static_cast<std::int64_t>(s.offset_at(scan_host))) <= 1'500'000);
}

TEST_CASE("clock model needs a long enough history before reporting drift", "[driver][clock]") {
    std::mt19937 rng(4);
    SyntheticSensor s{.offset0_ns = 0, .gain = 1.0001};
    ClockModelOptions o;
    o.min_drift_span_ns = 10'000'000'000;
    ClockModel m(o);
    const std::int64_t t0 = 100'000'000'000;
    REQUIRE(m.add_burst(burst(s, t0, 10, rng)));
    REQUIRE(m.add_burst(burst(s, t0 + 5'000'000'000, 10, rng)));
    CHECK_FALSE(m.drift_ppm());
    REQUIRE(m.add_burst(burst(s, t0 + 11'000'000'000, 10, rng)));
    REQUIRE(m.drift_ppm());
    CHECK(*m.drift_ppm() == Approx(100.0).margin(60.0));
    m.reset();
    CHECK_FALSE(m.valid());
    CHECK_FALSE(m.drift_ppm());
}

TEST_CASE("clock model keeps a bounded history", "[driver][clock]") {
    std::mt19937 rng(5);
    SyntheticSensor s{.offset0_ns = 0, .gain = 1.0};
    ClockModelOptions o;
    o.history = 4;
    ClockModel m(o);
    for (int k = 0; k < 10; ++k) REQUIRE(m.add_burst(burst(s, 1'000'000'000'000 + k * 2'000'000'000LL, 5, rng)));
    CHECK(m.estimates() == 4);
}

TEST_CASE("clock model: round trips spread over the millisecond pin the untruncated offset", "[driver][clock]") {
    // Each TM1 value is the timer truncated to the millisecond; 40 round trips at varying phases
    // bound the offset from both sides, free of the half-millisecond truncation bias.
    std::mt19937 rng(11);
    SyntheticSensor s{.offset0_ns = 123'456'789, .gain = 1.0};
    ClockModel m;
    const std::int64_t t0 = 50'000'000'000;
    const auto e = m.add_burst(burst(s, t0, 40, rng, 200'000, 200'000, 300'000));
    REQUIRE(e);
    // The sensor reads the timer `up` (+ jitter) after the request, and the reply takes as long
    // back: symmetric, so the pinned middle is within the jitter of the truth.
    CHECK(std::llabs(e->offset_ns - s.offset0_ns) <= 150'000);
}

TEST_CASE("clock model: the drift's sigma covers the error and shrinks with the baseline", "[driver][clock]") {
    // Bursts every 2 s: after 6 s the σ is known; truth within 3σ at every burst from then; σ
    // falls as the bursts spread.
    std::mt19937 rng(12);
    SyntheticSensor s{.offset0_ns = 9'000'000'000, .gain = 1.00005};
    ClockModel m;
    const std::int64_t t0 = 300'000'000'000;
    std::optional<double> first_sigma;
    int within = 0, known = 0;
    for (int k = 0; k <= 15; ++k) {
        REQUIRE(m.add_burst(burst(s, t0 + static_cast<std::int64_t>(k) * 2'000'000'000, 40, rng)));
        if (k < 3) {
            CHECK_FALSE(m.drift_sigma_ppm());  // fewer than min_sigma_bursts bursts
            continue;
        }
        const auto sigma = m.drift_sigma_ppm();
        REQUIRE(sigma);
        REQUIRE(m.drift_ppm());
        if (!first_sigma) first_sigma = *sigma;
        ++known;
        if (std::abs(*m.drift_ppm() - 50.0) <= 3.0 * *sigma) ++within;
    }
    CHECK(within == known);
    REQUIRE(first_sigma);
    const double last_sigma = *m.drift_sigma_ppm();
    CHECK(last_sigma < *first_sigma / 4.0);
    m.reset();
    CHECK_FALSE(m.drift_sigma_ppm());
}

namespace {

/// Stamps of scans whose step 0 falls at `first_ms + k * period_ms` on the timer, truncated.
std::uint64_t stamp_of_scan(double first_ms, double period_ms, std::int64_t k) {
    return static_cast<std::uint64_t>(std::floor(first_ms + period_ms * static_cast<double>(k)));
}

}  // namespace

TEST_CASE("scan timeline: scans sliding through the millisecond are placed to microseconds once pinned",
          "[driver][clock][timeline]") {
    // A motor paced by another clock than the timer's: the scans' phase slides 1.25 us a scan,
    // so the whole-millisecond stamps step by 26 ms once every 800 scans.
    using r2d::utm30lx::ScanTimeline;
    const double first_ms = 5'000.3, period_ms = 25.00125;
    ScanTimeline line;
    double worst_ms = 0.0, worst_pinned_ms = 0.0;
    std::int64_t pinned_from = -1;  // the start of the last run of pinned scans
    for (std::int64_t k = 0; k < 3000; ++k) {
        const double truth_ms = first_ms + period_ms * static_cast<double>(k);
        const double placed_ms = static_cast<double>(line.place_ns(k, stamp_of_scan(first_ms, period_ms, k))) / 1e6;
        const double error_ms = std::abs(placed_ms - truth_ms);
        worst_ms = std::max(worst_ms, error_ms);
        if (!line.pinned()) {
            pinned_from = -1;
            continue;
        }
        if (pinned_from < 0) pinned_from = k;
        worst_pinned_ms = std::max(worst_pinned_ms, error_ms);
        CHECK(error_ms <= line.width_ms() + 1e-6);  // the width is a bound, not a hope
    }
    // The phase starts 0.3 ms into a millisecond and crosses boundaries at scans 560 and 1360:
    // the first pins the scans next to it, the second the slope, and so every scan after it.
    CHECK(pinned_from >= 1360);
    CHECK(pinned_from <= 1400);
    CHECK(worst_ms <= 1.0);
    CHECK(worst_pinned_ms <= ScanTimeline::Options{}.pinned_width_ms);
    CHECK(line.width_ms() <= 0.005);
}

TEST_CASE("scan timeline: scans on one phase of the millisecond are never pinned, and placed at a constant offset",
          "[driver][clock][timeline]") {
    // A motor paced by the timer's own crystal: every stamp 25 ms after the last, for ever.
    using r2d::utm30lx::ScanTimeline;
    const double first_ms = 777.8, period_ms = 25.0;
    ScanTimeline line;
    double lo_ms = 1e9, hi_ms = -1e9;
    for (std::int64_t k = 0; k < 3000; ++k) {
        const double truth_ms = first_ms + period_ms * static_cast<double>(k);
        const double error_ms = static_cast<double>(line.place_ns(k, stamp_of_scan(first_ms, period_ms, k))) / 1e6 - truth_ms;
        lo_ms = std::min(lo_ms, error_ms);
        hi_ms = std::max(hi_ms, error_ms);
        REQUIRE_FALSE(line.pinned());
    }
    CHECK(line.width_ms() >= 0.99);
    CHECK(hi_ms - lo_ms <= 0.001);      // constant: a timing offset, not a wander
    CHECK(std::abs(lo_ms) <= 0.5);      // the middle of the millisecond
}

TEST_CASE("scan timeline: lost scans keep the line, a timer jump and a count that goes back start a new one",
          "[driver][clock][timeline]") {
    using r2d::utm30lx::ScanTimeline;
    const double first_ms = 100.9, period_ms = 25.00125;
    ScanTimeline line;
    std::int64_t k = 0;
    for (; k < 1800; ++k) (void)line.place_ns(k, stamp_of_scan(first_ms, period_ms, k));
    REQUIRE(line.pinned());
    // Scans 1800-1809 lost (a clock pause): the next one is still on the line.
    k = 1810;
    const double truth_ms = first_ms + period_ms * static_cast<double>(k);
    CHECK(std::abs(static_cast<double>(line.place_ns(k, stamp_of_scan(first_ms, period_ms, k))) / 1e6 - truth_ms) <= 0.005);
    CHECK(line.pinned());
    // The timer set 400.4 ms ahead (TM's or a reset's doing): no line allows it with the others.
    const double jumped_ms = first_ms + 400.4;
    ++k;
    const double jumped_truth_ms = jumped_ms + period_ms * static_cast<double>(k);
    const auto placed = static_cast<double>(line.place_ns(k, stamp_of_scan(jumped_ms, period_ms, k))) / 1e6;
    CHECK_FALSE(line.pinned());
    CHECK(std::abs(placed - jumped_truth_ms) <= 1.0);
    // A count that goes back is a new line.
    (void)line.place_ns(3, 5000);
    CHECK_FALSE(line.pinned());
    CHECK(line.width_ms() >= 0.99);
}
