// The clock model on synthetic round trips with known offset, noise, delays and drift.
#include "r2d/utm30lx/clock_model.hpp"

#include <catch2/catch.hpp>

#include <cmath>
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
