// Point clouds to files that mapping tools read: PLY (ascii or binary little-endian; CloudCompare,
// MeshLab, Open3D) and PCD v0.7 (ascii or binary; PCL), with the protocol's fields (x, y, z,
// intensity, t as float32, scan as uint32, beam as uint16) or a subset of them. The exact layout
// is documented in docs/r2dctl.md ("Files written by record").
#pragma once

#include "r2d/client/protocol.hpp"

#include <cstdint>
#include <filesystem>
#include <optional>
#include <ostream>
#include <span>
#include <string>
#include <variant>

namespace r2d::client {

enum class CloudFileFormat : std::uint8_t { ply, pcd };

/// Writes `points` with the fields in `fields` (canonical order). Returns false when the stream
/// failed. PCD gets WIDTH = number of points, HEIGHT 1, VIEWPOINT 0 0 0 1 0 0 0. The same bytes
/// as a CloudFileWriter given the same points.
bool write_cloud_file(std::ostream& out, CloudFileFormat format, bool binary, std::span<const Point> points, FieldSet fields);

/// A cloud file written as points arrive, when the count is only known at the end (r2dctl
/// record). The body goes to an unnamed temporary file (O_TMPFILE) in the target's directory;
/// finish() writes the header with the final count to a second unnamed temporary there, appends
/// the body, fsyncs it, links it under a temporary name (".NAME.XXXXXXXXXXXX.tmp") and renames
/// it over the target. So the target path holds either what it held before or the whole new
/// file, never a part of it; a writer destroyed before finish() leaves nothing, and a process
/// killed during finish() leaves nothing either except in the instant between link and rename
/// (or, on a file system without O_TMPFILE, during the whole of finish()). The directory must be
/// writable. Memory: a write buffer of about 1 MiB, whatever the number of points.
class CloudFileWriter {
public:
    /// Creates the body's temporary next to `path`. The error text names the path and the
    /// reason (errno's text), e.g. when the directory does not exist or is not writable, or
    /// `path` is a directory.
    static Result<CloudFileWriter> open(const std::filesystem::path& path, CloudFileFormat format, bool binary,
                                        FieldSet fields);

    CloudFileWriter(CloudFileWriter&& other) noexcept;
    CloudFileWriter& operator=(CloudFileWriter&& other) noexcept;
    CloudFileWriter(const CloudFileWriter&) = delete;
    CloudFileWriter& operator=(const CloudFileWriter&) = delete;
    /// Without finish(): discards what was written; the target is left as it was.
    ~CloudFileWriter();

    /// Adds points to the body. Fails when writing failed (e.g. the disk is full); after an
    /// error the writer only accepts its destruction (finish() repeats the error).
    Result<> append(std::span<const Point> points);
    /// Writes the file at the target path (see the class comment); succeeds when the file is in
    /// place. Call it once.
    Result<> finish();

    [[nodiscard]] std::uint64_t points() const noexcept { return points_; }
    [[nodiscard]] const std::filesystem::path& path() const noexcept { return path_; }

private:
    CloudFileWriter() = default;
    Result<> flush();
    void close_body() noexcept;
    /// Keeps `message` as the writer's error, repeated by every later call, and returns it.
    tl::unexpected<Error> remember(std::string message);

    std::filesystem::path path_;
    CloudFileFormat format_ = CloudFileFormat::ply;
    bool binary_ = true;
    FieldSet fields_;
    int body_fd_ = -1;
    std::string buffer_;
    std::uint64_t points_ = 0;
    std::optional<Error> error_;  ///< the first failure, repeated by later calls
    bool finished_ = false;
};

}  // namespace r2d::client
