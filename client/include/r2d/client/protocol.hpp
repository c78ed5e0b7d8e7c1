// The r2dlidard control and stream protocol (docs/protocol.md): constants, the point field table,
// the CLOUD header and the point payload codec, and line framing. No I/O here: the daemon's
// server and the blocking client both use these, so the two sides cannot drift apart.
#pragma once

#include "r2d/common/result.hpp"

#include <nlohmann/json.hpp>

#include <array>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

namespace r2d::client {

/// Protocol version: minor grows when a class or a field is added, major when one changes or
/// goes away (docs/protocol.md, "Change log").
inline constexpr int proto_major = 1;
inline constexpr int proto_minor = 5;

inline constexpr std::string_view default_socket_path = "/run/r2dlidard.sock";
/// Requests longer than this (without the newline) are refused with an ERROR.
inline constexpr std::size_t default_max_request_bytes = 4096;
/// The coordinate frame of every cloud: origin on the pan axis, z up along it, x at pan zero.
inline constexpr std::string_view cloud_frame_id = "r2d_pan";

/// PointCloud2 datatype codes (sensor_msgs/PointField).
enum class Datatype : std::uint8_t { int8 = 1, uint8 = 2, int16 = 3, uint16 = 4, int32 = 5, uint32 = 6, float32 = 7, float64 = 8 };
[[nodiscard]] std::size_t datatype_size(Datatype d) noexcept;
[[nodiscard]] std::string_view datatype_name(Datatype d) noexcept;

/// The point fields the daemon can stream, in canonical (wire) order.
enum class Field : std::uint8_t { x, y, z, intensity, t, scan, beam };
inline constexpr std::size_t field_count = 7;

struct FieldInfo {
    Field field;
    std::string_view name;  ///< wire name
    Datatype datatype;
};
/// x, y, z (metres), intensity, t (seconds from the frame's stamp): float32; scan: uint32; beam: uint16.
[[nodiscard]] const std::array<FieldInfo, field_count>& field_table() noexcept;
[[nodiscard]] std::optional<Field> field_from_name(std::string_view name) noexcept;
[[nodiscard]] std::string_view field_name(Field f) noexcept;

/// A subset of the fields (a WATCH's "fields"); iteration is in canonical order.
class FieldSet {
public:
    constexpr FieldSet() = default;
    [[nodiscard]] static constexpr FieldSet all() noexcept { return FieldSet((1U << field_count) - 1U); }
    [[nodiscard]] static constexpr FieldSet from_bits(std::uint32_t bits) noexcept {
        return FieldSet(bits & ((1U << field_count) - 1U));
    }
    constexpr void insert(Field f) noexcept { bits_ |= bit(f); }
    [[nodiscard]] constexpr bool contains(Field f) const noexcept { return (bits_ & bit(f)) != 0; }
    [[nodiscard]] constexpr bool empty() const noexcept { return bits_ == 0; }
    [[nodiscard]] constexpr std::uint32_t bits() const noexcept { return bits_; }
    [[nodiscard]] std::vector<std::string> names() const;
    friend constexpr bool operator==(FieldSet, FieldSet) = default;

private:
    constexpr explicit FieldSet(std::uint32_t bits) : bits_(bits) {}
    static constexpr std::uint32_t bit(Field f) noexcept { return 1U << static_cast<unsigned>(f); }
    std::uint32_t bits_ = 0;
};

/// One entry of a CLOUD header's "fields" table (PointCloud2's PointField).
struct FieldLayout {
    std::string name;
    std::uint32_t offset = 0;  ///< bytes from the start of the point
    Datatype datatype = Datatype::float32;
    std::uint32_t count = 1;
    friend bool operator==(const FieldLayout&, const FieldLayout&) = default;
};

/// How the points of a CLOUD payload are laid out.
struct PointLayout {
    std::vector<FieldLayout> fields;
    std::uint32_t point_step = 0;  ///< bytes per point

