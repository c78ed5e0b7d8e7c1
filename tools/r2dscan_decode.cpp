#include "r2dscan_decode.hpp"

#include "r2d/scip/decoder.hpp"
#include "r2d/transport/bytelog.hpp"

#include <array>
#include <cerrno>
#include <cinttypes>
#include <cstring>
#include <memory>
#include <optional>
#include <string_view>

namespace r2d::tools {

namespace {

constexpr std::array<scip::DecodeErrorKind, 6> kErrorKinds = {
    scip::DecodeErrorKind::bad_checksum, scip::DecodeErrorKind::malformed_line,
    scip::DecodeErrorKind::unexpected_echo, scip::DecodeErrorKind::oversize_line,
    scip::DecodeErrorKind::truncated_block, scip::DecodeErrorKind::oversize_block,
};

/// What the echo names: the command's symbol, or the echo itself for a command the codec does
/// not know.
std::string name_of(const scip::Reply& r) {
    const std::string_view sym = scip::symbol(r.command);
    return sym.empty() ? "[" + r.echo + "]" : std::string(sym);
}

std::string describe_scan(const scip::Reply& r) {
    char buf[256];
    const auto& v = r.ranges_mm;
    std::snprintf(buf, sizeof buf, "scan %s stamp=%" PRIu32 "ms steps=%u-%u cluster=%u values=%zu", name_of(r).c_str(),
                  r.timestamp_ms, static_cast<unsigned>(r.scan.start_step), static_cast<unsigned>(r.scan.end_step),
                  static_cast<unsigned>(r.scan.cluster), v.size());
    std::string s = buf;
    if (scip::is_continuous(r.command)) s += " remaining=" + std::to_string(r.scan.count);
    if (!v.empty()) {
        s += " first=" + std::to_string(v.front()) + "mm mid=" + std::to_string(v[v.size() / 2]) +
             "mm last=" + std::to_string(v.back()) + "mm";
    }
    if (!r.intensities.empty()) s += " intensities=" + std::to_string(r.intensities.size());
    if (!r.tag.empty()) s += " tag=" + r.tag;
    return s;
}

std::string describe(const scip::Reply& r) {
    if (r.kind == scip::ReplyKind::scan) return describe_scan(r);
    std::string s = "reply " + name_of(r) + " status=" + std::string(r.status.text());
    if (r.kind == scip::ReplyKind::info) {
        for (const auto& line : r.info) s += " " + line.key + "=\"" + line.value + "\"";
    } else if (r.kind == scip::ReplyKind::time) {
        s += " timer=" + std::to_string(r.timestamp_ms) + "ms";
    } else if (!r.status.accepted() && !(scip::is_continuous(r.command) && r.status.scan_data())) {
        s += " (" + std::string(scip::status_meaning(r.command, r.status)) + ")";
    }
    if (!r.tag.empty()) s += " tag=" + r.tag;
    return s;
}

/// Feeds device bytes through one decoder and prints what completes.
class Session {
public:
    Session(std::FILE* out, bool quiet) : out_(out), quiet_(quiet) {}

    /// `since_start_ns`: when the bytes were received, after the log's first record (byte logs).
    void feed(std::string_view bytes, std::optional<std::int64_t> since_start_ns) {
        while (!bytes.empty()) {
            const auto r = decoder_.feed(bytes);
            bytes.remove_prefix(r.consumed);
            offset_ += r.consumed;
            if (r.outcome == scip::Decoder::Outcome::reply) on_reply(decoder_.reply(), since_start_ns);
            else if (r.outcome == scip::Decoder::Outcome::error) on_error(decoder_.error(), since_start_ns);
        }
    }
    /// The stream (or one connection of it) ended: a block still open is cut off.
    void end_stream(const char* where) {
        const std::size_t open = decoder_.buffered_bytes();
        if (open > 0) {
            std::fprintf(out_, "@%" PRIu64 " incomplete: %zu bytes of an unfinished block or line at the end of %s\n",
                         offset_, open, where);
            incomplete_ += open;
        }
        decoder_.reset();
    }

