// Incremental PTU-D48E reply decoder (unit -> host). Fed arbitrary byte chunks; yields one
// reply, one asynchronous event or one decode error at a time. Chunking-invariant: the same
// bytes fed a byte at a time or all at once give the same sequence. No I/O, no logging, no
// exceptions. Reference: shared/reference/ptu-d48e.md §2.2-§2.6.
#pragma once

#include "r2d/ptu/commands.hpp"

#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::ptu {

/// What the unit's `! <message>` text means (§2.6), matched case-insensitively.
enum class DeviceError : std::uint8_t {
    none,              ///< not an error reply
    max_position,      ///< "Maximum allowable Pan position is 3090"
    min_position,      ///< "Minimum allowable Tilt position is -903"
    max_speed,         ///< "Pan speed cannot exceed 1985 positions/sec" (or "pos/sec")
    min_speed,         ///< "Motor speed cannot be less than 31 pos/sec"
    illegal_command,   ///< "Illegal Command Entered"
    illegal_argument,  ///< "Illegal argument"
    other,             ///< any other text (kept in Reply::text)
};
[[nodiscard]] std::string_view to_string(DeviceError e) noexcept;

/// A typed `! <message>` text.
struct DeviceErrorInfo {
    DeviceError error = DeviceError::other;
    std::optional<Axis> axis;                 ///< the axis the text names, when it names one
    std::optional<std::int64_t> bound;        ///< the number in the text: counts or positions/s
};
/// Types an error text (without the leading "! ").
[[nodiscard]] DeviceErrorInfo classify_error(std::string_view text) noexcept;

/// Shape of a reply.
enum class ReplyKind : std::uint8_t {
    ok,     ///< `*` alone (or `* ` with nothing after it)
    value,  ///< `* <value or text>`
    error,  ///< `! <message>`
};

/// `O`: supply voltage and temperatures. Terse D48E `* 13.2,99,97,104`; D46 verbose
/// `* Input 30 VDC @ 86 degF` gives the voltage and the head temperature only.
struct UnitStatus {
    double supply_voltage_v = 0.0;
    std::optional<std::int32_t> head_temperature_degf;
    std::optional<std::int32_t> pan_motor_temperature_degf;
    std::optional<std::int32_t> tilt_motor_temperature_degf;
};

/// A decoded reply. The decoder reuses one instance: copy what you keep before feeding more.
/// Exactly the typed field matching the answered query is set; the others are empty.
struct Reply {
    ReplyKind kind = ReplyKind::ok;
    /// The command it answers (from Decoder::expect); Command::unknown and empty text when
    /// nothing was expected.
    Request request;
    bool solicited = false;  ///< an expected command was waiting for it
    bool echoed = false;     ///< the command's echo preceded it and was stripped
    /// Text after "* " or "! ", line end and trailing blanks removed; empty for ReplyKind::ok.
    std::string text;
    /// The value text contains letters: verbose wording around the value (V, and the mode
    /// queries' texts, always count as verbose).
    bool verbose = false;
    /// Reset (R/RP/RT/RS): the `!T`/`!P` pieces that preceded the `*`, in order.
    std::vector<Axis> limit_hits;

    std::optional<std::int64_t> position_counts;          ///< PP TP PO TO PN PX TN TX PNU PXU TNU TXU
    std::optional<std::int64_t> speed_pos_per_s;          ///< PS TS PD TD PB TB PU TU PL TL
    std::optional<std::int64_t> acceleration_pos_per_s2;  ///< PA TA
    std::optional<double> resolution_arcsec_per_position; ///< PR TR
    std::optional<bool> echo_on;                          ///< E
    std::optional<Feedback> feedback;                     ///< F
    std::optional<LimitMode> limit_mode;                  ///< L
    std::optional<ControlMode> control_mode;              ///< C
    std::optional<bool> continuous_pan;                   ///< PC
    std::optional<StepMode> step_mode;                    ///< WP WT
    std::optional<UnitStatus> unit_status;                ///< O
    // V: the version is `text`.

