// Ray casting against the room and boxes, the range model, and per-beam timing.
#include "sim_test_util.hpp"

#include <catch2/catch.hpp>

#include <cmath>
#include <numbers>

using namespace r2d::sim;
using namespace r2d::sim::test;
using Eigen::Vector3d;

namespace {
constexpr double kDeg = std::numbers::pi / 180;
}

TEST_CASE("rays hit floor, ceiling and walls at hand-computed ranges", "[sim][scene]") {
    const Scene scene(Room{}, {});  // x -3..3, y -4..4, z 0..3
    const Vector3d o(0.5, -1.0, 1.0);
    struct Row {
        Vector3d dir;
        double range_m;
        SurfaceKind kind;
        double incidence_deg;
    };
    const Row rows[] = {
        {{0, 0, -1}, 1.0, SurfaceKind::floor, 0},
        {{0, 0, 1}, 2.0, SurfaceKind::ceiling, 0},
        {{1, 0, 0}, 2.5, SurfaceKind::wall, 0},
        {{-1, 0, 0}, 3.5, SurfaceKind::wall, 0},
        {{0, 1, 0}, 5.0, SurfaceKind::wall, 0},
        {{0, -1, 0}, 3.0, SurfaceKind::wall, 0},
        {{1, 1, 0}, 2.5 * std::sqrt(2.0), SurfaceKind::wall, 45},  // x wall first (2.5 < 5)
        {{0, 1, -1}, std::sqrt(2.0), SurfaceKind::floor, 45},
        {{std::cos(30 * kDeg), 0, std::sin(30 * kDeg)}, 2.5 / std::cos(30 * kDeg), SurfaceKind::wall, 30},
    };
    for (const Row& r : rows) {
        INFO(r.dir.transpose());
        const auto hit = scene.cast(o, r.dir * 3.0);  // direction need not be unit length
        REQUIRE(hit);
        CHECK(hit->range_m == Approx(r.range_m).epsilon(1e-12));
        CHECK(hit->kind == r.kind);
        CHECK(hit->incidence_rad == Approx(r.incidence_deg * kDeg).margin(1e-9));
    }
}

TEST_CASE("boxes occlude the walls, their faces give incidence", "[sim][scene]") {
    Box b{{1.0, -0.5, 0.0}, {2.0, 0.5, 1.5}, 0.4};
    const Scene scene(Room{}, {b});
    const Vector3d o(0.0, 0.0, 1.0);
    auto hit = scene.cast(o, {1, 0, 0});
    REQUIRE(hit);
    CHECK(hit->kind == SurfaceKind::box);
    CHECK(hit->range_m == Approx(1.0));
    CHECK(hit->reflectivity == 0.4);
    // Rising 0.6 m per metre the beam is at z = 1.6 over the box front (top at 1.5): it
    // misses the box and meets the x = 3 wall at z = 2.8.
    hit = scene.cast(o, {1, 0, 0.6});
    REQUIRE(hit);
    CHECK(hit->kind == SurfaceKind::wall);
    CHECK(hit->range_m == Approx(3.0 * std::sqrt(1.36)));
    // Rising 0.4 m per metre it hits the front face at z = 1.4.
    hit = scene.cast(o, {1, 0, 0.4});
    REQUIRE(hit);
    CHECK(hit->kind == SurfaceKind::box);
    CHECK(hit->range_m == Approx(std::sqrt(1.16)));
    // A beam hitting the side face at 30 deg.
    hit = scene.cast({1.1, -2.0, 1.0}, {std::sin(30 * kDeg), std::cos(30 * kDeg), 0});
    REQUIRE(hit);
    CHECK(hit->kind == SurfaceKind::box);
    CHECK(hit->range_m == Approx(1.5 / std::cos(30 * kDeg)));
    CHECK(hit->incidence_rad == Approx(30 * kDeg));
}

TEST_CASE("a tilted ceiling", "[sim][scene]") {
    Room room;
    room.ceiling_tilt_deg = 10;
    room.ceiling_tilt_axis_deg = 0;  // about +x: the ceiling rises towards +y
    const Scene scene(room, {});
    const auto hit = scene.cast({0.0, 1.0, 1.0}, {0, 0, 1});
    REQUIRE(hit);
    CHECK(hit->kind == SurfaceKind::ceiling);
    CHECK(hit->range_m == Approx(2.0 + std::tan(10 * kDeg)));
    CHECK(hit->incidence_rad == Approx(10 * kDeg));
    const auto centre = scene.cast({0.0, 0.0, 1.0}, {0, 0, 1});
    CHECK(centre->range_m == Approx(2.0));
    const auto low = scene.cast({0.0, -2.0, 1.0}, {0, 0, 1});
    CHECK(low->range_m == Approx(2.0 - 2 * std::tan(10 * kDeg)));
}

