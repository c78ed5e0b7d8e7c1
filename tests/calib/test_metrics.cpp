// Quality metrics on synthetic planes with known Gaussian noise: every statistic is checked
// against its expectation for the noise, with a tolerance of a few standard errors of that
// statistic for the sample size (derived below each check), not tuned.
#include "calib_scenes.hpp"
#include "r2d/calib/metrics.hpp"

#include <catch2/catch.hpp>

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>

using namespace r2d::calib;

using r2d::calib::test::kNaN;

namespace {

constexpr double kSigmaM = 0.010;

/// A plane patch with Gaussian deviations along its normal: a square grid of `spacing_m` over
/// ±half_m in two in-plane directions of our own choosing (turned by 17° against any axis, so the
/// metric's cells do not line up with the grid), plus an optional deterministic bump.
struct Patch {
    Eigen::Matrix3Xd points;
    std::vector<double> true_dev_m;
    FittedPlane plane;
};

Patch make_patch(const Eigen::Vector3d& normal, double offset_m, double half_m, double spacing_m, double sigma_m,
                 std::uint64_t seed, double bump_amplitude_m = 0.0, double bump_wavelength_m = 1.0) {
    Patch patch;
    patch.plane.normal = normal.normalized();
    patch.plane.offset_m = offset_m;
    const Eigen::Vector3d n = patch.plane.normal;
    const Eigen::Vector3d seed_axis = std::abs(n.z()) < 0.9 ? Eigen::Vector3d::UnitZ() : Eigen::Vector3d::UnitX();
    Eigen::Vector3d a = n.cross(seed_axis).normalized();
    a = Eigen::AngleAxisd(17.0 * std::numbers::pi / 180.0, n) * a;
    const Eigen::Vector3d b = n.cross(a);
    const int per_side = static_cast<int>(std::lround(2.0 * half_m / spacing_m));
    patch.points.resize(3, static_cast<Eigen::Index>(per_side) * per_side);
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> noise(0.0, sigma_m);
    Eigen::Index k = 0;
    for (int i = 0; i < per_side; ++i)
        for (int j = 0; j < per_side; ++j) {
            const double u = -half_m + (i + 0.5) * spacing_m, v = -half_m + (j + 0.5) * spacing_m;
            const double dev = noise(rng) + bump_amplitude_m * std::sin(2.0 * std::numbers::pi * u / bump_wavelength_m);
            patch.points.col(k++) = n * offset_m + u * a + v * b + dev * n;
            patch.true_dev_m.push_back(dev);
        }
    return patch;
}

std::vector<Eigen::Index> all_members(Eigen::Index n, Eigen::Index first = 0) {
    std::vector<Eigen::Index> m(static_cast<std::size_t>(n));
    for (Eigen::Index k = 0; k < n; ++k) m[static_cast<std::size_t>(k)] = first + k;
    return m;
}

// A ceiling 2 m above the rig, tilted by 0.3°; its normal points down, toward the rig.
const Eigen::Vector3d kCeilingNormal =
    Eigen::AngleAxisd(0.3 * std::numbers::pi / 180.0, Eigen::Vector3d(1, 2, 0).normalized()) * -Eigen::Vector3d::UnitZ();

const Patch& noisy_ceiling() {
    // 400 × 400 points at 1 cm: ~100 per 10 cm cell.
    static const Patch patch = make_patch(kCeilingNormal, -2.0, 2.0, 0.01, kSigmaM, 7);
    return patch;
}

}  // namespace

