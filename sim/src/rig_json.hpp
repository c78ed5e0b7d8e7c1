// Internal to r2d_sim: the installation's JSON object as the rig truth writes it, shared by
// rig_truth.cpp and the `rig ...` control requests (rig_control.cpp).
#pragma once

#include "r2d/calib/rig_model.hpp"

#include <nlohmann/json.hpp>

namespace r2d::sim::detail {

/// SI keys (alpha_rad, gamma_rad, psi_rad, t_m, range_offset_m, latency_s, tilt_lever_arm_m,
/// tilt_zero_error_rad, tilt_axis), then the display keys (alpha_deg, ..., tilt_zero_error_deg).
[[nodiscard]] nlohmann::ordered_json installation_json(const calib::RigInstallation& installation);

}  // namespace r2d::sim::detail
