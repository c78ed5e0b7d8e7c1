#include "r2d/scip/encoding.hpp"

#include <algorithm>

namespace r2d::scip {

void encode(std::uint32_t value, int width, std::string& out) {
    if (width < 1 || width > 4) return;
    value = std::min(value, max_encodable(width));
    for (int shift = 6 * (width - 1); shift >= 0; shift -= 6)
        out.push_back(static_cast<char>(((value >> shift) & 0x3Fu) + kEncodingOffset));
}

std::string encode(std::uint32_t value, int width) {
    std::string out;
    out.reserve(static_cast<std::size_t>(std::max(width, 0)));
    encode(value, width, out);
    return out;
}

std::string_view to_string(RangeClass c) noexcept {
    switch (c) {
        case RangeClass::valid: return "valid";
        case RangeClass::no_object: return "no object in range";
        case RangeClass::too_near: return "object too near";
        case RangeClass::measurement_error: return "measurement error";
        case RangeClass::near_out_of_range: return "out of range at the near end";
        case RangeClass::other_error: return "other error";
        case RangeClass::below_minimum: return "below minimum distance";
        case RangeClass::above_maximum: return "above maximum distance";
    }
    return "?";
}

std::uint64_t TimestampExtender::extend(std::uint32_t stamp24_ms) noexcept {
    stamp24_ms &= kTimestampModulus - 1;
    if (has_last_ && stamp24_ms < last_) {
        if (last_ - stamp24_ms > kTimestampModulus / 2) {
            ++epoch_;
        } else {
            // A late stamp from just before the last one: same epoch, no wrap counted, and
            // last_ keeps the newest so a single straggler cannot fake a wrap later.
            return epoch_ * kTimestampModulus + stamp24_ms;
        }
    } else if (has_last_ && stamp24_ms - last_ > kTimestampModulus / 2 && epoch_ > 0) {
        // A straggler from before the last wrap.
        return (epoch_ - 1) * kTimestampModulus + stamp24_ms;
    }
    has_last_ = true;
    last_ = stamp24_ms;
    return epoch_ * kTimestampModulus + stamp24_ms;
}

}  // namespace r2d::scip
