// Escaped previews of device bytes, and bounded reading of untrusted JSON text and files.
#include "r2d/common/json_text.hpp"
#include "r2d/common/text.hpp"

#include <catch2/catch.hpp>

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <fstream>
#include <string>
#include <variant>

using namespace r2d::text;

TEST_CASE("escaped_preview: printable ASCII as is, every other byte as a hex escape, cut with an ellipsis", "[common][text]") {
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
    REQUIRE(ok);
    CHECK((*ok)["a"][1] == 2);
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
        REQUIRE_FALSE(got);
        CHECK(got.error().kind == r.kind);
        CHECK(got.error().message.rfind(r.error_starts, 0) == 0);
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
    const auto error_of = [](const r2d::Expected<nlohmann::json, JsonTextError>& r) {
        return r ? std::string("(parsed)") : r.error().message;
    };
    CHECK(error_of(read_json_file(dir + "/none.json", 1024, 8)) == "cannot open: No such file or directory");
    CHECK(error_of(read_json_file(write("big.json", "[" + std::string(200000, ' ') + "]"), 100000, 8)) == "larger than 100000 bytes");
    CHECK(error_of(read_json_file(write("deep.json", std::string(40, '[') + std::string(40, ']')), 1024, 32)) ==
          "nested deeper than 32 levels");
    CHECK(error_of(read_json_file(write("broken.json", "{\"a\" 1}"), 1024, 8)).rfind("parse error", 0) == 0);
    CHECK(error_of(read_json_file(dir, 1024, 8)).rfind("cannot read", 0) == 0);  // a directory opens but cannot be read
    const auto good = read_json_file(write("good.json", R"({"installation":{"latency_ms":1.5}})"), 1024, 8);
    REQUIRE(good);
    CHECK((*good)["installation"]["latency_ms"] == 1.5);
    for (const char* f : {"big.json", "deep.json", "broken.json", "good.json"}) std::remove((dir + "/" + f).c_str());
    ::rmdir(dir.c_str());
}

TEST_CASE("parse_host_port: endpoints as people write them, and what is wrong with the others", "[common][text]") {
    struct Good {
        const char* text;
        int min_port;
        const char* host;
        std::uint16_t port;
    };
    for (const Good& g : {Good{"127.0.0.1:10940", 1, "127.0.0.1", 10940}, Good{"[::1]:80", 1, "::1", 80},
                          Good{"localhost:1", 1, "localhost", 1}, Good{"ptu.local:4000", 1, "ptu.local", 4000},
                          Good{"0.0.0.0:0", 0, "0.0.0.0", 0}, Good{"[fe80::1]:65535", 1, "fe80::1", 65535}}) {
        CAPTURE(g.text);
        const auto hp = parse_host_port(g.text, g.min_port);
        REQUIRE(hp);
        CHECK(hp->host == g.host);
        CHECK(hp->port == g.port);
        CHECK(host_port_string(hp->host, hp->port) == g.text);
    }
    struct Bad {
        const char* text;
        int min_port;
        const char* error;
    };
    for (const Bad& b : {Bad{"localhost", 1, "no port: expected HOST:PORT"},
                         Bad{":80", 1, "no host: expected HOST:PORT"},
                         Bad{"host:", 1, "no port: expected HOST:PORT"},
                         Bad{"host:0", 1, "port 0 is outside 1..65535"},
                         Bad{"host:65536", 1, "port 65536 is outside 1..65535"},
                         Bad{"host:99999999999999999999", 1, "port '99999999999999999999' is not a number 1..65535"},
                         Bad{"host:8x", 1, "port '8x' is not a number 1..65535"},
                         Bad{"host:-1", 0, "port '-1' is not a number 1..65535"},
                         Bad{"::1:80", 1, "an IPv6 address must be in brackets, e.g. [::1]:PORT"},
                         Bad{"[::1:80", 1, "an IPv6 address lacks its closing ']'"},
                         Bad{"[::1]80", 1, "no port: expected [ADDRESS]:PORT"},
                         Bad{"[::1]", 1, "no port: expected [ADDRESS]:PORT"},
                         Bad{"[10.0.0.1]:80", 1, "'10.0.0.1' is not an IPv6 address"},
                         Bad{"", 1, "no port: expected HOST:PORT"}}) {
        CAPTURE(b.text);
        const auto hp = parse_host_port(b.text, b.min_port);
        REQUIRE_FALSE(hp);
        CHECK(hp.error().message == b.error);
    }
    CHECK(is_ipv4("10.1.2.3"));
    CHECK_FALSE(is_ipv4("10.1.2"));
    CHECK(is_ipv6("::ffff:10.1.2.3"));
    CHECK_FALSE(is_ipv6("10.1.2.3"));
}
