// Untrusted JSON text to a value, with the nesting bound every reader of files, requests and
// protocol lines needs (see text::json_nesting_depth).
#pragma once

#include "r2d/common/result.hpp"

#include <nlohmann/json.hpp>

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace r2d::text {

/// Why JSON text or a JSON file was refused. `message` is a sentence without a prefix and
/// without the path (the caller adds what it read): "cannot open: No such file or directory",
/// "larger than 1048576 bytes", "nested deeper than 64 levels", or nlohmann's message without
/// its "[json.exception...] " tag ("parse error at line 1, column 3: ...").
struct JsonTextError {
    enum class Kind : std::uint8_t { cannot_read, too_large, too_deep, malformed };
    Kind kind = Kind::malformed;
    std::string message;
};

/// Parses `text` as one JSON value; refuses text nested deeper than `max_depth` before parsing
/// it. Never throws.
[[nodiscard]] Expected<nlohmann::json, JsonTextError> parse_json_bounded(std::string_view text, std::size_t max_depth);

/// Reads a whole JSON file of at most `max_bytes` and parses it as parse_json_bounded does.
[[nodiscard]] Expected<nlohmann::json, JsonTextError> read_json_file(const std::string& path, std::size_t max_bytes,
                                                                    std::size_t max_depth);

/// nlohmann's exception text without its "[json.exception.parse_error.101] " tag.
[[nodiscard]] std::string without_json_exception_tag(std::string_view what);

}  // namespace r2d::text
