// write_file_atomically: the content is replaced by rename (a reader holding the old file keeps
// the old bytes), permissions are the caller's, and no temporary file survives success or any of
// the failure paths (no directory, an unwritable directory, a write that fails, a rename that
// fails).
#include "daemon_test_util.hpp"
#include "r2d/daemon/atomic_file.hpp"

#include <catch2/catch.hpp>

#include <sys/resource.h>
#include <sys/stat.h>

#include <csignal>

using r2d::daemon::FileError;
using r2d::daemon::temporary_prefix;
using r2d::daemon::write_file_atomically;
using r2d::test::list_dir;
using r2d::test::read_file;
using r2d::test::TempDir;

namespace {

bool no_temporaries(const std::filesystem::path& dir, const std::filesystem::path& target) {
    for (const std::string& name : list_dir(dir))
        if (name.rfind(temporary_prefix(target), 0) == 0) return false;
    return true;
}

}  // namespace

TEST_CASE("write_file_atomically creates a new file with the given content and mode", "[atomic_file]") {
    TempDir dir;
    const auto target = dir / "state.json";
    std::string bytes(100000, '\0');
    for (std::size_t i = 0; i < bytes.size(); ++i) bytes[i] = static_cast<char>(i * 31 + 7);

    const auto err = write_file_atomically(target, bytes, 0640);
    REQUIRE_FALSE(err);
    CHECK(read_file(target) == bytes);
    struct stat st {};
    REQUIRE(::stat(target.c_str(), &st) == 0);
    CHECK((st.st_mode & 0777) == 0640);
    CHECK(list_dir(dir.path()) == std::set<std::string>{"state.json"});
}

TEST_CASE("write_file_atomically replaces by rename, not in place", "[atomic_file]") {
    TempDir dir;
    const auto target = dir / "state.json";
    REQUIRE_FALSE(write_file_atomically(target, "old content"));
    // A reader that opened the old file before the replacement must keep reading the old bytes:
    // an in-place truncate-and-write would show it the new (or a partial) content.
    const int reader = ::open(target.c_str(), O_RDONLY);
    REQUIRE(reader >= 0);
    struct stat before {};
    REQUIRE(::fstat(reader, &before) == 0);

    REQUIRE_FALSE(write_file_atomically(target, "new content, longer than the old"));
    CHECK(read_file(target) == "new content, longer than the old");
    char buf[64] = {};
    const ssize_t n = ::pread(reader, buf, sizeof buf, 0);
    ::close(reader);
    CHECK(std::string(buf, static_cast<std::size_t>(n)) == "old content");
    struct stat after {};
    REQUIRE(::stat(target.c_str(), &after) == 0);
    CHECK(after.st_ino != before.st_ino);
    CHECK(list_dir(dir.path()) == std::set<std::string>{"state.json"});

    SECTION("an empty content is a valid replacement") {
        REQUIRE_FALSE(write_file_atomically(target, ""));
        CHECK(read_file(target).empty());
    }
}

TEST_CASE("write_file_atomically: a missing directory is an error naming the path and the step", "[atomic_file]") {
    TempDir dir;
    const auto target = dir / "no-such-dir" / "state.json";
    const auto err = write_file_atomically(target, "x");
    REQUIRE(err);
    CHECK(err->code == std::errc::no_such_file_or_directory);
    CHECK_THAT(err->message, Catch::Contains(target.string()));
    CHECK_THAT(err->message, Catch::Contains("creating a temporary file"));
    CHECK(list_dir(dir.path()).empty());
}

TEST_CASE("write_file_atomically: a read-only directory is a clear error and leaves everything as it was",
          "[atomic_file]") {
    TempDir dir;
    ::chmod(dir.path().c_str(), 0755);
    const auto ro = dir / "ro";
    std::filesystem::create_directory(ro);
    const auto target = ro / "state.json";
    REQUIRE_FALSE(write_file_atomically(target, "previous"));
    ::chmod(ro.c_str(), 0555);

    // Root ignores permission bits: the attempt runs as "nobody" then.
    const auto out = r2d::test::run_unprivileged([&]() -> std::string {
        const auto err = write_file_atomically(target, "replacement");
        if (!err) return "no error";
        return std::to_string(err->code.value()) + "|" + err->message;
    });
    if (!out) {
        WARN("cannot drop privileges here: the permission check is skipped");
        return;
    }
    INFO(*out);
    CHECK(out->rfind(std::to_string(EACCES) + "|", 0) == 0);
    CHECK_THAT(*out, Catch::Contains(target.string()));
    CHECK_THAT(*out, Catch::Contains("creating a temporary file in " + ro.string()));
    CHECK_THAT(*out, Catch::Contains("Permission denied"));
    CHECK(read_file(target) == "previous");
    CHECK(list_dir(ro) == std::set<std::string>{"state.json"});
}

TEST_CASE("write_file_atomically: a failing write removes the temporary file and keeps the target", "[atomic_file]") {
    TempDir dir;
    const auto target = dir / "state.json";
    REQUIRE_FALSE(write_file_atomically(target, "previous"));

    // RLIMIT_FSIZE makes write() fail with EFBIG past 1 KiB (SIGXFSZ ignored), as a full disk
    // would, and works for root too.
    std::optional<FileError> err;
    {
        const auto old_handler = std::signal(SIGXFSZ, SIG_IGN);
        rlimit old_limit{};
        REQUIRE(::getrlimit(RLIMIT_FSIZE, &old_limit) == 0);
        rlimit small = old_limit;
        small.rlim_cur = 1024;
        REQUIRE(::setrlimit(RLIMIT_FSIZE, &small) == 0);
        err = write_file_atomically(target, std::string(64 * 1024, 'x'));
        ::setrlimit(RLIMIT_FSIZE, &old_limit);
        std::signal(SIGXFSZ, old_handler);
    }
    REQUIRE(err);
    CHECK(err->code == std::errc::file_too_large);
    CHECK_THAT(err->message, Catch::Contains(target.string()));
    CHECK_THAT(err->message, Catch::Contains("write of the temporary file"));
    CHECK(read_file(target) == "previous");
    CHECK(no_temporaries(dir.path(), target));
    CHECK(list_dir(dir.path()) == std::set<std::string>{"state.json"});
}

TEST_CASE("write_file_atomically: a failing rename removes the temporary file", "[atomic_file]") {
    TempDir dir;
    // A non-empty directory where the file should go: everything succeeds up to the rename.
    const auto target = dir / "state.json";
    std::filesystem::create_directory(target);
    r2d::test::write_plain_file(target / "inside", "keep me");

    const auto err = write_file_atomically(target, "content");
    REQUIRE(err);
    CHECK(err->code == std::errc::is_a_directory);
    CHECK_THAT(err->message, Catch::Contains("rename of the temporary file"));
    CHECK(no_temporaries(dir.path(), target));
    CHECK(list_dir(dir.path()) == std::set<std::string>{"state.json"});
    CHECK(read_file(target / "inside") == "keep me");
}

TEST_CASE("write_file_atomically: a path without a file name is rejected", "[atomic_file]") {
    TempDir dir;
    const auto err = write_file_atomically(dir.path() / "", "x");
    REQUIRE(err);
    CHECK(err->code == std::errc::invalid_argument);
    CHECK(list_dir(dir.path()).empty());
}
