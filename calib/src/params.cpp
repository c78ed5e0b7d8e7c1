#include "r2d/calib/params.hpp"

#include "r2d/common/units.hpp"

#include <stdexcept>

namespace r2d::calib {

std::string_view name(Param p) noexcept {
    switch (p) {
        case Param::alpha: return "alpha";
        case Param::gamma: return "gamma";
        case Param::tx: return "tx";
        case Param::ty: return "ty";
        case Param::drho: return "drho";
        case Param::latency: return "latency";
    }
    return "unknown";
}

std::optional<Param> param_from_name(std::string_view text) noexcept {
    for (Param p : kAllParams)
        if (name(p) == text) return p;
    return std::nullopt;
}

std::string_view display_unit(Param p) noexcept {
    switch (p) {
        case Param::alpha:
        case Param::gamma: return "deg";
        case Param::tx:
        case Param::ty:
        case Param::drho: return "mm";
        case Param::latency: return "ms";
    }
    return "";
}

double display_scale(Param p) noexcept {
    switch (p) {
        case Param::alpha:
        case Param::gamma: return units::kDegPerRad;
        case Param::tx:
        case Param::ty:
        case Param::drho:
        case Param::latency: return 1000.0;
    }
    return 1.0;
}

double get(const RigInstallation& rig, Param p) noexcept {
    switch (p) {
        case Param::alpha: return rig.alpha_rad;
        case Param::gamma: return rig.gamma_rad;
        case Param::tx: return rig.t_m.x();
        case Param::ty: return rig.t_m.y();
        case Param::drho: return rig.range_offset_m;
        case Param::latency: return rig.latency_s;
    }
    return 0.0;
}

void set(RigInstallation& rig, Param p, double v) noexcept {
    switch (p) {
        case Param::alpha: rig.alpha_rad = v; break;
        case Param::gamma: rig.gamma_rad = v; break;
        case Param::tx: rig.t_m.x() = v; break;
        case Param::ty: rig.t_m.y() = v; break;
        case Param::drho: rig.range_offset_m = v; break;
        case Param::latency: rig.latency_s = v; break;
    }
}

Eigen::VectorXd pack(const RigInstallation& rig, std::span<const Param> params) {
    Eigen::VectorXd v(static_cast<Eigen::Index>(params.size()));
    for (std::size_t i = 0; i < params.size(); ++i) v[static_cast<Eigen::Index>(i)] = get(rig, params[i]);
    return v;
}

void unpack(RigInstallation& rig, std::span<const Param> params, const Eigen::VectorXd& values) {
    if (values.size() != static_cast<Eigen::Index>(params.size()))
        throw std::invalid_argument("unpack: " + std::to_string(values.size()) + " values for " +
                                    std::to_string(params.size()) + " parameters");
    for (std::size_t i = 0; i < params.size(); ++i) set(rig, params[i], values[static_cast<Eigen::Index>(i)]);
}

const ParamEstimate& CalibrationResult::estimate(Param p) const {
    for (const ParamEstimate& e : params)
        if (e.param == p) return e;
    throw std::out_of_range("CalibrationResult: no estimate for " + std::string(name(p)));
}

std::optional<double> CalibrationResult::diagnostic(std::string_view key) const {
    for (const auto& [k, v] : diagnostics)
        if (k == key) return v;
    return std::nullopt;
}

CalibrationResult make_result(std::string pipeline, const RigInstallation& rig) {
    CalibrationResult r;
    r.pipeline = std::move(pipeline);
    r.installation = rig;
    for (Param p : kAllParams) r.params.push_back(ParamEstimate{p, get(rig, p), 0.0, false, true});
    return r;
}

}  // namespace r2d::calib
