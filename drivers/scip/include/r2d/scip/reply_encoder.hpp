// Sensor-side SCIP 2.0 reply framing: status, info, timestamp and data lines with their
// checksums. The simulator, the benchmark and the tests build byte-exact replies with these, so
// the framing rules (64-character data lines, values straddling line breaks, checksum coverage)
// are written once.
#pragma once

#include "r2d/scip/commands.hpp"

#include <cstdint>
#include <span>
#include <string>
#include <string_view>

namespace r2d::scip {

/// Maximum data characters per line before its checksum (spec p.11).
inline constexpr std::size_t kDataLineChars = 64;

/// Appends "<s0><s1><checksum>\n".
void append_status_line(std::string& out, Status status);

/// Appends "KEY:VALUE;<checksum>\n" with the checksum over "KEY:VALUE" (spec rule, as the
/// capture shows on all 20 info lines).
void append_info_line(std::string& out, std::string_view key, std::string_view value);

/// Appends the 4-character timestamp line "TTTT<checksum>\n" (24-bit ms timer).
void append_timestamp_line(std::string& out, std::uint32_t timestamp_ms);

/// Appends the data lines of a scan: values joined in step order (distance, then intensity when
/// `intensities` is not empty, interleaved), cut into 64-character lines, each followed by its
/// checksum and LF. The block's closing empty line is not appended. `distance_width` is 2 or 3;
/// intensities are always 3 characters. `intensities` is either empty or the same size as `ranges`.
void append_data_lines(std::string& out, std::span<const std::uint32_t> ranges_mm,
                       std::span<const std::uint32_t> intensities, int distance_width);

/// The echo of an MD/MS/ME data block: the request's echo with its 2-digit count field (the two
/// characters before any ";tag") replaced by `remaining` (0..99).
[[nodiscard]] std::string data_block_echo(std::string_view request_echo, unsigned remaining);

}  // namespace r2d::scip
