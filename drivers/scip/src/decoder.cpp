#include "r2d/scip/decoder.hpp"

#include "r2d/scip/encoding.hpp"
#include "r2d/scip/reply_encoder.hpp"

#include "r2d/common/text.hpp"

#include <algorithm>
#include <cstdio>
#include <cstring>

// Line handling in one place, so the choices are easy to review:
// - A line ends at LF. A CR is an ordinary byte: the sensor sends LF only (reference §2.5), so a
//   CR makes the status/timestamp/data line that carries it fail its length, charset or checksum
//   test and the block is reported as damaged. Accepting CR would hide a transport that
//   translates line endings, which would corrupt binary-looking data elsewhere too.
// - Every error is reported once the decoder is back in step, i.e. at the damaged block's empty
//   line or at the echo that starts the next block, so discarded_bytes is exact.
// - Empty lines between blocks are ignored without an error: they carry no data and urg_library
//   provokes them by sending a bare LF at open.

namespace r2d::scip {

namespace {

constexpr bool is_printable(char c) noexcept {
    const auto u = static_cast<unsigned char>(c);
    return u >= 0x20 && u <= 0x7E;
}

bool all_printable(std::string_view s) noexcept {
    for (const char c : s)
        if (!is_printable(c)) return false;
    return true;
}

constexpr bool is_status_char(char c) noexcept {
    return (c >= '0' && c <= '9') || (c >= 'A' && c <= 'Z');
}

/// "XYs": two status characters and their checksum.
bool is_status_line(std::string_view line) noexcept {
    return line.size() == 3 && is_status_char(line[0]) && is_status_char(line[1]) &&
           checksum(line.substr(0, 2)) == line[2];
}

/// A well-formed echo of a known command: right body length, numeric scan parameters.
bool is_echo_line(std::string_view line, std::size_t max_bytes, ParsedRequest& parsed) noexcept {
    if (line.size() < 2 || line.size() > max_bytes || !all_printable(line)) return false;
    parsed = parse_request(line);
    if (parsed.command == Command::unknown) return false;
    if (parsed.body.size() != body_length(parsed.command)) return false;
    if (is_scan_command(parsed.command) && !parsed.scan) return false;
    return true;
}

/// Length of an untagged echo of a known command that ends `line` after some garbage, or 0.
std::size_t glued_echo_length(std::string_view line, ParsedRequest& parsed) noexcept {
    static constexpr std::size_t kLengths[] = {15, 12, 8, 7, 4, 3, 2};
    for (const std::size_t n : kLengths) {
        if (line.size() <= n) continue;
        const std::string_view tail = line.substr(line.size() - n);
        if (!all_printable(tail)) continue;
        ParsedRequest p = parse_request(tail);
        if (p.command == Command::unknown || p.has_tag || body_length(p.command) != n) continue;
        if (is_scan_command(p.command) && !p.scan) continue;
        if ((p.command == Command::ss || p.command == Command::cr || p.command == Command::hs ||
             p.command == Command::db) &&
            !p.number)
            continue;
        parsed = std::move(p);
        return n;
    }
    return 0;
}

std::string sized(const char* what, std::size_t got, std::size_t want) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "%s: %zu bytes, expected %zu", what, got, want);
    return buf;
}

/// Decodes `count` fixed-width groups; false when a character lies outside 0x30..0x6F.
/// The hot loop of the decoder: the validity test is folded into an OR over all characters.
template <int Width, bool Intensity>
bool decode_values(const char* in, std::size_t count, std::uint32_t* ranges,
                   std::uint32_t* intensities) noexcept {
    unsigned bad = 0;
    auto group = [&bad](const char* c, int width) noexcept {
        std::uint32_t v = 0;
        for (int k = 0; k < width; ++k) {
            const auto x = static_cast<std::uint8_t>(static_cast<unsigned char>(c[k]) - kEncodingOffset);
            bad |= x;
            v = (v << 6) | x;
        }
        return v;
    };
    for (std::size_t i = 0; i < count; ++i) {
        ranges[i] = group(in, Width);
        in += Width;
        if constexpr (Intensity) {
            intensities[i] = group(in, 3);
            in += 3;
        }
    }
    return (bad & 0xC0u) == 0;
}

}  // namespace

