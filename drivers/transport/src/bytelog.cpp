#include "r2d/transport/bytelog.hpp"

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <memory>

namespace r2d::transport {

namespace {

void put_le(std::string& out, std::uint64_t value, int bytes) {
    for (int i = 0; i < bytes; ++i) out.push_back(static_cast<char>((value >> (8 * i)) & 0xFF));
}

std::uint64_t get_le(const unsigned char* p, int bytes) {
    std::uint64_t v = 0;
    for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | p[i];
    return v;
}

}  // namespace

std::string_view to_string(RecordKind k) noexcept {
    switch (k) {
        case RecordKind::rx: return "rx";
        case RecordKind::tx: return "tx";
        case RecordKind::open: return "open";
        case RecordKind::close: return "close";
    }
    return "?";
}

bool starts_with_byte_log_magic(const std::string& path) {
    std::unique_ptr<std::FILE, int (*)(std::FILE*)> f(std::fopen(path.c_str(), "rb"), &std::fclose);
    if (!f) return false;
    char magic[sizeof kByteLogMagic] = {};
    return std::fread(magic, 1, sizeof magic, f.get()) == sizeof magic &&
           std::memcmp(magic, kByteLogMagic, sizeof magic) == 0;
}

std::string format_byte_log_note(std::string_view section, const std::vector<ByteLogOption>& options) {
    std::string note(section);
    for (const auto& [key, value] : options) note += " " + key + "=" + value;
    return note;
}

std::vector<ByteLogOption> parse_byte_log_note(std::string_view description, std::string_view section) {
    std::vector<ByteLogOption> options;
    const std::string head = std::string(section) + " ";
    const auto at = description.find(head);
    if (at == std::string_view::npos) return options;
    std::string_view rest = description.substr(at + head.size());
    rest = rest.substr(0, rest.find(';'));
    std::size_t pos = 0;
    while (pos < rest.size()) {
        auto sp = rest.find(' ', pos);
        if (sp == std::string_view::npos) sp = rest.size();
        const std::string_view kv = rest.substr(pos, sp - pos);
        pos = sp + 1;
        const auto eq = kv.find('=');
        if (eq == std::string_view::npos) continue;
        options.emplace_back(std::string(kv.substr(0, eq)), std::string(kv.substr(eq + 1)));
    }
    return options;
}

ByteLogWriter::~ByteLogWriter() { close(); }

tl::unexpected<r2d::Error> ByteLogWriter::fail(std::string_view operation) {
    error_ = "bytelog " + path_ + ": " + std::string(operation) + ": " + std::strerror(errno);
    return r2d::fail(error_);
}

Result<> ByteLogWriter::open(const std::string& path, std::string_view description) {
    close();
    path_ = path;
    error_.clear();
    records_ = 0;
    file_ = std::fopen(path.c_str(), "wbe");
    if (file_ == nullptr) return fail("create");
    if (description.size() > 0xFFFF) description = description.substr(0, 0xFFFF);
    std::string header(kByteLogMagic, sizeof kByteLogMagic);
    put_le(header, kByteLogVersion, 2);
    put_le(header, description.size(), 2);
    header.append(description);
    if (std::fwrite(header.data(), 1, header.size(), file_) != header.size()) {
        auto failed = fail("write header");
        std::fclose(file_);
        file_ = nullptr;
        return failed;
    }
    return {};
}

Result<> ByteLogWriter::append(std::int64_t host_ns, RecordKind kind, std::string_view bytes) {
    if (file_ == nullptr) return r2d::fail("bytelog " + path_ + ": not open");
    std::string head;
    head.reserve(13);
    put_le(head, static_cast<std::uint64_t>(host_ns), 8);
    head.push_back(static_cast<char>(kind));
    put_le(head, bytes.size(), 4);
    if (std::fwrite(head.data(), 1, head.size(), file_) != head.size() ||
        std::fwrite(bytes.data(), 1, bytes.size(), file_) != bytes.size())
        return fail("write");
    ++records_;
    return {};
}

Result<> ByteLogWriter::flush() {
    if (file_ == nullptr) return r2d::fail("bytelog " + path_ + ": not open");
    if (std::fflush(file_) != 0) return fail("flush");
    return {};
}

void ByteLogWriter::close() {
    if (file_ == nullptr) return;
    if (std::fclose(file_) != 0 && error_.empty()) fail("close");
    file_ = nullptr;
}

ByteLogReader::~ByteLogReader() { close(); }

void ByteLogReader::close() {
    if (file_ != nullptr) std::fclose(file_);
    file_ = nullptr;
}

tl::unexpected<r2d::Error> ByteLogReader::fail(std::string message) {
    error_ = "bytelog " + path_ + ": " + message;
    return r2d::fail(error_);
}

Result<> ByteLogReader::open(const std::string& path) {
    close();
    path_ = path;
    error_.clear();
    description_.clear();
    file_ = std::fopen(path.c_str(), "rbe");
    if (file_ == nullptr) return fail(std::string("open: ") + std::strerror(errno));
    if (Result<> header = read_header(); !header) {
        // A file that is not a byte log yields no records: next() reports it is not open.
        close();
        return fail(std::move(header.error().message));
    }
    return {};
}

Result<> ByteLogReader::read_header() {
    unsigned char head[12];
    if (std::fread(head, 1, sizeof head, file_) != sizeof head) return r2d::fail("not a byte log (shorter than its 12-byte header)");
    if (std::memcmp(head, kByteLogMagic, sizeof kByteLogMagic) != 0)
        return r2d::fail("not a byte log (bad magic, expected \"R2DBYTES\")");
    const auto version = static_cast<std::uint16_t>(get_le(head + 8, 2));
    if (version != kByteLogVersion)
        return r2d::fail("unsupported version " + std::to_string(version) + " (this build reads " +
                         std::to_string(kByteLogVersion) + ")");
    const auto desc_len = static_cast<std::size_t>(get_le(head + 10, 2));
    description_.resize(desc_len);
    if (desc_len > 0 && std::fread(description_.data(), 1, desc_len, file_) != desc_len) {
        description_.clear();
        return r2d::fail("truncated header description");
    }
    offset_ = sizeof head + desc_len;
    return {};
}

ByteLogReader::Next ByteLogReader::next(ByteLogRecord& out) {
    if (file_ == nullptr) {
        if (error_.empty()) fail("not open");
        return Next::error;
    }
    unsigned char head[13];
    const std::size_t got = std::fread(head, 1, sizeof head, file_);
    if (got == 0 && std::feof(file_)) return Next::end;
    if (got != sizeof head) {
        fail("truncated record header at offset " + std::to_string(offset_));
        return Next::error;
    }
    const auto kind = head[8];
    if (kind > static_cast<unsigned char>(RecordKind::close)) {
        fail("unknown record kind " + std::to_string(kind) + " at offset " + std::to_string(offset_));
        return Next::error;
    }
    const auto length = static_cast<std::uint32_t>(get_le(head + 9, 4));
    if (length > kByteLogMaxRecordBytes) {
        fail("record length " + std::to_string(length) + " at offset " + std::to_string(offset_) +
             " exceeds the limit (damaged file?)");
        return Next::error;
    }
    out.host_ns = static_cast<std::int64_t>(get_le(head, 8));
    out.kind = static_cast<RecordKind>(kind);
    // Read in pieces: memory follows the bytes in the file, not the length a damaged header claims.
    constexpr std::size_t kPieceBytes = 64u << 10;
    out.bytes.clear();
    while (out.bytes.size() < length) {
        const std::size_t at = out.bytes.size();
        const std::size_t want = std::min<std::size_t>(kPieceBytes, length - at);
        out.bytes.resize(at + want);
        if (std::fread(out.bytes.data() + at, 1, want, file_) != want) {
            fail("truncated record at offset " + std::to_string(offset_));
            return Next::error;
        }
    }
    offset_ += sizeof head + length;
    return Next::record;
}

}  // namespace r2d::transport
