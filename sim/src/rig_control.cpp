#include "r2d/sim/rig_control.hpp"

#include "control_words.hpp"
#include "r2d/common/units.hpp"
#include "rig_json.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <cmath>
#include <string>
#include <system_error>

namespace r2d::sim {

namespace {

struct Key {
    std::string_view name;
    double limit;  ///< |value| <= limit, in the key's unit
    const char* unit;
};
constexpr Key kKeys[] = {
    {"alpha_deg", 45.0, "degrees"}, {"gamma_deg", 45.0, "degrees"},    {"psi_deg", 180.0, "degrees"},
    {"tx_mm", 1000.0, "millimetres"}, {"ty_mm", 1000.0, "millimetres"}, {"tz_mm", 1000.0, "millimetres"},
};

const Key* find_key(std::string_view name) noexcept {
    for (const Key& k : kKeys)
        if (k.name == name) return &k;
    return nullptr;
}

std::string key_list() {
    std::string s;
    for (const Key& k : kKeys) s += (s.empty() ? "" : ", ") + std::string(k.name);
    return s;
}

/// A whole-word finite decimal number.
bool parse_number(std::string_view s, double& out) noexcept {
    double v = 0.0;
    const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (ec != std::errc{} || end != s.data() + s.size() || !std::isfinite(v)) return false;
    out = v;
    return true;
}

void apply(calib::RigInstallation& inst, std::string_view key, double v) {
    if (key == "alpha_deg") inst.alpha_rad = units::deg_to_rad(v);
    else if (key == "gamma_deg") inst.gamma_rad = units::deg_to_rad(v);
    else if (key == "psi_deg") inst.psi_rad = units::deg_to_rad(v);
    else if (key == "tx_mm") inst.t_m.x() = v / 1000.0;
    else if (key == "ty_mm") inst.t_m.y() = v / 1000.0;
    else if (key == "tz_mm") inst.t_m.z() = v / 1000.0;
}

std::string show(const RigPose& rig, std::int64_t now_ns) {
    nlohmann::ordered_json j;
    j["from_ns"] = rig.history().back().from_ns;
    j["sim_ns"] = now_ns;
    j["changes"] = rig.history().size() - 1;
    j["installation"] = detail::installation_json(rig.truth().installation);
    return "ok " + j.dump();
}

}  // namespace

bool is_rig_request(std::string_view line) noexcept {
    const auto w = detail::split_words(line);
    return !w.empty() && w.front() == "rig";
}

std::string handle_rig_control_request(std::string_view line, RigPose* rig, std::int64_t now_ns,
                                       const RigChangeHook& before_change) {
    try {
        if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
        const auto w = detail::split_words(line);
        if (w.empty() || w[0] != "rig") return "error: not a rig request";
        if (!rig) return "error: the LIDAR is not mounted on the PTU: no rig to show or change";
        if (w.size() >= 2 && w[1] == "show") {
            if (w.size() > 2) return "error: rig show takes no arguments";
            return show(*rig, now_ns);
        }
        // "rig set K V [K V ...]" or the shorthand "rig K V".
        const std::size_t first = w.size() >= 2 && w[1] == "set" ? 2 : 1;
        const std::size_t args = w.size() - first;
        if (args == 0 || args % 2 != 0)
            return "error: expected 'rig show' or 'rig set KEY VALUE [KEY VALUE ...]' with KEY one of " + key_list();
        calib::RigInstallation next = rig->truth().installation;
        for (std::size_t i = first; i < w.size(); i += 2) {
            const Key* key = find_key(w[i]);
            if (!key) return "error: rig: unknown key '" + std::string(w[i]) + "' (expected " + key_list() + ")";
            double v = 0.0;
            if (!parse_number(w[i + 1], v))
                return "error: rig " + std::string(key->name) + ": expected a number, got '" + std::string(w[i + 1]) + "'";
            if (std::abs(v) > key->limit) {
                char range[64];
                std::snprintf(range, sizeof range, "%g..%g", -key->limit, key->limit);
                return "error: rig " + std::string(key->name) + ": expected " + key->unit + " " + range + ", got '" +
                       std::string(w[i + 1]) + "'";
            }
            apply(next, key->name, v);
        }
        if (before_change) {
            std::vector<RigChange> history = rig->history();
            append_rig_change(history, next, now_ns, RigPose::kMaxHistory);
            if (const std::string e = before_change(history); !e.empty()) return "error: rig: " + e + "; nothing changed";
        }
        rig->set_installation(next, now_ns);
        return show(*rig, now_ns);
    } catch (const std::exception& e) {
        return std::string("error: ") + e.what();
    }
}

}  // namespace r2d::sim
