// Command lines of the project's programs: a thin facade over CLI11 that compiles CLI11 once, in
// src/cli.cpp. CLI11 is header-only and its parser, help formatter and config reader are emitted
// into every translation unit that touches it; behind this facade only one does. The names follow
// CLI11's, so its documentation reads across.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace CLI {
class App;
class Option;
}  // namespace CLI

namespace r2d::cli {

/// A condition on an option's value, checked while parsing; a failure names the option.
class Check {
public:
    enum class Kind { int_range, real_range, positive, non_negative, one_of, existing_file };
    Kind kind = Kind::positive;
    double low = 0.0, high = 0.0;       ///< for the ranges, inclusive
    std::vector<std::string> allowed;   ///< for one_of
};

/// lo ≤ value ≤ hi.
[[nodiscard]] Check range(int lo, int hi);
[[nodiscard]] Check range(double lo, double hi);
/// value > 0.
[[nodiscard]] Check positive();
/// value ≥ 0.
[[nodiscard]] Check non_negative();
/// The value (each value of a list) is one of `allowed`.
[[nodiscard]] Check one_of(std::vector<std::string> allowed);
/// The value names a file that exists.
[[nodiscard]] Check existing_file();

/// One option or positional argument, for chaining its properties.
class Option {
public:
    explicit Option(CLI::Option* impl) noexcept : impl_(impl) {}
    Option* check(const Check& c);
    Option* required();
    Option* excludes(Option* other);
    Option* needs(Option* other);
    /// Shows the bound variable's initial value in --help.
    Option* capture_default_str();
    /// A list option also splits each value at `separator` ("--fields x,y,z").
    Option* delimiter(char separator);
    /// How many times the command line gave it (0: not given).
    [[nodiscard]] std::size_t count() const;

private:
    CLI::Option* impl_;
};

/// A program or one of its subcommands.
class App {
public:
    /// The program itself.
    explicit App(const std::string& description);
    ~App();
    App(const App&) = delete;
    App& operator=(const App&) = delete;

    /// An option ("--name,-n") or a positional ("name") bound to `value`. Instantiated in
    /// src/cli.cpp for the value types the programs bind (strings, integers, doubles, and
    /// std::optional and std::vector of them).
    template <class T>
    Option* add_option(const std::string& names, T& value, const std::string& help = {});
    /// A flag: `value` becomes true when given.
    Option* add_flag(const std::string& names, bool& value, const std::string& help = {});
    App* add_subcommand(const std::string& name, const std::string& description);
    /// Exactly `n` subcommands must be given.
    App* require_subcommand(int n);
    /// After its positionals, everything is left to remaining(), even words that look like options.
    App* prefix_command();
    /// The parent's options are also accepted after this subcommand's name.
    App* fallthrough();
    /// The words prefix_command() left over.
    [[nodiscard]] std::vector<std::string> remaining() const;
    /// True when the command line named this subcommand (the program: after parse()).
    explicit operator bool() const;

    /// Parses the command line. nullopt: go on. A value: the program should exit with it; CLI11
    /// has printed the help (0) or the error and a hint (its own non-zero codes).
    [[nodiscard]] std::optional<int> parse(int argc, const char* const* argv);

private:
    App(CLI::App* impl, App* root);
    Option* keep(CLI::Option* o);

    struct Owned;
    std::unique_ptr<Owned> owned_;  ///< the root's: CLI11's App, every Option and subcommand facade
    CLI::App* impl_;
    App* root_;
};

}  // namespace r2d::cli
