// The rig's ground truth as r2dsim writes it (--rig-truth FILE): one JSON document with the
// installation (SI and display units), where the pan axis stands, the scene's planes and boxes,
// the sensor's timing and range model and the PTU's resolutions. Tests and benchmarks read it to
// reconstruct what the simulator did; the per-scan truth (--scan-truth) and the PTU trajectory
// (--ptu-truth) give the rest. Format "r2dsim-rig-truth", version 1 (sim/README.md).
#pragma once

#include "r2d/sim/config.hpp"
#include "r2d/sim/rig.hpp"

#include <string>
#include <vector>

namespace r2d::sim {

inline constexpr int kRigTruthVersion = 1;

/// The truth document for `config` (the effective one, seeds and overrides applied).
/// `mounted`: whether the LIDAR rides on the PTU; `ptu_enabled`: whether the PTU runs.
/// `history`: the running rig's installations (RigPose::history()); when given, "installation"
/// is its latest, and with more than one entry (a `rig set` happened) "history" lists them all
/// as {"from_ns", "installation"}, oldest first.
[[nodiscard]] std::string rig_truth_json(const SimConfig& config, bool mounted, bool ptu_enabled,
                                         const std::vector<RigChange>& history = {});

}  // namespace r2d::sim