std::string_view to_string(DecodeErrorKind k) noexcept {
    switch (k) {
        case DecodeErrorKind::bad_checksum: return "bad checksum";
        case DecodeErrorKind::malformed_line: return "malformed line";
        case DecodeErrorKind::unexpected_echo: return "unexpected echo";
        case DecodeErrorKind::oversize_line: return "oversize line";
        case DecodeErrorKind::truncated_block: return "truncated block";
        case DecodeErrorKind::oversize_block: return "oversize block";
    }
    return "?";
}

std::string_view Reply::info_value(std::string_view key) const noexcept {
    for (const InfoLine& line : info)
        if (line.key == key) return line.value;
    return {};
}

void Decoder::reset() noexcept {
    state_ = State::echo;
    clear_partial();
    candidate_.clear();
    candidate_bytes_ = 0;
    candidate_oversize_ = false;
    candidate_echo_ = false;
    block_bytes_ = 0;
    expected_chars_ = 0;
    floor_chars_ = 0;
    joined_.clear();
    lookalike_held_ = false;
    pending_ = false;
    pending_bytes_ = 0;
}

std::size_t Decoder::buffered_bytes() const noexcept {
    std::size_t n = line_bytes_ + (pending_ ? pending_bytes_ : 0);
    switch (state_) {
        case State::status: n += candidate_bytes_; break;
        case State::info:
        case State::timestamp:
        case State::data:
        case State::end: n += block_bytes_; break;
        case State::echo:
        case State::skip: break;  // skip: the damaged block's bytes are pending_bytes_
    }
    return n;
}

void Decoder::clear_partial() noexcept {
    line_.clear();
    line_bytes_ = 0;
    line_oversize_ = false;
}

void Decoder::append_partial(const char* bytes, std::size_t n) {
    if (!line_oversize_ && line_bytes_ + n <= kMaxLineBytes) {
        line_.append(bytes, n);
        line_bytes_ += n;
        return;
    }
    // Oversize: keep only the tail, where an echo glued to the garbage would be.
    line_oversize_ = true;
    line_bytes_ += n;
    if (n >= kOversizeTailBytes) {
        line_.assign(bytes + n - kOversizeTailBytes, kOversizeTailBytes);
    } else {
        line_.append(bytes, n);
        if (line_.size() > kOversizeTailBytes) line_.erase(0, line_.size() - kOversizeTailBytes);
    }
}

Decoder::Result Decoder::feed(std::string_view bytes) noexcept {
    const char* const begin = bytes.data();
    const char* const end = begin + bytes.size();
    const char* p = begin;
    Outcome out = Outcome::need_more;
    while (p < end) {
        const auto avail = static_cast<std::size_t>(end - p);
        const auto* lf = static_cast<const char*>(std::memchr(p, '\n', avail));
        if (line_bytes_ == 0 && lf != nullptr && static_cast<std::size_t>(lf - p) <= kMaxLineBytes) {
            // Fast path: a complete line inside the input, decoded in place.
            const std::string_view line(p, static_cast<std::size_t>(lf - p));
            p = lf + 1;
            if (on_line(line, line.size() + 1, false, out))
                return {out, static_cast<std::size_t>(p - begin)};
            continue;
        }
        // A line split across chunks, or an oversize one.
        std::size_t take = lf != nullptr ? static_cast<std::size_t>(lf - p) : avail;
        bool forced_break = false;
        if (line_bytes_ + take > kMaxDiscardBytes) {
            take = kMaxDiscardBytes - line_bytes_;
            forced_break = true;
        }
        append_partial(p, take);
        p += take;
        if (forced_break || lf == p) {
            std::size_t raw = line_bytes_;
            if (!forced_break) {
                ++p;  // the LF
                ++raw;
            }
            const bool oversize = line_oversize_;
            // on_line may keep a view of the line only by copying it, so clearing after is safe.
            const bool done = on_line(line_, raw, oversize, out);
            clear_partial();
            if (done) return {out, static_cast<std::size_t>(p - begin)};
        }
    }
    return {Outcome::need_more, bytes.size()};
}

