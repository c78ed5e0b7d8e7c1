// The bias stage (Zeng et al. 2018, Algorithm 1) with calibration.md §4.4's flaw and the range
// offset's fixed.
//
// Algebra used throughout. With A = (d1 − d2)·cos θ and B = (d1 + d2)·sin θ the paper's residual is
//     f(a) = d1·cos(θ−a) − d2·cos(θ+a) = cos a·A + sin a·B,   ∂f/∂a = −sin a·A + cos a·B,
// so one pass over the pairs stores (A, B) and every later evaluation costs a few flops per pair.
// A ceiling tilted relative to the pan axis turns the ceiling line of the scan at pan φ by
// λ(φ) = −β·cos(φ − φ₀) = −(b_x·cos φ + b_y·sin φ), and a line turned by λ satisfies f(α + λ) = 0
// exactly: the lean is indistinguishable from α within one scan, and only the pan dependence of λ
// separates them. The model is therefore r = f(α − b_x·cos φ − b_y·sin φ), linear in (b_x, b_y)
// inside the angle.
// The range offset: the readings plus δρ are the distances. With C = (d1 + d2)·cos θ and
// D = (d1 − d2)·sin θ the pair's sum is g(a) = d1·cos(θ−a) + d2·cos(θ+a) = cos a·C + sin a·D,
// which is 2h on a flat ceiling at distance h (within the scan plane) whatever the lean, since the
// lean only moves a. A change Δ of δρ adds 2Δ·sin θ to B and 2Δ·cos θ to C and leaves A and D:
// f gains 2Δ·sin θ·sin a (the paper's bias), g gains 2Δ·cos θ·cos a, which varies over the
// window where 2h does not. The pairs are extracted at the current δρ (their "base"), and the
// model's δρ enters as Δ = δρ − base.
#include "r2d/calib/bias.hpp"
#include "r2d/calib/bias_change.hpp"

#include "bias_pairs.hpp"

#include "r2d/common/result.hpp"
#include "r2d/common/units.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <optional>
#include <string>
#include <variant>

namespace r2d::calib {
namespace {

using units::kPi;

/// α, the ceiling's lean (b_x, b_y) = β·(cos φ₀, sin φ₀), the range offset δρ added to every
/// reading and the ceiling's distance h (only the pair sums see h).
struct PairModel {
    double alpha_rad = 0.0;
    double bx = 0.0;
    double by = 0.0;
    double drho_m = 0.0;
    double height_m = 0.0;
    [[nodiscard]] double effective_alpha(double cos_pan, double sin_pan) const noexcept {
        return alpha_rad - bx * cos_pan - by * sin_pan;
    }
};

/// The pairs of one extraction as the solver reads them: one contiguous array per quantity.
struct PairArrays {
    std::vector<double> a, b;          ///< A = (d1 − d2)·cos θ, B = (d1 + d2)·sin θ
    std::vector<double> c, d;          ///< C = (d1 + d2)·cos θ, D = (d1 − d2)·sin θ
    // Single precision is ample for these (relative 6e-8 on a weight or a lean term), and the
    // arrays are a third of the pass's memory traffic.
    std::vector<float> weight;         ///< 1 / (cos²(θ−a) + cos²(θ+a)): f's and g's variance is σ²/weight
    std::vector<float> cos_pan, sin_pan;
    /// The pair's step offset from the window's start: sin θ and cos θ from the tables below
    /// (the window holds a few hundred angles; double precision without per-pair storage).
    std::vector<std::uint16_t> step;
    std::vector<double> sin_theta, cos_theta;
    double base_drho_m = 0.0;          ///< the δρ the readings were extracted with
    Eigen::Index candidates = 0;       ///< pairs with both readings valid in the window

    [[nodiscard]] std::size_t size() const noexcept { return a.size(); }
    void clear() {
        a.clear();
        b.clear();
        c.clear();
        d.clear();
        weight.clear();
        cos_pan.clear();
        sin_pan.clear();
        step.clear();
        candidates = 0;
    }
    void reserve(std::size_t n) {
        a.reserve(n);
        b.reserve(n);
        c.reserve(n);
        d.reserve(n);
        weight.reserve(n);
        cos_pan.reserve(n);
        sin_pan.reserve(n);
        step.reserve(n);
    }
};

/// Step offsets k (pair = AFRT−k, AFRT+k) of the angle window.
struct Window {
    std::int32_t k_min = 0;
    std::int32_t k_max = -1;
};

Result<> check_options(const BiasOptions& o) {
    if (!(o.min_abs_theta_deg > 0.0) || !(o.max_abs_theta_deg >= o.min_abs_theta_deg) || !(o.max_abs_theta_deg < 90.0))
        return fail("options: the angle window must satisfy 0 < min_abs_theta_deg <= max_abs_theta_deg < 90");
    if (!(o.min_range_m >= 0.0) || !(o.max_range_m > o.min_range_m))
        return fail("options: the range gate must satisfy 0 <= min_range_m < max_range_m");
    if (!(o.ceiling_gate_m > 0.0) || !std::isfinite(o.ceiling_gate_m)) return fail("options: ceiling_gate_m must be finite and > 0");
    if (!(o.huber_m > 0.0) || !std::isfinite(o.huber_m)) return fail("options: huber_m must be finite and > 0");
    if (!(o.epsilon_m > 0.0)) return fail("options: epsilon_m must be > 0");
    if (o.max_recomputes < 0) return fail("options: max_recomputes must be >= 0");
    if (o.min_pairs < 4) return fail("options: min_pairs must be >= 4");
    if (!(o.max_variance_inflation >= 1.0)) return fail("options: max_variance_inflation must be >= 1");
    if (!(o.max_range_offset_variance_inflation >= 1.0))
        return fail("options: max_range_offset_variance_inflation must be >= 1");
    if (!std::isfinite(o.initial_alpha_rad) || std::abs(o.initial_alpha_rad) > 0.5)
        return fail("options: initial_alpha_rad must be finite and within ±0.5 rad");
    if (!std::isfinite(o.range_offset_m) || std::abs(o.range_offset_m) > 1.0)
        return fail("options: range_offset_m must be finite and within ±1 m");
    return {};
}

Result<Window> window_of(const ScanGeometry& g, const BiasOptions& o) {
    const double step_rad = 2.0 * kPi / g.pp().ares;
    Window w;
    w.k_min = static_cast<std::int32_t>(std::ceil(units::deg_to_rad(o.min_abs_theta_deg) / step_rad - 1e-9));
    w.k_max = static_cast<std::int32_t>(std::floor(units::deg_to_rad(o.max_abs_theta_deg) / step_rad + 1e-9));
    w.k_max = std::min({w.k_max, g.pp().afrt - g.first_step(), g.last_step() - g.pp().afrt});
    w.k_min = std::max(w.k_min, 1);
    w.k_max = std::min(w.k_max, w.k_min + 65535);  // PairArrays::step is 16 bits (ARES is 1440)
    if (w.k_max < w.k_min) return fail("options: the angle window holds no symmetric step pair of this scan geometry");
    return w;
}

/// sin and cos of a small angle (the ceiling lean, well below 0.1 rad) by their series, exact to
/// rounding there; the library functions beyond.
inline void small_sincos(double x, double& s, double& c) noexcept {
    if (std::abs(x) > 0.1) {
        s = std::sin(x);
        c = std::cos(x);
        return;
    }
    const double x2 = x * x;
    s = x * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0))));
    c = 1.0 - x2 / 2.0 * (1.0 - x2 / 12.0 * (1.0 - x2 / 30.0 * (1.0 - x2 / 56.0)));
}

