// The control protocol's request side, as r2dlidard's control server reads it: line framing
// (client::LineFramer, the daemon's per-client framer) and the request parser and validator
// (client::parse_request). Properties: the same lines (and too-long reports) whether the bytes
// arrive in one chunk, at fuzzer-chosen cuts or a byte at a time; the framer holds at most its
// limit; a refused request carries a reason and its ERROR object serialises; an accepted request
// serialised with to_json + dump_line parses back to the same request. Flag 6: a small line
// limit (64 bytes) instead of the daemon's default.
#include "fuzz_util.hpp"

#include "r2d/client/protocol.hpp"
#include "r2d/client/requests.hpp"

#include <string>

namespace {

namespace rc = r2d::client;

std::string frame(std::size_t max_line, const std::vector<std::string_view>& chunks, std::vector<std::string>& lines) {
    rc::LineFramer framer(max_line);
    std::string transcript;
    for (std::string_view chunk : chunks) {
        while (!chunk.empty()) {
            std::size_t consumed = 0;
            const auto line = framer.feed(std::span<const char>(chunk.data(), chunk.size()), consumed);
            R2D_FUZZ_CHECK(consumed <= chunk.size(), "framer consumed more than it was given");
            R2D_FUZZ_CHECK(consumed > 0 || line, "framer made no progress");
            chunk.remove_prefix(consumed);
            R2D_FUZZ_CHECK(framer.pending() <= max_line + 1,
                           "framer holds " + std::to_string(framer.pending()) + " bytes, limit " + std::to_string(max_line));
            if (!line) continue;
            if (line->too_long) {
                R2D_FUZZ_CHECK(line->text.empty(), "a too-long line with text");
                transcript += "too long\n";
            } else {
                R2D_FUZZ_CHECK(line->text.size() <= max_line, "a line of " + std::to_string(line->text.size()) + " bytes passed");
                transcript += "[" + line->text + "]\n";
                lines.push_back(line->text);
            }
        }
    }
    return transcript;
}

void check_request(const std::string& line) {
    const auto parsed = rc::parse_request(line);
    if (!parsed) {
        R2D_FUZZ_CHECK(!parsed.error().reason.empty(), "a refusal without a reason for " + r2d::fuzz::escaped(line));
        (void)rc::dump_line(rc::error_json(parsed.error()));
        return;
    }
    const auto& ok = *parsed;
    R2D_FUZZ_CHECK(!rc::request_class(ok.request).empty(), "an accepted request without a class");
    const nlohmann::json j = rc::to_json(ok.request, ok.id);
    const std::string text = rc::dump_line(j);
    const auto again = rc::parse_request(text);
    const rc::ParsedRequest* back = again ? &*again : nullptr;
    R2D_FUZZ_CHECK(back != nullptr, "serialised request " + text + " is refused: " + (back ? std::string() : again.error().reason));
    R2D_FUZZ_CHECK(rc::to_json(back->request, back->id) == j, "request " + text + " does not read back the same");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const auto in = r2d::fuzz::ChunkedInput::parse(data, size);
    const std::size_t max_line = in.flag6 ? 64 : rc::default_max_request_bytes;
    std::vector<std::string> lines, ignored;
    const std::string whole = frame(max_line, {in.stream}, lines);
    const std::string cut = frame(max_line, in.chunks(), ignored);
    R2D_FUZZ_CHECK(whole == cut, "one chunk:\n" + whole + "cut:\n" + cut);
    if (in.flag7) {
        const std::string bytes = frame(max_line, in.bytes(), ignored);
        R2D_FUZZ_CHECK(whole == bytes, "one chunk:\n" + whole + "byte by byte:\n" + bytes);
    }
    for (const std::string& line : lines) check_request(line);
    return 0;
}
