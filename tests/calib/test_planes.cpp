// Plane fits and the segmentation of a rig's room cloud: exact planes are recovered exactly,
// degenerate point sets give no plane, and the §3.1 room's sweep, projected with the true
// installation, splits into its ceiling, floor and four walls at the right offsets, with a
// member RMS at the range noise, the same way every time.
#include "calib_scenes.hpp"

#include "r2d/calib/planes.hpp"
#include "r2d/calib/rig_model.hpp"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

using namespace r2d::calib;
using r2d::calib::test::deg;
using r2d::calib::test::realistic_installation;

namespace {

constexpr double kPlanesSigmaMm = 10.0;

const Sweep& planes_room_sweep() {
    static const Sweep s = test::sweep_of(test::analysis_room(), realistic_installation(), kPlanesSigmaMm, 7);
    return s;
}

Eigen::Matrix3Xd project_all(const Sweep& sweep, const RigInstallation& rig) {
    Eigen::Matrix3Xd pts(3, sweep.ray_count());
    const std::int32_t first = sweep.geometry.first_step();
    for (Eigen::Index k = 0; k < sweep.ray_count(); ++k) {
        if (!sweep.valid(k)) {
            pts.col(k).setConstant(std::numeric_limits<double>::quiet_NaN());
            continue;
        }
        const double theta = sweep.theta_rad(static_cast<std::int32_t>(first + k % sweep.steps_per_scan()));
        pts.col(k) = point_in_pan(sweep.range_m[k], theta, sweep.pan_rad[k], sweep.tilt_rad[k], rig);
    }
    return pts;
}

}  // namespace

TEST_CASE("fit_plane recovers an exact plane and orients it toward the rig") {
    const Eigen::Vector3d n = Eigen::Vector3d(0.2, -0.3, 1.0).normalized();
    const double d = 2.0;  // the plane n·p = 2 lies beyond the origin along n
    Eigen::Matrix3Xd pts(3, 50);
    const Eigen::Vector3d e1 = n.unitOrthogonal(), e2 = n.cross(e1);
    for (int i = 0; i < 50; ++i) pts.col(i) = d * n + (i % 7 - 3.0) * e1 + (i / 7 - 3.5) * 0.5 * e2;
    const FittedPlane f = fit_plane(pts);
    REQUIRE(f.points == 50);
    // Oriented toward the origin: normal −n, offset −2, so the rig is in front (n·0 − d > 0).
    CHECK((f.normal + n).norm() < 1e-12);
    CHECK(f.offset_m == Approx(-2.0).margin(1e-12));
    CHECK(f.rms_m < 1e-9);
    CHECK(f.distance_m(Eigen::Vector3d::Zero()) > 0.0);
    CHECK(f.distance_m(3.0 * n) < 0.0);  // behind the surface

    // A subset by index gives the same plane.
    const std::vector<Eigen::Index> some{0, 5, 9, 20, 33};
    const FittedPlane g = fit_plane(pts, some);
    CHECK(g.points == 5);
    CHECK(g.offset_m == Approx(-2.0).margin(1e-9));
}

TEST_CASE("fit_plane gives no plane for too few, collinear or non-finite points") {
    Eigen::Matrix3Xd two(3, 2);
    two << 0, 1, 0, 0, 0, 0;
    CHECK(fit_plane(two).points == 0);
    Eigen::Matrix3Xd line(3, 10);
    for (int i = 0; i < 10; ++i) line.col(i) = Eigen::Vector3d(1, 2, 3) * i;
    CHECK(fit_plane(line).points == 0);
    Eigen::Matrix3Xd nan = Eigen::Matrix3Xd::Constant(3, 10, std::numeric_limits<double>::quiet_NaN());
    CHECK(fit_plane(nan).points == 0);
    CHECK(segment_planes(nan).empty());
    CHECK(segment_planes(Eigen::Matrix3Xd(3, 0)).empty());
}

