// SCIP 2.0 requests: the command set of the UTM-30LX, request encoders, status codes and their
// meaning per command, and parsing of a request/echo line back into its fields.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <variant>

namespace r2d::scip {

/// Every command the UTM-30LX answers, plus `unknown` for anything else seen on the wire.
enum class Command : std::uint8_t {
    scip20,  ///< "SCIP2.0": switch protocol
    vv,      ///< version information
    pp,      ///< sensor parameters
    ii,      ///< status information
    bm,      ///< laser on
    qt,      ///< laser off, stop streaming
    rs,      ///< reset (laser off, timer reset)
    rt,      ///< partial reset (later SCIP revision)
    tm0,     ///< enter time-adjust mode
    tm1,     ///< read sensor time
    tm2,     ///< leave time-adjust mode
    ss,      ///< bit rate
    cr,      ///< motor speed
    hs,      ///< high sensitivity
    db,      ///< debug fault simulation
    md,      ///< continuous, 3-character distances
    ms,      ///< continuous, 2-character distances
    me,      ///< continuous, distance + intensity
    gd,      ///< single scan, 3-character distances
    gs,      ///< single scan, 2-character distances
    ge,      ///< single scan, distance + intensity
    unknown,
};

/// The command's wire symbol ("MD", "TM1", "SCIP2.0"...); empty for Command::unknown.
[[nodiscard]] std::string_view symbol(Command c) noexcept;

/// True for MD/MS/ME/GD/GS/GE.
[[nodiscard]] constexpr bool is_scan_command(Command c) noexcept {
    return c == Command::md || c == Command::ms || c == Command::me || c == Command::gd ||
           c == Command::gs || c == Command::ge;
}
/// True for MD/MS/ME.
[[nodiscard]] constexpr bool is_continuous(Command c) noexcept {
    return c == Command::md || c == Command::ms || c == Command::me;
}
/// True for ME/GE (distance and intensity interleaved).
[[nodiscard]] constexpr bool has_intensity(Command c) noexcept {
    return c == Command::me || c == Command::ge;
}
/// Characters per distance value: 2 for MS/GS, 3 otherwise.
[[nodiscard]] constexpr int distance_width(Command c) noexcept {
    return (c == Command::ms || c == Command::gs) ? 2 : 3;
}

/// A two-character status code as sent on the wire ("00", "99", "0E"...).
struct Status {
    std::array<char, 2> code{'0', '0'};