    /// ReplyKind::error only.
    DeviceErrorInfo error;
};

/// Something the unit sent on its own.
enum class EventKind : std::uint8_t {
    pan_limit,   ///< `!P` outside a reset: the pan axis hit a limit (position sync may be lost)
    tilt_limit,  ///< `!T` outside a reset
    banner,      ///< a text line of the TCP banner or power-up text ("PAN-TILT", "Initializing",
                 ///< "Directed Perception", "FLIR", "Pan-Tilt Controller")
    text,        ///< any other printable line that is not a reply (e.g. the mode text some
                 ///< firmware prints at connect)
};
[[nodiscard]] std::string_view to_string(EventKind k) noexcept;

struct Event {
    EventKind kind = EventKind::text;
    std::string text;  ///< the line, without its line end (empty for limit events)
};

/// Why bytes were rejected.
enum class DecodeErrorKind : std::uint8_t {
    garbage,           ///< bytes outside printable ASCII, or a line containing control bytes
    oversize_line,     ///< a line longer than Decoder::kMaxLineBytes (discarded to its end)
    bad_value,         ///< a query's reply whose value did not parse (the expectation is used up)
    mismatched_reply,  ///< a verbose reply naming the other axis (e.g. "Tilt" for PP)
};
[[nodiscard]] std::string_view to_string(DecodeErrorKind k) noexcept;

struct DecodeError {
    DecodeErrorKind kind = DecodeErrorKind::garbage;
    Request request;           ///< for bad_value / mismatched_reply / an oversize reply line
    std::string text;          ///< the offending reply text, or the start of the discarded bytes
    std::size_t discarded_bytes = 0;
};

/// Echo mode as far as the decoder knows it: set by the caller, updated from EE/ED successes
/// and from `E` replies. An echo is stripped whenever it is present (a reply never begins with
/// a command letter, so this is unambiguous); the mode is kept for the driver's information.
enum class EchoMode : std::uint8_t { unknown, on, off };

/// Incremental decoder.
///
/// Framing rules it applies:
/// - CR, LF and spaces between tokens are skipped: the leading LF after a CR delimiter, the
///   CR LF after every reply and after asynchronous `!P`/`!T`.
/// - `*` followed by a space starts a value line; `*` followed by anything but a printable
///   character is a bare success. `! ` starts an error line; `!P`/`!T` are limit pieces, part
///   of the reply when a reset is expected, else limit events.
/// - The expected command's echo (its bytes as sent, delimiter included, any letter case) is
///   stripped when it arrives before the reply.
/// - Any other printable line is an event (banner or text) and leaves the expectations alone;
///   bytes outside printable ASCII between tokens are garbage, reported once the next token
///   starts or every kMaxDiscardBytes.
/// - Replies are matched to expectations in order; a reply with nothing expected is still
///   delivered, with solicited == false.
class Decoder {
public:
    /// Longest line accepted (without line end). The whole TCP banner is about 120 bytes over
    /// several lines and the longest known reply (the D46 V text) about 100.
    static constexpr std::size_t kMaxLineBytes = 256;
    /// Garbage that never ends is reported every time this many bytes have been dropped.
    static constexpr std::size_t kMaxDiscardBytes = 4096;
    /// Bytes of discarded input kept in DecodeError::text.
    static constexpr std::size_t kDetailBytes = 32;

    enum class Outcome : std::uint8_t { need_more, reply, event, error };
    struct Result {
        Outcome outcome = Outcome::need_more;
        std::size_t consumed = 0;  ///< bytes of the input used; the rest must be fed again
    };