TEST_CASE("segment_planes finds a box's six faces from a noisy point set") {
    // 6 faces of the §3.1 room sampled uniformly with 10 mm noise, plus 5% clutter.
    std::mt19937_64 rng(3);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    std::normal_distribution<double> noise(0.0, 0.01);
    const int per_face = 8000;
    Eigen::Matrix3Xd pts(3, 6 * per_face + 2400);
    Eigen::Index c = 0;
    for (int f = 0; f < 6; ++f)
        for (int i = 0; i < per_face; ++i) {
            const double a = u(rng), b = u(rng), e = noise(rng);
            Eigen::Vector3d p;
            switch (f) {
                case 0: p = {-3 + 6 * a, -2.5 + 5 * b, 2.0 + e}; break;
                case 1: p = {-3 + 6 * a, -2.5 + 5 * b, -1.0 + e}; break;
                case 2: p = {3.0 + e, -2.5 + 5 * a, -1 + 3 * b}; break;
                case 3: p = {-3.0 + e, -2.5 + 5 * a, -1 + 3 * b}; break;
                case 4: p = {-3 + 6 * a, 2.5 + e, -1 + 3 * b}; break;
                default: p = {-3 + 6 * a, -2.5 + e, -1 + 3 * b}; break;
            }
            pts.col(c++) = p;
        }
    for (int i = 0; i < 2400; ++i) pts.col(c++) = Eigen::Vector3d(-2 + 4 * u(rng), -2 + 4 * u(rng), -0.8 + 2.6 * u(rng));
    SegmentOptions o;
    o.min_points = 1000;
    const auto segs = segment_planes(pts, o);
    REQUIRE(segs.size() == 6);
    int ceilings = 0, floors = 0, walls = 0;
    for (const PlaneSegment& s : segs) {
        CHECK(s.plane.rms_m < 0.02);
        CHECK(static_cast<int>(s.members.size()) >= per_face * 9 / 10);
        ceilings += s.plane.kind == PlaneKind::ceiling;
        floors += s.plane.kind == PlaneKind::floor;
        walls += s.plane.kind == PlaneKind::wall;
    }
    CHECK(ceilings == 1);
    CHECK(floors == 1);
    CHECK(walls == 4);
}

TEST_CASE("segment_planes splits the analysis room's sweep into ceiling, floor and four walls") {
    const Sweep& sweep = planes_room_sweep();
    const Eigen::Matrix3Xd pts = project_all(sweep, realistic_installation());
    const auto segs = segment_planes(pts);
    REQUIRE(segs.size() == 6);
    // Largest first, members disjoint.
    for (std::size_t i = 1; i < segs.size(); ++i) CHECK(segs[i - 1].members.size() >= segs[i].members.size());
    std::vector<char> used(static_cast<std::size_t>(pts.cols()), 0);
    std::size_t assigned = 0, shared = 0;
    for (const PlaneSegment& s : segs)
        for (Eigen::Index m : s.members) {
            shared += used[static_cast<std::size_t>(m)] ? 1 : 0;
            used[static_cast<std::size_t>(m)] = 1;
            ++assigned;
        }
    CHECK(shared == 0);
    // Every ray hits one of the six surfaces: nearly all are assigned (corners may go either way).
    CHECK(static_cast<double>(assigned) > 0.99 * static_cast<double>(pts.cols()));

    // Offsets in the pan frame (rig at height 1): ceiling z = 2, floor z = −1, walls x = ±3, y = ±2.5.
    const double sigma_m = kPlanesSigmaMm * 1e-3;
    int walls = 0;
    for (const PlaneSegment& s : segs) {
        const FittedPlane& f = s.plane;
        // Member RMS is the range noise (projected on the normal, ≤ σ) plus quantisation.
        CHECK(f.rms_m < 1.2 * sigma_m);
        CHECK(f.rms_m > 0.5 * sigma_m);
        const Eigen::Vector3d foot = f.offset_m * f.normal;  // closest point to the rig
        switch (f.kind) {
            case PlaneKind::ceiling: CHECK(foot.z() == Approx(2.0).margin(1e-3)); break;
            case PlaneKind::floor: CHECK(foot.z() == Approx(-1.0).margin(1e-3)); break;
            case PlaneKind::wall:
                ++walls;
                CHECK((std::abs(std::abs(foot.x()) - 3.0) < 1e-3 || std::abs(std::abs(foot.y()) - 2.5) < 1e-3));
                break;
            case PlaneKind::other: FAIL("a room face classified as other"); break;
        }
    }
    CHECK(walls == 4);
    CHECK(segs[0].plane.kind == PlaneKind::ceiling);  // the largest surface seen

    SECTION("deterministic: the same cloud and seed give the same segments") {
        const auto again = segment_planes(pts);
        REQUIRE(again.size() == segs.size());
        for (std::size_t i = 0; i < segs.size(); ++i) {
            CHECK(again[i].members == segs[i].members);
            CHECK(again[i].plane.offset_m == segs[i].plane.offset_m);
        }
    }
}
