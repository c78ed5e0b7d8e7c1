#include "r2d/client/protocol.hpp"

#include <cmath>
#include <algorithm>
#include <limits>

namespace r2d::client {

std::size_t datatype_size(Datatype d) noexcept {
    switch (d) {
    case Datatype::int8:
    case Datatype::uint8: return 1;
    case Datatype::int16:
    case Datatype::uint16: return 2;
    case Datatype::int32:
    case Datatype::uint32:
    case Datatype::float32: return 4;
    case Datatype::float64: return 8;
    }
    return 0;
}

std::string_view datatype_name(Datatype d) noexcept {
    switch (d) {
    case Datatype::int8: return "int8";
    case Datatype::uint8: return "uint8";
    case Datatype::int16: return "int16";
    case Datatype::uint16: return "uint16";
    case Datatype::int32: return "int32";
    case Datatype::uint32: return "uint32";
    case Datatype::float32: return "float32";
    case Datatype::float64: return "float64";
    }
    return "unknown";
}

const std::array<FieldInfo, field_count>& field_table() noexcept {
    static constexpr std::array<FieldInfo, field_count> table{{
        {Field::x, "x", Datatype::float32},
        {Field::y, "y", Datatype::float32},
        {Field::z, "z", Datatype::float32},
        {Field::intensity, "intensity", Datatype::float32},
        {Field::t, "t", Datatype::float32},
        {Field::scan, "scan", Datatype::uint32},
        {Field::beam, "beam", Datatype::uint16},
    }};
    return table;
}

std::optional<Field> field_from_name(std::string_view name) noexcept {
    for (const FieldInfo& f : field_table())
        if (f.name == name) return f.field;
    return std::nullopt;
}

std::string_view field_name(Field f) noexcept { return field_table()[static_cast<std::size_t>(f)].name; }

std::vector<std::string> FieldSet::names() const {
    std::vector<std::string> out;
    for (const FieldInfo& f : field_table())
        if (contains(f.field)) out.emplace_back(f.name);
    return out;
}

PointLayout PointLayout::for_fields(FieldSet fields) {
    PointLayout layout;
    std::uint32_t offset = 0;
    for (const FieldInfo& f : field_table()) {
        if (!fields.contains(f.field)) continue;
        const auto size = static_cast<std::uint32_t>(datatype_size(f.datatype));
        offset = (offset + size - 1) / size * size;
        layout.fields.push_back({std::string(f.name), offset, f.datatype, 1});
        offset += size;
    }
    layout.point_step = (offset + 3U) / 4U * 4U;
    return layout;
}

const FieldLayout* PointLayout::find(std::string_view name) const noexcept {
    for (const FieldLayout& f : fields)
        if (f.name == name) return &f;
    return nullptr;
}

std::string_view to_string(CloudKind k) noexcept { return k == CloudKind::scan ? "scan" : "sweep"; }
std::string_view to_string(SweepHalf h) noexcept { return h == SweepHalf::front ? "front" : "followed"; }
std::string_view to_string(TiltSource s) noexcept { return s == TiltSource::commanded ? "commanded" : "measured"; }

nlohmann::json CloudHeader::to_json_without_dropped() const {
    nlohmann::json fields_json = nlohmann::json::array();
    for (const FieldLayout& f : layout.fields)
        fields_json.push_back({{"name", f.name}, {"offset", f.offset}, {"datatype", static_cast<int>(f.datatype)}, {"count", f.count}});
    nlohmann::json j = {
        {"class", "CLOUD"},
        {"kind", to_string(kind)},
        {"sweep", sweep_id},
        {"half", to_string(half)},
        {"complete", complete},
        {"stamp_ns", stamp_ns},
        {"stamp_unix_ns", stamp_unix_ns},
        {"first_scan", first_scan},
        {"last_scan", last_scan},
        {"calibration_version", calibration_version},
        {"frame", frame},
        {"fields", std::move(fields_json)},
        {"point_step", layout.point_step},
        {"count", count},
        {"width", count},
        {"height", 1},
        {"is_bigendian", false},
        {"bytes", bytes},
    };
    if (!complete) j["incomplete_reason"] = incomplete_reason;
    if (received_ns) j["received_ns"] = *received_ns;
    if (tilt_deg) {
        j["tilt_deg"] = *tilt_deg;
        j["tilt_source"] = to_string(tilt_source);
    }
    return j;
}

nlohmann::json CloudHeader::to_json() const {
    nlohmann::json j = to_json_without_dropped();
    j["dropped"] = dropped;
    return j;
}

namespace {

template <class T>
bool get_unsigned(const nlohmann::json& j, const char* key, T& out, std::string& error, bool required = true) {
    const auto it = j.find(key);
    if (it == j.end()) {
        if (required) error = std::string("missing \"") + key + "\"";
        return !required;
    }
    // A JSON value built in memory from a signed int is number_integer even when positive.
    const bool non_negative = it->is_number_unsigned() || (it->is_number_integer() && it->get<std::int64_t>() >= 0);
    if (!non_negative || it->get<std::uint64_t>() > std::numeric_limits<T>::max()) {
        error = std::string("\"") + key + "\" must be an unsigned integer";
        return false;
    }
    out = it->get<T>();
    return true;
}

bool get_signed(const nlohmann::json& j, const char* key, std::int64_t& out, std::string& error) {
    const auto it = j.find(key);
    if (it == j.end()) {
        error = std::string("missing \"") + key + "\"";
        return false;
    }
    if (!it->is_number_integer() || (it->is_number_unsigned() && it->get<std::uint64_t>() > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()))) {
        error = std::string("\"") + key + "\" must be an integer";
        return false;
    }
    out = it->get<std::int64_t>();
    return true;
}

bool get_string(const nlohmann::json& j, const char* key, std::string& out, std::string& error) {
    const auto it = j.find(key);
    if (it == j.end() || !it->is_string()) {
        error = std::string("\"") + key + "\" must be a string";
        return false;
    }
    out = it->get<std::string>();
    return true;
}

/// `tilt_deg` and `tilt_source` (protocol 1.4): both or neither.
Result<> parse_tilt(const nlohmann::json& j, CloudHeader& h) {
    const auto deg = j.find("tilt_deg");
    const auto source = j.find("tilt_source");
    if (deg == j.end() && source == j.end()) return {};
    if (deg == j.end() || !deg->is_number() || !std::isfinite(deg->get<double>()))
        return fail("\"tilt_deg\" must be a finite number beside \"tilt_source\"");
    if (source == j.end() || !source->is_string()) return fail("\"tilt_source\" must be a string beside \"tilt_deg\"");
    const auto name = source->get<std::string>();
    if (name == "commanded") h.tilt_source = TiltSource::commanded;
    else if (name == "measured") h.tilt_source = TiltSource::measured;
    else return fail("unknown \"tilt_source\" '" + name + "'");
    h.tilt_deg = deg->get<double>();
    return {};
}

}  // namespace