bool Decoder::on_line(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out) {
    bool done = false;
    switch (state_) {
        case State::echo: done = on_echo_state(line, raw_bytes, oversize, out); break;
        case State::status: done = on_status_state(line, raw_bytes, oversize, out); break;
        case State::info: done = on_info_line(line, raw_bytes, oversize, out); break;
        case State::timestamp: done = on_timestamp_line(line, raw_bytes, oversize, out); break;
        case State::data: done = on_data_line(line, raw_bytes, oversize, out); break;
        case State::end: done = on_end_line(line, raw_bytes, oversize, out); break;
        case State::skip: done = on_skip_state(line, raw_bytes, oversize, out); break;
    }
    if (!done && pending_ && pending_bytes_ >= kMaxDiscardBytes) {
        // Still out of step after this much: report what was dropped so far and go on hunting.
        if (state_ == State::skip) state_ = State::echo;
        return emit(out);
    }
    return done;
}

// ---------------------------------------------------------------------------------------------
// Between blocks

void Decoder::hold_candidate(std::string_view line, std::size_t raw_bytes, bool oversize) {
    candidate_.assign(line);
    candidate_bytes_ = raw_bytes;
    candidate_oversize_ = oversize;
    candidate_echo_ = !oversize && is_echo_line(candidate_, kMaxLineBytes, candidate_parsed_);
    state_ = State::status;
}

bool Decoder::on_echo_state(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out) {
    if (line.empty() && !oversize) {
        if (!pending_) return false;  // a stray empty line between blocks
        pending_bytes_ += raw_bytes;
        return emit(out);
    }
    hold_candidate(line, raw_bytes, oversize);
    // A well-formed echo ends a run of garbage: report the run now.
    if (candidate_echo_ && pending_) return emit(out);
    return false;
}

bool Decoder::on_status_state(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out) {
    if (!oversize && is_status_line(line)) {
        const Status status = Status::of(line[0], line[1]);
        if (candidate_echo_) {
            block_bytes_ = candidate_bytes_ + raw_bytes;
            start_block(candidate_, candidate_parsed_, status);
            return false;
        }
        ParsedRequest parsed;
        const std::size_t glued = glued_echo_length(candidate_, parsed);
        if (glued > 0) {
            // Garbage glued to an echo: the garbage is reported, the block is decoded.
            const std::size_t echo_bytes = glued + 1;
            const std::size_t garbage_bytes = candidate_bytes_ - echo_bytes;
            add_garbage(std::string_view(candidate_).substr(0, candidate_.size() - glued),
                        garbage_bytes, candidate_oversize_);
            block_bytes_ = echo_bytes + raw_bytes;
            start_block(std::string_view(candidate_).substr(candidate_.size() - glued), parsed, status);
        } else if (!candidate_oversize_ && candidate_.size() <= kMaxEchoBytes && all_printable(candidate_)) {
            // The echo of a command this codec does not know (e.g. RB answered 0E), or of a
            // known one with bad parameters (e.g. "MD00" answered 0C).
            block_bytes_ = candidate_bytes_ + raw_bytes;
            start_block(candidate_, parse_request(candidate_), status);
        } else {
            // Unreadable echo: the status line shows a block follows; drop the whole block.
            add_garbage(candidate_, candidate_bytes_ + raw_bytes, candidate_oversize_);
            state_ = State::skip;
            return false;
        }
        if (pending_ && state_ != State::skip) return emit(out);
        return false;
    }
    if (line.empty() && !oversize) {
        if (candidate_echo_) {
            // An echo and then the block's end: the status line was lost.
            block_bytes_ = candidate_bytes_;
            reply_.command = candidate_parsed_.command;
            reply_.echo.assign(candidate_);
            fail_block(DecodeErrorKind::malformed_line, "echo followed by an empty line, no status line");
            pending_bytes_ += raw_bytes;
            state_ = State::echo;
            return emit(out);
        }
        add_garbage(candidate_, candidate_bytes_ + raw_bytes, candidate_oversize_);
        state_ = State::echo;
        return emit(out);
    }
    if (candidate_echo_) {
        block_bytes_ = candidate_bytes_;
        reply_.command = candidate_parsed_.command;
        reply_.echo.assign(candidate_);
        if (!oversize && line.size() == 3 && is_status_char(line[0]) && is_status_char(line[1]))
            fail_block(DecodeErrorKind::bad_checksum, "status line " + text::escaped_preview(line) + " fails its checksum");
        else
            fail_block(oversize ? DecodeErrorKind::oversize_line : DecodeErrorKind::malformed_line,
                       "expected a status line after the echo, got " + text::escaped_preview(line));
        state_ = State::skip;
        return on_skip_state(line, raw_bytes, oversize, out);
    }
    // The candidate was garbage; the line that failed as its status may itself be an echo.
    add_garbage(candidate_, candidate_bytes_, candidate_oversize_);
    state_ = State::echo;
    return on_echo_state(line, raw_bytes, oversize, out);
}

