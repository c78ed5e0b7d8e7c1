#include "r2d/ptu/decoder.hpp"

#include "ascii.hpp"

#include <algorithm>
#include <charconv>

namespace r2d::ptu {

namespace {

// Pieces of a reset accepted before further `!P`/`!T` count as events: a real reset sends
// four, and endless garbage must not grow the vector.
constexpr std::size_t kMaxResetHits = 16;

using ascii::is_alnum;
using ascii::is_alpha;
using ascii::is_digit;
using ascii::upper;
/// Printable ASCII other than space: a byte that can start a token.
constexpr bool is_graphic(char c) noexcept {
    const auto u = static_cast<unsigned char>(c);
    return u >= 0x21 && u <= 0x7E;
}
constexpr bool is_control(char c) noexcept {
    const auto u = static_cast<unsigned char>(c);
    return (u < 0x20 && c != '\t') || u == 0x7F;
}
constexpr bool is_blank(char c) noexcept { return c == ' ' || c == '\t'; }

bool iequals(std::string_view a, std::string_view b) noexcept {
    if (a.size() != b.size()) return false;
    for (std::size_t i = 0; i < a.size(); ++i)
        if (upper(a[i]) != upper(b[i])) return false;
    return true;
}

bool contains_ci(std::string_view text, std::string_view needle) noexcept {
    if (needle.size() > text.size()) return false;
    for (std::size_t i = 0; i + needle.size() <= text.size(); ++i)
        if (iequals(text.substr(i, needle.size()), needle)) return true;
    return false;
}

/// Whole-word, case-insensitive: words are runs of letters and digits.
bool has_word(std::string_view text, std::string_view word) noexcept {
    std::size_t i = 0;
    while (i < text.size()) {
        while (i < text.size() && !is_alnum(text[i])) ++i;
        std::size_t j = i;
        while (j < text.size() && is_alnum(text[j])) ++j;
        if (j > i && iequals(text.substr(i, j - i), word)) return true;
        i = j;
    }
    return false;
}

/// The n-th blank-separated token (0-based); empty when there are fewer.
std::string_view token_at(std::string_view text, std::size_t n) noexcept {
    std::size_t i = 0;
    for (std::size_t k = 0;; ++k) {
        while (i < text.size() && is_blank(text[i])) ++i;
        if (i >= text.size()) return {};
        std::size_t j = i;
        while (j < text.size() && !is_blank(text[j])) ++j;
        if (k == n) return text.substr(i, j - i);
        i = j;
    }
}

std::string_view strip_punctuation(std::string_view t) noexcept {
    while (!t.empty() && (t.back() == '.' || t.back() == ',' || t.back() == ';' || t.back() == ':')) t.remove_suffix(1);
    return t;
}

std::optional<std::int64_t> to_integer(std::string_view t) noexcept {
    if (!t.empty() && t.front() == '+') t.remove_prefix(1);
    if (t.empty()) return std::nullopt;
    std::int64_t v = 0;
    const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), v);
    if (ec != std::errc{} || end != t.data() + t.size()) return std::nullopt;
    return v;
}

std::optional<double> to_decimal(std::string_view t) noexcept {
    if (!t.empty() && t.front() == '+') t.remove_prefix(1);
    if (t.empty()) return std::nullopt;
    double v = 0.0;
    const auto [end, ec] = std::from_chars(t.data(), t.data() + t.size(), v, std::chars_format::fixed);
    if (ec != std::errc{} || end != t.data() + t.size()) return std::nullopt;
    return v;
}

/// The first blank-separated token that is an integer: "2000", "Current Pan position is -2500",
/// "Target Pan speed is 1000 positions/sec".
std::optional<std::int64_t> first_integer(std::string_view text) noexcept {
    for (std::size_t n = 0;; ++n) {
        const std::string_view t = token_at(text, n);
        if (t.empty()) return std::nullopt;
        if (auto v = to_integer(strip_punctuation(t))) return v;
    }
}