/// Scratch space reused across scans and passes (no allocation per scan or per pair).
struct Scratch {
    std::vector<double> cos_theta, sin_theta, theta;
    std::vector<double> z1, z2;            ///< heights at −θ and +θ; NaN: not usable
    std::vector<std::uint8_t> bad1, bad2;  ///< a valid reading that is not on the ceiling
    std::vector<int> near1, near2;         ///< steps to the nearest bad ray on that side
    std::vector<double> heights;
};

/// Steps from each index to the nearest flagged one (a large value when there is none).
void distance_to_flagged(const std::vector<std::uint8_t>& flag, std::vector<int>& out) {
    const int n = static_cast<int>(flag.size());
    constexpr int kFar = 1 << 20;
    out.resize(flag.size());
    int last = -kFar;
    for (int j = 0; j < n; ++j) {
        if (flag[static_cast<std::size_t>(j)]) last = j;
        out[static_cast<std::size_t>(j)] = j - last;
    }
    last = 2 * kFar;
    for (int j = n - 1; j >= 0; --j) {
        if (flag[static_cast<std::size_t>(j)]) last = j;
        out[static_cast<std::size_t>(j)] = std::min(out[static_cast<std::size_t>(j)], last - j);
    }
}

/// ExtractRay. For each scan: the candidate pairs (both readings finite within the range gate,
/// both above the LIDAR), the scan's median candidate height as its ceiling, and the pairs whose
/// two heights are both within the gate of it and whose rays are not near a ray off the ceiling.
///
/// Why the edge guard: where the ceiling meets a wall (or a lamp's side), the first wall points
/// lie less than the gate below the ceiling and pass it, each biasing its pair one way. Past an
/// edge a vertical surface drops by at least 2·h·Δθ per step (dz/dθ = 2h/sin 2θ), so no more than
/// gate/(2·h·Δθ) + 1 consecutive rays beyond it can pass; rays that close to a failing ray (on
/// the same side, looking past the window's end too) are not used.
///
/// Heights use the model's α and lean at the scan's centre ray. Calls
/// sink(scan, θ, cos θ, sin θ, d1, d2, cos(θ−a), cos(θ+a), pan offset from the centre ray, the
/// scan's centre pan, j = the step offset from the window's start) per accepted pair; the pan is
/// at the pair's mean ray time, the mean of its two rays' pans; the readings carry the model's δρ
/// (heights and gate too). Returns the number of candidate pairs.
template <typename Sink>
Eigen::Index extract(const Sweep& sweep, std::span<const Eigen::Index> scans, const PairModel& model,
                     const BiasOptions& o, const Window& w, Scratch& scratch, Sink&& sink) {
    const ScanGeometry& g = sweep.geometry;
    const std::int32_t afrt = g.pp().afrt;
    const double step_rad = 2.0 * kPi / g.pp().ares;
    // The guard needs rays beyond the window's end; its width depends on the scan's ceiling
    // height, so look as far as the lowest ceiling the guard is sized for allows (capped).
    constexpr int kMaxGuardSteps = 64;
    const std::int32_t k_end = std::min({w.k_max + kMaxGuardSteps, afrt - g.first_step(), g.last_step() - afrt});
    const auto n_k = static_cast<std::size_t>(k_end - w.k_min + 1);
    const auto n_window = static_cast<std::size_t>(w.k_max - w.k_min + 1);
    scratch.cos_theta.resize(n_k);
    scratch.sin_theta.resize(n_k);
    scratch.theta.resize(n_k);
    scratch.z1.resize(n_k);
    scratch.z2.resize(n_k);
    scratch.bad1.resize(n_k);
    scratch.bad2.resize(n_k);
    scratch.heights.reserve(2 * n_window);
    for (std::size_t j = 0; j < n_k; ++j) {
        const double theta = g.angle_rad(afrt + w.k_min + static_cast<std::int32_t>(j));
        scratch.theta[j] = theta;
        scratch.cos_theta[j] = std::cos(theta);
        scratch.sin_theta[j] = std::sin(theta);
    }
    const double* range = sweep.range_m.data();
    const double* pan = sweep.pan_rad.data();
    const double offset = model.drho_m;
    const double lo = o.min_range_m, hi = o.max_range_m;
    const double gate = o.ceiling_gate_m;
    constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
    // Fewer candidates than this in a scan give no trustworthy median: the scan is skipped.
    constexpr std::size_t kMinScanCandidates = 8;
    Eigen::Index candidates = 0;
    for (const Eigen::Index s : scans) {
        const Eigen::Index centre = sweep.index(s, afrt);
        const double pan_centre = pan[centre];
        const double a = model.effective_alpha(std::cos(pan_centre), std::sin(pan_centre));
        const double ca = std::cos(a), sa = std::sin(a);
        scratch.heights.clear();
        std::size_t scan_candidates = 0;
        for (std::size_t j = 0; j < n_k; ++j) {
            const Eigen::Index k = w.k_min + static_cast<Eigen::Index>(j);
            const double r1 = range[centre - k], r2 = range[centre + k];
            // NaN compares false: a missing return is never usable.
            const bool ok1 = r1 >= lo && r1 <= hi, ok2 = r2 >= lo && r2 <= hi;
            const double c1 = scratch.cos_theta[j] * ca + scratch.sin_theta[j] * sa;  // cos(θ−a)
            const double c2 = scratch.cos_theta[j] * ca - scratch.sin_theta[j] * sa;  // cos(θ+a)
            const double z1 = ok1 ? (c1 > 0.0 ? (r1 + offset) * c1 : -1.0) : kNaN;
            const double z2 = ok2 ? (c2 > 0.0 ? (r2 + offset) * c2 : -1.0) : kNaN;
            scratch.z1[j] = z1;
            scratch.z2[j] = z2;
            if (j < n_window && z1 > 0.0 && z2 > 0.0) {
                ++scan_candidates;
                // Every 4th pair (~110 heights a scan) is plenty for the median, at a quarter
                // of the selection's cost.
                if ((j & 3U) == 0) {
                    scratch.heights.push_back(z1);
                    scratch.heights.push_back(z2);
                }
            }
        }
        const std::size_t n_heights = scratch.heights.size();
        candidates += static_cast<Eigen::Index>(scan_candidates);
        if (scan_candidates < kMinScanCandidates || n_heights == 0) continue;
        const auto mid = scratch.heights.begin() + static_cast<std::ptrdiff_t>(n_heights / 2);
        std::nth_element(scratch.heights.begin(), mid, scratch.heights.end());
        const double ceiling = *mid;
        const int guard = std::min(kMaxGuardSteps, static_cast<int>(std::ceil(gate / (2.0 * ceiling * step_rad))) + 1);
        // NaN (no reading) is neither good nor bad; everything else off the gate is bad.
        for (std::size_t j = 0; j < n_k; ++j) {
            scratch.bad1[j] = std::abs(scratch.z1[j] - ceiling) > gate ? 1 : 0;
            scratch.bad2[j] = std::abs(scratch.z2[j] - ceiling) > gate ? 1 : 0;
        }
        distance_to_flagged(scratch.bad1, scratch.near1);
        distance_to_flagged(scratch.bad2, scratch.near2);
        for (std::size_t j = 0; j < n_window; ++j) {
            const double z1 = scratch.z1[j], z2 = scratch.z2[j];
            // NaN fails both tests.
            if (!(std::abs(z1 - ceiling) <= gate && std::abs(z2 - ceiling) <= gate)) continue;
            if (scratch.near1[j] <= guard || scratch.near2[j] <= guard) continue;
            const Eigen::Index k = w.k_min + static_cast<Eigen::Index>(j);
            const double r1 = range[centre - k] + offset, r2 = range[centre + k] + offset;
            sink(s, scratch.theta[j], scratch.cos_theta[j], scratch.sin_theta[j], r1, r2, z1 / r1, z2 / r2,
                 0.5 * (pan[centre - k] + pan[centre + k]) - pan_centre, pan_centre, j);
        }
    }
    return candidates;
}