void Decoder::add_garbage(std::string_view line, std::size_t raw_bytes, bool oversize) {
    if (!pending_) {
        pending_ = true;
        pending_bytes_ = 0;
        error_.kind = oversize ? DecodeErrorKind::oversize_line : DecodeErrorKind::unexpected_echo;
        error_.command = Command::unknown;
        error_.echo.clear();
        if (oversize)
            error_.detail = "line longer than " + std::to_string(kMaxLineBytes) + " bytes outside a block";
        else
            error_.detail = "not the echo of a SCIP command: " + text::escaped_preview(line);
    }
    pending_bytes_ += raw_bytes;
}

void Decoder::fail_block(DecodeErrorKind kind, std::string_view detail) {
    pending_ = true;
    pending_bytes_ = block_bytes_;
    error_.kind = kind;
    error_.command = reply_.command;
    error_.echo.assign(reply_.echo);
    error_.detail.assign(detail);
    state_ = State::skip;
}

bool Decoder::emit(Outcome& out) {
    pending_ = false;
    error_.discarded_bytes = pending_bytes_;
    pending_bytes_ = 0;
    out = Outcome::error;
    return true;
}

bool Decoder::restart_at_echo(std::string_view line, std::size_t raw_bytes, Outcome& out) {
    fail_block(DecodeErrorKind::truncated_block,
               "the echo " + text::escaped_preview(line) + " arrived before the block's empty line");
    hold_candidate(line, raw_bytes, false);
    return emit(out);
}

bool Decoder::on_skip_state(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out) {
    if (line.empty() && !oversize) {
        pending_bytes_ += raw_bytes;
        state_ = State::echo;
        return emit(out);
    }
    ParsedRequest parsed;
    if (!oversize && is_echo_line(line, kMaxEchoBytes, parsed)) {
        // The damaged block lost its empty line; this echo starts the next block.
        hold_candidate(line, raw_bytes, false);
        return emit(out);
    }
    pending_bytes_ += raw_bytes;
    return false;
}

// ---------------------------------------------------------------------------------------------
// Inside a block

