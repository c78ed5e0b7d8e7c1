// Escaped previews of device bytes, and bounded reading of untrusted JSON text and files.
#include "r2d/common/json_text.hpp"
#include "r2d/common/text.hpp"

#include <catch2/catch.hpp>

#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <string>
#include <variant>

using namespace r2d::text;

TEST_CASE("escaped_preview: printable ASCII as is, every other byte as \\xNN, cut with ...", "[common][text]") {
    struct Row {
        std::string in;
        std::size_t max;
        std::string out;
    };
    const Row rows[] = {
        {"", 24, "''"},
        {"PP\r\n", 24, "'PP\\x0d\\x0a'"},
        {std::string("\x1b[2J\x07\0\xff", 7), 24, "'\\x1b[2J\\x07\\x00\\xff'"},
        {"it's a \\ back", 24, "'it\\x27s a \\x5c back'"},
        {"0123456789", 4, "'0123'..."},
        {"0123", 4, "'0123'"},
        {"\x80\xc3\xa9", 24, "'\\x80\\xc3\\xa9'"},
    };
    for (const Row& r : rows) {
        INFO(r.out);
        CHECK(escaped_preview(r.in, r.max) == r.out);
    }
}

TEST_CASE("json_nesting_depth counts brackets outside strings and stops past the limit", "[common][text]") {
    struct Row {
        std::string text;
        std::size_t limit, depth;
    };
    const Row rows[] = {
        {"", 8, 0},
        {"17", 8, 0},
        {"{}", 8, 1},
        {R"({"a":[1,{"b":[]}]})", 8, 4},
        {R"({"a":"[[[[[[[[[["})", 8, 1},          // brackets inside a string
        {R"({"a":"\"[[[[","b":[]})", 8, 2},      // an escaped quote does not end the string
        {"]]]]{", 8, 1},                          // unbalanced closers never go below zero
        {std::string(100000, '['), 64, 65},       // stops at the first level past the limit
    };
    for (const Row& r : rows) {
        INFO(r.text.substr(0, 40));
        CHECK(json_nesting_depth(r.text, r.limit) == r.depth);
    }
}

TEST_CASE("parse_json_bounded: a value, or one sentence for every refusal, never a throw", "[common][text]") {
    const auto ok = parse_json_bounded(R"({"a":[1,2]})", 2);
    REQUIRE(std::holds_alternative<nlohmann::json>(ok));
    CHECK(std::get<nlohmann::json>(ok)["a"][1] == 2);
    using Kind = JsonTextError::Kind;
    struct Row {
        std::string text;
        std::size_t depth;
        Kind kind;
        std::string error_starts;
    };
    const Row rows[] = {
        {R"({"a":[[1]]})", 2, Kind::too_deep, "nested deeper than 2 levels"},
        {std::string(100000, '[') + std::string(100000, ']'), 64, Kind::too_deep, "nested deeper than 64 levels"},
        {"{\"a\":", 8, Kind::malformed, "parse error at line 1, column 6"},
        {"", 8, Kind::malformed, "parse error at line 1, column 1"},
        {"{} {}", 8, Kind::malformed, "parse error at line 1, column 4"},
        {"\"\xff\"", 8, Kind::malformed, "parse error"},
    };
    for (const Row& r : rows) {
        INFO(r.text.substr(0, 40));
        const auto got = parse_json_bounded(r.text, r.depth);
        REQUIRE(std::holds_alternative<JsonTextError>(got));
        CHECK(std::get<JsonTextError>(got).kind == r.kind);
        CHECK(std::get<JsonTextError>(got).message.rfind(r.error_starts, 0) == 0);
    }
}

TEST_CASE("read_json_file: missing, oversize, deep and broken files are refused with their reason", "[common][text]") {
    char dir_template[] = "/tmp/r2d-text-XXXXXX";
    REQUIRE(::mkdtemp(dir_template) != nullptr);
    const std::string dir = dir_template;
    const auto write = [&](const std::string& name, const std::string& bytes) {
        std::ofstream(dir + "/" + name, std::ios::binary) << bytes;
        return dir + "/" + name;
    };
    const auto error_of = [](const std::variant<nlohmann::json, JsonTextError>& r) {
        return std::holds_alternative<JsonTextError>(r) ? std::get<JsonTextError>(r).message : std::string("(parsed)");
    };
    CHECK(error_of(read_json_file(dir + "/none.json", 1024, 8)) == "cannot open: No such file or directory");
    CHECK(error_of(read_json_file(write("big.json", "[" + std::string(200000, ' ') + "]"), 100000, 8)) == "larger than 100000 bytes");
    CHECK(error_of(read_json_file(write("deep.json", std::string(40, '[') + std::string(40, ']')), 1024, 32)) ==
          "nested deeper than 32 levels");
    CHECK(error_of(read_json_file(write("broken.json", "{\"a\" 1}"), 1024, 8)).rfind("parse error", 0) == 0);
    CHECK(error_of(read_json_file(dir, 1024, 8)).rfind("cannot read", 0) == 0);  // a directory opens but cannot be read
    const auto good = read_json_file(write("good.json", R"({"installation":{"latency_ms":1.5}})"), 1024, 8);
    REQUIRE(std::holds_alternative<nlohmann::json>(good));
    CHECK(std::get<nlohmann::json>(good)["installation"]["latency_ms"] == 1.5);
    for (const char* f : {"big.json", "deep.json", "broken.json", "good.json"}) std::remove((dir + "/" + f).c_str());
    ::rmdir(dir.c_str());
}
