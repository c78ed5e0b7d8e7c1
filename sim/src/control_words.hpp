// Internal to r2d_sim: the word splitting and integer parsing shared by the UTM-30LX's and
// the PTU's control requests (control.cpp, ptu_control.cpp).
#pragma once

#include <charconv>
#include <cstdint>
#include <string_view>
#include <system_error>
#include <vector>

namespace r2d::sim::detail {

/// The words of a request line, split at spaces and tabs.
inline std::vector<std::string_view> split_words(std::string_view s) {
    std::vector<std::string_view> words;
    std::size_t i = 0;
    while (i < s.size()) {
        while (i < s.size() && (s[i] == ' ' || s[i] == '\t')) ++i;
        const std::size_t b = i;
        while (i < s.size() && s[i] != ' ' && s[i] != '\t') ++i;
        if (i > b) words.push_back(s.substr(b, i - b));
    }
    return words;
}

/// A whole-word decimal integer in [min, max]; `out` is untouched on failure.
inline bool parse_int(std::string_view s, std::int64_t min, std::int64_t max, std::int64_t& out) {
    std::int64_t v = 0;
    const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (ec != std::errc{} || end != s.data() + s.size() || v < min || v > max) return false;
    out = v;
    return true;
}

}  // namespace r2d::sim::detail
