// The simulator's TOML configuration: scene, sensor pose, device identity, timing, protocol
// switches, range model and initial faults. Every key is optional (defaults are the capture's
// unit in a 6 x 8 x 3 m room); unknown keys are errors. config/sim/utm30lx-room.toml documents
// every key.
#pragma once

#include "r2d/config/error.hpp"
#include "r2d/sim/device.hpp"
#include "r2d/sim/ptu_device.hpp"
#include "r2d/sim/rig.hpp"
#include "r2d/sim/scene.hpp"

#include <string>
#include <string_view>
#include <variant>
#include <vector>

namespace r2d::sim {

/// The `[ptu]` section: whether r2dsim runs the PTU-D48E, where, and the device itself.
struct PtuSection {
    bool enabled = false;                  ///< also enabled by --ptu-tcp / --ptu-pty
    std::string tcp = "127.0.0.1:4000";    ///< used when enabled by the config
    double truth_period_ms = 5.0;
    bool seed_given = false;               ///< false: the PTU seed derives from the top-level seed
    PtuConfig device;
};

/// The PTU's seed when `[ptu] seed` is absent: derived from the rig's one seed.
[[nodiscard]] inline std::uint64_t derived_ptu_seed(std::uint64_t seed) { return seed ^ 0x5054552D44343845ull; }

/// The `[rig]` section: the LIDAR mounted on the PTU through an installation (calibration.md §2.2).
/// δρ and δt are the device's own `[range] offset_mm` and `[timing] stamp_latency_ms`; they are
/// copied into `truth.installation` so the truth names every parameter.
struct RigSection {
    /// Absent: mounted when the PTU runs, unless `[sensor]` places the LIDAR (then static).
    std::optional<bool> mounted;
    bool section_given = false;
    bool sensor_given = false;
    RigTruth truth;
};

struct SimConfig {
    PtuSection ptu;
    RigSection rig;
    DeviceConfig device;
    Room room;
    std::vector<Box> boxes;
    Pose sensor_pose = Pose::from_rpy_deg({0.0, 0.0, 1.0}, {90.0, 0.0, 0.0});
};

/// Whether the LIDAR rides on the PTU, for a PTU that runs (`ptu_enabled`) or not.
[[nodiscard]] inline bool rig_mounted(const SimConfig& config, bool ptu_enabled) {
    if (config.rig.mounted) return *config.rig.mounted;
    return ptu_enabled && (config.rig.section_given || !config.rig.sensor_given);
}

/// A configuration error: "FILE:LINE:COLUMN: key 'a.b': what is wrong".
using ConfigError = config::ConfigError;

/// Parses TOML text; `source_name` names it in errors (usually the file path).
[[nodiscard]] Result<SimConfig> parse_config(std::string_view toml_text,
                                                                std::string_view source_name);
/// Reads and parses a file; a missing or unreadable file is an error naming the path.
[[nodiscard]] Result<SimConfig> load_config(const std::string& path);

}  // namespace r2d::sim
