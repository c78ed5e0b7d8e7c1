#include "r2d/scip/commands.hpp"

#include <cstdio>

namespace r2d::scip {

namespace {

struct CommandInfo {
    Command command;
    std::string_view symbol;
    std::size_t body_length;
};

// Longest symbols first so that "TM0" wins over a 2-character prefix match.
constexpr CommandInfo kCommands[] = {
    {Command::scip20, "SCIP2.0", 7}, {Command::tm0, "TM0", 3}, {Command::tm1, "TM1", 3},
    {Command::tm2, "TM2", 3},        {Command::vv, "VV", 2},   {Command::pp, "PP", 2},
    {Command::ii, "II", 2},          {Command::bm, "BM", 2},   {Command::qt, "QT", 2},
    {Command::rs, "RS", 2},          {Command::rt, "RT", 2},   {Command::ss, "SS", 8},
    {Command::cr, "CR", 4},          {Command::hs, "HS", 3},   {Command::db, "DB", 4},
    {Command::md, "MD", 15},         {Command::ms, "MS", 15},  {Command::me, "ME", 15},
    {Command::gd, "GD", 12},         {Command::gs, "GS", 12},  {Command::ge, "GE", 12},
};

const CommandInfo* info_of(Command c) noexcept {
    for (const auto& info : kCommands)
        if (info.command == c) return &info;
    return nullptr;
}

constexpr bool is_digit(char c) noexcept { return c >= '0' && c <= '9'; }

// Parses an all-digit field; nullopt when any character is not a digit.
std::optional<std::uint32_t> parse_digits(std::string_view s) noexcept {
    if (s.empty()) return std::nullopt;
    std::uint32_t v = 0;
    for (const char c : s) {
        if (!is_digit(c)) return std::nullopt;
        v = v * 10 + static_cast<std::uint32_t>(c - '0');
    }
    return v;
}

bool is_tag_char(char c) noexcept {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || is_digit(c) || c == ' ' || c == '.' ||
           c == '_' || c == '+' || c == '@';
}

void append_digits(std::string& out, std::uint32_t value, int width) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "%0*u", width, value);
    out += buf;
}

// Appends ";tag" (when not empty) and the LF terminator.
Encoded finish(std::string out, std::string_view tag) {
    if (auto err = validate_tag(tag)) return *err;
    if (!tag.empty()) {
        out.push_back(';');
        out.append(tag);
    }
    out.push_back('\n');
    return out;
}

std::string_view common_meaning(Status s) noexcept {
    const std::string_view t = s.text();
    if (t == "0A") return "unable to create the transmission data or reply internally";
    if (t == "0B") return "buffer shortage, or command repeated while already being processed";
    if (t == "0C") return "command with insufficient parameters (1) / command too short";
    if (t == "0D") return "undefined command (1) / command too long";
    if (t == "0E") return "undefined command (2)";
    if (t == "0F") return "command with insufficient parameters (2) / not supported";
    if (t == "0G") return "tag string longer than 16 characters";
    if (t == "0H") return "tag string contains invalid characters";
    if (t == "0I") return "sensor is in firmware-update mode";
    if (t == "0L") return "sensor in abnormal state";
    if (t == "0M") return "sensor unstable";
    return {};
}

std::string_view scan_meaning(Command c, int n) noexcept {
    const bool continuous = is_continuous(c);
    switch (n) {
        case 1: return "start step is not numeric";
        case 2: return "end step is not numeric";
        case 3: return "cluster count is not numeric";
        case 4: return "end step is out of range";
        case 5: return "end step is smaller than start step";
        case 6: if (continuous) return "scan interval is not numeric"; break;
        case 7: if (continuous) return "number of scans is not numeric"; break;
        case 10: if (!continuous) return "laser is off"; break;
        case 98:
            return continuous ? "resumed after normal laser operation was confirmed"
                              : "hardware trouble (laser, motor)";
        case 99: if (continuous) return "scan data follows"; break;
        default: break;
    }
    if (continuous && n >= 21 && n <= 49) return "processing stopped to verify an error";
    if (n >= 50 && n <= 97) return "hardware trouble (laser, motor)";
    return {};
}

}  // namespace