    void summary(std::uint64_t connections) const {
        std::uint64_t errors = 0, discarded = incomplete_;
        for (std::size_t i = 0; i < kErrorKinds.size(); ++i) errors += errors_[i];
        discarded += discarded_;
        std::string kinds;
        for (std::size_t i = 0; i < kErrorKinds.size(); ++i) {
            if (i) kinds += ", ";
            kinds += std::string(scip::to_string(kErrorKinds[i])) + " " + std::to_string(errors_[i]);
        }
        std::fprintf(out_,
                     "summary: %" PRIu64 " bytes%s; %" PRIu64 " replies, %" PRIu64 " scans, %" PRIu64
                     " errors (%s); %" PRIu64 " bytes discarded (%" PRIu64 " incomplete at the end)\n",
                     offset_,
                     connections > 0 ? (", " + std::to_string(connections) + " connections").c_str() : "",
                     replies_, scans_, errors, kinds.c_str(), discarded, incomplete_);
    }
    [[nodiscard]] bool clean() const {
        std::uint64_t errors = 0;
        for (const auto n : errors_) errors += n;
        return errors == 0 && incomplete_ == 0 && replies_ + scans_ > 0;
    }

private:
    std::string prefix(std::optional<std::int64_t> since_start_ns) const {
        char buf[64];
        if (since_start_ns)
            std::snprintf(buf, sizeof buf, "@%" PRIu64 " t=%.6fs ", offset_, static_cast<double>(*since_start_ns) / 1e9);
        else
            std::snprintf(buf, sizeof buf, "@%" PRIu64 " ", offset_);
        return buf;
    }
    void on_reply(const scip::Reply& r, std::optional<std::int64_t> t_ns) {
        if (r.kind == scip::ReplyKind::scan) ++scans_;
        else ++replies_;
        if (!quiet_) std::fprintf(out_, "%s%s\n", prefix(t_ns).c_str(), describe(r).c_str());
    }
    void on_error(const scip::DecodeError& e, std::optional<std::int64_t> t_ns) {
        for (std::size_t i = 0; i < kErrorKinds.size(); ++i)
            if (kErrorKinds[i] == e.kind) ++errors_[i];
        discarded_ += e.discarded_bytes;
        std::fprintf(out_, "%serror %s%s: %s (%zu bytes discarded)\n", prefix(t_ns).c_str(),
                     std::string(scip::to_string(e.kind)).c_str(), e.echo.empty() ? "" : (" in " + e.echo).c_str(),
                     e.detail.c_str(), e.discarded_bytes);
    }

    std::FILE* out_;
    bool quiet_;
    scip::Decoder decoder_;
    std::uint64_t offset_ = 0;  ///< device bytes fed so far
    std::uint64_t replies_ = 0, scans_ = 0, discarded_ = 0, incomplete_ = 0;
    std::array<std::uint64_t, kErrorKinds.size()> errors_{};
};

int decode_raw(const DecodeOptions& o, Session& s, std::FILE* err) {
    std::unique_ptr<std::FILE, int (*)(std::FILE*)> f(std::fopen(o.path.c_str(), "rb"), &std::fclose);
    if (!f) {
        std::fprintf(err, "r2dscan: --decode: %s: cannot open: %s\n", o.path.c_str(), std::strerror(errno));
        return decode_unreadable;
    }
    std::string buf(64 * 1024, '\0');
    for (;;) {
        const std::size_t n = std::fread(buf.data(), 1, buf.size(), f.get());
        if (n > 0) s.feed(std::string_view(buf.data(), n), std::nullopt);
        if (n < buf.size()) break;
    }
    const bool read_error = std::ferror(f.get()) != 0;
    s.end_stream("the file");
    s.summary(0);
    if (read_error) {
        std::fprintf(err, "r2dscan: --decode: %s: read error\n", o.path.c_str());
        return decode_unreadable;
    }
    return s.clean() ? decode_clean : decode_damaged;
}

int decode_bytelog(const DecodeOptions& o, Session& s, std::FILE* err) {
    transport::ByteLogReader reader;
    if (auto opened = reader.open(o.path); !opened) {
        std::fprintf(err, "r2dscan: --decode: %s\n", opened.error().message.c_str());
        return decode_unreadable;
    }
    std::uint64_t connections = 0;
    bool in_connection = false;
    std::optional<std::int64_t> first_ns;
    transport::ByteLogRecord rec;
    transport::ByteLogReader::Next next;
    while ((next = reader.next(rec)) == transport::ByteLogReader::Next::record) {
        if (!first_ns) first_ns = rec.host_ns;
        switch (rec.kind) {
            case transport::RecordKind::open:
                // Each connection starts a fresh stream: what the previous one left open is cut off.
                if (in_connection) s.end_stream("a connection");
                ++connections;
                in_connection = true;
                break;
            case transport::RecordKind::close:
                s.end_stream("a connection");
                in_connection = false;
                break;
            case transport::RecordKind::rx:
                if (!in_connection) {  // hand-written logs may have no open record
                    ++connections;
                    in_connection = true;
                }
                s.feed(rec.bytes, rec.host_ns - *first_ns);
                break;
            case transport::RecordKind::tx:  // what the host wrote is not decoded
                break;
        }
    }
    s.end_stream("the log");
    s.summary(connections);
    if (next == transport::ByteLogReader::Next::error) {
        std::fprintf(err, "r2dscan: --decode: %s\n", reader.error().c_str());
        return decode_unreadable;
    }
    return s.clean() ? decode_clean : decode_damaged;
}

}  // namespace

int decode_recording(const DecodeOptions& o, std::FILE* out, std::FILE* err) {
    Session s(out, o.quiet);
    const bool bytelog =
        o.format == DecodeFormat::bytelog || (o.format == DecodeFormat::detect && transport::starts_with_byte_log_magic(o.path));
    const int rc = bytelog ? decode_bytelog(o, s, err) : decode_raw(o, s, err);
    std::fflush(out);
    return rc;
}

}  // namespace r2d::tools