Result<CloudHeader> CloudHeader::from_json(const nlohmann::json& j) {
    std::string error;
    CloudHeader h;
    if (!j.is_object()) return fail("not a CLOUD object");
    const auto cls = j.find("class");
    if (cls == j.end() || !cls->is_string() || cls->get_ref<const std::string&>() != "CLOUD")
        return fail("not a CLOUD object");
    std::string kind_name;
    std::string half_name;
    if (!get_string(j, "kind", kind_name, error)) return fail(error);
    if (kind_name == "scan") h.kind = CloudKind::scan;
    else if (kind_name == "sweep") h.kind = CloudKind::sweep;
    else return fail("unknown \"kind\" '" + kind_name + "'");
    if (!get_string(j, "half", half_name, error)) return fail(error);
    if (half_name == "front") h.half = SweepHalf::front;
    else if (half_name == "followed") h.half = SweepHalf::followed;
    else return fail("unknown \"half\" '" + half_name + "'");
    const auto complete = j.find("complete");
    if (complete == j.end() || !complete->is_boolean()) return fail("\"complete\" must be a boolean");
    h.complete = complete->get<bool>();
    if (const auto r = j.find("incomplete_reason"); r != j.end()) {
        if (!r->is_string()) return fail("\"incomplete_reason\" must be a string");
        h.incomplete_reason = r->get<std::string>();
    }
    if (!get_unsigned(j, "sweep", h.sweep_id, error) || !get_signed(j, "stamp_ns", h.stamp_ns, error) ||
        !get_signed(j, "stamp_unix_ns", h.stamp_unix_ns, error) || !get_unsigned(j, "first_scan", h.first_scan, error) ||
        !get_unsigned(j, "last_scan", h.last_scan, error) ||
        !get_unsigned(j, "calibration_version", h.calibration_version, error) ||
        !get_string(j, "frame", h.frame, error) || !get_unsigned(j, "point_step", h.layout.point_step, error) ||
        !get_unsigned(j, "count", h.count, error) || !get_unsigned(j, "bytes", h.bytes, error) ||
        !get_unsigned(j, "dropped", h.dropped, error, false))
        return fail(error);
    if (j.contains("received_ns")) {
        std::int64_t received = 0;
        if (!get_signed(j, "received_ns", received, error)) return fail(error);
        h.received_ns = received;
    }
    if (auto tilt = parse_tilt(j, h); !tilt) return fail(tilt.error().message);
    if (const auto big = j.find("is_bigendian"); big != j.end() && big->is_boolean() && big->get<bool>())
        return fail("big-endian payloads are not part of the protocol");
    const auto fields = j.find("fields");
    if (fields == j.end() || !fields->is_array()) return fail("\"fields\" must be an array");
    for (const nlohmann::json& f : *fields) {
        if (!f.is_object()) return fail("\"fields\" entries must be objects");
        FieldLayout fl;
        std::uint8_t datatype = 0;
        if (!get_string(f, "name", fl.name, error) || !get_unsigned(f, "offset", fl.offset, error) ||
            !get_unsigned(f, "datatype", datatype, error) || !get_unsigned(f, "count", fl.count, error))
            return fail("field: " + error);
        if (datatype < 1 || datatype > 8) return fail("field '" + fl.name + "': unknown datatype " + std::to_string(datatype));
        fl.datatype = static_cast<Datatype>(datatype);
        const std::uint64_t end = std::uint64_t{fl.offset} + std::uint64_t{fl.count} * datatype_size(fl.datatype);
        if (fl.count == 0 || end > h.layout.point_step)
            return fail("field '" + fl.name + "' does not fit in point_step " + std::to_string(h.layout.point_step));
        h.layout.fields.push_back(std::move(fl));
    }
    if (h.count > 0 && h.layout.point_step == 0) return fail("point_step 0 with points");
    if (h.layout.point_step != 0 && h.count > std::numeric_limits<std::uint64_t>::max() / h.layout.point_step)
        return fail("count * point_step overflows");
    if (h.bytes != h.count * h.layout.point_step)
        return fail("bytes " + std::to_string(h.bytes) + " != count " + std::to_string(h.count) + " * point_step " +
               std::to_string(h.layout.point_step));
    return h;
}