std::string_view symbol(Command c) noexcept {
    const CommandInfo* info = info_of(c);
    return info ? info->symbol : std::string_view{};
}

std::size_t body_length(Command c) noexcept {
    const CommandInfo* info = info_of(c);
    return info ? info->body_length : 0;
}

std::string_view status_meaning(Command c, Status s) noexcept {
    if (s.accepted()) {
        if (c == Command::unknown) return "accepted";
        return is_scan_command(c) && !is_continuous(c) ? "accepted, scan data follows" : "accepted";
    }
    if (auto m = common_meaning(s); !m.empty()) return m;
    const std::optional<int> n = s.number();
    if (!n) return "unknown status";
    std::string_view m;
    switch (c) {
        case Command::md: case Command::ms: case Command::me:
        case Command::gd: case Command::gs: case Command::ge:
            m = scan_meaning(c, *n);
            break;
        case Command::bm:
            if (*n == 1) m = "unable to control the laser due to malfunction";
            else if (*n == 2) m = "laser is already on";
            break;
        case Command::tm0: case Command::tm1: case Command::tm2:
            if (*n == 1) m = "invalid control code";
            else if (*n == 2) m = "already in time-adjust mode";
            else if (*n == 3) m = "not in time-adjust mode (TM2 before TM0)";
            else if (*n == 4) m = "not in time-adjust mode (TM1 before TM0)";
            break;
        case Command::ss:
            if (*n == 1) m = "bit rate is not numeric";
            else if (*n == 2) m = "invalid bit rate";
            else if (*n == 3) m = "already at that bit rate";
            else if (*n == 4) m = "not compatible with the model";
            break;
        case Command::cr:
            if (*n == 1) m = "invalid speed parameter";
            else if (*n == 2) m = "speed out of range";
            else if (*n == 3) m = "already running at that speed";
            else if (*n == 4) m = "not compatible with the model";
            break;
        case Command::hs:
            if (*n == 1) m = "parameter error";
            else if (*n == 2) m = "already in that mode";
            else if (*n == 3) m = "not compatible with the model";
            break;
        case Command::db:
            if (*n == 1) m = "parameter error";
            else if (*n == 2) m = "already in that mode";
            else if (*n == 3) m = "already back to normal";
            else if (*n == 4) m = "mode does not match the SCIP version";
            else if (*n == 5) m = "physical malfunction";
            break;
        default:
            break;
    }
    if (!m.empty()) return m;
    if (*n == 10) return "denied";
    return "unknown status";
}

std::string_view to_string(EncodeError e) noexcept {
    switch (e) {
        case EncodeError::tag_too_long: return "tag longer than 16 characters";
        case EncodeError::tag_invalid_char: return "tag contains a character outside letters, digits, space and . _ + @";
        case EncodeError::step_out_of_range: return "step out of range (above 9999 or end before start)";
        case EncodeError::cluster_out_of_range: return "cluster count above 99";
        case EncodeError::interval_out_of_range: return "scan interval above 9";
        case EncodeError::count_out_of_range: return "number of scans above 99";
        case EncodeError::bad_parameter: return "parameter outside its field";
    }
    return "?";
}

std::optional<EncodeError> validate_tag(std::string_view tag) noexcept {
    if (tag.size() > 16) return EncodeError::tag_too_long;
    for (const char c : tag)
        if (!is_tag_char(c)) return EncodeError::tag_invalid_char;
    return std::nullopt;
}

Encoded encode_simple(Command c, std::string_view tag) {
    switch (c) {
        case Command::scip20: case Command::vv: case Command::pp: case Command::ii:
        case Command::bm: case Command::qt: case Command::rs: case Command::rt:
        case Command::tm0: case Command::tm1: case Command::tm2:
            return finish(std::string(symbol(c)), tag);
        default:
            return EncodeError::bad_parameter;
    }
}

