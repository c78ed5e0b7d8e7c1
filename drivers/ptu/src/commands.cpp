#include "r2d/ptu/commands.hpp"

#include "ascii.hpp"

#include <charconv>
#include <limits>

namespace r2d::ptu {

namespace {

enum class Arg : std::uint8_t {
    none,         ///< action or query only
    any,          ///< signed: positions, offsets, deltas, velocities
    non_negative, ///< speeds and speed bounds
    positive,     ///< accelerations
};

struct CommandInfo {
    Command command;
    std::string_view symbol;
    std::optional<Axis> axis;
    Arg arg;
    bool query;  ///< the parameterless form is a query
};

constexpr auto P = Axis::pan;
constexpr auto T = Axis::tilt;
constexpr std::optional<Axis> N = std::nullopt;

// Table order is Command order (checked by info_of).
constexpr CommandInfo kCommands[] = {
    {Command::pp, "PP", P, Arg::any, true},           {Command::tp, "TP", T, Arg::any, true},
    {Command::po, "PO", P, Arg::any, true},           {Command::to, "TO", T, Arg::any, true},
    {Command::ps, "PS", P, Arg::any, true},           {Command::ts, "TS", T, Arg::any, true},
    {Command::pd, "PD", P, Arg::any, true},           {Command::td, "TD", T, Arg::any, true},
    {Command::pa, "PA", P, Arg::positive, true},      {Command::ta, "TA", T, Arg::positive, true},
    {Command::pb, "PB", P, Arg::non_negative, true},  {Command::tb, "TB", T, Arg::non_negative, true},
    {Command::pu, "PU", P, Arg::non_negative, true},  {Command::tu, "TU", T, Arg::non_negative, true},
    {Command::pl, "PL", P, Arg::non_negative, true},  {Command::tl, "TL", T, Arg::non_negative, true},
    {Command::pn, "PN", P, Arg::none, true},          {Command::px, "PX", P, Arg::none, true},
    {Command::tn, "TN", T, Arg::none, true},          {Command::tx, "TX", T, Arg::none, true},
    {Command::pnu, "PNU", P, Arg::any, true},         {Command::pxu, "PXU", P, Arg::any, true},
    {Command::tnu, "TNU", T, Arg::any, true},         {Command::txu, "TXU", T, Arg::any, true},
    {Command::pr, "PR", P, Arg::none, true},          {Command::tr, "TR", T, Arg::none, true},
    {Command::a, "A", N, Arg::none, false},
    {Command::h, "H", N, Arg::none, false},           {Command::hp, "HP", P, Arg::none, false},
    {Command::ht, "HT", T, Arg::none, false},
    {Command::i, "I", N, Arg::none, false},           {Command::s, "S", N, Arg::none, false},
    {Command::r, "R", N, Arg::none, false},           {Command::rp, "RP", P, Arg::none, false},
    {Command::rt, "RT", T, Arg::none, false},         {Command::rs, "RS", N, Arg::none, false},
    {Command::l, "L", N, Arg::none, true},            {Command::le, "LE", N, Arg::none, false},
    {Command::ld, "LD", N, Arg::none, false},         {Command::lu, "LU", N, Arg::none, false},
    {Command::c, "C", N, Arg::none, true},            {Command::ci, "CI", N, Arg::none, false},
    {Command::cv, "CV", N, Arg::none, false},
    {Command::pc, "PC", P, Arg::none, true},          {Command::pce, "PCE", P, Arg::none, false},
    {Command::pcd, "PCD", P, Arg::none, false},
    {Command::e, "E", N, Arg::none, true},            {Command::ee, "EE", N, Arg::none, false},
    {Command::ed, "ED", N, Arg::none, false},
    {Command::f, "F", N, Arg::none, true},            {Command::ft, "FT", N, Arg::none, false},
    {Command::fv, "FV", N, Arg::none, false},
    {Command::v, "V", N, Arg::none, true},            {Command::o, "O", N, Arg::none, true},
    {Command::wp, "WP", P, Arg::none, true},          {Command::wt, "WT", T, Arg::none, true},
    {Command::wpf, "WPF", P, Arg::none, false},       {Command::wph, "WPH", P, Arg::none, false},
    {Command::wpq, "WPQ", P, Arg::none, false},       {Command::wpe, "WPE", P, Arg::none, false},
    {Command::wpa, "WPA", P, Arg::none, false},
    {Command::wtf, "WTF", T, Arg::none, false},       {Command::wth, "WTH", T, Arg::none, false},
    {Command::wtq, "WTQ", T, Arg::none, false},       {Command::wte, "WTE", T, Arg::none, false},
    {Command::wta, "WTA", T, Arg::none, false},
};
static_assert(std::size(kCommands) == static_cast<std::size_t>(Command::unknown));

constexpr bool table_in_order() {
    for (std::size_t i = 0; i < std::size(kCommands); ++i)
        if (static_cast<std::size_t>(kCommands[i].command) != i) return false;
    return true;
}
static_assert(table_in_order(), "kCommands must list commands in enum order");

const CommandInfo* info_of(Command c) noexcept {
    const auto i = static_cast<std::size_t>(c);
    return i < std::size(kCommands) ? &kCommands[i] : nullptr;
}


bool valid_axis(Axis a) noexcept { return a == Axis::pan || a == Axis::tilt; }

char delimiter_char(Delimiter d) noexcept {
    switch (d) {
        case Delimiter::space: return ' ';
        case Delimiter::cr: return '\r';
        case Delimiter::lf: return '\n';
    }
    return '\0';
}

bool valid_delimiter(Delimiter d) noexcept { return d == Delimiter::space || d == Delimiter::cr || d == Delimiter::lf; }

Encoded finish(std::string out, Delimiter d) {
    if (!valid_delimiter(d)) return EncodeError::bad_enum;
    out.push_back(delimiter_char(d));
    return out;
}

// Signed decimal with optional sign; nullopt when not entirely numeric or beyond 32 bits.
std::optional<std::int64_t> parse_signed(std::string_view s) noexcept {
    if (s.empty()) return std::nullopt;
    bool negative = false;
    if (s.front() == '+' || s.front() == '-') {
        negative = s.front() == '-';
        s.remove_prefix(1);
    }
    if (s.empty() || s.size() > 10) return std::nullopt;
    std::int64_t v = 0;
    for (const char c : s) {
        if (c < '0' || c > '9') return std::nullopt;
        v = v * 10 + (c - '0');
    }
    if (negative) v = -v;
    if (v < std::numeric_limits<std::int32_t>::min() || v > std::numeric_limits<std::int32_t>::max())
        return std::nullopt;
    return v;
}

}  // namespace

std::string_view symbol(Command c) noexcept {
    const CommandInfo* info = info_of(c);
    return info ? info->symbol : std::string_view{};
}

bool is_reset(Command c) noexcept {
    return c == Command::r || c == Command::rp || c == Command::rt || c == Command::rs;
}

bool resets_tilt(Command c) noexcept { return is_reset(c) && c != Command::rp; }

std::optional<Axis> axis_of(Command c) noexcept {
    const CommandInfo* info = info_of(c);
    return info ? info->axis : std::nullopt;
}

bool takes_argument(Command c) noexcept {
    const CommandInfo* info = info_of(c);
    return info && info->arg != Arg::none;
}

bool is_query_form(Command c) noexcept {
    const CommandInfo* info = info_of(c);
    return info && info->query;
}

std::string_view to_string(EncodeError e) noexcept {
    switch (e) {
        case EncodeError::negative_speed: return "speed must not be negative";
        case EncodeError::non_positive_acceleration: return "acceleration must be at least 1 position/s^2";
        case EncodeError::argument_not_accepted: return "command takes no argument";
        case EncodeError::bad_enum: return "enumeration value out of range";
        case EncodeError::bad_mnemonic: return "mnemonic must be 1 to 8 letters";
        case EncodeError::unknown_command: return "unknown command";
    }
    return "?";
}

Encoded encode(Command c, Delimiter d) {
    const CommandInfo* info = info_of(c);
    if (!info) return EncodeError::unknown_command;
    return finish(std::string(info->symbol), d);
}

Encoded encode(Command c, std::int32_t argument, Delimiter d) {
    const CommandInfo* info = info_of(c);
    if (!info) return EncodeError::unknown_command;
    switch (info->arg) {
        case Arg::none: return EncodeError::argument_not_accepted;
        case Arg::non_negative:
            if (argument < 0) return EncodeError::negative_speed;
            break;
        case Arg::positive:
            if (argument < 1) return EncodeError::non_positive_acceleration;
            break;
        case Arg::any: break;
    }
    std::string out(info->symbol);
    out += std::to_string(argument);
    return finish(std::move(out), d);
}

Command command_for(Command pan_form, Axis axis) noexcept {
    if (axis != Axis::tilt) return pan_form;
    switch (pan_form) {
        case Command::pp: return Command::tp;
        case Command::po: return Command::to;
        case Command::ps: return Command::ts;
        case Command::pd: return Command::td;
        case Command::pa: return Command::ta;
        case Command::pb: return Command::tb;
        case Command::pu: return Command::tu;
        case Command::pl: return Command::tl;
        case Command::pn: return Command::tn;
        case Command::px: return Command::tx;
        case Command::pnu: return Command::tnu;
        case Command::pxu: return Command::txu;
        case Command::pr: return Command::tr;
        case Command::hp: return Command::ht;
        case Command::rp: return Command::rt;
        case Command::wp: return Command::wt;
        case Command::wpf: return Command::wtf;
        case Command::wph: return Command::wth;
        case Command::wpq: return Command::wtq;
        case Command::wpe: return Command::wte;
        case Command::wpa: return Command::wta;
        default: return pan_form;
    }
}

namespace {

Encoded axis_query(Command pan_form, Axis axis, Delimiter d) {
    if (!valid_axis(axis)) return EncodeError::bad_enum;
    return encode(command_for(pan_form, axis), d);
}
Encoded axis_set(Command pan_form, Axis axis, std::int32_t value, Delimiter d) {
    if (!valid_axis(axis)) return EncodeError::bad_enum;
    return encode(command_for(pan_form, axis), value, d);
}

}  // namespace

Encoded encode_position(Axis axis, std::int32_t position_counts, Delimiter d) {
    return axis_set(Command::pp, axis, position_counts, d);
}
Encoded query_position(Axis axis, Delimiter d) { return axis_query(Command::pp, axis, d); }
Encoded encode_offset(Axis axis, std::int32_t offset_counts, Delimiter d) {
    return axis_set(Command::po, axis, offset_counts, d);
}
Encoded query_target_position(Axis axis, Delimiter d) { return axis_query(Command::po, axis, d); }
Encoded encode_speed(Axis axis, std::int32_t speed_pos_per_s, Delimiter d) {
    if (speed_pos_per_s < 0) return EncodeError::negative_speed;
    return axis_set(Command::ps, axis, speed_pos_per_s, d);
}
Encoded encode_velocity(Axis axis, std::int32_t velocity_pos_per_s, Delimiter d) {
    return axis_set(Command::ps, axis, velocity_pos_per_s, d);
}
Encoded query_speed(Axis axis, Delimiter d) { return axis_query(Command::ps, axis, d); }
Encoded encode_speed_delta(Axis axis, std::int32_t delta_pos_per_s, Delimiter d) {
    return axis_set(Command::pd, axis, delta_pos_per_s, d);
}
Encoded query_current_speed(Axis axis, Delimiter d) { return axis_query(Command::pd, axis, d); }
Encoded encode_acceleration(Axis axis, std::int32_t acceleration_pos_per_s2, Delimiter d) {
    return axis_set(Command::pa, axis, acceleration_pos_per_s2, d);
}
Encoded query_acceleration(Axis axis, Delimiter d) { return axis_query(Command::pa, axis, d); }
Encoded encode_base_speed(Axis axis, std::int32_t speed_pos_per_s, Delimiter d) {
    return axis_set(Command::pb, axis, speed_pos_per_s, d);
}
Encoded query_base_speed(Axis axis, Delimiter d) { return axis_query(Command::pb, axis, d); }
Encoded encode_upper_speed(Axis axis, std::int32_t speed_pos_per_s, Delimiter d) {
    return axis_set(Command::pu, axis, speed_pos_per_s, d);
}
Encoded query_upper_speed(Axis axis, Delimiter d) { return axis_query(Command::pu, axis, d); }
Encoded encode_lower_speed(Axis axis, std::int32_t speed_pos_per_s, Delimiter d) {
    return axis_set(Command::pl, axis, speed_pos_per_s, d);
}
Encoded query_lower_speed(Axis axis, Delimiter d) { return axis_query(Command::pl, axis, d); }
Encoded query_min_position(Axis axis, Delimiter d) { return axis_query(Command::pn, axis, d); }
Encoded query_max_position(Axis axis, Delimiter d) { return axis_query(Command::px, axis, d); }
Encoded encode_user_min_position(Axis axis, std::int32_t position_counts, Delimiter d) {
    return axis_set(Command::pnu, axis, position_counts, d);
}
Encoded encode_user_max_position(Axis axis, std::int32_t position_counts, Delimiter d) {
    return axis_set(Command::pxu, axis, position_counts, d);
}
Encoded query_user_min_position(Axis axis, Delimiter d) { return axis_query(Command::pnu, axis, d); }
Encoded query_user_max_position(Axis axis, Delimiter d) { return axis_query(Command::pxu, axis, d); }
Encoded query_resolution(Axis axis, Delimiter d) { return axis_query(Command::pr, axis, d); }
Encoded encode_await(Delimiter d) { return encode(Command::a, d); }
Encoded encode_halt(std::optional<Axis> axis, Delimiter d) {
    if (!axis) return encode(Command::h, d);
    return axis_query(Command::hp, *axis, d);
}
Encoded encode_immediate_mode(Delimiter d) { return encode(Command::i, d); }
Encoded encode_slaved_mode(Delimiter d) { return encode(Command::s, d); }
Encoded encode_reset(ResetTarget target, Delimiter d) {
    switch (target) {
        case ResetTarget::both: return encode(Command::r, d);
        case ResetTarget::pan: return encode(Command::rp, d);
        case ResetTarget::tilt: return encode(Command::rt, d);
        case ResetTarget::both_at_once: return encode(Command::rs, d);
    }
    return EncodeError::bad_enum;
}
Encoded encode_limit_mode(LimitMode mode, Delimiter d) {
    switch (mode) {
        case LimitMode::factory: return encode(Command::le, d);
        case LimitMode::disabled: return encode(Command::ld, d);
        case LimitMode::user: return encode(Command::lu, d);
    }
    return EncodeError::bad_enum;
}
Encoded query_limit_mode(Delimiter d) { return encode(Command::l, d); }
Encoded encode_control_mode(ControlMode mode, Delimiter d) {
    switch (mode) {
        case ControlMode::independent: return encode(Command::ci, d);
        case ControlMode::velocity: return encode(Command::cv, d);
    }
    return EncodeError::bad_enum;
}
Encoded query_control_mode(Delimiter d) { return encode(Command::c, d); }
Encoded encode_continuous_pan(bool enabled, Delimiter d) { return encode(enabled ? Command::pce : Command::pcd, d); }
Encoded query_continuous_pan(Delimiter d) { return encode(Command::pc, d); }
Encoded encode_echo(bool on, Delimiter d) { return encode(on ? Command::ee : Command::ed, d); }
Encoded query_echo(Delimiter d) { return encode(Command::e, d); }
Encoded encode_feedback(Feedback mode, Delimiter d) {
    switch (mode) {
        case Feedback::terse: return encode(Command::ft, d);
        case Feedback::verbose: return encode(Command::fv, d);
    }
    return EncodeError::bad_enum;
}
Encoded query_feedback(Delimiter d) { return encode(Command::f, d); }
Encoded query_version(Delimiter d) { return encode(Command::v, d); }
Encoded query_unit_status(Delimiter d) { return encode(Command::o, d); }
Encoded encode_step_mode(Axis axis, StepMode mode, Delimiter d) {
    Command pan_form = Command::unknown;
    switch (mode) {
        case StepMode::full: pan_form = Command::wpf; break;
        case StepMode::half: pan_form = Command::wph; break;
        case StepMode::quarter: pan_form = Command::wpq; break;
        case StepMode::eighth: pan_form = Command::wpe; break;
        case StepMode::automatic: pan_form = Command::wpa; break;
    }
    if (pan_form == Command::unknown) return EncodeError::bad_enum;
    return axis_query(pan_form, axis, d);
}
Encoded query_step_mode(Axis axis, Delimiter d) { return axis_query(Command::wp, axis, d); }

Encoded encode_raw(std::string_view mnemonic, std::optional<std::int32_t> argument, Delimiter d) {
    if (mnemonic.empty() || mnemonic.size() > 8) return EncodeError::bad_mnemonic;
    std::string out;
    for (const char c : mnemonic) {
        if (!ascii::is_alpha(c)) return EncodeError::bad_mnemonic;
        out.push_back(ascii::upper(c));
    }
    if (argument) out += std::to_string(*argument);
    return finish(std::move(out), d);
}

Request parse_request(std::string_view token) {
    Request r;
    r.text.assign(token);
    std::string up;
    up.reserve(token.size());
    for (const char c : token) up.push_back(ascii::upper(c));

    // Longest mnemonic whose remainder is acceptable: "PCE" over "PC"+"E", "PNU5" as PNU 5.
    const CommandInfo* best = nullptr;
    std::optional<std::int64_t> best_arg;
    for (const auto& info : kCommands) {
        if (up.size() < info.symbol.size() || up.compare(0, info.symbol.size(), info.symbol) != 0) continue;
        if (best && best->symbol.size() >= info.symbol.size()) continue;
        const std::string_view rest = std::string_view(up).substr(info.symbol.size());
        if (rest.empty()) {
            best = &info;
            best_arg.reset();
        } else if (info.arg != Arg::none) {
            if (auto v = parse_signed(rest)) {
                best = &info;
                best_arg = v;
            }
        }
    }
    if (best) {
        r.command = best->command;
        r.argument = best_arg;
    }
    return r;
}

}  // namespace r2d::ptu
