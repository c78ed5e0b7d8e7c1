// calib::ScanGeometry: angles, directions and firing times from PP.
#include "r2d/calib/scan_geometry.hpp"

#include <catch2/catch.hpp>

#include <map>
#include <numbers>

using r2d::calib::PpValues;
using r2d::calib::ScanGeometry;

TEST_CASE("UTM-30LX beam angles and directions", "[calib][geometry]") {
    const ScanGeometry g = ScanGeometry::utm30lx();
    CHECK(g.step_count() == 1081);
    CHECK(g.angle_rad(540) == 0.0);
    CHECK(g.angle_rad(0) == Approx(-135.0 * std::numbers::pi / 180));
    CHECK(g.angle_rad(1080) == Approx(135.0 * std::numbers::pi / 180));
    CHECK(g.angle_rad(541) == Approx(0.25 * std::numbers::pi / 180));
    // Anticlockwise seen from above: a step after the front points left (+y).
    const auto left = g.direction(540 + 360);
    CHECK(left.x() == Approx(0).margin(1e-12));
    CHECK(left.y() == Approx(1));
    CHECK(left.z() == 0);
    const auto ahead = g.direction(540);
    CHECK(ahead.x() == 1);
    CHECK(g.direction(123).norm() == Approx(1));
}

TEST_CASE("UTM-30LX scan timing", "[calib][geometry]") {
    const ScanGeometry g = ScanGeometry::utm30lx();
    CHECK(g.scan_period_s() == Approx(0.025));
    CHECK(g.step_period_s() == Approx(17.3611e-6).epsilon(1e-5));
    CHECK(g.step_time_offset_s(1080) == Approx(0.01875));
    CHECK(g.step_time_offset_ns(1080) == 18'750'000);
    CHECK(g.step_time_offset_ns(0) == 0);
    CHECK(g.rear_time_offset_s() == Approx(-0.003125));
    const ScanGeometry slow = g.with_scan_period_s(0.02505);
    CHECK(slow.step_time_offset_s(1440) == Approx(0.02505));
}

TEST_CASE("geometry from PP text, with errors naming the key", "[calib][geometry]") {
    std::map<std::string, std::string, std::less<>> pp{{"DMIN", "23"}, {"DMAX", "60000"}, {"ARES", "1440"},
                                                       {"AMIN", "0"},  {"AMAX", "1100"},  {"AFRT", "562"},
                                                       {"SCAN", "2400"}};
    const auto lookup = [&](std::string_view k) -> std::string_view {
        const auto it = pp.find(k);
        return it == pp.end() ? std::string_view{} : std::string_view(it->second);
    };
    auto r = ScanGeometry::from_pp(lookup);
    REQUIRE(std::holds_alternative<ScanGeometry>(r));
    CHECK(std::get<ScanGeometry>(r).angle_rad(562) == 0.0);
    CHECK(std::get<ScanGeometry>(r).step_count() == 1101);

    pp["AFRT"] = std::string(1, 'x');
    r = ScanGeometry::from_pp(lookup);
    REQUIRE(std::holds_alternative<std::string>(r));
    CHECK(std::get<std::string>(r).find("AFRT") != std::string::npos);
    pp.erase("AFRT");
    r = ScanGeometry::from_pp(lookup);
    CHECK(std::get<std::string>(r) == "PP has no AFRT");

    PpValues bad;
    bad.amax = 1500;
    CHECK(std::get<std::string>(ScanGeometry::from_pp(bad)).find("ARES") != std::string::npos);
    bad = PpValues{};
    bad.afrt = 2000;
    CHECK(std::get<std::string>(ScanGeometry::from_pp(bad)).find("AFRT") != std::string::npos);
    bad = PpValues{};
    bad.dmax_mm = 10;
    CHECK(std::holds_alternative<std::string>(ScanGeometry::from_pp(bad)));
}
