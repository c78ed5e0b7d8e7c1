#include "r2d/daemon/atomic_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <vector>

namespace r2d::daemon {

namespace {

FileError make_error(const std::filesystem::path& path, std::string_view step, int err) {
    FileError e;
    e.code = std::error_code(err, std::generic_category());
    e.message = path.string() + ": " + std::string(step) + ": " + std::strerror(err);
    return e;
}

/// Closes the temporary file and removes it unless released: every failure path after mkstemp
/// must leave nothing behind.
class TemporaryFile {
public:
    TemporaryFile(int fd, std::string path) : fd_(fd), path_(std::move(path)) {}
    TemporaryFile(const TemporaryFile&) = delete;
    TemporaryFile& operator=(const TemporaryFile&) = delete;
    ~TemporaryFile() {
        if (fd_ >= 0) ::close(fd_);
        if (!path_.empty()) ::unlink(path_.c_str());
    }
    [[nodiscard]] int fd() const noexcept { return fd_; }
    [[nodiscard]] const std::string& path() const noexcept { return path_; }
    /// Closes the descriptor, reporting close's error (NFS reports write errors there).
    int close() noexcept {
        const int r = ::close(fd_);
        fd_ = -1;
        return r;
    }
    /// The file has been renamed into place: nothing to remove any more.
    void renamed() noexcept { path_.clear(); }

private:
    int fd_;
    std::string path_;
};

}  // namespace

std::string temporary_prefix(const std::filesystem::path& path) {
    return "." + path.filename().string() + ".tmp-";
}

std::optional<FileError> write_file_atomically(const std::filesystem::path& path, std::string_view bytes, mode_t mode) {
    if (path.filename().empty()) return make_error(path, "not a file name", EINVAL);
    const std::filesystem::path directory = path.has_parent_path() ? path.parent_path() : std::filesystem::path(".");

    // mkostemp needs a writable template; O_CLOEXEC so a child spawned meanwhile cannot hold it.
    const std::string pattern = (directory / (temporary_prefix(path) + "XXXXXX")).string();
    std::vector<char> name(pattern.begin(), pattern.end());
    name.push_back('\0');
    const int fd = ::mkostemp(name.data(), O_CLOEXEC);
    if (fd < 0) {
        const int err = errno;
        return make_error(path, "creating a temporary file in " + directory.string(), err);
    }
    TemporaryFile temp(fd, std::string(name.data()));
    const auto failed = [&](std::string_view step) {
        const int err = errno;  // before any allocation below can touch it
        return make_error(path, std::string(step) + " of the temporary file " + temp.path(), err);
    };

    // mkstemp creates 0600; the caller's mode is set explicitly so the umask does not change it.
    if (::fchmod(temp.fd(), mode) != 0) return failed("fchmod");

    const char* data = bytes.data();
    std::size_t left = bytes.size();
    while (left > 0) {
        const ssize_t n = ::write(temp.fd(), data, left);
        if (n < 0) {
            if (errno == EINTR) continue;
            return failed("write");
        }
        data += n;
        left -= static_cast<std::size_t>(n);
    }
    // The data must be on disk before the rename makes it visible: otherwise a crash can leave
    // the new name pointing at an empty file (the ext4 "zero-length file" case).
    if (::fsync(temp.fd()) != 0) return failed("fsync");
    if (temp.close() != 0) return failed("close");
    if (::rename(temp.path().c_str(), path.c_str()) != 0) return failed("rename");
    temp.renamed();

    // The rename itself is durable only once the directory entry is.
    const int dir_fd = ::open(directory.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dir_fd < 0) {
        const int err = errno;
        return make_error(path, "opening the directory " + directory.string() + " to fsync it", err);
    }
    const int r = ::fsync(dir_fd);
    const int fsync_errno = errno;
    ::close(dir_fd);
    if (r != 0) return make_error(path, "fsync of the directory " + directory.string(), fsync_errno);
    return std::nullopt;
}

}  // namespace r2d::daemon
