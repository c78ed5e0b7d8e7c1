// check_toml_bytes: what reaches toml++ is what it parses without undefined behaviour, and every
// refusal names FILE:LINE:COLUMN. Also read_config_file's size bound.
#include "r2d/config/toml_reader.hpp"

#include <catch2/catch.hpp>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <vector>

using r2d::config::check_toml_bytes;

namespace {

struct Empty {};

/// What parse_toml makes of `text` with a reader that accepts any table.
std::string parse_outcome(std::string_view text) {
    auto r = r2d::config::parse_toml<Empty>(text, "t.toml", [](const toml::table&, std::string_view) { return Empty{}; });
    return r ? "ok" : r.error().message;
}

}  // namespace

TEST_CASE("the TOML byte check: ASCII outside comments, valid UTF-8 inside them", "[config][bytes]") {
    struct Case {
        const char* name;
        std::string text;
        std::string error;  ///< "" = accepted; else the whole message
    };
    const std::vector<Case> cases = {
        {"plain ASCII", "a = 1\n[t]\nb = \"x y\" # note\n", ""},
        {"CRLF line ends", "a = 1\r\nb = 2\r\n", ""},
        {"tabs", "a\t=\t1\n", ""},
        {"UTF-8 in a comment", "a = 1 # 3.75° bias α, σ < 0.05\n", ""},
        {"a four-byte character in a comment", "# \xF0\x9F\x98\x80\n", ""},
        {"a \\u escape in a string", "name = \"J\\u00fcrgen\"\n", ""},
        {"'#' inside strings is no comment", "a = \"#\xC3\xA9\"\n", "t.toml:1:7: non-ASCII byte 0xC3 in a string: a configuration is ASCII except in comments (write other characters in strings as \\uXXXX escapes)"},
        {"'#' in a literal string", "a = '#' b = \"\xC2\xA7\"\n", "t.toml:1:14: non-ASCII byte 0xC2 in a string: a configuration is ASCII except in comments (write other characters in strings as \\uXXXX escapes)"},
        {"an escaped quote does not end a string", "a = \"\\\" #\xC2\xA7\"\n", "t.toml:1:10: non-ASCII byte 0xC2 in a string: a configuration is ASCII except in comments (write other characters in strings as \\uXXXX escapes)"},
        {"toml++ #190: a multi-line string's line-ending backslash then U+00A7", "s = \"\"\"\\\n\xC2\xA7\"\"\"\n", "t.toml:2:1: non-ASCII byte 0xC2 in a string: a configuration is ASCII except in comments (write other characters in strings as \\uXXXX escapes)"},
        {"toml++ #295: U+032A at the top level", "\xCC\xAA", "t.toml:1:1: non-ASCII byte 0xCC outside a string or comment: a configuration is ASCII except in comments (write other characters in strings as \\uXXXX escapes)"},
        {"a multi-line literal string ending in extra quotes", "a = '''x''''' # \xC2\xA7\nb = 1\n", ""},
        {"a multi-line basic string ending in extra quotes", "a = \"\"\"x\"\"\"\"\" # \xC2\xA7\n", ""},
        {"a comment ends at its line", "# \xC2\xA7\n\xC2\xA7 = 1\n", "t.toml:2:1: non-ASCII byte 0xC2 outside a string or comment: a configuration is ASCII except in comments (write other characters in strings as \\uXXXX escapes)"},
        {"columns count characters", "# \xC2\xA7\xC2\xA7\x01\n", "t.toml:1:5: control character 0x01 (TOML allows none but tab and line ends)"},
        {"a NUL byte", std::string("a = 1\0", 6), "t.toml:1:6: control character 0x00 (TOML allows none but tab and line ends)"},
        {"DEL", "a = 1\x7F\n", "t.toml:1:6: control character 0x7F (TOML allows none but tab and line ends)"},
        {"a bare carriage return", "a = 1\rb = 2\n", "t.toml:1:6: a carriage return not followed by a line feed"},
        {"a truncated UTF-8 sequence in a comment", "# \xE2\x82\n", "t.toml:1:3: invalid UTF-8 (byte 0xE2) in a comment"},
        {"an overlong encoding in a comment", "# \xC0\xAF\n", "t.toml:1:3: invalid UTF-8 (byte 0xC0) in a comment"},
        {"a UTF-16 surrogate in a comment", "# \xED\xA0\x80\n", "t.toml:1:3: invalid UTF-8 (byte 0xED) in a comment"},
        {"beyond U+10FFFF in a comment", "# \xF4\x90\x80\x80\n", "t.toml:1:3: invalid UTF-8 (byte 0xF4) in a comment"},
        {"a lone continuation byte in a comment", "# \x80\n", "t.toml:1:3: invalid UTF-8 (byte 0x80) in a comment"},
        {"a control character in a comment", "# a\x1b[31m\n", "t.toml:1:4: control character 0x1B (TOML allows none but tab and line ends)"},
        {"toml++ #301's '[:' stays a syntax error", "[:", "t.toml:1:2: "},
    };
    for (const Case& c : cases) {
        DYNAMIC_SECTION(c.name) {
            const auto checked = check_toml_bytes(c.text, "t.toml");
            const std::string outcome = parse_outcome(c.text);
            if (c.error.empty()) {
                CHECK(checked);
                CHECK(outcome.rfind("t.toml:", 0) != 0);  // not refused by the check (may be a TOML error)
            } else if (c.error.back() == ' ') {
                // Left to toml++: a syntax error with its position.
                CHECK(checked);
                CHECK(outcome.rfind(c.error, 0) == 0);
            } else {
                REQUIRE_FALSE(checked);
                CHECK(checked.error().message == c.error);
                CHECK(outcome == c.error);  // parse_toml refuses it before toml++ sees it
            }
        }
    }
}

TEST_CASE("every shipped configuration passes the byte check", "[config][bytes]") {
    std::size_t files = 0;
    for (const auto& entry : std::filesystem::recursive_directory_iterator(std::string(R2D_SOURCE_DIR) + "/config")) {
        if (entry.path().extension() != ".toml") continue;
        ++files;
        auto text = r2d::config::read_config_file(entry.path().string());
        REQUIRE(text);
        const auto checked = check_toml_bytes(*text, entry.path().string());
        if (!checked) FAIL(checked.error().message);
    }
    CHECK(files >= 4);
}

TEST_CASE("read_config_file refuses what is too large to be a configuration", "[config][file]") {
    const std::string path = std::filesystem::temp_directory_path() / ("r2d-config-" + std::to_string(::getpid()) + ".toml");
    {
        std::ofstream out(path, std::ios::binary);
        out << std::string(r2d::config::kMaxConfigBytes, '#');
    }
    auto fits = r2d::config::read_config_file(path);
    REQUIRE(fits);
    CHECK(fits->size() == r2d::config::kMaxConfigBytes);
    {
        std::ofstream out(path, std::ios::binary | std::ios::app);
        out << '#';
    }
    auto big = r2d::config::read_config_file(path);
    REQUIRE_FALSE(big);
    CHECK(big.error().message == path + ": larger than 1 MiB: not a configuration");
    std::filesystem::remove(path);
    // A device is no file: reading stops at the bound instead of filling memory.
    auto zero = r2d::config::read_config_file("/dev/zero");
    REQUIRE_FALSE(zero);
    CHECK(zero.error().message == "/dev/zero: larger than 1 MiB: not a configuration");
}