void Decoder::start_block(std::string_view echo, const ParsedRequest& parsed, Status status) {
    reply_.kind = ReplyKind::status;
    reply_.command = parsed.command;
    reply_.echo.assign(echo);
    reply_.tag.assign(parsed.tag);
    reply_.status = status;
    reply_.info.clear();
    reply_.timestamp_ms = 0;
    reply_.ranges_mm.clear();
    reply_.intensities.clear();
    joined_.clear();
    expected_chars_ = 0;
    floor_chars_ = 0;
    lookalike_held_ = false;

    const Command c = parsed.command;
    if ((c == Command::vv || c == Command::pp || c == Command::ii) && status.accepted()) {
        reply_.kind = ReplyKind::info;
        state_ = State::info;
    } else if (c == Command::tm1 && status.accepted()) {
        reply_.kind = ReplyKind::time;
        state_ = State::timestamp;
    } else if ((is_continuous(c) && status.scan_data()) ||
               (is_scan_command(c) && !is_continuous(c) && status.accepted())) {
        reply_.kind = ReplyKind::scan;
        if (!parsed.scan || parsed.scan->end_step < parsed.scan->start_step) {
            const char* why = parsed.scan ? "scan echo has its end step before its start step"
                                          : "scan echo has non-numeric parameters";
            if (pending_) {
                pending_bytes_ += block_bytes_;  // part of the garbage run already pending
                state_ = State::skip;
            } else {
                fail_block(DecodeErrorKind::malformed_line, why);
            }
            return;
        }
        reply_.scan = *parsed.scan;
        const std::size_t steps =
            static_cast<std::size_t>(parsed.scan->end_step) - parsed.scan->start_step + 1;
        const std::size_t cluster = std::max<std::size_t>(parsed.scan->cluster, 1);
        const std::size_t per_value = static_cast<std::size_t>(distance_width(c)) + (has_intensity(c) ? 3 : 0);
        expected_chars_ = (steps + cluster - 1) / cluster * per_value;
        floor_chars_ = steps / cluster * per_value;
        joined_.reserve(expected_chars_);
        state_ = State::timestamp;
    } else {
        state_ = State::end;
    }
    if (reply_.kind != ReplyKind::scan) {
        reply_.scan = ScanRequest{};
        reply_.scan.command = c;
    }
}

bool Decoder::deliver(Outcome& out) {
    state_ = State::echo;
    out = Outcome::reply;
    return true;
}

bool Decoder::on_info_line(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out) {
    if (oversize) {
        fail_block(DecodeErrorKind::oversize_line, "info line longer than " + std::to_string(kMaxLineBytes) + " bytes");
        pending_bytes_ += raw_bytes;
        return false;
    }
    if (line.empty()) {
        block_bytes_ += raw_bytes;
        return deliver(out);
    }
    // KEY:VALUE;s by position: the checksum character may itself be ';' or ':'.
    const std::size_t n = line.size();
    const std::size_t colon = line.find(':');
    const bool shaped = n >= 4 && colon != 0 && colon != std::string_view::npos && colon <= n - 3 && line[n - 2] == ';';
    bool variant = false;
    const bool sum_ok = shaped && info_checksum_ok(line, colon, variant);
    if (sum_ok && reply_.info.size() == kMaxInfoLines) {
        block_bytes_ += raw_bytes;
        fail_block(DecodeErrorKind::oversize_block,
                   "info block longer than " + std::to_string(kMaxInfoLines) + " lines");
        return false;
    }
    if (sum_ok) {
        InfoLine& info = reply_.info.emplace_back();
        info.key.assign(line.substr(0, colon));
        info.value.assign(line.substr(colon + 1, n - 2 - (colon + 1)));
        info.checksum_variant = variant;
        block_bytes_ += raw_bytes;
        return false;
    }
    // Only a line that cannot be an info line may be the next block's echo.
    ParsedRequest parsed;
    if (is_echo_line(line, kMaxEchoBytes, parsed)) return restart_at_echo(line, raw_bytes, out);
    block_bytes_ += raw_bytes;
    if (!shaped)
        fail_block(DecodeErrorKind::malformed_line, "info line " + text::escaped_preview(line) + " is not KEY:VALUE;s");
    else
        fail_block(DecodeErrorKind::bad_checksum, "info line " + text::escaped_preview(line) + " fails its checksum");
    return false;
}

bool Decoder::info_checksum_ok(std::string_view line, std::size_t colon, bool& variant) const noexcept {
    const std::size_t n = line.size();
    const char sum = line[n - 1];
    if (checksum(line.substr(0, n - 2)) == sum) return true;
    variant = true;
    if (checksum(line.substr(0, n - 1)) == sum) return true;  // urg_library: ';' included
    if (reply_.command == Command::ii && line.substr(0, colon) == "SCSP") {
        // hokuyoaist: some UTM-30LX firmware sums SCSP only up to the "<-".
        const std::size_t arrow = line.find("<-");
        return arrow != std::string_view::npos && arrow < n - 2 && checksum(line.substr(0, arrow)) == sum;
    }
    return false;
}