std::optional<double> first_decimal(std::string_view text) noexcept {
    for (std::size_t n = 0;; ++n) {
        const std::string_view t = token_at(text, n);
        if (t.empty()) return std::nullopt;
        if (auto v = to_decimal(strip_punctuation(t))) return v;
    }
}

std::optional<Axis> axis_word(std::string_view t) noexcept {
    if (iequals(t, "pan")) return Axis::pan;
    if (iequals(t, "tilt")) return Axis::tilt;
    return std::nullopt;
}

bool looks_like_banner(std::string_view line) noexcept {
    return contains_ci(line, "PAN-TILT") || contains_ci(line, "Initializing") ||
           contains_ci(line, "Directed Perception") || contains_ci(line, "FLIR");
}

std::optional<UnitStatus> parse_unit_status(std::string_view text) noexcept {
    UnitStatus s;
    if (text.find(',') != std::string_view::npos) {
        // D48E terse: volts,head degF,pan motor degF,tilt motor degF.
        std::string_view fields[4];
        std::size_t n = 0;
        std::string_view rest = text;
        while (true) {
            const std::size_t comma = rest.find(',');
            if (n == 4) return std::nullopt;
            fields[n++] = rest.substr(0, comma);
            if (comma == std::string_view::npos) break;
            rest.remove_prefix(comma + 1);
        }
        if (n != 4) return std::nullopt;
        for (auto& f : fields) {
            while (!f.empty() && is_blank(f.front())) f.remove_prefix(1);
            while (!f.empty() && is_blank(f.back())) f.remove_suffix(1);
        }
        const auto volts = to_decimal(fields[0]);
        const auto head = to_integer(fields[1]);
        const auto pan = to_integer(fields[2]);
        const auto tilt = to_integer(fields[3]);
        if (!volts || !head || !pan || !tilt) return std::nullopt;
        s.supply_voltage_v = *volts;
        s.head_temperature_degf = static_cast<std::int32_t>(*head);
        s.pan_motor_temperature_degf = static_cast<std::int32_t>(*pan);
        s.tilt_motor_temperature_degf = static_cast<std::int32_t>(*tilt);
        return s;
    }
    // D46 verbose: "Input 30 VDC @ 86 degF".
    bool have_volts = false;
    for (std::size_t n = 1;; ++n) {
        const std::string_view t = token_at(text, n);
        if (t.empty()) break;
        const std::string_view before = token_at(text, n - 1);
        if (iequals(t, "VDC")) {
            if (auto v = to_decimal(before)) {
                s.supply_voltage_v = *v;
                have_volts = true;
            }
        } else if (iequals(t, "degF")) {
            if (auto v = to_integer(before)) s.head_temperature_degf = static_cast<std::int32_t>(*v);
        }
    }
    if (!have_volts) return std::nullopt;
    return s;
}

std::optional<StepMode> parse_step_mode(std::string_view text) noexcept {
    if (has_word(text, "full")) return StepMode::full;
    if (has_word(text, "half")) return StepMode::half;
    if (has_word(text, "quarter")) return StepMode::quarter;
    if (has_word(text, "eighth")) return StepMode::eighth;
    if (has_word(text, "auto") || has_word(text, "automatic")) return StepMode::automatic;
    // A terse single letter, as in the WPx selectors.
    if (text.size() == 1) {
        switch (upper(text[0])) {
            case 'F': return StepMode::full;
            case 'H': return StepMode::half;
            case 'Q': return StepMode::quarter;
            case 'E': return StepMode::eighth;
            case 'A': return StepMode::automatic;
            default: break;
        }
    }
    return std::nullopt;
}

}  // namespace

std::string_view to_string(DeviceError e) noexcept {
    switch (e) {
        case DeviceError::none: return "none";
        case DeviceError::max_position: return "max_position";
        case DeviceError::min_position: return "min_position";
        case DeviceError::max_speed: return "max_speed";
        case DeviceError::min_speed: return "min_speed";
        case DeviceError::illegal_command: return "illegal_command";
        case DeviceError::illegal_argument: return "illegal_argument";
        case DeviceError::other: return "other";
    }
    return "?";
}

