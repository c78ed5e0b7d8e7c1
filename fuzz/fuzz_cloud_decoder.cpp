// The client side of the stream protocol: client::MessageDecoder (what r2dctl and mapping clients
// run on the daemon's bytes), CloudHeader::from_json and decode_points. Properties: the same
// messages, and the same refusal, whether the bytes arrive in one chunk, at fuzzer-chosen cuts or
// a byte at a time; a refusal is a ClientError with a message, never another exception; the heap
// follows the bytes received (not the sizes a header declares); an accepted header written back
// with to_json parses to itself; decode_points reads every accepted payload. The line limit is
// the control byte's bits 4-5 (64, 256, 1024 bytes or the default 1 MiB).
#include "fuzz_util.hpp"

#include "r2d/client/connection.hpp"

#include <string>

namespace {

namespace rc = r2d::client;

std::string payload_sum(const std::vector<std::byte>& payload) {
    std::uint64_t h = 1469598103934665603ULL;  // FNV-1a: the payload's bytes in a few characters
    for (const std::byte b : payload) h = (h ^ static_cast<std::uint8_t>(b)) * 1099511628211ULL;
    return std::to_string(h);
}

std::string describe(const rc::Message& m) {
    std::string s = "M " + m.cls + " " + m.json.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
    if (m.cloud) {
        const rc::CloudHeader& h = m.cloud->header;
        R2D_FUZZ_CHECK(m.cloud->payload.size() == h.bytes, "payload of " + std::to_string(m.cloud->payload.size()) +
                                                               " bytes for a header of " + std::to_string(h.bytes));
        const auto points = m.cloud->points();
        R2D_FUZZ_CHECK(points.size() == h.count, "decoded " + std::to_string(points.size()) + " of " + std::to_string(h.count) + " points");
        s += " payload " + payload_sum(m.cloud->payload);
        const nlohmann::json written = h.to_json();
        const auto back = rc::CloudHeader::from_json(written);
        R2D_FUZZ_CHECK(back.has_value(), "written header " + written.dump() + " is refused: " +
                                             (back ? std::string() : back.error().message));
        R2D_FUZZ_CHECK(back->to_json() == written, "header " + written.dump() + " does not read back the same");
    }
    return s + "\n";
}

struct Run {
    std::string transcript;
};

Run run(std::size_t max_line, const std::vector<std::string_view>& chunks) {
    Run out;
    const std::size_t heap_base = r2d::fuzz::heap_bytes();
    rc::MessageDecoder dec(max_line);
    std::size_t fed = 0;
    for (const std::string_view chunk : chunks) {
        fed += chunk.size();
        dec.feed(std::as_bytes(std::span<const char>(chunk.data(), chunk.size())));
        try {
            while (auto m = dec.next()) out.transcript += describe(*m);
        } catch (const rc::ClientError& e) {
            R2D_FUZZ_CHECK(std::string_view(e.what()).size() > 0, "a ClientError without a message");
            R2D_FUZZ_CHECK(e.kind() == rc::ClientError::Kind::protocol, "a decoding error that is not a protocol error");
            out.transcript += std::string("X ") + e.what() + "\n";
            return out;
        }
        // JSON values take a few dozen bytes per input byte; a declared payload takes nothing yet.
        const std::size_t heap = r2d::fuzz::heap_bytes();
        R2D_FUZZ_CHECK(heap <= heap_base + 64 * fed + (1u << 20),
                       "heap grew by " + std::to_string(heap - heap_base) + " bytes after " + std::to_string(fed) + " bytes");
    }
    return out;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const auto in = r2d::fuzz::ChunkedInput::parse(data, size);
    static constexpr std::size_t kLimits[] = {64, 256, 1024, std::size_t{1} << 20};
    const std::size_t max_line = kLimits[size > 0 ? (data[0] >> 4) & 3U : 3];
    const Run whole = run(max_line, {in.stream});
    const Run cut = run(max_line, in.chunks());
    R2D_FUZZ_CHECK(whole.transcript == cut.transcript, "one chunk:\n" + whole.transcript + "cut:\n" + cut.transcript);
    if (in.flag7) {
        const Run bytes = run(max_line, in.bytes());
        R2D_FUZZ_CHECK(whole.transcript == bytes.transcript, "one chunk:\n" + whole.transcript + "byte by byte:\n" + bytes.transcript);
    }
    return 0;
}
