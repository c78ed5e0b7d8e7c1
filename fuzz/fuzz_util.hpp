// Helpers shared by the libFuzzer targets: property checks that abort with a reason (so libFuzzer
// keeps the input and the log says which property broke), the fuzzer-chosen chunking of a byte
// stream, and the heap the process holds (ASan's allocator), for memory bounds.
#pragma once

#include <sanitizer/allocator_interface.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::fuzz {

[[noreturn]] inline void fail(const char* property, const std::string& detail) {
    std::fprintf(stderr, "\n*** property violated: %s\n*** %s\n", property, detail.c_str());
    std::fflush(stderr);
    std::abort();
}

#define R2D_FUZZ_CHECK(cond, detail)                                   \
    do {                                                               \
        if (!(cond)) ::r2d::fuzz::fail(#cond, std::string(detail));    \
    } while (false)

/// Bytes on the heap right now (ASan's count; what a memory bound is checked against).
[[nodiscard]] inline std::size_t heap_bytes() noexcept { return __sanitizer_get_current_allocated_bytes(); }

/// A fuzz input read as "control byte, split points, stream": the first byte's low 4 bits say how
/// many 2-byte split points follow (their values modulo the stream's size), bits 4 to 7 are
/// for the target (flags, a limit), the rest of the input is the byte stream. Seeds are a stream behind a
/// zero byte, so the stream bytes stay where the test vectors put them.
struct ChunkedInput {
    std::string_view stream;
    std::vector<std::size_t> cuts;   ///< sorted, unique, inside (0, stream.size())
    std::vector<std::size_t> picks;  ///< the same positions unsorted, as the input gives them
    bool flag6 = false;
    bool flag7 = false;

    static ChunkedInput parse(const std::uint8_t* data, std::size_t size) {
        ChunkedInput in;
        if (size == 0) return in;
        const std::uint8_t control = data[0];
        in.flag6 = (control & 0x40U) != 0;
        in.flag7 = (control & 0x80U) != 0;
        std::size_t pos = 1;
        std::vector<std::uint16_t> raw;
        for (unsigned i = 0; i < (control & 0x0FU) && pos + 2 <= size; ++i, pos += 2)
            raw.push_back(static_cast<std::uint16_t>(data[pos] | (data[pos + 1] << 8)));
        in.stream = std::string_view(reinterpret_cast<const char*>(data + pos), size - pos);
        if (in.stream.size() > 1)
            for (const std::uint16_t r : raw) in.cuts.push_back(1 + r % (in.stream.size() - 1));
        in.picks = in.cuts;
        std::sort(in.cuts.begin(), in.cuts.end());
        in.cuts.erase(std::unique(in.cuts.begin(), in.cuts.end()), in.cuts.end());
        return in;
    }

    /// The stream cut at `cuts`.
    [[nodiscard]] std::vector<std::string_view> chunks() const {
        std::vector<std::string_view> out;
        std::size_t from = 0;
        for (const std::size_t c : cuts) {
            out.push_back(stream.substr(from, c - from));
            from = c;
        }
        out.push_back(stream.substr(from));
        return out;
    }

    /// The stream one byte per chunk.
    [[nodiscard]] std::vector<std::string_view> bytes() const {
        std::vector<std::string_view> out;
        for (std::size_t i = 0; i < stream.size(); ++i) out.push_back(stream.substr(i, 1));
        return out;
    }
};

/// Deep JSON from a short input, for limits a few-kB input cannot reach: the value that starts
/// at byte `at` of `text` (a '[' or '{') wrapped in `levels` more arrays or {"a": ...} objects.
/// Any other byte there, or no matching bracket: the text as it is.
[[nodiscard]] inline std::string nested_json(std::string_view text, std::size_t at, std::size_t levels = 100'000) {
    if (at >= text.size() || (text[at] != '[' && text[at] != '{')) return std::string(text);
    // The matching bracket, strings skipped.
    std::size_t depth = 0, end = at;
    bool in_string = false;
    for (; end < text.size(); ++end) {
        const char c = text[end];
        if (in_string) {
            if (c == '\\') ++end;
            else if (c == '"') in_string = false;
        } else if (c == '"') {
            in_string = true;
        } else if (c == '[' || c == '{') {
            ++depth;
        } else if ((c == ']' || c == '}') && --depth == 0) {
            break;
        }
    }
    if (end >= text.size()) return std::string(text);
    const bool array = text[at] == '[';
    std::string out(text.substr(0, at));
    out.reserve(text.size() + levels * 6);
    for (std::size_t i = 0; i < levels; ++i) out += array ? "[" : "{\"a\":";
    out += text.substr(at, end + 1 - at);
    out.append(levels, array ? ']' : '}');
    out += text.substr(end + 1);
    return out;
}

/// Printable rendering of bytes for a violation report.
[[nodiscard]] inline std::string escaped(std::string_view s, std::size_t max = 200) {
    std::string out;
    for (std::size_t i = 0; i < s.size() && i < max; ++i) {
        const auto c = static_cast<unsigned char>(s[i]);
        if (c >= 0x20 && c < 0x7F && c != '\\') {
            out.push_back(static_cast<char>(c));
        } else {
            char buf[8];
            std::snprintf(buf, sizeof buf, "\\x%02x", c);
            out += buf;
        }
    }
    if (s.size() > max) out += "...";
    return out;
}

/// Feeds all of `in` to an incremental decoder (SCIP or PTU: feed() returning {outcome, consumed}),
/// calling `on(outcome)` after every result, and checks that feed() never takes more than it was
/// given and always makes progress: a result may consume nothing (an error that the bytes before
/// completed), two in a row never.
template <class Decoder, class On>
void feed_checked(Decoder& dec, std::string_view in, On&& on) {
    int idle = 0;
    while (!in.empty()) {
        const auto r = dec.feed(in);
        R2D_FUZZ_CHECK(r.consumed <= in.size(), "feed consumed more than it was given");
        idle = r.consumed == 0 ? idle + 1 : 0;
        R2D_FUZZ_CHECK(idle < 2 && (r.consumed > 0 || r.outcome != Decoder::Outcome::need_more),
                       "feed made no progress on " + escaped(in));
        in.remove_prefix(r.consumed);
        on(r.outcome);
    }
}

}  // namespace r2d::fuzz
