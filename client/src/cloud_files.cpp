#include "r2d/client/cloud_files.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>
#include <utility>
#include <vector>

namespace r2d::client {

namespace {

std::string_view ply_type(Datatype d) {
    switch (d) {
    case Datatype::uint16: return "ushort";
    case Datatype::uint32: return "uint";
    default: return "float";
    }
}

char pcd_type(Datatype d) { return d == Datatype::float32 ? 'F' : 'U'; }

std::vector<FieldInfo> chosen_fields(FieldSet fields) {
    std::vector<FieldInfo> chosen;
    for (const FieldInfo& f : field_table())
        if (fields.contains(f.field)) chosen.push_back(f);
    return chosen;
}

/// The file's header for `count` points: the one place the header format is written.
std::string header_text(CloudFileFormat format, bool binary, std::uint64_t count, const std::vector<FieldInfo>& chosen) {
    std::string out;
    const std::string n = std::to_string(count);
    if (format == CloudFileFormat::ply) {
        out += "ply\nformat ";
        out += binary ? "binary_little_endian" : "ascii";
        out += " 1.0\ncomment r2dlidard cloud, frame ";
        out += cloud_frame_id;
        out += ", metres\nelement vertex " + n + '\n';
        for (const FieldInfo& f : chosen) {
            out += "property ";
            out += ply_type(f.datatype);
            out += ' ';
            out += f.name;
            out += '\n';
        }
        out += "end_header\n";
        return out;
    }
    out += "# .PCD v0.7 - r2dlidard cloud, frame ";
    out += cloud_frame_id;
    out += ", metres\nVERSION 0.7\nFIELDS";
    for (const FieldInfo& f : chosen) {
        out += ' ';
        out += f.name;
    }
    out += "\nSIZE";
    for (const FieldInfo& f : chosen) out += ' ' + std::to_string(datatype_size(f.datatype));
    out += "\nTYPE";
    for (const FieldInfo& f : chosen) {
        out += ' ';
        out += pcd_type(f.datatype);
    }
    out += "\nCOUNT";
    for (std::size_t i = 0; i < chosen.size(); ++i) out += " 1";
    out += "\nWIDTH " + n + "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " + n + "\nDATA ";
    out += binary ? "binary" : "ascii";
    out += '\n';
    return out;
}

/// The value of `f` as text: floats with 9 significant digits (they read back exactly).
void append_text(std::string& line, bool first, const Point& p, Field f) {
    char buf[32];
    switch (f) {
    case Field::x: std::snprintf(buf, sizeof buf, "%.9g", static_cast<double>(p.x_m)); break;
    case Field::y: std::snprintf(buf, sizeof buf, "%.9g", static_cast<double>(p.y_m)); break;
    case Field::z: std::snprintf(buf, sizeof buf, "%.9g", static_cast<double>(p.z_m)); break;
    case Field::intensity: std::snprintf(buf, sizeof buf, "%.9g", static_cast<double>(p.intensity)); break;
    case Field::t: std::snprintf(buf, sizeof buf, "%.9g", static_cast<double>(p.t_s)); break;
    case Field::scan: std::snprintf(buf, sizeof buf, "%u", static_cast<unsigned>(p.scan)); break;
    case Field::beam: std::snprintf(buf, sizeof buf, "%u", static_cast<unsigned>(p.beam)); break;
    }
    if (!first) line += ' ';
    line += buf;
}

/// Appends the body rows of `points` to `out`: the one place the body format is written. Binary:
/// both formats pack the fields of a point without padding, points one after another.
void append_body(std::string& out, bool binary, std::span<const Point> points, const std::vector<FieldInfo>& chosen) {
    if (!binary) {
        for (const Point& p : points) {
            bool first = true;
            for (const FieldInfo& f : chosen) {
                append_text(out, first, p, f.field);
                first = false;
            }
            out += '\n';
        }
        return;
    }
    std::size_t step = 0;
    for (const FieldInfo& f : chosen) step += datatype_size(f.datatype);
    const std::size_t start = out.size();
    out.resize(start + step * points.size());
    auto* at = reinterpret_cast<std::byte*>(out.data() + start);
    for (const Point& p : points) {
        for (const FieldInfo& f : chosen) {
            detail::store_field(at, f.field, p);
            at += datatype_size(f.datatype);
        }
    }
}

constexpr std::size_t points_per_chunk = 4096;
constexpr std::size_t flush_bytes = std::size_t{1} << 20;

std::string failure(const std::string& what, const std::filesystem::path& path, int error) {
    return what + " " + path.string() + ": " + std::strerror(error);
}

/// Writes all of `data` to `fd`; the errno of a failure, or 0.
int write_all(int fd, const char* data, std::size_t size) {
    while (size > 0) {
        const ssize_t n = ::write(fd, data, size);
        if (n < 0 && errno == EINTR) continue;
        if (n < 0) return errno;
        if (n == 0) return EIO;
        data += n;
        size -= static_cast<std::size_t>(n);
    }
    return 0;
}

/// A name in `dir` for a temporary of `base`: ".<base>.<random>.tmp".
std::filesystem::path temporary_name(const std::filesystem::path& dir, const std::string& base) {
    static std::atomic<std::uint64_t> counter{0};
    static thread_local std::random_device rd;
    char tag[32];
    std::snprintf(tag, sizeof tag, "%08x%04x", rd(), static_cast<unsigned>(counter++ & 0xffffU));
    return dir / ("." + base + "." + tag + ".tmp");
}

/// A fresh file with a temporary name, opened for writing with O_EXCL; -1 and errno on failure.
int create_unique(const std::filesystem::path& dir, const std::string& base, mode_t mode, std::filesystem::path& created) {
    for (int attempt = 0; attempt < 100; ++attempt) {
        created = temporary_name(dir, base);
        const int fd = ::open(created.c_str(), O_RDWR | O_CREAT | O_EXCL | O_CLOEXEC, mode);
        if (fd >= 0 || errno != EEXIST) return fd;
    }
    errno = EEXIST;
    return -1;
}

/// Copies `size` bytes of `from` (from offset 0) to the end of `to`; the errno of a failure, or 0.
int copy_body(int from, int to, std::uint64_t size) {
    off_t offset = 0;
    bool kernel_copy = true;
    std::vector<char> buf;
    while (static_cast<std::uint64_t>(offset) < size) {
        const std::size_t want = static_cast<std::size_t>(std::min<std::uint64_t>(size - static_cast<std::uint64_t>(offset), std::uint64_t{1} << 30));
        if (kernel_copy) {
            const ssize_t n = ::copy_file_range(from, &offset, to, nullptr, want, 0);
            if (n > 0) continue;
            if (n < 0 && errno == EINTR) continue;
            // Not supported here (an old kernel, a file system without it): copy by hand.
            if (n < 0 && (errno == EXDEV || errno == ENOSYS || errno == EINVAL || errno == EOPNOTSUPP)) {
                kernel_copy = false;
                buf.resize(flush_bytes);
                continue;
            }
            return n < 0 ? errno : EIO;
        }
        const ssize_t n = ::pread(from, buf.data(), std::min(want, buf.size()), offset);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) return n < 0 ? errno : EIO;
        if (const int e = write_all(to, buf.data(), static_cast<std::size_t>(n))) return e;
        offset += n;
    }
    return 0;
}

}  // namespace