std::vector<Point> decode_points(const CloudHeader& header, std::span<const std::byte> payload) {
    struct Slot {
        Field field;
        std::uint32_t offset;
    };
    std::vector<Slot> slots;
    for (const FieldLayout& f : header.layout.fields) {
        const auto field = field_from_name(f.name);
        if (!field || f.count != 1 || f.datatype != field_table()[static_cast<std::size_t>(*field)].datatype) continue;
        slots.push_back({*field, f.offset});
    }
    const std::size_t step = header.layout.point_step;
    const std::size_t n = step == 0 ? 0 : std::min<std::size_t>(header.count, payload.size() / step);
    std::vector<Point> points(n);
    for (std::size_t i = 0; i < n; ++i) {
        const std::byte* base = payload.data() + i * step;
        Point& p = points[i];
        for (const Slot& s : slots) {
            const std::byte* at = base + s.offset;
            switch (s.field) {
            case Field::x: p.x_m = detail::load_le<float>(at); break;
            case Field::y: p.y_m = detail::load_le<float>(at); break;
            case Field::z: p.z_m = detail::load_le<float>(at); break;
            case Field::intensity: p.intensity = detail::load_le<float>(at); break;
            case Field::t: p.t_s = detail::load_le<float>(at); break;
            case Field::scan: p.scan = detail::load_le<std::uint32_t>(at); break;
            case Field::beam: p.beam = detail::load_le<std::uint16_t>(at); break;
            }
        }
    }
    return points;
}

std::optional<LineFramer::Line> LineFramer::feed(std::span<const char> data, std::size_t& consumed) {
    consumed = 0;
    while (consumed < data.size()) {
        const char* begin = data.data() + consumed;
        const std::size_t left = data.size() - consumed;
        const void* nl = std::memchr(begin, '\n', left);
        const std::size_t take = nl ? static_cast<std::size_t>(static_cast<const char*>(nl) - begin) : left;
        if (discarding_) {
            consumed += take;
            if (nl) {
                ++consumed;
                discarding_ = false;
            }
            continue;
        }
        // A CR right before the newline is not part of the line; allow for it in the cap.
        if (partial_.size() + take > max_line_bytes_ + 1) {
            // Over the cap: report now, without waiting for (or buffering) the rest.
            partial_.clear();
            discarding_ = true;
            return Line{{}, true};
        }
        partial_.append(begin, take);
        consumed += take;
        if (!nl) return std::nullopt;
        ++consumed;
        if (!partial_.empty() && partial_.back() == '\r') partial_.pop_back();
        if (partial_.size() > max_line_bytes_) {
            partial_.clear();
            return Line{{}, true};
        }
        Line line{std::move(partial_), false};
        partial_.clear();
        return line;
    }
    return std::nullopt;
}

std::string dump_line(const nlohmann::json& j) { return j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace); }

}  // namespace r2d::client
