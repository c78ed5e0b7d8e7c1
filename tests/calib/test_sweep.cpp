// The sweep data model and the simulated rig's in-process sweeps: sizes, checks, Separate(), the
// pan rate, and the ground truth — every noiseless ray, projected with the true installation,
// lies on the room surface it hit.
#include "calib_scenes.hpp"

#include "r2d/calib/sweep.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <stdexcept>

using namespace r2d::calib;
using r2d::calib::test::busy_installation;
using r2d::calib::test::deg;

namespace {

/// What Sweep::check() refuses, or "passes" when it does not.
std::string violation_of(const Sweep& sweep) {
    const auto checked = sweep.check();
    return checked ? std::string("passes") : checked.error().message;
}

// Distance of a pan-frame point (rig at (0,0,h)) to the nearest surface of the §3.1 room.
double distance_to_room_m(const Eigen::Vector3d& p_pan, double h) {
    const Eigen::Vector3d p = p_pan + Eigen::Vector3d(0, 0, h);
    const double d[] = {std::abs(p.x() + 3.0), std::abs(p.x() - 3.0), std::abs(p.y() + 2.5),
                        std::abs(p.y() - 2.5), std::abs(p.z()), std::abs(p.z() - 3.0)};
    return *std::min_element(std::begin(d), std::end(d));
}

}  // namespace

TEST_CASE("a synthetic 360 degree sweep has the shape the estimators expect") {
    const Sweep sweep = test::sweep_of(test::analysis_room(), busy_installation(), 10.0);
    REQUIRE(sweep.check());
    CHECK(sweep.scan_count() == 720);
    CHECK(sweep.ray_count() == 720 * 1081);
    const SweepHalves halves = separate(sweep);
    CHECK(halves.front.size() == 360);
    CHECK(halves.followed.size() == 360);
    CHECK(halves.travel_rad == Approx(deg(359.5)).margin(1e-9));
    const Eigen::ArrayXd rate = sweep.pan_rate_rad_per_s();
    CHECK(rate.minCoeff() == Approx(deg(20.0)).epsilon(1e-9));
    CHECK(rate.maxCoeff() == Approx(deg(20.0)).epsilon(1e-9));
    // Every step of the §3.1 room is within range: no NaN except below DMIN (none here).
    Eigen::Index valid = 0;
    for (Eigen::Index k = 0; k < sweep.ray_count(); ++k) valid += sweep.valid(k) ? 1 : 0;
    CHECK(valid == sweep.ray_count());
}

TEST_CASE("a synthetic sweep at two pan speeds: each stretch at its speed, one way, the rays on the room") {
    const RigInstallation rig = busy_installation();  // δt 4 ms
    const Sweep sweep = test::sweep_at_speeds(test::analysis_room(), rig, 0.0, 1, {20.0, 60.0});
    REQUIRE(sweep.check());
    // 180° at 20°/s is 9 s (360 scans), 180° at 60°/s 3 s (120 scans).
    CHECK(sweep.scan_count() == 480);
    const Eigen::ArrayXd rate = sweep.pan_rate_rad_per_s();
    const Eigen::Index steps = sweep.steps_per_scan();
    CHECK(rate[10 * steps] == Approx(deg(20.0)).epsilon(1e-9));
    CHECK(rate[350 * steps] == Approx(deg(20.0)).epsilon(1e-9));
    CHECK(rate[370 * steps] == Approx(deg(60.0)).epsilon(1e-9));
    CHECK(rate[479 * steps] == Approx(deg(60.0)).epsilon(1e-9));
    // Noiseless: every ray, its pan taken back by δt at its own scan's rate, lies on a surface
    // (the scans at the change of speed excepted: their rate is the mean of the two).
    double worst_m = 0.0;
    for (Eigen::Index s = 0; s < sweep.scan_count(); s += 3) {
        if (s >= 359 && s <= 361) continue;
        for (std::int32_t step = sweep.geometry.first_step(); step <= sweep.geometry.last_step(); step += 5) {
            const Eigen::Index k = sweep.index(s, step);
            const double pan_true = sweep.pan_rad[k] - rig.latency_s * rate[k];
            const Eigen::Vector3d p =
                point_in_pan(sweep.range_m[k], sweep.theta_rad(step), pan_true, sweep.tilt_rad[k], rig);
            worst_m = std::max(worst_m, distance_to_room_m(p, 1.0));
        }
    }
    CHECK(worst_m <= 0.0005 + 1e-9);
    // A profile that reverses, or stands still, is refused.
    r2d::sim::SweepSpec spec;
    spec.pan_profile = {{deg(20.0), deg(90.0)}, {deg(-20.0), deg(90.0)}};
    CHECK_THROWS_AS(r2d::sim::pan_segments(spec), std::invalid_argument);
    spec.pan_profile = {{0.0, deg(90.0)}};
    CHECK_THROWS_AS(r2d::sim::pan_segments(spec), std::invalid_argument);
}

