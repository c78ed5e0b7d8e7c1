#include "r2d/calib/bias_change.hpp"

#include "bias_pairs.hpp"

#include <Eigen/Cholesky>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

namespace r2d::calib {

namespace {

/// One scan's own α, from its ceiling pairs alone.
struct ScanAlpha {
    Eigen::Index scan = 0;
    double pan_rad = 0.0;
    double alpha_rad = 0.0;
    double information = 0.0;   ///< Σ w·(∂f/∂α)², w the pair's noise normalisation (per unit σ²)
    double residual_ss = 0.0;   ///< Σ w·f² at alpha_rad
    int pairs = 0;
};

/// Huber-robust least squares of one scan's pairs, as the estimator weighs them (huber_m on the
/// noise-normalised residual). Σ w·f(a)² is the quadratic form of (cos a, sin a) in
/// M = Σ w·[A², AB; AB, B²], smallest at 2a = atan2(−2·M_AB, M_BB − M_AA); a few reweightings.
ScanAlpha scan_alpha(const std::vector<detail::PairTerms>& terms, double alpha_rad, double huber_m) {
    ScanAlpha s;
    s.scan = terms.front().scan;
    s.pairs = static_cast<int>(terms.size());
    double pan_sum = 0.0;
    for (const detail::PairTerms& t : terms) pan_sum += t.pan_rad;
    s.pan_rad = pan_sum / static_cast<double>(terms.size());
    double a = alpha_rad;
    double m_aa = 0.0, m_ab = 0.0, m_bb = 0.0;
    for (int pass = 0; pass < 3; ++pass) {
        const double c = std::cos(a), sn = std::sin(a);
        m_aa = m_ab = m_bb = 0.0;
        for (const detail::PairTerms& t : terms) {
            double w = t.w;
            const double normalised = std::abs(t.a * c + t.b * sn) * std::sqrt(t.w);
            if (normalised > huber_m) w *= huber_m / normalised;
            m_aa += w * t.a * t.a;
            m_ab += w * t.a * t.b;
            m_bb += w * t.b * t.b;
        }
        a = 0.5 * std::atan2(-2.0 * m_ab, m_bb - m_aa);
    }
    const double c = std::cos(a), sn = std::sin(a);
    s.alpha_rad = a;
    s.information = sn * sn * m_aa - 2.0 * sn * c * m_ab + c * c * m_bb;  // Σ w·(∂f/∂a)²
    s.residual_ss = c * c * m_aa + 2.0 * c * sn * m_ab + sn * sn * m_bb;  // Σ w·f²
    return s;
}

/// Each scan's own α from the sweep's ceiling pairs, streamed scan by scan; false without a window.
bool scan_alphas(const Sweep& sweep, double alpha_rad, double range_offset_m, const BiasOptions& o, int min_pairs,
                 std::vector<ScanAlpha>& out) {
    std::vector<detail::PairTerms> scan;
    const auto finish_scan = [&] {
        if (static_cast<int>(scan.size()) >= min_pairs) {
            ScanAlpha s = scan_alpha(scan, alpha_rad, o.huber_m);
            if (s.information > 0.0 && std::isfinite(s.alpha_rad)) out.push_back(s);
        }
        scan.clear();
    };
    const bool ok = detail::visit_ceiling_pairs(sweep, alpha_rad, range_offset_m, o, [&](const detail::PairTerms& t) {
        if (!scan.empty() && t.scan != scan.front().scan) finish_scan();
        scan.push_back(t);
    });
    finish_scan();
    return ok;
}

/// The step scan: every change point's t from suffix sums of the weighted regressors.
struct StepScan {
    std::size_t best = 0;
    double best_t = 0.0;
    double step = 0.0;
    double step_sigma = 0.0;
    double chi2 = 0.0;   ///< Σ W·e² under the no-change model
};

StepScan scan_steps(const std::vector<ScanAlpha>& scans, double sigma2, bool lean, int min_side) {
    const std::size_t n = scans.size();
    const Eigen::Index p = lean ? 3 : 1;
    Eigen::MatrixXd x(static_cast<Eigen::Index>(n), p);
    Eigen::VectorXd m(static_cast<Eigen::Index>(n));
    Eigen::VectorXd w(static_cast<Eigen::Index>(n));
    for (std::size_t j = 0; j < n; ++j) {
        const auto r = static_cast<Eigen::Index>(j);
        x(r, 0) = 1.0;
        if (lean) {
            x(r, 1) = std::cos(scans[j].pan_rad);
            x(r, 2) = std::sin(scans[j].pan_rad);
        }
        m(r) = scans[j].alpha_rad;
        w(r) = scans[j].information / sigma2;
    }
    const Eigen::MatrixXd xtw = x.transpose() * w.asDiagonal();
    const Eigen::LDLT<Eigen::MatrixXd> normal(xtw * x);
    const Eigen::VectorXd e = m - x * normal.solve(xtw * m);
    StepScan out;
    out.chi2 = (w.array() * e.array().square()).sum();
    // Suffix sums over j ≥ k: Σ W, Σ W·x_j, Σ W·e_j.
    double sum_w = 0.0;
    double sum_we = 0.0;
    Eigen::VectorXd sum_wx = Eigen::VectorXd::Zero(p);
    for (std::size_t k = n; k-- > 1;) {
        const auto r = static_cast<Eigen::Index>(k);
        sum_w += w(r);
        sum_we += w(r) * e(r);
        sum_wx += w(r) * x.row(r).transpose();
        if (k < static_cast<std::size_t>(min_side) || n - k < static_cast<std::size_t>(min_side)) continue;
        const double v = sum_w - sum_wx.dot(normal.solve(sum_wx));
        if (!(v > 0.0)) continue;
        const double t = sum_we / std::sqrt(v);
        if (std::abs(t) > std::abs(out.best_t)) {
            out.best = k;
            out.best_t = t;
            out.step = sum_we / v;
            out.step_sigma = 1.0 / std::sqrt(v);
        }
    }
    return out;
}

}  // namespace

BiasChange detail::test_bias_change_checked(const Sweep& sweep, double alpha_rad, double range_offset_m,
                                            const BiasOptions& options, const BiasChangeOptions& change) {
    BiasChange c;
    const BiasOptions& o = options;  // the estimator's gates and lean model
    std::vector<ScanAlpha> per_scan;
    if (!scan_alphas(sweep, alpha_rad, range_offset_m, o, change.min_pairs_per_scan, per_scan)) {
        c.failure = "the change test has no angle window: the options or the scan geometry are invalid";
        return c;
    }
    c.scans_used = static_cast<int>(per_scan.size());
    const int lean_terms = o.fit_ceiling_tilt ? 3 : 1;
    if (c.scans_used < 2 * change.min_scans_each_side || c.scans_used <= lean_terms + 1) {
        c.failure = "the change test needs " + std::to_string(2 * change.min_scans_each_side) +
                    " scans with ceiling pairs, the sweep has " + std::to_string(c.scans_used);
        return c;
    }
    double residual_ss = 0.0;
    for (const ScanAlpha& s : per_scan) {
        residual_ss += s.residual_ss;
        c.pairs_used += s.pairs;
    }
    const double dof_within = static_cast<double>(c.pairs_used - c.scans_used);
    if (!(dof_within > 0.0) || !(residual_ss > 0.0)) {
        c.failure = "the change test has no residual scatter within scans to scale by";
        return c;
    }
    const double sigma2 = residual_ss / dof_within;
    c.within_scan_sigma_m = std::sqrt(sigma2);
    const StepScan steps = scan_steps(per_scan, sigma2, o.fit_ceiling_tilt, change.min_scans_each_side);
    if (steps.step_sigma == 0.0) {
        c.failure = "the change test found no change point with information on both sides";
        return c;
    }
    c.evaluated = true;
    const double dof_between = static_cast<double>(c.scans_used - lean_terms - 1);
    c.between_scan_chi2 = std::max(0.0, steps.chi2 - steps.best_t * steps.best_t) / dof_between;
    const double scale = std::sqrt(std::max(1.0, c.between_scan_chi2));
    c.max_t = std::abs(steps.best_t) / scale;
    c.change_scan = per_scan[steps.best].scan;
    c.change_pan_rad = per_scan[steps.best].pan_rad;
    c.change_fraction = static_cast<double>(steps.best) / static_cast<double>(per_scan.size());
    c.step_rad = steps.step;
    c.step_sigma_rad = steps.step_sigma * scale;
    c.detected = c.max_t > change.t_threshold;
    return c;
}

BiasChange test_bias_change(const Sweep& sweep, double alpha_rad, double range_offset_m, const BiasOptions& options,
                            const BiasChangeOptions& change) {
    if (const auto checked = sweep.check(); !checked) {
        BiasChange c;
        c.failure = "invalid sweep: " + checked.error().message;
        return c;
    }
    return detail::test_bias_change_checked(sweep, alpha_rad, range_offset_m, options, change);
}

}  // namespace r2d::calib
