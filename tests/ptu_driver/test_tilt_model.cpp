// The tilt model tau(t) on scripted readings and moves: at rest it answers at any instant until
// the next move; during a move it interpolates its readings, extrapolates a little past the
// newest (never beyond the target), and has no answer across long gaps or before any reading.
#include "r2d/ptu_d48e/tilt_model.hpp"

#include <catch2/catch.hpp>

using r2d::ptu_d48e::TiltModel;
using r2d::ptu_d48e::TiltModelOptions;

namespace {
constexpr std::int64_t kTiltMs = 1'000'000;
constexpr double kTiltRadPerCount = 5.6e-5;  // 11.571429 arc-seconds

TiltModel tilt_model_at_rest(std::int64_t counts) {
    TiltModelOptions o;
    o.rad_per_count = kTiltRadPerCount;
    TiltModel m(o);
    m.add(0, counts, 2 * kTiltMs);
    return m;
}
}  // namespace

TEST_CASE("tilt model: unknown before the unit's resolution and before any reading", "[ptu_driver][tilt_model]") {
    TiltModel m;
    m.add(0, 100);
    CHECK_FALSE(m.at(5 * kTiltMs));  // no resolution yet
    m.set_rad_per_count(kTiltRadPerCount);
    CHECK(m.at(5 * kTiltMs));
    CHECK_FALSE(m.at(-1));  // before the first reading
}

TEST_CASE("tilt model: at rest, the reading holds at any later instant until a move", "[ptu_driver][tilt_model]") {
    TiltModel m = tilt_model_at_rest(-300);
    const auto later = m.at(3'600'000 * kTiltMs);
    REQUIRE(later);
    CHECK(later->still);
    CHECK(later->angle_rad == Approx(-300 * kTiltRadPerCount));
    CHECK(later->sigma_rad == Approx(0.2887 * kTiltRadPerCount).epsilon(1e-3));
    CHECK_FALSE(m.moving());
}

TEST_CASE("tilt model: a move interpolates its readings and rests once a reading shows the target", "[ptu_driver][tilt_model]") {
    TiltModel m = tilt_model_at_rest(0);
    m.commanded(100 * kTiltMs, 400);
    CHECK(m.moving());
    // Before the command: still at the old position, however long ago the reading was.
    const auto before = m.at(99 * kTiltMs);
    REQUIRE(before);
    CHECK(before->still);
    CHECK(before->angle_rad == 0.0);
    m.add(120 * kTiltMs, 0);
    m.add(150 * kTiltMs, 100);
    m.add(180 * kTiltMs, 250);
    // Between two readings of the move: the chord, with an uncertainty of the change between them.
    const auto mid = m.at(165 * kTiltMs);
    REQUIRE(mid);
    CHECK_FALSE(mid->still);
    CHECK(mid->angle_rad == Approx(175 * kTiltRadPerCount));
    CHECK(mid->sigma_rad > 20 * kTiltRadPerCount);
    CHECK(mid->sigma_rad < 75 * kTiltRadPerCount);
    // Just past the newest: extrapolated with the last speed, never beyond the target.
    const auto ahead = m.at(200 * kTiltMs);
    REQUIRE(ahead);
    CHECK(ahead->angle_rad == Approx(350 * kTiltRadPerCount));
    const auto far = m.at(340 * kTiltMs);
    CHECK_FALSE(far);  // further past the newest reading than max_gap
    m.add(210 * kTiltMs, 400);
    CHECK_FALSE(m.moving());
    const auto rest = m.at(10'000 * kTiltMs);
    REQUIRE(rest);
    CHECK(rest->still);
    CHECK(rest->angle_rad == Approx(400 * kTiltRadPerCount));
    // Clamped extrapolation did not overshoot: the reading at the target agrees.
    const auto clamped_region = m.at(205 * kTiltMs);
    REQUIRE(clamped_region);
    CHECK(clamped_region->angle_rad <= 400 * kTiltRadPerCount + 1e-12);
}

TEST_CASE("tilt model: readings too far apart during a move are not interpolated", "[ptu_driver][tilt_model]") {
    TiltModel m = tilt_model_at_rest(0);
    m.commanded(10 * kTiltMs, 1000);
    m.add(20 * kTiltMs, 10);
    m.add(400 * kTiltMs, 900);  // an A-blocked link, say: the move went on unseen
    CHECK_FALSE(m.at(200 * kTiltMs));
}

TEST_CASE("tilt model: A's reply ends a move at its target, a reset's at the next reading", "[ptu_driver][tilt_model]") {
    SECTION("A") {
        TiltModel m = tilt_model_at_rest(0);
        m.commanded(10 * kTiltMs, -500);
        m.ended(600 * kTiltMs);
        CHECK_FALSE(m.moving());
        CHECK_FALSE(m.at(300 * kTiltMs));  // during the awaited move: unknown
        const auto after = m.at(700 * kTiltMs);
        REQUIRE(after);
        CHECK(after->still);
        CHECK(after->angle_rad == Approx(-500 * kTiltRadPerCount));
    }
    SECTION("a reset (no known target)") {
        TiltModel m = tilt_model_at_rest(700);
        m.commanded(10 * kTiltMs, std::nullopt);
        m.ended(5000 * kTiltMs);
        CHECK(m.moving());  // where it stopped is not known yet
        CHECK_FALSE(m.at(6000 * kTiltMs));
        m.add(6000 * kTiltMs, 0);
        CHECK_FALSE(m.moving());
        const auto after = m.at(9000 * kTiltMs);
        REQUIRE(after);
        CHECK(after->still);
        CHECK(after->angle_rad == 0.0);
    }
    SECTION("a halt at rest changes nothing") {
        TiltModel m = tilt_model_at_rest(120);
        m.halted(10 * kTiltMs);
        CHECK_FALSE(m.moving());
        const auto after = m.at(500 * kTiltMs);
        REQUIRE(after);
        CHECK(after->still);
    }
    SECTION("a halt during a move: at rest once two readings agree") {
        TiltModel m = tilt_model_at_rest(0);
        m.commanded(10 * kTiltMs, 2000);
        m.add(40 * kTiltMs, 300);
        m.halted(50 * kTiltMs);
        m.add(70 * kTiltMs, 420);
        CHECK(m.moving());
        m.add(100 * kTiltMs, 420);
        CHECK_FALSE(m.moving());
        const auto after = m.at(500 * kTiltMs);
        REQUIRE(after);
        CHECK(after->still);
        CHECK(after->angle_rad == Approx(420 * kTiltRadPerCount));
    }
}

TEST_CASE("tilt model: readings out of order are ignored, reset forgets everything", "[ptu_driver][tilt_model]") {
    TiltModel m = tilt_model_at_rest(50);
    m.add(-10 * kTiltMs, 999);
    REQUIRE(m.at(10 * kTiltMs));
    CHECK(m.at(10 * kTiltMs)->angle_rad == Approx(50 * kTiltRadPerCount));
    m.reset();
    CHECK_FALSE(m.at(10 * kTiltMs));
    CHECK_FALSE(m.moving());
}