bool write_cloud_file(std::ostream& out, CloudFileFormat format, bool binary, std::span<const Point> points, FieldSet fields) {
    const std::vector<FieldInfo> chosen = chosen_fields(fields);
    out << header_text(format, binary, points.size(), chosen);
    std::string chunk;
    for (std::size_t start = 0; start < points.size(); start += points_per_chunk) {
        chunk.clear();
        append_body(chunk, binary, points.subspan(start, std::min(points_per_chunk, points.size() - start)), chosen);
        out.write(chunk.data(), static_cast<std::streamsize>(chunk.size()));
    }
    out.flush();
    return static_cast<bool>(out);
}

Result<CloudFileWriter> CloudFileWriter::open(const std::filesystem::path& path, CloudFileFormat format, bool binary,
                                              FieldSet fields) {
    if (path.filename().empty()) return fail("cannot write " + path.string() + ": not a file name");
    struct stat st{};
    if (::stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode)) return fail(failure("cannot write", path, EISDIR));
    const std::filesystem::path dir = path.has_parent_path() ? path.parent_path() : std::filesystem::path(".");
    // The body needs no name: O_TMPFILE where the file system has it, else a name unlinked at once.
    int fd = ::open(dir.c_str(), O_TMPFILE | O_RDWR | O_CLOEXEC, 0600);
    if (fd < 0 && (errno == EOPNOTSUPP || errno == EISDIR || errno == EINVAL)) {
        std::filesystem::path named;
        fd = create_unique(dir, path.filename().string(), 0600, named);
        if (fd >= 0) ::unlink(named.c_str());
    }
    if (fd < 0) return fail(failure("cannot create a temporary file for", path, errno));
    CloudFileWriter w;
    w.path_ = path;
    w.format_ = format;
    w.binary_ = binary;
    w.fields_ = fields;
    w.body_fd_ = fd;
    w.buffer_.reserve(flush_bytes + points_per_chunk * 128);
    return Result<CloudFileWriter>(std::move(w));
}

CloudFileWriter::CloudFileWriter(CloudFileWriter&& other) noexcept
    : path_(std::move(other.path_)),
      format_(other.format_),
      binary_(other.binary_),
      fields_(other.fields_),
      body_fd_(std::exchange(other.body_fd_, -1)),
      buffer_(std::move(other.buffer_)),
      points_(other.points_),
      error_(std::move(other.error_)),
      finished_(other.finished_) {}