void extract_arrays(const Sweep& sweep, std::span<const Eigen::Index> scans, const PairModel& model,
                    const BiasOptions& o, const Window& w, Scratch& scratch, PairArrays& out) {
    out.clear();
    const auto n_window = static_cast<std::size_t>(w.k_max - w.k_min + 1);
    out.reserve(scans.size() * n_window);
    out.base_drho_m = model.drho_m;
    out.sin_theta.resize(n_window);
    out.cos_theta.resize(n_window);
    for (std::size_t j = 0; j < n_window; ++j) {
        const double theta = sweep.geometry.angle_rad(sweep.geometry.pp().afrt + w.k_min + static_cast<std::int32_t>(j));
        out.sin_theta[j] = std::sin(theta);
        out.cos_theta[j] = std::cos(theta);
    }
    // cos/sin of the scan's centre pan once per scan, and of the pair's small offset from it by
    // series (the pan moves 0.375° during a scan at 20°/s).
    Eigen::Index last_scan = -1;
    double cos_centre = 1.0, sin_centre = 0.0;
    out.candidates = extract(sweep, scans, model, o, w, scratch,
                             [&](Eigen::Index s, double, double cos_theta, double sin_theta, double d1, double d2,
                                 double c1, double c2, double pan_offset_rad, double pan_centre_rad, std::size_t j) {
                                 if (s != last_scan) {
                                     last_scan = s;
                                     cos_centre = std::cos(pan_centre_rad);
                                     sin_centre = std::sin(pan_centre_rad);
                                 }
                                 double so = 0.0, co = 1.0;
                                 small_sincos(pan_offset_rad, so, co);
                                 out.a.push_back((d1 - d2) * cos_theta);
                                 out.b.push_back((d1 + d2) * sin_theta);
                                 out.c.push_back((d1 + d2) * cos_theta);
                                 out.d.push_back((d1 - d2) * sin_theta);
                                 out.step.push_back(static_cast<std::uint16_t>(j));
                                 out.weight.push_back(static_cast<float>(1.0 / (c1 * c1 + c2 * c2)));
                                 out.cos_pan.push_back(static_cast<float>(cos_centre * co - sin_centre * so));
                                 out.sin_pan.push_back(static_cast<float>(sin_centre * co + cos_centre * so));
                             });
}

/// cos and sin of the pair's effective angle α − b_x·cos φ − b_y·sin φ.
inline void effective_sincos(const PairModel& m, double ca, double sa, double cp, double sp, double& c,
                             double& s) noexcept {
    double sl = 0.0, cl = 1.0;
    small_sincos(-(m.bx * cp + m.by * sp), sl, cl);
    c = ca * cl - sa * sl;
    s = sa * cl + ca * sl;
}

/// Closed-form start (calibration.md §4.1): to first order f ≈ A + tan(a)·B, so the weighted
/// least squares of A + B·(t − b_x·cos φ − b_y·sin φ) gives t = tan α (exact for noise-free pairs
/// of one α) and the lean scaled by sec²α. `delta_m` (Δ = δρ − the pairs' base) adds 2Δ·sin θ
/// to B.
std::optional<PairModel> closed_form_angle(const PairArrays& p, bool fit_tilt, double delta_m) {
    const std::size_t n = p.size();
    const double two_delta = 2.0 * delta_m;
    const auto b_of = [&](std::size_t i) { return p.b[i] + two_delta * p.sin_theta[p.step[i]]; };
    if (!fit_tilt) {
        double sab = 0.0, sbb = 0.0;
        for (std::size_t i = 0; i < n; ++i) {
            const double b = b_of(i);
            sab += p.weight[i] * p.a[i] * b;
            sbb += p.weight[i] * b * b;
        }
        if (!(sbb > 0.0)) return std::nullopt;
        return PairModel{std::atan(-sab / sbb), 0.0, 0.0};
    }
    Eigen::Matrix3d n3 = Eigen::Matrix3d::Zero();
    Eigen::Vector3d r3 = Eigen::Vector3d::Zero();
    for (std::size_t i = 0; i < n; ++i) {
        const double b = b_of(i);
        const Eigen::Vector3d g(b, -b * p.cos_pan[i], -b * p.sin_pan[i]);
        const double wi = p.weight[i];
        n3.noalias() += wi * g * g.transpose();
        r3.noalias() -= wi * p.a[i] * g;
    }
    const Eigen::LDLT<Eigen::Matrix3d> ldlt(n3);
    if (ldlt.info() != Eigen::Success || !(ldlt.rcond() > 1e-12)) return std::nullopt;
    const Eigen::Vector3d x = ldlt.solve(r3);
    if (!x.allFinite()) return std::nullopt;
    const double alpha = std::atan(x[0]);
    const double c2 = std::cos(alpha) * std::cos(alpha);
    return PairModel{alpha, x[1] * c2, x[2] * c2};
}

