// The sweep file codec (docs/sweep-file.md). The reader trusts nothing: every line is bounded,
// every number parsed strictly, every size checked against the limits before it is used, and the
// payload is read in chunks so memory follows the bytes that actually arrive (a header claiming
// 10^12 scans costs nothing but an error). The CRC covers every byte before the trailer line.
#include "r2d/calib/sweep_file.hpp"

#include "r2d/common/result.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <istream>
#include <map>
#include <ostream>
#include <set>
#include <stdexcept>
#include <string_view>

namespace r2d::calib {
namespace {

// ---- CRC-32 (slicing by 4: ~1 GB/s, so a 33 MB sweep costs ~30 ms) ------------------------------

struct CrcTables {
    std::array<std::array<std::uint32_t, 256>, 4> t{};
    constexpr CrcTables() {
        for (std::uint32_t i = 0; i < 256; ++i) {
            std::uint32_t c = i;
            for (int k = 0; k < 8; ++k) c = (c & 1U) != 0 ? 0xEDB88320U ^ (c >> 1) : c >> 1;
            t[0][i] = c;
        }
        for (std::uint32_t i = 0; i < 256; ++i)
            for (std::size_t s = 1; s < 4; ++s) t[s][i] = (t[s - 1][i] >> 8) ^ t[0][t[s - 1][i] & 0xFFU];
    }
};
constexpr CrcTables kCrc;

// ---- little-endian arrays ----------------------------------------------------------------------

template <typename T>
auto to_bits(T v) {
    if constexpr (std::is_same_v<T, double>) return std::bit_cast<std::uint64_t>(v);
    else return v;
}
template <typename T, typename Bits>
T from_bits(Bits b) {
    if constexpr (std::is_same_v<T, double>) return std::bit_cast<double>(b);
    else return static_cast<T>(b);
}

template <typename T>
void append_le(std::vector<std::byte>& out, const T* values, std::size_t n) {
    const std::size_t at = out.size();
    out.resize(at + n * sizeof(T));
    std::byte* dst = out.data() + at;
    if constexpr (std::endian::native == std::endian::little) {
        if (n > 0) std::memcpy(dst, values, n * sizeof(T));
    } else {
        for (std::size_t i = 0; i < n; ++i) {
            auto bits = to_bits(values[i]);
            for (std::size_t b = 0; b < sizeof(T); ++b)
                dst[i * sizeof(T) + b] = static_cast<std::byte>((bits >> (8 * b)) & 0xFFU);
        }
    }
}

template <typename T>
void read_le(const std::byte* src, T* values, std::size_t n) {
    if constexpr (std::endian::native == std::endian::little) {
        if (n > 0) std::memcpy(values, src, n * sizeof(T));
    } else {
        using Bits = decltype(to_bits(T{}));
        for (std::size_t i = 0; i < n; ++i) {
            Bits bits = 0;
            for (std::size_t b = 0; b < sizeof(T); ++b)
                bits |= static_cast<Bits>(std::to_integer<unsigned>(src[i * sizeof(T) + b])) << (8 * b);
            values[i] = from_bits<T>(bits);
        }
    }
}

// ---- the layout --------------------------------------------------------------------------------

// The payload's arrays, in file order: per-scan arrays first, then the 8-byte per-ray arrays, the
// 2-byte intensity last (so every 8-byte array stays 8-byte aligned within the payload).
struct ArraySpec {
    const char* name;
    bool per_scan;
    std::size_t element_bytes;
};
constexpr ArraySpec kArrays[] = {
    {"scan_seq", true, 8},  {"scan_stamp_s", true, 8},   {"range_m", false, 8},  {"time_s", false, 8},
    {"pan_rad", false, 8},  {"pan_sigma_rad", false, 8}, {"tilt_rad", false, 8}, {"intensity", false, 2},
};
constexpr std::uint64_t kBytesPerScan = 16;
constexpr std::uint64_t kBytesPerRay = 42;
constexpr std::uint64_t kMaxRays = std::uint64_t{1} << 36;  // 2.9 TB of payload: far beyond any sweep

std::string format_double(double v) {
    char buf[64];
    const auto r = std::to_chars(buf, buf + sizeof buf, v);  // shortest text that reads back exactly
    return std::string(buf, r.ptr);
}

bool header_text_ok(std::string_view s) {
    return std::none_of(s.begin(), s.end(), [](char c) {
        const auto u = static_cast<unsigned char>(c);
        return u < 0x20 || u == 0x7F;
    });
}

// ---- header values -----------------------------------------------------------------------------

std::vector<std::string_view> split_spaces(std::string_view s) {
    std::vector<std::string_view> out;
    std::size_t i = 0;
    while (i < s.size()) {
        while (i < s.size() && s[i] == ' ') ++i;
        const std::size_t start = i;
        while (i < s.size() && s[i] != ' ') ++i;
        if (i > start) out.push_back(s.substr(start, i - start));
    }
    return out;
}

template <typename Int>
std::optional<Int> parse_int(std::string_view s) {
    Int v{};
    const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
    if (r.ec != std::errc() || r.ptr != s.data() + s.size()) return std::nullopt;
    return v;
}

std::optional<double> parse_finite(std::string_view s) {
    double v = 0.0;
    const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
    if (r.ec != std::errc() || r.ptr != s.data() + s.size() || !std::isfinite(v)) return std::nullopt;
    return v;
}

// What the header said, before it is checked as a whole.
struct Header {
    PpValues pp;
    double scan_period_s = 0.0;
    std::int64_t epoch_ns = 0;
    std::uint64_t scans = 0;
    std::int64_t steps = 0;
    bool scan_times_settled = true;
    std::uint64_t data_bytes = 0;
    SweepFileMeta meta;
    RigInstallation truth;
    std::set<std::string> truth_keys;
};

using Handler = std::function<std::optional<std::string>(Header&, std::string_view value)>;

Handler int32_key(std::int32_t PpValues::*field) {
    return [field](Header& h, std::string_view v) -> std::optional<std::string> {
        const auto n = parse_int<std::int32_t>(v);
        if (!n) return "is not a 32-bit integer";
        h.pp.*field = *n;
        return std::nullopt;
    };
}

Handler truth_scalar(double RigInstallation::*field) {
    return [field](Header& h, std::string_view v) -> std::optional<std::string> {
        const auto x = parse_finite(v);
        if (!x) return "is not a finite number";
        h.truth.*field = *x;
        return std::nullopt;
    };
}

Handler truth_vector(Eigen::Vector3d RigInstallation::*field) {
    return [field](Header& h, std::string_view v) -> std::optional<std::string> {
        const auto parts = split_spaces(v);
        if (parts.size() != 3) return "needs 3 numbers";
        for (int i = 0; i < 3; ++i) {
            const auto x = parse_finite(parts[static_cast<std::size_t>(i)]);
            if (!x) return "is not 3 finite numbers";
            (h.truth.*field)[i] = *x;
        }
        return std::nullopt;
    };
}

const std::map<std::string, Handler, std::less<>>& handlers() {
    static const std::map<std::string, Handler, std::less<>> table = [] {
        std::map<std::string, Handler, std::less<>> t;
        t["source"] = [](Header& h, std::string_view v) {
            h.meta.source = std::string(v);
            return std::optional<std::string>();
        };
        t["created_utc"] = [](Header& h, std::string_view v) {
            h.meta.created_utc = std::string(v);
            return std::optional<std::string>();
        };
        t["device"] = [](Header& h, std::string_view v) {
            h.meta.device = std::string(v);
            return std::optional<std::string>();
        };
        t["dmin_mm"] = int32_key(&PpValues::dmin_mm);
        t["dmax_mm"] = int32_key(&PpValues::dmax_mm);
        t["ares"] = int32_key(&PpValues::ares);
        t["amin"] = int32_key(&PpValues::amin);
        t["amax"] = int32_key(&PpValues::amax);
        t["afrt"] = int32_key(&PpValues::afrt);
        t["scan_rpm"] = int32_key(&PpValues::scan_rpm);
        t["scan_period_s"] = [](Header& h, std::string_view v) -> std::optional<std::string> {
            const auto x = parse_finite(v);
            if (!x || *x <= 0.0) return "is not a finite number > 0";
            h.scan_period_s = *x;
            return std::nullopt;
        };
        t["epoch_ns"] = [](Header& h, std::string_view v) -> std::optional<std::string> {
            const auto n = parse_int<std::int64_t>(v);
            if (!n) return "is not a 64-bit integer";
            h.epoch_ns = *n;
            return std::nullopt;
        };
        t["scans"] = [](Header& h, std::string_view v) -> std::optional<std::string> {
            const auto n = parse_int<std::uint64_t>(v);
            if (!n) return "is not a non-negative integer";
            if (*n > kSweepFileMaxScans)
                return std::to_string(*n) + " exceeds the limit of " + std::to_string(kSweepFileMaxScans) + " scans";
            h.scans = *n;
            return std::nullopt;
        };
        t["steps"] = [](Header& h, std::string_view v) -> std::optional<std::string> {
            const auto n = parse_int<std::int64_t>(v);
            if (!n || *n <= 0) return "is not a positive integer";
            h.steps = *n;
            return std::nullopt;
        };
        t["scan_times_settled"] = [](Header& h, std::string_view v) -> std::optional<std::string> {
            if (v != "true" && v != "false") return "is neither true nor false";
            h.scan_times_settled = v == "true";
            return std::nullopt;
        };
        t["truth.alpha_rad"] = truth_scalar(&RigInstallation::alpha_rad);
        t["truth.gamma_rad"] = truth_scalar(&RigInstallation::gamma_rad);
        t["truth.psi_rad"] = truth_scalar(&RigInstallation::psi_rad);
        t["truth.t_m"] = truth_vector(&RigInstallation::t_m);
        t["truth.range_offset_m"] = truth_scalar(&RigInstallation::range_offset_m);
        t["truth.latency_s"] = truth_scalar(&RigInstallation::latency_s);
        t["truth.tilt_lever_arm_m"] = truth_vector(&RigInstallation::tilt_lever_arm_m);
        t["truth.tilt_zero_error_rad"] = truth_scalar(&RigInstallation::tilt_zero_error_rad);
        t["truth.tilt_axis"] = truth_vector(&RigInstallation::tilt_axis);
        return t;
    }();
    return table;
}

constexpr std::string_view kRequired[] = {"dmin_mm", "dmax_mm",       "ares",     "amin",  "amax", "afrt",
                                          "scan_rpm", "scan_period_s", "epoch_ns", "scans", "steps"};
constexpr std::string_view kTruthPrefix = "truth.";
constexpr std::string_view kNotePrefix = "note.";

// ---- the reader --------------------------------------------------------------------------------

class Reader {
public:
    explicit Reader(std::istream& in) : buf_(in.rdbuf()) {}