TEST_CASE("contains: inside the room, outside the boxes", "[sim][scene]") {
    const Scene scene(Room{}, {Box{{1, 1, 0}, {2, 2, 1}, 0.5}});
    CHECK(scene.contains({0, 0, 1}));
    CHECK_FALSE(scene.contains({1.5, 1.5, 0.5}));
    CHECK_FALSE(scene.contains({0, 0, 3.5}));
    CHECK_FALSE(scene.contains({-3.5, 0, 1}));
}

TEST_CASE("range model: quantisation, error codes and intensities", "[sim][scene]") {
    RangeModel m;
    m.sigma_mm = 0;
    Noise noise(1);
    Hit h;
    h.range_m = 2.0004;
    h.reflectivity = 0.5;
    h.incidence_rad = 0;
    auto r = measure(h, m, noise);
    CHECK(r.range_mm == 2000);
    CHECK(*r.truth_range_m == 2.0004);
    CHECK(r.intensity == static_cast<std::uint32_t>(std::round(10000 * 0.5 / (2.0004 * 2.0004))));
    h.incidence_rad = 60 * kDeg;  // half the intensity at 60 deg
    CHECK(measure(h, m, noise).intensity == static_cast<std::uint32_t>(std::round(10000 * 0.25 / (2.0004 * 2.0004))));
    h.incidence_rad = 0;
    h.range_m = 8.0;  // far: falls to the floor value
    CHECK(measure(h, m, noise).intensity == 100);
    h.range_m = 0.05;  // near: saturates
    CHECK(measure(h, m, noise).intensity == 16000);
    h.range_m = 0.010;  // nearer than DMIN
    r = measure(h, m, noise);
    CHECK(r.range_mm == kTooNearCode);
    h.range_m = 31.0;  // beyond max range
    r = measure(h, m, noise);
    CHECK(r.range_mm == kNoObjectCode);
    CHECK_FALSE(r.truth_range_m);
    CHECK(measure(std::nullopt, m, noise).range_mm == kNoObjectCode);
    h.range_m = 2.0;
    h.reflectivity = 0.0;
    CHECK(measure(h, m, noise).range_mm == kNoObjectCode);
}

TEST_CASE("the range noise has the configured sigma", "[sim][scene]") {
    RangeModel m;  // sigma 10 mm
    Noise noise(42);
    Hit h;
    h.range_m = 5.0;
    h.reflectivity = 0.5;
    constexpr int n = 8000;
    double sum = 0, sum2 = 0;
    for (int i = 0; i < n; ++i) {
        const double e = static_cast<double>(measure(h, m, noise).range_mm) - 5000.0;
        sum += e;
        sum2 += e * e;
    }
    const double mean = sum / n;
    const double sd = std::sqrt(sum2 / n - mean * mean);
    // Quantisation adds 1/12 mm^2. Tolerances: 5 standard errors of the mean and of the sd.
    const double sigma = std::sqrt(100.0 + 1.0 / 12);
    CHECK(std::abs(mean) < 5 * sigma / std::sqrt(n));
    CHECK(std::abs(sd - sigma) < 5 * sigma / std::sqrt(2.0 * n));
}

TEST_CASE("every beam is fired from the pose at its own time", "[sim][scene]") {
    // The sensor slides along -x at 10 m/s during the scan: the front wall (x = 3) recedes.
    struct Sliding final : PoseSource {
        Pose pose_at(std::int64_t t_ns) override {
            times.push_back(t_ns);
            const double t_s = static_cast<double>(t_ns) * 1e-9;
            return Pose::from_rpy_deg({-10.0 * (t_s - 0.025), 0.0, 1.0}, {0, 0, 0});
        }
        std::vector<std::int64_t> times;
    };
    Room room;
    room.min_xy_m = {-30, -4};
    auto poses = std::make_shared<Sliding>();
    Harness h(exact_config(), Scene(room, {}), poses);
    h.device.receive("MD0000108001001\n", 0);
    const auto chunks = h.chunks(100);
    REQUIRE(chunks.size() == 2);
    REQUIRE(poses->times.size() == 1081);
    const std::int64_t step0 = chunks[1].scan->step0_ns;
    CHECK(step0 == 25'000'000);
    for (int i = 0; i <= 1080; ++i)
        CHECK(poses->times[static_cast<std::size_t>(i)] == step0 + std::llround(i * 25e6 / 1440));
    // Step 540 fires 9.375 ms after step 0, when the sensor is at x = -0.09375 m.
    const auto& truth = chunks[1].scan->truth_range_m;
    CHECK(*truth[540] == Approx(3.09375).epsilon(1e-9));
    CHECK(chunks[1].scan->ranges_mm[540] == 3094);
}
