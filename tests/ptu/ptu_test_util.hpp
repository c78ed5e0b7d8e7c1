// Helpers shared by the PTU codec tests: decoding a byte stream under a chosen chunking into a
// list of printable, comparable outcome descriptions.
#pragma once

#include "r2d/ptu/commands.hpp"
#include "r2d/ptu/decoder.hpp"

#include <catch2/catch.hpp>

#include <cstdio>
#include <random>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::ptu::test {

inline std::string opt(const std::optional<std::int64_t>& v) { return v ? std::to_string(*v) : "-"; }
inline std::string opt(const std::optional<double>& v) {
    if (!v) return "-";
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.6f", *v);
    return buf;
}
inline std::string opt(const std::optional<bool>& v) { return v ? (*v ? "true" : "false") : "-"; }
template <class E>
std::string opt_enum(const std::optional<E>& v) {
    return v ? std::to_string(static_cast<int>(*v)) : "-";
}

inline std::string describe(const Reply& r) {
    const char* kinds[] = {"ok", "value", "error"};
    std::string s = std::string("reply ") + kinds[static_cast<int>(r.kind)] + " cmd=" +
                    std::string(symbol(r.request.command)) + " req=[" + r.request.text + "] sol=" +
                    (r.solicited ? "1" : "0") + " echo=" + (r.echoed ? "1" : "0") + " text=[" + r.text +
                    "] verbose=" + (r.verbose ? "1" : "0") + " hits=";
    for (const Axis a : r.limit_hits) s += a == Axis::pan ? 'P' : 'T';
    s += " pos=" + opt(r.position_counts) + " speed=" + opt(r.speed_pos_per_s) +
         " acc=" + opt(r.acceleration_pos_per_s2) + " res=" + opt(r.resolution_arcsec_per_position) +
         " echo_on=" + opt(r.echo_on) + " fb=" + opt_enum(r.feedback) + " lim=" + opt_enum(r.limit_mode) +
         " ctl=" + opt_enum(r.control_mode) + " pc=" + opt(r.continuous_pan) + " step=" + opt_enum(r.step_mode);
    if (r.unit_status) {
        const auto& u = *r.unit_status;
        s += " O=" + opt(std::optional<double>(u.supply_voltage_v)) + "/" +
             opt(std::optional<std::int64_t>(u.head_temperature_degf ? std::optional<std::int64_t>(*u.head_temperature_degf) : std::nullopt));
    }
    s += " err=" + std::string(to_string(r.error.error)) + "/" + opt_enum(r.error.axis) + "/" + opt(r.error.bound);
    return s;
}
inline std::string describe(const Event& e) { return "event " + std::string(to_string(e.kind)) + " [" + e.text + "]"; }
inline std::string describe(const DecodeError& e) {
    return "error " + std::string(to_string(e.kind)) + " cmd=" + std::string(symbol(e.request.command)) + " req=[" +
           e.request.text + "] text=[" + e.text + "] discarded=" + std::to_string(e.discarded_bytes);
}

struct Decoded {
    std::vector<std::string> outcomes;  ///< describe() of everything, in order
    std::vector<Reply> replies;
    std::vector<Event> events;
    std::vector<DecodeError> errors;

    void on_reply(const Reply& r) {
        outcomes.push_back(describe(r));
        replies.push_back(r);
    }
    void on_event(const Event& e) {
        outcomes.push_back(describe(e));
        events.push_back(e);
    }
    void on_error(const DecodeError& e) {
        outcomes.push_back(describe(e));
        errors.push_back(e);
    }
};

/// Decodes `stream` after announcing `sent`, feeding `chunk_bytes` at a time (0: all at once).
inline Decoded decode(std::string_view sent, std::string_view stream, std::size_t chunk_bytes = 0,
                      Decoder* external = nullptr) {
    Decoder local;
    Decoder& dec = external ? *external : local;
    dec.expect(sent);
    Decoded d;
    if (chunk_bytes == 0) chunk_bytes = stream.size() ? stream.size() : 1;
    while (!stream.empty()) {
        dec.feed_all(stream.substr(0, chunk_bytes), d);
        stream.remove_prefix(std::min(chunk_bytes, stream.size()));
    }
    return d;
}

/// Random chunk sizes 1..max_chunk from a fixed seed.
inline Decoded decode_random(std::string_view sent, std::string_view stream, std::uint32_t seed,
                             std::size_t max_chunk = 17) {
    Decoder dec;
    dec.expect(sent);
    Decoded d;
    std::mt19937 rng(seed);
    std::uniform_int_distribution<std::size_t> size(1, max_chunk);
    while (!stream.empty()) {
        const std::size_t n = std::min(size(rng), stream.size());
        dec.feed_all(stream.substr(0, n), d);
        stream.remove_prefix(n);
    }
    return d;
}

/// Whole buffer, byte at a time and three random chunkings must agree; returns the whole-buffer decode.
inline Decoded decode_invariant(std::string_view sent, std::string_view stream) {
    const Decoded whole = decode(sent, stream);
    CHECK(decode(sent, stream, 1).outcomes == whole.outcomes);
    for (const std::uint32_t seed : {1u, 42u, 2024u}) CHECK(decode_random(sent, stream, seed).outcomes == whole.outcomes);
    return whole;
}

inline const char* delimiter_bytes(Delimiter d) {
    switch (d) {
        case Delimiter::space: return " ";
        case Delimiter::cr: return "\r";
        case Delimiter::lf: return "\n";
    }
    return "";
}

/// What the unit sends in answer to `token`+delimiter: the echo when on, the leading LF after a
/// CR delimiter (§2.2), then `reply_line` and CR LF.
inline std::string wire(std::string_view token, Delimiter d, bool echo_on, std::string_view reply_line) {
    std::string s;
    if (echo_on) {
        s += token;
        s += delimiter_bytes(d);
    }
    if (d == Delimiter::cr) s += '\n';
    s += reply_line;
    s += "\r\n";
    return s;
}

}  // namespace r2d::ptu::test