/// The pair sums at the angle and lean of `m`: y = cos a·(C + 2Δ·cos θ) + sin a·D = 2h is linear
/// in (Δ, h), so their weighted least squares gives δρ and h exactly for noise-free pairs at the
/// right angle (`fit_drho`), or h alone at m's δρ (the weighted mean of y/2, with its σ).
struct SumFit {
    double drho_m = 0.0;
    double height_m = 0.0;
    double height_sigma_m = 0.0;  ///< h alone only
};
std::optional<SumFit> closed_form_sums(const PairArrays& p, const PairModel& m, bool fit_drho) {
    const std::size_t n = p.size();
    if (n < 3) return std::nullopt;
    const double ca = std::cos(m.alpha_rad), sa = std::sin(m.alpha_rad);
    const double delta = fit_drho ? 0.0 : m.drho_m - p.base_drho_m;
    double sw = 0.0, sx = 0.0, sy = 0.0, sxx = 0.0, sxy = 0.0, syy = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
        double c = ca, s = sa;
        effective_sincos(m, ca, sa, p.cos_pan[i], p.sin_pan[i], c, s);
        const double cos_t = p.cos_theta[p.step[i]];
        const double x = 2.0 * c * cos_t;  // ∂y/∂Δ
        const double y = c * (p.c[i] + 2.0 * delta * cos_t) + s * p.d[i];
        const double w = p.weight[i];
        sw += w;
        sx += w * x;
        sy += w * y;
        sxx += w * x * x;
        sxy += w * x * y;
        syy += w * y * y;
    }
    if (!(sw > 0.0)) return std::nullopt;
    SumFit fit;
    if (!fit_drho) {
        const double mean = sy / sw;
        // σ̂² of a unit-weight y: Σ w·(y − ȳ)² / (n − 1).
        const double var = std::max(0.0, syy / sw - mean * mean) * sw / static_cast<double>(n - 1);
        fit.drho_m = m.drho_m;
        fit.height_m = 0.5 * mean;
        fit.height_sigma_m = 0.5 * std::sqrt(var / sw);
        return fit;
    }
    // y = 2h − Δ·x in least squares: Δ = −cov(x, y)/var(x), 2h = ȳ + Δ·x̄ (weighted).
    const double mx = sx / sw, my = sy / sw;
    const double vxx = sxx / sw - mx * mx, vxy = sxy / sw - mx * my;
    // var(x)/mean(x²) is 1/(δρ's variance inflation) on the sums: below 1e-12 it is rounding.
    if (!(vxx > 1e-12 * (sxx / sw))) return std::nullopt;
    const double delta_fit = -vxy / vxx;
    fit.drho_m = p.base_drho_m + delta_fit;
    fit.height_m = 0.5 * (my + delta_fit * mx);
    if (!std::isfinite(fit.drho_m) || !std::isfinite(fit.height_m)) return std::nullopt;
    return fit;
}

/// Which unknowns the LM carries, in this order: α; (b_x, b_y) with the tilt; (δρ, h) with the
/// range offset. "Full" indices 0..4 name α, b_x, b_y, δρ, h whatever is carried.
struct Unknowns {
    bool tilt = false;
    bool range = false;
    [[nodiscard]] Eigen::Index size() const noexcept { return 1 + (tilt ? 2 : 0) + (range ? 2 : 0); }
    [[nodiscard]] Eigen::Index drho_index() const noexcept { return tilt ? 3 : 1; }
    /// Index in x of full parameter `full`, or −1 when it is not carried.
    [[nodiscard]] int column(int full) const noexcept {
        if (full == 0) return 0;
        if (full <= 2) return tilt ? full : -1;
        return range ? static_cast<int>(drho_index()) + (full - 3) : -1;
    }
    [[nodiscard]] Eigen::VectorXd pack(const PairModel& m) const {
        Eigen::VectorXd x(size());
        x[0] = m.alpha_rad;
        if (tilt) {
            x[1] = m.bx;
            x[2] = m.by;
        }
        if (range) {
            x[drho_index()] = m.drho_m;
            x[drho_index() + 1] = m.height_m;
        }
        return x;
    }
    /// The model of `x`; what x does not carry comes from `fixed`.
    [[nodiscard]] PairModel unpack(const Eigen::VectorXd& x, const PairModel& fixed) const {
        PairModel m = fixed;
        m.alpha_rad = x[0];
        m.bx = tilt ? x[1] : 0.0;
        m.by = tilt ? x[2] : 0.0;
        if (range) {
            m.drho_m = x[drho_index()];
            m.height_m = x[drho_index() + 1];
        }
        return m;
    }
};

/// Sums of one evaluation: the robust cost and the upper triangle of JᵀWJ and JᵀWr over the
/// full parameters (α, b_x, b_y, δρ, h).
struct PairSums {
    double cost = 0.0;
    double h[5][5] = {};
    double g[5] = {};
};

/// Huber: adds the robust cost of a squared normalised residual and returns its IRLS weight.
inline double huber(double u2, double k, double k2, double& cost) noexcept {
    // Outliers are rare: the square root only for them.
    if (u2 <= k2) {
        cost += u2;
        return 1.0;
    }
    const double au = std::sqrt(u2);
    cost += 2.0 * k * au - k2;
    return k / au;
}

/// One pass over the pairs, specialised so the loop body carries only what the model needs.
/// `kSeries`: every pair's lean is below 0.1 rad (|b_x| + |b_y| is), so its sin/cos come from
/// the series without a per-pair test. `kRange`: δρ in f, and the pair sums g − 2h as a second
/// residual of the same weight.
template <bool kTilt, bool kRange, bool kJacobian, bool kSeries>
PairSums accumulate(const PairArrays& p, const PairModel& m, double huber_m) {
    const double ca = std::cos(m.alpha_rad), sa = std::sin(m.alpha_rad);
    const double k = huber_m, k2 = huber_m * huber_m;
    const double two_delta = 2.0 * (m.drho_m - p.base_drho_m);
    const double two_h = 2.0 * m.height_m;
    const std::size_t n = p.size();
    const double* pa = p.a.data();
    const double* pb = p.b.data();
    const double* pcs = p.c.data();
    const double* pds = p.d.data();
    const float* pw = p.weight.data();
    const float* pc = p.cos_pan.data();
    const float* ps = p.sin_pan.data();
    const std::uint16_t* pk = p.step.data();
    const double* tsin = p.sin_theta.data();
    const double* tcos = p.cos_theta.data();
    PairSums t;
    for (std::size_t i = 0; i < n; ++i) {
        double c = ca, s = sa;
        if constexpr (kTilt) {
            const double lean = -(m.bx * pc[i] + m.by * ps[i]);
            double sl, cl;
            if constexpr (kSeries) {
                const double x2 = lean * lean;
                sl = lean * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0))));
                cl = 1.0 - x2 / 2.0 * (1.0 - x2 / 12.0 * (1.0 - x2 / 30.0 * (1.0 - x2 / 56.0)));
            } else {
                sl = std::sin(lean);
                cl = std::cos(lean);
            }
            c = ca * cl - sa * sl;
            s = sa * cl + ca * sl;
        }
        double bb = pb[i], sin_t = 0.0, cos_t = 0.0;
        if constexpr (kRange) {
            sin_t = tsin[pk[i]];
            cos_t = tcos[pk[i]];
            bb += two_delta * sin_t;
        }
        const double f = c * pa[i] + s * bb;
        const double w = pw[i];
        const double hw = huber(w * f * f, k, k2, t.cost);
        if constexpr (kJacobian) {
            const double ds = -s * pa[i] + c * bb;  // ∂f/∂α
            const double ww = hw * w;
            t.h[0][0] += ww * ds * ds;
            t.g[0] += ww * ds * f;
            double j1 = 0.0, j2 = 0.0;
            if constexpr (kTilt) {
                j1 = -ds * pc[i];
                j2 = -ds * ps[i];
                t.h[0][1] += ww * ds * j1;
                t.h[0][2] += ww * ds * j2;
                t.h[1][1] += ww * j1 * j1;
                t.h[1][2] += ww * j1 * j2;
                t.h[2][2] += ww * j2 * j2;
                t.g[1] += ww * j1 * f;
                t.g[2] += ww * j2 * f;
            }
            if constexpr (kRange) {
                const double j3 = 2.0 * s * sin_t;  // ∂f/∂δρ
                t.h[0][3] += ww * ds * j3;
                if constexpr (kTilt) {
                    t.h[1][3] += ww * j1 * j3;
                    t.h[2][3] += ww * j2 * j3;
                }
                t.h[3][3] += ww * j3 * j3;
                t.g[3] += ww * j3 * f;
            }
        }
        if constexpr (kRange) {
            const double cc = pcs[i] + two_delta * cos_t;
            const double r = c * cc + s * pds[i] - two_h;  // g − 2h
            const double hg = huber(w * r * r, k, k2, t.cost);
            if constexpr (kJacobian) {
                const double ds = -s * cc + c * pds[i];  // ∂g/∂α
                const double j3 = 2.0 * c * cos_t;       // ∂g/∂δρ; ∂g/∂h = −2
                const double ww = hg * w;
                t.h[0][0] += ww * ds * ds;
                t.g[0] += ww * ds * r;
                if constexpr (kTilt) {
                    const double j1 = -ds * pc[i], j2 = -ds * ps[i];
                    t.h[0][1] += ww * ds * j1;
                    t.h[0][2] += ww * ds * j2;
                    t.h[1][1] += ww * j1 * j1;
                    t.h[1][2] += ww * j1 * j2;
                    t.h[2][2] += ww * j2 * j2;
                    t.h[1][3] += ww * j1 * j3;
                    t.h[2][3] += ww * j2 * j3;
                    t.h[1][4] -= 2.0 * ww * j1;
                    t.h[2][4] -= 2.0 * ww * j2;
                    t.g[1] += ww * j1 * r;
                    t.g[2] += ww * j2 * r;
                }
                t.h[0][3] += ww * ds * j3;
                t.h[0][4] -= 2.0 * ww * ds;
                t.h[3][3] += ww * j3 * j3;
                t.h[3][4] -= 2.0 * ww * j3;
                t.h[4][4] += 4.0 * ww;
                t.g[3] += ww * j3 * r;
                t.g[4] -= 2.0 * ww * r;
            }
        }
    }
    return t;
}

