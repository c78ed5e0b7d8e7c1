// Replacing a file so that a reader (or the next boot after a power cut) sees either the old
// content or the new, never a mixture or an empty file: temporary file in the same directory,
// write everything, fsync, rename over the target, fsync the directory.
#pragma once

#include <sys/types.h>

#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <system_error>

namespace r2d::daemon {

/// An I/O failure: the errno as a code, and a message naming the path and the step that failed
/// ("/var/lib/r2dlidard/state.json: rename of the temporary file
/// /var/lib/r2dlidard/.state.json.tmp-Ab12Cd: Permission denied").
struct FileError {
    std::error_code code;
    std::string message;
};

/// Writes `bytes` to `path` atomically with permissions `mode` (umask not applied). On success
/// returns std::nullopt; on failure returns the error and leaves no temporary file behind (the
/// target keeps its old content, except when only the final directory fsync failed: the new
/// content is then in place but its durability is not guaranteed). A symbolic link at `path` is
/// replaced by the file, not followed. Never throws for I/O.
[[nodiscard]] std::optional<FileError> write_file_atomically(const std::filesystem::path& path, std::string_view bytes,
                                                             mode_t mode = 0644);

/// The prefix of the temporary files write_file_atomically creates beside `path`
/// (".<file name>.tmp-"), for tests and for cleaning up after a crash.
[[nodiscard]] std::string temporary_prefix(const std::filesystem::path& path);

}  // namespace r2d::daemon
