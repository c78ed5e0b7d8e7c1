// The programs' command-line facade (r2d/common/cli.hpp): what parses, what is refused, and
// that each property reaches CLI11.
#include "r2d/common/cli.hpp"

#include <catch2/catch.hpp>

#include <optional>
#include <string>
#include <vector>

namespace cli = r2d::cli;

namespace {

/// The values one command line binds.
struct Bound {
    int count = 7;
    double ratio = 1.0;
    double offset = 0.0;
    std::string kind = "a";
    std::string file;
    std::vector<std::string> fields;
    std::optional<double> pan;
    std::optional<unsigned long> seed;
    bool flag = false;
    std::string sub_word;
    std::vector<std::string> sub_words;
};

/// Parses `args` (after the program name) with every kind of option; the exit code, if any.
std::optional<int> parse(const std::vector<std::string>& args, Bound& b, std::vector<std::string>* remaining = nullptr) {
    cli::App app("test program");
    app.add_option("--count", b.count, "1..99")->check(cli::range(1, 99));
    app.add_option("--ratio", b.ratio, "> 0")->check(cli::positive());
    auto* offset = app.add_option("--offset", b.offset, ">= 0")->check(cli::non_negative())->capture_default_str();
    auto* kind = app.add_option("--kind", b.kind, "a or b")->check(cli::one_of({"a", "b"}));
    app.add_option("--file", b.file, "an existing file")->check(cli::existing_file());
    app.add_option("--fields", b.fields, "a list")->delimiter(',');
    app.add_option("--pan", b.pan, "optional");
    app.add_option("--seed", b.seed, "optional");
    auto* flag = app.add_flag("--flag", b.flag, "a flag");
    offset->excludes(kind);
    flag->needs(offset);
    cli::App* sub = app.add_subcommand("sub", "a subcommand");
    sub->add_option("word", b.sub_word, "required")->required();
    sub->add_option("rest", b.sub_words, "the rest");
    sub->prefix_command();
    std::vector<const char*> argv{"prog"};
    for (const std::string& a : args) argv.push_back(a.c_str());
    auto exit_code = app.parse(static_cast<int>(argv.size()), argv.data());
    if (remaining != nullptr && *sub) *remaining = sub->remaining();
    return exit_code;
}

}  // namespace

TEST_CASE("cli: options within their checks parse into the bound variables", "[common][cli]") {
    Bound b;
    REQUIRE_FALSE(parse({"--count", "99", "--ratio", "0.5", "--fields", "x,y,z", "--pan", "-12.5", "--seed", "42"}, b));
    CHECK(b.count == 99);
    CHECK(b.ratio == 0.5);
    CHECK(b.fields == std::vector<std::string>{"x", "y", "z"});
    REQUIRE(b.pan);
    CHECK(*b.pan == -12.5);
    REQUIRE(b.seed);
    CHECK(*b.seed == 42);
    CHECK(b.kind == "a");  // not given: the initial value stays

    Bound defaults;
    REQUIRE_FALSE(parse({}, defaults));
    CHECK_FALSE(defaults.pan);
    CHECK_FALSE(defaults.seed);
    CHECK(defaults.count == 7);
}

TEST_CASE("cli: each check, exclusion and requirement refuses with a non-zero exit code", "[common][cli]") {
    const std::vector<std::vector<std::string>> refused{
        {"--count", "0"},          {"--count", "100"},  {"--count", "x"},      {"--ratio", "0"},
        {"--ratio", "-1"},         {"--ratio", "abc"},  {"--offset", "-0.1"},  {"--kind", "c"},
        {"--file", "/nonexistent/r2d-cli-test"},         {"--offset", "1", "--kind", "a"},
        {"--flag"},                {"--no-such-option"}, {"sub"},              {"--pan"},
    };
    for (const auto& args : refused) {
        std::string line;
        for (const auto& a : args) line += a + " ";
        INFO("args: " << line);
        Bound b;
        const auto exit_code = parse(args, b);
        REQUIRE(exit_code);
        CHECK(*exit_code != 0);
    }
}

TEST_CASE("cli: edge values of the checks are accepted", "[common][cli]") {
    const std::vector<std::vector<std::string>> accepted{
        {"--count", "1"}, {"--count", "99"}, {"--ratio", "1e-9"}, {"--offset", "0"}, {"--offset", "2", "--flag"}, {"--kind", "b"},
    };
    for (const auto& args : accepted) {
        INFO("args: " << args.front() << " " << args.at(1));
        Bound b;
        CHECK_FALSE(parse(args, b));
    }
}

TEST_CASE("cli: --help exits 0, a subcommand is seen and keeps words that look like options", "[common][cli]") {
    Bound help;
    const auto help_code = parse({"--help"}, help);
    REQUIRE(help_code);
    CHECK(*help_code == 0);

    Bound b;
    std::vector<std::string> remaining;
    REQUIRE_FALSE(parse({"sub", "stall", "-1", "--count"}, b, &remaining));
    CHECK(b.sub_word == "stall");
    std::vector<std::string> words = b.sub_words;
    words.insert(words.end(), remaining.begin(), remaining.end());
    CHECK(words == std::vector<std::string>{"-1", "--count"});
    CHECK(b.count == 7);  // "--count" after the subcommand's words is a word, not the option
}
