// The one error type and the angle units that every layer shares.
#include "r2d/common/result.hpp"
#include "r2d/common/units.hpp"

#include <catch2/catch.hpp>

#include <string>

namespace {

r2d::Result<int> parse_positive(const std::string& text) {
    if (text.empty()) return r2d::fail("empty");
    const int value = std::stoi(text);
    if (value <= 0) return r2d::fail("not positive: " + text);
    return value;
}

r2d::Result<> check_even(int value) {
    if (value % 2 != 0) return r2d::fail(std::to_string(value) + " is odd");
    return {};
}

}  // namespace

TEST_CASE("Result carries a value or one Error, and chains", "[common][result]") {
    REQUIRE(parse_positive("4").value() == 4);
    const r2d::Result<int> bad = parse_positive("-3");
    REQUIRE_FALSE(bad);
    CHECK(bad.error().message == "not positive: -3");
    CHECK(bad.error().with_context("count: ").message == "count: not positive: -3");

    CHECK(parse_positive("4").and_then(check_even).has_value());
    const r2d::Result<> odd = parse_positive("5").and_then(check_even);
    REQUIRE_FALSE(odd);
    CHECK(odd.error().message == "5 is odd");
    const r2d::Result<> empty = parse_positive("").and_then(check_even);
    CHECK(empty.error() == r2d::Error{"empty"});
}

TEST_CASE("angle conversions round-trip and meet at the known points", "[common][units]") {
    using namespace r2d::units;
    CHECK(deg_to_rad(180.0) == Approx(kPi));
    CHECK(rad_to_deg(kPi / 2) == Approx(90.0));
    CHECK(arcsec_to_deg(3600.0) == Approx(1.0));
    CHECK(deg_to_arcsec(0.5) == Approx(1800.0));
    CHECK(rad_to_arcsec(arcsec_to_rad(92.5714)) == Approx(92.5714));
    static_assert(deg_to_rad(0.0) == 0.0);
}