Encoded encode_scan(const ScanRequest& r) {
    if (!is_scan_command(r.command)) return EncodeError::bad_parameter;
    if (r.start_step > 9999 || r.end_step > 9999 || r.end_step < r.start_step)
        return EncodeError::step_out_of_range;
    if (r.cluster > 99) return EncodeError::cluster_out_of_range;
    const bool continuous = is_continuous(r.command);
    if (continuous && r.interval > 9) return EncodeError::interval_out_of_range;
    if (continuous && r.count > 99) return EncodeError::count_out_of_range;
    std::string out(symbol(r.command));
    out.reserve(40);
    append_digits(out, r.start_step, 4);
    append_digits(out, r.end_step, 4);
    append_digits(out, r.cluster, 2);
    if (continuous) {
        append_digits(out, r.interval, 1);
        append_digits(out, r.count, 2);
    }
    return finish(std::move(out), r.tag);
}

Encoded encode_ss(std::uint32_t bit_rate, std::string_view tag) {
    if (bit_rate > 999999) return EncodeError::bad_parameter;
    std::string out("SS");
    append_digits(out, bit_rate, 6);
    return finish(std::move(out), tag);
}

Encoded encode_cr(std::uint8_t speed_level, std::string_view tag) {
    if (speed_level > 99) return EncodeError::bad_parameter;
    std::string out("CR");
    append_digits(out, speed_level, 2);
    return finish(std::move(out), tag);
}

Encoded encode_hs(std::uint8_t mode, std::string_view tag) {
    if (mode > 9) return EncodeError::bad_parameter;
    std::string out("HS");
    append_digits(out, mode, 1);
    return finish(std::move(out), tag);
}

Encoded encode_db(std::uint8_t code, std::string_view tag) {
    if (code > 99) return EncodeError::bad_parameter;
    std::string out("DB");
    append_digits(out, code, 2);
    return finish(std::move(out), tag);
}

ParsedRequest parse_request(std::string_view line) noexcept {
    ParsedRequest p;
    const std::size_t semi = line.find(';');
    p.body = line.substr(0, semi);
    if (semi != std::string_view::npos) {
        p.has_tag = true;
        p.tag = line.substr(semi + 1);
    }
    for (const auto& info : kCommands) {
        if (p.body.substr(0, info.symbol.size()) == info.symbol) {
            p.command = info.command;
            break;
        }
    }
    if (p.command == Command::unknown || p.body.size() != body_length(p.command)) return p;

    const std::string_view params = p.body.substr(symbol(p.command).size());
    if (is_scan_command(p.command)) {
        const auto start = parse_digits(params.substr(0, 4));
        const auto end = parse_digits(params.substr(4, 4));
        const auto cluster = parse_digits(params.substr(8, 2));
        std::optional<std::uint32_t> interval = 0;
        std::optional<std::uint32_t> count = 0;
        if (is_continuous(p.command)) {
            interval = parse_digits(params.substr(10, 1));
            count = parse_digits(params.substr(11, 2));
        }
        if (start && end && cluster && interval && count) {
            ScanRequest r;
            r.command = p.command;
            r.start_step = static_cast<std::uint16_t>(*start);
            r.end_step = static_cast<std::uint16_t>(*end);
            r.cluster = static_cast<std::uint8_t>(*cluster);
            r.interval = static_cast<std::uint8_t>(*interval);
            r.count = static_cast<std::uint8_t>(*count);
            r.tag.assign(p.tag);
            p.scan = std::move(r);
        }
    } else if (p.command == Command::ss || p.command == Command::cr || p.command == Command::hs ||
               p.command == Command::db) {
        p.number = parse_digits(params);
    }
    return p;
}

}  // namespace r2d::scip
