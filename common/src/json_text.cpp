#include "r2d/common/json_text.hpp"

#include "r2d/common/text.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <optional>
#include <utility>

namespace r2d::text {

namespace {

tl::unexpected<JsonTextError> refusal(JsonTextError::Kind kind, std::string message) {
    return tl::unexpected(JsonTextError{kind, std::move(message)});
}

}  // namespace

std::string without_json_exception_tag(std::string_view what) {
    if (what.rfind("[json.exception.", 0) == 0) {
        if (const auto close = what.find("] "); close != std::string_view::npos) what.remove_prefix(close + 2);
    }
    return std::string(what);
}

Expected<nlohmann::json, JsonTextError> read_json_file(const std::string& path, std::size_t max_bytes,
                                                     std::size_t max_depth) {
    const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) return refusal(JsonTextError::Kind::cannot_read, "cannot open: " + std::string(std::strerror(errno)));
    std::string bytes;
    std::optional<JsonTextError> error;
    char chunk[65536];
    for (;;) {
        const ssize_t n = ::read(fd, chunk, sizeof chunk);
        if (n < 0 && errno == EINTR) continue;
        if (n < 0) {
            error = JsonTextError{JsonTextError::Kind::cannot_read, "cannot read: " + std::string(std::strerror(errno))};
            break;
        }
        if (n == 0) break;
        bytes.append(chunk, static_cast<std::size_t>(n));
        if (bytes.size() > max_bytes) {
            error = JsonTextError{JsonTextError::Kind::too_large, "larger than " + std::to_string(max_bytes) + " bytes"};
            break;
        }
    }
    ::close(fd);
    if (error) return tl::unexpected(std::move(*error));
    return parse_json_bounded(bytes, max_depth);
}

Expected<nlohmann::json, JsonTextError> parse_json_bounded(std::string_view text, std::size_t max_depth) {
    if (json_nesting_depth(text, max_depth) > max_depth)
        return refusal(JsonTextError::Kind::too_deep, "nested deeper than " + std::to_string(max_depth) + " levels");
    try {
        return nlohmann::json::parse(text.begin(), text.end());
    } catch (const nlohmann::json::exception& e) {
        return refusal(JsonTextError::Kind::malformed, without_json_exception_tag(e.what()));
    } catch (const std::exception& e) {  // std::bad_alloc from a huge document
        return refusal(JsonTextError::Kind::too_large, e.what());
    }
}

}  // namespace r2d::text
