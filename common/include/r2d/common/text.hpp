// Text helpers with no dependency beyond the standard library, for codecs and drivers alike.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

namespace r2d::text {

/// The first `max_bytes` of `bytes` in single quotes for an error detail or a log line: printable
/// ASCII as is, every other byte (and the quote and backslash) as \xNN, "..." after the quote
/// when cut. A device's garbage must not put control characters into the journal.
[[nodiscard]] std::string escaped_preview(std::string_view bytes, std::size_t max_bytes = 24);

/// Deepest nesting of arrays and objects in JSON text, read without parsing (strings and their
/// escapes skipped; no validation), counting stops once it passes `limit`. nlohmann parses any
/// depth, but copying, comparing and dumping a value recurse once per level, so text nested
/// deep enough overflows the stack later: readers of untrusted JSON check this first
/// (r2d/common/json_text.hpp does both).
[[nodiscard]] std::size_t json_nesting_depth(std::string_view text, std::size_t limit) noexcept;

}  // namespace r2d::text
