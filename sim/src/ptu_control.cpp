#include "r2d/sim/ptu_control.hpp"

#include "control_words.hpp"

#include <nlohmann/json.hpp>

#include <cmath>
#include <string>

namespace r2d::sim {

namespace {

using detail::parse_int;

// std::stod, not control.cpp's from_chars: it also takes "+0.5" and hex, as PTU requests always have.
bool parse_number(std::string_view s, double& v) {
    try {
        std::size_t used = 0;
        const std::string text(s);
        v = std::stod(text, &used);
        return used == text.size() && std::isfinite(v);
    } catch (...) {
        return false;
    }
}

}  // namespace

bool is_ptu_request(std::string_view line) noexcept {
    const auto w = detail::split_words(line);
    return !w.empty() && w.front() == "ptu";
}

std::string ptu_stats_json(const PtuCounters& c, std::uint64_t clients) {
    nlohmann::ordered_json j;
    j["commands"] = c.commands;
    j["replies_lost"] = c.replies_lost;
    j["replies_late"] = c.replies_late;
    j["garbage_bytes"] = c.garbage_bytes;
    j["stalls"] = c.stalls;
    j["unplugs"] = c.unplugs;
    j["limit_events"] = c.limit_events;
    j["clients"] = clients;
    j["commands_ignored"] = c.commands_ignored;
    j["input_discarded"] = c.input_discarded;
    return j.dump();
}

std::string handle_ptu_control_request(std::string_view line, PtuDevice& device, std::int64_t now_ns,
                                       std::uint64_t clients) {
    try {
        if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
        const auto w = detail::split_words(line);
        if (w.empty() || w[0] != "ptu") return "error: not a ptu request";
        if (w.size() < 2)
            return "error: expected 'ptu lost_reply|late_reply|garbage|stall|unplug|limit_event|clear|stats ...'";
        const std::string_view verb = w[1];
        const auto needs = [&](std::size_t n) { return w.size() == 2 + n; };
        if (verb == "stats" && needs(0)) return "ok " + ptu_stats_json(device.counters(), clients);
        if (verb == "clear" && needs(0)) {
            device.clear_faults(now_ns);
            return "ok";
        }
        if (verb == "lost_reply" && needs(1)) {
            double rate = 0.0;
            if (!parse_number(w[2], rate) || rate < 0.0 || rate > 1.0)
                return "error: ptu lost_reply: expected a rate 0..1, got '" + std::string(w[2]) + "'";
            device.set_lost_reply_rate(rate);
            return "ok";
        }
        if (verb == "late_reply" && needs(2)) {
            std::int64_t n = 0, ms = 0;
            if (!parse_int(w[2], 1, 1000, n))
                return "error: ptu late_reply: expected a reply count 1..1000, got '" + std::string(w[2]) + "'";
            if (!parse_int(w[3], 1, 60'000, ms))
                return "error: ptu late_reply: expected milliseconds 1..60000, got '" + std::string(w[3]) + "'";
            device.delay_replies(static_cast<std::uint32_t>(n), ms);
            return "ok";
        }
        if (verb == "garbage" && needs(1)) {
            std::int64_t n = 0;
            if (!parse_int(w[2], 1, 65536, n))
                return "error: ptu garbage: expected a byte count 1..65536, got '" + std::string(w[2]) + "'";
            device.inject_garbage(static_cast<std::size_t>(n), now_ns);
            return "ok";
        }
        if ((verb == "stall" || verb == "unplug") && needs(1)) {
            std::int64_t ms = 0;
            if (!parse_int(w[2], 1, 3'600'000, ms))
                return "error: ptu " + std::string(verb) + ": expected milliseconds 1..3600000, got '" +
                       std::string(w[2]) + "'";
            if (verb == "stall") device.stall(ms, now_ns);
            else device.unplug(ms, now_ns);
            return "ok";
        }
        if (verb == "limit_event" && needs(1)) {
            if (w[2] == "P" || w[2] == "p") device.limit_event(ptu::Axis::pan, now_ns);
            else if (w[2] == "T" || w[2] == "t") device.limit_event(ptu::Axis::tilt, now_ns);
            else return "error: ptu limit_event: expected P or T, got '" + std::string(w[2]) + "'";
            return "ok";
        }
        return "error: unknown or malformed ptu request '" + std::string(line) + "'";
    } catch (const std::exception& e) {
        return std::string("error: ") + e.what();
    }
}

}  // namespace r2d::sim