TEST_CASE("deviation statistics of a plane with Gaussian noise match the noise") {
    const Patch& patch = noisy_ceiling();
    const auto members = all_members(patch.points.cols());
    const DeviationStats s = deviation_stats(patch.points, members, patch.plane);
    const double n = static_cast<double>(members.size());
    REQUIRE(s.points == 160000);

    // mean: standard error σ/√n.
    CHECK(std::abs(s.mean_m) < 5.0 * kSigmaM / std::sqrt(n));
    // mean |dev| = σ·√(2/π); |X| has sd σ·√(1 − 2/π).
    CHECK(std::abs(s.mean_abs_m - kSigmaM * std::sqrt(2.0 / std::numbers::pi)) <
          5.0 * kSigmaM * std::sqrt(1.0 - 2.0 / std::numbers::pi) / std::sqrt(n));
    // RMS = σ; its standard error is σ/√(2n).
    CHECK(std::abs(s.rms_m - kSigmaM) < 5.0 * kSigmaM / std::sqrt(2.0 * n));
    // ±15 mm at σ = 10 mm: erf(1.5/√2) = 0.8664; binomial standard error √(p(1−p)/n).
    const double p = std::erf(1.5 / std::sqrt(2.0));
    CHECK(p == Approx(0.8664).margin(1e-4));
    CHECK(std::abs(s.within_fraction - p) < 5.0 * std::sqrt(p * (1.0 - p) / n));
    // P97.5 − P2.5 = 2·1.95996σ; each quantile's standard error is √(q(1−q)/n)/φ(z)·σ.
    const double z = 1.959964, phi = std::exp(-0.5 * z * z) / std::sqrt(2.0 * std::numbers::pi);
    const double quantile_se = std::sqrt(0.025 * 0.975 / n) / phi * kSigmaM;
    CHECK(std::abs(s.thickness_m - 2.0 * z * kSigmaM) < 5.0 * std::sqrt(2.0) * quantile_se);

    // Systematic RMS of pure noise: a cell of m points has mean² of expectation σ²/m and sd
    // √2·σ²/m; over C cells RMS² has relative standard error √(2/C). Cells on the patch's
    // ragged edge have fewer points, so E[RMS²] = σ²·mean(1/m) is a little above σ²/mean(m).
    const double per_cell = n / s.cells;
    REQUIRE(s.cells > 1500);
    REQUIRE(per_cell > 90.0);
    const double expected_sq = kSigmaM * kSigmaM / per_cell;
    CHECK(s.systematic_rms_m * s.systematic_rms_m > expected_sq * (1.0 - 5.0 * std::sqrt(2.0 / s.cells)));
    CHECK(s.systematic_rms_m * s.systematic_rms_m < expected_sq * (1.1 + 5.0 * std::sqrt(2.0 / s.cells)));
}

TEST_CASE("the systematic error sees a shape error the noise hides") {
    // A 5 mm sine of 1 m wavelength: per point it barely changes the RMS (√(10² + 5²/2) mm), but
    // the cell means keep it: RMS² ≈ (A·k)²/2 + σ²/m with k ∈ [0.95, 1] the smoothing of a 10 cm
    // cell (sinc(π·0.1) = 0.984 for cells along the wave; a cell turned 17° smooths a little more).
    const double amplitude = 0.005;
    const Patch patch = make_patch(kCeilingNormal, -2.0, 2.0, 0.01, kSigmaM, 8, amplitude, 1.0);
    const auto members = all_members(patch.points.cols());
    const DeviationStats s = deviation_stats(patch.points, members, patch.plane);
    const double noise_sq = kSigmaM * kSigmaM / (static_cast<double>(s.points) / s.cells);
    const double low = std::sqrt(std::pow(amplitude * 0.95, 2) / 2.0 + noise_sq * 0.8);
    const double high = std::sqrt(std::pow(amplitude, 2) / 2.0 + noise_sq * 1.2);
    CHECK(s.systematic_rms_m > low);
    CHECK(s.systematic_rms_m < high);
    CHECK(s.systematic_rms_m > 3.0 * std::sqrt(noise_sq));  // and the noise alone would give √noise_sq
}

