// The byte log: what a Recorder writes and a ReplayTransport reads. Format in docs/bytelog.md.
#pragma once

#include "r2d/common/result.hpp"

#include <cstdint>
#include <cstdio>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace r2d::transport {

/// Record kinds of the byte log (the u8 after the timestamp).
enum class RecordKind : std::uint8_t {
    rx = 0,     ///< sensor -> host bytes, as one read returned them
    tx = 1,     ///< host -> sensor bytes, as one write sent them
    open = 2,   ///< the transport opened; payload: its name
    close = 3,  ///< the transport closed or the stream ended; payload: the reason
};
[[nodiscard]] std::string_view to_string(RecordKind k) noexcept;

/// One record.
struct ByteLogRecord {
    std::int64_t host_ns = 0;  ///< CLOCK_MONOTONIC when the operation completed
    RecordKind kind = RecordKind::rx;
    std::string bytes;
};

/// File constants.
inline constexpr char kByteLogMagic[8] = {'R', '2', 'D', 'B', 'Y', 'T', 'E', 'S'};
inline constexpr std::uint16_t kByteLogVersion = 1;
/// Largest record accepted when reading; a bigger length field means a damaged file.
inline constexpr std::uint32_t kByteLogMaxRecordBytes = 16u << 20;

/// Whether the file at `path` starts with the byte log's magic (a log to read with
/// ByteLogReader rather than raw device bytes).
[[nodiscard]] bool starts_with_byte_log_magic(const std::string& path);

/// One option of a header note: key and value.
using ByteLogOption = std::pair<std::string, std::string>;
/// The note a recording program appends to the header description so that a replay can apply
/// its options again: "<section> key=value key=value" ("driver scan=ME cluster=1
/// clock_period_ms=60000"). Keys and values must not hold spaces or ';'.
[[nodiscard]] std::string format_byte_log_note(std::string_view section, const std::vector<ByteLogOption>& options);
/// The options of the note `section` in a header description (none when it has no such note),
/// in order; words without '=' are skipped.
[[nodiscard]] std::vector<ByteLogOption> parse_byte_log_note(std::string_view description, std::string_view section);

/// Appends records to a new log file. Errors are returned and kept in error(); a recording that
/// cannot be written never disturbs the device it records.
class ByteLogWriter {
public:
    ByteLogWriter() = default;
    ~ByteLogWriter();
    ByteLogWriter(const ByteLogWriter&) = delete;
    ByteLogWriter& operator=(const ByteLogWriter&) = delete;

    /// Creates (truncates) `path` and writes the header with `description` (at most 65535 bytes).
    Result<> open(const std::string& path, std::string_view description);
    Result<> append(std::int64_t host_ns, RecordKind kind, std::string_view bytes);
    Result<> flush();
    void close();
    [[nodiscard]] bool is_open() const noexcept { return file_ != nullptr; }
    /// Why the last operation failed ("bytelog out.r2dlog: write: No space left on device"),
    /// also after close().
    [[nodiscard]] const std::string& error() const noexcept { return error_; }
    [[nodiscard]] std::uint64_t records_written() const noexcept { return records_; }

private:
    tl::unexpected<r2d::Error> fail(std::string_view operation);
    std::FILE* file_ = nullptr;
    std::string path_;
    std::string error_;
    std::uint64_t records_ = 0;
};

/// Reads a log sequentially, validating the header and every record.
class ByteLogReader {
public:
    ByteLogReader() = default;
    ~ByteLogReader();
    ByteLogReader(const ByteLogReader&) = delete;
    ByteLogReader& operator=(const ByteLogReader&) = delete;

    /// Opens `path` and checks magic and version. A refused file is closed again: next() then
    /// reads nothing from it.
    Result<> open(const std::string& path);
    enum class Next : std::uint8_t { record, end, error };
    /// Reads the next record into `out`.
    Next next(ByteLogRecord& out);
    [[nodiscard]] const std::string& description() const noexcept { return description_; }
    [[nodiscard]] const std::string& error() const noexcept { return error_; }
    void close();

private:
    tl::unexpected<r2d::Error> fail(std::string message);
    /// Reads and checks the file header: the problem when it is not a byte log this build reads.
    Result<> read_header();
    std::FILE* file_ = nullptr;
    std::string path_;
    std::string description_;
    std::string error_;
    std::uint64_t offset_ = 0;
};

}  // namespace r2d::transport
