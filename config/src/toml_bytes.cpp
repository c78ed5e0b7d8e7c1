// The byte-level defence in front of toml++ (see check_toml_bytes in toml_reader.hpp).
#include "r2d/config/toml_reader.hpp"

#include <cstdio>

namespace r2d::config {

namespace {

/// Where the scan is, in the terms of an error message.
struct Cursor {
    std::string_view text;
    std::size_t at = 0;
    std::size_t line = 1;
    std::size_t column = 1;  ///< in characters (UTF-8 sequences count once)

    [[nodiscard]] bool done() const noexcept { return at >= text.size(); }
    [[nodiscard]] unsigned char peek(std::size_t ahead = 0) const noexcept {
        return at + ahead < text.size() ? static_cast<unsigned char>(text[at + ahead]) : 0;
    }
    [[nodiscard]] bool starts(std::string_view s) const noexcept { return text.substr(at, s.size()) == s; }
    void advance(std::size_t bytes = 1) noexcept {
        for (std::size_t i = 0; i < bytes && at < text.size(); ++i, ++at) {
            const auto c = static_cast<unsigned char>(text[at]);
            if (c == '\n') {
                ++line;
                column = 1;
            } else if ((c & 0xC0) != 0x80) {
                ++column;
            }
        }
    }
};

/// Length of the valid UTF-8 sequence of a non-ASCII character at the cursor, 0 when invalid.
std::size_t utf8_length(const Cursor& c) noexcept {
    const unsigned char b = c.peek();
    std::size_t n = 0;
    unsigned char lo = 0x80;
    unsigned char hi = 0xBF;
    if (b >= 0xC2 && b <= 0xDF) n = 2;
    else if (b >= 0xE0 && b <= 0xEF) {
        n = 3;
        if (b == 0xE0) lo = 0xA0;
        if (b == 0xED) hi = 0x9F;  // no surrogates
    } else if (b >= 0xF0 && b <= 0xF4) {
        n = 4;
        if (b == 0xF0) lo = 0x90;
        if (b == 0xF4) hi = 0x8F;
    } else {
        return 0;
    }
    for (std::size_t i = 1; i < n; ++i) {
        const unsigned char t = c.peek(i);
        if (t < (i == 1 ? lo : 0x80) || t > (i == 1 ? hi : 0xBF)) return 0;
    }
    return n;
}

enum class Region : std::uint8_t { code, comment, basic, multi_basic, literal, multi_literal };

/// The problem with the character at the cursor in `region`, or "" when it is allowed there.
std::string problem_at(const Cursor& c, Region region) {
    const unsigned char b = c.peek();
    char hex[8];
    std::snprintf(hex, sizeof hex, "0x%02X", b);
    if (b == '\r') return c.peek(1) == '\n' ? "" : "a carriage return not followed by a line feed";
    if (b == '\t' || b == '\n' || (b >= 0x20 && b < 0x7F)) return "";
    if (b < 0x80) return std::string("control character ") + hex + " (TOML allows none but tab and line ends)";
    if (region != Region::comment)
        return std::string("non-ASCII byte ") + hex + (region == Region::code ? " outside a string or comment" : " in a string") +
               ": a configuration is ASCII except in comments (write other characters in strings as \\uXXXX escapes)";
    if (utf8_length(c) == 0) return std::string("invalid UTF-8 (byte ") + hex + ") in a comment";
    return "";
}

/// The region that starts at the cursor (from code), with the bytes of its opening delimiter.
Region opening(const Cursor& c, std::size_t& delimiter_bytes) {
    delimiter_bytes = 1;
    if (c.starts("\"\"\"")) return delimiter_bytes = 3, Region::multi_basic;
    if (c.starts("'''")) return delimiter_bytes = 3, Region::multi_literal;
    switch (c.peek()) {
        case '#': return Region::comment;
        case '"': return Region::basic;
        case '\'': return Region::literal;
        default: return Region::code;
    }
}

/// Steps over one character of `region`; returns the region the scan is in after it.
Region step(Cursor& c, Region region) {
    const unsigned char b = c.peek();
    switch (region) {
        case Region::code: {
            std::size_t n = 1;
            const Region next = opening(c, n);
            c.advance(n);
            return next;
        }
        case Region::comment: c.advance(b >= 0x80 ? utf8_length(c) : 1); return b == '\n' ? Region::code : region;
        case Region::basic:
        case Region::multi_basic:
            if (b == '\\') {
                // The escaped character cannot end the string; one not allowed here is left for
                // the next check to report.
                c.advance();
                if (!c.done() && problem_at(c, region).empty()) c.advance();
                return region;
            }
            if (region == Region::basic) {
                c.advance();
                return b == '"' || b == '\n' ? Region::code : region;
            }
            break;
        case Region::literal: c.advance(); return b == '\'' || b == '\n' ? Region::code : region;
        case Region::multi_literal: break;
    }
    // Multi-line strings end at three quotes; up to two more belong to the string.
    const std::string_view close = region == Region::multi_basic ? "\"\"\"" : "'''";
    if (!c.starts(close)) {
        c.advance();
        return region;
    }
    c.advance(3);
    for (int extra = 0; extra < 2 && c.peek() == static_cast<unsigned char>(close[0]); ++extra) c.advance();
    return Region::code;
}

}  // namespace

Result<> check_toml_bytes(std::string_view text, std::string_view source_name) {
    Cursor c{text};
    Region region = Region::code;
    while (!c.done()) {
        if (std::string problem = problem_at(c, region); !problem.empty())
            return r2d::fail(std::string(source_name) + ':' + std::to_string(c.line) + ':' + std::to_string(c.column) + ": " +
                             problem);
        region = step(c, region);
    }
    return {};
}

}  // namespace r2d::config
