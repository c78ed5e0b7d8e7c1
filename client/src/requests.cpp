#include "r2d/client/requests.hpp"

#include "r2d/common/json_text.hpp"

#include <cmath>
#include <initializer_list>
#include <limits>
#include <string>

namespace r2d::client {

std::string_view to_string(Mode m) noexcept {
    switch (m) {
    case Mode::idle: return "idle";
    case Mode::capture: return "capture";
    case Mode::calibrate: return "calibrate";
    }
    return "idle";
}

std::string_view to_string(CalibrateAction a) noexcept {
    switch (a) {
    case CalibrateAction::start: return "start";
    case CalibrateAction::cancel: return "cancel";
    case CalibrateAction::query: return "query";
    }
    return "query";
}

std::string_view to_string(PtuAction a) noexcept { return a == PtuAction::go_to ? "goto" : "halt"; }

std::string_view request_class(const Request& r) noexcept {
    struct Visitor {
        std::string_view operator()(const VersionRequest&) const { return "VERSION"; }
        std::string_view operator()(const DevicesRequest&) const { return "DEVICES"; }
        std::string_view operator()(const StatusRequest&) const { return "STATUS"; }
        std::string_view operator()(const ConfigRequest&) const { return "CONFIG"; }
        std::string_view operator()(const WatchRequest&) const { return "WATCH"; }
        std::string_view operator()(const ModeRequest&) const { return "MODE"; }
        std::string_view operator()(const CalibrateRequest&) const { return "CALIBRATE"; }
        std::string_view operator()(const PtuRequest&) const { return "PTU"; }
    };
    return std::visit(Visitor{}, r);
}

namespace {

constexpr std::size_t kMaxIdChars = 64;
constexpr double kMaxSpeedDegS = 100.0;
constexpr int kMaxCalibrationSweeps = 100;

tl::unexpected<RequestError> refused(RequestError e) { return tl::unexpected(std::move(e)); }

/// Thrown inside the parser only; parse_request turns it into a RequestError.
struct Refusal {
    std::string field;
    std::string reason;
};

class Fields {
public:
    Fields(const nlohmann::json& obj, std::initializer_list<std::string_view> allowed) : obj_(obj) {
        for (const auto& [key, value] : obj.items()) {
            if (key == "class" || key == "id") continue;
            bool known = false;
            for (std::string_view a : allowed) known = known || a == key;
            if (!known) {
                std::string list;
                for (std::string_view a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
                throw Refusal{key, list.empty() ? "unknown field (this class takes none)" : "unknown field (known: " + list + ")"};
            }
        }
    }

    [[nodiscard]] std::optional<bool> boolean(const char* key) const {
        const auto it = obj_.find(key);
        if (it == obj_.end()) return std::nullopt;
        if (!it->is_boolean()) throw Refusal{key, "must be true or false"};
        return it->get<bool>();
    }

    [[nodiscard]] std::optional<double> number(const char* key, double lo, double hi, bool lo_open) const {
        const auto it = obj_.find(key);
        if (it == obj_.end()) return std::nullopt;
        const std::string range = std::string(lo_open ? "(" : "[") + fmt(lo) + ", " + fmt(hi) + "]";
        if (!it->is_number()) throw Refusal{key, "must be a number in " + range};
        const double v = it->get<double>();
        if (!std::isfinite(v) || v > hi || v < lo || (lo_open && v == lo)) throw Refusal{key, "must be a number in " + range};
        return v;
    }

    [[nodiscard]] std::optional<int> integer(const char* key, int lo, int hi) const {
        const auto it = obj_.find(key);
        if (it == obj_.end()) return std::nullopt;
        const std::string reason = "must be an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
        if (!it->is_number_integer()) throw Refusal{key, reason};
        // nlohmann keeps non-negative integers as unsigned: compare in the matching type.
        const bool in_range = it->is_number_unsigned()
                                  ? (lo <= 0 || it->get<std::uint64_t>() >= static_cast<std::uint64_t>(lo)) &&
                                        it->get<std::uint64_t>() <= static_cast<std::uint64_t>(hi)
                                  : it->get<std::int64_t>() >= lo && it->get<std::int64_t>() <= hi;
        if (!in_range)
            throw Refusal{key, reason};
        return static_cast<int>(it->get<std::int64_t>());
    }

    /// One of `choices`; returns its index.
    [[nodiscard]] std::optional<std::size_t> choice(const char* key, std::initializer_list<std::string_view> choices) const {
        const auto it = obj_.find(key);
        if (it == obj_.end()) return std::nullopt;
        std::string list;
        for (std::string_view c : choices) list += (list.empty() ? "\"" : ", \"") + std::string(c) + "\"";
        if (!it->is_string()) throw Refusal{key, "must be one of " + list};
        const auto& s = it->get_ref<const std::string&>();
        std::size_t i = 0;
        for (std::string_view c : choices) {
            if (c == s) return i;
            ++i;
        }
        throw Refusal{key, "must be one of " + list};
    }

    [[nodiscard]] const nlohmann::json* raw(const char* key) const {
        const auto it = obj_.find(key);
        return it == obj_.end() ? nullptr : &*it;
    }

private:
    static std::string fmt(double v) {
        std::string s = std::to_string(v);
        while (!s.empty() && s.back() == '0') s.pop_back();
        if (!s.empty() && s.back() == '.') s.pop_back();
        return s;
    }
    const nlohmann::json& obj_;
};

WatchRequest parse_watch(const nlohmann::json& obj) {
    const Fields f(obj, {"enable", "scans", "sweeps", "status", "events", "fields"});
    WatchRequest w;
    w.enable = f.boolean("enable").value_or(true);
    w.scans = f.boolean("scans").value_or(false);
    w.sweeps = f.boolean("sweeps").value_or(false);
    w.status = f.boolean("status").value_or(false);
    w.events = f.boolean("events").value_or(false);
    if (const nlohmann::json* fields = f.raw("fields")) {
        std::string known;
        for (const FieldInfo& info : field_table()) known += (known.empty() ? "" : ", ") + std::string(info.name);
        if (!fields->is_array() || fields->empty())
            throw Refusal{"fields", "must be a non-empty array of field names (" + known + ")"};
        FieldSet set;
        for (const nlohmann::json& name : *fields) {
            if (!name.is_string()) throw Refusal{"fields", "must be a non-empty array of field names (" + known + ")"};
            const auto field = field_from_name(name.get_ref<const std::string&>());
            if (!field) throw Refusal{"fields", "unknown field '" + name.get<std::string>() + "' (known: " + known + ")"};
            if (set.contains(*field)) throw Refusal{"fields", "field '" + name.get<std::string>() + "' named twice"};
            set.insert(*field);
        }
        w.fields = set;
    }
    if (!w.enable) w.scans = w.sweeps = w.status = w.events = false;
    return w;
}

ModeRequest parse_mode(const nlohmann::json& obj) {
    const Fields f(obj, {"mode", "speed_deg_s"});
    ModeRequest m;
    if (const auto i = f.choice("mode", {"idle", "capture", "calibrate"})) m.mode = static_cast<Mode>(*i);
    m.speed_deg_s = f.number("speed_deg_s", 0.0, kMaxSpeedDegS, true);
    if (!m.mode && !m.speed_deg_s) throw Refusal{"mode", "missing: give \"mode\", \"speed_deg_s\" or both"};
    return m;
}

CalibrateRequest parse_calibrate(const nlohmann::json& obj) {
    const Fields f(obj, {"action", "sweeps"});
    CalibrateRequest c;
    const auto action = f.choice("action", {"start", "cancel", "query"});
    if (!action) throw Refusal{"action", "missing: one of \"start\", \"cancel\", \"query\""};
    c.action = static_cast<CalibrateAction>(*action);
    c.sweeps = f.integer("sweeps", 1, kMaxCalibrationSweeps);
    if (c.sweeps && c.action != CalibrateAction::start) throw Refusal{"sweeps", "only with \"action\": \"start\""};
    return c;
}

PtuRequest parse_ptu(const nlohmann::json& obj) {
    const Fields f(obj, {"action", "pan_deg", "tilt_deg", "speed_deg_s"});
    PtuRequest p;
    const auto action = f.choice("action", {"goto", "halt"});
    if (!action) throw Refusal{"action", "missing: one of \"goto\", \"halt\""};
    p.action = *action == 0 ? PtuAction::go_to : PtuAction::halt;
    p.pan_deg = f.number("pan_deg", -180.0, 180.0, false);
    p.tilt_deg = f.number("tilt_deg", -90.0, 90.0, false);
    p.speed_deg_s = f.number("speed_deg_s", 0.0, kMaxSpeedDegS, true);
    if (p.action == PtuAction::halt) {
        for (const char* key : {"pan_deg", "tilt_deg", "speed_deg_s"})
            if (f.raw(key)) throw Refusal{key, "not taken by \"halt\""};
    } else if (!p.pan_deg && !p.tilt_deg) {
        throw Refusal{"pan_deg", "missing: \"goto\" needs \"pan_deg\", \"tilt_deg\" or both"};
    }
    return p;
}

/// Characters (code points) of valid UTF-8, as the parser leaves every string.
std::size_t utf8_chars(const std::string& s) {
    std::size_t n = 0;
    for (const char c : s) n += (static_cast<unsigned char>(c) & 0xC0U) != 0x80U ? 1 : 0;
    return n;
}

}  // namespace

Expected<ParsedRequest, RequestError> parse_request(std::string_view line) noexcept {
    try {
        // nlohmann's lexer takes a NUL byte for the end of its input, so a line with a valid
        // request, a NUL and anything after it would pass as that request: not JSON, refused.
        if (const auto nul = line.find('\0'); nul != std::string_view::npos)
            return refused(RequestError{"", "", "malformed JSON: a NUL byte at byte " + std::to_string(nul + 1), std::nullopt});
        // A request is two levels deep at most; deep nesting would only cost recursion later.
        constexpr std::size_t kMaxRequestDepth = 16;
        auto parsed = text::parse_json_bounded(line, kMaxRequestDepth);
        if (!parsed) return refused(RequestError{"", "", "malformed JSON: " + parsed.error().message, std::nullopt});
        nlohmann::json obj = std::move(*parsed);
        if (!obj.is_object()) return refused(RequestError{"", "", "a request must be a JSON object with a \"class\"", std::nullopt});

        std::optional<nlohmann::json> id;
        if (const auto it = obj.find("id"); it != obj.end()) {
            const bool ok = it->is_number_integer() || (it->is_string() && utf8_chars(it->get_ref<const std::string&>()) <= kMaxIdChars);
            if (!ok) return refused(RequestError{"", "id", "must be an integer or a string of at most 64 characters", std::nullopt});
            id = *it;
        }
        const auto cls_it = obj.find("class");
        if (cls_it == obj.end()) return refused(RequestError{"", "class", "missing", id});
        if (!cls_it->is_string()) return refused(RequestError{"", "class", "must be a string", id});
        const std::string cls = cls_it->get<std::string>();

        try {
            Request request;
            if (cls == "VERSION") {
                const Fields f(obj, {});
                request = VersionRequest{};
            } else if (cls == "DEVICES") {
                const Fields f(obj, {});
                request = DevicesRequest{};
            } else if (cls == "STATUS") {
                const Fields f(obj, {});
                request = StatusRequest{};
            } else if (cls == "CONFIG") {
                const Fields f(obj, {});
                request = ConfigRequest{};
            } else if (cls == "WATCH") {
                request = parse_watch(obj);
            } else if (cls == "MODE") {
                request = parse_mode(obj);
            } else if (cls == "CALIBRATE") {
                request = parse_calibrate(obj);
            } else if (cls == "PTU") {
                request = parse_ptu(obj);
            } else {
                return refused(RequestError{"", "class",
                                            "unknown class (known: VERSION, DEVICES, STATUS, CONFIG, WATCH, MODE, CALIBRATE, PTU)", id});
            }
            return ParsedRequest{std::move(request), std::move(id)};
        } catch (const Refusal& r) {
            return refused(RequestError{cls, r.field, r.reason, id});
        }
    } catch (const std::exception& e) {
        return refused(RequestError{"", "", std::string("cannot parse the request: ") + e.what(), std::nullopt});
    }
}

nlohmann::json to_json(const Request& r, const std::optional<nlohmann::json>& id) {
    nlohmann::json j = {{"class", request_class(r)}};
    if (id) j["id"] = *id;
    if (const auto* w = std::get_if<WatchRequest>(&r)) {
        j["enable"] = w->enable;
        j["scans"] = w->scans;
        j["sweeps"] = w->sweeps;
        j["status"] = w->status;
        j["events"] = w->events;
        j["fields"] = w->fields.names();
    } else if (const auto* m = std::get_if<ModeRequest>(&r)) {
        if (m->mode) j["mode"] = to_string(*m->mode);
        if (m->speed_deg_s) j["speed_deg_s"] = *m->speed_deg_s;
    } else if (const auto* c = std::get_if<CalibrateRequest>(&r)) {
        j["action"] = to_string(c->action);
        if (c->sweeps) j["sweeps"] = *c->sweeps;
    } else if (const auto* p = std::get_if<PtuRequest>(&r)) {
        j["action"] = to_string(p->action);
        if (p->pan_deg) j["pan_deg"] = *p->pan_deg;
        if (p->tilt_deg) j["tilt_deg"] = *p->tilt_deg;
        if (p->speed_deg_s) j["speed_deg_s"] = *p->speed_deg_s;
    }
    return j;
}

nlohmann::json error_json(const RequestError& e) {
    nlohmann::json j = {{"class", "ERROR"}, {"reason", e.reason}};
    std::string message;
    if (!e.request_class.empty()) {
        j["request"] = e.request_class;
        message = e.request_class + ": ";
    }
    if (!e.field.empty()) {
        j["field"] = e.field;
        message += "\"" + e.field + "\" ";
    }
    j["message"] = message + e.reason;
    if (e.id) j["id"] = *e.id;
    return j;
}

}  // namespace r2d::client
