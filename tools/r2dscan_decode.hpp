// r2dscan --decode: the SCIP decoder over any recorded stream of bytes a UTM-30LX sent, from
// our byte log or a raw capture of another program's session (docs/bytelog.md).
#pragma once

#include <cstdio>
#include <string>

namespace r2d::tools {

/// How the file holds the device's bytes.
enum class DecodeFormat {
    detect,   ///< a byte log when the file starts with its magic, raw bytes otherwise
    bytelog,  ///< our byte log: its rx records, connection by connection
    raw,      ///< every byte of the file, as the device sent it
};

struct DecodeOptions {
    std::string path;
    DecodeFormat format = DecodeFormat::detect;
    bool quiet = false;  ///< print only errors and the summary
};

/// Exit codes of r2dscan --decode.
enum DecodeExit : int {
    decode_clean = 0,       ///< every byte decoded into replies or scans (at least one)
    decode_unreadable = 1,  ///< the file cannot be opened, or the byte log is damaged
    decode_damaged = 3,     ///< decode errors, a block cut off at the end, or nothing decoded
};

/// Decodes the file, prints one line per reply, scan and error to `out` and a summary line;
/// file errors go to `err`. Returns a DecodeExit.
int decode_recording(const DecodeOptions& options, std::FILE* out, std::FILE* err);

}  // namespace r2d::tools