bool Decoder::on_timestamp_line(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out) {
    if (oversize) {
        fail_block(DecodeErrorKind::oversize_line, "timestamp line longer than " + std::to_string(kMaxLineBytes) + " bytes");
        pending_bytes_ += raw_bytes;
        return false;
    }
    if (line.empty()) {
        block_bytes_ += raw_bytes;
        fail_block(DecodeErrorKind::truncated_block, "block ended before its timestamp line");
        state_ = State::echo;
        return emit(out);
    }
    // Position first: five characters with a matching checksum and a decodable value are the
    // timestamp, whatever they look like; only another line may be the next block's echo.
    const bool sized_ok = line.size() == 5;
    const bool sum_ok = sized_ok && checksum(line.substr(0, 4)) == line[4];
    const auto stamp = sum_ok ? decode(line.substr(0, 4)) : std::nullopt;
    if (stamp) {
        block_bytes_ += raw_bytes;
        reply_.timestamp_ms = *stamp;
        state_ = reply_.kind == ReplyKind::scan ? State::data : State::end;
        return false;
    }
    ParsedRequest parsed;
    if (is_echo_line(line, kMaxEchoBytes, parsed)) return restart_at_echo(line, raw_bytes, out);
    block_bytes_ += raw_bytes;
    if (!sized_ok)
        fail_block(DecodeErrorKind::malformed_line, sized("timestamp line", line.size(), 5));
    else if (!sum_ok)
        fail_block(DecodeErrorKind::bad_checksum, "timestamp line " + text::escaped_preview(line) + " fails its checksum");
    else
        fail_block(DecodeErrorKind::malformed_line, "timestamp line " + text::escaped_preview(line) + " has characters outside the encoding");
    return false;
}

std::size_t Decoder::expected_payload(std::size_t line_bytes) const noexcept {
    const std::size_t have = joined_.size();
    if (have % kDataLineChars != 0) return 0;
    for (const std::size_t total : {expected_chars_, floor_chars_})
        if (total > have && line_bytes == std::min(kDataLineChars, total - have) + 1) return line_bytes - 1;
    return 0;
}

bool Decoder::data_complete() const noexcept {
    return joined_.size() == expected_chars_ || joined_.size() == floor_chars_;
}

bool Decoder::on_data_line(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out) {
    if (lookalike_held_) {
        lookalike_held_ = false;
        // The line taken as the last data line looked like an echo, and a status line follows
        // it where the block's empty line belongs: it was the next block's echo.
        if (!oversize && is_status_line(line)) return reread_lookalike_as_echo(line, raw_bytes, out);
    }
    const std::size_t n = line.size();
    const std::size_t have = joined_.size();
    // Position first: where the block expects a data line, a line of exactly that length whose
    // checksum matches is data, even when it looks like an echo (a block's echo is its first
    // line, never one of its data lines).
    const std::size_t want = oversize ? 0 : expected_payload(n);
    const bool sized_ok = want > 0;
    if (sized_ok && checksum(line.substr(0, want)) == line[want]) {
        joined_.append(line.substr(0, want));
        block_bytes_ += raw_bytes;
        if (data_complete()) hold_if_lookalike(line, raw_bytes);
        return false;
    }
    if (oversize) {
        fail_block(DecodeErrorKind::oversize_line, "data line longer than " + std::to_string(kMaxLineBytes) + " bytes");
        pending_bytes_ += raw_bytes;
        return false;
    }
    if (n == 0) {
        block_bytes_ += raw_bytes;
        return finish_scan(out);
    }
    // Only a line that cannot be the expected data line may start the next block.
    ParsedRequest parsed;
    if (is_echo_line(line, kMaxEchoBytes, parsed)) return restart_at_echo(line, raw_bytes, out);
    block_bytes_ += raw_bytes;
    if (sized_ok) {
        fail_block(DecodeErrorKind::bad_checksum, "data line " + std::to_string(have / kDataLineChars + 1) + " fails its checksum");
        return false;
    }
    // A shorter line where a full one was expected is kept, so that a block which lost a line
    // in the middle is reported as truncated at its empty line; any line after it is malformed.
    const std::size_t payload_chars = n - 1;
    if (payload_chars == 0 || payload_chars > kDataLineChars || have % kDataLineChars != 0 ||
        have + payload_chars > expected_chars_) {
        char buf[160];
        std::snprintf(buf, sizeof buf,
                      "data line %zu has %zu characters; %zu of %zu received, lines carry 64",
                      have / kDataLineChars + 1, payload_chars, have, expected_chars_);
        fail_block(DecodeErrorKind::malformed_line, buf);
        return false;
    }
    const std::string_view payload = line.substr(0, payload_chars);
    if (checksum(payload) != line[payload_chars]) {
        fail_block(DecodeErrorKind::bad_checksum, "data line " + std::to_string(have / kDataLineChars + 1) + " fails its checksum");
        return false;
    }
    joined_.append(payload);
    return false;
}