template <bool kTilt, bool kRange>
PairSums accumulate_as(const PairArrays& p, const PairModel& m, double huber_m, bool with_jacobian, bool series) {
    if constexpr (kTilt) {
        if (!series)
            return with_jacobian ? accumulate<kTilt, kRange, true, false>(p, m, huber_m)
                                 : accumulate<kTilt, kRange, false, false>(p, m, huber_m);
    }
    return with_jacobian ? accumulate<kTilt, kRange, true, true>(p, m, huber_m)
                         : accumulate<kTilt, kRange, false, true>(p, m, huber_m);
}

/// The LM problem: Huber loss on the noise-normalised residuals u = f·√weight (and, with the
/// range offset, (g − 2h)·√weight). The cost is the robust objective Σ 2·ρ(u) (u² inside the
/// scale), its gradient Σ ψ(u)·∂u exactly, and JᵀWJ the IRLS curvature with w = min(1, k/|u|).
/// `fixed` supplies what x does not carry (δρ when it is known).
LmFunction pair_problem(const PairArrays& p, double huber_m, Unknowns layout, PairModel fixed) {
    return [&p, huber_m, layout, fixed](const Eigen::VectorXd& x, bool with_jacobian, LmEvaluation& out) {
        const PairModel m = layout.unpack(x, fixed);
        const bool series = std::abs(m.bx) + std::abs(m.by) <= 0.1;
        PairSums t;
        if (layout.tilt)
            t = layout.range ? accumulate_as<true, true>(p, m, huber_m, with_jacobian, series)
                             : accumulate_as<true, false>(p, m, huber_m, with_jacobian, series);
        else
            t = layout.range ? accumulate_as<false, true>(p, m, huber_m, with_jacobian, series)
                             : accumulate_as<false, false>(p, m, huber_m, with_jacobian, series);
        out.cost = t.cost;
        out.residuals = static_cast<Eigen::Index>(p.size()) * (layout.range ? 2 : 1);
        if (with_jacobian) {
            for (int a = 0; a < 5; ++a) {
                const int ca = layout.column(a);
                if (ca < 0) continue;
                out.jtr(ca) = t.g[a];
                for (int b = a; b < 5; ++b) {
                    const int cb = layout.column(b);
                    if (cb < 0) continue;
                    out.jtj(ca, cb) = out.jtj(cb, ca) = t.h[a][b];
                }
            }
        }
        return p.size() > 0;
    };
}

/// RMS of the raw f over the pairs at `m` (its δρ included), and of g − 2h.
struct PairRms {
    double f_m = 0.0;
    double sum_m = 0.0;
};
PairRms pair_rms(const PairArrays& p, const PairModel& m) {
    const double ca = std::cos(m.alpha_rad), sa = std::sin(m.alpha_rad);
    const double two_delta = 2.0 * (m.drho_m - p.base_drho_m);
    double sum_f = 0.0, sum_g = 0.0;
    for (std::size_t i = 0; i < p.size(); ++i) {
        double c = ca, s = sa;
        effective_sincos(m, ca, sa, p.cos_pan[i], p.sin_pan[i], c, s);
        const std::uint16_t k = p.step[i];
        const double f = c * p.a[i] + s * (p.b[i] + two_delta * p.sin_theta[k]);
        const double g = c * (p.c[i] + two_delta * p.cos_theta[k]) + s * p.d[i] - 2.0 * m.height_m;
        sum_f += f * f;
        sum_g += g * g;
    }
    if (p.size() == 0) return {};
    const double n = static_cast<double>(p.size());
    return {std::sqrt(sum_f / n), std::sqrt(sum_g / n)};
}

/// (M⁻¹)ᵢᵢ·Mᵢᵢ over the leading `size` × `size` block of M: the factor by which the variance of
/// parameter i grows because the block's others are free. +∞ when the block is singular to
/// rounding: a pseudo-inverse would report a dependent parameter as perfectly known.
double variance_inflation(const Eigen::MatrixXd& m, Eigen::Index size, Eigen::Index i) {
    constexpr double kInf = std::numeric_limits<double>::infinity();
    const Eigen::MatrixXd block = m.topLeftCorner(size, size);
    const Eigen::VectorXd diag = block.diagonal();
    if (!(diag.array() > 0.0).all() || !block.allFinite()) return kInf;
    const Eigen::VectorXd scale = diag.cwiseSqrt().cwiseInverse();
    const Eigen::MatrixXd corr = scale.asDiagonal() * block * scale.asDiagonal();
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(corr);
    if (eig.info() != Eigen::Success || !(eig.eigenvalues().minCoeff() > 1e-13 * static_cast<double>(size)))
        return kInf;
    const Eigen::VectorXd row = eig.eigenvectors().row(i).transpose();
    return row.cwiseAbs2().cwiseQuotient(eig.eigenvalues()).sum();
}