TEST_CASE("noiseless rays projected with the true installation lie on the room's surfaces") {
    const RigInstallation rig = busy_installation();
    Sweep sweep = test::sweep_of(test::analysis_room(), rig, 0.0);
    // 1 mm quantisation of the reading is all that is left: ≤ 0.5 mm along the ray.
    double worst_m = 0.0;
    for (Eigen::Index s = 0; s < sweep.scan_count(); s += 7) {
        for (std::int32_t step = sweep.geometry.first_step(); step <= sweep.geometry.last_step(); ++step) {
            const Eigen::Index k = sweep.index(s, step);
            // The host's pan sample is at the reported time; the ray fired δt earlier.
            const double pan_true = sweep.pan_rad[k] - rig.latency_s * deg(20.0);
            const Eigen::Vector3d p =
                point_in_pan(sweep.range_m[k], sweep.theta_rad(step), pan_true, sweep.tilt_rad[k], rig);
            worst_m = std::max(worst_m, distance_to_room_m(p, 1.0));
        }
    }
    CHECK(worst_m <= 0.0005 + 1e-9);
    // The same rays projected as the ideal rig of eq. 1 miss the surfaces by centimetres.
    double worst_ideal_m = 0.0;
    for (Eigen::Index s = 0; s < sweep.scan_count(); s += 7)
        for (std::int32_t step = sweep.geometry.first_step(); step <= sweep.geometry.last_step(); step += 10) {
            const Eigen::Index k = sweep.index(s, step);
            const Eigen::Vector3d p =
                point_in_pan(sweep.range_m[k], sweep.theta_rad(step), sweep.pan_rad[k], 0.0, RigInstallation{});
            worst_ideal_m = std::max(worst_ideal_m, distance_to_room_m(p, 1.0));
        }
    CHECK(worst_ideal_m > 0.1);
}

TEST_CASE("sweep checks name the violation") {
    Sweep sweep = test::sweep_of(test::analysis_room(), RigInstallation{}, 10.0, 1, 1.0, 10.0);
    REQUIRE(sweep.check());
    SECTION("a range that is neither NaN nor positive") {
        sweep.range_m[5] = -1.0;
        CHECK_THAT(violation_of(sweep), Catch::Contains("range_m of ray 5"));
    }
    SECTION("a non-finite time") {
        sweep.time_s[1081 + 3] = std::numeric_limits<double>::infinity();
        CHECK_THAT(violation_of(sweep), Catch::Contains("time_s of ray 1084 (scan 1, step 3)"));
    }
    SECTION("a pan that reverses") {
        const Eigen::Index k = sweep.index(4, 540);
        sweep.pan_rad[k] = sweep.pan_rad[sweep.index(2, 540)];
        CHECK_THAT(violation_of(sweep), Catch::Contains("reverses"));
    }
    SECTION("arrays of the wrong size") {
        sweep.tilt_rad.conservativeResize(10);
        CHECK_THAT(violation_of(sweep), Catch::Contains("tilt_rad: 10 values"));
    }
    SECTION("a negative pan sigma") {
        sweep.pan_sigma_rad[0] = -1e-6;
        CHECK_THAT(violation_of(sweep), Catch::Contains("pan_sigma_rad of ray 0"));
    }
}

TEST_CASE("separate() keeps whole scans and ignores travel beyond 360 degrees") {
    const Sweep sweep = test::sweep_of(test::analysis_room(), RigInstallation{}, 10.0, 1, 1.0, 400.0);
    const SweepHalves halves = separate(sweep);
    CHECK(halves.front.size() == 360);
    CHECK(halves.followed.size() == 360);
    CHECK(static_cast<Eigen::Index>(halves.front.size() + halves.followed.size()) < sweep.scan_count());
    CHECK(halves.followed.front() == 360);
    const Sweep empty;
    CHECK(separate(empty).front.empty());
}