TEST_CASE("deviation statistics skip NaN rays, count no members as no points, and refuse foreign indices") {
    Patch patch = make_patch(Eigen::Vector3d::UnitX(), 3.0, 0.5, 0.01, kSigmaM, 9);
    patch.points.col(0).setConstant(kNaN);
    patch.points(1, 1) = kNaN;
    const auto members = all_members(patch.points.cols());
    CHECK(deviation_stats(patch.points, members, patch.plane).points == patch.points.cols() - 2);
    CHECK(deviations_m(patch.points, members, patch.plane).size() == static_cast<std::size_t>(patch.points.cols() - 2));

    const DeviationStats none = deviation_stats(patch.points, {}, patch.plane);
    CHECK(none.points == 0);
    CHECK(none.rms_m == 0.0);
    CHECK(none.cells == 0);

    const std::vector<Eigen::Index> outside{0, patch.points.cols()};
    CHECK_THROWS_AS(deviation_stats(patch.points, outside, patch.plane), std::invalid_argument);
    const std::vector<Eigen::Index> negative{-1};
    CHECK_THROWS_AS(deviations_m(patch.points, negative, patch.plane), std::invalid_argument);
}

TEST_CASE("plane_basis completes the normal to a right-handed orthonormal frame") {
    for (const Eigen::Vector3d& n : {Eigen::Vector3d(0, 0, -1), Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0, 1, 0),
                                    Eigen::Vector3d(0.3, -0.2, 0.9), Eigen::Vector3d(1, 1, 1)}) {
        const auto [e1, e2] = plane_basis(n);
        INFO(n.transpose());
        CHECK(std::abs(e1.norm() - 1.0) < 1e-12);
        CHECK(std::abs(e2.norm() - 1.0) < 1e-12);
        CHECK(std::abs(e1.dot(n)) < 1e-12);
        CHECK(std::abs(e2.dot(n)) < 1e-12);
        CHECK(std::abs(e1.dot(e2)) < 1e-12);
        CHECK((e1.cross(e2) - n.normalized()).norm() < 1e-12);
    }
}

TEST_CASE("histogram: bin edges, the outside counts and non-finite values") {
    struct Case {
        double value;
        int bin;  // -1: below, -2: above, -3: not counted
    };
    const Case cases[] = {
        {-0.1, 0},           {-0.0999, 0},    {-0.0975, 1},     {0.0005, 50}, {0.0999999, 99},
        {0.1, -2},           {0.5, -2},       {-0.1000001, -1}, {kNaN, -3}, {std::numeric_limits<double>::infinity(), -3},
        {-std::numeric_limits<double>::infinity(), -3},
    };
    for (const Case& c : cases) {
        const double v[] = {c.value};
        const Histogram h = histogram(v, -0.1, 0.002, 100);
        INFO("value " << c.value);
        REQUIRE(h.counts.size() == 100);
        int counted = 0, at = -3;
        for (std::size_t i = 0; i < h.counts.size(); ++i)
            if (h.counts[i] != 0) {
                counted += h.counts[i];
                at = static_cast<int>(i);
            }
        if (h.below) at = -1;
        if (h.above) at = -2;
        CHECK(counted + h.below + h.above == (c.bin == -3 ? 0 : 1));
        CHECK(at == c.bin);
    }
    SECTION("a degenerate layout counts everything outside") {
        const double v[] = {-1.0, 0.0, 1.0};
        const Histogram h = histogram(v, 0.0, 0.0, 10);
        CHECK(h.counts.empty());
        CHECK(h.below == 1);
        CHECK(h.above == 2);
    }
}

