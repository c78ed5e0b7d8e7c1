#include "r2d/common/log.hpp"

#include <catch2/catch.hpp>

using namespace std::chrono_literals;
using r2d::log::Level;

TEST_CASE("levels parse and filter", "[log]") {
    Level l = Level::off;
    REQUIRE(r2d::log::parse_level("debug", l));
    CHECK(l == Level::debug);
    CHECK_FALSE(r2d::log::parse_level("loud", l));
    CHECK(l == Level::debug);  // unchanged on failure

    const Level before = r2d::log::level();
    r2d::log::Capture cap;
    r2d::log::Logger logger("test");
    r2d::log::set_level(Level::warn);
    logger.info("hidden");
    logger.warn("shown");
    r2d::log::set_level(before);
    CHECK(cap.count("hidden") == 0);
    CHECK(cap.count("shown", Level::warn) == 1);
    REQUIRE(cap.records().size() == 1);
    CHECK(cap.records()[0].component == "test");
}

TEST_CASE("throttle logs the first occurrence, then one per interval with a suppressed count",
          "[log]") {
    r2d::log::Capture cap;
    r2d::log::Logger logger("dev");
    r2d::log::Throttle throttle(1s);
    const auto t0 = r2d::log::Throttle::Clock::time_point{} + 100s;
    CHECK(throttle.log(logger, Level::error, "checksum", "bad checksum", t0));
    for (int i = 1; i <= 39; ++i)
        CHECK_FALSE(throttle.log(logger, Level::error, "checksum", "bad checksum", t0 + i * 25ms));
    // Another key is independent.
    CHECK(throttle.log(logger, Level::error, "timeout", "timeout", t0 + 10ms));
    CHECK(throttle.log(logger, Level::error, "checksum", "bad checksum", t0 + 1s));
    const auto recs = cap.records();
    REQUIRE(recs.size() == 3);
    CHECK(recs[0].message == "bad checksum");
    CHECK(recs[2].message == "bad checksum (+39 suppressed)");
}

TEST_CASE("nested captures both see messages, a destroyed capture stops capturing", "[log]") {
    r2d::log::Capture outer;
    r2d::log::Logger logger("x");
    {
        r2d::log::Capture inner;
        logger.error("one");
        CHECK(inner.count("one") == 1);
    }
    logger.error("two");
    CHECK(outer.count("one") == 1);
    CHECK(outer.count("two") == 1);
    outer.clear();
    CHECK(outer.records().empty());
}