    /// Announces what was sent: the bytes exactly as written, each command with its delimiter
    /// (so "FT ED CI " queues three). An undelimited tail is ignored: the unit waits for its
    /// delimiter before answering.
    void expect(std::string_view sent);
    /// Forgets the expectations, e.g. after a reply timeout.
    void clear_expected() noexcept;
    /// Reads the last reply again as the answer to `sent` (one command with its delimiter, as
    /// given to expect), for a reply that turned out to answer an earlier command than the one it
    /// was matched to: a late reply to a command that had timed out. Works after an error outcome
    /// too (the reply's kind and text are kept). Returns Outcome::reply or Outcome::error, with
    /// reply() or error() set as feed() would have set them; need_more if `sent` holds no
    /// delimited command.
    Outcome retype_last_reply(std::string_view sent);
    /// Number of commands still waiting for their reply.
    [[nodiscard]] std::size_t expected_count() const noexcept { return expected_.size(); }

    void set_echo_mode(EchoMode mode) noexcept { echo_mode_ = mode; }
    [[nodiscard]] EchoMode echo_mode() const noexcept { return echo_mode_; }
    /// Feedback mode learnt from FT/FV successes and F replies; nullopt until then.
    [[nodiscard]] std::optional<Feedback> feedback_mode() const noexcept { return feedback_mode_; }

    /// Consumes bytes until one reply, event or error is complete, or the input is exhausted
    /// (need_more, consumed == bytes.size()).
    Result feed(std::string_view bytes) noexcept;

    [[nodiscard]] const Reply& reply() const noexcept { return reply_; }
    [[nodiscard]] const Event& event() const noexcept { return event_; }
    [[nodiscard]] const DecodeError& error() const noexcept { return error_; }

    /// Drops any partial token and every expectation, e.g. after a reconnect. The echo mode
    /// is kept.
    void reset() noexcept;

    /// Feeds all of `bytes`, calling sink.on_reply(const Reply&), sink.on_event(const Event&)
    /// and sink.on_error(const DecodeError&) as they complete.
    template <class Sink>
    void feed_all(std::string_view bytes, Sink&& sink) {
        while (!bytes.empty()) {
            const Result r = feed(bytes);
            bytes.remove_prefix(r.consumed);
            if (r.outcome == Outcome::reply) sink.on_reply(reply_);
            else if (r.outcome == Outcome::event) sink.on_event(event_);
            else if (r.outcome == Outcome::error) sink.on_error(error_);
        }
    }

private:
    struct Expectation {
        Request request;
        std::string echo;  ///< upper-cased bytes as sent, delimiter included
        bool echoed = false;
    };

    enum class State : std::uint8_t {
        idle,        ///< between tokens
        echo,        ///< line_ is a prefix of the front expectation's echo
        star,        ///< saw `*`
        bang,        ///< saw `!`
        value_line,  ///< `* ...` up to the line end
        error_line,  ///< `! ...` up to the line end
        text_line,   ///< anything else up to the line end
        discard,     ///< an oversize line, dropped up to its end
    };

    bool step(char c, bool& consume, Outcome& out);
    bool finish_line(Outcome& out);
    bool deliver_reply(ReplyKind kind, std::string_view text, Outcome& out);
    bool limit_piece(Axis axis, Outcome& out);
    bool report_garbage(Outcome& out);
    bool report_oversize(Outcome& out);
    void note_discarded(char c);
    void begin_reply();
    bool parse_value(std::string_view text);
    void learn_modes();

    State state_ = State::idle;
    std::string line_;             ///< the current token or line, at most kMaxLineBytes
    std::size_t discarded_ = 0;    ///< bytes dropped and not yet reported
    std::string discarded_head_;   ///< their first kDetailBytes
    Request discard_request_;      ///< the command whose oversize reply is being discarded

    std::deque<Expectation> expected_;
    std::vector<Axis> hits_;       ///< limit pieces of a reset in progress
    EchoMode echo_mode_ = EchoMode::unknown;
    std::optional<Feedback> feedback_mode_;

    Reply reply_;
    Event event_;
    DecodeError error_;
};

}  // namespace r2d::ptu