std::string too_few_pairs(const PairArrays& p, const BiasOptions& o) {
    return "too few ceiling pairs: " + std::to_string(p.size()) + " of " + std::to_string(p.candidates) +
           " candidate pairs in the window passed the ceiling gate (need " + std::to_string(o.min_pairs) +
           "); is there a flat ceiling within " + std::to_string(o.max_range_m) + " m above the rig?";
}

std::string sums_singular(const BiasOptions& o) {
    return "δρ is unobservable together with the ceiling height: the angle window " +
           std::to_string(o.min_abs_theta_deg) + "°.." + std::to_string(o.max_abs_theta_deg) +
           "° holds too little variation of cos θ to separate them; widen the window or turn fit_range_offset off";
}

constexpr std::string_view kClosedFormSingular =
    "the closed-form start is singular: the pairs cannot separate α from the ceiling tilt";

/// How far apart two models are, as an angle (δρ counted at a 4 m ceiling).
double moved(const PairModel& a, const PairModel& b) {
    return std::max({std::abs(a.alpha_rad - b.alpha_rad), std::abs(a.bx - b.bx), std::abs(a.by - b.by),
                     std::abs(a.drho_m - b.drho_m) / 4.0});
}

/// One estimator run on a set of scans: its inputs, the pairs it keeps, the estimate it fills.
struct BiasRun {
    const Sweep& sweep;
    std::span<const Eigen::Index> scans;
    const BiasOptions& o;
    const Window& w;
    Scratch& scratch;
    PairArrays& pairs;
    BiasEstimate& e;
    Unknowns layout;
    /// Below this change of the angle the ceiling gate selects nearly the same pairs (a tenth of
    /// the gate at 4 m), so there is nothing to re-extract; likewise a change of δρ below a tenth
    /// of the gate.
    double regate_rad;

    /// The pairs the gate around `model` passes, from `from`.
    void extract(std::span<const Eigen::Index> from, const PairModel& model) {
        extract_arrays(sweep, from, model, o, w, scratch, pairs);
        e.pairs_used = static_cast<int>(pairs.size());
        e.pairs_rejected = static_cast<int>(pairs.candidates - static_cast<Eigen::Index>(pairs.size()));
    }
    /// The closed form on the current pairs: the angle (and lean) at the pairs' δρ.
    [[nodiscard]] std::optional<PairModel> closed_form(const PairModel& at) const {
        std::optional<PairModel> next = closed_form_angle(pairs, layout.tilt, 0.0);
        if (!next) return next;
        next->drho_m = pairs.base_drho_m;
        next->height_m = at.height_m;
        return next;
    }
};

/// Gate and closed form until the gate's angle is settled. From a far start (a 5° bias seen from
/// 0) the first passes run on every 4th scan: they only have to bring the gate's angle within
/// regate_rad, and a quarter of the pairs does that.
Result<PairModel> settle_gate(BiasRun& run, PairModel model, bool coarse_first) {
    constexpr int kMaxGatePasses = 8;
    std::vector<Eigen::Index> coarse;
    if (coarse_first && run.scans.size() >= 40) {
        coarse.reserve(run.scans.size() / 4 + 1);
        for (std::size_t i = 0; i < run.scans.size(); i += 4) coarse.push_back(run.scans[i]);
    }
    bool use_coarse = !coarse.empty();
    for (int pass = 0;; ++pass) {
        run.extract(use_coarse ? std::span<const Eigen::Index>(coarse) : run.scans, model);
        if (static_cast<int>(run.pairs.size()) < run.o.min_pairs || run.pairs.size() < 4) {
            if (use_coarse) {  // the full set decides whether there are too few
                use_coarse = false;
                continue;
            }
            return fail(too_few_pairs(run.pairs, run.o));
        }
        const std::optional<PairModel> next = run.closed_form(model);
        if (!next) {
            if (use_coarse) {
                use_coarse = false;
                continue;
            }
            return fail(std::string(kClosedFormSingular));
        }
        const bool settled = moved(*next, model) < run.regate_rad;
        model = *next;
        if (settled && use_coarse) {
            use_coarse = false;  // settled on the subsample: one full extraction at its angle
            continue;
        }
        if (settled) break;
        // Clutter at the gate's edge can make the pair set flip between passes; the robust LM
        // and the validation deal with what is left.
        if (pass + 1 >= kMaxGatePasses) {
            if (!use_coarse) break;
            use_coarse = false;
        }
    }
    return model;
}

/// δρ and h from the sums at the settled angle, then the angle again with δρ's term in f (it
/// moves α by ≈ Δ·sin α·cos θ / h): the LM's start.
Result<PairModel> range_start(const BiasRun& run, const PairModel& model) {
    const std::optional<SumFit> sums = closed_form_sums(run.pairs, model, true);
    if (!sums) return fail(sums_singular(run.o));
    const std::optional<PairModel> angle =
        closed_form_angle(run.pairs, run.layout.tilt, sums->drho_m - run.pairs.base_drho_m);
    if (!angle) return fail(std::string(kClosedFormSingular));
    PairModel start = *angle;
    start.drho_m = sums->drho_m;
    start.height_m = sums->height_m;
    return start;
}

/// LM on the settled pairs; once more (re-gated at its angle and δρ) if it moved them. `model`
/// moves to the solution.
Result<LmResult> solve_pairs(BiasRun& run, PairModel& model) {
    LmResult lm;
    for (int round = 0; round < 2; ++round) {
        lm = levenberg_marquardt(pair_problem(run.pairs, run.o.huber_m, run.layout, model), run.layout.pack(model),
                                 run.o.lm);
        run.e.iterations += lm.iterations;
        if (!lm.converged()) return fail("LM did not converge (" + std::string(to_string(lm.stop)) + ")");
        const PairModel solved = run.layout.unpack(lm.x, model);
        const bool settled = moved(solved, model) < run.regate_rad;
        model = solved;
        if (settled) break;
        run.extract(run.scans, model);
        if (static_cast<int>(run.pairs.size()) < run.o.min_pairs) return fail(too_few_pairs(run.pairs, run.o));
    }
    return lm;
}