    // One header line without its '\n'; nullopt at the end of the input (`eof_` set) or when the
    // line exceeds `max` bytes (`too_long_` set).
    std::optional<std::string> line(std::size_t max) {
        std::string s;
        eof_ = too_long_ = false;
        if (buf_ == nullptr) {
            eof_ = true;
            return std::nullopt;
        }
        for (;;) {
            const auto c = buf_->sbumpc();
            if (c == std::char_traits<char>::eof()) {
                eof_ = true;
                return std::nullopt;
            }
            const char ch = std::char_traits<char>::to_char_type(c);
            const std::byte b{static_cast<unsigned char>(ch)};
            crc_ = sweep_file_crc32({&b, 1}, crc_);
            ++offset_;
            if (ch == '\n') return s;
            if (s.size() >= max) {
                too_long_ = true;
                return std::nullopt;
            }
            s.push_back(ch);
        }
    }

    // `n` bytes appended to `out` in chunks; returns how many arrived.
    std::uint64_t bytes(std::vector<std::byte>& out, std::uint64_t n) {
        constexpr std::uint64_t kChunk = 1U << 20;
        std::uint64_t got = 0;
        while (got < n && buf_ != nullptr) {
            const std::uint64_t want = std::min(kChunk, n - got);
            const std::size_t at = out.size();
            out.resize(at + want);
            const auto r = buf_->sgetn(reinterpret_cast<char*>(out.data() + at), static_cast<std::streamsize>(want));
            const auto read = static_cast<std::uint64_t>(std::max<std::streamsize>(r, 0));
            out.resize(at + read);
            crc_ = sweep_file_crc32({out.data() + at, read}, crc_);
            offset_ += read;
            got += read;
            if (read < want) break;
        }
        return got;
    }

