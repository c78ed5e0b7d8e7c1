#pragma once
// An independent, deliberately small reading of SCIP 2.0 wire bytes, used to check what the
// simulator sent MRPT. It does not use the project's codec: the tests must not grade the codec
// with itself.

#include "wire_text.hpp"

#include <string>
#include <string_view>
#include <vector>

namespace r2d::interop {

/// SCIP 2.0 checksum: the low 6 bits of the byte sum, plus 0x30.
char scip_checksum(std::string_view text);

/// One reply block: its lines without the LF; the empty line that ends it is not included.
struct WireBlock {
    std::vector<std::string> lines;
    std::size_t offset = 0;  ///< byte offset of the block in the stream
};

/// Splits a sensor→host stream into blocks ended by an empty line. Bytes after the last empty
/// line (an unfinished block) are returned in `trailing`.
std::vector<WireBlock> split_reply_blocks(std::string_view stream, std::string& trailing);

/// Splits a host→sensor stream into requests (LF, CR or CR LF terminated; empty ones dropped).
std::vector<std::string> split_requests(std::string_view stream);

/// Checks the framing of every block: LF-only line endings, a status line with a correct
/// checksum, and correct checksums on every following line (info lines of PP/VV/II sum the text
/// before ';'). Data lines must be at most 64 characters plus the checksum. Returns one
/// human-readable problem per defect found; empty means the stream is well formed.
std::vector<std::string> check_reply_framing(std::string_view stream);

}  // namespace r2d::interop
