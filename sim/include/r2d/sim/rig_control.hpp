// The rig's control requests on r2dsim's control socket (pure; the reply style of control.hpp):
// the installation of the running rig, changed from the current simulated instant on, e.g. a
// step change of the bias α mid-run for the daemon's online correction.
//
//   rig show                   ok {"from_ns":..,"sim_ns":..,"changes":N,"installation":{..}}
//   rig set KEY VALUE [KEY VALUE ...]   change one or more keys at the same instant:
//                              alpha_deg, gamma_deg (-45..45), psi_deg (-180..180),
//                              tx_mm, ty_mm, tz_mm (-1000..1000), as the [rig] section limits them
//   rig KEY VALUE              the same as `rig set KEY VALUE`
//
// A change applies to every beam fired at or after the request's simulated instant; beams fired
// before keep the old installation (RigPose::set_installation). Its reply is that of `rig show`
// after the change: "from_ns" is the instant the installation in force took effect, "sim_ns"
// the simulated time of the request, "changes" the number of changes so far, "installation" the
// rig truth's installation object (rig_truth.hpp). Errors: "error: <text>", nothing changed.
#pragma once

#include "r2d/sim/rig.hpp"

#include <cstdint>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::sim {

/// True when `line` is a rig request (its first word is "rig").
[[nodiscard]] bool is_rig_request(std::string_view line) noexcept;

/// Called with the history a change would make, before the change is applied (r2dsim rewrites
/// --rig-truth with it). Returns an error text, or empty when the change may proceed.
using RigChangeHook = std::function<std::string(const std::vector<RigChange>& history)>;

/// Executes one `rig ...` request line at simulated time `now_ns`. `rig` is null when the LIDAR
/// is not mounted on a PTU (then every request is an error). Never throws.
[[nodiscard]] std::string handle_rig_control_request(std::string_view line, RigPose* rig, std::int64_t now_ns,
                                                     const RigChangeHook& before_change = {});

}  // namespace r2d::sim