CloudFileWriter& CloudFileWriter::operator=(CloudFileWriter&& other) noexcept {
    if (this != &other) {
        close_body();
        path_ = std::move(other.path_);
        format_ = other.format_;
        binary_ = other.binary_;
        fields_ = other.fields_;
        body_fd_ = std::exchange(other.body_fd_, -1);
        buffer_ = std::move(other.buffer_);
        points_ = other.points_;
        error_ = std::move(other.error_);
        finished_ = other.finished_;
    }
    return *this;
}

CloudFileWriter::~CloudFileWriter() { close_body(); }

void CloudFileWriter::close_body() noexcept {
    if (body_fd_ >= 0) ::close(body_fd_);
    body_fd_ = -1;
}

tl::unexpected<Error> CloudFileWriter::remember(std::string message) {
    error_ = Error{std::move(message)};
    return tl::unexpected(*error_);
}

Result<> CloudFileWriter::flush() {
    if (buffer_.empty()) return {};
    if (const int e = write_all(body_fd_, buffer_.data(), buffer_.size())) {
        close_body();
        return remember(failure("cannot write the body of", path_, e));
    }
    buffer_.clear();
    return {};
}

Result<> CloudFileWriter::append(std::span<const Point> points) {
    if (error_) return tl::unexpected(*error_);
    if (finished_) return fail("cannot append to " + path_.string() + ": the file is finished");
    const std::vector<FieldInfo> chosen = chosen_fields(fields_);
    for (std::size_t start = 0; start < points.size(); start += points_per_chunk) {
        append_body(buffer_, binary_, points.subspan(start, std::min(points_per_chunk, points.size() - start)), chosen);
        if (buffer_.size() >= flush_bytes)
            if (Result<> flushed = flush(); !flushed) return flushed;
    }
    points_ += points.size();
    return {};
}

Result<> CloudFileWriter::finish() {
    if (error_) return tl::unexpected(*error_);
    if (finished_) return fail("cannot finish " + path_.string() + " twice");
    finished_ = true;
    if (Result<> flushed = flush(); !flushed) return flushed;
    const off_t body_bytes = ::lseek(body_fd_, 0, SEEK_CUR);
    if (body_bytes < 0) return remember(failure("cannot measure the body of", path_, errno));

    const std::filesystem::path dir = path_.has_parent_path() ? path_.parent_path() : std::filesystem::path(".");
    // The finished file is unnamed too while it is written (O_TMPFILE where the file system has
    // it), and gets a temporary name only for the link-and-rename at the end: a process killed
    // while the body is copied leaves nothing behind.
    std::filesystem::path temporary;
    bool named = false;
    int fd = ::open(dir.c_str(), O_TMPFILE | O_WRONLY | O_CLOEXEC, 0666);  // 0666 and the umask: an ordinary new file
    if (fd < 0 && (errno == EOPNOTSUPP || errno == EISDIR || errno == EINVAL)) {
        fd = create_unique(dir, path_.filename().string(), 0666, temporary);
        named = fd >= 0;
    }
    if (fd < 0) return remember(failure("cannot create a temporary file for", path_, errno));
    const auto abandon = [&](const char* what, int e) {
        if (fd >= 0) ::close(fd);
        if (named) ::unlink(temporary.c_str());
        close_body();
        return remember(failure(what, path_, e));
    };
    const std::string header = header_text(format_, binary_, points_, chosen_fields(fields_));
    if (const int e = write_all(fd, header.data(), header.size())) return abandon("cannot write the header of", e);
    if (const int e = copy_body(body_fd_, fd, static_cast<std::uint64_t>(body_bytes))) return abandon("cannot copy the body of", e);
    if (::fsync(fd) != 0) return abandon("cannot sync", errno);
    if (!named) {
        // linkat() cannot replace a file: link under a temporary name, then rename over the target.
        const std::string self = "/proc/self/fd/" + std::to_string(fd);
        for (int attempt = 0; attempt < 100 && !named; ++attempt) {
            const std::filesystem::path candidate = temporary_name(dir, path_.filename().string());
            if (::linkat(AT_FDCWD, self.c_str(), AT_FDCWD, candidate.c_str(), AT_SYMLINK_FOLLOW) == 0) {
                temporary = candidate;
                named = true;
            } else if (errno != EEXIST) {
                return abandon("cannot link the finished file next to", errno);
            }
        }
        if (!named) return abandon("cannot link the finished file next to", EEXIST);
    }
    const int closed = ::close(fd);
    fd = -1;
    if (closed != 0) return abandon("cannot close", errno);
    if (::rename(temporary.c_str(), path_.c_str()) != 0) return abandon("cannot rename the finished file to", errno);
    close_body();
    // The rename itself survives a power cut once the directory is synced.
    if (const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC); dfd >= 0) {
        ::fsync(dfd);
        ::close(dfd);
    }
    return {};
}

}  // namespace r2d::client
