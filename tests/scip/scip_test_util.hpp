// Helpers shared by the SCIP codec tests: building reply blocks and decoding them under
// different chunkings into comparable, printable event lists.
#pragma once

#include "r2d/scip/commands.hpp"
#include "r2d/scip/decoder.hpp"
#include "r2d/scip/encoding.hpp"
#include "r2d/scip/reply_encoder.hpp"

#include <catch2/catch.hpp>

#include <cstdint>
#include <random>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::scip::test {

inline std::string kind_name(ReplyKind k) {
    switch (k) {
        case ReplyKind::status: return "status";
        case ReplyKind::info: return "info";
        case ReplyKind::time: return "time";
        case ReplyKind::scan: return "scan";
    }
    return "?";
}

inline std::string join(const std::vector<std::uint32_t>& v) {
    std::string out;
    for (std::size_t i = 0; i < v.size(); ++i) {
        if (i) out += ',';
        out += std::to_string(v[i]);
    }
    return out;
}

/// Every field of a reply, so two decodes can be compared as strings (and printed on failure).
inline std::string describe(const Reply& r) {
    std::string s = "reply " + kind_name(r.kind) + " cmd=" + std::string(symbol(r.command)) + " echo=[" + r.echo +
                    "] tag=[" + r.tag + "] status=" + std::string(r.status.text());
    for (const auto& line : r.info)
        s += " info{" + line.key + "|" + line.value + (line.checksum_variant ? "|variant}" : "}");
    s += " ts=" + std::to_string(r.timestamp_ms);
    s += " scan=" + std::to_string(r.scan.start_step) + "-" + std::to_string(r.scan.end_step) + "/" +
         std::to_string(r.scan.cluster) + "/" + std::to_string(r.scan.interval) + "/" +
         std::to_string(r.scan.count) + "/" + r.scan.tag;
    s += " ranges=[" + join(r.ranges_mm) + "] intensities=[" + join(r.intensities) + "]";
    return s;
}

inline std::string describe(const DecodeError& e) {
    return "error " + std::string(to_string(e.kind)) + " cmd=" + std::string(symbol(e.command)) + " echo=[" +
           e.echo + "] detail=[" + e.detail + "] discarded=" + std::to_string(e.discarded_bytes);
}

/// Decoded events and the raw objects for field checks.
struct Decoded {
    std::vector<std::string> events;  ///< describe() of every reply and error, in order
    std::vector<Reply> replies;
    std::vector<DecodeError> errors;
};

/// Feeds `bytes` in chunks of the given sizes (cycled); checks the feed() contract on the way.
inline Decoded decode_with_chunks(std::string_view bytes, const std::vector<std::size_t>& chunk_sizes,
                                  Decoder* shared = nullptr) {
    Decoder local;
    Decoder& dec = shared ? *shared : local;
    Decoded d;
    std::size_t pos = 0;
    std::size_t chunk_index = 0;
    while (pos < bytes.size()) {
        const std::size_t n = std::min(chunk_sizes[chunk_index++ % chunk_sizes.size()], bytes.size() - pos);
        std::string_view chunk = bytes.substr(pos, n);
        pos += n;
        while (!chunk.empty()) {
            const Decoder::Result r = dec.feed(chunk);
            REQUIRE(r.consumed <= chunk.size());
            if (r.outcome == Decoder::Outcome::need_more) {
                REQUIRE(r.consumed == chunk.size());
            } else {
                REQUIRE(r.consumed > 0);
            }
            chunk.remove_prefix(r.consumed);
            if (r.outcome == Decoder::Outcome::reply) {
                d.events.push_back(describe(dec.reply()));
                d.replies.push_back(dec.reply());
            } else if (r.outcome == Decoder::Outcome::error) {
                d.events.push_back(describe(dec.error()));
                d.errors.push_back(dec.error());
            }
        }
    }
    return d;
}

inline Decoded decode_all(std::string_view bytes) { return decode_with_chunks(bytes, {bytes.size() + 1}); }
inline Decoded decode_bytewise(std::string_view bytes) { return decode_with_chunks(bytes, {1}); }
inline Decoded decode_random_chunks(std::string_view bytes, std::uint32_t seed, std::size_t max_chunk = 97) {
    std::mt19937 rng(seed);
    std::uniform_int_distribution<std::size_t> size(1, max_chunk);
    std::vector<std::size_t> sizes(257);
    for (auto& s : sizes) s = size(rng);
    return decode_with_chunks(bytes, sizes);
}

/// The event list, after checking that byte-at-a-time and random chunkings give the same one.
inline std::vector<std::string> decode_invariant(std::string_view bytes) {
    const Decoded whole = decode_all(bytes);
    const Decoded bytewise = decode_bytewise(bytes);
    CHECK(bytewise.events == whole.events);
    for (std::uint32_t seed : {1u, 2u, 3u}) {
        const Decoded random = decode_random_chunks(bytes, seed);
        CHECK(random.events == whole.events);
    }
    return whole.events;
}

/// A status-only block: "echo\nXYs\n\n".
inline std::string status_block(std::string_view echo, Status st) {
    std::string out(echo);
    out += '\n';
    append_status_line(out, st);
    out += '\n';
    return out;
}

/// A scan data block as the sensor sends it.
inline std::string scan_block(std::string_view echo, Status st, std::uint32_t timestamp_ms,
                              const std::vector<std::uint32_t>& ranges,
                              const std::vector<std::uint32_t>& intensities, int distance_width) {
    std::string out(echo);
    out += '\n';
    append_status_line(out, st);
    append_timestamp_line(out, timestamp_ms);
    append_data_lines(out, ranges, intensities, distance_width);
    out += '\n';
    return out;
}

/// Deterministic, realistic-looking ranges and intensities.
inline std::vector<std::uint32_t> test_ranges(std::size_t n, std::uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_int_distribution<std::uint32_t> r(500, 30000);
    std::vector<std::uint32_t> v(n);
    for (auto& x : v) x = r(rng);
    if (n > 3) v[n / 3] = 1;  // an error code among them
    return v;
}
inline std::vector<std::uint32_t> test_intensities(std::size_t n, std::uint32_t seed) {
    std::mt19937 rng(seed ^ 0x9e3779b9u);
    std::uniform_int_distribution<std::uint32_t> r(100, 16000);
    std::vector<std::uint32_t> v(n);
    for (auto& x : v) x = r(rng);
    return v;
}

/// Splits a block into its lines (without LF), keeping the empty ones.
inline std::vector<std::string> lines_of(std::string_view bytes) {
    std::vector<std::string> lines;
    std::size_t start = 0;
    for (std::size_t i = 0; i < bytes.size(); ++i) {
        if (bytes[i] == '\n') {
            lines.emplace_back(bytes.substr(start, i - start));
            start = i + 1;
        }
    }
    return lines;
}

}  // namespace r2d::scip::test
