// The simulator's TOML configuration: scene, sensor pose, device identity, timing, protocol
// switches, range model and initial faults. Every key is optional (defaults are the capture's
// unit in a 6 x 8 x 3 m room); unknown keys are errors. config/sim/utm30lx-room.toml documents
// every key.
#pragma once

#include "r2d/sim/device.hpp"
#include "r2d/sim/scene.hpp"

#include <string>
#include <string_view>
#include <variant>
#include <vector>

namespace r2d::sim {

struct SimConfig {
    DeviceConfig device;
    Room room;
    std::vector<Box> boxes;
    Pose sensor_pose = Pose::from_rpy_deg({0.0, 0.0, 1.0}, {90.0, 0.0, 0.0});
};

/// A configuration error: "FILE:LINE:COLUMN: key 'a.b': what is wrong".
struct ConfigError {
    std::string message;
};

/// Parses TOML text; `source_name` names it in errors (usually the file path).
[[nodiscard]] std::variant<SimConfig, ConfigError> parse_config(std::string_view toml_text,
                                                                std::string_view source_name);
/// Reads and parses a file; a missing or unreadable file is an error naming the path.
[[nodiscard]] std::variant<SimConfig, ConfigError> load_config(const std::string& path);

}  // namespace r2d::sim
