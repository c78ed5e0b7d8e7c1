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
    /// Scan blocks: one distance (mm or error code 1-5) per cluster, in step order.
    std::vector<std::uint32_t> ranges_mm;
    /// ME/GE blocks: one intensity per cluster; empty otherwise.
    std::vector<std::uint32_t> intensities;

    /// Looks up an info value by key; empty view when absent.
    [[nodiscard]] std::string_view info_value(std::string_view key) const noexcept;
};

/// Why bytes were rejected. After any error the decoder resynchronises: it discards the rest of
/// the damaged block up to its empty line and then decodes the next block normally.
enum class DecodeErrorKind : std::uint8_t {
    bad_checksum,     ///< a status, timestamp or data line failed its checksum (strict on measurement data)
    malformed_line,   ///< a line of the wrong length or with characters outside the encoding
    unexpected_echo,  ///< a block started with a line that is not the echo of a SCIP command (garbage)
    oversize_line,    ///< a line longer than Decoder::kMaxLineBytes
    truncated_block,  ///< the block ended (empty line) before its data was complete, or an echo arrived mid-block
};
[[nodiscard]] std::string_view to_string(DecodeErrorKind k) noexcept;

/// A decode error with enough context to log and count it.
struct DecodeError {
    DecodeErrorKind kind = DecodeErrorKind::malformed_line;
    Command command = Command::unknown;  ///< the block's command when its echo was readable
    std::string echo;                    ///< the block's echo when readable
    std::string detail;                  ///< what exactly was wrong, for the log
    std::size_t discarded_bytes = 0;     ///< bytes of the damaged block dropped (known once resynchronised)
};

/// Incremental decoder. Typical use:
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
    enum class State : std::uint8_t { echo, status, body, skip };
    bool on_line(std::string_view line, Outcome& out);
    bool finish_block(Outcome& out);
    bool fail(DecodeErrorKind kind, std::string detail, Outcome& out);

    State state_ = State::echo;
    std::string line_;         ///< bytes of the current, incomplete line
    bool line_oversize_ = false;
    std::string joined_;       ///< scan block: data payloads joined before cutting into values
    std::size_t block_bytes_ = 0;
    bool have_timestamp_ = false;
    Reply reply_;
    DecodeError error_;
};

}  // namespace r2d::scip