std::string_view to_string(EventKind k) noexcept {
    switch (k) {
        case EventKind::pan_limit: return "pan_limit";
        case EventKind::tilt_limit: return "tilt_limit";
        case EventKind::banner: return "banner";
        case EventKind::text: return "text";
    }
    return "?";
}

std::string_view to_string(DecodeErrorKind k) noexcept {
    switch (k) {
        case DecodeErrorKind::garbage: return "garbage";
        case DecodeErrorKind::oversize_line: return "oversize_line";
        case DecodeErrorKind::bad_value: return "bad_value";
        case DecodeErrorKind::mismatched_reply: return "mismatched_reply";
    }
    return "?";
}

DeviceErrorInfo classify_error(std::string_view text) noexcept {
    DeviceErrorInfo info;
    const std::string_view w0 = token_at(text, 0), w1 = token_at(text, 1), w2 = token_at(text, 2),
                           w3 = token_at(text, 3);
    // "Maximum allowable Pan position is 3090"
    if ((iequals(w0, "maximum") || iequals(w0, "minimum")) && iequals(w1, "allowable") && axis_word(w2) &&
        iequals(w3, "position")) {
        info.error = iequals(w0, "maximum") ? DeviceError::max_position : DeviceError::min_position;
        info.axis = axis_word(w2);
        info.bound = first_integer(text);
        return info;
    }
    // "Pan speed cannot exceed 1985 positions/sec", "Tilt speed cannot exceed 4002 pos/sec"
    if (iequals(w1, "speed") && iequals(w2, "cannot") && iequals(w3, "exceed")) {
        info.error = DeviceError::max_speed;
        info.axis = axis_word(w0);
        info.bound = first_integer(text);
        return info;
    }
    // "Motor speed cannot be less than 31 pos/sec"
    if (iequals(w1, "speed") && iequals(w2, "cannot") && iequals(w3, "be") && iequals(token_at(text, 4), "less")) {
        info.error = DeviceError::min_speed;
        info.axis = axis_word(w0);
        info.bound = first_integer(text);
        return info;
    }
    if (iequals(w0, "illegal") && iequals(w1, "command")) {
        info.error = DeviceError::illegal_command;
        return info;
    }
    if (iequals(w0, "illegal") && iequals(w1, "argument")) {
        info.error = DeviceError::illegal_argument;
        return info;
    }
    return info;
}

void Decoder::expect(std::string_view sent) {
    std::size_t start = 0;
    for (std::size_t i = 0; i < sent.size(); ++i) {
        const char c = sent[i];
        if (c != ' ' && c != '\r' && c != '\n') continue;
        if (i > start) {
            Expectation ex;
            ex.request = parse_request(sent.substr(start, i - start));
            ex.echo.reserve(i + 1 - start);
            for (std::size_t k = start; k <= i; ++k) ex.echo.push_back(upper(sent[k]));
            expected_.push_back(std::move(ex));
        }
        start = i + 1;
    }
}

void Decoder::clear_expected() noexcept {
    expected_.clear();
    hits_.clear();
    // An echo being matched has nothing left to match: what was read of it is plain text.
    if (state_ == State::echo) state_ = State::text_line;
}

Decoder::Outcome Decoder::retype_last_reply(std::string_view sent) {
    const std::size_t queued = expected_.size();
    expect(sent);
    if (expected_.size() != queued + 1) {
        expected_.resize(queued);
        return Outcome::need_more;
    }
    // deliver_reply() answers the front expectation: move the new one there.
    std::rotate(expected_.begin(), expected_.end() - 1, expected_.end());
    const ReplyKind kind = reply_.kind;
    const std::string text = reply_.text;
    const bool echoed = reply_.echoed;
    hits_.assign(reply_.limit_hits.begin(), reply_.limit_hits.end());
    Outcome out = Outcome::need_more;
    deliver_reply(kind, text, out);
    reply_.echoed = echoed;
    return out;
}

void Decoder::reset() noexcept {
    state_ = State::idle;
    line_.clear();
    discarded_ = 0;
    discarded_head_.clear();
    discard_request_ = Request{};
    expected_.clear();
    hits_.clear();
}