TEST_CASE("kernel density of Gaussian noise: Silverman's bandwidth, unit mass, the smoothed peak") {
    const std::vector<double>& dev = noisy_ceiling().true_dev_m;
    const KernelDensity kd = kernel_density(dev, -0.1, 0.1, 201);
    REQUIRE(kd.x_m.size() == 201);
    REQUIRE(kd.density.size() == 201);
    CHECK(kd.x_m.front() == -0.1);
    CHECK(kd.x_m.back() == Approx(0.1).margin(1e-15));

    // Silverman's rule computed independently, with sorted order statistics.
    std::vector<double> sorted = dev;
    std::sort(sorted.begin(), sorted.end());
    const double n = static_cast<double>(sorted.size());
    double mean = 0.0, ss = 0.0;
    for (const double x : sorted) mean += x;
    mean /= n;
    for (const double x : sorted) ss += (x - mean) * (x - mean);
    const auto q = [&](double p) {
        const double pos = p * (n - 1.0);
        const auto lo = static_cast<std::size_t>(pos);
        return sorted[lo] + (pos - static_cast<double>(lo)) * (sorted[lo + 1] - sorted[lo]);
    };
    const double h = 0.9 * std::min(std::sqrt(ss / (n - 1.0)), (q(0.75) - q(0.25)) / 1.34) * std::pow(n, -0.2);
    CHECK(kd.bandwidth_m == Approx(h).epsilon(1e-9));

    // Trapezoid over ±10σ: the mass is 1 to 1e-20; what is left is the binning (≤ 1e-3).
    double mass = 0.0;
    for (std::size_t i = 1; i < kd.x_m.size(); ++i)
        mass += 0.5 * (kd.density[i] + kd.density[i - 1]) * (kd.x_m[i] - kd.x_m[i - 1]);
    CHECK(std::abs(mass - 1.0) < 2e-3);

    // The estimate's expectation is N(0, σ² + h²); at the peak its relative standard error is
    // √(1/(2√π·n·h·f)) ≈ 0.8% here.
    const double peak = 1.0 / std::sqrt(2.0 * std::numbers::pi * (kSigmaM * kSigmaM + h * h));
    const double rel_se = std::sqrt(1.0 / (2.0 * std::sqrt(std::numbers::pi) * n * h * peak));
    CHECK(std::abs(kd.density[100] / peak - 1.0) < 4.0 * rel_se);
    // Symmetric noise: the density at ±σ agrees with e^(−½·σ²/(σ²+h²)) of the peak.
    const double at_sigma = peak * std::exp(-0.5 * kSigmaM * kSigmaM / (kSigmaM * kSigmaM + h * h));
    CHECK(std::abs(kd.density[90] / at_sigma - 1.0) < 5.0 * rel_se * 1.3);
    CHECK(std::abs(kd.density[110] / at_sigma - 1.0) < 5.0 * rel_se * 1.3);

    SECTION("no data, one value or no spread give an empty density") {
        CHECK(kernel_density({}, -0.1, 0.1, 201).x_m.empty());
        const double one[] = {0.0};
        CHECK(kernel_density(one, -0.1, 0.1, 201).x_m.empty());
        const double same[] = {0.01, 0.01, 0.01};
        CHECK(kernel_density(same, -0.1, 0.1, 201).x_m.empty());
        const double nan[] = {kNaN, kNaN, 0.0};
        CHECK(kernel_density(nan, -0.1, 0.1, 201).x_m.empty());
        CHECK(kernel_density(dev, 0.1, -0.1, 201).x_m.empty());
    }
}

