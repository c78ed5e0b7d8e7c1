#include "r2d/ptu_d48e/pan_model.hpp"

#include "r2d/common/units.hpp"

#include <Eigen/Cholesky>

#include <algorithm>
#include <cmath>
#include <vector>

namespace r2d::ptu_d48e {

namespace {
using units::kPi;
constexpr double kTwoPi = 2.0 * kPi;
}  // namespace

double wrap_pi(double rad) noexcept {
    if (!std::isfinite(rad)) return rad;
    double r = std::fmod(rad + kPi, kTwoPi);
    if (r <= 0.0) r += kTwoPi;
    return r - kPi;
}

PanModel::PanModel(PanModelOptions options) : options_(options) {
    options_.degree = std::clamp(options_.degree, 1, 2);
    options_.fit_samples = std::max<std::size_t>(options_.fit_samples, static_cast<std::size_t>(options_.degree) + 1);
    options_.history_samples = std::max(options_.history_samples, options_.fit_samples);
    if (!(options_.rad_per_count > 0.0) || !std::isfinite(options_.rad_per_count))
        options_.rad_per_count = PanModelOptions{}.rad_per_count;
    if (options_.count_modulus < 0) options_.count_modulus = 0;
    if (!(options_.count_sigma >= 0.0)) options_.count_sigma = PanModelOptions{}.count_sigma;
}

void PanModel::clear() noexcept { history_.clear(); }

PanModel::AddResult PanModel::add(const PanSample& s) {
    const double sigma_s = static_cast<double>(std::max<std::int64_t>(s.stamp_halfwidth_ns, 0)) / std::sqrt(3.0) * 1e-9;
    AddResult result = AddResult::added;
    if (!history_.empty()) {
        const Point& last = history_.back();
        if (s.host_ns <= last.host_ns) return AddResult::rejected;
        if (s.host_ns - last.host_ns > options_.max_gap_ns) {
            history_.clear();
            result = AddResult::restarted;
        }
    }
    if (history_.empty()) {
        history_.push_back({s.host_ns, static_cast<double>(s.counts) * options_.rad_per_count, sigma_s});
        last_counts_ = s.counts;
        return result;
    }
    std::int64_t delta = s.counts - last_counts_;
    if (options_.count_modulus > 0) {
        // A wrap of the wire count: take the representative nearest zero.
        const std::int64_t m = options_.count_modulus;
        delta %= m;
        if (delta > m / 2) delta -= m;
        else if (delta < -(m / 2)) delta += m;
    }
    // Whole-turn wraps (+-180 deg, modulo one revolution): the nearest angle.
    const double step_rad = wrap_pi(static_cast<double>(delta) * options_.rad_per_count);
    history_.push_back({s.host_ns, history_.back().unwrapped_rad + step_rad, sigma_s});
    last_counts_ = s.counts;
    while (history_.size() > options_.history_samples) history_.pop_front();
    return result;
}

std::optional<PanEstimate> PanModel::at(std::int64_t host_ns) const {
    const std::size_t n_all = history_.size();
    if (n_all < 2) return std::nullopt;
    const std::int64_t oldest = history_.front().host_ns, newest = history_.back().host_ns;
    if (host_ns < oldest - options_.max_extrapolation_ns || host_ns > newest + options_.max_extrapolation_ns)
        return std::nullopt;

    // The fit_samples points nearest to host_ns: start at the insertion point, grow towards the
    // nearer neighbour.
    const std::size_t want = std::min(options_.fit_samples, n_all);
    auto it = std::lower_bound(history_.begin(), history_.end(), host_ns,
                               [](const Point& p, std::int64_t t) { return p.host_ns < t; });
    std::size_t hi = static_cast<std::size_t>(it - history_.begin());  // first index >= t
    std::size_t lo = hi;                                                // window [lo, hi)
    while (hi - lo < want) {
        if (lo == 0) ++hi;
        else if (hi == n_all) --lo;
        else if (host_ns - history_[lo - 1].host_ns <= history_[hi].host_ns - host_ns) --lo;
        else ++hi;
    }
    const std::size_t n = hi - lo;
    const int degree = std::min<int>(options_.degree, static_cast<int>(n) - 1);
    const int p = degree + 1;

    // Times relative to the asked instant, so the estimate is the constant term.
    const double y0 = history_[lo].unwrapped_rad;
    const double span_s = static_cast<double>(history_[hi - 1].host_ns - history_[lo].host_ns) * 1e-9;
    const double rate_guess = span_s > 0.0 ? (history_[hi - 1].unwrapped_rad - y0) / span_s : 0.0;
    const double var_count = options_.count_sigma * options_.rad_per_count * options_.count_sigma * options_.rad_per_count;

    Eigen::MatrixXd normal = Eigen::MatrixXd::Zero(p, p);
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(p);
    std::vector<double> xs(n), ys(n), ws(n);
    double mean_stamp_sigma_s = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
        const Point& pt = history_[lo + i];
        const double x = static_cast<double>(pt.host_ns - host_ns) * 1e-9;
        const double y = pt.unwrapped_rad - y0;
        const double var = var_count + rate_guess * rate_guess * pt.stamp_sigma_s * pt.stamp_sigma_s;
        const double w = 1.0 / std::max(var, 1e-30);
        xs[i] = x;
        ys[i] = y;
        ws[i] = w;
        mean_stamp_sigma_s += pt.stamp_sigma_s;
        double basis[3] = {1.0, x, x * x};
        for (int a = 0; a < p; ++a) {
            rhs(a) += w * basis[a] * y;
            for (int b = 0; b < p; ++b) normal(a, b) += w * basis[a] * basis[b];
        }
    }
    mean_stamp_sigma_s /= static_cast<double>(n);

    const Eigen::LDLT<Eigen::MatrixXd> ldlt(normal);
    if (ldlt.info() != Eigen::Success) return std::nullopt;
    const Eigen::VectorXd coef = ldlt.solve(rhs);
    Eigen::MatrixXd cov = ldlt.solve(Eigen::MatrixXd::Identity(p, p));
    if (!coef.allFinite() || !cov.allFinite()) return std::nullopt;

    // Residuals larger than the a-priori noise (a speed change inside the window, jitter) widen
    // the covariance; smaller ones never narrow it below the a-priori level.
    if (static_cast<int>(n) > p) {
        double chi2 = 0.0;
        for (std::size_t i = 0; i < n; ++i) {
            double fit = coef(0) + coef(1) * xs[i];
            if (p == 3) fit += coef(2) * xs[i] * xs[i];
            const double r = ys[i] - fit;
            chi2 += ws[i] * r * r;
        }
        const double reduced = chi2 / static_cast<double>(static_cast<int>(n) - p);
        if (reduced > 1.0) cov *= reduced;
    }

    PanEstimate e;
    e.unwrapped_rad = y0 + coef(0);
    e.angle_rad = wrap_pi(e.unwrapped_rad);
    e.rate_rad_per_s = coef(1);
    e.rate_sigma_rad_per_s = std::sqrt(std::max(cov(1, 1), 0.0));
    const double systematic = e.rate_rad_per_s * mean_stamp_sigma_s;
    e.sigma_rad = std::sqrt(std::max(cov(0, 0), 0.0) + systematic * systematic);
    e.extrapolation_ns = host_ns > newest ? host_ns - newest : (host_ns < oldest ? host_ns - oldest : 0);
    e.samples_used = n;
    e.degree = degree;
    return e;
}

}  // namespace r2d::ptu_d48e
