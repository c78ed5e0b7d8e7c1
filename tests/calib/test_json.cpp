// The installation's one JSON schema (r2dcalib's results and --initial, r2dlidard's state file):
// a round trip is exact, absent keys keep the caller's values, and every bad input is an error
// naming the key that leaves the installation untouched.
#include "r2d/calib/json.hpp"

#include <catch2/catch.hpp>

#include <limits>

using nlohmann::json;
using r2d::calib::installation_from_json;
using r2d::calib::installation_json;
using r2d::calib::RigInstallation;

namespace {

RigInstallation sample() {
    RigInstallation r;
    r.alpha_rad = 0.0654;
    r.gamma_rad = -0.0035;
    r.psi_rad = 0.01;
    r.t_m = {0.004, -0.003, 0.05};
    r.range_offset_m = 0.008;
    r.latency_s = 0.0012;
    r.tilt_lever_arm_m = {0.0, 0.001, 0.05};
    r.tilt_zero_error_rad = 0.0017;
    r.tilt_axis = {0.0, -1.0, 0.0};
    return r;
}

bool same(const RigInstallation& a, const RigInstallation& b) {
    return a.alpha_rad == b.alpha_rad && a.gamma_rad == b.gamma_rad && a.psi_rad == b.psi_rad && a.t_m == b.t_m &&
           a.range_offset_m == b.range_offset_m && a.latency_s == b.latency_s &&
           a.tilt_lever_arm_m == b.tilt_lever_arm_m && a.tilt_zero_error_rad == b.tilt_zero_error_rad &&
           a.tilt_axis == b.tilt_axis;
}

}  // namespace

TEST_CASE("installation JSON: every field, exact round trip through text", "[calib_json]") {
    const RigInstallation r = sample();
    const json j = installation_json(r);
    CHECK(j.size() == 9);
    CHECK(j["t_m"] == json::array({0.004, -0.003, 0.05}));
    CHECK(j["tilt_axis"] == json::array({0.0, -1.0, 0.0}));
    const auto back = installation_from_json(json::parse(j.dump()));
    REQUIRE(back);
    CHECK(same(*back, r));
    CHECK(r2d::calib::is_finite(r));
}

TEST_CASE("installation JSON: absent keys take the caller's defaults", "[calib_json]") {
    const auto r = installation_from_json(json{{"alpha_rad", 0.5}}, sample());
    REQUIRE(r);
    CHECK(r->alpha_rad == 0.5);
    RigInstallation expected = sample();
    expected.alpha_rad = 0.5;
    CHECK(same(*r, expected));
}

TEST_CASE("installation JSON: bad input is an error naming the key", "[calib_json]") {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    struct Case {
        json j;
        const char* error;
    };
    const std::vector<Case> cases = {
        {json::array({1, 2}), "\"installation\" is not an object"},
        {json{{"alpha_rad", 0.1}, {"alpha_deg", 3}}, "unknown key \"alpha_deg\""},
        {json{{"alpha_rad", "0.1"}}, "alpha_rad is not a finite number"},
        {json{{"gamma_rad", nan}}, "gamma_rad is not a finite number"},  // nlohmann keeps NaN in memory
        {json{{"gamma_rad", nullptr}}, "gamma_rad is not a finite number"},  // and writes it as null
        {json{{"t_m", json::array({1.0, 2.0})}}, "t_m is not an array of 3 numbers"},
        {json{{"t_m", json::array({1.0, "2", 3.0})}}, "t_m is not an array of 3 finite numbers"},
        {json{{"alpha_rad", 0.2}, {"tilt_axis", json::array({0, 0, 0})}}, "tilt_axis is zero"},
    };
    for (const Case& c : cases) {
        INFO(c.j.dump());
        const auto r = installation_from_json(c.j, sample());
        REQUIRE_FALSE(r);
        CHECK(r.error().message == c.error);
    }
}

TEST_CASE("installation JSON: is_finite spots any non-finite field", "[calib_json]") {
    RigInstallation r = sample();
    r.tilt_lever_arm_m.z() = std::numeric_limits<double>::infinity();
    CHECK_FALSE(r2d::calib::is_finite(r));
    r = sample();
    r.latency_s = std::numeric_limits<double>::quiet_NaN();
    CHECK_FALSE(r2d::calib::is_finite(r));
}