    [[nodiscard]] static constexpr Status of(char hi, char lo) noexcept { return Status{{hi, lo}}; }
    [[nodiscard]] constexpr bool accepted() const noexcept { return code[0] == '0' && code[1] == '0'; }
    [[nodiscard]] constexpr bool scan_data() const noexcept { return code[0] == '9' && code[1] == '9'; }
    [[nodiscard]] std::string_view text() const noexcept { return {code.data(), 2}; }
    /// Numeric value when both characters are digits ("21" -> 21), else nullopt ("0E").
    [[nodiscard]] constexpr std::optional<int> number() const noexcept {
        if (code[0] < '0' || code[0] > '9' || code[1] < '0' || code[1] > '9') return std::nullopt;
        return (code[0] - '0') * 10 + (code[1] - '0');
    }
    friend constexpr bool operator==(const Status&, const Status&) = default;
};

/// What a status means for the command that returned it (spec p.9-17; hokuyoaist's table).
[[nodiscard]] std::string_view status_meaning(Command c, Status s) noexcept;

/// Why a request could not be encoded.
enum class EncodeError : std::uint8_t {
    tag_too_long,        ///< more than 16 characters (the sensor would answer 0G)
    tag_invalid_char,    ///< outside letters, digits, space and . _ + @ (the sensor would answer 0H)
    step_out_of_range,   ///< start/end above 9999 or end < start
    cluster_out_of_range,///< above 99
    interval_out_of_range,///< above 9
    count_out_of_range,  ///< above 99
    bad_parameter,       ///< any other parameter outside its field
};
[[nodiscard]] std::string_view to_string(EncodeError e) noexcept;

/// Result of an encoder: the request bytes including the LF terminator, or why not.
using Encoded = std::variant<std::string, EncodeError>;

/// Checks a tag string against spec p.9: at most 16 of letters, digits, space, . _ + @.
[[nodiscard]] std::optional<EncodeError> validate_tag(std::string_view tag) noexcept;

/// Parameters of MD/MS/ME/GD/GS/GE. For single scans `interval` and `count` are ignored.
struct ScanRequest {
    Command command = Command::md;
    std::uint16_t start_step = 0;
    std::uint16_t end_step = 1080;
    std::uint8_t cluster = 1;   ///< 0 behaves like 1
    std::uint8_t interval = 0;  ///< scans skipped between transmitted scans
    std::uint8_t count = 0;     ///< 0 = unlimited
    std::string tag;            ///< optional ";tag", without the ';'
};

/// Encoders: each returns the request with its LF terminator. `tag` is sent as ";tag" when not
/// empty. Parameters are checked first, then the tag (validate_tag). Parameterless commands:
/// scip20, vv, pp, ii, bm, qt, rs, rt, tm0, tm1, tm2; any other gives bad_parameter.
[[nodiscard]] Encoded encode_simple(Command c, std::string_view tag = {});
/// MD/MS/ME/GD/GS/GE.
[[nodiscard]] Encoded encode_scan(const ScanRequest& r);
/// SS: `bit_rate` is sent as 6 digits (19200 -> "019200"); any 0..999999 is encodable so
/// that invalid rates can be tested against the sensor.
[[nodiscard]] Encoded encode_ss(std::uint32_t bit_rate, std::string_view tag = {});
/// CR: motor speed level 0..99 (00 default, 01-10 levels, 99 reset).
[[nodiscard]] Encoded encode_cr(std::uint8_t speed_level, std::string_view tag = {});
/// HS: 0 normal, 1 high sensitivity; any single digit 0..9 is encodable so that invalid modes
/// can be tested against the sensor.
[[nodiscard]] Encoded encode_hs(std::uint8_t mode, std::string_view tag = {});
/// DB: debug state code 0..99.
[[nodiscard]] Encoded encode_db(std::uint8_t code, std::string_view tag = {});

/// A request or echo line split into its fields. Produced by parse_request() on the sensor side
/// and by the decoder on the host side (an echo is the request as received, minus terminator).
struct ParsedRequest {
    Command command = Command::unknown;
    std::string_view body;    ///< the line without ";tag"
    std::string_view tag;     ///< text after the first ';', empty when none
    bool has_tag = false;     ///< a ';' was present (possibly with an empty tag)
    /// Scan parameters for MD/MS/ME/GD/GS/GE when every field is numeric. For continuous
    /// commands in a data-block echo, `count` holds the remaining-scan count.
    std::optional<ScanRequest> scan;
    /// Numeric parameter of SS/CR/HS/DB when present and numeric.
    std::optional<std::uint32_t> number;
};

/// Splits a line (no terminator) into command, parameters and tag. Never fails: an unrecognised
/// symbol gives Command::unknown; the command is recognised by its symbol prefix alone, so
/// "MD00" gives Command::md with `body` shorter than body_length() (the sensor answers such a
/// request 0C/0D) and `scan` empty; non-numeric parameters also leave `scan`/`number` empty.
/// Symbols are case-sensitive. `scan->tag` is a copy of `tag`. The string_views point into `line`.
[[nodiscard]] ParsedRequest parse_request(std::string_view line) noexcept;

/// Expected length of the command body (before ";tag") for commands with fixed-width
/// parameters: 15 for MD/MS/ME, 12 for GD/GS/GE, 8 for SS, 4 for CR/DB, 3 for HS/TM*, 7 for
/// SCIP2.0, 2 for the others; 0 for unknown.
[[nodiscard]] std::size_t body_length(Command c) noexcept;

}  // namespace r2d::scip
