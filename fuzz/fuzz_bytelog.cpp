// The byte log (transport::ByteLogReader: what r2dscan --replay and --decode read). The reader
// opens paths, so each input is written to a memfd and read through /proc/self/fd. Properties: a
// refused header leaves nothing to read; every error carries a message; the records read, written
// back with ByteLogWriter, read back the same; a log read to its end is rewritten byte for byte.
#include "fuzz_util.hpp"

#include "r2d/transport/bytelog.hpp"

#include <sys/mman.h>
#include <unistd.h>

#include <string>

namespace {

using r2d::transport::ByteLogReader;
using r2d::transport::ByteLogRecord;
using r2d::transport::ByteLogWriter;

/// A memory file reachable by path, reused for every input.
struct MemFile {
    int fd = -1;
    std::string path;
    explicit MemFile(const char* name) : fd(memfd_create(name, 0)), path("/proc/self/fd/" + std::to_string(fd)) {
        if (fd < 0) r2d::fuzz::fail("memfd_create", "no memory file");
    }
    void set(std::string_view bytes) const {
        if (ftruncate(fd, 0) != 0 || pwrite(fd, bytes.data(), bytes.size(), 0) != static_cast<ssize_t>(bytes.size()))
            r2d::fuzz::fail("memfd write", "cannot write the input");
    }
    [[nodiscard]] std::string get() const {
        std::string out(static_cast<std::size_t>(lseek(fd, 0, SEEK_END)), '\0');
        if (pread(fd, out.data(), out.size(), 0) != static_cast<ssize_t>(out.size())) r2d::fuzz::fail("memfd read", "cannot read back");
        return out;
    }
};

struct Log {
    bool opened = false;
    bool ended = false;  ///< read to a clean end (no error)
    std::string description;
    std::vector<ByteLogRecord> records;
};

Log read_log(const MemFile& file) {
    Log log;
    ByteLogReader reader;
    log.opened = reader.open(file.path).has_value();
    ByteLogRecord r;
    if (!log.opened) {
        R2D_FUZZ_CHECK(!reader.error().empty(), "open refused without an error");
        R2D_FUZZ_CHECK(reader.next(r) != ByteLogReader::Next::record, "a refused log still yields records");
        return log;
    }
    log.description = reader.description();
    for (;;) {
        const auto next = reader.next(r);
        if (next == ByteLogReader::Next::record) {
            R2D_FUZZ_CHECK(r.bytes.size() <= r2d::transport::kByteLogMaxRecordBytes, "a record over the limit");
            log.records.push_back(r);
            continue;
        }
        if (next == ByteLogReader::Next::error) R2D_FUZZ_CHECK(!reader.error().empty(), "a read error without a message");
        log.ended = next == ByteLogReader::Next::end;
        return log;
    }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    static const MemFile input("fuzz-bytelog-in");
    static const MemFile output("fuzz-bytelog-out");
    const std::string_view bytes(reinterpret_cast<const char*>(data), size);
    input.set(bytes);
    const Log log = read_log(input);
    if (!log.opened) return 0;

    ByteLogWriter writer;
    R2D_FUZZ_CHECK(writer.open(output.path, log.description), "cannot write a description the reader accepted: " + writer.error());
    for (const auto& r : log.records)
        R2D_FUZZ_CHECK(writer.append(r.host_ns, r.kind, r.bytes), "cannot write a record the reader accepted: " + writer.error());
    writer.close();
    const std::string written = output.get();
    const Log again = read_log(output);
    R2D_FUZZ_CHECK(again.opened && again.ended, "the rewritten log does not read to its end");
    R2D_FUZZ_CHECK(again.description == log.description && again.records.size() == log.records.size(),
                   "the rewritten log reads back differently");
    for (std::size_t i = 0; i < log.records.size(); ++i)
        R2D_FUZZ_CHECK(again.records[i].host_ns == log.records[i].host_ns && again.records[i].kind == log.records[i].kind &&
                           again.records[i].bytes == log.records[i].bytes,
                       "record " + std::to_string(i) + " reads back differently");
    if (log.ended) R2D_FUZZ_CHECK(written == bytes, "a whole log is not rewritten byte for byte");
    return 0;
}
