// PTU-D48E reply decoder (r2d::ptu::Decoder): what the unit (or anything on its port) sends back.
// The stream up to its first NUL byte is what the host sent (Decoder::expect), the rest the unit's
// bytes. Properties: the same replies, events and errors in one chunk, at fuzzer-chosen cuts or a
// byte at a time; every feed() makes progress; every error names its bytes or its reply; no more
// bytes are discarded than were fed; the decoder's heap stays bounded over a long stream (control
// bits 5 and 6: the unit's bytes after the first cut repeated to 64 KiB); every reply read again
// as its own command's (Decoder::retype_last_reply) is that command's reply or error.
#include "fuzz_util.hpp"

#include "r2d/ptu/decoder.hpp"

#include <string>

namespace {

using r2d::ptu::Decoder;

constexpr std::size_t kMaxHeapBytes = 256u << 10;

std::string opt(const auto& o) { return o ? std::to_string(static_cast<long long>(*o)) : std::string("-"); }

std::string describe(const r2d::ptu::Reply& r) {
    std::string s = "R " + std::to_string(static_cast<int>(r.kind)) + " " + r.request.text + (r.solicited ? " s" : " u") +
                    (r.echoed ? "e" : "") + " [" + r.text + "]" + (r.verbose ? "v" : "") + " hits";
    for (const auto a : r.limit_hits) s += std::to_string(static_cast<int>(a));
    s += " " + opt(r.position_counts) + " " + opt(r.speed_pos_per_s) + " " + opt(r.acceleration_pos_per_s2) + " " +
         (r.resolution_arcsec_per_position ? std::to_string(*r.resolution_arcsec_per_position) : "-") + " " + opt(r.echo_on) +
         " " + opt(r.feedback) + " " + opt(r.limit_mode) + " " + opt(r.control_mode) + " " + opt(r.continuous_pan) + " " +
         opt(r.step_mode) + " " +
         (r.unit_status ? std::to_string(r.unit_status->supply_voltage_v) + "," + opt(r.unit_status->head_temperature_degf) +
                              "," + opt(r.unit_status->pan_motor_temperature_degf) + "," +
                              opt(r.unit_status->tilt_motor_temperature_degf)
                        : "-");
    if (r.kind == r2d::ptu::ReplyKind::error)
        s += " err" + std::to_string(static_cast<int>(r.error.error)) + opt(r.error.axis) + opt(r.error.bound);
    return s + "\n";
}

struct Run {
    std::string transcript;
    std::size_t discarded = 0;
};

Run run(std::string_view sent, const std::vector<std::string_view>& chunks, bool record) {
    Run out;
    Decoder dec;
    dec.expect(sent);
    const std::size_t heap_base = r2d::fuzz::heap_bytes();
    std::size_t fed = 0;
    for (std::string_view in : chunks) {
        fed += in.size();
        r2d::fuzz::feed_checked(dec, in, [&](Decoder::Outcome outcome) {
            switch (outcome) {
                case Decoder::Outcome::reply: {
                    if (record) out.transcript += describe(dec.reply());
                    // Read again as the answer to the command it was matched to (the driver does
                    // this with an earlier command's after a timeout): same kind of outcome as
                    // a reply to that command, and the expectations behind it untouched.
                    const std::size_t queued = dec.expected_count();
                    const std::string again = dec.reply().request.text.empty() ? std::string() : dec.reply().request.text + " ";
                    if (again.empty()) break;
                    const Decoder::Outcome o = dec.retype_last_reply(again);
                    R2D_FUZZ_CHECK(o == Decoder::Outcome::reply || o == Decoder::Outcome::error, "retype gave need_more for " + again);
                    R2D_FUZZ_CHECK(dec.expected_count() == queued, "retype changed the expectations");
                    if (record) out.transcript += o == Decoder::Outcome::reply ? "T " + describe(dec.reply()) : "T error\n";
                    break;
                }
                case Decoder::Outcome::event:
                    if (record)
                        out.transcript += "V " + std::to_string(static_cast<int>(dec.event().kind)) + " " + dec.event().text + "\n";
                    break;
                case Decoder::Outcome::error: {
                    const auto& e = dec.error();
                    R2D_FUZZ_CHECK(e.discarded_bytes > 0 || !e.text.empty() || !e.request.text.empty(),
                                   "an error naming nothing, kind " + std::string(to_string(e.kind)));
                    out.discarded += e.discarded_bytes;
                    if (record)
                        out.transcript += "E " + std::string(to_string(e.kind)) + " " + e.request.text + " [" + e.text + "] d" +
                                          std::to_string(e.discarded_bytes) + "\n";
                    break;
                }
                case Decoder::Outcome::need_more: break;
            }
        });
        // Once per chunk: the allocator's count is not free.
        const std::size_t heap = r2d::fuzz::heap_bytes();
        R2D_FUZZ_CHECK(heap <= heap_base + kMaxHeapBytes, "decoder heap grew by " + std::to_string(heap - heap_base) + " bytes");
        R2D_FUZZ_CHECK(out.discarded <= fed, "discarded " + std::to_string(out.discarded) + " of " + std::to_string(fed) + " bytes");
    }
    return out;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    auto in = r2d::fuzz::ChunkedInput::parse(data, size);
    const std::size_t nul = in.stream.find('\0');
    const std::size_t skip = nul == std::string_view::npos ? 0 : nul + 1;
    const std::string_view sent = in.stream.substr(0, nul == std::string_view::npos ? 0 : nul);
    const std::string_view unit = in.stream.substr(skip);
    if (in.flag6 && size > 0 && (data[0] & 0x20U) != 0) {
        const std::size_t cut = in.cuts.empty() ? 0 : std::min(unit.size(), in.cuts.front());
        const std::string_view tail = unit.substr(cut);
        if (tail.empty()) return 0;
        std::string stream(unit.substr(0, cut));
        while (stream.size() < (64u << 10)) stream += tail;
        std::vector<std::string_view> chunks;
        for (std::size_t at = 0; at < stream.size(); at += 4096) chunks.push_back(std::string_view(stream).substr(at, 4096));
        (void)run(sent, chunks, false);
        return 0;
    }
    // Cuts inside the unit's bytes only.
    std::vector<std::string_view> chunks;
    std::size_t from = skip;
    for (const std::size_t c : in.cuts)
        if (c > from) {
            chunks.push_back(in.stream.substr(from, c - from));
            from = c;
        }
    chunks.push_back(in.stream.substr(from));
    const Run whole = run(sent, {unit}, true);
    const Run cut = run(sent, chunks, true);
    R2D_FUZZ_CHECK(whole.transcript == cut.transcript, "one chunk:\n" + whole.transcript + "cut:\n" + cut.transcript);
    if (in.flag7) {
        std::vector<std::string_view> bytes;
        for (std::size_t i = 0; i < unit.size(); ++i) bytes.push_back(unit.substr(i, 1));
        const Run one = run(sent, bytes, true);
        R2D_FUZZ_CHECK(whole.transcript == one.transcript, "one chunk:\n" + whole.transcript + "byte by byte:\n" + one.transcript);
    }
    return 0;
}
