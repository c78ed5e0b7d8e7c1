// Reading TOML configuration with errors a user can act on: every error names
// "FILE:LINE:COLUMN: key 'section.key': what is wrong", unknown keys are errors, and numbers are
// range-checked where they are read. Shared by r2dsim's configuration and r2dlidard's.
#pragma once

#include "r2d/config/error.hpp"

#include <Eigen/Core>
#include <toml++/toml.h>

#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <string_view>
#include <variant>

namespace r2d::config {

/// Thrown by TableReader while reading; parse_toml turns it into a ConfigError.
struct ConfigFailure : std::runtime_error {
    using std::runtime_error::runtime_error;
};

/// Reads one TOML table, remembering which keys were used so that the rest can be reported as
/// unknown. `prefix` is the table's dotted path ("" for the root), `file` names the source.
class TableReader {
public:
    TableReader(const toml::table& table, std::string prefix, std::string_view file)
        : table_(table), prefix_(std::move(prefix)), file_(file) {}

    [[noreturn]] void fail(const toml::node& node, std::string_view key, std::string_view what) const {
        fail_at(node.source(), key, what);
    }
    [[noreturn]] void fail_at(const toml::source_region& src, std::string_view key, std::string_view what) const;
    /// The dotted name of `key` in this table.
    [[nodiscard]] std::string full(std::string_view key) const {
        return prefix_.empty() ? std::string(key) : prefix_ + "." + std::string(key);
    }
    [[nodiscard]] std::string_view file() const noexcept { return file_; }
    [[nodiscard]] const toml::table& table() const noexcept { return table_; }

    /// The node of `key` (nullptr when absent), marking the key as known.
    const toml::node* find(std::string_view key);

    // Each reader leaves `out` alone when the key is absent, and fails with the key's position
    // when it has the wrong type or is out of range.
    void number(std::string_view key, double& out, double min, double max);
    template <class Int>
    void integer(std::string_view key, Int& out, std::int64_t min, std::int64_t max) {
        std::int64_t v = static_cast<std::int64_t>(out);
        if (integer_value(key, v, min, max)) out = static_cast<Int>(v);
    }
    void boolean(std::string_view key, bool& out);
    /// Printable ASCII only (names, paths, host:port).
    void string(std::string_view key, std::string& out);
    /// One of `choices`; `out` becomes its index.
    void choice(std::string_view key, std::initializer_list<std::string_view> choices, int& out);
    template <int N>
    void vector(std::string_view key, Eigen::Matrix<double, N, 1>& out) {
        const toml::node* n = find(key);
        if (!n) return;
        const toml::array* a = n->as_array();
        if (!a || a->size() != N) fail(*n, key, "expected an array of " + std::to_string(N) + " numbers");
        for (int i = 0; i < N; ++i) {
            const toml::node& e = *a->get(static_cast<std::size_t>(i));
            if (e.is_floating_point()) out[i] = e.as_floating_point()->get();
            else if (e.is_integer()) out[i] = static_cast<double>(e.as_integer()->get());
            else fail(e, key, "expected an array of " + std::to_string(N) + " numbers");
            if (!std::isfinite(out[i])) fail(e, key, "numbers must be finite");
        }
    }
    /// A sub-table; nullptr when absent.
    const toml::table* table(std::string_view key);

    /// Every key not read is an error.
    void reject_unknown() const;

private:
    bool integer_value(std::string_view key, std::int64_t& out, std::int64_t min, std::int64_t max);

    const toml::table& table_;
    std::string prefix_;
    std::string_view file_;
    std::set<std::string> used_;
};

/// The defence in front of toml++ 3.3 (Debian 12's), which reaches undefined behaviour on some
/// non-ASCII characters where it checks for white space: outside comments a configuration may
/// hold printable ASCII, tab and line ends only (other characters in strings are written as
/// \uXXXX escapes); comments may hold any valid UTF-8 but control characters, as TOML allows.
/// The error names FILE:LINE:COLUMN of the first offending byte.
[[nodiscard]] Result<> check_toml_bytes(std::string_view text, std::string_view source_name);

/// Parses TOML `text` from `source_name` and hands the root table to `read` (which returns the
/// configuration or throws ConfigFailure through a TableReader). Syntax errors and failures become
/// a ConfigError with the position.
template <class Config, class Read>
[[nodiscard]] Result<Config> parse_toml(std::string_view text, std::string_view source_name, Read&& read) {
    if (auto checked = check_toml_bytes(text, source_name); !checked) return tl::unexpected(std::move(checked.error()));
    try {
        const toml::table root = toml::parse(text, source_name);
        return read(root, source_name);
    } catch (const toml::parse_error& e) {
        return r2d::fail(std::string(source_name) + ':' + std::to_string(e.source().begin.line) + ':' +
                         std::to_string(e.source().begin.column) + ": " + std::string(e.description()));
    } catch (const ConfigFailure& e) {
        return r2d::fail(e.what());
    } catch (const std::exception& e) {
        return r2d::fail(std::string(source_name) + ": " + e.what());
    }
}

/// Largest configuration file read: far beyond any real one, and a bound on what a wrong path
/// (a device, a log) costs.
inline constexpr std::size_t kMaxConfigBytes = std::size_t{1} << 20;

/// The whole content of `path`, or an error naming it ("cannot open the file", "read error",
/// larger than kMaxConfigBytes).
[[nodiscard]] Result<std::string> read_config_file(const std::string& path);

}  // namespace r2d::config
