// The rig's ground truth as r2dsim writes it (--rig-truth FILE): one JSON document with the
// installation (SI and display units), where the pan axis stands, the scene's planes and boxes,
// the sensor's timing and range model and the PTU's resolutions. Tests and benchmarks read it to
// reconstruct what the simulator did; the per-scan truth (--scan-truth) and the PTU trajectory
// (--ptu-truth) give the rest. Format "r2dsim-rig-truth", version 1 (sim/README.md).
#pragma once

#include "r2d/sim/config.hpp"

#include <string>

namespace r2d::sim {

inline constexpr int kRigTruthVersion = 1;

/// The truth document for `config` (the effective one, seeds and overrides applied).
/// `mounted`: whether the LIDAR rides on the PTU; `ptu_enabled`: whether the PTU runs.
[[nodiscard]] std::string rig_truth_json(const SimConfig& config, bool mounted, bool ptu_enabled);

}  // namespace r2d::sim
