#include "r2d/calib/json.hpp"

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

std::optional<std::string> installation_from_json(const json& j, RigInstallation& rig) {
    if (!j.is_object()) return std::string("\"installation\" is not an object");
    // Into a copy, so that a failure halfway leaves the caller's installation as it was.
    RigInstallation r = rig;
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
        if (e) return e;
    }
    if (r.tilt_axis.norm() == 0.0) return std::string("tilt_axis is zero");
    rig = r;
    return std::nullopt;
}

bool is_finite(const RigInstallation& r) noexcept {
    return std::isfinite(r.alpha_rad) && std::isfinite(r.gamma_rad) && std::isfinite(r.psi_rad) &&
           r.t_m.allFinite() && std::isfinite(r.range_offset_m) && std::isfinite(r.latency_s) &&
           r.tilt_lever_arm_m.allFinite() && std::isfinite(r.tilt_zero_error_rad) && r.tilt_axis.allFinite();
}

}  // namespace r2d::calib