TEST_CASE("quality metrics over a segmentation: the largest ceiling, wall thickness, the ceiling's distribution") {
    // One cloud: the big ceiling, a small second ceiling patch (a soffit), a floor and two walls
    // with 10 mm and 20 mm of noise.
    const Patch& ceiling = noisy_ceiling();
    const Patch soffit = make_patch(-Eigen::Vector3d::UnitZ(), -1.5, 0.3, 0.01, kSigmaM, 11);
    const Patch floor = make_patch(Eigen::Vector3d::UnitZ(), -1.0, 1.0, 0.01, kSigmaM, 12);
    const Patch wall_a = make_patch(-Eigen::Vector3d::UnitX(), -3.0, 1.0, 0.01, kSigmaM, 13);
    const Patch wall_b = make_patch(Eigen::Vector3d::UnitY(), -2.5, 1.0, 0.01, 2.0 * kSigmaM, 14);
    const Patch* parts[] = {&soffit, &ceiling, &floor, &wall_a, &wall_b};
    const PlaneKind kinds[] = {PlaneKind::ceiling, PlaneKind::ceiling, PlaneKind::floor, PlaneKind::wall,
                               PlaneKind::wall};
    Eigen::Index total = 0;
    for (const Patch* p : parts) total += p->points.cols();
    Eigen::Matrix3Xd cloud(3, total + 10);
    cloud.rightCols(10).setConstant(kNaN);  // rays without a return, in no segment
    std::vector<PlaneSegment> segments;
    Eigen::Index at = 0;
    for (std::size_t i = 0; i < std::size(parts); ++i) {
        cloud.middleCols(at, parts[i]->points.cols()) = parts[i]->points;
        PlaneSegment seg;
        seg.plane = parts[i]->plane;
        seg.plane.kind = kinds[i];
        seg.members = all_members(parts[i]->points.cols(), at);
        segments.push_back(std::move(seg));
        at += parts[i]->points.cols();
    }

    const QualityMetrics q = quality_metrics(cloud, segments);
    REQUIRE(q.planes.size() == segments.size());
    REQUIRE(q.has_ceiling);
    CHECK(q.ceiling.stats.points == ceiling.points.cols());
    CHECK(q.ceiling.plane.offset_m == -2.0);
    for (std::size_t i = 0; i < segments.size(); ++i) CHECK(q.planes[i].stats.points == parts[i]->points.cols());

    // Mean thickness of the two walls: 2·1.96·(10 + 20)/2 mm. A wall's thickness has the
    // standard error √2·√(q(1−q)/n)/φ(z)·σ (two nearly independent quantiles), so the mean of
    // the two has ½·√2·√(q(1−q)/n)/φ(z)·√(σa² + σb²).
    const double n_wall = static_cast<double>(wall_a.points.cols());
    const double z = 1.959964, phi = std::exp(-0.5 * z * z) / std::sqrt(2.0 * std::numbers::pi);
    const double se = 0.5 * std::sqrt(2.0 * 0.025 * 0.975 / n_wall) / phi * std::sqrt(5.0) * kSigmaM;
    CHECK(std::abs(q.wall_thickness_m - 2.0 * z * 1.5 * kSigmaM) < 5.0 * se);

    // The ceiling's histogram: ±100 mm in 2 mm bins; everything counted once.
    REQUIRE(q.ceiling_histogram.counts.size() == 100);
    CHECK(q.ceiling_histogram.min_m == -0.1);
    int counted = q.ceiling_histogram.below + q.ceiling_histogram.above;
    for (const int c : q.ceiling_histogram.counts) counted += c;
    CHECK(counted == ceiling.points.cols());
    // Bins 49 and 50 ([−2, 0) and [0, 2) mm) hold P(|X| < 0.2σ) = erf(0.2/√2) of the points.
    const double central = q.ceiling_histogram.counts[49] + q.ceiling_histogram.counts[50];
    const double p2 = std::erf(0.2 / std::sqrt(2.0));
    const double nc = static_cast<double>(ceiling.points.cols());
    CHECK(std::abs(central / nc - p2) < 5.0 * std::sqrt(p2 * (1 - p2) / nc));
    CHECK(q.ceiling_density.density.size() == 201);

    SECTION("no ceiling among the segments: no ceiling metrics, and no walls: thickness 0") {
        const std::vector<PlaneSegment> only_floor{segments[2]};
        const QualityMetrics f = quality_metrics(cloud, only_floor);
        CHECK_FALSE(f.has_ceiling);
        CHECK(f.wall_thickness_m == 0.0);
        CHECK(f.ceiling_histogram.counts.empty());
        CHECK(quality_metrics(cloud, {}).planes.empty());
    }
}