    /// The daemon's layout for a field selection: the fields packed in canonical order, each at
    /// an offset that is a multiple of its size, point_step rounded up to a multiple of 4. All
    /// fields: x 0, y 4, z 8, intensity 12, t 16, scan 20, beam 24, point_step 28.
    [[nodiscard]] static PointLayout for_fields(FieldSet fields);
    /// The entry named `name`, or nullptr.
    [[nodiscard]] const FieldLayout* find(std::string_view name) const noexcept;
    friend bool operator==(const PointLayout&, const PointLayout&) = default;
};

/// One decoded point; a field the cloud does not carry reads 0.
struct Point {
    float x_m = 0.0F;
    float y_m = 0.0F;
    float z_m = 0.0F;
    float intensity = 0.0F;
    float t_s = 0.0F;          ///< seconds from the cloud's stamp
    std::uint32_t scan = 0;    ///< scan sequence number (low 32 bits)
    std::uint16_t beam = 0;    ///< sensor step
};

/// The kind of cloud a CLOUD frame carries.
enum class CloudKind : std::uint8_t { scan, sweep };
/// The half of a 360° sweep (scan_front: the first 180° of pan travel; scan_followed: the next).
enum class SweepHalf : std::uint8_t { front, followed };

/// Where a CLOUD frame's tilt came from: the position the PTU was commanded to and reached, or
/// the PTU's tilt model at the scan (while it moved, or where something else moved it).
enum class TiltSource : std::uint8_t { commanded, measured };

/// A CLOUD header line, which exactly `bytes` payload bytes follow.
struct CloudHeader {
    CloudKind kind = CloudKind::scan;
    std::uint64_t sweep_id = 0;   ///< 0: no sweep (idle pan)
    SweepHalf half = SweepHalf::front;
    bool complete = true;
    std::string incomplete_reason;  ///< "" when complete
    std::int64_t stamp_ns = 0;      ///< host CLOCK_MONOTONIC of the first ray
    std::int64_t stamp_unix_ns = 0;
    /// Scan frames only: host CLOCK_MONOTONIC time at which the daemon's read completing the
    /// scan's data block returned (the driver's Scan::host_receive_ns), ns. A client on the same
    /// host subtracts it from its own CLOCK_MONOTONIC to get the daemon's delivery latency.
    std::optional<std::int64_t> received_ns;
    std::uint64_t first_scan = 0;
    std::uint64_t last_scan = 0;
    std::uint64_t calibration_version = 0;
    /// The tilt the points were placed with, degrees (what the PTU reads; a half sweep has one),
    /// and where it came from. Since protocol 1.4: absent from an older daemon's frames.
    std::optional<double> tilt_deg;
    TiltSource tilt_source = TiltSource::commanded;
    std::string frame{cloud_frame_id};
    PointLayout layout;
    std::uint64_t count = 0;   ///< points (PointCloud2 width; height is 1)
    std::uint64_t bytes = 0;   ///< count * point_step
    std::uint64_t dropped = 0; ///< frames this client lost to its full queue since it connected