    // Exactly `n` bytes into `dst` (chunked, so the checksum runs on warm data); how many arrived.
    std::uint64_t into(std::byte* dst, std::uint64_t n) {
        constexpr std::uint64_t kChunk = 1U << 20;
        std::uint64_t got = 0;
        while (got < n && buf_ != nullptr) {
            const std::uint64_t want = std::min(kChunk, n - got);
            const auto r = buf_->sgetn(reinterpret_cast<char*>(dst + got), static_cast<std::streamsize>(want));
            const auto read = static_cast<std::uint64_t>(std::max<std::streamsize>(r, 0));
            crc_ = sweep_file_crc32({dst + got, read}, crc_);
            offset_ += read;
            got += read;
            if (read < want) break;
        }
        return got;
    }

    // The bytes left in a seekable stream (a file, a string); nullopt for a pipe or socket.
    std::optional<std::uint64_t> available() {
        if (buf_ == nullptr) return std::nullopt;
        const auto fail_pos = std::streambuf::pos_type(std::streambuf::off_type(-1));
        const auto cur = buf_->pubseekoff(0, std::ios::cur, std::ios::in);
        if (cur == fail_pos) return std::nullopt;
        const auto end = buf_->pubseekoff(0, std::ios::end, std::ios::in);
        buf_->pubseekpos(cur, std::ios::in);
        if (end == fail_pos || end < cur) return std::nullopt;
        return static_cast<std::uint64_t>(end - cur);
    }

