// Internal to r2d_calib: the skeleton the Alismail and joint estimators share — checking the
// input, failing, and reporting the estimate with its covariance — so that both report alike.
// Not installed. No I/O.
#pragma once

#include "r2d/calib/params.hpp"
#include "r2d/calib/sweep.hpp"
#include "r2d/common/result.hpp"

#include <Eigen/Core>

#include <chrono>
#include <span>
#include <string>
#include <vector>

namespace r2d::calib::detail {

/// One estimator run: its result (make_result of the prior) and the wall clock from its start.
/// Every way out of the run goes through fail() or succeed(), which stamp the wall time.
class EstimatorRun {
public:
    EstimatorRun(CalibrationResult& result, std::string pipeline, const RigInstallation& initial);

    /// Marks the result failed with `why` (words for a person).
    void fail(std::string why);
    /// Marks the result a success.
    void succeed();

    CalibrationResult& result;

private:
    std::chrono::steady_clock::time_point start_;
};

/// Checks what every estimator needs: a sweep with scans that passes Sweep::check(), and a
/// parameter list that is not empty and names no parameter twice.
[[nodiscard]] Result<> check_input(const Sweep& sweep, std::span<const Param> params);
/// Checks the range gates: 0 <= min_range_m < max_range_m.
[[nodiscard]] Result<> check_range_gates(double min_range_m, double max_range_m);

/// The covariance over every requested parameter from the covariance of its observable ones
/// (in the same order): unobservable rows and columns stay zero.
[[nodiscard]] Eigen::MatrixXd spread_covariance(const Eigen::MatrixXd& observable_covariance,
                                                const std::vector<bool>& observable);

/// Reports each parameter's RMS sensitivity as the diagnostic "sensitivity_<name>".
void add_sensitivities(CalibrationResult& result, std::span<const Param> params, const Eigen::VectorXd& sensitivity);

/// The failure when the scene determines none of the requested parameters, naming `params`.
[[nodiscard]] std::string none_observable(std::span<const Param> params);

}  // namespace r2d::calib::detail
