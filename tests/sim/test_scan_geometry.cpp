// scan::ScanGeometry (drivers/scan): angles and firing times from PP; calib's beam directions.
#include "r2d/calib/scan_geometry.hpp"
#include "r2d/scan/scan_geometry.hpp"

#include <catch2/catch.hpp>

#include <map>
#include <numbers>
#include <string>

using r2d::calib::beam_direction;
using r2d::scan::PpValues;
using r2d::scan::ScanGeometry;

namespace {

/// The error of a refused geometry; empty when it was accepted.
std::string error_of(const r2d::Result<ScanGeometry>& r) { return r ? std::string() : r.error().message; }

}  // namespace

TEST_CASE("UTM-30LX beam angles and directions", "[calib][geometry]") {
    const ScanGeometry g = ScanGeometry::utm30lx();
    CHECK(g.step_count() == 1081);
    CHECK(g.angle_rad(540) == 0.0);
    CHECK(g.angle_rad(0) == Approx(-135.0 * std::numbers::pi / 180));
    CHECK(g.angle_rad(1080) == Approx(135.0 * std::numbers::pi / 180));
    CHECK(g.angle_rad(541) == Approx(0.25 * std::numbers::pi / 180));
    // Anticlockwise seen from above: a step after the front points left (+y).
    const auto left = beam_direction(g, 540 + 360);
    CHECK(left.x() == Approx(0).margin(1e-12));
    CHECK(left.y() == Approx(1));
    CHECK(left.z() == 0);
    const auto ahead = beam_direction(g, 540);
    CHECK(ahead.x() == 1);
    CHECK(beam_direction(g, 123).norm() == Approx(1));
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
    REQUIRE(r.has_value());
    CHECK(r->angle_rad(562) == 0.0);
    CHECK(r->step_count() == 1101);

    pp["AFRT"] = std::string(1, 'x');
    r = ScanGeometry::from_pp(lookup);
    REQUIRE(!r.has_value());
    CHECK(error_of(r).find("AFRT") != std::string::npos);
    pp.erase("AFRT");
    r = ScanGeometry::from_pp(lookup);
    CHECK(error_of(r) == "PP has no AFRT");

    PpValues bad;
    bad.amax = 1500;
    CHECK(error_of(ScanGeometry::from_pp(bad)).find("ARES") != std::string::npos);
    bad = PpValues{};
    bad.afrt = 2000;
    CHECK(error_of(ScanGeometry::from_pp(bad)).find("AFRT") != std::string::npos);
    bad = PpValues{};
    bad.dmax_mm = 10;
    CHECK(!ScanGeometry::from_pp(bad).has_value());
}