    [[nodiscard]] std::uint32_t crc() const noexcept { return crc_; }
    [[nodiscard]] std::uint64_t offset() const noexcept { return offset_; }
    [[nodiscard]] bool eof() const noexcept { return eof_; }
    [[nodiscard]] bool too_long() const noexcept { return too_long_; }

private:
    std::streambuf* buf_;
    std::uint32_t crc_ = 0;
    std::uint64_t offset_ = 0;
    bool eof_ = false, too_long_ = false;
};

using Keys = std::set<std::string, std::less<>>;

/// Line 1: the magic and a version this reader reads.
Result<> read_magic(Reader& reader) {
    const auto first = reader.line(64);
    if (!first || first->rfind(kSweepFileMagic, 0) != 0) {
        if (reader.eof() && (!first || first->empty()) && reader.offset() == 0) return fail("empty input: not a sweep file");
        return fail(std::string("line 1: not a sweep file (no \"") + kSweepFileMagic + " <version>\" line)");
    }
    const std::string_view magic_line(*first);
    const std::size_t magic_len = std::string_view(kSweepFileMagic).size();
    if (magic_line.size() < magic_len + 2 || magic_line[magic_len] != ' ')
        return fail(std::string("line 1: \"") + std::string(magic_line) + "\" has no version");
    const auto version = parse_int<int>(magic_line.substr(magic_len + 1));
    if (!version) return fail("line 1: version \"" + std::string(magic_line.substr(magic_len + 1)) + "\" is not a number");
    if (*version != kSweepFileVersion)
        return fail("line 1: unsupported sweep file version " + std::to_string(*version) + " (this reader reads version " +
                    std::to_string(kSweepFileVersion) + ")");
    return {};
}

/// One header line into `h`: true when it is the "data" line that ends the header.
Result<bool> read_header_line(std::string_view line, Header& h, Keys& seen) {
    if (!header_text_ok(line)) return fail("control character in the header (a text-mode transfer or a damaged file?)");
    const std::size_t space = line.find(' ');
    const std::string_view key = line.substr(0, space);
    const std::string_view value = space == std::string::npos ? std::string_view() : line.substr(space + 1);
    if (key.empty()) return fail("empty key");
    if (seen.count(key) != 0) return fail("duplicate key \"" + std::string(key) + "\"");
    seen.insert(std::string(key));
    if (key == "data") {
        const auto n = parse_int<std::uint64_t>(value);
        if (!n) return fail("data: \"" + std::string(value) + "\" is not a byte count");
        h.data_bytes = *n;
        return true;
    }
    if (key.rfind(kNotePrefix, 0) == 0) {
        if (key.size() == kNotePrefix.size()) return fail("note key without a name");
        h.meta.notes.emplace_back(std::string(key.substr(kNotePrefix.size())), std::string(value));
        return false;
    }
    const auto handler = handlers().find(key);
    if (handler == handlers().end())
        return fail("unknown key \"" + std::string(key) + "\" (version " + std::to_string(kSweepFileVersion) +
                    " defines no such key)");
    if (key.rfind(kTruthPrefix, 0) == 0) h.truth_keys.insert(std::string(key));
    if (auto e = handler->second(h, value)) return fail(std::string(key) + ": \"" + std::string(value) + "\" " + *e);
    return false;
}

/// The header lines up to "data <bytes>".
Result<> read_header_lines(Reader& reader, Header& h, Keys& seen) {
    for (int line_no = 2; line_no <= kSweepFileMaxHeaderLines + 1; ++line_no) {
        const std::string where = "line " + std::to_string(line_no) + ": ";
        const auto line = reader.line(kSweepFileMaxHeaderLine);
        if (!line) {
            if (reader.too_long())
                return fail(where + "longer than " + std::to_string(kSweepFileMaxHeaderLine) + " bytes (a damaged header?)");
            return fail(where + "truncated in the header (no \"data\" line)");
        }
        const Result<bool> data_line = read_header_line(*line, h, seen);
        if (!data_line) return tl::unexpected(data_line.error().with_context(where));
        if (*data_line) return {};
    }
    return fail("header: more than " + std::to_string(kSweepFileMaxHeaderLines) + " lines without a \"data\" line");
}

/// The header checked as a whole: its geometry and the sizes of its payload.
struct HeaderLayout {
    ScanGeometry geometry;
    std::uint64_t rays = 0;
    std::uint64_t payload_bytes = 0;
};

Result<HeaderLayout> check_header(Header& h, const Keys& seen) {
    for (const std::string_view key : kRequired)
        if (seen.count(key) == 0) return fail("header: missing key \"" + std::string(key) + "\"");
    if (!h.truth_keys.empty()) {
        for (const auto& [key, handler] : handlers())
            if (key.rfind(kTruthPrefix, 0) == 0 && h.truth_keys.count(key) == 0)
                return fail("header: truth is incomplete: missing key \"" + key + "\"");
        if (h.truth.tilt_axis.norm() == 0.0) return fail("header: truth.tilt_axis is zero");
        h.meta.truth = h.truth;
    }
    const Result<ScanGeometry> geometry = ScanGeometry::from_pp(h.pp);
    if (!geometry) return fail("header: geometry: " + geometry.error().message);
    HeaderLayout l{geometry->with_scan_period_s(h.scan_period_s)};
    if (h.steps != l.geometry.step_count())
        return fail("header: steps " + std::to_string(h.steps) + " does not match amax - amin + 1 = " +
                    std::to_string(l.geometry.step_count()));
    l.rays = h.scans * static_cast<std::uint64_t>(h.steps);  // < 1e8 · 2^31: no overflow
    if (l.rays > kMaxRays) return fail("header: " + std::to_string(l.rays) + " rays exceed the format's limit");
    l.payload_bytes = h.scans * kBytesPerScan + l.rays * kBytesPerRay;
    if (h.data_bytes != l.payload_bytes)
        return fail("header: data declares " + std::to_string(h.data_bytes) + " bytes, " + std::to_string(h.scans) +
                    " scans of " + std::to_string(h.steps) + " steps need " + std::to_string(l.payload_bytes));
    return l;
}

/// The payload's arrays, in file order, as the sweep and its scan arrays hold them.
struct Payload {
    Sweep& sweep;
    std::vector<std::uint64_t>& seq;
    std::vector<double>& stamp;
    void resize(std::uint64_t scans) {
        sweep.resize(static_cast<Eigen::Index>(scans));
        seq.resize(scans);
        stamp.resize(scans);
    }
    [[nodiscard]] std::array<Eigen::ArrayXd*, 5> ray_arrays() const {
        return {&sweep.range_m, &sweep.time_s, &sweep.pan_rad, &sweep.pan_sigma_rad, &sweep.tilt_rad};
    }
};

/// Straight into the arrays (one allocation, no copy); the bytes read.
std::uint64_t read_payload_direct(Reader& reader, const Header& h, const HeaderLayout& l, Payload& out, bool& complete) {
    out.resize(h.scans);
    std::uint64_t got = 0;
    const auto region = [&](auto* values, std::uint64_t count) {
        const std::uint64_t bytes = count * sizeof(*values);
        auto* raw = reinterpret_cast<std::byte*>(values);
        const std::uint64_t n = reader.into(raw, bytes);
        got += n;
        if (n < bytes) return false;
        if constexpr (std::endian::native != std::endian::little) read_le(raw, values, count);
        return true;
    };
    complete = region(out.seq.data(), h.scans) && region(out.stamp.data(), h.scans);
    for (Eigen::ArrayXd* a : out.ray_arrays()) complete = complete && region(a->data(), l.rays);
    complete = complete && region(out.sweep.intensity.data(), l.rays);
    return got;
}

/// Chunk by chunk into a buffer that grows with what arrives, then into the arrays; the bytes read.
std::uint64_t read_payload_buffered(Reader& reader, const Header& h, const HeaderLayout& l, Payload& out) {
    std::vector<std::byte> payload;
    const std::uint64_t got = reader.bytes(payload, l.payload_bytes);
    if (got < l.payload_bytes) return got;
    out.resize(h.scans);
    const std::byte* p = payload.data();
    read_le(p, out.seq.data(), h.scans);
    p += 8 * h.scans;
    read_le(p, out.stamp.data(), h.scans);
    p += 8 * h.scans;
    for (Eigen::ArrayXd* a : out.ray_arrays()) {
        read_le(p, a->data(), l.rays);
        p += 8 * l.rays;
    }
    read_le(p, out.sweep.intensity.data(), l.rays);
    return got;
}

/// The payload. Where the stream can say how much it holds and it holds enough, the arrays are
/// read straight into the sweep. Otherwise (a pipe, or a file too short for its header) through
/// a buffer, so a size the data does not back is found out as truncation, not allocated.
Result<> read_payload(Reader& reader, const Header& h, const HeaderLayout& l, Payload& out) {
    const std::uint64_t payload_start = reader.offset();
    const auto available = reader.available();
    bool complete = false;
    std::uint64_t got = 0;
    if (available && *available >= l.payload_bytes) {
        got = read_payload_direct(reader, h, l, out, complete);
    } else {
        got = read_payload_buffered(reader, h, l, out);
        complete = got >= l.payload_bytes;
    }
    if (complete) return {};
    std::uint64_t at = 0;
    const char* region = "data";
    for (const ArraySpec& a : kArrays) {
        const std::uint64_t size = (a.per_scan ? h.scans : l.rays) * a.element_bytes;
        if (got < at + size) {
            region = a.name;
            break;
        }
        at += size;
    }
    return fail("byte " + std::to_string(payload_start + got) + ": truncated in the data (array " + region + ", " +
                std::to_string(got) + " of " + std::to_string(l.payload_bytes) + " bytes)");
}

/// The trailer "crc32 <8 hex digits>" against the checksum of every byte before it.
Result<> check_trailer(Reader& reader) {
    const std::uint32_t computed = reader.crc();
    const std::uint64_t trailer_at = reader.offset();
    const auto trailer = reader.line(32);
    if (!trailer) return fail("byte " + std::to_string(trailer_at) + ": truncated before the checksum line");
    const std::string_view t(*trailer);
    std::uint32_t stored = 0;
    // Exactly 8 lowercase hex digits: one spelling per value, so a flipped case bit is damage too.
    const bool shape = t.size() == 14 && t.rfind("crc32 ", 0) == 0 &&
                       std::all_of(t.begin() + 6, t.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
    const auto r = shape ? std::from_chars(t.data() + 6, t.data() + t.size(), stored, 16)
                         : std::from_chars_result{t.data(), std::errc::invalid_argument};
    if (r.ec != std::errc() || r.ptr != t.data() + t.size())
        return fail("byte " + std::to_string(trailer_at) + ": \"" + std::string(t.substr(0, 32)) +
                    "\" is not a \"crc32 <8 hex digits>\" line");
    if (stored != computed) {
        char buf[128];
        std::snprintf(buf, sizeof buf, "checksum mismatch: the file says %08x, its bytes give %08x (a damaged file)", stored,
                      computed);
        return fail(buf);
    }
    return {};
}

Result<> read_sweep_parts(std::istream& in, Sweep& sweep, SweepFileMeta& meta) {
    Reader reader(in);
    if (Result<> r = read_magic(reader); !r) return r;
    Header h;
    Keys seen;
    if (Result<> r = read_header_lines(reader, h, seen); !r) return r;
    const Result<HeaderLayout> layout = check_header(h, seen);
    if (!layout) return tl::unexpected(layout.error());
    sweep.geometry = layout->geometry;
    sweep.epoch_ns = h.epoch_ns;
    sweep.scan_times_settled = h.scan_times_settled;
    std::vector<std::uint64_t> seq;
    std::vector<double> stamp;
    Payload payload{sweep, seq, stamp};
    if (Result<> r = read_payload(reader, h, *layout, payload); !r) return r;
    if (Result<> r = check_trailer(reader); !r) return r;
    for (std::size_t i = 0; i < h.scans; ++i) sweep.scans[i] = {seq[i], stamp[i]};
    if (auto checked = sweep.check(); !checked) return fail("invalid sweep: " + checked.error().message);
    meta = std::move(h.meta);
    return {};
}

SweepReadResult failed_read(std::string message) {
    SweepReadResult r;
    r.error = std::move(message);
    return r;
}

SweepReadResult read_sweep_unguarded(std::istream& in) {
    Sweep sweep;
    SweepFileMeta meta;
    if (Result<> r = read_sweep_parts(in, sweep, meta); !r) return failed_read(std::move(r.error().message));
    SweepReadResult result;
    result.meta = std::move(meta);
    result.sweep = std::move(sweep);
    return result;
}

/// Appends "key value\n" header lines.
struct HeaderLines {
    std::string text;
    void put(std::string_view key, const std::string& value) { text.append(key).append(" ").append(value).append("\n"); }
};

/// The truth.* lines of the installation `t`; throws std::invalid_argument for one not finite.
void put_truth(HeaderLines& h, const RigInstallation& t) {
    const auto vec = [](const Eigen::Vector3d& v) {
        return format_double(v.x()) + " " + format_double(v.y()) + " " + format_double(v.z());
    };
    const double scalars[] = {t.alpha_rad, t.gamma_rad, t.psi_rad, t.range_offset_m, t.latency_s, t.tilt_zero_error_rad};
    if (!std::all_of(std::begin(scalars), std::end(scalars), [](double v) { return std::isfinite(v); }) ||
        !t.t_m.allFinite() || !t.tilt_lever_arm_m.allFinite() || !t.tilt_axis.allFinite() || t.tilt_axis.norm() == 0.0)
        throw std::invalid_argument("write_sweep: the truth installation has a non-finite value or a zero tilt axis");
    h.put("truth.alpha_rad", format_double(t.alpha_rad));
    h.put("truth.gamma_rad", format_double(t.gamma_rad));
    h.put("truth.psi_rad", format_double(t.psi_rad));
    h.put("truth.t_m", vec(t.t_m));
    h.put("truth.range_offset_m", format_double(t.range_offset_m));
    h.put("truth.latency_s", format_double(t.latency_s));
    h.put("truth.tilt_lever_arm_m", vec(t.tilt_lever_arm_m));
    h.put("truth.tilt_zero_error_rad", format_double(t.tilt_zero_error_rad));
    h.put("truth.tilt_axis", vec(t.tilt_axis));
}

/// The header of `sweep`, from the magic line to the "data" line; throws std::invalid_argument
/// for meta that cannot be written.
std::string header_of(const Sweep& sweep, const SweepFileMeta& meta) {
    HeaderLines h{std::string(kSweepFileMagic) + " " + std::to_string(kSweepFileVersion) + "\n"};
    if (!meta.source.empty()) h.put("source", meta.source);
    if (!meta.created_utc.empty()) h.put("created_utc", meta.created_utc);
    if (!meta.device.empty()) h.put("device", meta.device);
    const PpValues& pp = sweep.geometry.pp();
    h.put("dmin_mm", std::to_string(pp.dmin_mm));
    h.put("dmax_mm", std::to_string(pp.dmax_mm));
    h.put("ares", std::to_string(pp.ares));
    h.put("amin", std::to_string(pp.amin));
    h.put("amax", std::to_string(pp.amax));
    h.put("afrt", std::to_string(pp.afrt));
    h.put("scan_rpm", std::to_string(pp.scan_rpm));
    h.put("scan_period_s", format_double(sweep.geometry.scan_period_s()));
    h.put("epoch_ns", std::to_string(sweep.epoch_ns));
    h.put("scans", std::to_string(sweep.scan_count()));
    h.put("steps", std::to_string(sweep.steps_per_scan()));
    if (!sweep.scan_times_settled) h.put("scan_times_settled", "false");
    if (meta.truth) put_truth(h, *meta.truth);
    std::set<std::string> note_keys;
    for (const auto& [key, value] : meta.notes) {
        if (key.empty() || key.find(' ') != std::string::npos || !header_text_ok(key) || !header_text_ok(value))
            throw std::invalid_argument("write_sweep: note \"" + key + "\": keys need a name without spaces, values no newline");
        if (!note_keys.insert(key).second) throw std::invalid_argument("write_sweep: note \"" + key + "\" given twice");
        h.put(std::string(kNotePrefix) + key, value);
    }
    const auto scans = static_cast<std::uint64_t>(sweep.scan_count());
    const auto rays = static_cast<std::uint64_t>(sweep.ray_count());
    h.put("data", std::to_string(scans * kBytesPerScan + rays * kBytesPerRay));
    return std::move(h.text);
}

/// Writes the payload's arrays in file order, one block each; the CRC continued over them.
std::uint32_t write_payload(std::ostream& out, const Sweep& sweep, std::uint32_t crc) {
    const auto rays = static_cast<std::uint64_t>(sweep.ray_count());
    std::vector<std::byte> block;
    const auto emit = [&] {
        crc = sweep_file_crc32(block, crc);
        out.write(reinterpret_cast<const char*>(block.data()), static_cast<std::streamsize>(block.size()));
        block.clear();
    };
    std::vector<std::uint64_t> seq;
    std::vector<double> stamp;
    for (const SweepScan& s : sweep.scans) {
        seq.push_back(s.seq);
        stamp.push_back(s.stamp_s);
    }
    append_le(block, seq.data(), seq.size());
    append_le(block, stamp.data(), stamp.size());
    emit();
    for (const Eigen::ArrayXd* a : {&sweep.range_m, &sweep.time_s, &sweep.pan_rad, &sweep.pan_sigma_rad, &sweep.tilt_rad}) {
        append_le(block, a->data(), rays);
        emit();
    }
    append_le(block, sweep.intensity.data(), rays);
    emit();
    return crc;
}

}  // namespace

std::uint32_t sweep_file_crc32(std::span<const std::byte> bytes, std::uint32_t crc) noexcept {
    std::uint32_t c = ~crc;
    const std::byte* p = bytes.data();
    std::size_t n = bytes.size();
    const auto& t = kCrc.t;
    while (n >= 4) {
        c ^= std::to_integer<std::uint32_t>(p[0]) | (std::to_integer<std::uint32_t>(p[1]) << 8) |
             (std::to_integer<std::uint32_t>(p[2]) << 16) | (std::to_integer<std::uint32_t>(p[3]) << 24);
        c = t[3][c & 0xFFU] ^ t[2][(c >> 8) & 0xFFU] ^ t[1][(c >> 16) & 0xFFU] ^ t[0][c >> 24];
        p += 4;
        n -= 4;
    }
    while (n-- > 0) c = t[0][(c ^ std::to_integer<std::uint32_t>(*p++)) & 0xFFU] ^ (c >> 8);
    return ~c;
}

void write_sweep(std::ostream& out, const Sweep& sweep, const SweepFileMeta& meta) {
    if (auto checked = sweep.check(); !checked) throw std::invalid_argument("write_sweep: " + checked.error().message);
    for (const auto* text : {&meta.source, &meta.created_utc, &meta.device})
        if (!header_text_ok(*text)) throw std::invalid_argument("write_sweep: meta text has a newline or control character");
    const std::string header = header_of(sweep, meta);
    const std::uint32_t crc = sweep_file_crc32(std::as_bytes(std::span(header.data(), header.size())));
    out.write(header.data(), static_cast<std::streamsize>(header.size()));
    char trailer[32];
    const int len = std::snprintf(trailer, sizeof trailer, "crc32 %08x\n", write_payload(out, sweep, crc));
    out.write(trailer, len);
    out.flush();
    if (!out) throw std::runtime_error("write_sweep: the stream failed");
}

SweepReadResult read_sweep(std::istream& in) {
    try {
        return read_sweep_unguarded(in);
    } catch (const std::bad_alloc&) {
        return failed_read("out of memory while reading the sweep");
    } catch (const std::exception& e) {
        return failed_read(std::string("reading the sweep: ") + e.what());
    } catch (...) {
        return failed_read("reading the sweep: unknown failure of the stream");
    }
}

}  // namespace r2d::calib