Decoder::Result Decoder::feed(std::string_view bytes) noexcept {
    std::size_t i = 0;
    Outcome out = Outcome::need_more;
    while (i < bytes.size()) {
        bool consume = true;
        const bool done = step(bytes[i], consume, out);
        if (consume) ++i;
        if (done) return {out, i};
    }
    return {Outcome::need_more, i};
}

bool Decoder::report_garbage(Outcome& out) {
    error_.kind = DecodeErrorKind::garbage;
    error_.request = Request{};
    error_.text = discarded_head_;
    error_.discarded_bytes = discarded_;
    discarded_ = 0;
    discarded_head_.clear();
    out = Outcome::error;
    return true;
}

void Decoder::note_discarded(char c) {
    ++discarded_;
    if (discarded_head_.size() < kDetailBytes) discarded_head_.push_back(c);
}

bool Decoder::report_oversize(Outcome& out) {
    error_.kind = DecodeErrorKind::oversize_line;
    error_.request = std::move(discard_request_);
    discard_request_ = Request{};
    error_.text = discarded_head_;
    error_.discarded_bytes = discarded_;
    discarded_ = 0;
    discarded_head_.clear();
    out = Outcome::error;
    return true;
}

bool Decoder::step(char c, bool& consume, Outcome& out) {
    switch (state_) {
        case State::idle:
            if (c == '\r' || c == '\n' || c == ' ') return false;
            if (!is_graphic(c)) {
                note_discarded(c);
                return discarded_ >= kMaxDiscardBytes ? report_garbage(out) : false;
            }
            if (discarded_ > 0) {
                consume = false;
                return report_garbage(out);
            }
            line_.clear();
            if (c == '*') {
                state_ = State::star;
            } else if (c == '!') {
                state_ = State::bang;
            } else {
                line_.push_back(c);
                state_ = (!expected_.empty() && !expected_.front().echoed && expected_.front().echo[0] == upper(c))
                             ? State::echo
                             : State::text_line;
                if (state_ == State::echo && expected_.front().echo.size() == 1) {
                    expected_.front().echoed = true;
                    state_ = State::idle;
                }
            }
            return false;

        case State::echo: {
            Expectation& ex = expected_.front();
            if (upper(c) != ex.echo[line_.size()]) {
                // Not the echo after all: what matched starts an ordinary line.
                state_ = State::text_line;
                consume = false;
                return false;
            }
            line_.push_back(c);
            if (line_.size() == ex.echo.size()) {
                ex.echoed = true;
                line_.clear();
                state_ = State::idle;
            }
            return false;
        }

        case State::star:
            if (c == ' ') {
                state_ = State::value_line;
                return false;
            }
            consume = false;
            if (is_graphic(c)) {
                // "**..." or "*abc": not a reply shape, e.g. a decorated banner line.
                line_.assign("*");
                state_ = State::text_line;
                return false;
            }
            state_ = State::idle;
            return deliver_reply(ReplyKind::ok, {}, out);

        case State::bang:
            if (c == ' ') {
                state_ = State::error_line;
                return false;
            }
            if (c == 'P' || c == 'p' || c == 'T' || c == 't') {
                state_ = State::idle;
                return limit_piece(upper(c) == 'P' ? Axis::pan : Axis::tilt, out);
            }
            line_.assign("!");
            state_ = State::text_line;
            consume = false;
            return false;

        case State::value_line:
        case State::error_line:
        case State::text_line:
            if (c == '\r' || c == '\n') return finish_line(out);
            if (line_.size() >= kMaxLineBytes) {
                discarded_ = line_.size();
                discarded_head_.assign(line_, 0, kDetailBytes);
                line_.clear();
                discard_request_ = Request{};
                if (state_ != State::text_line && !expected_.empty()) {
                    // The reply was destroyed: its command will not get another.
                    discard_request_ = std::move(expected_.front().request);
                    expected_.pop_front();
                    hits_.clear();
                }
                state_ = State::discard;
                consume = false;
                return false;
            }
            line_.push_back(c);
            return false;

        case State::discard:
            if (c == '\r' || c == '\n') {
                state_ = State::idle;
                return report_oversize(out);
            }
            note_discarded(c);
            return discarded_ >= kMaxDiscardBytes ? report_oversize(out) : false;
    }
    return false;
}