/// The estimate at `model` with its σ from the LM's covariance.
void report_estimate(const BiasRun& run, const PairModel& model, const LmResult& lm) {
    BiasEstimate& e = run.e;
    const Unknowns& layout = run.layout;
    e.alpha_rad = model.alpha_rad;
    const Eigen::MatrixXd cov = lm.covariance();
    e.alpha_sigma_rad = std::sqrt(std::max(cov(0, 0), 0.0));
    e.alpha_variance_inflation = layout.tilt ? variance_inflation(lm.jtj, 3, 0) : 1.0;
    if (layout.tilt) {
        e.ceiling_tilt_rad = std::hypot(model.bx, model.by);
        e.ceiling_tilt_azimuth_rad = std::atan2(model.by, model.bx);
        if (e.ceiling_tilt_rad > 0.0) {
            const Eigen::Vector2d dbeta(model.bx / e.ceiling_tilt_rad, model.by / e.ceiling_tilt_rad);
            e.ceiling_tilt_sigma_rad = std::sqrt(std::max(0.0, dbeta.dot(cov.block<2, 2>(1, 1) * dbeta)));
        }
    }
    e.range_offset_fitted = layout.range;
    e.range_offset_m = model.drho_m;
    if (layout.range) {
        const Eigen::Index i = layout.drho_index();
        e.range_offset_sigma_m = std::sqrt(std::max(cov(i, i), 0.0));
        e.ceiling_height_m = model.height_m;
        e.ceiling_height_sigma_m = std::sqrt(std::max(cov(i + 1, i + 1), 0.0));
        e.range_offset_variance_inflation = variance_inflation(lm.jtj, layout.size(), i);
    } else if (const std::optional<SumFit> h = closed_form_sums(run.pairs, model, false)) {
        e.ceiling_height_m = h->height_m;
        e.ceiling_height_sigma_m = h->height_sigma_m;
    }
    const PairRms rms = pair_rms(run.pairs, model);
    e.rms_f_m = rms.f_m;
    if (layout.range) e.rms_sum_m = rms.sum_m;
}

/// Checks that the variances of a reported estimate are not inflated beyond the options' limits.
Result<> check_inflation(const BiasEstimate& e, const BiasOptions& o) {
    if (!(e.alpha_variance_inflation <= o.max_variance_inflation))
        return fail("α is unobservable together with the ceiling tilt: the scans' pan range inflates its variance " +
                    std::to_string(e.alpha_variance_inflation) + "-fold (limit " +
                    std::to_string(o.max_variance_inflation) + "); sweep further or turn fit_ceiling_tilt off");
    if (!(e.range_offset_variance_inflation <= o.max_range_offset_variance_inflation))
        return fail(sums_singular(o) + " (its variance is inflated " + std::to_string(e.range_offset_variance_inflation) +
                    "-fold, limit " + std::to_string(o.max_range_offset_variance_inflation) + ")");
    return {};
}

/// The estimator on `scans` (inputs already checked). Keeps the final pairs in `pairs`, and in
/// `gate_model` (when given) the model the gate passes settled at, before δρ is fitted.
BiasEstimate estimate_impl(const Sweep& sweep, std::span<const Eigen::Index> scans, const BiasOptions& o,
                           const Window& w, PairModel start, bool coarse_first, Scratch& scratch,
                           PairArrays& pairs, PairModel* gate_model = nullptr) {
    BiasEstimate e;
    BiasRun run{sweep, scans, o, w, scratch, pairs, e, Unknowns{o.fit_ceiling_tilt, o.fit_range_offset},
                0.1 * o.ceiling_gate_m / 4.0};
    // The gate passes run at the given δρ, as the paper's estimator does; δρ is fitted after
    // them, from settled pairs. The order matters under clutter within the gate: the sums take
    // a low panel over part of the window for a range offset of decimetres, and a gate placed
    // with that δρ would keep the clutter and cut the ceiling. The validation's recomputes
    // (tighter gates from the gate model) remove such clutter as they did without δρ.
    start.drho_m = o.range_offset_m;
    Result<PairModel> model = settle_gate(run, start, coarse_first);
    if (model && gate_model) *gate_model = *model;
    if (model && run.layout.range) model = range_start(run, *model);
    if (!model) {
        e.failure = model.error().message;
        return e;
    }
    const Result<LmResult> lm = solve_pairs(run, *model);
    if (!lm) {
        e.failure = lm.error().message;
        return e;
    }
    report_estimate(run, *model, *lm);
    if (Result<> ok = check_inflation(e, o); !ok) {
        e.failure = ok.error().message;
        return e;
    }
    e.ok = std::isfinite(e.alpha_rad) && std::isfinite(e.alpha_sigma_rad) && std::isfinite(e.range_offset_m) &&
           std::isfinite(e.range_offset_sigma_m);
    if (!e.ok) e.failure = "the estimate is not finite";
    return e;
}

Result<> check_scans(const Sweep& sweep, std::span<const Eigen::Index> scans) {
    if (scans.empty()) return fail("no scans to estimate from");
    for (const Eigen::Index s : scans)
        if (s < 0 || s >= sweep.scan_count())
            return fail("scan index " + std::to_string(s) + " is outside the sweep's " +
                        std::to_string(sweep.scan_count()) + " scans");
    return {};
}

/// The checks every entry point makes, in order: the options, the sweep, the scans (when given);
/// then the angle window of the sweep's geometry.
Result<Window> checked_window(const Sweep& sweep, std::optional<std::span<const Eigen::Index>> scans,
                              const BiasOptions& o) {
    if (Result<> ok = check_options(o); !ok) return tl::unexpected(ok.error());
    if (sweep.scan_count() == 0) return fail("empty sweep: no scans");
    if (auto checked = sweep.check(); !checked) return fail("invalid sweep: " + checked.error().message);
    if (scans)
        if (Result<> ok = check_scans(sweep, *scans); !ok) return tl::unexpected(ok.error());
    return window_of(sweep.geometry, o);
}

PairModel model_of(const BiasEstimate& e) {
    return PairModel{e.alpha_rad, e.ceiling_tilt_rad * std::cos(e.ceiling_tilt_azimuth_rad),
                     e.ceiling_tilt_rad * std::sin(e.ceiling_tilt_azimuth_rad), e.range_offset_m, e.ceiling_height_m};
}

}  // namespace

double pair_residual(const RayPair& p, double alpha_rad) noexcept {
    return p.d1_m * std::cos(p.theta_rad - alpha_rad) - p.d2_m * std::cos(p.theta_rad + alpha_rad);
}

double pair_residual_derivative(const RayPair& p, double alpha_rad) noexcept {
    return p.d1_m * std::sin(p.theta_rad - alpha_rad) + p.d2_m * std::sin(p.theta_rad + alpha_rad);
}

std::vector<RayPair> extract_ceiling_pairs(const Sweep& sweep, std::span<const Eigen::Index> scans, double alpha_rad,
                                           const BiasOptions& options) {
    std::vector<RayPair> out;
    const Result<Window> w = checked_window(sweep, scans, options);
    if (!w) return out;
    Scratch scratch;
    (void)extract(sweep, scans, PairModel{alpha_rad, 0.0, 0.0, options.range_offset_m, 0.0}, options, *w, scratch,
                  [&](Eigen::Index s, double theta, double, double, double d1, double d2, double, double,
                      double pan_offset_rad, double pan_centre_rad, std::size_t) {
                      out.push_back(RayPair{s, theta, d1, d2, pan_centre_rad + pan_offset_rad});
                  });
    return out;
}

