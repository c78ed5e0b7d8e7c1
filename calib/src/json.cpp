#include "r2d/calib/json.hpp"

#include "r2d/calib/params.hpp"

#include <cmath>

namespace r2d::calib {

using nlohmann::json;

json vec3_json(const Eigen::Vector3d& v) { return json::array({v.x(), v.y(), v.z()}); }

json installation_json(const RigInstallation& r) {
    return {{"alpha_rad", r.alpha_rad},
            {"gamma_rad", r.gamma_rad},
            {"psi_rad", r.psi_rad},
            {"t_m", vec3_json(r.t_m)},
            {"range_offset_m", r.range_offset_m},
            {"latency_s", r.latency_s},
            {"tilt_lever_arm_m", vec3_json(r.tilt_lever_arm_m)},
            {"tilt_zero_error_rad", r.tilt_zero_error_rad},
            {"tilt_axis", vec3_json(r.tilt_axis)}};
}

Result<RigInstallation> installation_from_json(const json& j, const RigInstallation& defaults) {
    if (!j.is_object()) return r2d::fail("\"installation\" is not an object");
    RigInstallation r = defaults;
    for (const auto& [key, value] : j.items()) {
        const auto number = [&](double& out) -> std::optional<std::string> {
            if (!value.is_number() || !std::isfinite(value.get<double>())) return key + " is not a finite number";
            out = value.get<double>();
            return std::nullopt;
        };
        const auto vector = [&](Eigen::Vector3d& out) -> std::optional<std::string> {
            if (!value.is_array() || value.size() != 3) return key + " is not an array of 3 numbers";
            for (int i = 0; i < 3; ++i) {
                const json& x = value[static_cast<std::size_t>(i)];
                if (!x.is_number() || !std::isfinite(x.get<double>())) return key + " is not an array of 3 finite numbers";
                out[i] = x.get<double>();
            }
            return std::nullopt;
        };
        std::optional<std::string> e;
        if (key == "alpha_rad") e = number(r.alpha_rad);
        else if (key == "gamma_rad") e = number(r.gamma_rad);
        else if (key == "psi_rad") e = number(r.psi_rad);
        else if (key == "t_m") e = vector(r.t_m);
        else if (key == "range_offset_m") e = number(r.range_offset_m);
        else if (key == "latency_s") e = number(r.latency_s);
        else if (key == "tilt_lever_arm_m") e = vector(r.tilt_lever_arm_m);
        else if (key == "tilt_zero_error_rad") e = number(r.tilt_zero_error_rad);
        else if (key == "tilt_axis") e = vector(r.tilt_axis);
        else e = "unknown key \"" + key + "\"";
        if (e) return r2d::fail(*e);
    }
    if (r.tilt_axis.norm() == 0.0) return r2d::fail("tilt_axis is zero");
    return r;
}

bool is_finite(const RigInstallation& r) noexcept {
    return std::isfinite(r.alpha_rad) && std::isfinite(r.gamma_rad) && std::isfinite(r.psi_rad) &&
           r.t_m.allFinite() && std::isfinite(r.range_offset_m) && std::isfinite(r.latency_s) &&
           r.tilt_lever_arm_m.allFinite() && std::isfinite(r.tilt_zero_error_rad) && r.tilt_axis.allFinite();
}

namespace {

json stats_json(const DeviationStats& s) {
    return {{"points", s.points},
            {"mean_mm", s.mean_m * 1e3},
            {"mean_abs_dev_mm", s.mean_abs_m * 1e3},
            {"rms_mm", s.rms_m * 1e3},
            {"within_15mm_pct", s.within_fraction * 100.0},
            {"systematic_rms_mm", s.systematic_rms_m * 1e3},
            {"cells", s.cells},
            {"thickness_mm", s.thickness_m * 1e3}};
}

json plane_json(const PlaneMetrics& p) {
    return {{"kind", std::string(to_string(p.plane.kind))},
            {"normal", vec3_json(p.plane.normal)},
            {"offset_m", p.plane.offset_m},
            {"stats", stats_json(p.stats)}};
}

}  // namespace

json metrics_json(const QualityMetrics& q) {
    json planes = json::array();
    for (const PlaneMetrics& p : q.planes) planes.push_back(plane_json(p));
    json m = {{"planes", planes}, {"wall_thickness_mm", q.wall_thickness_m * 1e3}, {"has_ceiling", q.has_ceiling}};
    if (q.has_ceiling) {
        m["ceiling"] = plane_json(q.ceiling);
        m["ceiling_histogram"] = {{"min_mm", q.ceiling_histogram.min_m * 1e3},
                                  {"bin_mm", q.ceiling_histogram.bin_m * 1e3},
                                  {"counts", q.ceiling_histogram.counts},
                                  {"below", q.ceiling_histogram.below},
                                  {"above", q.ceiling_histogram.above}};
        json x = json::array(), f = json::array();
        for (std::size_t i = 0; i < q.ceiling_density.x_m.size(); ++i) {
            x.push_back(q.ceiling_density.x_m[i] * 1e3);
            f.push_back(q.ceiling_density.density[i] * 1e-3);  // per mm
        }
        m["ceiling_density"] = {{"bandwidth_mm", q.ceiling_density.bandwidth_m * 1e3}, {"x_mm", x}, {"density_per_mm", f}};
    }
    return m;
}

json params_json(const CalibrationResult& r, const RigInstallation* truth) {
    json params = json::object();
    for (const ParamEstimate& e : r.params) {
        const double scale = display_scale(e.param);
        json p = {{"unit", std::string(display_unit(e.param))},
                  {"value", e.value * scale},
                  {"sigma", e.sigma * scale},
                  {"value_si", e.value},
                  {"sigma_si", e.sigma},
                  {"estimated", e.estimated},
                  {"observable", e.observable}};
        if (truth) {
            p["truth"] = get(*truth, e.param) * scale;
            p["error"] = (e.value - get(*truth, e.param)) * scale;
        }
        params[std::string(name(e.param))] = p;
    }
    return params;
}

json covariance_json(const CalibrationResult& r) {
    json cov_params = json::array();
    for (const Param p : r.covariance_params) cov_params.push_back(std::string(name(p)));
    json cov = json::array();
    for (Eigen::Index i = 0; i < r.covariance.rows(); ++i) {
        json row = json::array();
        for (Eigen::Index j = 0; j < r.covariance.cols(); ++j) row.push_back(r.covariance(i, j));
        cov.push_back(row);
    }
    return {{"params", cov_params}, {"matrix_si", cov}};
}

}  // namespace r2d::calib
