// The installation parameters an estimator can solve for, as one vocabulary for the estimators,
// their results, r2dcalib's JSON and the Monte Carlo report. Values are SI (rad, m, s) inside;
// display units (deg, mm, ms) only at the edges.
#pragma once

#include "r2d/calib/rig_model.hpp"

#include <Eigen/Core>

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::calib {

enum class Param : std::uint8_t {
    alpha,    ///< bias α, rad
    gamma,    ///< out-of-plane tilt γ, rad
    tx,       ///< optical-centre offset t_x, m
    ty,       ///< t_y, m
    drho,     ///< range offset δρ, m
    latency,  ///< LIDAR–PTU time offset δt, s
};
inline constexpr std::array<Param, 6> kAllParams{Param::alpha, Param::gamma, Param::tx,
                                                 Param::ty,    Param::drho,  Param::latency};

/// "alpha", "gamma", "tx", "ty", "drho", "latency".
[[nodiscard]] std::string_view name(Param p) noexcept;
[[nodiscard]] std::optional<Param> param_from_name(std::string_view name) noexcept;
/// The display unit and the factor from SI to it: deg (180/π), mm (1000), ms (1000).
[[nodiscard]] std::string_view display_unit(Param p) noexcept;
[[nodiscard]] double display_scale(Param p) noexcept;

[[nodiscard]] double get(const RigInstallation& rig, Param p) noexcept;
void set(RigInstallation& rig, Param p, double value_si) noexcept;

/// The values of `params` in order, and back.
[[nodiscard]] Eigen::VectorXd pack(const RigInstallation& rig, std::span<const Param> params);
void unpack(RigInstallation& rig, std::span<const Param> params, const Eigen::VectorXd& values);

/// What an estimator says about one parameter.
struct ParamEstimate {
    Param param = Param::alpha;
    double value = 0.0;       ///< SI
    double sigma = 0.0;       ///< 1σ, SI; 0 when not estimated
    bool estimated = false;   ///< solved for (false: held at its prior value)
    bool observable = true;   ///< false: the data cannot determine it (value is the prior's)
};

/// The outcome of a calibration pipeline.
struct CalibrationResult {
    std::string pipeline;     ///< "uncalibrated", "paper", "joint"
    bool ok = false;
    std::string failure;      ///< why not ok, for a human (empty when ok)
    RigInstallation installation;     ///< the estimate (unestimated parameters: the prior's)
    std::vector<ParamEstimate> params;   ///< every Param of kAllParams, in that order
    std::vector<Param> covariance_params; ///< rows/columns of `covariance`, in order
    Eigen::MatrixXd covariance;          ///< SI
    int iterations = 0;
    double seconds = 0.0;     ///< wall time of the pipeline
    /// Diagnostics by name (e.g. "alpha_front_deg", "alpha_followed_deg", "rms_residual_mm").
    std::vector<std::pair<std::string, double>> diagnostics;

    [[nodiscard]] const ParamEstimate& estimate(Param p) const;
    [[nodiscard]] std::optional<double> diagnostic(std::string_view key) const;
};

/// A result whose `params` list every parameter of `rig` as not estimated.
[[nodiscard]] CalibrationResult make_result(std::string pipeline, const RigInstallation& rig);

}  // namespace r2d::calib
