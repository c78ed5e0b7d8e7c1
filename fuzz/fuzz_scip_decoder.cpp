// SCIP 2.0 reply decoder (r2d::scip::Decoder): the bytes of a UTM-30LX, or of anything on its port.
// Properties: the same replies and errors whether the stream arrives in one chunk, at
// fuzzer-chosen cuts or a byte at a time; every feed() makes progress; every error says what was
// wrong; no more bytes are discarded than were fed; a decoded reply re-encoded with the
// sensor-side encoders decodes to itself; the bytes held for an unfinished block and the heap the
// decoder holds stay bounded, even for a stream of 160 KiB (control bits 5 and 6: the stream's
// tail after its first cut repeated to that size).
#include "fuzz_util.hpp"

#include "r2d/scip/decoder.hpp"
#include "r2d/scip/reply_encoder.hpp"

#include <string>

namespace {

using r2d::scip::Decoder;
using r2d::scip::DecodeError;
using r2d::scip::Reply;
using r2d::scip::ReplyKind;

/// Bytes the decoder may hold for an unfinished block, line or garbage run: a line cut at
/// kMaxDiscardBytes beside either a garbage run reported at kMaxDiscardBytes or the largest scan
/// block (9999 steps of ME: about 62 kB).
constexpr std::size_t kMaxBufferedBytes = 2 * Decoder::kMaxDiscardBytes + Decoder::kMaxLineBytes;
/// Heap a decoder may hold (line and block buffers, the reply's vectors, an error's text).
constexpr std::size_t kMaxHeapBytes = 4u << 20;

std::string describe(const Reply& r) {
    std::string s = "R " + std::to_string(static_cast<int>(r.kind)) + " " + std::to_string(static_cast<int>(r.command)) +
                    " [" + r.echo + "] [" + r.tag + "] " + std::string(r.status.text()) + " t" + std::to_string(r.timestamp_ms);
    for (const auto& i : r.info) s += " {" + i.key + "=" + i.value + (i.checksum_variant ? "~" : "") + "}";
    if (r.kind == ReplyKind::scan) {
        s += " scan " + std::to_string(r.scan.start_step) + "-" + std::to_string(r.scan.end_step) + "/" +
             std::to_string(r.scan.cluster) + " n" + std::to_string(r.scan.count) + ":";
        for (const auto v : r.ranges_mm) s += " " + std::to_string(v);
        s += " |";
        for (const auto v : r.intensities) s += " " + std::to_string(v);
    }
    return s + "\n";
}

std::string describe(const DecodeError& e) {
    return "E " + std::to_string(static_cast<int>(e.kind)) + " " + std::to_string(static_cast<int>(e.command)) + " [" +
           e.echo + "] " + e.detail + " d" + std::to_string(e.discarded_bytes) + "\n";
}

struct Run {
    std::string transcript;
    std::vector<Reply> replies;  ///< for the round trip
    std::size_t fed = 0;
    std::size_t discarded = 0;
};

/// The reply as the sensor would send it, built with the sensor-side encoders.
std::string reencode(const Reply& r) {
    std::string out = r.echo + "\n";
    r2d::scip::append_status_line(out, r.status);
    if (r.kind == ReplyKind::info)
        for (const auto& i : r.info) r2d::scip::append_info_line(out, i.key, i.value);
    if (r.kind == ReplyKind::time || r.kind == ReplyKind::scan) r2d::scip::append_timestamp_line(out, r.timestamp_ms);
    if (r.kind == ReplyKind::scan)
        r2d::scip::append_data_lines(out, r.ranges_mm, r.intensities, r2d::scip::distance_width(r.command));
    return out + "\n";
}


Run run(const std::vector<std::string_view>& chunks, bool record) {
    Run out;
    Decoder dec;
    const std::size_t heap_base = r2d::fuzz::heap_bytes();
    for (std::string_view in : chunks) {
        out.fed += in.size();
        r2d::fuzz::feed_checked(dec, in, [&](Decoder::Outcome outcome) {
            if (outcome == Decoder::Outcome::reply) {
                if (record) {
                    out.transcript += describe(dec.reply());
                    out.replies.push_back(dec.reply());
                }
            } else if (outcome == Decoder::Outcome::error) {
                const DecodeError& e = dec.error();
                R2D_FUZZ_CHECK(!e.detail.empty(), "an error without detail");
                R2D_FUZZ_CHECK(e.discarded_bytes > 0, "an error discarding nothing: " + e.detail);
                out.discarded += e.discarded_bytes;
                if (record) out.transcript += describe(e);
            }
            R2D_FUZZ_CHECK(dec.buffered_bytes() <= kMaxBufferedBytes,
                           "decoder holds " + std::to_string(dec.buffered_bytes()) + " bytes of an unfinished block");
        });
        // Once per chunk: the allocator's count is not free.
        const std::size_t heap = r2d::fuzz::heap_bytes();
        R2D_FUZZ_CHECK(heap <= heap_base + kMaxHeapBytes, "decoder heap grew by " + std::to_string(heap - heap_base) + " bytes");
        R2D_FUZZ_CHECK(out.discarded + dec.buffered_bytes() <= out.fed,
                       "discarded " + std::to_string(out.discarded) + " + held " + std::to_string(dec.buffered_bytes()) +
                           " of " + std::to_string(out.fed) + " bytes fed");
    }
    return out;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const auto in = r2d::fuzz::ChunkedInput::parse(data, size);
    if (in.flag6 && size > 0 && (data[0] & 0x20U) != 0) {
        // A long stream: the head, then the tail repeated (e.g. an info block that never ends).
        const std::size_t cut = in.cuts.empty() ? 0 : in.cuts.front();
        const std::string_view tail = in.stream.substr(cut);
        if (tail.empty()) return 0;
        std::string stream(in.stream.substr(0, cut));
        while (stream.size() < (160u << 10)) stream += tail;
        std::vector<std::string_view> chunks;
        for (std::size_t at = 0; at < stream.size(); at += 4096) chunks.push_back(std::string_view(stream).substr(at, 4096));
        (void)run(chunks, false);
        return 0;
    }
    const Run whole = run({in.stream}, true);
    const Run cut = run(in.chunks(), true);
    R2D_FUZZ_CHECK(whole.transcript == cut.transcript,
                   "one chunk:\n" + whole.transcript + "cut at " + std::to_string(in.cuts.size()) + " points:\n" + cut.transcript);
    if (in.flag7) {
        const Run bytes = run(in.bytes(), true);
        R2D_FUZZ_CHECK(whole.transcript == bytes.transcript, "one chunk:\n" + whole.transcript + "byte by byte:\n" + bytes.transcript);
    }
    for (Reply r : whole.replies) {
        const std::string bytes = reencode(r);
        for (auto& line : r.info) line.checksum_variant = false;  // re-encoded by the spec's rule
        const Run again = run({bytes}, true);
        R2D_FUZZ_CHECK(again.transcript == describe(r),
                       "re-encoded reply " + r2d::fuzz::escaped(bytes) + " decodes to\n" + again.transcript + "not\n" + describe(r));
    }
    return 0;
}
