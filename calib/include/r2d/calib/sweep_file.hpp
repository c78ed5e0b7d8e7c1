// The sweep file (docs/sweep-file.md): a recorded 360° sweep as r2dsim and r2dlidard write it and
// r2dcalib reads it. A versioned, self-describing text header, then the per-ray arrays in
// little-endian binary, then a checksum. Encoding and decoding work on streams so the format is
// tested without files; opening files is the caller's business.
#pragma once

#include "r2d/calib/rig_model.hpp"
#include "r2d/calib/sweep.hpp"

#include <cstdint>
#include <iosfwd>
#include <optional>
#include <string>
#include <vector>

namespace r2d::calib {

inline constexpr int kSweepFileVersion = 1;

/// What a sweep file says besides the rays.
struct SweepFileMeta {
    std::string source;              ///< who wrote it ("r2dsim 0.1.0", "r2dlidard 0.1.0")
    std::string created_utc;         ///< ISO 8601, informative
    std::string device;              ///< e.g. the LIDAR's serial number, informative
    /// The simulator's ground truth, when the sweep is synthetic.
    std::optional<RigInstallation> truth;
    /// Free key/value notes (no newlines).
    std::vector<std::pair<std::string, std::string>> notes;
};

/// Writes `sweep` (which must pass Sweep::check()) and `meta`. Throws std::invalid_argument for a
/// sweep that does not, std::runtime_error when the stream fails.
void write_sweep(std::ostream& out, const Sweep& sweep, const SweepFileMeta& meta = {});

struct SweepReadResult {
    std::optional<Sweep> sweep;      ///< set on success
    SweepFileMeta meta;
    std::string error;               ///< what is wrong and where (line of the header or byte offset)
};

/// Reads a sweep file. Every malformed input — wrong magic, unsupported version, missing or
/// malformed header keys, sizes that do not match, truncation, a bad checksum, values that fail
/// Sweep::check() — gives an error, never an exception or a crash.
[[nodiscard]] SweepReadResult read_sweep(std::istream& in);

}  // namespace r2d::calib
