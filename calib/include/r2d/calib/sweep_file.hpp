// The sweep file (docs/sweep-file.md): a recorded 360° sweep as r2dsim and r2dlidard write it and
// r2dcalib reads it. A versioned, self-describing text header, then the per-ray arrays in
// little-endian binary, then a checksum. Encoding and decoding work on streams so the format is
// tested without files; opening files is the caller's business.
#pragma once

#include "r2d/calib/rig_model.hpp"
#include "r2d/calib/sweep.hpp"

#include <cstddef>
#include <cstdint>
#include <iosfwd>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace r2d::calib {

inline constexpr int kSweepFileVersion = 1;
/// The first line of every sweep file is "R2DSWEEP <version>".
inline constexpr const char* kSweepFileMagic = "R2DSWEEP";
/// Limits a reader enforces before it trusts a size (docs/sweep-file.md §Limits).
inline constexpr std::uint64_t kSweepFileMaxScans = 100'000'000;
inline constexpr std::size_t kSweepFileMaxHeaderLine = 4096;
inline constexpr int kSweepFileMaxHeaderLines = 10'000;

/// CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320, initial and final XOR 0xFFFFFFFF, as zlib's
/// crc32) of `bytes`, continuing from `crc` (0 to start): the sweep file's checksum.
[[nodiscard]] std::uint32_t sweep_file_crc32(std::span<const std::byte> bytes, std::uint32_t crc = 0) noexcept;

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
/// sweep that does not or for meta text the header cannot carry (a newline or other control
/// character, a note key that is empty or has spaces, a non-finite truth), std::runtime_error
/// when the stream fails.
void write_sweep(std::ostream& out, const Sweep& sweep, const SweepFileMeta& meta = {});

struct SweepReadResult {
    std::optional<Sweep> sweep;      ///< set on success
    SweepFileMeta meta;
    std::string error;               ///< what is wrong and where (line of the header or byte offset)
};

/// Reads one sweep file from the stream's current position and stops after its checksum line (so a
/// stream may carry several). Every malformed input — wrong magic, unsupported version, missing,
/// duplicate, unknown or malformed header keys, sizes that do not match or exceed the limits,
/// truncation, a bad checksum, values that fail Sweep::check() — gives an error, never an
/// exception or a crash. Memory grows with the bytes actually read, never with a size the header
/// claims.
[[nodiscard]] SweepReadResult read_sweep(std::istream& in);

}  // namespace r2d::calib
