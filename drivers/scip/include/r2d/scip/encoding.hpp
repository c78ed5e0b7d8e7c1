// SCIP 2.0 character encodings, checksum, distance error codes and timestamp extension.
// Pure functions over bytes: no I/O, no allocation unless an output string is passed in.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace r2d::scip {

/// Offset added to every 6-bit group (spec p.6).
inline constexpr std::uint8_t kEncodingOffset = 0x30;

/// Line checksum: ((sum of bytes) & 0x3F) + 0x30, one character from '0' to 'o' (spec p.9).
[[nodiscard]] constexpr char checksum(std::string_view bytes) noexcept {
    unsigned sum = 0;
    for (const char c : bytes) sum += static_cast<unsigned char>(c);
    return static_cast<char>((sum & 0x3Fu) + kEncodingOffset);
}

/// True when `c` is a valid encoded character (0x30..0x6F).
[[nodiscard]] constexpr bool is_encoded_char(char c) noexcept {
    const auto u = static_cast<unsigned char>(c);
    return u >= 0x30 && u <= 0x6F;
}

/// Decodes a 2-, 3- or 4-character value (1..4 characters accepted). Returns nullopt when a
/// character lies outside 0x30..0x6F or the width is 0 or above 4.
[[nodiscard]] constexpr std::optional<std::uint32_t> decode(std::string_view chars) noexcept {
    if (chars.empty() || chars.size() > 4) return std::nullopt;
    std::uint32_t value = 0;
    for (const char c : chars) {
        if (!is_encoded_char(c)) return std::nullopt;
        value = (value << 6) | static_cast<std::uint32_t>(static_cast<unsigned char>(c) - kEncodingOffset);
    }
    return value;
}

/// Largest value representable in `width` characters (2: 4095, 3: 262143, 4: 16777215).
[[nodiscard]] constexpr std::uint32_t max_encodable(int width) noexcept {
    return width >= 1 && width <= 4 ? (std::uint32_t{1} << (6 * width)) - 1 : 0;
}

/// Appends `value` encoded in `width` characters (1..4) to `out`. Values above
/// max_encodable(width) are saturated to it, because a sensor cannot send more bits than the
/// field holds.
void encode(std::uint32_t value, int width, std::string& out);

/// Convenience form of encode() returning a new string.
[[nodiscard]] std::string encode(std::uint32_t value, int width);

/// What a UTM-30LX distance value means (spec p.12 table 4; UTM-30LX table, not the URG-04LX one).
enum class RangeClass : std::uint8_t {
    valid,              ///< DMIN <= value <= DMAX, a measured distance
    no_object,          ///< 1: no object in range
    too_near,           ///< 2: object too near (internal error)
    measurement_error,  ///< 3: measurement error (possibly interference)
    near_out_of_range,  ///< 4: object out of range at the near end
    other_error,        ///< 5: other errors
    below_minimum,      ///< 0 or 6..DMIN-1: not a valid range, no documented code
    above_maximum,      ///< > DMAX: not a valid range
};

/// Classifies a decoded distance given PP's DMIN/DMAX in millimetres.
[[nodiscard]] constexpr RangeClass classify_range(std::uint32_t value_mm, std::uint32_t dmin_mm,
                                                  std::uint32_t dmax_mm) noexcept {
    if (value_mm >= dmin_mm && value_mm <= dmax_mm) return RangeClass::valid;
    switch (value_mm) {
        case 1: return RangeClass::no_object;
        case 2: return RangeClass::too_near;
        case 3: return RangeClass::measurement_error;
        case 4: return RangeClass::near_out_of_range;
        case 5: return RangeClass::other_error;
        default: return value_mm > dmax_mm ? RangeClass::above_maximum : RangeClass::below_minimum;
    }
}

/// Human-readable name of a RangeClass.
[[nodiscard]] std::string_view to_string(RangeClass c) noexcept;

/// The sensor timer is 24 bits of milliseconds and wraps every 2^24 ms (about 4 h 40 min).
inline constexpr std::uint32_t kTimestampModulus = 1u << 24;

/// Extends the 24-bit millisecond sensor timer to 64 bits across wraps. Stamps are expected to
/// be non-decreasing modulo 2^24 (scans 25 ms apart, TM1 replies); a step backwards of more
/// than half the modulus is read as a wrap, a smaller one as a late/out-of-order stamp that is
/// mapped into the current epoch without counting a wrap.
class TimestampExtender {
public:
    /// Returns the extended stamp in milliseconds since the first stamp's epoch.
    std::uint64_t extend(std::uint32_t stamp24_ms) noexcept;
    /// Forgets history, e.g. after RS resets the sensor timer.
    void reset() noexcept { has_last_ = false; epoch_ = 0; }
    /// Number of wraps counted so far.
    [[nodiscard]] std::uint64_t wraps() const noexcept { return epoch_; }

private:
    bool has_last_ = false;
    std::uint32_t last_ = 0;
    std::uint64_t epoch_ = 0;
};

}  // namespace r2d::scip
