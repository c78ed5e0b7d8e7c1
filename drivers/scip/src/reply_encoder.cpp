#include "r2d/scip/reply_encoder.hpp"

#include "r2d/scip/encoding.hpp"

#include <algorithm>

namespace r2d::scip {

void append_status_line(std::string& out, Status status) {
    out.push_back(status.code[0]);
    out.push_back(status.code[1]);
    out.push_back(checksum(status.text()));
    out.push_back('\n');
}

void append_info_line(std::string& out, std::string_view key, std::string_view value) {
    const std::size_t begin = out.size();
    out.append(key);
    out.push_back(':');
    out.append(value);
    const char sum = checksum(std::string_view(out).substr(begin));
    out.push_back(';');
    out.push_back(sum);
    out.push_back('\n');
}

void append_timestamp_line(std::string& out, std::uint32_t timestamp_ms) {
    const std::size_t begin = out.size();
    encode(timestamp_ms & (kTimestampModulus - 1), 4, out);
    out.push_back(checksum(std::string_view(out).substr(begin)));
    out.push_back('\n');
}

void append_data_lines(std::string& out, std::span<const std::uint32_t> ranges_mm,
                       std::span<const std::uint32_t> intensities, int distance_width) {
    const bool with_intensity = !intensities.empty();
    const std::size_t per_step =
        static_cast<std::size_t>(distance_width) + (with_intensity ? 3 : 0);
    const std::size_t total = ranges_mm.size() * per_step;
    out.reserve(out.size() + total + 2 * (total / kDataLineChars + 1));

    // Encode every value into one string first, then cut it: values straddle line breaks.
    const std::size_t joined_begin = out.size();
    for (std::size_t i = 0; i < ranges_mm.size(); ++i) {
        encode(ranges_mm[i], distance_width, out);
        if (with_intensity) encode(i < intensities.size() ? intensities[i] : 0, 3, out);
    }
    const std::string joined = out.substr(joined_begin);
    out.resize(joined_begin);
    for (std::size_t pos = 0; pos < joined.size(); pos += kDataLineChars) {
        const std::string_view line =
            std::string_view(joined).substr(pos, std::min(kDataLineChars, joined.size() - pos));
        out.append(line);
        out.push_back(checksum(line));
        out.push_back('\n');
    }
}

std::string data_block_echo(std::string_view request_echo, unsigned remaining) {
    std::string echo(request_echo);
    const std::size_t semi = echo.find(';');
    const std::size_t body_end = semi == std::string::npos ? echo.size() : semi;
    if (body_end < 2) return echo;
    remaining = std::min(remaining, 99u);
    echo[body_end - 2] = static_cast<char>('0' + remaining / 10);
    echo[body_end - 1] = static_cast<char>('0' + remaining % 10);
    return echo;
}

}  // namespace r2d::scip