bool Decoder::finish_line(Outcome& out) {
    const State kind = state_;
    state_ = State::idle;
    std::string_view text = line_;
    while (!text.empty() && is_blank(text.back())) text.remove_suffix(1);
    if (kind == State::text_line) {
        for (const char c : text) {
            if (is_control(c)) {
                error_.kind = DecodeErrorKind::garbage;
                error_.request = Request{};
                error_.text.assign(text.substr(0, kDetailBytes));
                error_.discarded_bytes = line_.size();
                out = Outcome::error;
                return true;
            }
        }
        event_.kind = looks_like_banner(text) ? EventKind::banner : EventKind::text;
        event_.text.assign(text);
        out = Outcome::event;
        return true;
    }
    if (kind == State::error_line) return deliver_reply(ReplyKind::error, text, out);
    return deliver_reply(text.empty() ? ReplyKind::ok : ReplyKind::value, text, out);
}

bool Decoder::limit_piece(Axis axis, Outcome& out) {
    if (!expected_.empty() && is_reset(expected_.front().request.command) && hits_.size() < kMaxResetHits) {
        hits_.push_back(axis);
        return false;
    }
    event_.kind = axis == Axis::pan ? EventKind::pan_limit : EventKind::tilt_limit;
    event_.text.clear();
    out = Outcome::event;
    return true;
}

void Decoder::begin_reply() {
    reply_.kind = ReplyKind::ok;
    reply_.solicited = false;
    reply_.echoed = false;
    reply_.text.clear();
    reply_.verbose = false;
    reply_.limit_hits.assign(hits_.begin(), hits_.end());
    hits_.clear();
    reply_.position_counts.reset();
    reply_.speed_pos_per_s.reset();
    reply_.acceleration_pos_per_s2.reset();
    reply_.resolution_arcsec_per_position.reset();
    reply_.echo_on.reset();
    reply_.feedback.reset();
    reply_.limit_mode.reset();
    reply_.control_mode.reset();
    reply_.continuous_pan.reset();
    reply_.step_mode.reset();
    reply_.unit_status.reset();
    reply_.error = DeviceErrorInfo{DeviceError::none, std::nullopt, std::nullopt};
    if (!expected_.empty()) {
        reply_.request = std::move(expected_.front().request);
        reply_.echoed = expected_.front().echoed;
        reply_.solicited = true;
        expected_.pop_front();
    } else {
        reply_.request = Request{};
    }
}

bool Decoder::deliver_reply(ReplyKind kind, std::string_view text, Outcome& out) {
    begin_reply();
    reply_.kind = kind;
    reply_.text.assign(text);
    if (kind == ReplyKind::error) {
        reply_.error = classify_error(reply_.text);
        out = Outcome::reply;
        return true;
    }
    if (kind == ReplyKind::value) {
        for (const char c : reply_.text)
            if (is_alpha(c)) reply_.verbose = true;
        const Command cmd = reply_.request.command;
        const auto axis = axis_of(cmd);
        // A verbose reply names its axis; the other axis's word means the replies and the
        // expectations are out of step (e.g. a lost reply).
        if (reply_.verbose && axis && cmd != Command::pc && cmd != Command::pce && cmd != Command::pcd) {
            const bool pan = has_word(reply_.text, "pan"), tilt = has_word(reply_.text, "tilt");
            if ((*axis == Axis::pan && tilt && !pan) || (*axis == Axis::tilt && pan && !tilt)) {
                error_.kind = DecodeErrorKind::mismatched_reply;
                error_.request = reply_.request;
                error_.text = reply_.text;
                error_.discarded_bytes = 0;
                out = Outcome::error;
                return true;
            }
        }
        if (reply_.request.is_query() && !parse_value(reply_.text)) {
            error_.kind = DecodeErrorKind::bad_value;
            error_.request = reply_.request;
            error_.text = reply_.text;
            error_.discarded_bytes = 0;
            out = Outcome::error;
            return true;
        }
    }
    learn_modes();
    out = Outcome::reply;
    return true;
}

