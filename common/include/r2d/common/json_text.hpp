// Untrusted JSON text to a value, with the nesting bound every reader of files, requests and
// protocol lines needs (see text::json_nesting_depth).
#pragma once

#include <nlohmann/json.hpp>

#include <cstddef>
#include <string>
#include <string_view>
#include <variant>

namespace r2d::text {

/// Parses `text` as one JSON value; refuses text nested deeper than `max_depth` before parsing
/// it. The error is a sentence without a prefix: "nested deeper than 64 levels", or nlohmann's
/// message without its "[json.exception...] " tag ("parse error at line 1, column 3: ...").
/// Never throws.
[[nodiscard]] std::variant<nlohmann::json, std::string> parse_json_bounded(std::string_view text, std::size_t max_depth);

/// Reads a whole JSON file of at most `max_bytes` and parses it as parse_json_bounded does. The
/// error names no path (the caller does): "cannot open: No such file or directory", "larger than
/// 1048576 bytes", "nested deeper than 64 levels", "parse error at ...".
[[nodiscard]] std::variant<nlohmann::json, std::string> read_json_file(const std::string& path, std::size_t max_bytes,
                                                                       std::size_t max_depth);

/// nlohmann's exception text without its "[json.exception.parse_error.101] " tag.
[[nodiscard]] std::string without_json_exception_tag(std::string_view what);

}  // namespace r2d::text