bool detail::visit_ceiling_pairs(const Sweep& sweep, double alpha_rad, double range_offset_m, const BiasOptions& options,
                                 const std::function<void(const PairTerms&)>& visit) {
    const Result<Window> w = window_of(sweep.geometry, options);
    if (!w) return false;
    const std::vector<Eigen::Index> scans = all_scans(sweep);
    Scratch scratch;
    (void)extract(sweep, scans, PairModel{alpha_rad, 0.0, 0.0, range_offset_m, 0.0}, options, *w, scratch,
                  [&](Eigen::Index s, double, double cos_theta, double sin_theta, double d1, double d2, double c1,
                      double c2, double pan_offset_rad, double pan_centre_rad, std::size_t) {
                      visit(detail::PairTerms{s, (d1 - d2) * cos_theta, (d1 + d2) * sin_theta, 1.0 / (c1 * c1 + c2 * c2),
                                              pan_centre_rad + pan_offset_rad});
                  });
    return true;
}

BiasEstimate estimate_bias(const Sweep& sweep, std::span<const Eigen::Index> scans, const BiasOptions& options) {
    const Result<Window> w = checked_window(sweep, scans, options);
    if (!w) {
        BiasEstimate e;
        e.failure = w.error().message;
        return e;
    }
    Scratch scratch;
    PairArrays pairs;
    return estimate_impl(sweep, scans, options, *w, PairModel{options.initial_alpha_rad, 0.0, 0.0, options.range_offset_m, 0.0},
                         true, scratch, pairs);
}

namespace {
/// A sweep during which α changed is not one sweep's estimate of anything: fail it, saying where.
/// A change also explains a failed validation better than the validation does, so it is tested
/// whenever scan_front gave an estimate.
void reject_mixed_sweep(const Sweep& sweep, const BiasOptions& options, BiasResult& r) {
    if (!r.front.ok) return;
    // At the gates a validated estimate settled on: clutter that the recomputes gated out would
    // look like α changing over the scans that see it. Gates tightened around an α that failed
    // validation settled on nothing, and would cut the scans on the other side of a change.
    BiasOptions settled = options;
    for (int i = 0; r.ok && i < r.recomputes; ++i) {
        settled.ceiling_gate_m *= 0.5;
        settled.huber_m *= 0.5;
    }
    r.change = detail::test_bias_change_checked(sweep, r.front.alpha_rad, r.front.range_offset_m, settled, options.change);
    if (!r.change.detected) return;
    const BiasChange& c = r.change;
    char text[256];
    std::snprintf(text, sizeof text,
                  "mixed sweep: α changed by %+.4f° ± %.4f° (t = %.1f > %.1f) at pan %.1f° (scan %lld, %.0f%% into "
                  "the sweep)",
                  units::rad_to_deg(c.step_rad), units::rad_to_deg(c.step_sigma_rad), c.max_t,
                  options.change.t_threshold, std::fmod(units::rad_to_deg(c.change_pan_rad) + 360.0 * 64.0, 360.0),
                  static_cast<long long>(c.change_scan), 100.0 * c.change_fraction);
    r.failure = r.ok ? std::string(text) : std::string(text) + "; " + r.failure;
    r.ok = false;
}

BiasResult estimate_and_validate(const Sweep& sweep, const BiasOptions& options) {
    BiasResult r;
    const Result<Window> window = checked_window(sweep, std::nullopt, options);
    if (!window) {
        r.failure = window.error().message;
        return r;
    }
    const Window& w = *window;
    const SweepHalves halves = separate(sweep);
    const double travel_deg = units::rad_to_deg(halves.travel_rad);
    Scratch scratch;
    // One pair buffer for both halves: the front's pairs are done with once it is estimated, and
    // the followed half's stay for E2.
    PairArrays pairs;
    PairModel front_gate;
    BiasOptions o = options;
    const auto validation_failure = [&] {
        return "validation failed: on scan_followed α_front adds a line error of " +
               std::to_string(r.e2_excess_m * 1000.0) + " mm (E2 " + std::to_string(r.e2_m * 1000.0) + " mm) > ε " +
               std::to_string(options.epsilon_m * 1000.0) + " mm after " + std::to_string(r.recomputes) +
               " recomputes; α_front − α_followed = " + std::to_string(units::rad_to_deg(r.alpha_front_minus_followed_rad)) +
               "° (a ceiling that is not flat, or tilted with fit_ceiling_tilt off)";
    };
    for (r.recomputes = 0;; ++r.recomputes) {
        // A recompute starts where the previous attempt's gate passes settled: a tight gate is
        // only meaningful near that (and not at its fitted δρ, see estimate_impl).
        const bool first = r.recomputes == 0;
        const PairModel start = first ? PairModel{o.initial_alpha_rad, 0.0, 0.0, o.range_offset_m, 0.0} : front_gate;
        BiasEstimate front = estimate_impl(sweep, halves.front, o, w, start, first, scratch, pairs, &front_gate);
        front.recomputes = r.recomputes;
        if (!front.ok) {
            if (first) {
                r.front = front;
                r.failure = "scan_front: " + front.failure;
            } else {  // keep the last complete attempt's figures; say what the recompute hit
                r.recomputes -= 1;
                r.failure = validation_failure() + "; recompute " + std::to_string(r.recomputes + 1) +
                            " (ceiling gate " + std::to_string(o.ceiling_gate_m) + " m) failed on scan_front: " +
                            front.failure;
            }
            return r;
        }
        r.front = front;
        if (halves.followed.empty()) {
            r.failure = "scan_followed is empty: the sweep covers only " + std::to_string(travel_deg) +
                        "° of pan, and Algorithm 1 validates on the second 180°";
            return r;
        }
        // The followed half starts at the front's solution (one gate pass instead of two) and
        // re-gates at its own.
        r.followed = estimate_impl(sweep, halves.followed, o, w, front_gate, false, scratch, pairs);
        r.followed.recomputes = r.recomputes;
        if (!r.followed.ok) {
            r.failure = "scan_followed (validation): " + r.followed.failure;
            return r;
        }
        r.alpha_front_minus_followed_rad = r.front.alpha_rad - r.followed.alpha_rad;
        r.range_offset_front_minus_followed_m = r.front.range_offset_m - r.followed.range_offset_m;
        // E2 on the followed half's own pairs (selected at its own α and δρ, so the pair set does
        // not depend on the hypothesis under test), at the front's α, tilt and δρ.
        r.e2_m = pair_rms(pairs, model_of(r.front)).f_m;
        r.e2_excess_m = std::sqrt(std::max(0.0, r.e2_m * r.e2_m - r.followed.rms_f_m * r.followed.rms_f_m));
        if (r.e2_excess_m <= o.epsilon_m) break;
        if (r.recomputes >= o.max_recomputes) {
            r.failure = validation_failure();
            return r;
        }
        o.ceiling_gate_m *= 0.5;
        o.huber_m *= 0.5;
    }
    r.ok = true;
    r.alpha_rad = r.front.alpha_rad;
    r.alpha_sigma_rad = r.front.alpha_sigma_rad;
    r.range_offset_m = r.front.range_offset_m;
    r.range_offset_sigma_m = r.front.range_offset_sigma_m;
    return r;
}
}  // namespace

BiasResult find_bias_angle(const Sweep& sweep, const BiasOptions& options) {
    BiasResult r = estimate_and_validate(sweep, options);
    if (options.detect_change) reject_mixed_sweep(sweep, options, r);
    return r;
}

}  // namespace r2d::calib
