// Monte Carlo of the calibration pipelines against the truth (calibration.md §6, §7).
//
// Every run draws a random room, a random placement of the rig in it, a random ceiling tilt, a few
// clutter boxes and a random installation, synthesises one 360° sweep per noise level with the
// simulator's rig (sim::synthesize_sweep: per-ray timing, 720 scans at 20°/s, PTU encoder
// quantisation) and runs every pipeline on the same rays from the zero installation. Reported per
// σ and pipeline: per parameter (estimate − truth) bias, RMS, median, P95 and max of |error|,
// RMS/CRB (the Cramér–Rao bound of the run's own scene, all plane parameters free) and NEES
// against the reported covariance; convergence; runtime; the ceiling against its true plane;
// the bias stage's α_front and α_followed. One core, no threads. Figures only: the PASS/MISS
// marks compare them with the targets, the process never fails on them.
//
//   calib_montecarlo [--runs 100] [--seed S] [--sigma 10 --sigma 30] [--pipelines a,b]
//                    [--boxes 2] [--json FILE]
#include "r2d/calib/correction.hpp"
#include "r2d/calib/metrics.hpp"
#include "r2d/calib/params.hpp"
#include "r2d/calib/pipeline.hpp"
#include "r2d/calib/rig_model.hpp"
#include "r2d/common/units.hpp"
#include "r2d/sim/rig.hpp"
#include "r2d/sim/scene.hpp"

#include "r2d/common/cli.hpp"
#include <Eigen/Cholesky>
#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <numbers>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

