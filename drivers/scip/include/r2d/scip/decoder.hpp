// Incremental SCIP 2.0 reply decoder (sensor -> host). Fed arbitrary byte chunks; yields one
// typed reply or one typed error at a time. Chunking-invariant: feeding the same bytes a byte at
// a time or all at once yields the same sequence of replies and errors. No I/O, no logging, no
// exceptions.
#pragma once

#include "r2d/scip/commands.hpp"

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::scip {

/// One `KEY:VALUE;s` line of VV/PP/II, parsed by position (the checksum may itself be ';' or ':').
struct InfoLine {
    std::string key;
    std::string value;
    /// The checksum matched only a tolerated variant (sum including the ';', or the SCSP text
    /// truncated at "<-"), not the spec's rule. Drivers log it; it is not an error.
    bool checksum_variant = false;
};

/// What kind of reply a block was.
enum class ReplyKind : std::uint8_t {
    status,  ///< echo + status only (BM, QT, RS, SS, CR, HS, TM0, TM2, SCIP2.0, MD/MS/ME acks, any error status)
    info,    ///< VV, PP, II with status 00: info lines
    time,    ///< TM1 with status 00: the sensor timer
    scan,    ///< GD/GS/GE with status 00, or MD/MS/ME with status 99: a scan
};

/// A decoded reply block. The decoder reuses one instance (and its vectors' capacity) across
/// replies: copy what you keep before feeding more bytes.
struct Reply {
    ReplyKind kind = ReplyKind::status;
    Command command = Command::unknown;
    std::string echo;   ///< the echo line, byte-exact
    std::string tag;    ///< the echoed ";tag" without the ';'
    Status status;
    /// VV/PP/II lines in the order received.
    std::vector<InfoLine> info;
    /// TM1 reply or scan block: the 24-bit sensor timer in ms.
    std::uint32_t timestamp_ms = 0;
    /// Scan blocks: parameters from the echo. For MD/MS/ME data blocks `scan.count` is the
    /// remaining-scan count (0 on the last block and in unlimited mode).
    ScanRequest scan;
    /// Scan blocks: one distance (mm or error code 1-5) per cluster, in step order:
    /// ceil((end-start+1)/cluster) values, or floor() of it from a unit that drops a partial
    /// last cluster (both are accepted; which rule the UTM-30LX follows is not confirmed).
    std::vector<std::uint32_t> ranges_mm;
    /// ME/GE blocks: one intensity per cluster; empty otherwise.
    std::vector<std::uint32_t> intensities;

    /// Looks up an info value by key; empty view when absent.
    [[nodiscard]] std::string_view info_value(std::string_view key) const noexcept;
};

/// Why bytes were rejected. One error is reported per damaged block (or per run of garbage
/// between blocks), when the decoder is back in step: at the damaged block's empty line, or at
/// the echo of the next block when that empty line was lost. The next block then decodes
/// normally. A garbage run that never resynchronises is reported every
/// Decoder::kMaxDiscardBytes.
enum class DecodeErrorKind : std::uint8_t {
    bad_checksum,     ///< a status, timestamp or data line failed its checksum (strict on measurement data)
    malformed_line,   ///< a line of the wrong length or with characters outside the encoding
    unexpected_echo,  ///< garbage between blocks: lines that are no echo, or bytes glued before an echo
    oversize_line,    ///< a line longer than Decoder::kMaxLineBytes (the first line of the damage)
    truncated_block,  ///< the block ended (empty line) before its data was complete, or an echo
                      ///< arrived before its empty line (the next block is then decoded from it)
    oversize_block,   ///< an info block (VV/PP/II) of more than Decoder::kMaxInfoLines lines
};
[[nodiscard]] std::string_view to_string(DecodeErrorKind k) noexcept;

/// A decode error with enough context to log and count it.
struct DecodeError {
    DecodeErrorKind kind = DecodeErrorKind::malformed_line;
    Command command = Command::unknown;  ///< the block's command when its echo was readable
    std::string echo;                    ///< the block's echo when readable
    std::string detail;                  ///< what exactly was wrong, for the log
    std::size_t discarded_bytes = 0;     ///< bytes dropped for this error, LFs included
};

/// Incremental decoder.
///
/// Framing rules it applies:
/// - Lines end at LF only. The sensor never sends CR (reference §2.5), so a CR is an ordinary
///   byte and makes its line fail (malformed, bad checksum, or garbage when on an echo).
/// - A block starts with an echo and a valid status line. The echo of a command this codec does
///   not know (e.g. "RB" answered "0E") gives a status reply with Command::unknown. Garbage glued
///   in front of an untagged echo of a known command is reported, and the block decoded.
/// - A line inside a block is decided by its position, not its shape: where the block expects
///   its timestamp, an info line or a data line, a line of that form (for data: exactly the
///   expected length, min(64, characters still due) + checksum) whose checksum matches is taken
///   as such, even when it reads like a command echo. Only a line that cannot be the expected
///   one is taken as the echo of the next block (the block was cut short). A block's last data
///   line that reads like an echo is data when the empty line follows it, and the next block's
///   echo when a status line does.
/// - A block is delivered only once its empty line arrived. Empty lines between blocks are
///   ignored silently.
/// - Info lines accept the spec checksum and the tolerated variants (see InfoLine); status,
///   timestamp and data lines must match the spec checksum exactly.
///
/// feed() is noexcept: it allocates only while its buffers grow to their working size and to
/// describe an error; an allocation failure terminates.
///
/// Typical use:
///
///     std::string_view in = bytes;
///     while (!in.empty()) {
///         auto r = dec.feed(in);
///         in.remove_prefix(r.consumed);
///         if (r.outcome == Decoder::Outcome::reply) handle(dec.reply());
///         else if (r.outcome == Decoder::Outcome::error) count(dec.error());
///     }
class Decoder {
public:
    /// Longest line accepted (without LF). The longest valid UTM-30LX line is 65 bytes; echoes
    /// with a 16-character tag are 32.
    static constexpr std::size_t kMaxLineBytes = 128;
    /// Damage that never resynchronises (endless garbage, no empty line, no echo) is reported
    /// every time this many bytes have been discarded, so error counters keep moving while
    /// memory stays bounded. A line without LF is cut after this many bytes.
    static constexpr std::size_t kMaxDiscardBytes = 65536;
    /// Most lines kept for one info block. A UTM-30LX sends at most 9 (II); a block still going
    /// past this is damage, and keeping it would let a stuck or hostile device grow the decoder
    /// without bound. The block is then discarded up to its empty line, like any damaged block.
    static constexpr std::size_t kMaxInfoLines = 64;

    enum class Outcome : std::uint8_t { need_more, reply, error };
    struct Result {
        Outcome outcome = Outcome::need_more;
        std::size_t consumed = 0;  ///< bytes of the input used; the rest must be fed again
    };

    /// Consumes bytes until one reply or one error is complete, or the input is exhausted
    /// (need_more, consumed == bytes.size()).
    Result feed(std::string_view bytes) noexcept;

    /// The last reply; valid after feed() returned Outcome::reply, until the next feed().
    [[nodiscard]] const Reply& reply() const noexcept { return reply_; }
    /// The last error; valid after feed() returned Outcome::error, until the next feed().
    [[nodiscard]] const DecodeError& error() const noexcept { return error_; }

    /// Drops any partial block, e.g. after a reconnect.
    void reset() noexcept;

    /// Bytes consumed that belong to no reply or error yet: the block, garbage run or line in
    /// progress. What a stream that ends now leaves cut off (stray empty lines not counted).
    [[nodiscard]] std::size_t buffered_bytes() const noexcept;

    /// Feeds all of `bytes`, calling sink.on_reply(const Reply&) and
    /// sink.on_error(const DecodeError&) as they complete.
    template <class Sink>
    void feed_all(std::string_view bytes, Sink&& sink) {
        while (!bytes.empty()) {
            const Result r = feed(bytes);
            bytes.remove_prefix(r.consumed);
            if (r.outcome == Outcome::reply) sink.on_reply(reply_);
            else if (r.outcome == Outcome::error) sink.on_error(error_);
        }
    }

private:
    /// Longest line taken as an echo inside a block (where it means the block was cut short) or
    /// as the echo of a command this codec does not know (a 15-character MD body plus a
    /// 16-character tag is 32). Between blocks, where the status line confirms it, the echo of a
    /// known command may carry a longer (invalid, 0G-answered) tag, up to kMaxLineBytes.
    static constexpr std::size_t kMaxEchoBytes = 48;
    /// Bytes of an oversize line kept for recovering an echo glued to garbage.
    static constexpr std::size_t kOversizeTailBytes = 32;

    enum class State : std::uint8_t {
        echo,       ///< between blocks: the next non-empty line is an echo candidate
        status,     ///< candidate held, the status line decides whether a block starts
        info,       ///< VV/PP/II lines until the empty line
        timestamp,  ///< TM1 or scan block: the 4-character timer line
        data,       ///< scan block: data lines until the empty line
        end,        ///< only the empty line may follow
        skip,       ///< damaged block: discard up to its empty line or the next echo
    };

    bool on_line(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out);
    bool on_echo_state(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out);
    bool on_status_state(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out);
    bool on_skip_state(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out);
    bool on_info_line(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out);
    bool on_timestamp_line(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out);
    bool on_data_line(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out);
    [[nodiscard]] bool info_checksum_ok(std::string_view line, std::size_t colon, bool& variant) const noexcept;
    /// Payload characters of a line of `line_bytes` (checksum included) when the block expects a
    /// data line of that length next (by either cluster rule); else 0.
    [[nodiscard]] std::size_t expected_payload(std::size_t line_bytes) const noexcept;
    /// The data received make a whole scan by either cluster rule.
    [[nodiscard]] bool data_complete() const noexcept;
    /// The block's last data line also reads as an echo: keep it as an echo candidate until
    /// the next line shows which it was (the empty line: data; a status line: an echo).
    void hold_if_lookalike(std::string_view line, std::size_t raw_bytes);
    bool reread_lookalike_as_echo(std::string_view status_line, std::size_t raw_bytes, Outcome& out);
    bool on_end_line(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out);

    void hold_candidate(std::string_view line, std::size_t raw_bytes, bool oversize);
    void start_block(std::string_view echo, const ParsedRequest& parsed, Status status);
    bool finish_scan(Outcome& out);
    bool deliver(Outcome& out);
    /// Opens a pending error for the current block (its bytes so far are counted).
    void fail_block(DecodeErrorKind kind, std::string_view detail);
    /// Opens (or extends) a pending unexpected-echo/oversize error for bytes outside a block.
    void add_garbage(std::string_view line, std::size_t raw_bytes, bool oversize);
    bool emit(Outcome& out);
    /// The block was cut short by an echo-looking line: report it and start over from `line`.
    bool restart_at_echo(std::string_view line, std::size_t raw_bytes, Outcome& out);
    void append_partial(const char* bytes, std::size_t n);
    void clear_partial() noexcept;

    State state_ = State::echo;

    std::string line_;           ///< the current incomplete line (its tail once oversize)
    std::size_t line_bytes_ = 0; ///< bytes of the current incomplete line, stored or not
    bool line_oversize_ = false;

    std::string candidate_;      ///< an echo candidate waiting for its status line
    std::size_t candidate_bytes_ = 0;
    bool candidate_oversize_ = false;
    bool candidate_echo_ = false;  ///< the candidate is a well-formed echo of a known command
    ParsedRequest candidate_parsed_;

    std::size_t block_bytes_ = 0;       ///< bytes of the block being decoded, echo included
    std::size_t expected_chars_ = 0;    ///< scan block: data characters announced by the echo (ceil rule)
    std::size_t floor_chars_ = 0;       ///< the same by the floor rule (a partial last cluster dropped)
    std::string joined_;                ///< scan block: data payloads joined before cutting into values
    bool lookalike_held_ = false;       ///< the last data line is held as a possible echo (candidate_)

    bool pending_ = false;              ///< error_ describes damage not yet reported
    std::size_t pending_bytes_ = 0;

    Reply reply_;
    DecodeError error_;
};

}  // namespace r2d::scip