    /// The header object without "dropped" (the server appends it per client).
    [[nodiscard]] nlohmann::json to_json_without_dropped() const;
    [[nodiscard]] nlohmann::json to_json() const;
    /// Parses and checks a CLOUD object (types, bytes == count * point_step, fields inside the
    /// point). Unknown keys are ignored (a newer minor version may add some).
    [[nodiscard]] static Result<CloudHeader> from_json(const nlohmann::json& j);
};

[[nodiscard]] std::string_view to_string(CloudKind k) noexcept;
[[nodiscard]] std::string_view to_string(SweepHalf h) noexcept;
[[nodiscard]] std::string_view to_string(TiltSource s) noexcept;

namespace detail {
template <class T>
inline void store_le(std::byte* out, T value) noexcept {
    if constexpr (std::endian::native == std::endian::little) {
        std::memcpy(out, &value, sizeof value);
    } else {
        using U = std::conditional_t<sizeof(T) == 2, std::uint16_t, std::uint32_t>;
        const auto u = std::bit_cast<U>(value);
        for (std::size_t i = 0; i < sizeof(T); ++i) out[i] = static_cast<std::byte>((u >> (8 * i)) & 0xFFU);
    }
}
template <class T>
[[nodiscard]] inline T load_le(const std::byte* in) noexcept {
    if constexpr (std::endian::native == std::endian::little) {
        T value;
        std::memcpy(&value, in, sizeof value);
        return value;
    } else {
        using U = std::conditional_t<sizeof(T) == 2, std::uint16_t, std::uint32_t>;
        U u = 0;
        for (std::size_t i = 0; i < sizeof(T); ++i) u |= static_cast<U>(static_cast<U>(in[i]) << (8 * i));
        return std::bit_cast<T>(u);
    }
}
/// Stores `field` of point `p` little-endian at `at`, in the field table's datatype: the one
/// place a point's fields become bytes (CLOUD payloads and binary PLY/PCD bodies).
template <class P>
inline void store_field(std::byte* at, Field field, const P& p) noexcept {
    switch (field) {
    case Field::x: store_le<float>(at, p.x_m); break;
    case Field::y: store_le<float>(at, p.y_m); break;
    case Field::z: store_le<float>(at, p.z_m); break;
    case Field::intensity: store_le<float>(at, p.intensity); break;
    case Field::t: store_le<float>(at, p.t_s); break;
    case Field::scan: store_le<std::uint32_t>(at, p.scan); break;
    case Field::beam: store_le<std::uint16_t>(at, p.beam); break;
    }
}
}  // namespace detail

/// Encodes points into `out` (points.size() * layout.point_step bytes, padding zeroed) for a
/// layout made by PointLayout::for_fields. P has the members of Point (x_m, y_m, z_m,
/// intensity, t_s, scan, beam): r2d::client::Point and the daemon's CloudPoint both do.
template <class P>
void encode_points(const PointLayout& layout, std::span<const P> points, std::byte* out) {
    std::memset(out, 0, points.size() * layout.point_step);
    struct Slot {
        std::optional<Field> field;
        std::uint32_t offset;
    };
    std::vector<Slot> slots;
    slots.reserve(layout.fields.size());
    for (const FieldLayout& f : layout.fields) slots.push_back({field_from_name(f.name), f.offset});
    for (const P& p : points) {
        for (const Slot& s : slots) {
            if (!s.field) continue;
            std::byte* at = out + s.offset;
            detail::store_field(at, *s.field, p);
        }
        out += layout.point_step;
    }
}

/// Decodes a payload by its header's field table: fields with a known name and the expected
/// datatype are read, others (a newer daemon's additions) are skipped. The payload must hold
/// header.bytes bytes (CloudHeader::from_json has checked bytes == count * point_step).
[[nodiscard]] std::vector<Point> decode_points(const CloudHeader& header, std::span<const std::byte> payload);

/// Splits a byte stream into lines of at most `max_line_bytes` (the newline excluded; a CR
/// before it is stripped). A longer line is reported once as too long, and the rest of it, up
/// to its newline, is discarded. Pure: no I/O.
class LineFramer {
public:
    explicit LineFramer(std::size_t max_line_bytes) : max_line_bytes_(max_line_bytes) {}

    struct Line {
        std::string text;       ///< empty when too_long
        bool too_long = false;
    };
    /// Consumes bytes up to and including the first complete line (or the point where the
    /// current line became too long) and returns it; std::nullopt when `data` is used up without
    /// completing one (the partial line is kept). `consumed` says how many bytes were taken.
    std::optional<Line> feed(std::span<const char> data, std::size_t& consumed);
    /// Bytes of an incomplete line held.
    [[nodiscard]] std::size_t pending() const noexcept { return partial_.size(); }

private:
    std::size_t max_line_bytes_;
    std::string partial_;
    bool discarding_ = false;
};

/// Dumps JSON as one protocol line (no newline), replacing invalid UTF-8 rather than throwing.
[[nodiscard]] std::string dump_line(const nlohmann::json& j);

}  // namespace r2d::client