namespace {

using namespace r2d;
using calib::Param;

using units::kPi;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

/// The parameters drawn and reported (latency is not drawn: δt = 0, constant pan speed).
constexpr std::array<Param, 5> kReported{Param::alpha, Param::gamma, Param::tx, Param::ty, Param::drho};

/// CPU time of this (single-threaded) process: on a shared machine the wall time also counts
/// the wait for a core.
double process_cpu_s() {
    timespec ts{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

std::string param_key(Param p) {
    return std::string(calib::name(p)) + "_" + std::string(calib::display_unit(p));
}

// ---- the random draw ----------------------------------------------------------------------------

struct Draw {
    sim::Room room;
    std::vector<sim::Box> boxes;
    sim::RigTruth truth;
    double ceiling_above_lidar_m = 0.0;
};

double uniform(sim::Noise& rng, double lo, double hi) { return lo + (hi - lo) * rng.uniform01(); }

/// calibration.md §6/§7: room 4–8 × 3–6 m, the ceiling 1.5–2.5 m above the LIDAR, tilt β ∈ [0°, 0.5°]
/// about a horizontal axis at a random azimuth; the rig somewhere in the middle of the room with a
/// random pan zero; α ~ U(−5°, 5°), γ ~ U(−1°, 1°), t_x, t_y ~ U(−30, 30) mm, δρ ~ U(−20, 20) mm;
/// `boxes` clutter boxes on the floor, lower than the LIDAR and away from the pan axis.
Draw draw_run(std::uint64_t seed, int boxes) {
    sim::Noise rng(seed);
    Draw d;
    const double size_x = uniform(rng, 4.0, 8.0);
    const double size_y = uniform(rng, 3.0, 6.0);
    d.room.min_xy_m = {-size_x / 2, -size_y / 2};
    d.room.max_xy_m = {size_x / 2, size_y / 2};
    const double lidar_height_m = uniform(rng, 0.8, 1.5);
    d.ceiling_above_lidar_m = uniform(rng, 1.5, 2.5);
    d.room.height_m = lidar_height_m + d.ceiling_above_lidar_m;
    d.room.ceiling_tilt_deg = uniform(rng, 0.0, 0.5);
    d.room.ceiling_tilt_axis_deg = uniform(rng, 0.0, 360.0);
    // The pan axis within the middle half of the room.
    const Eigen::Vector3d origin(uniform(rng, -size_x / 4, size_x / 4), uniform(rng, -size_y / 4, size_y / 4),
                                 lidar_height_m);
    d.truth.placement.pan_origin_m = origin;
    d.truth.placement.pan_zero_yaw_rad = uniform(rng, -kPi, kPi);

    calib::RigInstallation& rig = d.truth.installation;
    rig.alpha_rad = uniform(rng, -5.0, 5.0) * units::kRadPerDeg;
    rig.gamma_rad = uniform(rng, -1.0, 1.0) * units::kRadPerDeg;
    rig.t_m = {uniform(rng, -0.030, 0.030), uniform(rng, -0.030, 0.030), 0.0};
    rig.range_offset_m = uniform(rng, -0.020, 0.020);

    for (int b = 0, attempts = 0; b < boxes && attempts < 1000; ++attempts) {
        const double wx = uniform(rng, 0.3, 1.0), wy = uniform(rng, 0.3, 1.0);
        const double h = uniform(rng, 0.3, lidar_height_m - 0.2);
        const double cx = uniform(rng, d.room.min_xy_m.x() + wx / 2, d.room.max_xy_m.x() - wx / 2);
        const double cy = uniform(rng, d.room.min_xy_m.y() + wy / 2, d.room.max_xy_m.y() - wy / 2);
        // Keep 0.5 m between the box and the pan axis.
        const double gap_x = std::max(0.0, std::abs(cx - origin.x()) - wx / 2);
        const double gap_y = std::max(0.0, std::abs(cy - origin.y()) - wy / 2);
        if (std::hypot(gap_x, gap_y) < 0.5) continue;
        sim::Box box;
        box.min_m = {cx - wx / 2, cy - wy / 2, 0.0};
        box.max_m = {cx + wx / 2, cy + wy / 2, h};
        d.boxes.push_back(box);
        ++b;
    }
    return d;
}

/// The room's planes in the world as n·p = c with n the unit normal into the room (the same
/// definition sim::Scene uses): floor, ceiling, walls x-min, x-max, y-min, y-max.
struct WorldPlane {
    Eigen::Vector3d normal;
    double offset_m;
};
std::array<WorldPlane, 6> room_planes(const sim::Room& room) {
    const auto& lo = room.min_xy_m;
    const auto& hi = room.max_xy_m;
    const Eigen::Vector3d centre((lo.x() + hi.x()) / 2, (lo.y() + hi.y()) / 2, room.height_m);
    const double axis_rad = room.ceiling_tilt_axis_deg * units::kRadPerDeg;
    const Eigen::Vector3d axis(std::cos(axis_rad), std::sin(axis_rad), 0.0);
    const Eigen::Vector3d down = Eigen::AngleAxisd(room.ceiling_tilt_deg * units::kRadPerDeg, axis) * -Eigen::Vector3d::UnitZ();
    return {WorldPlane{Eigen::Vector3d::UnitZ(), 0.0}, WorldPlane{down, down.dot(centre)},
            WorldPlane{Eigen::Vector3d::UnitX(), lo.x()}, WorldPlane{-Eigen::Vector3d::UnitX(), -hi.x()},
            WorldPlane{Eigen::Vector3d::UnitY(), lo.y()}, WorldPlane{-Eigen::Vector3d::UnitY(), -hi.y()}};
}
int plane_id(const sim::Hit& hit) {
    switch (hit.kind) {
        case sim::SurfaceKind::floor: return 0;
        case sim::SurfaceKind::ceiling: return 1;
        case sim::SurfaceKind::wall: return 2 + hit.index;
        case sim::SurfaceKind::box: return -1;
    }
    return -1;
}

/// The true ceiling in the pan frame: p_world = R·p_pan + o, so n_pan = Rᵀn, c_pan = c − n·o.
/// Its normal points down, toward the rig (fit_plane's orientation).
calib::FittedPlane true_ceiling_in_pan(const Draw& d) {
    const WorldPlane w = room_planes(d.room)[1];
    const Eigen::Isometry3d world_from_pan = d.truth.placement.world_from_pan();
    calib::FittedPlane p;
    p.normal = world_from_pan.linear().transpose() * w.normal;
    p.offset_m = w.offset_m - w.normal.dot(world_from_pan.translation());
    p.kind = calib::PlaneKind::ceiling;
    return p;
}

sim::SweepSpec sweep_spec(const Draw& d, double sigma_mm, std::uint64_t seed) {
    sim::SweepSpec spec;  // 20°/s, 25 ms scans, 360° of travel: 720 scans
    spec.rig = d.truth;
    spec.range.sigma_mm = sigma_mm;
    spec.pan_quantum_rad = units::arcsec_to_rad(calib::kPtuPanArcsecPerPosition);
    spec.seed = seed;
    return spec;
}

// ---- ground truth per ray and the Cramér–Rao bound ------------------------------------------------

/// What the true rays hit (the same for every σ: the noise does not move the hits), and the
/// Fisher information of the readings about (α, γ, t_x, t_y, δρ) with every room plane free,
/// for unit range noise (1 m); the bound for σ is σ²·(Schur complement)⁻¹.
struct RayTruth {
    std::vector<std::int8_t> plane;  ///< per ray: 0 floor, 1 ceiling, 2..5 walls, −1 box or nothing
    Eigen::Matrix<double, 5, 5> crb_cov_unit = Eigen::Matrix<double, 5, 5>::Constant(kNaN);
};

RayTruth analyse_rays(const Draw& d, const sim::Scene& scene, const sim::SweepSpec& spec, const calib::Sweep& sweep) {
    const Eigen::Index rays = sweep.ray_count();
    RayTruth out;
    out.plane.assign(static_cast<std::size_t>(rays), -1);
    const std::array<WorldPlane, 6> planes = room_planes(d.room);
    const Eigen::Isometry3d world_from_pan = d.truth.placement.world_from_pan();
    const calib::RigInstallation& truth = d.truth.installation;

    // The information is accumulated on every 7th ray (scaled by 7): the bound is smooth in the
    // sampling, the full set would only cost time.
    constexpr int kStride = 7;
    constexpr int kCal = 5;
    constexpr int kUnknowns = kCal + 3 * 6;
    Eigen::Matrix<double, kUnknowns, kUnknowns> info = Eigen::Matrix<double, kUnknowns, kUnknowns>::Zero();
    std::array<int, 6> plane_rays{};
    std::array<Eigen::Vector3d, 6> basis_u, basis_v;
    for (int j = 0; j < 6; ++j) {
        const Eigen::Vector3d& n = planes[static_cast<std::size_t>(j)].normal;
        const Eigen::Vector3d helper = std::abs(n.z()) < 0.9 ? Eigen::Vector3d::UnitZ() : Eigen::Vector3d::UnitX();
        basis_u[static_cast<std::size_t>(j)] = n.cross(helper).normalized();
        basis_v[static_cast<std::size_t>(j)] = n.cross(basis_u[static_cast<std::size_t>(j)]);
    }
    const auto world_ray = [&](double theta, double pan, const calib::RigInstallation& rig) {
        const calib::Ray r = calib::ray_in_pan(theta, pan, spec.tilt_rad, rig);
        return std::pair<Eigen::Vector3d, Eigen::Vector3d>{world_from_pan * r.origin_m,
                                                           world_from_pan.linear() * r.direction};
    };
    const auto distance_to = [](const std::pair<Eigen::Vector3d, Eigen::Vector3d>& ray, const WorldPlane& pl) {
        return (pl.offset_m - pl.normal.dot(ray.first)) / pl.normal.dot(ray.second);
    };

    const Eigen::Index steps = sweep.steps_per_scan();
    for (Eigen::Index k = 0; k < rays; ++k) {
        if (!sweep.valid(k)) continue;
        const auto step = static_cast<std::int32_t>(sweep.geometry.first_step() + k % steps);
        const double theta = sweep.theta_rad(step);
        // The true pan at the ray's true firing time (δt = 0: the recorded time is the true one).
        const double pan = spec.pan_start_rad + spec.pan_speed_rad_per_s * (sweep.time_s[k] - spec.start_time_s);
        const auto ray = world_ray(theta, pan, truth);
        const std::optional<sim::Hit> hit = scene.cast(ray.first, ray.second);
        if (!hit) continue;
        const int id = plane_id(*hit);
        out.plane[static_cast<std::size_t>(k)] = static_cast<std::int8_t>(id);
        if (id < 0 || k % kStride != 0) continue;

        const WorldPlane& pl = planes[static_cast<std::size_t>(id)];
        Eigen::Matrix<double, kUnknowns, 1> g = Eigen::Matrix<double, kUnknowns, 1>::Zero();
        // ∂reading/∂(α, γ, t_x, t_y): central differences of the chain against the fixed plane.
        for (int c = 0; c < 4; ++c) {
            constexpr double h = 1e-6;  // rad or m
            calib::RigInstallation plus = truth, minus = truth;
            const Param p = kReported[static_cast<std::size_t>(c)];
            calib::set(plus, p, calib::get(truth, p) + h);
            calib::set(minus, p, calib::get(truth, p) - h);
            g[c] = (distance_to(world_ray(theta, pan, plus), pl) - distance_to(world_ray(theta, pan, minus), pl)) /
                   (2 * h);
        }
        g[4] = -1.0;  // reading = distance − δρ
        // Plane n·p = c perturbed to (n + a·u + b·v)·p = c + dc: ∂r/∂dc = 1/(n·d), ∂r/∂a = −(u·p)/(n·d).
        const double nd = pl.normal.dot(ray.second);
        const Eigen::Vector3d point = ray.first + hit->range_m * ray.second;
        const int col = kCal + 3 * id;
        g[col] = -basis_u[static_cast<std::size_t>(id)].dot(point) / nd;
        g[col + 1] = -basis_v[static_cast<std::size_t>(id)].dot(point) / nd;
        g[col + 2] = 1.0 / nd;
        info.noalias() += kStride * g * g.transpose();
        ++plane_rays[static_cast<std::size_t>(id)];
    }
    // Planes that no ray hits carry no unknowns.
    std::vector<int> keep{0, 1, 2, 3, 4};
    for (int j = 0; j < 6; ++j)
        if (plane_rays[static_cast<std::size_t>(j)] >= 10)
            for (int c = 0; c < 3; ++c) keep.push_back(kCal + 3 * j + c);
    const auto n = static_cast<Eigen::Index>(keep.size());
    Eigen::MatrixXd f(n, n);
    for (Eigen::Index a = 0; a < n; ++a)
        for (Eigen::Index b = 0; b < n; ++b)
            f(a, b) = info(keep[static_cast<std::size_t>(a)], keep[static_cast<std::size_t>(b)]);
    // The bound of the first five unknowns is the top-left block of F⁻¹ (the Schur complement).
    const Eigen::FullPivLU<Eigen::MatrixXd> lu(f);
    if (lu.rank() == n) out.crb_cov_unit = lu.inverse().topLeftCorner<5, 5>();
    return out;
}

// ---- statistics -----------------------------------------------------------------------------------

/// Linear-interpolation percentile (the "type 7" definition) of sorted values, q in [0, 1].
double percentile_sorted(const std::vector<double>& sorted, double q) {
    if (sorted.empty()) return kNaN;
    const double pos = q * static_cast<double>(sorted.size() - 1);
    const auto lo = static_cast<std::size_t>(std::floor(pos));
    const std::size_t hi = std::min(lo + 1, sorted.size() - 1);
    return sorted[lo] + (pos - static_cast<double>(lo)) * (sorted[hi] - sorted[lo]);
}
double mean_of(const std::vector<double>& v) {
    if (v.empty()) return kNaN;
    double s = 0;
    for (double x : v) s += x;
    return s / static_cast<double>(v.size());
}
double median_of(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return percentile_sorted(v, 0.5);
}

/// Signed errors to bias (mean signed) and RMS, median, P95, max of |error|.
struct ErrorStats {
    int n = 0;
    double bias = kNaN, rms = kNaN, median = kNaN, p95 = kNaN, max = kNaN;
};
ErrorStats error_stats(const std::vector<double>& errors) {
    ErrorStats s;
    s.n = static_cast<int>(errors.size());
    if (errors.empty()) return s;
    std::vector<double> abs_e;
    double sum = 0, sum_sq = 0;
    for (double e : errors) {
        sum += e;
        sum_sq += e * e;
        abs_e.push_back(std::abs(e));
    }
    std::sort(abs_e.begin(), abs_e.end());
    s.bias = sum / s.n;
    s.rms = std::sqrt(sum_sq / s.n);
    s.median = percentile_sorted(abs_e, 0.5);
    s.p95 = percentile_sorted(abs_e, 0.95);
    s.max = abs_e.back();
    return s;
}

// ---- per-run records ----------------------------------------------------------------------------

struct CeilingRecord {
    double mean_abs_mm = kNaN, rms_mm = kNaN, within_pct = kNaN, systematic_mm = kNaN, mean_mm = kNaN;
    int points = 0;
};

CeilingRecord ceiling_record(const calib::Sweep& sweep, const calib::RigInstallation& installation,
                             const std::vector<Eigen::Index>& members, const calib::FittedPlane& plane) {
    const calib::Corrector corrector(sweep.geometry, installation);
    const Eigen::Matrix3Xd points = corrector.correct_sweep(sweep);
    const calib::DeviationStats st = calib::deviation_stats(points, members, plane);
    CeilingRecord c;
    c.points = st.points;
    c.mean_abs_mm = st.mean_abs_m * 1e3;
    c.rms_mm = st.rms_m * 1e3;
    c.within_pct = st.within_fraction * 100.0;
    c.systematic_mm = st.systematic_rms_m * 1e3;
    c.mean_mm = st.mean_m * 1e3;
    return c;
}

/// One pipeline on one run.
struct RunRecord {
    bool ok = false;
    std::string failure;
    std::array<double, 5> error_si{};        ///< estimate − truth, SI, kReported order
    std::array<bool, 5> estimated{};
    std::optional<double> nees;              ///< e·C⁻¹·e over the covariance's parameters
    int nees_dof = 0;
    std::array<double, 5> z{kNaN, kNaN, kNaN, kNaN, kNaN};  ///< error / reported σ
    double seconds = 0.0;
    double cpu_seconds = 0.0;
    int iterations = 0;
    CeilingRecord ceiling;
    // The paper pipeline's bias stage.
    std::optional<double> alpha_front_err_rad, alpha_followed_err_rad, front_minus_followed_rad;
    // Its range offset (BiasOptions::fit_range_offset): δρ_front − truth, over its σ, and
    // δρ_front − δρ_followed.
    std::optional<double> drho_front_err_m, drho_front_z, drho_front_minus_followed_m;
};

/// What a draw contributes regardless of the pipeline, per σ.
struct DrawRecord {
    CeilingRecord floor;                       ///< the truth installation's cloud: the noise-only floor
    std::array<double, 5> crb_sigma_si{kNaN, kNaN, kNaN, kNaN, kNaN};
    // The bias stage as published (no ceiling-tilt fit), for the front/followed diagnostic.
    std::optional<double> published_front_err_rad, published_diff_rad;
    // The bias stage with the ceiling-tilt fit and the true δρ given (what is left without δρ's
    // −2·δρ·sin θ·sin α in the pair residual).
    std::optional<double> known_drho_front_err_rad;
    double predicted_diff_rad = kNaN;          ///< −(4/π)·β·sin φ₀ (calibration.md §4.4)
};

/// −(4/π)·β·sin φ₀ (calibration.md §4.4, for a sweep starting at pan 0) with the convention of
/// bias.hpp: the ceiling's upward normal leans by β toward azimuth φ₀ of the pan frame.
double predicted_front_minus_followed(const calib::FittedPlane& ceiling_pan) {
    const Eigen::Vector3d up = -ceiling_pan.normal;  // the normal points down to the rig
    const double beta = std::acos(std::clamp(up.z(), -1.0, 1.0));
    const double phi0 = std::atan2(up.y(), up.x());
    return -(4.0 / kPi) * beta * std::sin(phi0);
}

RunRecord run_one(const std::string& pipeline_name, const calib::Sweep& sweep, const calib::RigInstallation& truth,
                  const std::vector<Eigen::Index>& ceiling_members, const calib::FittedPlane& ceiling_plane) {
    RunRecord rec;
    calib::PipelineOptions options;
    options.compute_metrics = false;  // the ceiling is measured here against the truth
    const calib::RigInstallation zero{};
    calib::CalibrationResult result;
    std::optional<calib::BiasResult> bias;
    const auto t0 = std::chrono::steady_clock::now();
    const double c0 = process_cpu_s();
    if (pipeline_name == "alismail_only") {
        // The paper's "Alismail only" row as the paper's pipeline runs the stage: γ, t_x, t_y from
        // the zero installation, α left at 0.
        result = calib::alismail_calibrate(sweep, zero, options.alismail);
    } else if (pipeline_name == "alismail_4dof") {
        // Alismail & Browning with the rotation about y (α) free as well (calidar's 4-DOF default).
        calib::AlismailOptions four = options.alismail;
        four.params = {Param::alpha, Param::gamma, Param::tx, Param::ty};
        result = calib::alismail_calibrate(sweep, zero, four);
    } else {
        const auto p = calib::pipeline_from_name(pipeline_name);
        calib::PipelineOutcome out = calib::run_pipeline(*p, sweep, zero, options);
        result = std::move(out.result);
        bias = std::move(out.bias);
    }
    rec.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    rec.cpu_seconds = process_cpu_s() - c0;
    rec.ok = result.ok;
    rec.failure = result.failure;
    rec.iterations = result.iterations;
    for (std::size_t i = 0; i < kReported.size(); ++i) {
        const Param p = kReported[i];
        rec.error_si[i] = calib::get(result.installation, p) - calib::get(truth, p);
        for (const calib::ParamEstimate& e : result.params)
            if (e.param == p) {
                rec.estimated[i] = e.estimated && e.observable;
                if (rec.estimated[i] && e.sigma > 0) rec.z[i] = rec.error_si[i] / e.sigma;
            }
    }
    // NEES over the covariance's parameters that the result claims (estimated and observable):
    // a parameter reported unobservable has no meaningful row.
    const auto m = static_cast<Eigen::Index>(result.covariance_params.size());
    if (rec.ok && m > 0 && result.covariance.rows() == m && result.covariance.cols() == m) {
        std::vector<Eigen::Index> claimed;
        for (Eigen::Index i = 0; i < m; ++i) {
            const Param p = result.covariance_params[static_cast<std::size_t>(i)];
            for (const calib::ParamEstimate& e : result.params)
                if (e.param == p && e.estimated && e.observable) claimed.push_back(i);
        }
        const auto n = static_cast<Eigen::Index>(claimed.size());
        Eigen::VectorXd e(n);
        Eigen::MatrixXd c(n, n);
        for (Eigen::Index a = 0; a < n; ++a) {
            const Param p = result.covariance_params[static_cast<std::size_t>(claimed[static_cast<std::size_t>(a)])];
            e[a] = calib::get(result.installation, p) - calib::get(truth, p);
            for (Eigen::Index b = 0; b < n; ++b)
                c(a, b) = result.covariance(claimed[static_cast<std::size_t>(a)], claimed[static_cast<std::size_t>(b)]);
        }
        const Eigen::LDLT<Eigen::MatrixXd> ldlt(c);
        if (n > 0 && ldlt.info() == Eigen::Success && ldlt.isPositive() && (ldlt.vectorD().array() > 0).all()) {
            rec.nees = e.dot(ldlt.solve(e));
            rec.nees_dof = static_cast<int>(n);
        }
    }
    if (bias) {
        if (bias->front.ok) rec.alpha_front_err_rad = bias->front.alpha_rad - truth.alpha_rad;
        if (bias->followed.ok) rec.alpha_followed_err_rad = bias->followed.alpha_rad - truth.alpha_rad;
        if (bias->front.ok && bias->followed.ok) rec.front_minus_followed_rad = bias->alpha_front_minus_followed_rad;
        if (bias->front.ok && bias->front.range_offset_fitted) {
            rec.drho_front_err_m = bias->front.range_offset_m - truth.range_offset_m;
            if (bias->front.range_offset_sigma_m > 0)
                rec.drho_front_z = *rec.drho_front_err_m / bias->front.range_offset_sigma_m;
            if (bias->followed.ok) rec.drho_front_minus_followed_m = bias->range_offset_front_minus_followed_m;
        }
    }
    rec.ceiling = ceiling_record(sweep, result.installation, ceiling_members, ceiling_plane);
    return rec;
}

// ---- report ---------------------------------------------------------------------------------------

std::string sigma_key(double sigma_mm) {
    std::ostringstream o;
    o << sigma_mm;  // "10", "30", "12.5"
    return o.str();
}

struct Summary {
    // Per param over converged runs, display units.
    std::array<ErrorStats, 5> err;
    std::array<double, 5> crb{kNaN, kNaN, kNaN, kNaN, kNaN};   ///< sqrt(mean CRB variance) of those runs
    std::array<int, 5> estimated_runs{};
    std::array<double, 5> z_rms{kNaN, kNaN, kNaN, kNaN, kNaN};
    int runs = 0, converged = 0, nees_runs = 0;
    double nees_mean = kNaN, nees_dof_mean = kNaN;
    double runtime_median_s = kNaN;
    double cpu_median_s = kNaN;
    double iterations_median = kNaN;
    double ceil_mean_abs_mm = kNaN, ceil_rms_mm = kNaN, ceil_within_pct = kNaN, ceil_syst_mm = kNaN;
    double ceil_ratio_mean = kNaN, ceil_ratio_max = kNaN;  ///< mean |dev| / the run's floor
    ErrorStats front, followed, front_minus_followed;     ///< deg
    ErrorStats drho_front, drho_front_minus_followed;     ///< mm
    double drho_front_z_rms = kNaN;                       ///< RMS of (δρ_front − truth)/σ
    std::vector<std::string> failures;
};

Summary summarise(const std::vector<RunRecord>& runs, const std::vector<DrawRecord>& draws) {
    Summary s;
    s.runs = static_cast<int>(runs.size());
    std::array<std::vector<double>, 5> errs;
    std::array<double, 5> crb_var_sum{};
    std::array<std::vector<double>, 5> zs;
    std::vector<double> nees, dof, secs, cpu_secs, iters, c_abs, c_rms, c_within, c_syst, ratio, front, followed, diff;
    std::vector<double> drho_front, drho_z2, drho_diff;
    for (std::size_t r = 0; r < runs.size(); ++r) {
        const RunRecord& rec = runs[r];
        secs.push_back(rec.seconds);
        cpu_secs.push_back(rec.cpu_seconds);
        // The bias stage's halves count whenever they produced an estimate (the later stage may fail).
        if (rec.alpha_front_err_rad) front.push_back(*rec.alpha_front_err_rad * units::kDegPerRad);
        if (rec.alpha_followed_err_rad) followed.push_back(*rec.alpha_followed_err_rad * units::kDegPerRad);
        if (rec.front_minus_followed_rad) diff.push_back(*rec.front_minus_followed_rad * units::kDegPerRad);
        if (rec.drho_front_err_m) drho_front.push_back(*rec.drho_front_err_m * 1e3);
        if (rec.drho_front_z) drho_z2.push_back(*rec.drho_front_z * *rec.drho_front_z);
        if (rec.drho_front_minus_followed_m) drho_diff.push_back(*rec.drho_front_minus_followed_m * 1e3);
        if (!rec.ok) {
            s.failures.push_back("run " + std::to_string(r) + ": " + rec.failure);
            continue;
        }
        ++s.converged;
        iters.push_back(rec.iterations);
        for (std::size_t i = 0; i < 5; ++i) {
            errs[i].push_back(rec.error_si[i] * calib::display_scale(kReported[i]));
            const double c = draws[r].crb_sigma_si[i] * calib::display_scale(kReported[i]);
            crb_var_sum[i] += c * c;
            if (rec.estimated[i]) ++s.estimated_runs[i];
            if (std::isfinite(rec.z[i])) zs[i].push_back(rec.z[i] * rec.z[i]);
        }
        if (rec.nees) {
            nees.push_back(*rec.nees);
            dof.push_back(rec.nees_dof);
        }
        c_abs.push_back(rec.ceiling.mean_abs_mm);
        c_rms.push_back(rec.ceiling.rms_mm);
        c_within.push_back(rec.ceiling.within_pct);
        c_syst.push_back(rec.ceiling.systematic_mm);
        ratio.push_back(rec.ceiling.mean_abs_mm / draws[r].floor.mean_abs_mm);
    }
    for (std::size_t i = 0; i < 5; ++i) {
        s.err[i] = error_stats(errs[i]);
        if (s.converged > 0) s.crb[i] = std::sqrt(crb_var_sum[i] / s.converged);
        if (!zs[i].empty()) s.z_rms[i] = std::sqrt(mean_of(zs[i]));
    }
    s.nees_runs = static_cast<int>(nees.size());
    s.nees_mean = mean_of(nees);
    s.nees_dof_mean = mean_of(dof);
    s.runtime_median_s = secs.empty() ? kNaN : median_of(secs);
    s.cpu_median_s = cpu_secs.empty() ? kNaN : median_of(cpu_secs);
    s.iterations_median = iters.empty() ? kNaN : median_of(iters);
    s.ceil_mean_abs_mm = mean_of(c_abs);
    s.ceil_rms_mm = mean_of(c_rms);
    s.ceil_within_pct = mean_of(c_within);
    s.ceil_syst_mm = mean_of(c_syst);
    s.ceil_ratio_mean = mean_of(ratio);
    s.ceil_ratio_max = ratio.empty() ? kNaN : *std::max_element(ratio.begin(), ratio.end());
    s.front = error_stats(front);
    s.followed = error_stats(followed);
    s.front_minus_followed = error_stats(diff);
    s.drho_front = error_stats(drho_front);
    s.drho_front_minus_followed = error_stats(drho_diff);
    if (!drho_z2.empty()) s.drho_front_z_rms = std::sqrt(mean_of(drho_z2));
    return s;
}

nlohmann::json stats_json(const ErrorStats& e) {
    const auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
    return {{"bias", num(e.bias)}, {"rms", num(e.rms)}, {"median", num(e.median)},
            {"p95", num(e.p95)},   {"max", num(e.max)},   {"n", e.n}};
}
nlohmann::json num_json(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

std::string fmt(double v, int precision = 4) {
    if (!std::isfinite(v)) return "—";
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f", precision, v);
    return buf;
}
std::string fmtg(double v) {
    if (!std::isfinite(v)) return "—";
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.3g", v);
    return buf;
}
std::string pad(const std::string& s, std::size_t w) {
    // Width in code points (the table uses a few non-ASCII symbols).
    std::size_t cps = 0;
    for (unsigned char c : s)
        if ((c & 0xC0) != 0x80) ++cps;
    return cps >= w ? s + " " : s + std::string(w - cps, ' ');
}

}  // namespace

int main(int argc, char** argv) {
    r2d::cli::App app{"Monte Carlo of the calibration pipelines against the truth (calibration.md §7)"};
    int runs = 100;
    std::uint64_t seed = 20181105;  // fixed default: the same draws every time
    std::vector<double> sigmas{10.0, 30.0};
    std::string pipelines_text = "uncalibrated,alismail_only,paper,joint";
    int boxes = 2;
    std::string json_path;
    app.add_option("--runs", runs, "random installations")->check(r2d::cli::positive());
    int first_run = 0;
    app.add_option("--first", first_run, "index of the first run (to repeat one run of a longer draw)")
        ->check(r2d::cli::non_negative());
    app.add_option("--seed", seed, "seed of the draw (run i uses seed·1000003 + i)");
    app.add_option("--sigma", sigmas, "range noise σ in mm (repeatable; default 10 and 30)");
    app.add_option("--pipelines", pipelines_text,
                   "comma-separated: uncalibrated, paper, joint, alismail_only (γ, t_x, t_y with α at 0), "
                   "alismail_4dof (α, γ, t_x, t_y)");
    app.add_option("--boxes", boxes, "clutter boxes per room")->check(r2d::cli::non_negative());
    app.add_option("--json", json_path, "write the summary as JSON");
    if (const auto exit_code = app.parse(argc, argv)) return *exit_code;

    std::vector<std::string> pipelines;
    {
        std::stringstream ss(pipelines_text);
        std::string item;
        while (std::getline(ss, item, ','))
            if (!item.empty()) {
                if (item != "alismail_only" && item != "alismail_4dof" && !calib::pipeline_from_name(item)) {
                    std::cerr << "unknown pipeline '" << item << "'\n";
                    return 2;
                }
                pipelines.push_back(item);
            }
    }

    // records[σ][pipeline][run], draws[σ][run]
    std::map<std::string, std::map<std::string, std::vector<RunRecord>>> records;
    std::map<std::string, std::vector<DrawRecord>> draw_records;
    std::vector<Draw> draws;
    const auto wall0 = std::chrono::steady_clock::now();

    for (int r = first_run; r < first_run + runs; ++r) {
        const std::uint64_t run_seed = seed * 1000003ull + static_cast<std::uint64_t>(r);
        const Draw d = draw_run(run_seed, boxes);
        draws.push_back(d);
        const sim::Scene scene(d.room, d.boxes);
        const calib::FittedPlane ceiling = true_ceiling_in_pan(d);
        std::optional<RayTruth> truth_rays;
        for (const double sigma : sigmas) {
            const std::string key = sigma_key(sigma);
            const sim::SweepSpec spec = sweep_spec(d, sigma, run_seed ^ 0x5eedull);
            const calib::Sweep sweep = sim::synthesize_sweep(scene, spec);
            if (!truth_rays) truth_rays = analyse_rays(d, scene, spec, sweep);
            std::vector<Eigen::Index> members;
            for (Eigen::Index k = 0; k < sweep.ray_count(); ++k)
                if (truth_rays->plane[static_cast<std::size_t>(k)] == 1 && sweep.valid(k)) members.push_back(k);

            DrawRecord dr;
            dr.floor = ceiling_record(sweep, d.truth.installation, members, ceiling);
            for (std::size_t i = 0; i < 5; ++i)
                dr.crb_sigma_si[i] = sigma * 1e-3 * std::sqrt(truth_rays->crb_cov_unit(static_cast<Eigen::Index>(i),
                                                                                      static_cast<Eigen::Index>(i)));
            calib::BiasOptions published;
            published.fit_ceiling_tilt = false;
            published.fit_range_offset = false;
            const calib::BiasResult pub = calib::find_bias_angle(sweep, published);
            if (pub.front.ok) dr.published_front_err_rad = pub.front.alpha_rad - d.truth.installation.alpha_rad;
            if (pub.front.ok && pub.followed.ok) dr.published_diff_rad = pub.alpha_front_minus_followed_rad;
            dr.predicted_diff_rad = predicted_front_minus_followed(ceiling);
            calib::BiasOptions known_drho;
            known_drho.fit_range_offset = false;
            known_drho.range_offset_m = d.truth.installation.range_offset_m;
            const calib::BiasResult kd = calib::find_bias_angle(sweep, known_drho);
            if (kd.front.ok) dr.known_drho_front_err_rad = kd.front.alpha_rad - d.truth.installation.alpha_rad;
            draw_records[key].push_back(dr);

            for (const std::string& p : pipelines) {
                RunRecord rec = run_one(p, sweep, d.truth.installation, members, ceiling);
                records[key][p].push_back(std::move(rec));
            }
            const RunRecord* j = records[key].count("joint") ? &records[key]["joint"].back() : nullptr;
            std::fprintf(stderr, "run %d/%d σ=%s mm: room %.1f×%.1f h=%.2f β=%.2f° α=%+.3f°%s%s (%.0f s)\n", r + 1,
                         runs, key.c_str(), d.room.max_xy_m.x() * 2, d.room.max_xy_m.y() * 2,
                         d.ceiling_above_lidar_m, d.room.ceiling_tilt_deg, d.truth.installation.alpha_rad * units::kDegPerRad,
                         j ? (j->ok ? "  joint ok, α err " : "  joint FAILED: ") : "",
                         j ? (j->ok ? fmtg(j->error_si[0] * units::kDegPerRad).append("°").c_str() : j->failure.c_str()) : "",
                         std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count());
        }
    }

    // ---- tables ----
    std::map<std::string, std::map<std::string, Summary>> summary;
    for (const double sigma : sigmas) {
        const std::string key = sigma_key(sigma);
        for (const std::string& p : pipelines) summary[key][p] = summarise(records[key][p], draw_records[key]);
    }

    std::string sigma_list;
    for (const double sigma : sigmas) sigma_list += (sigma_list.empty() ? "" : ", ") + sigma_key(sigma);
    std::printf("\ncalib_montecarlo: %d runs, seed %llu, σ %s mm, %d clutter boxes; rooms 4–8 × 3–6 m, ceiling "
                "1.5–2.5 m above the LIDAR, tilt β ≤ 0.5°; α ~ U(±5°), γ ~ U(±1°), t ~ U(±30 mm), δρ ~ U(±20 mm);\n"
                "720 scans at 20°/s, per-ray timing, pan quantised to 23.142857″; every pipeline from the zero "
                "installation. Error statistics over converged runs; CRB of each run's own scene (all planes free, "
                "box rays left out), RMS over runs.\n",
                runs, static_cast<unsigned long long>(seed), sigma_list.c_str(), boxes);
    for (const double sigma : sigmas) {
        const std::string key = sigma_key(sigma);
        std::printf("\n=== σ = %s mm ===\n", key.c_str());
        std::printf("%s%s%s%s%s%s%s%s%s%s\n", pad("pipeline", 15).c_str(), pad("param", 11).c_str(),
                    pad("bias", 11).c_str(), pad("RMS", 11).c_str(), pad("median", 11).c_str(), pad("P95", 11).c_str(),
                    pad("max", 11).c_str(), pad("CRB", 11).c_str(), pad("RMS/CRB", 9).c_str(), "RMS(e/σ̂)");
        for (const std::string& p : pipelines) {
            const Summary& s = summary[key][p];
            for (std::size_t i = 0; i < 5; ++i) {
                const ErrorStats& e = s.err[i];
                const bool held = s.converged > 0 && s.estimated_runs[i] == 0;
                std::printf("%s%s%s%s%s%s%s%s%s%s%s\n", pad(i == 0 ? p : "", 15).c_str(),
                            pad(param_key(kReported[i]), 11).c_str(), pad(fmt(e.bias), 11).c_str(),
                            pad(fmt(e.rms), 11).c_str(), pad(fmt(e.median), 11).c_str(), pad(fmt(e.p95), 11).c_str(),
                            pad(fmt(e.max), 11).c_str(), pad(fmt(s.crb[i], 5), 11).c_str(),
                            pad(held ? "held" : fmtg(e.rms / s.crb[i]), 9).c_str(), fmtg(s.z_rms[i]).c_str(),
                            held ? "  (not estimated)" : "");
            }
        }
        std::printf("\n%s%s%s%s%s%s%s%s%s%s\n", pad("pipeline", 15).c_str(), pad("converged", 11).c_str(),
                    pad("wall/CPU s", 12).c_str(), pad("iter", 6).c_str(), pad("NEES/dof", 15).c_str(), pad("ceil |dev|", 12).c_str(),
                    pad("ceil RMS", 10).c_str(), pad("±15 mm %", 10).c_str(), pad("syst RMS", 10).c_str(),
                    "|dev|/floor mean, max");
        std::vector<double> f_abs, f_rms, f_within, f_syst;
        for (const DrawRecord& dr : draw_records[key]) {
            f_abs.push_back(dr.floor.mean_abs_mm);
            f_rms.push_back(dr.floor.rms_mm);
            f_within.push_back(dr.floor.within_pct);
            f_syst.push_back(dr.floor.systematic_mm);
        }
        std::printf("%s%s%s%s%s%s%s%s\n", pad("truth (floor)", 15).c_str(), pad("", 11).c_str(), pad("", 18).c_str(),
                    pad("", 15).c_str(), pad(fmt(mean_of(f_abs), 2), 12).c_str(), pad(fmt(mean_of(f_rms), 2), 10).c_str(),
                    pad(fmt(mean_of(f_within), 1), 10).c_str(), fmt(mean_of(f_syst), 2).c_str());
        for (const std::string& p : pipelines) {
            const Summary& s = summary[key][p];
            const std::string nees = s.nees_runs ? fmt(s.nees_mean, 2) + "/" + fmt(s.nees_dof_mean, 0) + " (" +
                                                       std::to_string(s.nees_runs) + ")"
                                                 : "—";
            std::printf("%s%s%s%s%s%s%s%s%s%s\n", pad(p, 15).c_str(),
                        pad(std::to_string(s.converged) + "/" + std::to_string(s.runs), 11).c_str(),
                        pad(fmt(s.runtime_median_s, 2) + "/" + fmt(s.cpu_median_s, 2), 12).c_str(),
                        pad(fmt(s.iterations_median, 0), 6).c_str(),
                        pad(nees, 15).c_str(),
                        pad(fmt(s.ceil_mean_abs_mm, 2), 12).c_str(), pad(fmt(s.ceil_rms_mm, 2), 10).c_str(),
                        pad(fmt(s.ceil_within_pct, 1), 10).c_str(), pad(fmt(s.ceil_syst_mm, 2), 10).c_str(),
                        (fmt(s.ceil_ratio_mean, 3) + ", " + fmt(s.ceil_ratio_max, 3)).c_str());
        }
        for (const std::string& p : pipelines)
            for (const std::string& f : summary[key][p].failures) std::printf("  %s failure, %s\n", p.c_str(), f.c_str());

        if (summary[key].count("paper")) {
            const Summary& s = summary[key]["paper"];
            std::vector<double> pub_front, pub_diff, pub_resid, kd_front;
            for (const DrawRecord& dr : draw_records[key]) {
                if (dr.known_drho_front_err_rad) kd_front.push_back(*dr.known_drho_front_err_rad * units::kDegPerRad);
                if (dr.published_front_err_rad) pub_front.push_back(*dr.published_front_err_rad * units::kDegPerRad);
                if (dr.published_diff_rad) {
                    pub_diff.push_back(*dr.published_diff_rad * units::kDegPerRad);
                    pub_resid.push_back((*dr.published_diff_rad - dr.predicted_diff_rad) * units::kDegPerRad);
                }
            }
            const ErrorStats pf = error_stats(pub_front), pd = error_stats(pub_diff), pr = error_stats(pub_resid),
                             kd = error_stats(kd_front);
            std::printf("\nbias stage (paper pipeline), α error in deg:\n");
            std::printf("  with the ceiling-tilt fit: α_front RMS %s max %s (n=%d); α_followed RMS %s max %s; "
                        "α_front−α_followed bias %s RMS %s\n",
                        fmt(s.front.rms).c_str(), fmt(s.front.max).c_str(), s.front.n, fmt(s.followed.rms).c_str(),
                        fmt(s.followed.max).c_str(), fmt(s.front_minus_followed.bias).c_str(),
                        fmt(s.front_minus_followed.rms).c_str());
            if (s.drho_front.n > 0)
                std::printf("  its δρ_front (mm): bias %s RMS %s P95 %s max %s (n=%d), RMS(e/σ̂) %s; "
                            "δρ_front−δρ_followed RMS %s mm\n",
                            fmt(s.drho_front.bias).c_str(), fmt(s.drho_front.rms).c_str(), fmt(s.drho_front.p95).c_str(),
                            fmt(s.drho_front.max).c_str(), s.drho_front.n, fmtg(s.drho_front_z_rms).c_str(),
                            fmt(s.drho_front_minus_followed.rms).c_str());
            std::printf("  with the tilt fit and the true δρ given (fit_range_offset off): α_front RMS %s max %s (n=%d)\n",
                        fmt(kd.rms).c_str(), fmt(kd.max).c_str(), kd.n);
            std::printf("  as published (no tilt fit, δρ unknown):  α_front RMS %s max %s (n=%d); α_front−α_followed RMS %s, "
                        "its difference from −(4/π)·β·sin φ₀: RMS %s\n",
                        fmt(pf.rms).c_str(), fmt(pf.max).c_str(), pf.n, fmt(pd.rms).c_str(), fmt(pr.rms).c_str());
        }
    }

    // ---- the paper's figures and the targets ----
    const auto find = [&](const std::string& key, const std::string& p) -> const Summary* {
        if (!summary.count(key) || !summary[key].count(p)) return nullptr;
        return &summary[key][p];
    };
    const std::string s10 = sigma_key(10.0), s30 = sigma_key(30.0);
    std::printf("\n=== the paper (Zeng et al. 2018, §4.2) beside ours (σ = 10 mm) ===\n");
    std::printf("%s%s%s\n", pad("figure", 52).c_str(), pad("paper", 20).c_str(), "ours");
    for (const char* p : {"paper", "joint"}) {
        const Summary* s = find(s10, p);
        if (!s) continue;
        // |α error| over the converged runs: min..max (the paper quotes its range over its runs).
        double lo = kNaN, hi = kNaN;
        for (std::size_t r = 0; r < records[s10][p].size(); ++r) {
            const RunRecord& rec = records[s10][p][r];
            if (!rec.ok) continue;
            const double e = std::abs(rec.error_si[0]) * units::kDegPerRad;
            lo = std::isfinite(lo) ? std::min(lo, e) : e;
            hi = std::isfinite(hi) ? std::max(hi, e) : e;
        }
        std::printf("%s%s%s\n", pad(std::string("|α error|, range over runs (α up to 5°), ") + p, 52).c_str(),
                    pad("0.0095°–0.1299°", 20).c_str(), (fmt(lo, 5) + "°–" + fmt(hi, 5) + "°").c_str());
    }
    const std::array<std::pair<const char*, const char*>, 3> rows{
        {{"uncalibrated", "93.4 mm"}, {"alismail_only", "62.4 mm"}, {"paper", "18.8 mm"}}};
    const std::array<const char*, 3> labels{"ceiling mean |dev|, uncalibrated", "ceiling mean |dev|, Alismail only",
                                            "ceiling mean |dev|, bias + Alismail (paper)"};
    for (std::size_t i = 0; i < rows.size(); ++i) {
        const Summary* s = find(s10, rows[i].first);
        std::printf("%s%s%s\n", pad(labels[i], 52).c_str(), pad(rows[i].second, 20).c_str(),
                    s ? (fmt(s->ceil_mean_abs_mm, 2) + " mm").c_str() : "—");
        if (i == 1)
            if (const Summary* f = find(s10, "alismail_4dof"))
                std::printf("%s%s%s\n", pad("ceiling mean |dev|, Alismail only, 4-DOF (α free)", 52).c_str(),
                            pad(rows[i].second, 20).c_str(), (fmt(f->ceil_mean_abs_mm, 2) + " mm").c_str());
    }
    if (const Summary* s = find(s10, "joint"))
        std::printf("%s%s%s\n", pad("ceiling mean |dev|, joint", 52).c_str(), pad("—", 20).c_str(),
                    (fmt(s->ceil_mean_abs_mm, 2) + " mm").c_str());
    std::printf("(The paper's ceiling figures are of its real room; ours are simulated, against the true plane.)\n");

    std::printf("\n=== targets (issue 4) ===\n");
    int missing = 0;
    const auto target = [&](const std::string& what, double value, const std::string& goal, bool pass, bool have) {
        if (!have) ++missing;
        std::printf("%s%s%s%s\n", pad(what, 58).c_str(), pad(have ? fmtg(value) : "—", 12).c_str(),
                    pad(goal, 18).c_str(), have ? (pass ? "PASS" : "MISS") : "not run");
    };
    const Summary* j10 = find(s10, "joint");
    const Summary* j30 = find(s30, "joint");
    const Summary* p10 = find(s10, "paper");
    std::vector<double> floor10;
    if (draw_records.count(s10))
        for (const DrawRecord& dr : draw_records[s10]) floor10.push_back(dr.floor.mean_abs_mm);
    const bool hj = j10 && j10->converged > 0;
    target("σ=10 joint: α RMS (deg)", hj ? j10->err[0].rms : kNaN, "< 0.005", hj && j10->err[0].rms < 0.005, hj);
    target("σ=10 joint: α max (deg)", hj ? j10->err[0].max : kNaN, "< 0.01", hj && j10->err[0].max < 0.01, hj);
    target("σ=10 joint: γ RMS (deg)", hj ? j10->err[1].rms : kNaN, "< 0.02", hj && j10->err[1].rms < 0.02, hj);
    target("σ=10 joint: t_x RMS (mm)", hj ? j10->err[2].rms : kNaN, "< 0.5", hj && j10->err[2].rms < 0.5, hj);
    target("σ=10 joint: t_y RMS (mm)", hj ? j10->err[3].rms : kNaN, "< 0.5", hj && j10->err[3].rms < 0.5, hj);
    target("σ=10 joint: δρ RMS (mm)", hj ? j10->err[4].rms : kNaN, "< 0.5", hj && j10->err[4].rms < 0.5, hj);
    target("σ=10 joint: ceiling mean |dev| / noise floor (mean of runs)", hj ? j10->ceil_ratio_mean : kNaN, "<= 1.05",
           hj && j10->ceil_ratio_mean <= 1.05, hj);
    target("σ=10 joint: ceiling points within ±15 mm (%)", hj ? j10->ceil_within_pct : kNaN, ">= 90",
           hj && j10->ceil_within_pct >= 90.0, hj);
    target("σ=10 joint: converged runs (of " + std::to_string(j10 ? j10->runs : 0) + ")",
           j10 ? j10->converged : kNaN, "all", j10 && j10->converged == j10->runs, j10 != nullptr);
    const bool hj30 = j30 && j30->converged > 0;
    target("σ=30 joint: α RMS (deg)", hj30 ? j30->err[0].rms : kNaN, "< 0.01", hj30 && j30->err[0].rms < 0.01, hj30);
    const bool hp = p10 && p10->front.n > 0;
    target("σ=10 paper on scan_front alone, tilt fit: α RMS (deg)", hp ? p10->front.rms : kNaN, "< 0.01",
           hp && p10->front.rms < 0.01, hp);
    std::printf("noise floor at σ=10 (truth installation), ceiling mean |dev|: %s mm; worst joint run ratio: %s\n",
                fmt(mean_of(floor10), 3).c_str(), j10 ? fmt(j10->ceil_ratio_max, 3).c_str() : "—");
    if (runs < 100) std::printf("(%d runs: the issue's targets are stated for 100.)\n", runs);
    std::printf("wall time %.0f s\n", std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count());

    if (!json_path.empty()) {
        nlohmann::json out;
        for (const double sigma : sigmas) {
            const std::string key = sigma_key(sigma);
            std::vector<double> f_abs, f_within;
            for (const DrawRecord& dr : draw_records[key]) {
                f_abs.push_back(dr.floor.mean_abs_mm);
                f_within.push_back(dr.floor.within_pct);
            }
            for (const std::string& p : pipelines) {
                const Summary& s = summary[key][p];
                nlohmann::json j;
                for (std::size_t i = 0; i < 5; ++i) {
                    nlohmann::json e = stats_json(s.err[i]);
                    e["crb"] = num_json(s.crb[i]);
                    e["rms_over_crb"] = num_json(s.err[i].rms / s.crb[i]);
                    e["rms_normalised_error"] = num_json(s.z_rms[i]);
                    e["estimated_runs"] = s.estimated_runs[i];
                    j[param_key(kReported[i])] = e;
                }
                j["converged"] = s.converged;
                j["runs"] = s.runs;
                j["ceiling_mean_abs_dev_mm"] = num_json(s.ceil_mean_abs_mm);
                j["ceiling_within_15mm_pct"] = num_json(s.ceil_within_pct);
                j["runtime_s_median"] = num_json(s.runtime_median_s);
                j["cpu_s_median"] = num_json(s.cpu_median_s);
                j["iterations_median"] = num_json(s.iterations_median);
                j["ceiling_rms_dev_mm"] = num_json(s.ceil_rms_mm);
                j["ceiling_systematic_rms_mm"] = num_json(s.ceil_syst_mm);
                j["ceiling_mean_abs_dev_over_floor_mean"] = num_json(s.ceil_ratio_mean);
                j["ceiling_mean_abs_dev_over_floor_max"] = num_json(s.ceil_ratio_max);
                j["noise_floor_ceiling_mean_abs_dev_mm"] = num_json(mean_of(f_abs));
                j["noise_floor_ceiling_within_15mm_pct"] = num_json(mean_of(f_within));
                j["nees_mean"] = num_json(s.nees_mean);
                j["nees_dof"] = num_json(s.nees_dof_mean);
                j["nees_runs"] = s.nees_runs;
                j["failures"] = s.failures;
                if (s.front.n > 0) {
                    j["alpha_front_deg"] = stats_json(s.front);
                    j["alpha_followed_deg"] = stats_json(s.followed);
                    j["alpha_front_minus_followed_deg"] = stats_json(s.front_minus_followed);
                }
                if (s.drho_front.n > 0) {
                    j["drho_front_mm"] = stats_json(s.drho_front);
                    j["drho_front_z_rms"] = num_json(s.drho_front_z_rms);
                    j["drho_front_minus_followed_mm"] = stats_json(s.drho_front_minus_followed);
                }
                out[key][p] = j;
            }
        }
        std::ofstream f(json_path);
        if (!f) {
            std::cerr << "cannot write " << json_path << "\n";
            return 1;
        }
        f << out.dump(2) << "\n";
    }
    return 0;
}