bool Decoder::parse_value(std::string_view text) {
    switch (reply_.request.command) {
        case Command::pp: case Command::tp: case Command::po: case Command::to:
        case Command::pn: case Command::px: case Command::tn: case Command::tx:
        case Command::pnu: case Command::pxu: case Command::tnu: case Command::txu:
            reply_.position_counts = first_integer(text);
            return reply_.position_counts.has_value();
        case Command::ps: case Command::ts: case Command::pd: case Command::td:
        case Command::pb: case Command::tb: case Command::pu: case Command::tu:
        case Command::pl: case Command::tl:
            reply_.speed_pos_per_s = first_integer(text);
            return reply_.speed_pos_per_s.has_value();
        case Command::pa: case Command::ta:
            reply_.acceleration_pos_per_s2 = first_integer(text);
            return reply_.acceleration_pos_per_s2.has_value();
        case Command::pr: case Command::tr: {
            const auto v = first_decimal(text);
            if (!v || !(*v > 0.0)) return false;
            reply_.resolution_arcsec_per_position = v;
            return true;
        }
        case Command::e: {
            const bool on = has_word(text, "on") || has_word(text, "ee");
            const bool off = has_word(text, "off") || has_word(text, "ed");
            if (on == off) return false;
            reply_.echo_on = on;
            return true;
        }
        case Command::f: {
            const bool verbose = has_word(text, "verbose") || has_word(text, "fv");
            const bool terse = has_word(text, "terse") || has_word(text, "ft");
            if (verbose == terse) return false;
            reply_.feedback = verbose ? Feedback::verbose : Feedback::terse;
            return true;
        }
        case Command::l:
            // PTUFREE recognises user limits by the substring "user" (wording unverified).
            if (contains_ci(text, "user") || has_word(text, "lu")) reply_.limit_mode = LimitMode::user;
            else if (has_word(text, "disabled") || has_word(text, "ld")) reply_.limit_mode = LimitMode::disabled;
            else if (has_word(text, "enabled") || has_word(text, "le")) reply_.limit_mode = LimitMode::factory;
            return reply_.limit_mode.has_value();
        case Command::c:
            if (has_word(text, "independent") || has_word(text, "ci")) reply_.control_mode = ControlMode::independent;
            else if (has_word(text, "velocity") || has_word(text, "cv")) reply_.control_mode = ControlMode::velocity;
            return reply_.control_mode.has_value();
        case Command::pc:
            // Wording unverified: accept the obvious words and the mnemonics.
            if (has_word(text, "disabled") || has_word(text, "off") || has_word(text, "pcd")) reply_.continuous_pan = false;
            else if (has_word(text, "enabled") || has_word(text, "on") || has_word(text, "pce")) reply_.continuous_pan = true;
            return reply_.continuous_pan.has_value();
        case Command::wp: case Command::wt:
            reply_.step_mode = parse_step_mode(text);
            return reply_.step_mode.has_value();
        case Command::o:
            reply_.unit_status = parse_unit_status(text);
            return reply_.unit_status.has_value();
        default:
            return true;  // V and commands without a typed value: the text is the value
    }
}

void Decoder::learn_modes() {
    if (!reply_.solicited) return;
    const Command cmd = reply_.request.command;
    if (reply_.kind == ReplyKind::ok) {
        if (cmd == Command::ee) echo_mode_ = EchoMode::on;
        else if (cmd == Command::ed) echo_mode_ = EchoMode::off;
        else if (cmd == Command::ft) feedback_mode_ = Feedback::terse;
        else if (cmd == Command::fv) feedback_mode_ = Feedback::verbose;
    } else if (reply_.kind == ReplyKind::value) {
        if (reply_.echo_on) echo_mode_ = *reply_.echo_on ? EchoMode::on : EchoMode::off;
        if (reply_.feedback) feedback_mode_ = reply_.feedback;
    }
}

}  // namespace r2d::ptu
