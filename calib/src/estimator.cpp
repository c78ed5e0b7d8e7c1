#include "estimator.hpp"

#include <utility>

namespace r2d::calib::detail {

EstimatorRun::EstimatorRun(CalibrationResult& r, std::string pipeline, const RigInstallation& initial)
    : result(r), start_(std::chrono::steady_clock::now()) {
    result = make_result(std::move(pipeline), initial);
}

void EstimatorRun::fail(std::string why) {
    result.ok = false;
    result.failure = std::move(why);
    result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void EstimatorRun::succeed() {
    result.ok = true;
    result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

Result<> check_input(const Sweep& sweep, std::span<const Param> params) {
    if (sweep.scan_count() == 0 || sweep.ray_count() == 0) return fail("empty sweep: no scans");
    if (auto checked = sweep.check(); !checked) return fail("invalid sweep: " + checked.error().message);
    if (params.empty()) return fail("no parameters to estimate");
    for (std::size_t i = 0; i < params.size(); ++i)
        for (std::size_t j = i + 1; j < params.size(); ++j)
            if (params[i] == params[j]) return fail("parameter " + std::string(name(params[i])) + " listed twice");
    return {};
}

Result<> check_range_gates(double min_range_m, double max_range_m) {
    if (!(min_range_m >= 0.0) || !(max_range_m > min_range_m))
        return fail("range gates must satisfy 0 <= min_range_m < max_range_m");
    return {};
}

Eigen::MatrixXd spread_covariance(const Eigen::MatrixXd& observable_covariance, const std::vector<bool>& observable) {
    const auto n = static_cast<Eigen::Index>(observable.size());
    Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(n, n);
    std::vector<Eigen::Index> pos;
    for (std::size_t i = 0; i < observable.size(); ++i)
        if (observable[i]) pos.push_back(static_cast<Eigen::Index>(i));
    for (std::size_t a = 0; a < pos.size(); ++a)
        for (std::size_t b = 0; b < pos.size(); ++b)
            cov(pos[a], pos[b]) = observable_covariance(static_cast<Eigen::Index>(a), static_cast<Eigen::Index>(b));
    return cov;
}

void add_sensitivities(CalibrationResult& result, std::span<const Param> params, const Eigen::VectorXd& sensitivity) {
    for (std::size_t i = 0; i < params.size(); ++i)
        result.diagnostics.emplace_back("sensitivity_" + std::string(name(params[i])),
                                        sensitivity[static_cast<Eigen::Index>(i)]);
}

std::string none_observable(std::span<const Param> params) {
    std::string list;
    for (Param p : params) list += (list.empty() ? "" : ", ") + std::string(name(p));
    return "the scene determines none of the requested parameters (" + list + " unobservable)";
}

}  // namespace r2d::calib::detail