void Decoder::hold_if_lookalike(std::string_view line, std::size_t raw_bytes) {
    ParsedRequest parsed;
    if (!is_echo_line(line, kMaxEchoBytes, parsed)) return;
    if (parsed.scan && parsed.scan->end_step < parsed.scan->start_step) return;  // no block starts from it
    candidate_.assign(line);
    candidate_bytes_ = raw_bytes;
    candidate_oversize_ = false;
    candidate_echo_ = is_echo_line(candidate_, kMaxEchoBytes, candidate_parsed_);  // views into candidate_
    lookalike_held_ = true;
}

bool Decoder::reread_lookalike_as_echo(std::string_view status_line, std::size_t raw_bytes, Outcome& out) {
    joined_.resize(joined_.size() - (candidate_.size() - 1));
    block_bytes_ -= candidate_bytes_;
    fail_block(DecodeErrorKind::truncated_block,
               "the echo " + text::escaped_preview(candidate_) + " arrived before the block's empty line");
    emit(out);
    block_bytes_ = candidate_bytes_ + raw_bytes;
    start_block(candidate_, candidate_parsed_, Status::of(status_line[0], status_line[1]));
    return true;
}

bool Decoder::finish_scan(Outcome& out) {
    if (!data_complete()) {
        fail_block(DecodeErrorKind::truncated_block,
                   sized("scan data ended early", joined_.size(), expected_chars_));
        state_ = State::echo;
        return emit(out);
    }
    const Command c = reply_.command;
    const std::size_t per_value = static_cast<std::size_t>(distance_width(c)) + (has_intensity(c) ? 3 : 0);
    const std::size_t values = joined_.size() / per_value;
    reply_.ranges_mm.resize(values);
    bool ok = false;
    if (has_intensity(c)) {
        reply_.intensities.resize(values);
        ok = decode_values<3, true>(joined_.data(), values, reply_.ranges_mm.data(), reply_.intensities.data());
    } else if (distance_width(c) == 2) {
        ok = decode_values<2, false>(joined_.data(), values, reply_.ranges_mm.data(), nullptr);
    } else {
        ok = decode_values<3, false>(joined_.data(), values, reply_.ranges_mm.data(), nullptr);
    }
    if (!ok) {
        reply_.ranges_mm.clear();
        reply_.intensities.clear();
        fail_block(DecodeErrorKind::malformed_line, "scan data has characters outside the encoding");
        state_ = State::echo;
        return emit(out);
    }
    return deliver(out);
}

bool Decoder::on_end_line(std::string_view line, std::size_t raw_bytes, bool oversize, Outcome& out) {
    if (line.empty() && !oversize) {
        block_bytes_ += raw_bytes;
        return deliver(out);
    }
    ParsedRequest parsed;
    if (!oversize && is_echo_line(line, kMaxEchoBytes, parsed)) return restart_at_echo(line, raw_bytes, out);
    if (oversize) {
        fail_block(DecodeErrorKind::oversize_line, "line longer than " + std::to_string(kMaxLineBytes) + " bytes where the block's empty line was expected");
    } else {
        fail_block(DecodeErrorKind::malformed_line, "expected the block's empty line, got " + text::escaped_preview(line));
    }
    pending_bytes_ += raw_bytes;
    return false;
}

}  // namespace r2d::scip
