#include "r2d/sim/control.hpp"

#include "control_words.hpp"

#include <nlohmann/json.hpp>

#include <charconv>
#include <cmath>
#include <optional>
#include <vector>

namespace r2d::sim {

namespace {

using detail::parse_int;
using detail::split_words;

bool parse_probability(std::string_view s, double& out) {
    // from_chars for double is in libstdc++ 11+.
    double v = 0;
    const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (ec != std::errc{} || end != s.data() + s.size() || !std::isfinite(v) || v < 0 || v > 1) return false;
    out = v;
    return true;
}

constexpr std::int64_t kMaxDurationMs = 3'600'000;

std::optional<LineKind> parse_line_kind(std::string_view s) {
    if (s == "data") return LineKind::data;
    if (s == "status") return LineKind::status;
    if (s == "timestamp") return LineKind::timestamp;
    if (s == "info") return LineKind::info;
    return std::nullopt;
}

}  // namespace

std::string stats_json(const Counters& c, const ControlContext& ctx) {
    nlohmann::ordered_json j;
    j["scans_sent"] = c.scans_sent;
    j["scans_corrupted"] = c.scans_corrupted;
    j["scans_damaged_by_drop"] = c.scans_damaged_by_drop;
    j["bytes_dropped"] = c.bytes_dropped;
    j["garbage_bytes"] = c.garbage_bytes;
    j["garbage_bursts"] = c.garbage_bursts;
    j["scans_stalled"] = c.scans_stalled;
    j["unplugs"] = c.unplugs;
    j["hw_fault_blocks"] = c.hw_fault_blocks;
    j["clients"] = ctx.clients;
    j["clients_total"] = ctx.clients_total;
    j["clients_refused"] = ctx.clients_refused;
    j["requests"] = c.requests;
    j["requests_ignored"] = c.requests_ignored;
    j["status_lines_corrupted"] = c.status_lines_corrupted;
    j["timestamp_lines_corrupted"] = c.timestamp_lines_corrupted;
    j["info_lines_corrupted"] = c.info_lines_corrupted;
    j["scans_truncated"] = c.scans_truncated;
    j["bytes_truncated"] = c.bytes_truncated;
    j["scans_missing_empty_line"] = c.scans_missing_empty_line;
    j["intensity_requests_refused"] = c.intensity_requests_refused;
    j["scheduled_faults_applied"] = c.scheduled_faults_applied;
    j["late_wakeups"] = ctx.late_wakeups;
    j["late_max_ms"] = static_cast<double>(ctx.late_max_ns) * 1e-6;
    auto recent = nlohmann::ordered_json::array();
    for (const auto& [at_ns, late_ns] : ctx.late_recent) recent.push_back({at_ns, static_cast<double>(late_ns) * 1e-6});
    j["late_recent"] = std::move(recent);
    return j.dump();
}

namespace {

using Words = std::vector<std::string_view>;

/// The fault rates: corrupt, drop, corrupt_line, truncate, missing_empty_line. nullopt for
/// another request.
std::optional<std::string> rate_request(const Words& w, Utm30lxDevice& dev) {
    const std::string_view cmd = w[0];
    double rate = 0;
    if (cmd == "corrupt" || cmd == "drop" || cmd == "truncate" || cmd == "missing_empty_line") {
        if (w.size() != 2 || !parse_probability(w[1], rate))
            return "error: usage: " + std::string(cmd) + " RATE (a number from 0 to 1)";
        if (cmd == "corrupt") dev.set_corrupt_rate(rate);
        else if (cmd == "drop") dev.set_drop_rate(rate);
        else if (cmd == "truncate") dev.set_truncate_rate(rate);
        else dev.set_missing_empty_line_rate(rate);
        return "ok";
    }
    if (cmd == "corrupt_line") {
        const auto kind = w.size() == 3 ? parse_line_kind(w[1]) : std::nullopt;
        if (!kind || !parse_probability(w[2], rate))
            return "error: usage: corrupt_line data|status|timestamp|info RATE (a number from 0 to 1)";
        dev.set_line_corrupt_rate(*kind, rate);
        return "ok";
    }
    return std::nullopt;
}

/// The faults of a given size or duration: garbage, stall, unplug, freeze, hwfault. nullopt for
/// another request.
std::optional<std::string> timed_request(const Words& w, Utm30lxDevice& dev, std::int64_t now_ns) {
    const std::string_view cmd = w[0];
    std::int64_t a = 0, b = 0;
    if (cmd == "garbage") {
        if (w.size() != 2 || !parse_int(w[1], 1, 65536, a)) return "error: usage: garbage N (1..65536 bytes)";
        dev.inject_garbage(static_cast<std::size_t>(a), now_ns);
        return "ok";
    }
    if (cmd == "stall" || cmd == "unplug" || cmd == "freeze") {
        if (w.size() != 2 || !parse_int(w[1], 0, kMaxDurationMs, a))
            return "error: usage: " + std::string(cmd) + " MS (0..3600000)";
        if (cmd == "stall") dev.stall(a, now_ns);
        else if (cmd == "unplug") {
            if (!dev.plugged()) return "error: already unplugged";
            dev.unplug(a, now_ns);
        } else dev.freeze_timestamp(a, now_ns);
        return "ok";
    }
    if (cmd == "hwfault") {
        if (w.size() != 3 || !parse_int(w[1], 21, 97, a) || !parse_int(w[2], 0, kMaxDurationMs, b))
            return "error: usage: hwfault CODE MS (CODE 21..97, MS 0..3600000)";
        dev.hw_fault(static_cast<int>(a), b, now_ns);
        return "ok";
    }
    return std::nullopt;
}

/// The switches and the state: intensity_quirk, trouble, clear, stats. nullopt for another
/// request.
std::optional<std::string> state_request(const Words& w, Utm30lxDevice& dev, std::int64_t now_ns,
                                         const ControlContext& ctx) {
    const std::string_view cmd = w[0];
    if (cmd == "stats") {
        if (w.size() != 1) return "error: usage: stats";
        return "ok " + stats_json(dev.counters(), ctx);
    }
    if (cmd == "clear") {
        if (w.size() != 1) return "error: usage: clear";
        dev.clear_faults(now_ns);
        return "ok";
    }
    if (cmd == "intensity_quirk" || cmd == "trouble") {
        if (w.size() != 2 || (w[1] != "on" && w[1] != "off")) return "error: usage: " + std::string(cmd) + " on|off";
        if (cmd == "trouble") dev.set_trouble(w[1] == "on");
        else dev.set_intensity_quirk(w[1] == "on");
        return "ok";
    }
    return std::nullopt;
}

}  // namespace

std::string handle_control_request(std::string_view line, Utm30lxDevice& dev, std::int64_t now_ns,
                                   const ControlContext& ctx) {
    try {
        if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
        if (line.size() > kMaxControlLineBytes) return "error: request too long";
        const auto w = split_words(line);
        if (w.empty()) return "error: empty request";
        if (auto reply = state_request(w, dev, now_ns, ctx)) return *reply;
        if (auto reply = rate_request(w, dev)) return *reply;
        if (auto reply = timed_request(w, dev, now_ns)) return *reply;
        std::string shown(w[0].substr(0, 32));
        for (char& ch : shown)
            if (static_cast<unsigned char>(ch) < 0x20 || static_cast<unsigned char>(ch) > 0x7E) ch = '?';
        return "error: unknown request '" + shown +
               "' (corrupt, drop, garbage, stall, unplug, hwfault, freeze, trouble, corrupt_line, truncate, "
               "missing_empty_line, intensity_quirk, clear, stats)";
    } catch (const std::exception& e) {
        return std::string("error: ") + e.what();
    }
}

}  // namespace r2d::sim
